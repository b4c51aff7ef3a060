"""Cube files by suffix: one registry, :data:`CUBE_FORMATS`, that every command reads and writes through.

=========  ======  =============================================================  ===============
suffix     name    format                                                         wavelengths
=========  ======  =============================================================  ===============
``.npz``   npz     :class:`~hyperdrive.io.npzio.CubeRecord` (:mod:`~hyperdrive.io.npzio`)  stored
``.hdr``   envi    ENVI header + ``.img`` (:mod:`hyperdrive.io.envi`); ``.img`` read  stored
                   through its ``.hdr``
``.zarr``  zarr    labelled xarray store, dims row/col/band (:mod:`~hyperdrive.io.zarrcube`)  stored
``.npy``   npy     a plain (rows, cols, bands) float32 array; units and mask dropped  from ``default_camera``
=========  ======  =============================================================  ===============

>>> write_cube("frame.zarr", record)  # doctest: +SKIP
>>> cube, wavelength_nm, units = load_cube_file("frame.zarr")  # doctest: +SKIP

Add a format with one :class:`CubeFormat` entry in :data:`CUBE_FORMATS`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.errors import FileFormatError
from hyperdrive.io.npzio import CubeRecord

__all__ = [
    "CUBE_FORMATS",
    "CUBE_SUFFIXES",
    "CubeFormat",
    "cube_format",
    "cube_output_files",
    "load_cube_file",
    "read_cube_record",
    "read_npy",
    "write_cube",
    "write_cube_as",
]


def read_npy(path: str | Path, what: str = "array") -> NDArray[Any]:
    """Load a numeric ``.npy`` array without pickles.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file should hold, for the message (``"RGB image"``, ``"box mask"``, ...).

    Raises
    ------
    FileFormatError
        Missing, unreadable, not an ``.npy``, pickled objects, or a non-numeric dtype; the message
        names the file.
    """
    from hyperdrive.io._guard import load_npy

    p = Path(path)
    if not p.exists():
        raise FileFormatError(f"{p}: no such {what} file")
    try:  # regular files only, the header checked against the file's size before anything is read
        data = load_npy(p, FileFormatError)
    except FileFormatError as exc:
        raise FileFormatError(f"not a readable .npy {what}: {exc}; save it with numpy.save") from None
    if not isinstance(data, np.ndarray) or not (np.issubdtype(data.dtype, np.number) or data.dtype == np.bool_):
        raise FileFormatError(f"{p}: the {what} must be a numeric .npy array, got dtype {getattr(data, 'dtype', '?')}")
    return data


def _read_npz(path: Path) -> CubeRecord:
    from hyperdrive.io.npzio import load_cube_npz

    return load_cube_npz(path)


def _read_envi(path: Path) -> CubeRecord:
    from hyperdrive.io.envi import load_cube_envi

    return load_cube_envi(path)


def _read_zarr(path: Path) -> CubeRecord:
    from hyperdrive.io.zarrcube import load_cube_zarr

    return load_cube_zarr(path)


def _read_plain_npy(path: Path) -> NDArray[Any]:
    cube = read_npy(path, "cube")
    if cube.ndim != 3:
        raise FileFormatError(f"{path}: expected a (rows, cols, bands) array, got shape {cube.shape}")
    return cube


def _write_npz(path: Path, record: CubeRecord) -> list[Path]:
    from hyperdrive.io.npzio import save_cube_npz

    return [save_cube_npz(path, record)]


def _write_envi(path: Path, record: CubeRecord) -> list[Path]:
    from hyperdrive.io.envi import save_cube_envi

    hdr = save_cube_envi(path, record)
    files = [hdr, hdr.with_suffix(".img")]
    if record.mask is not None:
        mask = hdr.with_name(hdr.stem + "_mask.hdr")
        files += [mask, mask.with_suffix(".img")]
    return files


def _write_zarr(path: Path, record: CubeRecord) -> list[Path]:
    from hyperdrive.io.zarrcube import save_cube_zarr

    return [save_cube_zarr(path, record)]


def _write_npy(path: Path, record: CubeRecord) -> list[Path]:
    from hyperdrive._util import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, record.cube, allow_pickle=False)
    return [path]


def _envi_files(path: Path) -> list[Path]:
    mask = path.with_name(path.stem + "_mask.hdr")
    return [path, path.with_suffix(".img"), mask, mask.with_suffix(".img")]


@dataclass(frozen=True)
class CubeFormat:
    """One cube file format: its name (``--format``), suffix, reader and writer.

    Attributes
    ----------
    name : str
        What ``--format`` calls it.
    suffix : str
        Suffix of the written file (or folder, for zarr).
    read : callable
        ``read(path) → CubeRecord``, or a plain (rows, cols, bands) array where ``labelled`` is False.
    write : callable
        ``write(path_with_suffix, record) → written paths``.
    labelled : bool
        Whether the file stores wavelengths, units and metadata.
    files : callable
        ``files(path_with_suffix) → every path a write may create`` (ENVI: header, image and mask).
    also_reads : tuple of str
        Further suffixes read by this format (ENVI's ``.img``).
    """

    name: str
    suffix: str
    read: Callable[[Path], CubeRecord | NDArray[Any]]
    write: Callable[[Path, CubeRecord], list[Path]]
    labelled: bool = True
    files: Callable[[Path], list[Path]] = lambda path: [path]
    also_reads: tuple[str, ...] = ()


#: format name → format; the CLI's ``--format`` choices and the suffixes every command reads
CUBE_FORMATS: dict[str, CubeFormat] = {
    "npz": CubeFormat("npz", ".npz", _read_npz, _write_npz),
    "envi": CubeFormat("envi", ".hdr", _read_envi, _write_envi, files=_envi_files, also_reads=(".img",)),
    "zarr": CubeFormat("zarr", ".zarr", _read_zarr, _write_zarr),
    "npy": CubeFormat("npy", ".npy", _read_plain_npy, _write_npy, labelled=False),
}

#: suffixes :func:`load_cube_file` reads and :func:`write_cube` writes (``.img`` is read through its ``.hdr``)
CUBE_SUFFIXES = tuple(f.suffix for f in CUBE_FORMATS.values())


def cube_format(path: str | Path) -> CubeFormat:
    """The :data:`CUBE_FORMATS` entry of ``path``'s suffix.

    Raises
    ------
    FileFormatError
        Unknown suffix; the message lists the supported ones.
    """
    p = Path(path)
    for fmt in CUBE_FORMATS.values():
        if p.suffix == fmt.suffix or p.suffix in fmt.also_reads:
            return fmt
    raise FileFormatError(
        f"{p}: unsupported cube file suffix {p.suffix or '(none)'!r}; use one of {', '.join(CUBE_SUFFIXES)}"
    )


def write_cube(path: str | Path, record: CubeRecord) -> list[Path]:
    """Write ``record`` in the format of ``path``'s suffix; return every path written (ENVI: header first).

    Raises
    ------
    FileFormatError
        Unknown suffix (the message lists the supported ones).
    """
    p = Path(path)
    return cube_format(p).write(p, record)


def write_cube_as(stem: str | Path, record: CubeRecord, format: str) -> list[Path]:
    """Write ``record`` to ``stem`` + the suffix of :data:`CUBE_FORMATS` ``[format]``; the written paths."""
    fmt = _named(format)
    p = Path(stem)
    return fmt.write(p.with_name(p.name + fmt.suffix), record)


def cube_output_files(stem: str | Path) -> set[Path]:
    """Every path a :func:`write_cube_as` of ``stem`` may create, in any format (to find earlier outputs)."""
    p = Path(stem)
    return {q for fmt in CUBE_FORMATS.values() for q in fmt.files(p.with_name(p.name + fmt.suffix))}


def _named(format: str) -> CubeFormat:
    from hyperdrive.errors import ConfigurationError

    if format not in CUBE_FORMATS:
        raise ConfigurationError(f"unknown cube format {format!r}; choose one of {', '.join(CUBE_FORMATS)}")
    return CUBE_FORMATS[format]


def _default_wavelengths(default_camera: str | Sequence[str] | None, n_bands: int) -> NDArray[np.float64] | None:
    """Band centres [nm] of the first ``default_camera`` with ``n_bands`` bands (``"vnir+swir"``: the pair)."""
    if default_camera is None:
        return None
    from hyperdrive.sensors.camera import load_camera

    for camera in [default_camera] if isinstance(default_camera, str) else default_camera:
        names = camera.split("+") if camera == "vnir+swir" else [camera]
        wl = np.concatenate([np.asarray(load_camera(n).wavelength_nm, dtype=np.float64) for n in names])
        if wl.size == n_bands:
            return wl
    return None


def read_cube_record(path: str | Path, *, default_camera: str | Sequence[str] | None = None) -> CubeRecord:
    """Read a cube file of any :data:`CUBE_FORMATS` format as a :class:`~hyperdrive.io.npzio.CubeRecord`.

    A plain ``.npy`` gets ``default_camera``'s wavelengths (see :func:`load_cube_file`) and units
    ``"unknown"``.

    Raises
    ------
    FileFormatError
        As :func:`load_cube_file`; also a ``.npy`` whose band count fits no ``default_camera``.
    """
    p = Path(path)
    fmt = cube_format(p)
    if not (p.is_dir() if fmt.suffix == ".zarr" else p.is_file()):
        raise FileFormatError(f"{p}: no such cube file")
    data = fmt.read(p)
    if isinstance(data, CubeRecord):
        return data
    wl = _default_wavelengths(default_camera, data.shape[2])
    if wl is None:
        raise FileFormatError(
            f"{p}: a plain .npy cube of {data.shape[2]} bands carries no wavelengths; "
            f"write it as {', '.join(f.suffix for f in CUBE_FORMATS.values() if f.labelled)}"
        )
    return CubeRecord(data.astype(np.float32, copy=False), wl, units="unknown")


def load_cube_file(
    path: str | Path, *, default_camera: str | Sequence[str] | None = None
) -> tuple[NDArray[np.float32], NDArray[np.float64] | None, str]:
    """Read a cube of any :data:`CUBE_FORMATS` format, chosen by suffix.

    Parameters
    ----------
    path : str or Path
        ``.npz``, ``.hdr`` (or its ``.img``), ``.zarr`` (a folder) or ``.npy``.
    default_camera : str or sequence of str, optional
        ``vnir``, ``swir``, ``vnir+swir`` (a registered cube) or a vendor XML, or several to try in
        order: a plain ``.npy`` carries no wavelengths, so the first camera whose band count
        matches gives them.

    Returns
    -------
    cube : (rows, cols, bands) float32 ndarray
    wavelength_nm : (bands,) float64 ndarray or None
        Band centres [nm]; None for a ``.npy`` without a matching ``default_camera``.
    units : str
        ``"counts"``, ``"reflectance"``, … as stored; ``"unknown"`` for ``.npy``.

    Raises
    ------
    FileFormatError
        Missing file, unsupported suffix, or a file that is not a (rows, cols, bands) cube.

    Examples
    --------
    >>> cube, wl, units = load_cube_file("frame.npz")  # doctest: +SKIP
    """
    p = Path(path)
    fmt = cube_format(p)
    if not (p.is_dir() if fmt.suffix == ".zarr" else p.is_file()):
        raise FileFormatError(f"{p}: no such cube file")
    data = fmt.read(p)
    if isinstance(data, CubeRecord):
        return data.cube, data.wavelength_nm, data.units
    return data.astype(np.float32, copy=False), _default_wavelengths(default_camera, data.shape[2]), "unknown"
