"""``hyperdrive simulate drive`` and ``hyperdrive simulate testbed``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from hyperdrive.cli import _options as _opt
from hyperdrive.cli._options import finite


def run_drive(
    out: Annotated[Path, typer.Argument(help="Dataset folder to write (HYPER DRIVE labeled layout).")],
    frames: Annotated[int, typer.Option("--frames", min=1, help="Number of labeled frames.")] = 10,
    preset: Annotated[
        str, typer.Option(callback=_opt.PRESETS, help="Size: tiny, demo or paper (binning 8, 4, 1).")
    ] = "demo",
    seed: Annotated[
        int, typer.Option(min=0, help="Seed of scenes, clouds and noise (same seed → identical files).")
    ] = 0,
    unit_seed: Annotated[
        int, typer.Option("--unit-seed", min=0, help="Camera/spectrometer unit (use the campaign's).")
    ] = 0,
    day: Annotated[
        str, typer.Option(callback=_opt.DAYS, help="Weather of a built-in day: clear, hazy or wet.")
    ] = "clear",
    interval: Annotated[
        float, typer.Option("--interval", callback=finite(0.0, strict=True, unit="s"), help="Seconds between frames.")
    ] = 60.0,
    raw: Annotated[
        bool, typer.Option("--raw", help="Also write raw sensor frames RAW/<name>_{vnir,swir}.raw (preset paper).")
    ] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Write into a non-empty folder.")] = False,
    scenario: Annotated[
        Path | None, typer.Option("--scenario", help="JSON of physical settings (tile geometry, robot attitude).")
    ] = None,
) -> None:
    """Simulate a field drive: VNIR/SWIR cubes, RGB, labels, spectrometer readings and ground truth."""
    from hyperdrive._extras import require_extra

    require_extra("sim")  # pvlib: one line naming the extra, before anything is written
    from hyperdrive.simulation.drive import simulate_drive
    from hyperdrive.simulation.scenario import default_scenario, load_scenario

    sc = default_scenario() if scenario is None else load_scenario(scenario)
    start = time.perf_counter()
    path = simulate_drive(
        out,
        frames=frames,
        preset=preset,
        seed=seed,
        unit_seed=unit_seed,
        day=day,
        frame_interval_s=interval,
        raw=raw,
        overwrite=overwrite,
        spectrometer_tile=sc.spectrometer_tile,
        attitude_std_deg=sc.attitude_std_deg,
        tile_shade_fraction=sc.tile_shade_fraction,
    )
    typer.echo(f"wrote {frames} drive frames ({preset}, seed {seed}) to {path} in {time.perf_counter() - start:.1f} s")


def run_testbed(
    out: Annotated[Path, typer.Argument(help="Dataset folder to write (drive layout plus TESTBED/).")],
    preset: Annotated[
        str, typer.Option(callback=_opt.PRESETS, help="Size: tiny, demo or paper (binning 8, 4, 1).")
    ] = "demo",
    seed: Annotated[int, typer.Option(min=0, help="Seed of poses, probe readings, clouds and noise.")] = 0,
    unit_seed: Annotated[
        int, typer.Option("--unit-seed", min=0, help="Camera/spectrometer unit (use the campaign's).")
    ] = 0,
    captures: Annotated[int, typer.Option("--captures", min=1, help="Images of the bed (paper: 3).")] = 3,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Write into a non-empty folder.")] = False,
) -> None:
    """Simulate the soil-moisture testbed: 3×3 sand boxes from dry (box 9) to 48.1 % (box 1), probes, masks."""
    from hyperdrive._extras import require_extra

    require_extra("sim")  # pvlib: one line naming the extra, before anything is written
    from hyperdrive.simulation.testbed import simulate_testbed

    start = time.perf_counter()
    path = simulate_testbed(out, preset=preset, seed=seed, unit_seed=unit_seed, captures=captures, overwrite=overwrite)
    typer.echo(
        f"wrote {captures} testbed captures of 9 boxes (0–48.1 % moisture, {preset}, seed {seed}) to {path} "
        f"in {time.perf_counter() - start:.1f} s"
    )


def add_commands(group: typer.Typer) -> None:
    """Add the scene commands to the ``simulate`` group."""
    group.command("drive")(run_drive)
    group.command("testbed")(run_testbed)
