"""Command line: ``hyperdrive COMMAND ...``.

The CLI is thin: each command parses its options, calls the library and prints. User errors
(:class:`~hyperdrive.HyperdriveError`, unreadable files) print one line on stderr and exit with
code 2, never a traceback. Each concern registers its commands from its own module.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import typer

from hyperdrive.errors import HyperdriveError

app = typer.Typer(
    name="hyperdrive",
    help="Field calibration of hyperspectral cameras and terrain inference (HYPER DRIVE).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

#: exit code for user errors (bad input, bad files, bad options)
EXIT_USER_ERROR = 2


_registered = False


def _register_commands() -> None:
    # imported here so that `import hyperdrive.cli` stays cheap for helpers that reuse `app`;
    # done once per process, however often `run` is called (tests call it many times)
    global _registered
    if _registered:
        return
    from hyperdrive.cli import calibration, campaign, data, demo, evaluation, simulate, terrain

    for module in (calibration, evaluation, campaign, simulate, data, terrain, demo):
        module.register(app)
    _registered = True


def run(argv: Sequence[str] | None = None) -> int:
    """Run the CLI with ``argv`` (default: ``sys.argv[1:]``) and return the exit code."""
    _register_commands()
    try:
        result = app(args=list(argv) if argv is not None else None, standalone_mode=False)
    except HyperdriveError as exc:
        print(f"hyperdrive: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except OSError as exc:
        where = f": {exc.filename}" if exc.filename else ""
        print(f"hyperdrive: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return EXIT_USER_ERROR
    except (typer.Abort, KeyboardInterrupt):
        print("hyperdrive: interrupted", file=sys.stderr)
        return 130
    except typer.Exit as exc:
        return int(exc.exit_code)
    except Exception as exc:
        # click's own exceptions (typer may vendor click, so match by shape, not by class)
        if type(exc).__name__ == "NoArgsIsHelpError" and hasattr(exc, "show"):
            exc.show()
            return 0
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):
            print(f"hyperdrive: error: {exc.format_message()}", file=sys.stderr)
            return EXIT_USER_ERROR
        raise
    return int(result) if isinstance(result, int) else 0


def main() -> None:
    """Console-script entry point."""
    sys.exit(run())
