"""Reader for the HYPER DRIVE labeled-dataset layout (published dataset and simulated drives).

Layout (``<name>`` = ``<bag name>_<index>``; any modality may be missing for a frame)::

    VNIR_RAW/<name>.npy                rows·cols·24 values (published: 215×407×24, C order) [counts]
    SWIR_RAW/<name>.npy                rows·cols·9 values (published: 168×211×9) [counts]
    RGB_RAW/<name>.jpg                 RGB image
    SEGMENTATIONS_RAW/<name>_labeled.jpg
    SOLAR_SPECTRA/<name>.npy           (384,) 256 VIS-NIR counts then 128 NIR counts [counts]
    INSTANCE_LABELS/<name>.json
    METADATA/<name>.json               optional (our extension): timestamps [ns], integration times [ms], shapes
    RAW/<name>_<camera>.raw(.xml)      optional: the raw sensor frame and its vendor sidecar, whose
                                       saturation_value is where that frame saturates [counts]

Cube shapes come from ``METADATA`` (``vnir_shape``, ``swir_shape``) when present, else the published
shapes. Frames come lazily: a :class:`DatasetFrame` holds paths and small metadata, and reads a
cube, image or spectrum only when its property is accessed.

Hostile files: only regular files are read (a FIFO or device raises instead of blocking); an
``.npy`` header must match the file's size and the expected cube shape before anything is
allocated, so reading one cube needs at most its file's size in memory (plus the float32 copy of
a non-float32 cube); METADATA files are at most :data:`MAX_METADATA_BYTES`. A METADATA field of
the wrong type (``"timestamp_ns": "abc"``) raises :class:`~hyperdrive.io.errors.FrameError` for
that frame only; :func:`camera_items` hands such a frame on with a ``load_cube`` that raises it,
so a batch run reports and skips it and calibrates the rest.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.io._guard import load_npy, npy_header, regular_file
from hyperdrive.io.errors import DatasetError, FrameError
from hyperdrive.io.pairing import CameraItem, seconds_to_ns, split_combined
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.spectrometer import PAIRINGS, load_spectrometer

__all__ = ["FOLDERS", "PUBLISHED_SHAPES", "Dataset", "DatasetFrame", "camera_items", "is_dataset", "open_dataset"]

#: modality → (folder, file suffix)
FOLDERS: dict[str, tuple[str, str]] = {
    "vnir": ("VNIR_RAW", ".npy"),
    "swir": ("SWIR_RAW", ".npy"),
    "rgb": ("RGB_RAW", ".jpg"),
    "segmentation": ("SEGMENTATIONS_RAW", "_labeled.jpg"),
    "spectra": ("SOLAR_SPECTRA", ".npy"),
    "instances": ("INSTANCE_LABELS", ".json"),
    "metadata": ("METADATA", ".json"),
}
#: camera → cube shape of the published dataset
PUBLISHED_SHAPES: dict[str, tuple[int, int, int]] = {cam: load_camera(cam).cube_shape() for cam in ("vnir", "swir")}
#: largest METADATA / INSTANCE_LABELS JSON accepted [bytes]
MAX_METADATA_BYTES = 1 << 20
#: largest cube side a METADATA shape may state [pixels or bands]
_MAX_SIDE = 65536
_NAME = re.compile(r"^(?P<bag>.+)_(?P<index>\d+)$")
#: METADATA key of each spectrometer's integration time
_SPEC_TIME_KEYS: dict[str, str] = {"vis-nir": "vis_nir_integration_time_ms", "nir": "nir_integration_time_ms"}


def _read_image(path: Path) -> NDArray[np.uint8]:
    import cv2

    regular_file(path, DatasetError, "image")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DatasetError(f"{path}: cannot decode image (corrupt or not a JPEG)")
    return np.ascontiguousarray(image[..., ::-1])


def _load_npy(path: Path, expected_size: int | None = None) -> NDArray[Any]:
    return load_npy(path, DatasetError, expected_size=expected_size)


def _meta_int(frame: DatasetFrame, key: str) -> int | None:
    value = frame.metadata.get(key)
    if value is None:
        return None
    if isinstance(value, float) and np.isfinite(value) and value == int(value):
        return int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise FrameError(
            f"{frame.metadata_path}: frame {frame.name}: METADATA {key!r} = {value!r} must be an integer [ns]"
        )
    return value


def _meta_time(frame: DatasetFrame, key: str) -> float | None:
    value = frame.metadata.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not (np.isfinite(value) and value > 0):
        raise FrameError(
            f"{frame.metadata_path}: frame {frame.name}: METADATA {key!r} = {value!r} must be a number > 0 [ms]"
        )
    return float(value)


@dataclass(frozen=True)
class DatasetFrame:
    """One frame of a dataset; arrays load on access.

    Attributes
    ----------
    name : str
        ``<bag>_<index>``.
    bag : str
    index : int
    root : Path
        Dataset folder.
    files : dict
        Modality (``FOLDERS`` keys) → existing file.
    metadata : dict
        ``METADATA/<name>.json`` content (empty when absent).
    """

    name: str
    bag: str
    index: int
    root: Path
    files: dict[str, Path] = field(repr=False)
    metadata: dict[str, Any] = field(repr=False)

    @property
    def metadata_path(self) -> Path:
        """The frame's METADATA file (may not exist)."""
        return self.files.get("metadata", self.root / FOLDERS["metadata"][0] / f"{self.name}.json")

    @property
    def timestamp_ns(self) -> int | None:
        """Camera timestamp [ns since epoch] from METADATA, None when unknown.

        Raises
        ------
        FrameError
            The METADATA value is not an integer.
        """
        return _meta_int(self, "timestamp_ns")

    @property
    def spectrometer_timestamp_ns(self) -> int | None:
        """Spectrum timestamp [ns]; the camera timestamp when METADATA does not give one."""
        value = _meta_int(self, "spectrometer_timestamp_ns")
        return self.timestamp_ns if value is None else value

    @property
    def cameras(self) -> tuple[str, ...]:
        """Cameras with a cube in this frame."""
        return tuple(c for c in ("vnir", "swir") if c in self.files)

    def cube_shape(self, camera: str) -> tuple[int, int, int]:
        """Shape of the camera's cube: METADATA ``<camera>_shape`` or the published one.

        Raises
        ------
        FrameError
            The METADATA shape is not three positive integers.
        """
        key = f"{camera}_shape"
        shape = self.metadata.get(key)
        if shape is None:
            return PUBLISHED_SHAPES[camera]
        if not (
            isinstance(shape, list)
            and len(shape) == 3
            and all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= _MAX_SIDE for v in shape)
        ):
            raise FrameError(
                f"{self.metadata_path}: frame {self.name}: METADATA {key!r} = {shape!r} must be "
                f"[rows, cols, bands], three integers in 1–{_MAX_SIDE}"
            )
        return int(shape[0]), int(shape[1]), int(shape[2])

    def cube(self, camera: str) -> NDArray[np.float32]:
        """The camera's cube (rows, cols, bands) float32 [counts].

        Raises
        ------
        FrameError
            The frame has no cube of this camera, its size fits no (rows, cols, bands) shape
            (bands ≠ 24 / 9), or its METADATA shape is malformed; the message names the file.
        DatasetError
            The file is not a regular file, or its ``.npy`` header disagrees with its size.
        """
        if camera not in self.files:
            raise FrameError(f"frame {self.name}: no {camera.upper()} cube in {self.root}")
        path = self.files[camera]
        shape = self.cube_shape(camera)
        found, _, dtype = npy_header(path, DatasetError)
        if dtype.kind not in "iuf":
            raise FrameError(f"{path}: frame {self.name}: cube dtype {dtype} is not real numbers")
        if math.prod(found) != math.prod(shape):
            bands = found[-1] if len(found) == 3 else "?"
            raise FrameError(
                f"{path}: frame {self.name}: {camera.upper()} cube has shape {found} ({bands} bands); "
                f"expected {shape} ({shape[2]} bands of the {camera} camera)"
            )
        data = _load_npy(path, math.prod(shape))
        cube = data if data.shape == shape else data.reshape(shape)
        return cube.astype(np.float32, copy=False)

    @property
    def vnir(self) -> NDArray[np.float32] | None:
        """VNIR cube [counts] or None."""
        return self.cube("vnir") if "vnir" in self.files else None

    @property
    def swir(self) -> NDArray[np.float32] | None:
        """SWIR cube [counts] or None."""
        return self.cube("swir") if "swir" in self.files else None

    @property
    def rgb(self) -> NDArray[np.uint8] | None:
        """RGB image (rows, cols, 3) uint8 or None."""
        return _read_image(self.files["rgb"]) if "rgb" in self.files else None

    @property
    def segmentation(self) -> NDArray[np.uint8] | None:
        """Segmentation image (rows, cols, 3) uint8 or None."""
        return _read_image(self.files["segmentation"]) if "segmentation" in self.files else None

    @property
    def instances(self) -> Any:
        """Parsed ``INSTANCE_LABELS`` JSON or None."""
        if "instances" not in self.files:
            return None
        return _read_json(self.files["instances"], "INSTANCE_LABELS")

    @property
    def spectra(self) -> dict[str, NDArray[np.float64]] | None:
        """Raw spectra by spectrometer (``"vis-nir"`` 256, ``"nir"`` 128) [counts], or None.

        Raises
        ------
        FrameError
            Wrong length or NaN/inf values; the message names the file.
        """
        if "spectra" not in self.files:
            return None
        path = self.files["spectra"]
        found, _, dtype = npy_header(path, DatasetError)
        if math.prod(found) != 384:
            raise FrameError(
                f"{path}: frame {self.name}: spectrum has {math.prod(found)} values, expected 384 (256 + 128)"
            )
        if dtype.kind not in "iuf":
            raise FrameError(f"{path}: frame {self.name}: spectrum dtype {dtype} is not real numbers")
        data = _load_npy(path, 384).astype(np.float64).reshape(-1)
        if data.size != 384:
            raise FrameError(f"{path}: frame {self.name}: spectrum has {data.size} values, expected 384 (256 + 128)")
        if not np.all(np.isfinite(data)):
            raise FrameError(f"{path}: frame {self.name}: spectrum holds NaN or inf")
        return split_combined(data)

    def spectrum_for(self, camera: str) -> NDArray[np.float64]:
        """The raw spectrum of the spectrometer paired with ``camera`` [counts]."""
        spectra = self.spectra
        if spectra is None:
            raise FrameError(f"frame {self.name}: no SOLAR_SPECTRA file in {self.root}")
        return spectra[PAIRINGS[camera]]

    def integration_time_ms(self, device: str) -> float | None:
        """Integration time of ``device`` (``vnir``, ``swir``, ``vis-nir``, ``nir``) [ms].

        Cameras: METADATA or None; spectrometers: METADATA or the spectrometer's default.

        Raises
        ------
        FrameError
            The METADATA value is not a number > 0.
        """
        if device in _SPEC_TIME_KEYS:
            value = _meta_time(self, _SPEC_TIME_KEYS[device])
            return float(load_spectrometer(device).default_integration_time_ms if value is None else value)
        return _meta_time(self, f"{device}_integration_time_ms")


def _read_json(path: Path, what: str) -> Any:
    regular_file(path, DatasetError, f"{what} file", max_bytes=MAX_METADATA_BYTES)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        raise DatasetError(f"{path}: cannot parse {what} JSON ({exc})") from None


class Dataset:
    """A HYPER DRIVE dataset folder: frames in (bag, index) order, ``len``, lookup by name or position."""

    def __init__(self, root: Path, frames: list[DatasetFrame]) -> None:
        self.root = root
        self._frames = frames
        self._by_name = {f.name: f for f in frames}

    def __len__(self) -> int:
        return len(self._frames)

    def __iter__(self) -> Iterator[DatasetFrame]:
        return iter(self._frames)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __getitem__(self, key: int | str) -> DatasetFrame:
        if isinstance(key, str):
            if key not in self._by_name:
                raise DatasetError(f"{self.root}: no frame named {key!r}")
            return self._by_name[key]
        return self._frames[key]

    @property
    def names(self) -> list[str]:
        """Frame names in iteration order."""
        return [f.name for f in self._frames]

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, {len(self)} frames)"


def is_dataset(path: str | Path) -> bool:
    """Whether ``path`` is a folder with a ``VNIR_RAW`` or ``SWIR_RAW`` subfolder."""
    p = Path(path)
    return p.is_dir() and any((p / FOLDERS[c][0]).is_dir() for c in ("vnir", "swir"))


def open_dataset(path: str | Path) -> Dataset:
    """Open a labeled-dataset folder (published HYPER DRIVE layout or a simulated drive).

    Parameters
    ----------
    path : str or Path
        Folder holding ``VNIR_RAW``/``SWIR_RAW``/... subfolders.

    Returns
    -------
    Dataset
        Lazy frames sorted by bag name, then index.

    Raises
    ------
    DatasetError
        Not a dataset folder, a file name not of the form ``<bag>_<index>``, or an unreadable
        METADATA file; the message names the file.

    Examples
    --------
    >>> ds = open_dataset("drive")  # doctest: +SKIP
    >>> for frame in ds:  # doctest: +SKIP
    ...     cube = frame.vnir
    """
    root = Path(path)
    if not is_dataset(root):
        raise DatasetError(f"{root}: not a HYPER DRIVE dataset folder (no VNIR_RAW or SWIR_RAW subfolder)")
    files: dict[str, dict[str, Path]] = {}
    for modality, (folder, suffix) in FOLDERS.items():
        directory = root / folder
        if not directory.is_dir():
            continue
        for file in directory.iterdir():
            if not file.name.endswith(suffix) or file.name.startswith("."):
                continue
            name = file.name[: -len(suffix)]
            if _NAME.match(name) is None:
                raise DatasetError(f"{file}: file name is not <bag>_<index>{suffix}")
            files.setdefault(name, {})[modality] = file
    frames = []
    for name, found in files.items():
        if not {"vnir", "swir"} & found.keys():
            continue  # RGB/labels without a cube: nothing to calibrate
        match = _NAME.match(name)
        assert match is not None
        metadata: dict[str, Any] = {}
        if "metadata" in found:
            metadata = _read_json(found["metadata"], "METADATA")
            if not isinstance(metadata, dict):
                raise DatasetError(f"{found['metadata']}: METADATA must be a JSON object")
            # values are checked per frame when read (FrameError): one bad frame is reported and skipped
        frames.append(DatasetFrame(name, match["bag"], int(match["index"]), root, found, metadata))
    frames.sort(key=lambda f: (f.bag, f.index))
    return Dataset(root, frames)


def camera_items(dataset: Dataset, *, max_skew_s: float = 1.0) -> Iterator[CameraItem]:
    """Camera frames of ``dataset`` with their own ``SOLAR_SPECTRA`` reading, in dataset order.

    A frame whose spectrum is missing, or recorded more than ``max_skew_s`` [s] from the camera
    (METADATA timestamps), comes with ``dropped_reason`` set. A frame whose METADATA has a field
    of the wrong type comes with loaders that raise its :class:`FrameError`.
    """
    limit_ns = seconds_to_ns(max_skew_s)
    for frame in dataset:
        try:
            t_cam, t_spec = frame.timestamp_ns, frame.spectrometer_timestamp_ns
            times = {c: frame.integration_time_ms(c) for c in frame.cameras}
            times.update({PAIRINGS[c]: frame.integration_time_ms(PAIRINGS[c]) for c in frame.cameras})
        except FrameError as exc:
            # one frame's bad METADATA: hand it on failing, so a batch run reports it and carries on
            for camera in frame.cameras:
                yield CameraItem(frame.name, camera, None, partial(_raise, exc), partial(_raise, exc))
            continue
        skew = None if t_cam is None or t_spec is None else abs(t_cam - t_spec)
        reason = None
        if "spectra" not in frame.files:
            reason = f"no SOLAR_SPECTRA/{frame.name}.npy"
        elif skew is not None and skew > limit_ns:
            reason = f"spectrum {skew / 1e9:.3f} s from the camera frame (max skew {max_skew_s} s)"
        for camera in frame.cameras:
            spectrometer = PAIRINGS[camera]
            try:
                saturation = _sidecar_saturation(frame, camera)
            except FrameError as exc:  # this camera's sidecar is bad: this camera's frame fails, not the other
                yield CameraItem(frame.name, camera, t_cam, partial(_raise, exc), partial(_raise, exc))
                continue
            yield CameraItem(
                frame=frame.name,
                camera=camera,
                timestamp_ns=t_cam,
                load_cube=partial(frame.cube, camera),
                load_spectrum=partial(frame.spectrum_for, camera),
                spectrum_source=str(frame.files.get("spectra", "")),
                spectrum_timestamp_ns=t_spec,
                skew_ns=skew,
                spectrometer_integration_time_ms=times[spectrometer],
                camera_integration_time_ms=times[camera],
                fwhm_nm=load_camera(camera).fwhm_nm,
                dropped_reason=reason,
                camera_temperature_c=_temperature(frame.metadata),
                spectrometer_temperature_c=_temperature(frame.metadata, "spectrometer_temperature_c"),
                attitude_deg=_attitude(frame.metadata),
                saturation_count=saturation,
            )


def _sidecar_saturation(frame: DatasetFrame, camera: str) -> float | None:
    """``saturation_value`` of the frame's own raw sidecar ``RAW/<name>_<camera>.raw.xml`` [counts]; None without one."""
    from hyperdrive.io.errors import RawFrameError
    from hyperdrive.io.rawframe import read_raw_header

    xml = frame.root / "RAW" / f"{frame.name}_{camera}.raw.xml"
    if not xml.exists() and not xml.is_symlink():
        return None
    try:
        return float(read_raw_header(xml).saturation_value)
    except RawFrameError as exc:
        raise FrameError(f"frame {frame.name}: {exc}") from None


def _temperature(metadata: dict[str, Any], key: str = "temperature_c") -> float | None:
    """A METADATA temperature [°C] (``key``, else ``temperature_c``), None when absent or not a finite number."""
    value = metadata.get(key, metadata.get("temperature_c"))
    try:
        t = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return t if np.isfinite(t) else None


def _attitude(metadata: dict[str, Any]) -> tuple[float, float, float] | None:
    """METADATA ``pitch_deg``, ``roll_deg``, ``heading_deg`` [deg]; None unless all three are finite numbers."""
    try:
        values = tuple(float(metadata[k]) for k in ("pitch_deg", "roll_deg", "heading_deg"))
    except (KeyError, TypeError, ValueError):
        return None
    return (values[0], values[1], values[2]) if all(np.isfinite(v) for v in values) else None


def _raise(exc: FrameError) -> NDArray[Any]:
    raise exc
