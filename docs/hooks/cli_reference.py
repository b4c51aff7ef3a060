"""MkDocs hook: render the command-line reference from the typer app.

A page that holds the line ``<!-- hyperdrive-cli-reference -->`` gets, in its place, one section per
command of ``hyperdrive`` (walked recursively through its groups): the usage line, the help text and a
table of the arguments and options as ``--help`` prints them (metavar, help, default), all read from the click command tree
that typer builds. Nothing is written by hand, so the page cannot drift from ``hyperdrive COMMAND --help``.
``render_cli_reference()`` is also what the test suite calls.
"""

from __future__ import annotations

import inspect
import sys
from pathlib import Path
from typing import Any

MARKER = "<!-- hyperdrive-cli-reference -->"

#: the package sources this site documents (mkdocstrings reads the same folder, ``paths: [src]``)
SRC = Path(__file__).resolve().parents[2] / "src"


# typer may vendor its own click, so commands and parameters are matched by shape, not by class.


def _is_group(command: Any) -> bool:
    return hasattr(command, "list_commands") and hasattr(command, "get_command")


def _context(command: Any, name: str | None = None) -> Any:
    return command.context_class(command, info_name=name)


def _root_command() -> Any:
    import typer

    if "hyperdrive" not in sys.modules and str(SRC) not in sys.path:
        sys.path.insert(0, str(SRC))  # the tree being documented, not another installed copy
    from hyperdrive import cli  # registers every command on `cli.app` at import

    return typer.main.get_command(cli.app)


def _walk(command: Any, path: list[str]) -> list[tuple[list[str], Any]]:
    found = [(path, command)]
    if _is_group(command):
        ctx = _context(command)
        for name in command.list_commands(ctx):
            sub = command.get_command(ctx, name)
            if sub is not None and not getattr(sub, "hidden", False):
                found.extend(_walk(sub, [*path, name]))
    return found


def _cell(text: Any) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _param_row(param: Any, ctx: Any) -> str | None:
    """One table row from the parameter's ``--help`` record: (flags and metavar, help with default)."""
    if getattr(param, "hidden", False) or param.name == "help":
        return None
    record = param.get_help_record(ctx)
    if record is None:
        return None
    names, help_text = record
    help_cell = _cell(help_text).replace("<", "&lt;").replace(">", "&gt;").replace("[", "\\[").replace("]", "\\]")
    return f"| `{_cell(names)}` | {param.param_type_name} | {help_cell} |"


def render_cli_reference(prog: str = "hyperdrive") -> str:
    """Markdown for every command of the CLI, in the order ``--help`` lists them."""
    root = _root_command()
    out: list[str] = []
    for path, command in _walk(root, []):
        if not path:
            continue
        name = " ".join([prog, *path])
        level = "#" * min(2 + len(path) - 1, 4)
        out.append(f"{level} `{name}`\n")
        ctx = _context(command, name)
        pieces = command.collect_usage_pieces(ctx)
        out.append(f"```text\n{name} {' '.join(pieces)}\n```\n")
        if command.help:
            out.append(inspect.cleandoc(command.help).replace("\b\n", "") + "\n")
        if _is_group(command):
            subs = command.list_commands(ctx)
            out.append("Subcommands: " + ", ".join(f"`{s}`" for s in subs) + ".\n")
            continue
        rows = [row for param in command.get_params(ctx) if (row := _param_row(param, ctx)) is not None]
        if rows:
            out.append("| name | kind | help |\n|---|---|---|")
            out.extend(rows)
            out.append("")
    return "\n".join(out)


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    """MkDocs event: replace the marker with the generated reference."""
    if MARKER not in markdown:
        return markdown
    return markdown.replace(MARKER, render_cli_reference())
