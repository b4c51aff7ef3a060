"""ROS 1 and ROS 2 bags (sqlite3 or MCAP) through :mod:`rosbags` — no ROS install.

:class:`BagReader` reads ``hyper_drive/DataCube``, ``hyper_drive/MultipleDataCubes`` and
``spectrometer_drivers/Spectra`` messages with their header stamps (→ ns); cubes come lazily in
time order, spectra (small) as a list. :class:`BagWriter` writes messages to a new bag and
:func:`write_cube_bag` writes reflectance cubes back as ``DataCube`` messages.

Integration times: each ``Spectra`` message's ``integrationTime`` [ms] is its spectrometer's
exposure; 0 (or less) means "not recorded" and calibration uses the white model's base time (the
manifest records the assumption). A combined ``/combined_spectra`` message (256 VIS-NIR then 128
NIR counts) has one field for two spectrometers that expose differently, so it must be 0; a
positive value is ambiguous and :func:`bag_camera_items` refuses it (:class:`BagError`).

Hostile bags: only regular files are read (a ROS 2 folder's files too); ROS 1 and MCAP files have
their record lengths and offsets walked first (:mod:`hyperdrive.io._bagcheck`), so no record or
chunk claims more bytes than the file holds (a chunk at most 1024× its stored size + 1 MiB); the
memory bound is then one decoded chunk plus the message being decoded. Any error of rosbags,
apsw, sqlite or a codec while opening or iterating becomes a :class:`BagError` naming the file
(and topic and time, where known).

Unknown message types: a topic that the :class:`~hyperdrive.io.pairing.TopicHints` name as a
camera or spectrometer topic but that carries another type raises :class:`BagError`; other topics
of unknown types (TF, diagnostics, ...) are ignored and listed in ``BagReader.ignored_topics``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2

from hyperdrive.errors import ConfigurationError
from hyperdrive.io._bagcheck import check_bag_file
from hyperdrive.io._guard import regular_file
from hyperdrive.io.errors import BagError, FrameError
from hyperdrive.io.messages import (
    DATACUBE,
    IMAGE,
    IMU,
    MULTIPLE_DATACUBES,
    SPECTRA,
    cube_from_message,
    cube_message,
    spectrum_from_message,
    stamp_ns,
    typestore,
)
from hyperdrive.io.pairing import (
    CameraItem,
    TopicHints,
    classify_cube,
    classify_spectrum,
    pair_nearest,
    seconds_to_ns,
    split_combined,
)
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.geometry import attitude_from_quaternion
from hyperdrive.sensors.spectrometer import PAIRINGS

__all__ = ["BAG_FORMATS", "BagCube", "BagReader", "BagSpectrum", "BagWriter", "bag_camera_items", "write_cube_bag"]

#: bag format name → (ROS flavour, rosbag2 storage plugin or None for ROS 1)
BAG_FORMATS: dict[str, tuple[Literal["ros1", "ros2"], StoragePlugin | None]] = {
    "ros1": ("ros1", None),
    "ros2-sqlite3": ("ros2", StoragePlugin.SQLITE3),
    "ros2-mcap": ("ros2", StoragePlugin.MCAP),
    "rosbag2": ("ros2", StoragePlugin.SQLITE3),  # ROS 2's default storage
}
_KNOWN = {DATACUBE, MULTIPLE_DATACUBES, SPECTRA, IMAGE, IMU}
#: an IMU sample further than this from a spectrometer reading is not used for it [s]
IMU_MAX_SKEW_S = 0.05


@dataclass(frozen=True, eq=False)
class BagCube:
    """One camera cube from a bag.

    Attributes
    ----------
    topic : str
    timestamp_ns : int
        Header stamp [ns since epoch].
    camera : str or None
        ``"vnir"``/``"swir"`` by content (then topic hint), None when unknown.
    cube : (rows, cols, bands) float32 ndarray
        [counts] as recorded.
    wavelength_nm : (bands,) float64 ndarray
        ``central_wavelengths`` [nm] (may be empty).
    index : int
        Position of the cube among the bag's cubes (time order).
    """

    topic: str
    timestamp_ns: int
    camera: str | None
    cube: NDArray[np.float32]
    wavelength_nm: NDArray[np.float64]
    index: int


@dataclass(frozen=True, eq=False)
class BagSpectrum:
    """One spectrometer reading: counts [counts], wavelengths [nm], integration time [ms], stamp [ns]."""

    topic: str
    timestamp_ns: int
    kind: str | None
    counts: NDArray[np.float64]
    wavelength_nm: NDArray[np.float64]
    integration_time_ms: float


class BagReader:
    """Read cubes and spectra from a ROS 1 ``.bag`` or a ROS 2 bag folder (sqlite3 / MCAP).

    Parameters
    ----------
    path : str or Path
        ``.bag`` file or ROS 2 bag directory.
    hints : TopicHints, optional
        Topic-name hints (default: the robot's topics).

    Examples
    --------
    >>> with BagReader("drive.bag") as bag:  # doctest: +SKIP
    ...     spectra = bag.spectra()
    ...     for cube in bag.cubes():
    ...         ...
    """

    def __init__(self, path: str | Path, *, hints: TopicHints | None = None) -> None:
        self.path = Path(path)
        self.hints = hints or TopicHints()
        self._reader: AnyReader | None = None
        self.ignored_topics: dict[str, str] = {}

    def __enter__(self) -> BagReader:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def open(self) -> None:
        """Open the bag and check its message types."""
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag (pass a ROS 1 .bag file or a ROS 2 bag folder)")
        files = sorted(self.path.iterdir()) if self.path.is_dir() else [self.path]
        for file in files:
            check_bag_file(file, regular_file(file, BagError, "bag file"))
        flavour: Literal["ros1", "ros2"] = "ros1" if self.path.is_file() and self.path.suffix == ".bag" else "ros2"
        try:
            reader = AnyReader([self.path], default_typestore=typestore(flavour))
            reader.open()
        except (AnyReaderError, OSError, ValueError, KeyError) as exc:
            raise BagError(f"{self.path}: cannot open bag ({exc})") from None
        except Exception as exc:  # rosbags/apsw/codecs raise many unrelated types on a damaged bag
            raise BagError(f"{self.path}: cannot open bag ({type(exc).__name__}: {exc})") from None
        self._reader = reader
        usable = []
        for conn in reader.connections:
            if isinstance(conn.msgcount, bool) or not isinstance(conn.msgcount, int) or conn.msgcount < 0:
                self.close()
                raise BagError(
                    f"{self.path}: topic {conn.topic} declares message count {conn.msgcount!r}; the bag metadata is corrupt"
                )
            if conn.msgtype in _KNOWN:
                usable.append(conn)
            elif self.hints.is_hinted(conn.topic):
                self.close()
                raise BagError(
                    f"{self.path}: topic {conn.topic} carries unknown message type {conn.msgtype}; expected "
                    f"{DATACUBE}, {MULTIPLE_DATACUBES} or {SPECTRA} (or pass other topic hints)"
                )
            else:
                self.ignored_topics[conn.topic] = conn.msgtype
        if not any(c.msgtype in {DATACUBE, MULTIPLE_DATACUBES, SPECTRA} for c in usable):
            found = sorted({c.msgtype for c in reader.connections})
            self.close()
            raise BagError(
                f"{self.path}: bag holds no {DATACUBE}, {MULTIPLE_DATACUBES} or {SPECTRA} messages (types found: {found})"
            )

    def close(self) -> None:
        """Close the bag."""
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    @property
    def reader(self) -> AnyReader:
        if self._reader is None:
            raise BagError(f"{self.path}: bag is not open; use `with BagReader(path) as bag:`")
        return self._reader

    def _messages(self, types: set[str]) -> Iterator[tuple[Connection, int, Any]]:
        conns = [c for c in self.reader.connections if c.msgtype in types]
        if not conns:
            return
        stream = self.reader.messages(connections=conns)
        last = "the first message"
        while True:
            try:
                conn, time_ns, raw = next(stream)
            except StopIteration:
                return
            except Exception as exc:  # apsw.CorruptError, rosbags ReaderError, codec errors of a damaged bag
                raise BagError(
                    f"{self.path}: cannot read past {last} ({type(exc).__name__}: {exc}); the bag is damaged"
                ) from None
            last = f"{conn.topic} at {time_ns} ns"
            try:
                msg = self.reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # rosbags raises assorted low-level errors on corrupt data
                raise BagError(
                    f"{self.path}: cannot decode {conn.msgtype} on {conn.topic} at {time_ns} ns ({exc})"
                ) from None
            yield conn, time_ns, msg

    def spectra(self) -> list[BagSpectrum]:
        """Every ``Spectra`` message, time order."""
        out = []
        for conn, _, msg in self._messages({SPECTRA}):
            counts, wl, t_ms = spectrum_from_message(msg)
            kind = classify_spectrum(counts.size, wl, topic=conn.topic, hints=self.hints)
            out.append(BagSpectrum(conn.topic, stamp_ns(msg.header), kind, counts, wl, t_ms))
        out.sort(key=lambda s: s.timestamp_ns)
        return out

    def attitudes(self, topic: str | None = None) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Every ``sensor_msgs/Imu`` orientation: times [ns] and ``(pitch, roll, heading)`` rows [deg].

        ``topic`` picks one IMU topic; by default the bag must hold at most one. Samples with a zero
        quaternion (the message's "no orientation") are skipped; other bad quaternions raise :class:`BagError`.
        """
        topics = sorted({c.topic for c in self.reader.connections if c.msgtype == IMU})
        if topic is None and len(topics) > 1:
            raise BagError(f"{self.path}: several IMU topics {topics}; pass the one to use (--imu-topic)")
        if topic is not None and topic not in topics:
            raise BagError(f"{self.path}: no {IMU} messages on {topic!r} (IMU topics: {topics or 'none'})")
        times: list[int] = []
        rows: list[tuple[float, float, float]] = []
        for conn, _, msg in self._messages({IMU}):
            if topic is not None and conn.topic != topic:
                continue
            o = msg.orientation
            if o.x == 0 and o.y == 0 and o.z == 0 and o.w == 0:
                continue
            try:
                rows.append(attitude_from_quaternion(o.x, o.y, o.z, o.w))
            except ValueError as exc:
                raise BagError(f"{self.path}: {conn.topic} at {stamp_ns(msg.header)} ns: {exc}") from None
            times.append(stamp_ns(msg.header))
        order = np.argsort(np.asarray(times, dtype=np.int64), kind="stable")
        return np.asarray(times, dtype=np.int64)[order], np.asarray(rows, dtype=np.float64).reshape(-1, 3)[order]

    def cubes(self) -> Iterator[BagCube]:
        """Camera cubes one at a time (``MultipleDataCubes`` are unpacked), in bag time order."""
        index = 0
        for conn, time_ns, msg in self._messages({DATACUBE, MULTIPLE_DATACUBES}):
            parts = msg.cubes if conn.msgtype == MULTIPLE_DATACUBES else [msg]
            for part in parts:
                where = f"{self.path}: {conn.topic} at {time_ns} ns"
                cube, wl = cube_from_message(part, where=where)
                camera = classify_cube(cube.shape[2], wl, topic=conn.topic, hints=self.hints)
                yield BagCube(conn.topic, stamp_ns(part.header), camera, cube, wl, index)
                index += 1

    def count_cubes(self) -> int:
        """Number of camera cubes (a ``MultipleDataCubes`` message counts as one per cube it holds)."""
        total = 0
        for conn in self.reader.connections:
            if conn.msgtype == DATACUBE:
                total += conn.msgcount
        if any(c.msgtype == MULTIPLE_DATACUBES for c in self.reader.connections):
            total += sum(len(msg.cubes) for _, _, msg in self._messages({MULTIPLE_DATACUBES}))
        return total


class BagWriter:
    """Write messages to a new bag.

    Parameters
    ----------
    path : str or Path
        ``.bag`` file (``"ros1"``) or ROS 2 bag folder (must not exist yet).
    format : {"ros1", "ros2-sqlite3", "ros2-mcap"}
    cube_dtype : {"float32", "int16"}
        ``DataCube.data`` element type of the definition stored in the bag.
    """

    def __init__(self, path: str | Path, *, format: str = "ros1", cube_dtype: str = "float32") -> None:
        if format not in BAG_FORMATS:
            raise ConfigurationError(f"unknown bag format {format!r}; choose one of {sorted(BAG_FORMATS)}")
        self.path = Path(path)
        self.flavour, plugin = BAG_FORMATS[format]
        self.store = typestore(self.flavour, cube_dtype)
        if self.path.exists():
            raise BagError(f"{self.path}: already exists; bags are written to a new path")
        self._writer: Any = (
            Writer1(self.path) if plugin is None else Writer2(self.path, version=9, storage_plugin=plugin)
        )
        self._connections: dict[str, Any] = {}

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._writer.close()

    def write(self, topic: str, msg: Any, timestamp_ns: int) -> None:
        """Append ``msg`` on ``topic`` at bag time ``timestamp_ns`` [ns]."""
        self.write_serialized(topic, msg.__msgtype__, self.serialize(msg), timestamp_ns)

    def serialize(self, msg: Any) -> bytes:
        """``msg`` in the bag's wire format (ROS 1 or CDR)."""
        msgtype = msg.__msgtype__
        if self.flavour == "ros1":
            return bytes(self.store.serialize_ros1(msg, msgtype))
        return bytes(self.store.serialize_cdr(msg, msgtype))

    def write_serialized(self, topic: str, msgtype: str, data: bytes, timestamp_ns: int) -> None:
        """Append already serialized bytes of ``msgtype`` on ``topic`` at ``timestamp_ns`` [ns]."""
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.store)
            self._connections[topic] = conn
        self._writer.write(conn, int(timestamp_ns), data)


def write_cube_bag(
    path: str | Path,
    cubes: Iterable[tuple[str, int, NDArray[np.floating], NDArray[np.floating], NDArray[np.floating] | None]],
    *,
    format: str = "ros1",
) -> Path:
    """Write reflectance cubes as ``DataCube`` messages to a new bag.

    Parameters
    ----------
    path : str or Path
    cubes : iterable of (topic, timestamp_ns, cube, wavelength_nm, fwhm_nm)
        ``cube`` is (rows, cols, bands) [reflectance]; stamps [ns]; wavelengths/FWHM [nm].
    format : {"ros1", "ros2-sqlite3", "ros2-mcap"}
    """
    with BagWriter(path, format=format) as writer:
        for topic, t_ns, cube, wl, fwhm in cubes:
            msg = cube_message(cube, timestamp_ns=t_ns, wavelength_nm=wl, fwhm_nm=fwhm, flavour=writer.flavour)
            writer.write(topic, msg, t_ns)
    return Path(path)


def _constant(value: NDArray[np.float64]) -> Callable[[], NDArray[np.float64]]:
    return lambda: value


def _timelines(
    spectra: list[BagSpectrum], path: Path | str = ""
) -> dict[str, list[tuple[BagSpectrum, NDArray[np.float64]]]]:
    """Spectrometer → readings in time order; a combined reading feeds both spectrometers.

    A combined reading has one ``integrationTime`` for two spectrometers that expose differently
    (VIS-NIR ≈ 0.5 ms, NIR ≈ 50 ms on the robot): 0 (or less) reads as "not recorded" for both;
    any positive value is ambiguous and raises :class:`BagError`.
    """
    lines: dict[str, list[tuple[BagSpectrum, NDArray[np.float64]]]] = {"vis-nir": [], "nir": []}
    for s in spectra:
        if s.kind == "combined" and s.integration_time_ms > 0:
            raise BagError(
                f"{path}: {s.topic} at {s.timestamp_ns} ns: a combined (VIS-NIR + NIR) spectrum carries one "
                f"integrationTime ({s.integration_time_ms:g} ms) for two spectrometers with different exposures; "
                "hyperdrive reads a combined message's time only when it is 0 (not recorded: each spectrometer's "
                "white-model base time is used); publish the spectrometers on their own topics to record their times"
            )
        if s.kind == "combined":
            for kind, part in split_combined(s.counts).items():
                lines[kind].append((s, part))
        elif s.kind in lines:
            lines[s.kind].append((s, s.counts))
    return lines


def bag_camera_items(bag: BagReader, *, max_skew_s: float = 1.0, imu_topic: str | None = None) -> Iterator[CameraItem]:
    """Camera cubes of an open bag, each paired with its spectrometer's reading nearest in time.

    Frame names are ``<bag stem>_<n:04d>``, ``n`` counting the camera's cubes. Cubes with no
    reading within ``max_skew_s`` [s] come with ``dropped_reason`` set; a cube whose camera cannot
    be told from content or topic raises nothing here — it is yielded with camera ``"unknown"``
    and fails in calibration with a message naming the topic. Where the bag holds ``sensor_msgs/Imu``
    orientations (``imu_topic``, or the only IMU topic), each item carries the attitude nearest the
    spectrometer reading (within :data:`IMU_MAX_SKEW_S`) for the tile's tilt correction.
    """
    limit_ns = seconds_to_ns(max_skew_s)
    lines = _timelines(bag.spectra(), bag.path)
    imu_times, imu_rows = bag.attitudes(imu_topic)

    def attitude_at(t_ns: int) -> tuple[float, float, float] | None:
        if imu_times.size == 0:
            return None
        hit = pair_nearest([t_ns], imu_times, max_skew_ns=seconds_to_ns(IMU_MAX_SKEW_S))
        j = int(hit.index[0])
        return None if j < 0 else (float(imu_rows[j, 0]), float(imu_rows[j, 1]), float(imu_rows[j, 2]))

    times = {k: np.array([s.timestamp_ns for s, _ in v], dtype=np.int64) for k, v in lines.items()}
    counters: dict[str, int] = {}
    stem = bag.path.name.removesuffix(".bag")
    for cube in bag.cubes():
        camera = cube.camera or "unknown"
        n = counters.get(camera, 0)
        counters[camera] = n + 1
        name = f"{stem}_{n:04d}"
        data = cube.cube

        def load(data: NDArray[np.float32] = data, cube: BagCube = cube) -> NDArray[np.float32]:
            if cube.camera is None:
                raise FrameError(
                    f"{bag.path}: cube #{cube.index} on {cube.topic} ({data.shape[-1]} bands) matches no camera; "
                    "pass topic hints"
                )
            return data

        if cube.camera is None:
            yield CameraItem(name, camera, cube.timestamp_ns, load, lambda: np.zeros(0), spectrum_source=cube.topic)
            continue
        spectrometer = PAIRINGS[camera]
        pairing = pair_nearest([cube.timestamp_ns], times[spectrometer], max_skew_ns=limit_ns)
        j = int(pairing.index[0])
        if j < 0:
            yield CameraItem(
                name,
                camera,
                cube.timestamp_ns,
                load,
                lambda: np.zeros(0),
                dropped_reason=f"no {spectrometer} spectrum within {max_skew_s} s of {cube.timestamp_ns} ns",
                source_topic=cube.topic,
            )
            continue
        reading, counts = lines[spectrometer][j]
        yield CameraItem(
            frame=name,
            camera=camera,
            timestamp_ns=cube.timestamp_ns,
            load_cube=load,
            load_spectrum=_constant(counts),
            spectrum_source=f"{bag.path}:{reading.topic}",
            spectrum_timestamp_ns=reading.timestamp_ns,
            skew_ns=int(pairing.skew_ns[0]),
            spectrometer_integration_time_ms=reading.integration_time_ms if reading.integration_time_ms > 0 else None,
            camera_integration_time_ms=None,
            fwhm_nm=load_camera(camera).fwhm_nm,
            source_topic=cube.topic,
            attitude_deg=attitude_at(reading.timestamp_ns),
        )
