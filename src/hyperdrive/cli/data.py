"""Commands ``hyperdrive demosaic`` and ``hyperdrive calibrate`` (thin: parse, call the library, print)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hyperdrive.cli import _options as _opt
from hyperdrive.cli._options import finite
from hyperdrive.errors import FileFormatError, InputError


def demosaic_command(
    raw: Annotated[Path, typer.Argument(help="Raw frame: <stem>.raw (+ <stem>.raw.xml sidecar) or .npy")],
    camera: Annotated[str, typer.Option("--camera", help="vnir | swir | path to a vendor XML")],
    out: Annotated[Path, typer.Option("--out", help="Output cube, format by suffix: {CUBE_SUFFIXES}")],
    border: Annotated[int, typer.Option(min=0, help="Mosaic cells cropped at each edge")] = 1,
    median: Annotated[bool, typer.Option("--median/--no-median", help="3×3 median per band")] = False,
    correction: Annotated[str | None, typer.Option(help="hsi_reflectance | hsi_irradiance")] = None,
) -> None:
    """Demosaic a raw snapshot-mosaic frame into a (row, col, band) cube."""
    import numpy as np

    from hyperdrive.io.cubefile import cube_format, read_npy, write_cube
    from hyperdrive.io.errors import RawFrameError
    from hyperdrive.io.npzio import CubeRecord
    from hyperdrive.io.rawframe import read_raw_frame
    from hyperdrive.sensors.camera import load_camera
    from hyperdrive.sensors.mosaic import demosaic

    cube_format(out)  # an unknown suffix fails before the work
    cam = load_camera(camera)
    meta: dict[str, object] = {"camera": cam.name, "source": str(raw), "border": border, "median": median}
    if raw.suffix == ".npy":
        try:  # no pickles, the header checked against the file's size
            pixels = read_npy(raw, "raw frame")
        except FileFormatError as exc:
            raise RawFrameError(f"cannot read the raw frame: {exc}; or pass <stem>.raw with its sidecar") from None
        saturation = None
    else:
        frame = read_raw_frame(raw)
        pixels, saturation = frame.pixels, frame.header.saturation_value
        meta.update(
            timestamp_ns=frame.header.timestamp_ns,
            integration_time_ms=frame.header.integration_time_ms,
            saturation_value=float(saturation),  # calibrate --cube flags this frame at its own saturation
        )
    cube, mask = demosaic(
        pixels, cam, border=border, median=median, correction=correction, saturation_value=saturation, return_mask=True
    )
    if correction is None:
        wavelength, fwhm = cam.wavelength_nm, cam.fwhm_nm
    else:
        vbs = cam.correction_matrices[correction].virtual_bands
        wavelength, fwhm = np.array([v.wavelength_nm for v in vbs]), np.array([v.fwhm_nm for v in vbs])
        meta["correction"] = correction
    record = CubeRecord(cube, wavelength, fwhm, units="counts", metadata=meta, mask=mask.astype(np.uint8))
    written = write_cube(out, record)[0]
    typer.echo(f"{written}: {cube.shape[0]}×{cube.shape[1]}×{cube.shape[2]} cube, {int(mask.sum())} saturated values")


def calibrate_command(
    input_path: Annotated[Path | None, typer.Argument(metavar="INPUT", help="Dataset folder or ROS bag")] = None,
    out: Annotated[Path, typer.Option("--out", help="Output folder")] = Path("reflectance"),
    vnir_model: Annotated[Path | None, typer.Option("--vnir-model", help="VNIR white model (.npz)")] = None,
    swir_model: Annotated[Path | None, typer.Option("--swir-model", help="SWIR white model (.npz)")] = None,
    fmt: Annotated[
        str, typer.Option("--format", callback=_opt.CUBE_FORMATS, help="Cube files: {CUBE_FORMATS}")
    ] = "npz",
    max_skew_s: Annotated[
        float, typer.Option("--max-skew-s", callback=finite(0.0, unit="s"), help="Max camera–spectrum skew [s]")
    ] = 1.0,
    spectrum_tolerance: Annotated[
        float,
        typer.Option(
            "--spectrum-tolerance",
            callback=finite(0.0),
            help="Reuse the white while the model's spectrum features change less [relative L2]",
        ),
    ] = 1e-6,
    vnir_t: Annotated[
        float | None,
        typer.Option(
            "--vnir-integration-time-ms",
            callback=finite(0.0, strict=True, unit="ms"),
            help="VNIR exposure where not recorded [ms]",
        ),
    ] = None,
    swir_t: Annotated[
        float | None,
        typer.Option(
            "--swir-integration-time-ms",
            callback=finite(0.0, strict=True, unit="ms"),
            help="SWIR exposure where not recorded [ms]",
        ),
    ] = None,
    cube: Annotated[
        Path | None,
        typer.Option("--cube", help="Single counts cube ({CUBE_SUFFIXES}; e.g. from demosaic) instead of INPUT"),
    ] = None,
    spectrum: Annotated[Path | None, typer.Option("--spectrum", help="Its spectrum (.npy)")] = None,
    bag_out: Annotated[
        Path | None, typer.Option("--bag-out", help="Also write the reflectance cubes to this ROS bag")
    ] = None,
    bag_format: Annotated[
        str,
        typer.Option(
            "--bag-format", callback=_opt.BAG_FORMATS, help="ros1 (.bag) | rosbag2 (ROS 2 folder, sqlite3) | ros2-mcap"
        ),
    ] = "ros1",
    dark_scaling: Annotated[
        str,
        typer.Option(
            "--dark-scaling",
            callback=_opt.DARK_SCALINGS,
            help="paper (eq. 11: dark scales with exposure) | fixed (dark is a bias)",
        ),
    ] = "paper",
    imu_topic: Annotated[
        str | None,
        typer.Option("--imu-topic", help="Bag IMU topic (sensor_msgs/Imu) that levels the tile; default: the only one"),
    ] = None,
) -> int:
    """Calibrate recorded frames into reflectance cubes (+ manifest.json).

    Exits 2 when no frame was calibrated (all dropped or failed); the manifest says why.
    """
    from hyperdrive.pipeline.batch.run import calibrate_run

    summary = calibrate_run(
        input_path,
        out_dir=out,
        vnir_model=vnir_model,
        swir_model=swir_model,
        format=fmt,
        max_skew_s=max_skew_s,
        spectrum_tolerance=spectrum_tolerance,
        vnir_integration_time_ms=vnir_t,
        swir_integration_time_ms=swir_t,
        cube=cube,
        spectrum=spectrum,
        bag_out=bag_out,
        bag_format=bag_format,
        dark_scaling=dark_scaling,
        imu_topic=imu_topic,
    )
    if summary.done + summary.skipped == 0:  # nothing usable was written: not a success
        distinct = list(dict.fromkeys(w.split(": ", 1)[-1] for w in summary.warnings))  # one line per kind of error
        first = f"; errors: {' | '.join(distinct[:3])}" if distinct else ""
        raise InputError(f"no camera frame was calibrated ({summary}){first}")
    typer.echo(str(summary))
    for warning in summary.warnings:
        typer.echo(f"warning: {warning}", err=True)
    return 0


def register(app: typer.Typer) -> None:
    """Add ``demosaic`` and ``calibrate`` to ``app``."""
    app.command("demosaic", cls=_opt.RegistryHelp)(demosaic_command)
    app.command("calibrate", cls=_opt.RegistryHelp)(calibrate_command)
