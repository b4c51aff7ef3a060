"""``hyperdrive heldout``: reflectance on days the models never saw (leave one day out), beside the baselines."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from hyperdrive.cli import _options as _opt
from hyperdrive.evaluation.heldout import DEFAULT_FRAMES


def heldout(
    out: Annotated[Path, typer.Argument(help="Output folder (campaigns, drives, heldout.json).")],
    preset: Annotated[
        str, typer.Option("--preset", callback=_opt.PRESETS, help="Simulation preset: tiny, demo or paper.")
    ] = "demo",
    methods: Annotated[str, typer.Option("--methods", help="Comma-separated white models.")] = "mlr,lowrank,physical",
    frames: Annotated[
        int,
        typer.Option(
            "--frames", min=1, help="Drive frames per held-out day (07:30–17:00); 48 ranks methods per day reliably."
        ),
    ] = DEFAULT_FRAMES,
    days: Annotated[
        str | None, typer.Option("--days", help="Comma-separated day keys to hold out (default all).")
    ] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of simulations and trainings.")] = 0,
    mlp_epochs: Annotated[int, typer.Option("--mlp-epochs", min=1, help="Epoch cap of mlp trainings.")] = 60,
    device: Annotated[str, typer.Option("--device", callback=_opt.DEVICES, help="{DEVICES} (mlp only).")] = "cpu",
    imu: Annotated[
        bool,
        typer.Option(
            "--imu/--no-imu",
            help="Correct the spectrometer tile for the robot's recorded pitch and roll (and also score without).",
        ),
    ] = True,
) -> None:
    """Leave one day out: train without each day, drive on it, score Spectralon and grey tiles per band."""
    from hyperdrive._extras import require_extra

    require_extra("sim")  # it simulates the campaigns and drives: one line naming the extra, before any work
    from rich.console import Console
    from rich.table import Table

    from hyperdrive.evaluation import leave_one_day_out

    names = tuple(m.strip() for m in methods.split(",") if m.strip())
    held = None if days is None else tuple(d.strip() for d in days.split(",") if d.strip())
    report = leave_one_day_out(
        out, preset=preset, seed=seed, methods=names, frames=frames, held_out=held,
        method_options={"mlp": {"max_epochs": mlp_epochs}}, device=device, imu=imu, show_progress=True,
    )  # fmt: skip
    console = Console(file=sys.stdout, width=160)
    day_keys = list(report.days)
    for cam, per in report.summary.items():
        table = Table(
            title=f"{cam.upper()}: mean |error| per band on held-out days [%] (Spectralon, grey 1, grey 3) "
            "against the truth, per day, and against the oracle (the white reference's own error)"
        )
        for col in ("method", "mean", "median", "frames ±2 %", *day_keys, "vs oracle"):
            table.add_column(col, justify="right")
        for m, v in per.items():
            vs = v.get("vs_oracle_mean")
            table.add_row(
                m,
                f"{100 * v['mean']:.2f}",
                f"{100 * v['median']:.2f}",
                f"{v['frames_all_bands_within_2pct']:.2f}",
                *[f"{100 * v['per_day_mean'].get(d, float('nan')):.2f}" for d in day_keys],
                "–" if vs is None or m == "oracle" else f"{100 * vs:.2f}",
            )
        console.print(table)
    typer.echo(f"wrote {Path(out) / 'heldout.json'}")


def register(app: typer.Typer) -> None:
    """Add ``heldout`` to ``app``."""
    app.command("heldout", cls=_opt.RegistryHelp)(heldout)
