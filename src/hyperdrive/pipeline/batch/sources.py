"""Inputs of ``hyperdrive calibrate``: dataset folders, ROS bags, one cube + spectrum.

Each source is a context manager that yields :class:`~hyperdrive.io.pairing.CameraItem` s (frames
paired with their spectra, arrays loaded on demand) and sets ``total`` for the progress bar;
:data:`SOURCES` maps the kind that :func:`detect_source` returns to its class.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.errors import ConfigurationError, FileFormatError, InputError
from hyperdrive.io.cubefile import cube_format, read_cube_record, read_npy
from hyperdrive.io.dataset import camera_items, is_dataset, open_dataset
from hyperdrive.io.errors import FrameError
from hyperdrive.io.pairing import CameraItem, TopicHints, classify_spectrum, split_combined
from hyperdrive.io.rosbag import BagReader, bag_camera_items
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.spectrometer import PAIRINGS

__all__ = ["SOURCES", "Source", "detect_source", "frame_saturation"]


class Source:
    """Context manager yielding the input's :class:`CameraItem` s; ``total`` for the progress bar."""

    total: int | None = None

    def __init__(
        self, path: Any, *, max_skew_s: float, models: dict[str, Any], hints: TopicHints | None, **kw: Any
    ) -> None:
        self.path = path
        self.max_skew_s = max_skew_s
        self.models = models
        self.hints = hints
        self.options = kw
        self.warnings: list[str] = []

    def __enter__(self) -> Iterator[CameraItem]:
        raise NotImplementedError

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        return None


class _DatasetSource(Source):
    def __enter__(self) -> Iterator[CameraItem]:
        dataset = open_dataset(self.path)
        self.total = sum(len(f.cameras) for f in dataset)
        return camera_items(dataset, max_skew_s=self.max_skew_s)


class _BagSource(Source):
    def __enter__(self) -> Iterator[CameraItem]:
        self.bag = BagReader(self.path, hints=self.hints)
        self.bag.open()
        self.total = self.bag.count_cubes()
        if self.bag.ignored_topics:
            self.warnings.append(f"{self.path}: ignored topics of other types: {sorted(self.bag.ignored_topics)}")
        return bag_camera_items(self.bag, max_skew_s=self.max_skew_s, imu_topic=self.options.get("imu_topic"))

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.bag.close()


class _SingleSource(Source):
    """One cube (any :data:`~hyperdrive.io.cubefile.CUBE_FORMATS` file) + one spectrum (``.npy``).

    The camera follows from the cube's size; a ``.npz``/``.hdr`` cube must hold counts (what
    ``hyperdrive demosaic`` writes), not reflectance. Its metadata's ``saturation_value`` (the raw
    frame's sidecar, recorded by ``demosaic``) is where this frame saturates.
    """

    def __enter__(self) -> Iterator[CameraItem]:
        cube_path, spec_path = Path(self.options["cube"]), Path(self.options["spectrum"])
        data, saturation = self._read_cube(cube_path)
        candidates = [
            c for c, m in self.models.items() if m is not None and data.size == int(np.prod(m.cube_shape))
        ] or [c for c in ("vnir", "swir") if data.ndim == 3 and data.shape[-1] == load_camera(c).n_bands]
        if not candidates:
            raise FrameError(
                f"{cube_path}: cube of shape {data.shape} fits no given white model "
                f"({ {c: tuple(m.cube_shape) for c, m in self.models.items() if m is not None} })"
            )
        camera = candidates[0]
        shape = tuple(self.models[camera].cube_shape) if self.models.get(camera) is not None else data.shape
        counts = read_npy(spec_path, "spectrum").astype(np.float64).reshape(-1)
        kind = classify_spectrum(counts.size)
        if kind == "combined":
            counts = split_combined(counts)[PAIRINGS[camera]]
        elif kind != PAIRINGS[camera]:
            raise FrameError(
                f"{spec_path}: spectrum has {counts.size} values; the {camera} camera needs a {PAIRINGS[camera]} "
                "spectrum (256 VIS-NIR, 128 NIR or 384 combined counts)"
            )
        cube = data.reshape(shape) if data.size == int(np.prod(shape)) else data
        self.total = 1
        item = CameraItem(
            frame=cube_path.stem,
            camera=camera,
            timestamp_ns=None,
            load_cube=lambda: np.asarray(cube, dtype=np.float32),
            load_spectrum=lambda: counts,
            spectrum_source=str(spec_path),
            fwhm_nm=load_camera(camera).fwhm_nm,
            saturation_count=saturation,
        )
        return iter([item])

    @staticmethod
    def _read_cube(path: Path) -> tuple[NDArray[Any], float | None]:
        """The cube and the frame's own saturation count (None where the file does not record one)."""
        try:
            fmt = cube_format(path)
        except FileFormatError as exc:
            raise ConfigurationError(f"--cube {exc}") from None
        if not fmt.labelled:  # a plain array: any shape whose size fits a model
            return read_npy(path, "cube"), None
        record = read_cube_record(path)
        if record.units not in ("counts", "unknown"):
            raise FrameError(
                f"{path}: cube holds {record.units!r}, not camera counts; calibrate the raw (demosaicked) cube"
            )
        return record.cube, frame_saturation(record.metadata.get("saturation_value"), str(path))


def frame_saturation(value: Any, source: str) -> float | None:
    """A frame's recorded saturation count [counts], checked: None when absent, else a finite count > 0."""
    if value is None:
        return None
    try:
        count = float(value)
    except (TypeError, ValueError):
        count = float("nan")
    if isinstance(value, bool) or not (np.isfinite(count) and count > 0):
        raise FrameError(f"{source}: saturation_value={value!r} is not a finite count > 0; fix or remove it")
    return count


#: input kind → source
SOURCES: dict[str, type[Source]] = {"dataset": _DatasetSource, "bag": _BagSource, "single": _SingleSource}


def detect_source(path: str | Path | None, *, cube: Any = None, spectrum: Any = None) -> str:
    """``"single"`` (cube + spectrum), ``"dataset"`` (folder with VNIR_RAW/SWIR_RAW) or ``"bag"``."""
    if cube is not None or spectrum is not None:
        if cube is None or spectrum is None:
            raise ConfigurationError("a single-frame run needs both --cube CUBE.npy and --spectrum SPECTRUM.npy")
        if path is not None:
            raise ConfigurationError("pass either INPUT or --cube/--spectrum, not both")
        return "single"
    if path is None:
        raise ConfigurationError("no input: pass a dataset folder, a bag, or --cube and --spectrum")
    p = Path(path)
    if is_dataset(p):
        return "dataset"
    if (p.is_file() and p.suffix == ".bag") or (p.is_dir() and (p / "metadata.yaml").is_file()):
        return "bag"
    raise InputError(
        f"{p}: not a dataset folder (VNIR_RAW/SWIR_RAW), a ROS 1 .bag or a ROS 2 bag folder (metadata.yaml)"
    )
