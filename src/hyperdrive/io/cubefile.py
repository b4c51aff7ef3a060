"""Read a cube file of any format hyperdrive writes, chosen by suffix; read plain ``.npy`` arrays safely.

=========  ==========================================================  ===================
suffix     format                                                      wavelengths
=========  ==========================================================  ===================
``.npz``   :class:`~hyperdrive.io.npzio.CubeRecord` (``demosaic``,     stored
           ``calibrate``, ``register`` outputs)
``.hdr``   ENVI header + ``.img`` (:mod:`hyperdrive.io.envi`)          stored
``.npy``   a plain (rows, cols, bands) array                           from ``default_camera``
=========  ==========================================================  ===================
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.errors import FileFormatError

__all__ = ["CUBE_SUFFIXES", "load_cube_file", "read_npy"]

#: suffixes :func:`load_cube_file` reads (``.img`` is read through its ``.hdr``)
CUBE_SUFFIXES = (".npy", ".npz", ".hdr")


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


def load_cube_file(
    path: str | Path, *, default_camera: str | None = None
) -> tuple[NDArray[np.float32], NDArray[np.float64] | None, str]:
    """Read a cube from ``.npy`` (plain array), ``.npz`` (cube record) or ``.hdr`` (ENVI), by suffix.

    Parameters
    ----------
    path : str or Path
    default_camera : str, optional
        ``vnir``, ``swir`` or a vendor XML: a plain ``.npy`` carries no wavelengths, so this
        camera's are used when its band count matches.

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
    if not p.is_file():
        raise FileFormatError(f"{p}: no such cube file")
    if p.suffix == ".npz":
        from hyperdrive.io.npzio import load_cube_npz

        rec = load_cube_npz(p)
        return rec.cube, rec.wavelength_nm, rec.units
    if p.suffix in (".hdr", ".img"):
        from hyperdrive.io.envi import load_cube_envi

        rec = load_cube_envi(p)
        return rec.cube, rec.wavelength_nm, rec.units
    if p.suffix != ".npy":
        raise FileFormatError(f"{p}: unsupported cube file; use one of {list(CUBE_SUFFIXES)}")
    cube = read_npy(p, "cube")
    if cube.ndim != 3:
        raise FileFormatError(f"{p}: expected a (rows, cols, bands) array, got shape {cube.shape}")
    wl = None
    if default_camera is not None:
        from hyperdrive.sensors.camera import load_camera

        cam_wl = np.asarray(load_camera(default_camera).wavelength_nm, dtype=np.float64)
        if cam_wl.size == cube.shape[2]:
            wl = cam_wl
    return cube.astype(np.float32, copy=False), wl, "unknown"
