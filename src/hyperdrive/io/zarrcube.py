"""Cubes as labelled zarr stores (xarray): dims ``row``, ``col``, ``band``, a ``wavelength`` coordinate [nm].

Layout of ``<name>.zarr``: data variable ``cube`` (row, col, band) float32 with attribute ``units``
(``"reflectance"``, ``"counts"``, ...), coordinate ``wavelength`` (band) float64 [nm], optional
coordinate ``fwhm`` (band) float64 [nm], optional data variable ``mask`` (row, col, band) uint8, and
store attributes ``format`` = ``"hyperdrive-cube"``, ``version`` and ``metadata`` (a JSON object as
text). Any tool that reads zarr with xarray sees a labelled cube:

>>> import xarray as xr
>>> xr.open_zarr("frame.zarr").cube.sel(band=0)  # doctest: +SKIP
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from hyperdrive._util import TEMP_MARK, naming_disk_full, temp_prefix
from hyperdrive.errors import InputError
from hyperdrive.io.errors import CubeFileError
from hyperdrive.io.npzio import CubeRecord

__all__ = ["DIMS", "load_cube_zarr", "save_cube_zarr"]

_FORMAT = "hyperdrive-cube"
_VERSION = 1

#: dimension names of the ``cube`` and ``mask`` variables
DIMS = ("row", "col", "band")


def save_cube_zarr(path: str | Path, record: CubeRecord) -> Path:
    """Write ``record`` as a zarr store, built in a temporary folder beside it and renamed onto it.

    Parameters
    ----------
    path : str or Path
        Target store; ``.zarr`` is appended when missing. An existing store there is replaced.
    record : CubeRecord

    Returns
    -------
    Path
        The written store (a folder).
    """
    import xarray as xr

    target = Path(path)
    if target.suffix != ".zarr":
        target = target.with_name(target.name + ".zarr")
    target.parent.mkdir(parents=True, exist_ok=True)
    coords: dict[str, Any] = {"wavelength": ("band", record.wavelength_nm, {"units": "nm"})}
    if record.fwhm_nm is not None:
        coords["fwhm"] = ("band", record.fwhm_nm, {"units": "nm"})
    data: dict[str, Any] = {"cube": (DIMS, record.cube, {"units": record.units})}
    if record.mask is not None:
        data["mask"] = (DIMS, record.mask, {"bits": "1 saturated, 2 denominator, 4 bad input"})
    attrs = {"format": _FORMAT, "version": _VERSION, "metadata": json.dumps(record.metadata)}
    ds = xr.Dataset(data, coords=coords, attrs=attrs)
    with naming_disk_full(target):
        tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(target.name), suffix=TEMP_MARK, dir=target.parent))
        try:
            ds.to_zarr(tmp / "store.zarr", mode="w", consolidated=False)
            old = None
            if target.exists():  # a folder cannot be renamed onto a non-empty one: move the old one aside first
                old = tmp / "old.zarr"
                os.replace(target, old)
            os.replace(tmp / "store.zarr", target)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return target


def _array(ds: Any, name: str, where: Path) -> np.ndarray[Any, Any]:
    try:
        return np.asarray(ds[name].values)
    except Exception as exc:  # zarr raises assorted types on a damaged chunk
        raise CubeFileError(f"{where}: cannot read {name!r} ({type(exc).__name__}: {exc})") from None


def load_cube_zarr(path: str | Path) -> CubeRecord:
    """Read a cube written by :func:`save_cube_zarr`.

    Raises
    ------
    CubeFileError
        Missing or unreadable store, no ``cube`` (row, col, band) variable or ``wavelength``
        coordinate, NaN/inf wavelengths, metadata that is not a JSON object; the message names the store.
    """
    import xarray as xr

    p = Path(path)
    if not p.is_dir():
        raise CubeFileError(f"{p}: no such zarr cube store (a folder)")
    try:
        ds = xr.open_zarr(p, chunks=None, consolidated=False)
    except Exception as exc:  # zarr and xarray raise assorted types on a foreign or damaged store
        raise CubeFileError(f"{p}: cannot open zarr cube store ({type(exc).__name__}: {exc})") from None
    with ds:
        if "cube" not in ds.data_vars or tuple(ds["cube"].dims) != DIMS:
            raise CubeFileError(f"{p}: not a hyperdrive cube store (needs a 'cube' variable with dims {DIMS})")
        if "wavelength" not in ds.coords:
            raise CubeFileError(f"{p}: cube store has no 'wavelength' coordinate [nm]")
        cube = _array(ds, "cube", p)
        wl = _array(ds, "wavelength", p)
        fwhm = _array(ds, "fwhm", p) if "fwhm" in ds.coords else None
        mask = _array(ds, "mask", p) if "mask" in ds.data_vars else None
        units = str(ds["cube"].attrs.get("units", ""))
        meta_text = ds.attrs.get("metadata", "{}")
    for name, arr in (("wavelength", wl), ("fwhm", fwhm)):
        if arr is not None and (arr.dtype.kind not in "iuf" or not np.all(np.isfinite(arr))):
            raise CubeFileError(f"{p}: coordinate {name!r} must be finite numbers [nm]; the store is corrupt")
    if cube.dtype.kind not in "iuf" or (mask is not None and mask.dtype.kind != "u"):
        raise CubeFileError(f"{p}: 'cube' must hold real numbers and 'mask' unsigned integers")
    try:
        metadata = json.loads(str(meta_text))
    except (ValueError, RecursionError) as exc:
        raise CubeFileError(f"{p}: attribute 'metadata' is not JSON ({exc})") from None
    if not isinstance(metadata, dict):
        raise CubeFileError(f"{p}: attribute 'metadata' must be a JSON object")
    try:
        return CubeRecord(cube, wl, fwhm, units=units, metadata=metadata, mask=mask)
    except InputError as exc:
        raise CubeFileError(f"{p}: inconsistent cube store ({exc})") from None
