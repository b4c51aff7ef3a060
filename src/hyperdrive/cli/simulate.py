"""``hyperdrive simulate ...`` commands (campaign here; drive and testbed in simulate_scenes)."""

from __future__ import annotations

import typer

simulate_app = typer.Typer(help="Physics-based simulated data: campaigns, field drives, soil testbed.", no_args_is_help=True)


def register(app: typer.Typer) -> None:
    """Add the ``simulate`` command group to ``app``."""
    from hyperdrive.cli import simulate_scenes

    simulate_scenes.add_commands(simulate_app)
    app.add_typer(simulate_app, name="simulate")
