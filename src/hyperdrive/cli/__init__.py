"""Command line: ``hyperdrive COMMAND ...``.

The CLI is thin: each command parses its options, calls the library and prints. User errors
print one line ``hyperdrive: error: …`` on stderr and exit with code 2, never a traceback:
:class:`~hyperdrive.HyperdriveError` from the library, ``OSError`` (unreadable or unwritable
paths) and click's usage errors (bad options, checked at the boundary by typer ranges and
:mod:`hyperdrive.cli._options`, so the message names the option). Exit 0 means the work was
done. Anything else is a bug and keeps its traceback. Each concern registers its commands from
its own module.
"""

from __future__ import annotations

import re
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
    # runs once, at the end of this module's import (so `app` is complete for anyone who imports it,
    # e.g. the documentation's CLI reference); later calls do nothing
    global _registered
    if _registered:
        return
    from hyperdrive.cli import calibration, campaign, data, demo, evaluation, simulate, terrain

    for module in (calibration, evaluation, campaign, simulate, data, terrain, demo):
        module.register(app)
    _registered = True


def _error(message: str) -> int:
    """Print ``message`` as one line on stderr; return the user-error exit code."""
    line = re.sub(r"\s*\n\s*", " ", message.strip())
    print(f"hyperdrive: error: {line}", file=sys.stderr)
    return EXIT_USER_ERROR


def run(argv: Sequence[str] | None = None) -> int:
    """Run the CLI with ``argv`` (default: ``sys.argv[1:]``) and return the exit code."""
    _register_commands()
    try:
        result = app(args=list(argv) if argv is not None else None, standalone_mode=False)
    except HyperdriveError as exc:
        return _error(str(exc))
    except OSError as exc:
        where = f": {exc.filename}" if exc.filename else ""
        return _error(f"{exc.strerror or exc}{where}")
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
            return _error(exc.format_message())
        raise
    return int(result) if isinstance(result, int) else 0


def main() -> None:
    """Console-script entry point."""
    sys.exit(run())


_register_commands()  # every command is on `app` once `hyperdrive.cli` is imported
