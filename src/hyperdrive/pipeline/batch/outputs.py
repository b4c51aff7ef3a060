"""Outputs of ``hyperdrive calibrate``: reflectance cube files and the optional reflectance bag.

Cube files: :data:`FORMATS` maps each format of :data:`hyperdrive.io.cubefile.CUBE_FORMATS` (``npz``,
``envi``, ``zarr``, ``npy``) to a writer (``<CAMERA>_REFLECTANCE/<frame>`` + suffix). The bag (``--bag-out``) is written once at the end of a run from the outputs the
manifest lists as done (skipped frames of an earlier run included), in time order: every cube as
a ``hyper_drive/DataCube`` message stamped with the input timestamp (header and bag time) on
:func:`reflectance_topic` — ``/ximea/reflectance`` and ``/imec/reflectance`` for the robot's
topics. It goes to a temporary path beside the target and is renamed onto it when complete.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import TEMP_MARK, naming_disk_full, sweep_stale_temps, temp_prefix
from hyperdrive.errors import ConfigurationError
from hyperdrive.io.cubefile import CUBE_FORMATS, CUBE_SUFFIXES, cube_output_files, read_cube_record, write_cube
from hyperdrive.io.npzio import CubeRecord
from hyperdrive.io.pairing import TopicHints
from hyperdrive.io.rosbag import BAG_FORMATS, write_cube_bag

__all__ = [
    "FORMATS",
    "output_files",
    "output_target",
    "reflectance_topic",
    "remove_other_outputs",
    "write_reflectance_bag",
]


def output_target(out_dir: Path, frame: str, camera: str) -> Path:
    """``<out>/<CAMERA>_REFLECTANCE/<frame>``: the path, without suffix, a :data:`FORMATS` writer gets."""
    return out_dir / f"{camera.upper()}_REFLECTANCE" / frame


def output_files(out_dir: Path, frame: str, camera: str) -> set[Path]:
    """Every path a :data:`FORMATS` writer may write for one frame and camera (cube, ENVI image, mask, zarr store)."""
    target = output_target(out_dir, frame, camera)
    return cube_output_files(target.with_suffix(""))


def remove_other_outputs(out_dir: Path, frame: str, camera: str, written: list[Path]) -> tuple[list[Path], list[str]]:
    """Remove what an earlier run wrote for this frame and camera that this write did not (another
    ``--format``, or an ENVI mask this write did not need), so the folder holds one cube per frame.

    Only the paths :func:`output_files` names for the frame are touched. Returns the removed paths
    (a zarr store counts as one) and one line per path that could not be removed (it is left).
    """
    keep = {Path(p) for p in written}
    removed: list[Path] = []
    failed: list[str] = []
    for path in sorted(output_files(out_dir, frame, camera)):
        if path in keep or any(path in q.parents for q in keep) or not os.path.lexists(path):
            continue
        try:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
        except OSError as exc:
            failed.append(f"{path}: an earlier run's cube in another format could not be removed ({exc.strerror})")
            continue
        removed.append(path)
    return removed, failed


def _writer(name: str) -> Callable[[Path, CubeRecord], list[Path]]:
    suffix = CUBE_FORMATS[name].suffix

    def write(path: Path, record: CubeRecord) -> list[Path]:
        written = write_cube(path.with_suffix(suffix), record)
        if name == "zarr":  # the manifest records (and verifies) files: those of the store
            return sorted(q for q in written[0].rglob("*") if q.is_file())
        return written

    return write


#: output format → writer(path without suffix, record) → written files
FORMATS: dict[str, Callable[[Path, CubeRecord], list[Path]]] = {name: _writer(name) for name in CUBE_FORMATS}


def reflectance_topic(camera: str, source_topic: str | None, hints: TopicHints | None = None) -> str:
    """Topic of a camera's reflectance cubes in the output bag.

    ``/<namespace>/reflectance`` of the input topic when that topic is hinted as this camera's
    (``/ximea/cube_data`` → ``/ximea/reflectance``), else the camera's first hinted namespace.

    Examples
    --------
    >>> reflectance_topic("swir", "/imec/data_cube")
    '/imec/reflectance'
    >>> reflectance_topic("vnir", None)
    '/ximea/reflectance'
    """
    hints = hints or TopicHints()
    if source_topic and hints.camera_for(source_topic) == camera:
        return "/" + source_topic.strip("/").split("/")[0] + "/reflectance"
    return "/" + hints.cameras[camera][0].strip("/").split("/")[0] + "/reflectance"


def _done_cubes(manifest: dict[str, Any], out_dir: Path, warnings: list[str]) -> list[tuple[int, str, dict[str, Any]]]:
    entries = []
    for frame, slot in manifest.get("frames", {}).items():
        for camera, entry in slot.get("cameras", {}).items():
            if entry.get("status") != "done":
                continue
            if entry.get("timestamp_ns") is None:
                warnings.append(f"frame {frame}: {camera} has no timestamp; not written to the bag")
                continue
            entries.append((int(entry["timestamp_ns"]), camera, entry))
    entries.sort(key=lambda e: (e[0], e[1]))
    return entries


def _read_output(out_dir: Path, entry: dict[str, Any], camera: str) -> CubeRecord:
    for rec in entry["outputs"]:
        path = out_dir / rec["path"]
        store = next((q for q in path.parents if q.suffix == ".zarr"), path)  # a zarr store's files
        if store.suffix in CUBE_SUFFIXES:  # the cube comes first, its mask (ENVI) after
            return read_cube_record(store, default_camera=camera)
    raise ConfigurationError(f"frame {entry.get('frame')}: no cube file among its outputs {entry['outputs']}")


def write_reflectance_bag(
    path: str | Path,
    manifest: dict[str, Any],
    out_dir: str | Path,
    *,
    format: str = "ros1",
    hints: TopicHints | None = None,
) -> tuple[int, list[str]]:
    """Write every done reflectance cube of a run to a new bag (replacing ``path`` when complete).

    Parameters
    ----------
    path : str or Path
        ``.bag`` file (``ros1``) or ROS 2 bag folder (``rosbag2`` / ``ros2-sqlite3`` / ``ros2-mcap``).
    manifest : dict
        The run's manifest data (``frames`` → ``cameras`` → records with ``outputs``).
    out_dir : str or Path
        The run's output folder (record paths are relative to it).
    format : str
        A key of :data:`hyperdrive.io.rosbag.BAG_FORMATS`.
    hints : TopicHints, optional
        Topic hints that name the output topics (:func:`reflectance_topic`).

    Returns
    -------
    (int, list of str)
        Cubes written and warnings (cubes without a timestamp are left out).
    """
    if format not in BAG_FORMATS:
        raise ConfigurationError(f"unknown bag format {format!r}; choose one of {sorted(BAG_FORMATS)}")
    target, root = Path(path), Path(out_dir)
    warnings: list[str] = []
    entries = _done_cubes(manifest, root, warnings)

    def cubes() -> Iterator[tuple[str, int, NDArray[np.floating], NDArray[np.floating], NDArray[np.floating] | None]]:
        for t_ns, camera, entry in entries:
            record = _read_output(root, entry, camera)
            topic = reflectance_topic(camera, entry.get("source_topic"), hints)
            yield topic, t_ns, record.cube, record.wavelength_nm, record.fwhm_nm

    target.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_temps(target.parent)
    with naming_disk_full(target):
        staging = Path(tempfile.mkdtemp(prefix=temp_prefix(target.name), suffix=TEMP_MARK, dir=target.parent))
    try:
        with naming_disk_full(target):
            written = write_cube_bag(staging / target.name, cubes(), format=format)
        if target.is_dir():
            shutil.rmtree(target)
        os.replace(written, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return len(entries), warnings
