"""Snapshot-mosaic camera models parsed from the vendor sensor-calibration XML.

The XML format is the one written by the XIMEA/IMEC calibration software (``sensor_calibration``
version 3), e.g. the ``ximea.xml`` (VNIR, 5×5 mosaic) and ``imec.xml`` (SWIR, 3×3 mosaic) files of
the HYPER DRIVE system, which ship inside this package under the names ``"vnir"`` and ``"swir"``.

Mosaic convention
-----------------
Band ``index`` *k* of a ``pattern_height × pattern_width`` mosaic sits at mosaic position
``(k // pattern_width, k % pattern_width)`` = (row, col) inside every mosaic cell, counted from the
filter-area offset. Correction-matrix coefficients are ordered the same way: coefficient *k* of a
virtual band multiplies the band at mosaic position *k* (vendor band index *k*, selected or not).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hyperdrive.errors import SensorFileError
from hyperdrive.io._guard import regular_file

__all__ = [
    "BUILTIN_CAMERAS",
    "Band",
    "CameraModel",
    "CorrectionMatrix",
    "OpticalComponent",
    "VirtualBand",
    "load_camera",
]

#: largest ADC depth accepted [bits] (``2**bit_depth - 1`` must stay a small count)
MAX_BIT_DEPTH = 32
#: largest sensor side accepted [pixels]
MAX_SENSOR_SIDE = 65536
#: largest mosaic pattern side accepted [pixels]
MAX_PATTERN_SIDE = 64
#: largest camera XML accepted (the vendor files are ≤ 300 KB) [bytes]
MAX_CAMERA_XML_BYTES = 16 << 20

#: Built-in camera names and the vendor XML shipped for each.
BUILTIN_CAMERAS: dict[str, str] = {"vnir": "ximea.xml", "swir": "imec.xml"}
#: the raw-frame sidecar each built-in camera's driver writes (its ``saturation_value`` is the camera's)
BUILTIN_SIDECARS: dict[str, str] = {"vnir": "blank_ximea.raw.xml", "swir": "blank_imec.raw.xml"}


@dataclass(frozen=True)
class Band:
    """One Fabry–Pérot filter band of the mosaic.

    Attributes
    ----------
    index : int
        Vendor band index; also the mosaic position (see module docstring).
    wavelength_nm : float
        Peak (centre) wavelength [nm].
    fwhm_nm : float
        Full width at half maximum of the first-order peak [nm].
    qe : float
        Peak quantum efficiency of the band [0–1].
    mosaic_row, mosaic_col : int
        Position of the band inside a mosaic cell [pixels].
    response : (n_samples,) ndarray
        Measured spectral response on ``CameraModel.sample_points_nm`` [QE, 0–1].
    selected : bool
        Whether the vendor marks the band as usable.
    """

    index: int
    wavelength_nm: float
    fwhm_nm: float
    qe: float
    mosaic_row: int
    mosaic_col: int
    response: NDArray[np.float64] = field(repr=False)
    selected: bool = True


@dataclass(frozen=True)
class VirtualBand:
    """A virtual band of a spectral correction matrix.

    Attributes
    ----------
    wavelength_nm : float
        Centre wavelength of the corrected band [nm].
    fwhm_nm : float
        Width of the corrected band [nm].
    coefficients : (n_mosaic,) ndarray
        Weight of each mosaic position (vendor band index order) [unitless].
    """

    wavelength_nm: float
    fwhm_nm: float
    coefficients: NDArray[np.float64] = field(repr=False)


@dataclass(frozen=True)
class CorrectionMatrix:
    """A vendor spectral correction (``hsi_reflectance`` or ``hsi_irradiance``).

    ``matrix`` is ``(n_virtual, n_mosaic)``: corrected band *v* = Σₖ matrix[v, k] · band at mosaic
    position *k*.
    """

    name: str
    kind: str
    virtual_bands: tuple[VirtualBand, ...]

    @property
    def matrix(self) -> NDArray[np.float64]:
        """Coefficients as an ``(n_virtual, n_mosaic)`` array [unitless]."""
        return np.stack([vb.coefficients for vb in self.virtual_bands])

    @property
    def wavelength_nm(self) -> NDArray[np.float64]:
        """Centre wavelengths of the virtual bands [nm]."""
        return np.array([vb.wavelength_nm for vb in self.virtual_bands])


@dataclass(frozen=True)
class OpticalComponent:
    """A filter or window in front of the sensor with its measured transmission."""

    kind: str
    description: str
    sample_points_nm: NDArray[np.float64] = field(repr=False)
    transmission: NDArray[np.float64] = field(repr=False)


@dataclass(frozen=True)
class CameraModel:
    """A snapshot-mosaic hyperspectral camera.

    Attributes
    ----------
    name : str
        Built-in name (``"vnir"``, ``"swir"``) or the XML file stem.
    sensor_type : str
        Vendor sensor type (``CMV2K``, ``CDL640``).
    sensor_rows, sensor_cols : int
        Full sensor size [pixels].
    bit_depth : int
        ADC bit depth [bits].
    filter_offset_row, filter_offset_col : int
        Offset of the filter area on the sensor [pixels].
    filter_rows, filter_cols : int
        Size of the filter area [pixels].
    pattern_rows, pattern_cols : int
        Mosaic pattern size [pixels].
    sample_points_nm : (n_samples,) ndarray
        Wavelength grid of the band responses [nm].
    bands : tuple of Band
        Every band in vendor index order, selected or not.
    correction_matrices : dict
        Vendor spectral corrections by name.
    optical_components : tuple of OpticalComponent
        Filters in the optical path.
    overall_gain : float
        Vendor overall gain [counts per electron, as the XML gives it].
    full_well_capacity_e : float or None
        Full-well capacity [electrons], where the XML gives it.
    source : str
        Path or resource name the model was read from.
    """

    name: str
    sensor_type: str
    sensor_rows: int
    sensor_cols: int
    bit_depth: int
    filter_offset_row: int
    filter_offset_col: int
    filter_rows: int
    filter_cols: int
    pattern_rows: int
    pattern_cols: int
    sample_points_nm: NDArray[np.float64] = field(repr=False)
    bands: tuple[Band, ...] = field(repr=False)
    correction_matrices: dict[str, CorrectionMatrix] = field(repr=False)
    optical_components: tuple[OpticalComponent, ...] = field(repr=False)
    overall_gain: float = 1.0
    full_well_capacity_e: float | None = None
    source: str = ""
    saturation_value_counts: float | None = None

    @property
    def saturation_count(self) -> int:
        """Largest digital count the ADC can report, ``2**bit_depth - 1`` [counts]."""
        return int(2**self.bit_depth - 1)

    @property
    def saturation_value(self) -> int:
        """Count from which the camera's response is unreliable [counts]: the driver's sidecar
        ``saturation_value`` where known (the real SWIR camera: 7100 of 8191), else :attr:`saturation_count`.

        Calibration normalizes by it (D_I, eq. 3) and flags counts at or above it; simulated frames
        still reach the ADC maximum, as the measured dark frame does.
        """
        if self.saturation_value_counts is None:
            return self.saturation_count
        return int(self.saturation_value_counts)

    @property
    def n_mosaic(self) -> int:
        """Number of mosaic positions (bands in the pattern, selected or not)."""
        return self.pattern_rows * self.pattern_cols

    @property
    def selected_bands(self) -> tuple[Band, ...]:
        """Selected bands sorted by centre wavelength (the cube's band order)."""
        chosen = [b for b in self.bands if b.selected]
        return tuple(sorted(chosen, key=lambda b: b.wavelength_nm))

    @property
    def n_bands(self) -> int:
        """Number of selected bands = bands of a demosaiced cube."""
        return len(self.selected_bands)

    @property
    def wavelength_nm(self) -> NDArray[np.float64]:
        """Centre wavelengths of the selected bands, ascending [nm]."""
        return np.array([b.wavelength_nm for b in self.selected_bands])

    @property
    def fwhm_nm(self) -> NDArray[np.float64]:
        """FWHM of the selected bands, cube order [nm]."""
        return np.array([b.fwhm_nm for b in self.selected_bands])

    @property
    def qe(self) -> NDArray[np.float64]:
        """Peak quantum efficiency of the selected bands, cube order [0–1]."""
        return np.array([b.qe for b in self.selected_bands])

    @property
    def mosaic_positions(self) -> NDArray[np.int64]:
        """``(n_bands, 2)`` (row, col) mosaic position of each selected band, cube order."""
        return np.array([[b.mosaic_row, b.mosaic_col] for b in self.selected_bands], dtype=np.int64)

    @property
    def band_indices(self) -> NDArray[np.int64]:
        """Vendor index of each selected band, cube order."""
        return np.array([b.index for b in self.selected_bands], dtype=np.int64)

    @property
    def responses(self) -> NDArray[np.float64]:
        """``(n_bands, n_samples)`` spectral responses of the selected bands [QE]."""
        return np.stack([b.response for b in self.selected_bands])

    @property
    def mosaic_grid_shape(self) -> tuple[int, int]:
        """Whole mosaic cells inside the filter area, (rows, cols)."""
        return self.filter_rows // self.pattern_rows, self.filter_cols // self.pattern_cols

    def cube_shape(self, *, border: int = 1) -> tuple[int, int, int]:
        """Shape of a demosaiced cube, (rows, cols, bands).

        Parameters
        ----------
        border : int
            Mosaic cells dropped at each edge (1 matches the HYPER DRIVE dataset:
            215×407×24 for the VNIR camera, 168×211×9 for the SWIR camera).
        """
        rows, cols = self.mosaic_grid_shape
        return rows - 2 * border, cols - 2 * border, self.n_bands


def _text(elem: ET.Element, tag: str, source: str) -> str:
    child = elem.find(tag)
    if child is None or child.text is None or not child.text.strip():
        raise SensorFileError(
            f"{source}: element <{elem.tag}> has no <{tag}>; the file is truncated or not a vendor sensor calibration"
        )
    return child.text.strip()


def _number(elem: ET.Element, tag: str, source: str) -> float:
    raw = _text(elem, tag, source)
    try:
        value = float(raw)
    except ValueError:
        raise SensorFileError(f"{source}: <{tag}> in <{elem.tag}> is {raw!r}, not a number") from None
    if not np.isfinite(value):
        raise SensorFileError(f"{source}: <{tag}> in <{elem.tag}> is {raw!r}, not a finite number")
    return value


def _integer(elem: ET.Element, tag: str, source: str, low: int, high: int) -> int:
    value = _number(elem, tag, source)
    if value != int(value) or not low <= value <= high:
        raise SensorFileError(f"{source}: <{tag}> in <{elem.tag}> is {value!r}; expected an integer in [{low}, {high}]")
    return int(value)


def _values(elem: ET.Element | None, what: str, source: str) -> NDArray[np.float64]:
    if elem is None:
        raise SensorFileError(f"{source}: missing <{what}> element")
    raw = elem.get("values")
    if raw is None:
        raise SensorFileError(f"{source}: <{what}> has no 'values' attribute")
    try:
        arr = np.array(raw.split(), dtype=np.float64)
    except ValueError:
        raise SensorFileError(f"{source}: <{what}> holds a value that is not a number") from None
    expected = elem.get("nr_elements")
    if expected is not None and (not expected.strip().isdigit() or int(expected) != arr.size):
        raise SensorFileError(
            f"{source}: <{what}> declares {expected} values but holds {arr.size}; the file is truncated or edited"
        )
    if not np.all(np.isfinite(arr)):
        raise SensorFileError(f"{source}: <{what}> holds NaN or inf")
    return arr


def _parse(root: ET.Element, name: str, source: str) -> CameraModel:
    if root.tag != "sensor_calibration":
        raise SensorFileError(f"{source}: root element is <{root.tag}>, expected <sensor_calibration>")
    info = root.find("sensor_info")
    if info is None:
        raise SensorFileError(f"{source}: missing <sensor_info>")
    zone = root.find("filter_info/filter_zones/filter_zone")
    if zone is None:
        raise SensorFileError(f"{source}: missing <filter_info>/<filter_zones>/<filter_zone>")
    if zone.get("layout", "MOSAIC") != "MOSAIC":
        raise SensorFileError(f"{source}: filter zone layout {zone.get('layout')!r} is not supported (only MOSAIC)")
    area = zone.find("filter_area")
    if area is None:
        raise SensorFileError(f"{source}: missing <filter_area> in <filter_zone>")
    samples = _values(root.find("filter_info/calibration_info/sample_points_nm"), "sample_points_nm", source)
    pattern_rows = _integer(zone, "pattern_height", source, 1, MAX_PATTERN_SIDE)
    pattern_cols = _integer(zone, "pattern_width", source, 1, MAX_PATTERN_SIDE)
    band_elems = zone.findall("bands/band")
    if not band_elems:
        raise SensorFileError(f"{source}: <bands> holds no <band>")
    bands = []
    for be in band_elems:
        try:
            index = int(be.get("index", ""))
        except ValueError:
            raise SensorFileError(f"{source}: a <band> has no integer 'index' attribute") from None
        if not 0 <= index < pattern_rows * pattern_cols:
            raise SensorFileError(f"{source}: band index {index} outside the {pattern_rows}×{pattern_cols} mosaic")
        peak = be.find("peaks/peak")
        if peak is None:
            raise SensorFileError(f"{source}: band {index} has no <peaks>/<peak>")
        response = _values(be.find("response"), f"response of band {index}", source)
        if response.size != samples.size:
            raise SensorFileError(
                f"{source}: band {index} response has {response.size} values for {samples.size} sample points"
            )
        bands.append(
            Band(
                index=index,
                wavelength_nm=_number(peak, "wavelength_nm", source),
                fwhm_nm=_number(peak, "fwhm_nm", source),
                qe=_number(peak, "QE", source),
                mosaic_row=index // pattern_cols,
                mosaic_col=index % pattern_cols,
                response=response,
                selected=be.get("selected", "true").lower() == "true",
            )
        )
    bands.sort(key=lambda b: b.index)
    if len({b.index for b in bands}) != len(bands):
        raise SensorFileError(f"{source}: duplicate band indices")
    matrices: dict[str, CorrectionMatrix] = {}
    for cm in root.findall("system_info/spectral_correction_info/correction_matrices/correction_matrix"):
        cm_name = _text(cm, "name", source)
        vbs = []
        for vb in cm.findall("virtual_bands/virtual_band"):
            coeffs = _values(vb.find("coefficients"), f"coefficients of {cm_name}", source)
            if coeffs.size != pattern_rows * pattern_cols:
                raise SensorFileError(
                    f"{source}: {cm_name} virtual band has {coeffs.size} coefficients for a {pattern_rows}×{pattern_cols} mosaic"
                )
            vbs.append(VirtualBand(_number(vb, "wavelength_nm", source), _number(vb, "fwhm_nm", source), coeffs))
        kind_elem = cm.find("type")
        kind = kind_elem.text.strip() if kind_elem is not None and kind_elem.text else cm_name
        matrices[cm_name] = CorrectionMatrix(cm_name, kind, tuple(vbs))
    optics = []
    for oc in root.findall("system_info/optical_components/optical_component"):
        kind_elem = oc.find("type")
        desc_elem = oc.find("description")
        optics.append(
            OpticalComponent(
                kind=kind_elem.text.strip() if kind_elem is not None and kind_elem.text else "",
                description=desc_elem.text.strip() if desc_elem is not None and desc_elem.text else "",
                sample_points_nm=_values(oc.find("sample_points_nm"), "optical component sample_points_nm", source),
                transmission=_values(oc.find("response"), "optical component response", source),
            )
        )
    fwc = info.find("full_well_capacity_e")
    side = MAX_SENSOR_SIDE
    sensor_rows = _integer(info, "height_px", source, 1, side)
    sensor_cols = _integer(info, "width_px", source, 1, side)
    geometry = {tag: _integer(area, tag, source, 0, side) for tag in ("offset_y", "offset_x", "height", "width")}
    if (
        geometry["offset_y"] + geometry["height"] > sensor_rows
        or geometry["offset_x"] + geometry["width"] > sensor_cols
        or geometry["height"] < pattern_rows
        or geometry["width"] < pattern_cols
    ):
        raise SensorFileError(
            f"{source}: filter area {geometry} does not hold one {pattern_rows}×{pattern_cols} mosaic cell inside "
            f"the {sensor_rows}×{sensor_cols} sensor"
        )
    gain = _number(info, "overall_gain", source) if info.find("overall_gain") is not None else 1.0
    full_well = _number(info, "full_well_capacity_e", source) if fwc is not None else None
    if gain <= 0 or (full_well is not None and full_well <= 0):
        raise SensorFileError(f"{source}: overall_gain and full_well_capacity_e must be > 0")
    return CameraModel(
        name=name,
        sensor_type=info.get("sensor_type", ""),
        sensor_rows=sensor_rows,
        sensor_cols=sensor_cols,
        bit_depth=_integer(info, "bit_depth", source, 1, MAX_BIT_DEPTH),
        filter_offset_row=geometry["offset_y"],
        filter_offset_col=geometry["offset_x"],
        filter_rows=geometry["height"],
        filter_cols=geometry["width"],
        pattern_rows=pattern_rows,
        pattern_cols=pattern_cols,
        sample_points_nm=samples,
        bands=tuple(bands),
        correction_matrices=matrices,
        optical_components=tuple(optics),
        overall_gain=gain,
        full_well_capacity_e=full_well,
        source=source,
    )


@cache
def _load_builtin(name: str) -> CameraModel:
    import dataclasses

    data = resources.files("hyperdrive.data.hyper_drive")
    text = data.joinpath(BUILTIN_CAMERAS[name]).read_text(encoding="utf-8")
    model = _parse_text(text, name, f"<built-in {name}: {BUILTIN_CAMERAS[name]}>")
    sidecar = ET.fromstring(data.joinpath(BUILTIN_SIDECARS[name]).read_text(encoding="utf-8"))
    fmt = sidecar.find(".//data_format")
    value = None if fmt is None else fmt.get("saturation_value")
    if value is None:
        return model
    return dataclasses.replace(model, saturation_value_counts=float(value))


def _parse_text(text: str, name: str, source: str) -> CameraModel:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise SensorFileError(f"{source}: not well-formed XML ({exc}); the file is truncated or corrupt") from None
    except (RecursionError, LookupError, ValueError) as exc:
        raise SensorFileError(f"{source}: cannot parse the XML ({type(exc).__name__}: {exc})") from None
    return _parse(root, name, source)


def load_camera(name_or_path: str | Path) -> CameraModel:
    """Load a camera model by built-in name or from a vendor sensor-calibration XML.

    Parameters
    ----------
    name_or_path : str or Path
        ``"vnir"`` (XIMEA SNAPSHOT NIR, 24 selected bands 670–949 nm), ``"swir"`` (IMEC SNAPSHOT
        SWIR, 9 bands 1122–1657 nm), or a path to a ``sensor_calibration`` XML file.

    Returns
    -------
    CameraModel

    Memory bound: the XML text and its element tree, about 40× the file (a file is at most
    :data:`MAX_CAMERA_XML_BYTES`); the arrays it keeps are a few hundred KiB.

    Raises
    ------
    SensorFileError
        The file is missing, not a regular file, larger than :data:`MAX_CAMERA_XML_BYTES`,
        malformed or truncated, or a number is not finite or out of range (bit depth 1–32,
        sensor sides ≤ 65536, filter area inside the sensor); the message names the file and element.

    Examples
    --------
    >>> cam = load_camera("vnir")
    >>> cam.cube_shape()
    (215, 407, 24)
    """
    key = str(name_or_path)
    if key.lower() in BUILTIN_CAMERAS:
        return _load_builtin(key.lower())
    path = Path(name_or_path)
    if not path.exists():
        raise SensorFileError(f"{path}: no such camera file; use one of {sorted(BUILTIN_CAMERAS)} or a vendor XML path")
    regular_file(path, SensorFileError, "camera file", max_bytes=MAX_CAMERA_XML_BYTES)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SensorFileError(f"{path}: cannot read camera file ({exc})") from None
    return _parse_text(text, path.stem, str(path))
