"""ENVI cubes (``<stem>.hdr`` + ``<stem>.img``, BSQ) through :mod:`spectral`.

The header carries ``wavelength``, ``fwhm``, ``wavelength units = nm`` and ``data units`` so
ENVI-compatible viewers show the bands; our metadata (a JSON object) rides in the custom field
``hyperdrive metadata`` as base64 text, because ENVI header values may not contain braces or commas.
An optional validity mask is a second ENVI image ``<stem>_mask.hdr`` (uint8).

Memory bound of :func:`load_cube_envi`: about three times the data file's size (spectral's read
buffer, its copy, and the float32 cube), and the same for the mask. Both files must be regular files, the header at most
:data:`MAX_HEADER_BYTES`; the declared lines × samples × bands must fit in the data file before
it is read, and wavelengths must be finite.
"""

from __future__ import annotations

import base64
import json
import math
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import spectral.io.envi as spy_envi
from numpy.typing import NDArray
from spectral.io.spyfile import SpyFile
from spectral.utilities.errors import NaNValueWarning

from hyperdrive._util import TEMP_MARK, naming_disk_full, sweep_stale_temps, temp_prefix
from hyperdrive.errors import InputError
from hyperdrive.io._guard import regular_file
from hyperdrive.io.errors import CubeFileError
from hyperdrive.io.npzio import CubeRecord

__all__ = ["load_cube_envi", "save_cube_envi"]

_META_KEY = "hyperdrive metadata"
#: largest ENVI header accepted [bytes]
MAX_HEADER_BYTES = 16 << 20


def _stem(path: str | Path) -> Path:
    p = Path(path)
    return p.with_suffix("") if p.suffix in {".hdr", ".img"} else p


def _write_image(stem: Path, data: np.ndarray[Any, Any], metadata: dict[str, Any]) -> None:
    """Write ``stem.hdr``/``stem.img`` via a temporary folder beside them; the header lands last."""
    sweep_stale_temps(stem.parent)
    tmp_dir = tempfile.TemporaryDirectory(prefix=temp_prefix(stem.name), suffix=TEMP_MARK, dir=stem.parent)
    with tmp_dir as tmp, naming_disk_full(stem.with_suffix(".img")):
        tmp_hdr = Path(tmp) / (stem.name + ".hdr")
        spy_envi.save_image(
            str(tmp_hdr), data, dtype=data.dtype, interleave="bsq", metadata=metadata, force=True, ext=".img"
        )
        os.replace(tmp_hdr.with_suffix(".img"), stem.with_suffix(".img"))
        os.replace(tmp_hdr, stem.with_suffix(".hdr"))


def save_cube_envi(path: str | Path, record: CubeRecord) -> Path:
    """Write ``record`` as an ENVI BSQ image (float32) with wavelengths, FWHM and metadata.

    Parameters
    ----------
    path : str or Path
        ``<stem>.hdr`` (or the stem); ``<stem>.img`` is written beside it.
    record : CubeRecord

    Returns
    -------
    Path
        The header file.
    """
    stem = _stem(path)
    stem.parent.mkdir(parents=True, exist_ok=True)
    payload = json.dumps({"units": record.units, "metadata": record.metadata, "has_fwhm": record.fwhm_nm is not None})
    meta: dict[str, Any] = {
        "wavelength": [repr(float(w)) for w in record.wavelength_nm],
        "wavelength units": "nm",
        "data units": record.units,
        "description": f"hyperdrive cube ({record.units})",
        _META_KEY: base64.b64encode(payload.encode("utf-8")).decode("ascii"),
    }
    if record.fwhm_nm is not None:
        meta["fwhm"] = [repr(float(w)) for w in record.fwhm_nm]
    if record.mask is not None:
        _write_image(stem.with_name(stem.name + "_mask"), record.mask, {"description": "hyperdrive validity mask"})
    _write_image(stem, record.cube, meta)
    return stem.with_suffix(".hdr")


def _open_image(stem: Path, what: str, dtype_out: type[np.generic]) -> np.ndarray[Any, Any]:
    """Values of ``stem.hdr``/``stem.img`` as ``dtype_out``, after checking file types and declared sizes."""
    hdr, img = stem.with_suffix(".hdr"), stem.with_suffix(".img")
    regular_file(hdr, CubeFileError, f"ENVI {what} header", max_bytes=MAX_HEADER_BYTES)
    size = regular_file(img, CubeFileError, f"ENVI {what} data file")
    try:
        image = spy_envi.open(str(hdr), str(img))
    except Exception as exc:  # spectral raises assorted types (KeyError, TypeError, ...) on a bad header
        raise CubeFileError(f"{hdr}: cannot read ENVI {what} header ({type(exc).__name__}: {exc})") from None
    if not isinstance(image, SpyFile):
        raise CubeFileError(f"{hdr}: ENVI file is a spectral library, not an image {what}")
    dtype = np.dtype(image.dtype)
    if dtype.kind not in "biuf":
        raise CubeFileError(f"{hdr}: ENVI data type {dtype} is not real numbers")
    shape = (int(image.nrows), int(image.ncols), int(image.nbands))
    declared = int(image.offset) + math.prod(shape) * dtype.itemsize
    if min(shape) < 1 or int(image.offset) < 0 or declared > size:
        raise CubeFileError(
            f"{img}: header declares {shape[0]} lines × {shape[1]} samples × {shape[2]} bands of {dtype} "
            f"after a {image.offset}-byte offset = {declared} bytes, but the file is {size} bytes "
            "(truncated, or the header was edited)"
        )
    try:
        with warnings.catch_warnings():
            # reflectance cubes hold NaN on purpose (invalid pixels)
            warnings.simplefilter("ignore", NaNValueWarning)
            with np.errstate(all="ignore"):
                return np.array(image.load(dtype=dtype_out), dtype=dtype_out)
    except Exception as exc:  # spectral/NumPy errors of a damaged data file
        raise CubeFileError(f"{img}: cannot read ENVI {what} data ({type(exc).__name__}: {exc})") from None


def _vector(header: dict[str, Any], key: str, hdr: Path) -> NDArray[np.float64]:
    try:
        values = np.array(header[key], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise CubeFileError(f"{hdr}: ENVI field {key!r} is not a list of numbers ({exc})") from None
    if not np.all(np.isfinite(values)):
        raise CubeFileError(f"{hdr}: ENVI field {key!r} holds NaN or inf [nm]; fix the header")
    return values


def load_cube_envi(path: str | Path) -> CubeRecord:
    """Read an ENVI cube written by :func:`save_cube_envi` (or any ENVI image with wavelengths).

    Memory: about three times the data file's size (see the module docstring).

    Raises
    ------
    CubeFileError
        Missing, non-regular, truncated or malformed header / data / mask file, a non-real data
        type, NaN/inf wavelengths or FWHM, or a mask of another shape; the message names the file.
    """
    stem = _stem(path)
    hdr, img = stem.with_suffix(".hdr"), stem.with_suffix(".img")
    if not hdr.exists() or not img.exists():
        raise CubeFileError(f"{hdr}: ENVI cube needs both {hdr.name} and {img.name}")
    cube = _open_image(stem, "cube", np.float32)
    try:
        header = spy_envi.read_envi_header(str(hdr))
    except Exception as exc:  # pragma: no cover - the same header was just parsed by _open_image
        raise CubeFileError(f"{hdr}: cannot read ENVI header ({exc})") from None
    if "wavelength" not in header:
        raise CubeFileError(f"{hdr}: ENVI header has no 'wavelength' field")
    payload: Any = {"units": header.get("data units", ""), "metadata": {}, "has_fwhm": "fwhm" in header}
    if _META_KEY in header:
        try:
            payload = json.loads(base64.b64decode(str(header[_META_KEY])).decode("utf-8"))
        except (ValueError, UnicodeDecodeError, RecursionError) as exc:
            raise CubeFileError(f"{hdr}: field '{_META_KEY}' is not base64 JSON ({exc})") from None
        if not isinstance(payload, dict) or not isinstance(payload.get("metadata", {}), dict):
            raise CubeFileError(f"{hdr}: field '{_META_KEY}' is not a JSON object with a 'metadata' object")
    mask = None
    mask_stem = stem.with_name(stem.name + "_mask")
    if mask_stem.with_suffix(".hdr").exists():
        mask = _open_image(mask_stem, "mask", np.uint8)
    fwhm = _vector(header, "fwhm", hdr) if payload.get("has_fwhm") and "fwhm" in header else None
    try:
        return CubeRecord(
            cube=cube,
            wavelength_nm=_vector(header, "wavelength", hdr),
            fwhm_nm=fwhm,
            units=str(payload.get("units", "")),
            metadata=dict(payload.get("metadata", {})),
            mask=mask,
        )
    except InputError as exc:
        raise CubeFileError(f"{hdr}: inconsistent ENVI cube ({exc})") from None
