"""Cubes with metadata in NumPy ``.npz`` files (no pickle).

Layout of a cube file: ``cube`` (rows, cols, bands) float32, ``wavelength_nm`` (bands,) float64,
optional ``fwhm_nm`` (bands,) float64, optional ``mask`` (rows, cols, bands) uint8, and ``meta`` —
a 0-d unicode array holding a JSON object ``{"units": ..., "metadata": {...}}``. Files load with
``allow_pickle=False``.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import atomic_path
from hyperdrive.errors import InputError
from hyperdrive.io._guard import MAX_ARRAY_BYTES, READ_ERRORS, load_npz_member, regular_file
from hyperdrive.io.errors import CubeFileError

__all__ = ["CubeRecord", "load_cube_npz", "save_cube_npz"]

_FORMAT = "hyperdrive-cube"
_VERSION = 1


@dataclass(frozen=True, eq=False)
class CubeRecord:
    """A cube with the metadata that travels with it through every file format.

    Attributes
    ----------
    cube : (rows, cols, bands) float32 ndarray
        Values (reflectance [0–1] or counts [counts], see ``units``).
    wavelength_nm : (bands,) float64 ndarray
        Band centre wavelengths [nm].
    fwhm_nm : (bands,) float64 ndarray or None
        Band widths [nm].
    units : str
        What the values are (``"reflectance"``, ``"counts"``, ...).
    metadata : dict
        JSON-serialisable extra fields (frame name, timestamps [ns], integration times [ms], ...).
    mask : (rows, cols, bands) uint8 ndarray or None
        Validity bit mask (1 saturated, 2 denominator, 4 bad input).
    """

    cube: NDArray[np.float32]
    wavelength_nm: NDArray[np.float64]
    fwhm_nm: NDArray[np.float64] | None = None
    units: str = "reflectance"
    metadata: dict[str, Any] = field(default_factory=dict)
    mask: NDArray[np.uint8] | None = None

    def __post_init__(self) -> None:
        cube = np.asarray(self.cube)
        if cube.ndim != 3:
            raise InputError(f"a cube is (rows, cols, bands); got shape {cube.shape}")
        object.__setattr__(self, "cube", cube.astype(np.float32, copy=False))
        wl = np.asarray(self.wavelength_nm, dtype=np.float64).reshape(-1)
        if wl.size != cube.shape[2]:
            raise InputError(f"{wl.size} wavelengths for a cube with {cube.shape[2]} bands")
        object.__setattr__(self, "wavelength_nm", wl)
        if self.fwhm_nm is not None:
            fwhm = np.asarray(self.fwhm_nm, dtype=np.float64).reshape(-1)
            if fwhm.size != cube.shape[2]:
                raise InputError(f"{fwhm.size} FWHM values for a cube with {cube.shape[2]} bands")
            object.__setattr__(self, "fwhm_nm", fwhm)
        if self.mask is not None:
            mask = np.asarray(self.mask)
            if mask.shape != cube.shape:
                raise InputError(f"mask shape {mask.shape} differs from cube shape {cube.shape}")
            object.__setattr__(self, "mask", mask.astype(np.uint8, copy=False))
        try:
            json.dumps(self.metadata, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise InputError(f"cube metadata must be JSON-serialisable without NaN ({exc})") from None

    def equals(self, other: CubeRecord) -> bool:
        """Whether every array and field matches exactly (NaN equal to NaN)."""

        def same(a: NDArray[Any] | None, b: NDArray[Any] | None) -> bool:
            if a is None or b is None:
                return a is None and b is None
            return a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")

        return (
            same(self.cube, other.cube)
            and same(self.wavelength_nm, other.wavelength_nm)
            and same(self.fwhm_nm, other.fwhm_nm)
            and same(self.mask, other.mask)
            and self.units == other.units
            and self.metadata == other.metadata
        )


def save_cube_npz(path: str | Path, record: CubeRecord, *, compress: bool = False) -> Path:
    """Write ``record`` to ``path`` (``.npz``) atomically.

    Parameters
    ----------
    path : str or Path
        Target file; ``.npz`` is appended when missing.
    record : CubeRecord
    compress : bool
        Use zip deflate (smaller, slower).

    Returns
    -------
    Path
        The written file.
    """
    target = Path(path)
    if target.suffix != ".npz":
        target = target.with_name(target.name + ".npz")
    meta = json.dumps({"format": _FORMAT, "version": _VERSION, "units": record.units, "metadata": record.metadata})
    arrays: dict[str, NDArray[Any]] = {
        "cube": record.cube,
        "wavelength_nm": record.wavelength_nm,
        "meta": np.array(meta),
    }
    if record.fwhm_nm is not None:
        arrays["fwhm_nm"] = record.fwhm_nm
    if record.mask is not None:
        arrays["mask"] = record.mask
    saver = np.savez_compressed if compress else np.savez
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        saver(fh, **arrays)  # type: ignore[arg-type]
    return target


def load_cube_npz(path: str | Path, *, max_bytes: int = MAX_ARRAY_BYTES) -> CubeRecord:
    """Read a cube written by :func:`save_cube_npz`.

    Memory bound: at most ``max_bytes`` plus the decoded arrays' float32/float64 conversions (the
    cube of a float32 file is not copied). Every entry's declared shape is checked against its zip
    entry's declared size, and the sum of those against ``max_bytes``, before any entry is inflated,
    so a zip bomb or an edited ``.npy`` header is refused without allocating.

    Parameters
    ----------
    path : str or Path
    max_bytes : int
        Largest total uncompressed size of the entries [bytes] (default 1 GiB).

    Raises
    ------
    CubeFileError
        Missing, corrupt, foreign or oversized file, not a regular file, NaN/inf wavelengths; the
        message names the file and entry.
    """
    p = Path(path)
    regular_file(p, CubeFileError, "cube file")
    try:
        archive = zipfile.ZipFile(p)
    except READ_ERRORS as exc:
        raise CubeFileError(f"{p}: cannot read cube file ({exc}); the file is truncated or not an .npz") from None
    with archive:
        try:
            infos = archive.infolist()
        except READ_ERRORS as exc:  # pragma: no cover - infolist reads nothing new
            raise CubeFileError(f"{p}: cannot list the .npz entries ({exc})") from None
        names = {i.filename.removesuffix(".npy") for i in infos if i.filename.endswith(".npy")}  # arrays only
        missing = {"cube", "wavelength_nm", "meta"} - names
        if missing:
            raise CubeFileError(f"{p}: not a hyperdrive cube file (missing entries {sorted(missing)})")
        wanted = [n for n in ("meta", "cube", "wavelength_nm", "fwhm_nm", "mask") if n in names]
        budget = int(max_bytes)
        total = sum(archive.getinfo(n + ".npy").file_size for n in wanted)
        if total > budget:
            raise CubeFileError(
                f"{p}: entries declare {total} bytes uncompressed, more than max_bytes={budget}; "
                "pass a larger max_bytes if the file is genuine"
            )
        arrays = {n: load_npz_member(archive, n, str(p), CubeFileError, budget=budget) for n in wanted}
    meta_arr = arrays.pop("meta")
    if meta_arr.shape != () or meta_arr.dtype.kind != "U":
        raise CubeFileError(f"{p}: 'meta' entry is not a 0-d text array (got {meta_arr.dtype} {meta_arr.shape})")
    try:
        meta = json.loads(str(meta_arr[()]))
    except (ValueError, RecursionError) as exc:
        raise CubeFileError(f"{p}: 'meta' entry is not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
        raise CubeFileError(f"{p}: 'meta' entry is not hyperdrive cube metadata")
    if not isinstance(meta.get("metadata", {}), dict):
        raise CubeFileError(f"{p}: 'meta' field 'metadata' must be a JSON object")
    for name, arr in arrays.items():
        kinds = "u" if name == "mask" else "iuf"
        if arr.dtype.kind not in kinds:
            raise CubeFileError(f"{p}: entry {name!r} has dtype {arr.dtype}; expected real numbers")
    for name in ("wavelength_nm", "fwhm_nm"):
        if name in arrays and not np.all(np.isfinite(arrays[name])):
            raise CubeFileError(f"{p}: entry {name!r} holds NaN or inf [nm]; the file is corrupt")
    try:
        return CubeRecord(
            cube=arrays["cube"],
            wavelength_nm=arrays["wavelength_nm"],
            fwhm_nm=arrays.get("fwhm_nm"),
            units=str(meta.get("units", "")),
            metadata=dict(meta.get("metadata", {})),
            mask=arrays.get("mask"),
        )
    except InputError as exc:
        raise CubeFileError(f"{p}: inconsistent cube file ({exc})") from None
