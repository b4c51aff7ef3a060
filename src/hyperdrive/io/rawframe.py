"""Raw snapshot-mosaic frames with the vendor ``.raw.xml`` metadata sidecar.

File naming
-----------
A frame ``<stem>`` is two files side by side: ``<stem>.raw`` holds the pixels (row-major,
little-endian, ``nr_rows × nr_cols`` values of ``byte_depth`` bytes: ``float`` → float32,
``unsigned int`` with byte depth 2 → uint16) and ``<stem>.raw.xml`` the vendor metadata (format of
``data/hyper_drive/blank_ximea.raw.xml``). Either path may be passed to :func:`read_raw_frame`.
The file size is checked against the header before any pixel is read.

Memory bound of :func:`read_raw_frame`: the pixel file's size (which must equal the declared
``rows × cols × byte_depth``, each side ≤ :data:`MAX_FRAME_SIDE`) plus a sidecar of at most
:data:`MAX_SIDECAR_BYTES`. Both files must be regular files (a FIFO or device is refused), and
every sidecar number is validated (finite, in range) before a header is returned.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive._util import atomic_path
from hyperdrive.errors import InputError
from hyperdrive.io._guard import regular_file
from hyperdrive.io.errors import RawFrameError

__all__ = [
    "DATA_TYPES",
    "MAX_FRAME_SIDE",
    "MAX_SIDECAR_BYTES",
    "RawFrame",
    "RawFrameHeader",
    "header_for",
    "raw_paths",
    "read_raw_frame",
    "read_raw_header",
    "write_raw_frame",
]

#: (vendor data_type, byte_depth) → NumPy dtype of the pixel file (little-endian)
DATA_TYPES: dict[tuple[str, int], np.dtype[np.generic]] = {
    ("float", 4): np.dtype("<f4"),
    ("unsigned int", 2): np.dtype("<u2"),
    ("uint16", 2): np.dtype("<u2"),
}
#: largest frame side a sidecar may declare (sensors here are ≤ 2048 pixels wide) [pixels]
MAX_FRAME_SIDE = 65536
#: largest sidecar accepted (vendor sidecars are ~2 KiB) [bytes]
MAX_SIDECAR_BYTES = 1 << 20
_DTYPE_NAMES: dict[str, tuple[str, int]] = {"float32": ("float", 4), "uint16": ("unsigned int", 2)}


@dataclass(frozen=True)
class RawFrameHeader:
    """Metadata of one raw frame (the vendor sidecar).

    Attributes
    ----------
    rows, cols : int
        Frame size [pixels].
    byte_depth : int
        Bytes per pixel (4 for float32, 2 for uint16).
    data_type : str
        Vendor type name (``"float"`` or ``"unsigned int"``).
    max_value, saturation_value, no_data_value : float
        Largest count, count at which pixels saturate, fill value [counts].
    integration_time_ms : float
        Exposure [ms].
    timestamp_ns : int
        Acquisition time [ns since epoch, UTC].
    temperature_c : float or None
        Sensor temperature [°C].
    sensor_bit_depth : int or None
        ADC depth [bits].
    offset_row, offset_col : int
        Position of the frame on the sensor [pixels] (``offset_sensor_y``, ``offset_sensor_x``).
    properties : dict
        The sidecar's other ``<property>`` entries as text (name → value); ``temperature_c`` and
        ``sensor bit depth`` live in their own fields.
    """

    rows: int
    cols: int
    integration_time_ms: float
    timestamp_ns: int
    byte_depth: int = 4
    data_type: str = "float"
    max_value: float = 1023.0
    saturation_value: float = 1023.0
    no_data_value: float = 0.0
    temperature_c: float | None = None
    sensor_bit_depth: int | None = None
    offset_row: int = 0
    offset_col: int = 0
    properties: dict[str, str] = field(default_factory=dict)

    @property
    def dtype(self) -> np.dtype[np.generic]:
        """NumPy dtype of the pixel file."""
        key = (self.data_type, self.byte_depth)
        if key not in DATA_TYPES:
            raise InputError(f"unsupported raw data type {self.data_type!r} with byte depth {self.byte_depth}")
        return DATA_TYPES[key]

    @property
    def nbytes(self) -> int:
        """Expected size of the pixel file [bytes]."""
        return self.rows * self.cols * self.byte_depth


@dataclass(frozen=True)
class RawFrame:
    """A raw frame: ``pixels`` (rows, cols) [counts] and its ``header``; ``path`` of the pixel file."""

    pixels: NDArray[np.generic]
    header: RawFrameHeader
    path: Path

    @property
    def saturation_value(self) -> float:
        """Count at which this camera saturates, from the sidecar [counts].

        The sensor's own value (the SWIR camera saturates at 7100 counts, below its 13-bit
        ``2**13 - 1 = 8191``); validated finite, > 0 and ≤ ``max_value`` when the frame was read.
        """
        return self.header.saturation_value


def raw_paths(path: str | Path) -> tuple[Path, Path]:
    """Return ``(<stem>.raw, <stem>.raw.xml)`` for a path to either file (or to ``<stem>``)."""
    p = Path(path)
    name = p.name
    if name.endswith(".raw.xml"):
        stem = name[: -len(".raw.xml")]
    elif name.endswith(".raw"):
        stem = name[: -len(".raw")]
    else:
        stem = name
    return p.with_name(stem + ".raw"), p.with_name(stem + ".raw.xml")


def _parse_time_ns(text: str, source: str) -> int:
    raw = text.strip().rstrip("Z")
    main, _, frac = raw.partition(".")
    if frac and not (frac.isascii() and frac.isdigit()):
        raise RawFrameError(f"{source}: acquisition_time {text!r} has a fractional second that is not digits")
    try:
        whole = datetime.strptime(main, "%Y-%m-%dT%H:%M:%S").replace(tzinfo=UTC)
        frac_ns = int((frac + "000000000")[:9]) if frac else 0
    except (ValueError, OverflowError):
        raise RawFrameError(
            f"{source}: acquisition_time {text!r} is not an ISO time like 2023-02-08T23:08:30.763760Z"
        ) from None
    return int(whole.timestamp()) * 1_000_000_000 + frac_ns


def _format_time(timestamp_ns: int) -> str:
    seconds, frac = divmod(int(timestamp_ns), 1_000_000_000)
    stamp = datetime.fromtimestamp(seconds, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S")
    digits = f"{frac:09d}" if frac % 1000 else f"{frac // 1000:06d}"
    return f"{stamp}.{digits}Z"


def _attr(elem: ET.Element, name: str, source: str) -> str:
    value = elem.get(name)
    if value is None:
        raise RawFrameError(f"{source}: <{elem.tag}> has no {name!r} attribute; the sidecar is truncated or foreign")
    return value


def _finite(raw: str, what: str, source: str) -> float:
    try:
        value = float(raw)
    except ValueError:
        raise RawFrameError(f"{source}: {what}={raw!r} is not a number; fix or re-export the sidecar") from None
    if not np.isfinite(value):
        raise RawFrameError(f"{source}: {what}={raw!r} is not finite; fix or re-export the sidecar")
    return value


def _num(elem: ET.Element, name: str, source: str, default: str | None = None) -> float:
    raw = elem.get(name, default) if default is not None else _attr(elem, name, source)
    assert raw is not None
    return _finite(raw, f"attribute {name} of <{elem.tag}>", source)


def _int(value: float, what: str, source: str, low: int, high: int) -> int:
    if value != int(value) or not low <= value <= high:
        raise RawFrameError(f"{source}: {what}={value!r} must be an integer in [{low}, {high}]")
    return int(value)


def read_raw_header(path: str | Path) -> RawFrameHeader:
    """Parse a vendor ``.raw.xml`` sidecar.

    Parameters
    ----------
    path : str or Path
        The sidecar, its pixel file, or the common stem.

    Returns
    -------
    RawFrameHeader

    Raises
    ------
    RawFrameError
        Missing or non-regular file, sidecar over :data:`MAX_SIDECAR_BYTES`, malformed XML,
        missing fields, or a number that is not finite or out of range (sides 1–:data:`MAX_FRAME_SIDE`,
        ``0 < saturation_value ≤ max_value``, integration time > 0 ms); the message names the file.
    """
    _, xml_path = raw_paths(path)
    source = str(xml_path)
    if not xml_path.exists():
        raise RawFrameError(
            f"{source}: no such raw-frame sidecar; a raw frame <stem>.raw needs <stem>.raw.xml beside it"
        )
    regular_file(xml_path, RawFrameError, "raw-frame sidecar", max_bytes=MAX_SIDECAR_BYTES)
    try:
        root = ET.parse(xml_path).getroot()
    except ET.ParseError as exc:
        raise RawFrameError(f"{source}: not well-formed XML ({exc}); the sidecar is truncated or corrupt") from None
    except (OSError, UnicodeError, LookupError, ValueError, RecursionError) as exc:  # LookupError: bad encoding=
        raise RawFrameError(f"{source}: cannot read the sidecar ({type(exc).__name__}: {exc})") from None
    fmt = root.find("data_format")
    info = root.find("data_info")
    if root.tag != "array" or fmt is None or info is None:
        raise RawFrameError(
            f"{source}: not a vendor raw-frame sidecar (expected <array> with <data_format>, <data_info>)"
        )
    props = {
        p.get("name", ""): p.get("value", "") for p in info.findall("properties/property") if p.get("name") is not None
    }
    temp = props.pop("temperature_c", None)
    depth = props.pop("sensor bit depth", None)
    side = MAX_FRAME_SIDE
    header = RawFrameHeader(
        rows=_int(_num(fmt, "nr_rows", source), "nr_rows", source, 1, side),
        cols=_int(_num(fmt, "nr_cols", source), "nr_cols", source, 1, side),
        byte_depth=_int(_num(fmt, "byte_depth", source), "byte_depth", source, 1, 8),
        data_type=_attr(fmt, "data_type", source),
        max_value=_num(fmt, "max_value", source),
        saturation_value=_num(fmt, "saturation_value", source),
        no_data_value=_num(fmt, "no_data_value", source, "0"),
        integration_time_ms=_num(info, "integration_time_ms", source),
        timestamp_ns=_parse_time_ns(_attr(info, "acquisition_time", source), source),
        temperature_c=_finite(temp, "property temperature_c", source) if temp is not None else None,
        sensor_bit_depth=(
            _int(_finite(depth, "property 'sensor bit depth'", source), "sensor bit depth", source, 1, 32)
            if depth is not None
            else None
        ),
        offset_row=_int(_num(fmt, "offset_sensor_y", source, "0"), "offset_sensor_y", source, 0, side),
        offset_col=_int(_num(fmt, "offset_sensor_x", source, "0"), "offset_sensor_x", source, 0, side),
        properties=props,
    )
    if (header.data_type, header.byte_depth) not in DATA_TYPES:
        raise RawFrameError(
            f"{source}: data_type {header.data_type!r} with byte_depth {header.byte_depth} is not supported "
            f"(supported: {sorted(DATA_TYPES)})"
        )
    if not 0 < header.saturation_value <= header.max_value:
        raise RawFrameError(
            f"{source}: saturation_value={header.saturation_value} must be > 0 and ≤ max_value={header.max_value} "
            "[counts]; fix the sidecar"
        )
    if header.integration_time_ms <= 0:
        raise RawFrameError(f"{source}: integration_time_ms={header.integration_time_ms} must be > 0 [ms]")
    return header


def read_raw_frame(path: str | Path) -> RawFrame:
    """Read a raw frame (pixels + sidecar), checking the file size against the header first.

    Parameters
    ----------
    path : str or Path
        ``<stem>.raw``, ``<stem>.raw.xml`` or ``<stem>``.

    Returns
    -------
    RawFrame
        ``pixels`` is ``(rows, cols)`` uint16 or float32 [counts].

    Raises
    ------
    RawFrameError
        Missing pixel file, size differing from ``rows × cols × byte_depth`` (truncated file or
        header/size mismatch), NaN pixels; the message names the file.

    Examples
    --------
    >>> frame = read_raw_frame("scene_000.raw")  # doctest: +SKIP
    >>> cube = demosaic(frame.pixels, load_camera("vnir"), saturation_value=frame.header.saturation_value)  # doctest: +SKIP
    """
    raw_path, _ = raw_paths(path)
    header = read_raw_header(path)
    if not raw_path.exists():
        raise RawFrameError(f"{raw_path}: no such raw pixel file (the sidecar {raw_path.name}.xml exists)")
    size = regular_file(raw_path, RawFrameError, "raw pixel file")
    if size != header.nbytes:
        what = "truncated" if size < header.nbytes else "longer than its header says"
        raise RawFrameError(
            f"{raw_path}: file is {size} bytes but its header declares {header.rows}×{header.cols}×"
            f"{header.byte_depth} = {header.nbytes} bytes ({what}); re-export the frame or fix the sidecar"
        )
    try:
        pixels = np.fromfile(raw_path, dtype=header.dtype, count=header.rows * header.cols)
    except OSError as exc:
        raise RawFrameError(f"{raw_path}: cannot read pixels ({exc})") from None
    if pixels.size != header.rows * header.cols:
        raise RawFrameError(f"{raw_path}: file shrank while it was read; read it again")
    pixels = pixels.reshape(header.rows, header.cols)
    pixels = pixels.astype(header.dtype.newbyteorder("="), copy=False)
    if pixels.dtype.kind == "f" and not np.all(np.isfinite(pixels)):
        raise RawFrameError(f"{raw_path}: pixel data holds NaN or inf; the file is corrupt")
    return RawFrame(pixels=pixels, header=header, path=raw_path)


def _header_xml(header: RawFrameHeader) -> bytes:
    root = ET.Element("array", version="1", kind="ROI_FRAME")
    size = {
        "nr_cols": str(header.cols),
        "nr_rows": str(header.rows),
        "offset_sensor_x": str(header.offset_col),
        "offset_sensor_y": str(header.offset_row),
    }
    fmt_attrib = {
        "version": "1",
        "kind": "roi_frame_data_format",
        "byte_depth": str(header.byte_depth),
        "data_type": header.data_type,
        "max_value": repr(float(header.max_value)),
        "saturation_value": repr(float(header.saturation_value)),
        "no_data_value": repr(float(header.no_data_value)),
        **size,
    }
    fmt = ET.SubElement(root, "data_format", attrib=fmt_attrib)
    ET.SubElement(ET.SubElement(fmt, "rois_sensor"), "roi", attrib={"version": "1", **size})
    info = ET.SubElement(
        root,
        "data_info",
        version="1",
        kind="image_data_info",
        valid="true",
        acquisition_time=_format_time(header.timestamp_ns),
        integration_time_ms=repr(float(header.integration_time_ms)),
    )
    props = dict(header.properties)
    if header.temperature_c is not None:
        props["temperature_c"] = repr(float(header.temperature_c))
    if header.sensor_bit_depth is not None:
        props["sensor bit depth"] = str(int(header.sensor_bit_depth))
    plist = ET.SubElement(info, "properties", version="1")
    for name in sorted(props):
        ET.SubElement(plist, "property", name=name, value=props[name])
    ET.indent(root)
    return b'<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def write_raw_frame(path: str | Path, frame: ArrayLike, header: RawFrameHeader) -> tuple[Path, Path]:
    """Write ``<stem>.raw`` + ``<stem>.raw.xml`` atomically.

    Parameters
    ----------
    path : str or Path
        Either file name or the stem.
    frame : (rows, cols) array_like
        Pixels [counts]; converted to the header's data type (uint16 values are rounded).
    header : RawFrameHeader
        Its ``rows``/``cols`` must match ``frame``.

    Returns
    -------
    (Path, Path)
        The pixel file and the sidecar.
    """
    arr = np.asarray(frame)
    if arr.shape != (header.rows, header.cols):
        raise InputError(f"frame shape {arr.shape} disagrees with header size ({header.rows}, {header.cols})")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise InputError("frame holds NaN or inf; raw counts must be finite")
    dtype = header.dtype
    if dtype.kind == "u":
        arr = np.clip(np.rint(arr), 0, np.iinfo(dtype).max)  # type: ignore[type-var]
    raw_path, xml_path = raw_paths(path)
    with atomic_path(raw_path) as tmp:
        np.ascontiguousarray(arr, dtype=dtype).tofile(tmp)
    with atomic_path(xml_path, suffix=".xml") as tmp:
        tmp.write_bytes(_header_xml(header))
    return raw_path, xml_path


def header_for(
    frame: ArrayLike,
    *,
    integration_time_ms: float,
    timestamp_ns: int,
    saturation_value: float,
    max_value: float | None = None,
    temperature_c: float | None = None,
    sensor_bit_depth: int | None = None,
) -> RawFrameHeader:
    """Build a header for ``frame`` (uint16 → ``unsigned int``, anything else → ``float``).

    Parameters
    ----------
    frame : (rows, cols) array_like
    integration_time_ms : float
        Exposure [ms].
    timestamp_ns : int
        Acquisition time [ns since epoch, UTC].
    saturation_value, max_value : float
        [counts]; ``max_value`` defaults to ``saturation_value``.
    """
    arr = np.asarray(frame)
    if arr.ndim != 2:
        raise InputError(f"a raw frame is 2-D (rows, cols); got shape {arr.shape}")
    data_type, depth = _DTYPE_NAMES["uint16" if arr.dtype == np.uint16 else "float32"]
    return RawFrameHeader(
        rows=arr.shape[0],
        cols=arr.shape[1],
        integration_time_ms=float(integration_time_ms),
        timestamp_ns=int(timestamp_ns),
        byte_depth=depth,
        data_type=data_type,
        max_value=float(saturation_value if max_value is None else max_value),
        saturation_value=float(saturation_value),
        temperature_c=temperature_c,
        sensor_bit_depth=sensor_bit_depth,
    )
