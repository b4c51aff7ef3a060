"""``hyperdrive simulate drive`` and ``hyperdrive simulate testbed``."""

from __future__ import annotations

import typer


def add_commands(group: typer.Typer) -> None:
    """Add the scene commands to the ``simulate`` group."""
