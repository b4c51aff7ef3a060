"""Recordings a calibration campaign is built from: camera frames and spectrometer readings.

Four kinds of *source* are read, each into :class:`RecordedCube` and :class:`RecordedSpectrum`
records carrying their provenance (source path, topic or file name, message time):

``ros1``/``ros2`` bags
    ``hyper_drive/DataCube`` (``float32[] data`` or ``int16[] data``: messages are decoded with the
    definition stored in the bag), ``hyper_drive/MultipleDataCubes`` and
    ``spectrometer_drivers/Spectra`` (per-spectrometer or ``/combined_spectra``). The message time
    is the bag's log time; the sample time is the header stamp. Spectra ``temp`` → temperature.
``dataset``
    A HYPER DRIVE dataset folder (:mod:`hyperdrive.io.dataset`) with ``METADATA`` timestamps.
    Optional METADATA keys: ``<camera>_temperature_c``, ``<camera>_gain``,
    ``spectrometer_temperature_c``.
``raw``
    A folder of vendor raw frames (``*.raw`` + ``*.raw.xml``, demosaiced with
    :func:`hyperdrive.sensors.mosaic.demosaic`; sidecar ``temperature_c`` and ``analog gain``)
    beside spectrometer readings in ``*.csv`` or ``*.npy`` files:

    * CSV, one reading per row, header ``timestamp_ns,integration_time_ms,temperature_c,spectrometer,
      count_0,…,count_{n-1}`` (``temperature_c`` may be empty; ``spectrometer`` is ``vis-nir``,
      ``nir``, ``combined`` or empty to tell by the number of counts);
    * NPY, a structured array with fields ``timestamp_ns`` (int64 [ns]), ``integration_time_ms``
      (float64 [ms]), ``temperature_c`` (float64 [°C], NaN unknown) and ``counts`` (float64, (n,)).

A message or file that cannot be decoded becomes an :class:`Unreadable` record (the build goes on).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.errors import HyperdriveError
from hyperdrive.io.dataset import FOLDERS, is_dataset, open_dataset
from hyperdrive.io.errors import FileFormatError
from hyperdrive.io.messages import DATACUBE, MULTIPLE_DATACUBES, SPECTRA, cube_from_message, stamp_ns
from hyperdrive.io.pairing import classify_cube, classify_spectrum, split_combined
from hyperdrive.io.rawframe import read_raw_frame, read_raw_header
from hyperdrive.io.rosbag import BagReader
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.mosaic import demosaic
from hyperdrive.sensors.spectrometer import PAIRINGS, load_spectrometer

__all__ = [
    "RecordedCube",
    "RecordedSpectrum",
    "SourceError",
    "Unreadable",
    "read_source",
    "source_kind",
]


class SourceError(FileFormatError):
    """A campaign source is missing, empty or of no known kind."""


@dataclass(frozen=True, eq=False)
class RecordedCube:
    """One camera frame of a source.

    Attributes
    ----------
    source, entry : str
        Source path and topic (bags) or file name (folders).
    message_time_ns : int
        Bag log time or the file's acquisition time [ns since epoch].
    timestamp_ns : int
        Exposure time (header stamp / acquisition time) [ns since epoch].
    camera : str or None
        ``"vnir"``/``"swir"`` by content, None when unknown.
    cube : (rows, cols, bands) float32 ndarray
        [counts].
    integration_time_ms, temperature_c, gain : float or None
        As recorded [ms], [°C], [unitless]; None when the source does not say.
    saturation_count : float or None
        Saturation value of the raw header [counts].
    """

    source: str
    entry: str
    message_time_ns: int
    timestamp_ns: int
    camera: str | None
    cube: NDArray[np.float32]
    integration_time_ms: float | None = None
    temperature_c: float | None = None
    gain: float | None = None
    saturation_count: float | None = None


@dataclass(frozen=True, eq=False)
class RecordedSpectrum:
    """One spectrometer reading: counts [counts] of ``kind`` (``vis-nir``/``nir``), times [ns], [ms], [°C]."""

    source: str
    entry: str
    message_time_ns: int
    timestamp_ns: int
    kind: str
    counts: NDArray[np.float64]
    integration_time_ms: float | None = None
    temperature_c: float | None = None


@dataclass(frozen=True)
class Unreadable:
    """A message or file that could not be decoded (``reason`` names the problem)."""

    source: str
    entry: str
    message_time_ns: int | None
    reason: str


Record = RecordedCube | RecordedSpectrum | Unreadable


def source_kind(path: str | Path) -> str:
    """``"ros1"``, ``"ros2"``, ``"dataset"`` or ``"raw"`` for a source path.

    Raises
    ------
    SourceError
        Missing path, empty folder or a folder/file of no known kind.
    """
    p = Path(path)
    if not p.exists():
        raise SourceError(f"{p}: no such source; pass ROS bags, dataset folders or raw-frame folders")
    if p.is_file():
        if p.suffix == ".bag":
            return "ros1"
        raise SourceError(f"{p}: not a campaign source (a ROS 1 .bag file or a folder is expected)")
    if (p / "metadata.yaml").is_file():
        return "ros2"
    if is_dataset(p):
        return "dataset"
    if any(p.glob("*.raw.xml")):
        return "raw"
    if not any(p.iterdir()):
        raise SourceError(f"{p}: empty folder; record a campaign into it first")
    raise SourceError(
        f"{p}: not a campaign source (no metadata.yaml of a ROS 2 bag, no VNIR_RAW/SWIR_RAW of a dataset, "
        "no *.raw.xml frames)"
    )


def read_source(path: str | Path, *, camera: str) -> Iterator[Record]:
    """Records of one source in file order: cubes of every camera, spectra of ``camera``'s spectrometer.

    Parameters
    ----------
    path : str or Path
        Bag, dataset folder or raw-frame folder (:func:`source_kind`).
    camera : {"vnir", "swir"}
        Whose spectrometer readings to keep (``PAIRINGS``).

    Raises
    ------
    SourceError, BagError, DatasetError
        The source as a whole cannot be opened (single messages become :class:`Unreadable`).
    """
    kind = source_kind(path)
    p = Path(path)
    if kind in ("ros1", "ros2"):
        yield from _bag_records(p, camera)
    elif kind == "dataset":
        yield from _dataset_records(p, camera)
    else:
        yield from _raw_records(p, camera)


def _opt(value: Any) -> float | None:
    if value is None:
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def _spectra_of(
    source: str,
    entry: str,
    msg_t: int,
    t: int,
    counts: NDArray[np.float64],
    kind: str | None,
    spectrometer: str,
    **kw: Any,
) -> Iterator[RecordedSpectrum]:
    if kind == "combined":
        yield RecordedSpectrum(source, entry, msg_t, t, spectrometer, split_combined(counts)[spectrometer], **kw)
    elif kind == spectrometer:
        yield RecordedSpectrum(source, entry, msg_t, t, spectrometer, counts, **kw)


def _bag_records(path: Path, camera: str) -> Iterator[Record]:
    spectrometer = PAIRINGS[camera]
    src = str(path)
    with BagReader(path) as bag:
        reader = bag.reader
        conns = [c for c in reader.connections if c.msgtype in {DATACUBE, MULTIPLE_DATACUBES, SPECTRA}]
        for conn, log_ns, raw in reader.messages(connections=conns):
            try:
                msg: Any = reader.deserialize(raw, conn.msgtype)
                if conn.msgtype == SPECTRA:
                    counts = np.asarray(msg.data, dtype=np.float64)
                    if not np.all(np.isfinite(counts)):
                        raise ValueError("spectrum holds NaN or inf")
                    kind = classify_spectrum(counts.size, msg.wavelengths, topic=conn.topic, hints=bag.hints)
                    t_ms = float(msg.integrationTime)
                    records: list[Record] = list(
                        _spectra_of(
                            src,
                            conn.topic,
                            log_ns,
                            stamp_ns(msg.header),
                            counts,
                            kind,
                            spectrometer,
                            integration_time_ms=t_ms if t_ms > 0 else None,
                            temperature_c=float(msg.temp),
                        )
                    )
                else:
                    parts = msg.cubes if conn.msgtype == MULTIPLE_DATACUBES else [msg]
                    records = []
                    for k, part in enumerate(parts):
                        cube, wl = cube_from_message(part, where=f"{path}: {conn.topic} at {log_ns} ns")
                        cam = classify_cube(cube.shape[2], wl, topic=conn.topic, hints=bag.hints)
                        # the parts of one MultipleDataCubes message share topic and log time
                        entry = conn.topic if conn.msgtype == DATACUBE else f"{conn.topic}[{k}]"
                        records.append(RecordedCube(src, entry, log_ns, stamp_ns(part.header), cam, cube))
            except Exception as exc:  # rosbags raises assorted low-level errors on corrupt messages
                yield Unreadable(src, conn.topic, log_ns, f"cannot decode {conn.msgtype} ({type(exc).__name__}: {exc})")
                continue
            yield from records


def _dataset_records(path: Path, camera: str) -> Iterator[Record]:
    spectrometer = PAIRINGS[camera]
    src = str(path)
    dataset = open_dataset(path)
    folder = FOLDERS[camera][0]
    for frame in dataset:
        t_cam, t_spec = frame.timestamp_ns, frame.spectrometer_timestamp_ns
        meta = frame.metadata
        if "spectra" in frame.files:
            entry = f"{FOLDERS['spectra'][0]}/{frame.files['spectra'].name}"
            if t_spec is None:
                yield Unreadable(src, entry, None, "METADATA has no timestamp_ns; the reading cannot be paired by time")
            else:
                try:
                    counts = frame.spectra
                except HyperdriveError as exc:
                    yield Unreadable(src, entry, t_spec, str(exc))
                else:
                    assert counts is not None
                    yield RecordedSpectrum(
                        src,
                        entry,
                        t_spec,
                        t_spec,
                        spectrometer,
                        counts[spectrometer],
                        integration_time_ms=frame.integration_time_ms(spectrometer),
                        temperature_c=_opt(meta.get("spectrometer_temperature_c")),
                    )
        if camera not in frame.files:
            continue
        entry = f"{folder}/{frame.files[camera].name}"
        if t_cam is None:
            yield Unreadable(src, entry, None, "METADATA has no timestamp_ns; the frame cannot be paired by time")
            continue
        try:
            cube = frame.cube(camera)
        except HyperdriveError as exc:
            yield Unreadable(src, entry, t_cam, str(exc))
            continue
        yield RecordedCube(
            src,
            entry,
            t_cam,
            t_cam,
            camera,
            cube,
            integration_time_ms=frame.integration_time_ms(camera),
            temperature_c=_opt(meta.get(f"{camera}_temperature_c")),
            gain=_opt(meta.get(f"{camera}_gain")),
        )


def _raw_camera(shape: tuple[int, ...]) -> str | None:
    for cam in PAIRINGS:
        model = load_camera(cam)
        if shape == (model.sensor_rows, model.sensor_cols):
            return cam
    return None


def _raw_records(path: Path, camera: str) -> Iterator[Record]:
    src = str(path)
    for xml in sorted(path.glob("*.raw.xml")):
        entry = xml.name[: -len(".xml")]
        t_header: int | None = None
        try:
            t_header = read_raw_header(xml).timestamp_ns
            frame = read_raw_frame(xml)
        except HyperdriveError as exc:
            yield Unreadable(src, entry, t_header, str(exc))
            continue
        h = frame.header
        cam = _raw_camera(frame.pixels.shape)
        cube = np.zeros((1, 1, 0), np.float32) if cam is None else demosaic(frame.pixels, load_camera(cam))
        gain = h.properties.get("analog gain")
        yield RecordedCube(
            src,
            entry,
            h.timestamp_ns,
            h.timestamp_ns,
            cam,
            cube,
            integration_time_ms=h.integration_time_ms,
            temperature_c=h.temperature_c,
            gain=_opt(gain) if gain not in (None, "") else None,
            saturation_count=h.saturation_value,
        )
    spectrometer = PAIRINGS[camera]
    for file in sorted(path.glob("*.csv")):
        yield from _csv_spectra(file, spectrometer)
    for file in sorted(path.glob("*.npy")):
        yield from _npy_spectra(file, spectrometer)


def _spectrum_kind(n: int, hint: str) -> str | None:
    return hint if hint in ("vis-nir", "nir", "combined") else classify_spectrum(n)


def _csv_spectra(file: Path, spectrometer: str) -> Iterator[Record]:
    src, name = str(file.parent), file.name
    with file.open(newline="", encoding="utf-8") as fh:
        rows = csv.reader(fh)
        header = next(rows, None)
        fixed = ["timestamp_ns", "integration_time_ms", "temperature_c", "spectrometer"]
        if header is None or [h.strip() for h in header[:4]] != fixed:
            yield Unreadable(src, name, None, f"CSV header must start with {','.join(fixed)},count_0,...")
            return
        for line, row in enumerate(rows, start=2):
            entry = f"{name}:{line}"
            try:
                t = int(row[0])
                t_ms = float(row[1])
                temp = _opt(row[2]) if row[2].strip() else None
                counts = np.asarray([float(v) for v in row[4:]], dtype=np.float64)
                if not np.all(np.isfinite(counts)):
                    raise ValueError("counts hold NaN or inf")
            except (ValueError, IndexError) as exc:
                yield Unreadable(src, entry, None, f"bad spectrometer row ({exc})")
                continue
            kind = _spectrum_kind(counts.size, row[3].strip())
            yield from _spectra_of(
                src, entry, t, t, counts, kind, spectrometer, integration_time_ms=t_ms, temperature_c=temp
            )


def _npy_spectra(file: Path, spectrometer: str) -> Iterator[Record]:
    src, name = str(file.parent), file.name
    try:
        table = np.load(file, allow_pickle=False)
        fields = table.dtype.names or ()
        missing = {"timestamp_ns", "integration_time_ms", "counts"} - set(fields)
        if table.ndim != 1 or missing:
            raise ValueError("expected a 1-D structured array with fields timestamp_ns, integration_time_ms, counts")
    except (OSError, ValueError, EOFError) as exc:
        yield Unreadable(src, name, None, f"cannot read spectrometer table ({exc})")
        return
    for i, row in enumerate(table):
        counts = np.asarray(row["counts"], dtype=np.float64).reshape(-1)
        t = int(row["timestamp_ns"])
        entry = f"{name}:{i}"
        if not np.all(np.isfinite(counts)):
            yield Unreadable(src, entry, t, "counts hold NaN or inf")
            continue
        temp = _opt(row["temperature_c"]) if "temperature_c" in fields else None
        kind = _spectrum_kind(counts.size, "")
        yield from _spectra_of(
            src,
            entry,
            t,
            t,
            counts,
            kind,
            spectrometer,
            integration_time_ms=float(row["integration_time_ms"]),
            temperature_c=temp,
        )


def spectrometer_saturation(camera: str) -> float:
    """Saturation count of ``camera``'s spectrometer [counts]."""
    return float(load_spectrometer(PAIRINGS[camera]).saturation_count)
