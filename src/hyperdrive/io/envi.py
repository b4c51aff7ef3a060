"""ENVI cubes (``<stem>.hdr`` + ``<stem>.img``, BSQ) through :mod:`spectral`.

The header carries ``wavelength``, ``fwhm``, ``wavelength units = nm`` and ``data units`` so
ENVI-compatible viewers show the bands; our metadata (a JSON object) rides in the custom field
``hyperdrive metadata`` as base64 text, because ENVI header values may not contain braces or commas.
An optional validity mask is a second ENVI image ``<stem>_mask.hdr`` (uint8).
"""

from __future__ import annotations

import base64
import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import spectral.io.envi as spy_envi
from spectral.utilities.errors import NaNValueWarning

from hyperdrive._util import TEMP_MARK, naming_disk_full, temp_prefix
from hyperdrive.io.errors import CubeFileError
from hyperdrive.io.npzio import CubeRecord

__all__ = ["load_cube_envi", "save_cube_envi"]

_META_KEY = "hyperdrive metadata"


def _stem(path: str | Path) -> Path:
    p = Path(path)
    return p.with_suffix("") if p.suffix in {".hdr", ".img"} else p


def _write_image(stem: Path, data: np.ndarray[Any, Any], metadata: dict[str, Any]) -> None:
    """Write ``stem.hdr``/``stem.img`` via a temporary folder beside them; the header lands last."""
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


def load_cube_envi(path: str | Path) -> CubeRecord:
    """Read an ENVI cube written by :func:`save_cube_envi` (or any ENVI image with wavelengths).

    Raises
    ------
    CubeFileError
        Missing or malformed header / data file; the message names the file.
    """
    stem = _stem(path)
    hdr, img = stem.with_suffix(".hdr"), stem.with_suffix(".img")
    if not hdr.is_file() or not img.is_file():
        raise CubeFileError(f"{hdr}: ENVI cube needs both {hdr.name} and {img.name}")
    try:
        image = spy_envi.open(str(hdr), str(img))
        with warnings.catch_warnings():
            # reflectance cubes hold NaN on purpose (invalid pixels)
            warnings.simplefilter("ignore", NaNValueWarning)
            cube = np.array(image.load(), dtype=np.float32)
        header = image.metadata
    except (spy_envi.EnviException, OSError, ValueError) as exc:
        raise CubeFileError(f"{hdr}: cannot read ENVI cube ({exc})") from None
    if "wavelength" not in header:
        raise CubeFileError(f"{hdr}: ENVI header has no 'wavelength' field")
    payload: dict[str, Any] = {"units": header.get("data units", ""), "metadata": {}, "has_fwhm": "fwhm" in header}
    if _META_KEY in header:
        try:
            payload = json.loads(base64.b64decode(header[_META_KEY]).decode("utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise CubeFileError(f"{hdr}: field '{_META_KEY}' is not base64 JSON ({exc})") from None
    mask = None
    mask_stem = stem.with_name(stem.name + "_mask")
    if mask_stem.with_suffix(".hdr").is_file():
        mask_image = spy_envi.open(str(mask_stem.with_suffix(".hdr")), str(mask_stem.with_suffix(".img")))
        mask = np.array(mask_image.load(), dtype=np.uint8)
    fwhm = np.array(header["fwhm"], dtype=np.float64) if payload.get("has_fwhm") and "fwhm" in header else None
    return CubeRecord(
        cube=cube,
        wavelength_nm=np.array(header["wavelength"], dtype=np.float64),
        fwhm_nm=fwhm,
        units=str(payload.get("units", "")),
        metadata=dict(payload.get("metadata", {})),
        mask=mask,
    )
