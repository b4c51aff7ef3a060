"""``hyperdrive simulate ...`` commands (campaign here; drive and testbed in simulate_scenes)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import typer

from hyperdrive.cli import _options as _opt

simulate_app = typer.Typer(
    help="Physics-based simulated data: campaigns, field drives, soil testbed.", no_args_is_help=True
)


@simulate_app.command("campaign")
def campaign(
    out: Annotated[Path, typer.Argument(help="Zarr store to write.")],
    camera: Annotated[
        str, typer.Option(callback=_opt.CAMERAS, help="Camera: vnir or swir (spectrometer paired automatically).")
    ] = "vnir",
    preset: Annotated[str, typer.Option(callback=_opt.PRESETS, help="Size: tiny, demo or paper.")] = "demo",
    seed: Annotated[
        int, typer.Option(min=0, help="Seed of times, clouds and noise (same seed → identical store).")
    ] = 0,
    unit_seed: Annotated[
        int, typer.Option("--unit-seed", min=0, help="Camera/spectrometer unit (fixed patterns).")
    ] = 0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing store.")] = False,
    scenario: Annotated[
        Path | None, typer.Option("--scenario", help="JSON of physical settings (panel and tile geometry).")
    ] = None,
) -> None:
    """Simulate a calibration campaign (camera + spectrometer on white references) with ground truth."""
    from hyperdrive._extras import require_extra

    require_extra("sim")  # pvlib: one line naming the extra, before anything is written
    from hyperdrive.simulation.campaign import campaign_summary, simulate_campaign
    from hyperdrive.simulation.scenario import default_scenario, load_scenario

    sc = default_scenario() if scenario is None else load_scenario(scenario)
    start = time.perf_counter()
    path = simulate_campaign(
        out, camera=camera, preset=preset, seed=seed, unit_seed=unit_seed, overwrite=overwrite,
        camera_target=sc.camera_target, spectrometer_tile=sc.spectrometer_tile,
    )  # fmt: skip
    typer.echo(campaign_summary(path, time.perf_counter() - start))


@simulate_app.command("campaign-recording")
def campaign_recording(
    out: Annotated[Path, typer.Argument(help="Folder to write (one recording per day, darks, truth.json).")],
    camera: Annotated[str, typer.Option(help="Camera: vnir or swir.")] = "vnir",
    format: Annotated[str, typer.Option("--format", help="ros1, ros2, ros2-mcap, dataset or raw.")] = "ros1",
    preset: Annotated[str, typer.Option(help="Size: tiny, demo or paper.")] = "tiny",
    seed: Annotated[int, typer.Option(help="Seed (same as 'simulate campaign' → same good samples).")] = 0,
    unit_seed: Annotated[int, typer.Option("--unit-seed", help="Camera/spectrometer unit (fixed patterns).")] = 0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing folder.")] = False,
) -> None:
    """Simulate what the robot records during a campaign, with known faults (truth.json)."""
    from hyperdrive._extras import require_extra

    require_extra("sim")  # pvlib: one line naming the extra, before anything is written
    from hyperdrive.simulation.campaign_recording import simulate_campaign_recording

    start = time.perf_counter()
    path = simulate_campaign_recording(
        out, camera=camera, format=format, preset=preset, seed=seed, unit_seed=unit_seed, overwrite=overwrite
    )
    truth = json.loads((path / "truth.json").read_text(encoding="utf-8"))
    typer.echo(
        f"wrote {path}: {len(truth['recordings'])} recordings + darks, {truth['n_good']} good samples, "
        f"{len(truth['faults'])} faulty frames in {time.perf_counter() - start:.1f} s"
    )


def register(app: typer.Typer) -> None:
    """Add the ``simulate`` command group to ``app``."""
    from hyperdrive.cli import simulate_scenes

    simulate_scenes.add_commands(simulate_app)
    app.add_typer(simulate_app, name="simulate")
