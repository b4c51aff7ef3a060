"""Writers of one simulated campaign recording per format (see :mod:`.campaign_recording`)."""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.io.campaign_store import sample_key
from hyperdrive.io.messages import MULTIPLE_DATACUBES, cube_message, spectrum_message
from hyperdrive.io.rawframe import header_for, write_raw_frame
from hyperdrive.io.rosbag import BagWriter
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.mosaic import mosaic
from hyperdrive.sensors.spectrometer import PAIRINGS, load_spectrometer

if TYPE_CHECKING:
    from hyperdrive.simulation.campaign_recording import _Frame

__all__ = ["WRITERS"]

CAMERA_TOPICS = {"vnir": "/ximea/cube", "swir": "/imec/cube"}
SPECTRUM_TOPICS = {"vis-nir": "/ibsen_vnir/spectral_data", "nir": "/ibsen_nir/spectral_data"}
#: driver latency between exposure and bag log time [ns]
_LATENCY_NS = 20_000_000
Written = tuple[Path, list[tuple[str, str]]]


def _combined(camera: str, reading: NDArray[np.float32]) -> NDArray[np.float32]:
    other = np.zeros(128 if camera == "vnir" else 256, np.float32)
    return np.concatenate([reading, other] if camera == "vnir" else [other, reading]).astype(np.float32)


def _bag(fmt: str, root: Path, name: str, frames: list[_Frame], *, camera: str, binning: int) -> Written:
    bag_format, cube_dtype = {
        "ros1": ("ros1", "int16"),
        "ros2": ("ros2-sqlite3", "float32"),
        "ros2-mcap": ("ros2-mcap", "float32"),
    }[fmt]
    path = root / (f"{name}.bag" if fmt == "ros1" else name)
    model = load_camera(camera)
    spec_name = PAIRINGS[camera]
    spec_wl = load_spectrometer(spec_name).wavelength_nm
    cam_topic = CAMERA_TOPICS[camera]
    spec_topic = "/combined_spectra" if fmt == "ros2" else SPECTRUM_TOPICS[spec_name]
    faults: list[tuple[str, str]] = []
    with BagWriter(path, format=bag_format, cube_dtype=cube_dtype) as w:
        for f in frames:
            stamp = f.time_ns if f.fault != "duplicate" else f.time_ns - 90_000_000_000
            log = f.time_ns + _LATENCY_NS
            msg = cube_message(
                f.cube.astype(np.float32),
                timestamp_ns=stamp,
                wavelength_nm=model.wavelength_nm,
                flavour=w.flavour,
                cube_dtype=cube_dtype,
            )
            entry = cam_topic
            if fmt == "ros2-mcap":
                image = w.store.types["sensor_msgs/msg/Image"](
                    header=msg.header,
                    height=0,
                    width=0,
                    encoding="",
                    is_bigendian=0,
                    step=0,
                    data=np.zeros(0, np.uint8),
                )
                msg = w.store.types[MULTIPLE_DATACUBES](cubes=[msg], im=image)
                entry = f"{cam_topic}[0]"
            data = w.serialize(msg)
            if f.fault == "truncated":
                data = data[: len(data) // 2]
                entry = cam_topic
            w.write_serialized(cam_topic, msg.__msgtype__, data, log)
            if f.fault is not None:
                faults.append((sample_key(str(path), entry, log), f.fault))
            if f.fault == "duplicate":
                continue
            counts = _combined(camera, f.spectrum) if fmt == "ros2" else f.spectrum
            wl = np.zeros(0) if fmt == "ros2" else spec_wl
            smsg = spectrum_message(
                counts,
                timestamp_ns=f.spectrum_time_ns,
                wavelength_nm=wl,
                integration_time_ms=f.t_spec,
                flavour=w.flavour,
                temperature_c=f.temperature_c,
            )
            w.write(spec_topic, smsg, f.spectrum_time_ns + 5_000_000)
    return path, faults


def _truncate(path: Path) -> None:
    size = os.path.getsize(path)
    with path.open("r+b") as fh:
        fh.truncate(size // 2)


def _dataset(root: Path, name: str, frames: list[_Frame], *, camera: str, binning: int) -> Written:
    folder = root / name
    cam_dir = "VNIR_RAW" if camera == "vnir" else "SWIR_RAW"
    for sub in (cam_dir, "SOLAR_SPECTRA", "METADATA"):
        (folder / sub).mkdir(parents=True)
    spec_key = "vis_nir_integration_time_ms" if camera == "vnir" else "nir_integration_time_ms"
    faults: list[tuple[str, str]] = []
    for k, f in enumerate(frames):
        stem = f"{name}_{k:04d}"
        np.save(folder / cam_dir / f"{stem}.npy", f.cube)
        np.save(folder / "SOLAR_SPECTRA" / f"{stem}.npy", _combined(camera, f.spectrum))
        meta = {
            "timestamp_ns": f.time_ns,
            "spectrometer_timestamp_ns": f.spectrum_time_ns,
            f"{camera}_shape": list(f.cube.shape),
            f"{camera}_integration_time_ms": f.t_cam,
            spec_key: f.t_spec,
            f"{camera}_temperature_c": f.temperature_c,
            "spectrometer_temperature_c": f.temperature_c,
        }
        (folder / "METADATA" / f"{stem}.json").write_text(json.dumps(meta), encoding="utf-8")
        if f.fault == "truncated":
            _truncate(folder / cam_dir / f"{stem}.npy")
        if f.fault is not None:
            faults.append((sample_key(str(folder), f"{cam_dir}/{stem}.npy", f.time_ns), f.fault))
    return folder, faults


def _raw_frame(cube: NDArray[np.uint16], camera: str, binning: int) -> NDArray[np.uint16]:
    """A sensor frame whose demosaic (border 1) binned by ``binning`` gives back ``cube``."""
    m = load_camera(camera)
    grid_rows, grid_cols = m.mosaic_grid_shape
    up = np.repeat(np.repeat(cube, binning, axis=0), binning, axis=1)
    full = np.empty((grid_rows, grid_cols, m.n_mosaic), np.float32)
    region = np.pad(up, ((1, grid_rows - 1 - up.shape[0]), (1, grid_cols - 1 - up.shape[1]), (0, 0)), mode="edge")
    full[:] = float(np.median(cube))
    full[..., m.band_indices] = region
    return np.asarray(mosaic(full, m, dtype=np.uint16))


def _raw(root: Path, name: str, frames: list[_Frame], *, camera: str, binning: int) -> Written:
    folder = root / name
    folder.mkdir(parents=True)
    sat = float(load_camera(camera).saturation_value)
    faults: list[tuple[str, str]] = []
    rows: list[list[Any]] = []
    for k, f in enumerate(frames):
        stem = f"{name}_{k:04d}"
        pixels = _raw_frame(f.cube, camera, binning)
        header = header_for(
            pixels,
            integration_time_ms=f.t_cam,
            timestamp_ns=f.time_ns,
            saturation_value=sat,
            temperature_c=f.temperature_c,
        )
        header = replace(header, properties={"analog gain": "1.0"})
        raw_path, _ = write_raw_frame(folder / stem, pixels, header)
        if f.fault == "truncated":
            _truncate(raw_path)
        if f.fault is not None:
            faults.append((sample_key(str(folder), f"{stem}.raw", f.time_ns), f.fault))
        if f.fault != "duplicate":
            rows.append([f.spectrum_time_ns, f.t_spec, f.temperature_c, PAIRINGS[camera], *f.spectrum.tolist()])
    if name == "darks":
        table = np.zeros(
            len(rows),
            dtype=[
                ("timestamp_ns", "<i8"),
                ("integration_time_ms", "<f8"),
                ("temperature_c", "<f8"),
                ("counts", "<f8", (len(rows[0]) - 4,)),
            ],
        )
        for i, r in enumerate(rows):
            table[i] = (r[0], r[1], r[2], np.asarray(r[4:]))
        np.save(folder / "spectra.npy", table)
    else:
        with (folder / "spectra.csv").open("w", newline="", encoding="utf-8") as fh:
            out = csv.writer(fh)
            out.writerow(
                [
                    "timestamp_ns",
                    "integration_time_ms",
                    "temperature_c",
                    "spectrometer",
                    *(f"count_{i}" for i in range(len(rows[0]) - 4)),
                ]
            )
            out.writerows(rows)
    return folder, faults


def _bag_writer(fmt: str) -> Callable[..., Written]:
    return lambda root, name, frames, **kw: _bag(fmt, root, name, frames, **kw)


WRITERS: dict[str, Callable[..., Written]] = {
    "ros1": _bag_writer("ros1"),
    "ros2": _bag_writer("ros2"),
    "ros2-mcap": _bag_writer("ros2-mcap"),
    "dataset": _dataset,
    "raw": _raw,
}
