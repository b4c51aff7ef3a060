"""``hyperdrive campaign build | info | merge`` (thin: parse, call the library, print)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

campaign_app = typer.Typer(help="Calibration campaign stores from a lab's recordings.", no_args_is_help=True)


@campaign_app.command("build")
def build(
    sources: Annotated[list[Path], typer.Argument(help="ROS 1/2 bags, dataset folders, raw-frame folders.")],
    camera: Annotated[str, typer.Option("--camera", help="vnir or swir.")],
    out: Annotated[Path, typer.Option("--out", help="Campaign store (zarr) to write.")],
    dark: Annotated[list[Path] | None, typer.Option("--dark", help="Recording of capped darks (repeatable).")] = None,
    append: Annotated[bool, typer.Option("--append", help="Add to an existing store of the same camera.")] = False,
    max_skew_s: Annotated[float, typer.Option("--max-skew-s", help="Largest camera–spectrometer skew, in s.")] = 1.0,
    min_interval_s: Annotated[
        float | None, typer.Option("--min-interval-s", help="Keep at most one sample per interval, in s.")
    ] = None,
    report: Annotated[Path | None, typer.Option("--report", help="Write the build report as JSON.")] = None,
    camera_integration_time_ms: Annotated[
        float | None,
        typer.Option(
            "--camera-integration-time-ms", help="Camera exposure in ms where the source does not record it (bags)."
        ),
    ] = None,
    binning: Annotated[int, typer.Option("--binning", help="Spatial block-mean binning of every cube.")] = 1,
    site_latitude: Annotated[
        float | None, typer.Option("--site-latitude", help="Site latitude in deg north (with --site-longitude).")
    ] = None,
    site_longitude: Annotated[
        float | None, typer.Option("--site-longitude", help="Site longitude in deg east.")
    ] = None,
    site_altitude_m: Annotated[float | None, typer.Option("--site-altitude-m", help="Site height in m.")] = None,
    panel_sky_view: Annotated[
        float | None,
        typer.Option(
            "--panel-sky-view",
            help="Sky view of the white panel under the sensor head, 1 − A/(π d²) (the paper's head: 0.98).",
        ),
    ] = None,
) -> None:
    """Build a campaign store: pair cubes with spectra, keep darks, reject faulty samples (reasons reported)."""
    from hyperdrive.errors import ConfigurationError
    from hyperdrive.io.campaign_build import build_campaign

    if (site_latitude is None) != (site_longitude is None) or (site_altitude_m is not None and site_latitude is None):
        raise ConfigurationError("give --site-latitude and --site-longitude together (and --site-altitude-m with them)")
    site = None
    if site_latitude is not None and site_longitude is not None:
        site = (
            (site_latitude, site_longitude)
            if site_altitude_m is None
            else (site_latitude, site_longitude, site_altitude_m)
        )

    rep = build_campaign(
        sources,
        camera=camera,
        out=out,
        dark_sources=dark or (),
        append=append,
        max_skew_s=max_skew_s,
        min_interval_s=min_interval_s,
        report=report,
        camera_integration_time_ms=camera_integration_time_ms,
        binning=binning,
        site=site,
        panel_sky_view=panel_sky_view,
    )
    typer.echo(rep.summary())


@campaign_app.command("info")
def info(
    campaign: Annotated[Path, typer.Argument(help="Campaign store.")],
    plot: Annotated[Path | None, typer.Option("--plot", help="PNG of the coverage over the day, per day.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Samples per day and hour, integration times, temperatures, irradiance, darks, rejections."""
    from hyperdrive.io.campaign_tools import campaign_info, format_info, plot_coverage

    if plot is not None:
        from hyperdrive._extras import require_extra

        require_extra("report")  # matplotlib: refused before the summary is printed
    summary = campaign_info(campaign)
    typer.echo(json.dumps(summary, indent=1) if as_json else format_info(summary))
    if plot is not None:
        typer.echo(f"wrote {plot_coverage(campaign, plot)}")


@campaign_app.command("merge")
def merge(
    a: Annotated[Path, typer.Argument(help="First store.")],
    b: Annotated[Path, typer.Argument(help="Second store (samples already in A are skipped).")],
    out: Annotated[Path, typer.Option("--out", help="Merged store to write.")],
) -> None:
    """Merge two stores of one camera (samples keyed by provenance, time order)."""
    from hyperdrive.io.campaign_tools import merge_campaigns

    c = merge_campaigns(a, b, out)
    typer.echo(f"wrote {c.path}: {c.n_samples} samples")


def register(app: typer.Typer) -> None:
    """Add the ``campaign`` command group to ``app``."""
    app.add_typer(campaign_app, name="campaign")
