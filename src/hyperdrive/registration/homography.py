"""Shipped HYPER DRIVE homographies, validation, point mapping and rescaling for binned frames.

Convention: a homography ``H`` acts on homogeneous pixel coordinates ``(x, y, 1)`` with
``x = col`` and ``y = row``, pixel *centres* at integer coordinates, and maps native cube pixels
of a hyperspectral camera to pixels of the RGB frame (:data:`RGB_NATIVE_SHAPE`, 2052×2464, at full resolution).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import FileFormatError, InputError

__all__ = [
    "BUILTIN_HOMOGRAPHIES",
    "RGB_NATIVE_SHAPE",
    "load_homographies",
    "load_homography",
    "scale_homography",
    "transform_points",
    "transform_xy",
    "validate_homography",
]

#: Native RGB (Alvium) frame the shipped homographies map to, (rows, cols) [pixels].
RGB_NATIVE_SHAPE: tuple[int, int] = (2052, 2464)

#: camera name → shipped text file (3×3, VNIR/SWIR cube pixels → RGB pixels)
BUILTIN_HOMOGRAPHIES: dict[str, str] = {
    "vnir": "ximea_to_rgb_homography.txt",
    "ximea": "ximea_to_rgb_homography.txt",
    "swir": "imec_to_rgb_homography.txt",
    "imec": "imec_to_rgb_homography.txt",
}


def validate_homography(h: ArrayLike, *, name: str = "homography") -> NDArray[np.float64]:
    """Return ``h`` as a float64 (3, 3) array normalised to ``h[2, 2] = 1``; raise on bad input.

    Raises
    ------
    InputError
        Wrong shape, NaN/inf entries, or a singular matrix.
    """
    m = np.asarray(h, dtype=np.float64)
    if m.shape != (3, 3):
        raise InputError(f"{name} must be a 3×3 matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise InputError(f"{name} contains NaN or inf; pass a finite 3×3 homography")
    if abs(np.linalg.det(m)) < 1e-12 * max(1.0, float(np.abs(m).max()) ** 3):
        raise InputError(f"{name} is singular (det ≈ 0); a homography must be invertible")
    if m[2, 2] != 0:
        m = m / m[2, 2]
    return m


def _read(path: Path | str, source: str) -> NDArray[np.float64]:
    try:
        m = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as exc:
        raise FileFormatError(f"{source}: not a text 3×3 matrix ({exc})") from exc
    if m.shape != (3, 3):
        raise FileFormatError(f"{source}: expected 3 rows of 3 numbers, got shape {m.shape}")
    try:
        return validate_homography(m, name=source)
    except InputError as exc:
        raise FileFormatError(str(exc)) from exc


def load_homography(name: str | Path) -> NDArray[np.float64]:
    """Load a 3×3 cube→RGB homography by camera name (``"vnir"``, ``"swir"``) or from a text file.

    Returns
    -------
    (3, 3) ndarray
        Maps (x, y) = (col, row) native cube pixels to RGB pixels, ``H[2, 2] = 1``.

    Examples
    --------
    >>> load_homography("vnir").shape
    (3, 3)
    """
    key = str(name).lower()
    if key in BUILTIN_HOMOGRAPHIES:
        ref = resources.files("hyperdrive.data.hyper_drive").joinpath(BUILTIN_HOMOGRAPHIES[key])
        with resources.as_file(ref) as path:
            return _read(path, BUILTIN_HOMOGRAPHIES[key])
    path = Path(name)
    if not path.is_file():
        raise FileFormatError(f"{path}: no such homography file; use 'vnir', 'swir' or a path to a 3×3 text matrix")
    return _read(path, str(path))


def load_homographies() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The shipped pair ``(H_vnir→rgb, H_swir→rgb)``."""
    return load_homography("vnir"), load_homography("swir")


def _centre_scale(b: float) -> NDArray[np.float64]:
    # binned pixel i covers native pixels b·i … b·i + b − 1, whose centre is b·i + (b − 1)/2
    return np.array([[b, 0.0, (b - 1.0) / 2.0], [0.0, b, (b - 1.0) / 2.0], [0.0, 0.0, 1.0]])


def scale_homography(h: ArrayLike, *, cube_binning: float = 1, rgb_scale: float = 1) -> NDArray[np.float64]:
    """Adapt a native cube→RGB homography to binned cubes and/or downscaled RGB frames.

    ``H_b = S_rgb⁻¹ · H · S_cube`` with ``S(b) = [[b, 0, (b−1)/2], [0, b, (b−1)/2], [0, 0, 1]]``:
    pixel *i* of a grid reduced by ``b`` covers native pixels ``b·i … b·i+b−1``, so its centre sits at
    native coordinate ``b·i + (b−1)/2`` (the half-pixel centre correction). The simulator uses the same
    rule for binned drives (metadata ``binning`` b: cube and RGB frame both reduced by b, i.e.
    ``cube_binning = rgb_scale = b``).

    Parameters
    ----------
    h : (3, 3) array_like
        Native cube pixels → full-resolution RGB pixels, (x, y) = (col, row).
    cube_binning : float
        Factor by which the cube grid is reduced (``b ≥ 1``; 2 = 2×2 binning) [dimensionless].
    rgb_scale : float
        Factor by which the RGB frame is reduced [dimensionless].

    Returns
    -------
    (3, 3) ndarray
        Binned cube pixels → reduced RGB pixels, normalised to ``H[2, 2] = 1``.

    Examples
    --------
    >>> import numpy as np
    >>> np.allclose(scale_homography(np.eye(3), cube_binning=2, rgb_scale=2), np.eye(3))
    True
    """
    m = validate_homography(h)
    for label, v in (("cube_binning", cube_binning), ("rgb_scale", rgb_scale)):
        if not np.isfinite(v) or v <= 0:
            raise InputError(f"{label} must be a positive finite factor, got {v}")
    out = np.linalg.solve(_centre_scale(float(rgb_scale)), m @ _centre_scale(float(cube_binning)))
    return np.asarray(out / out[2, 2])


def transform_points(h: ArrayLike, xy: ArrayLike) -> NDArray[np.float64]:
    """Map points through a homography.

    Parameters
    ----------
    h : (3, 3) array_like
        Homography on (x, y) = (col, row).
    xy : (n, 2) array_like
        Points as (x, y) = (col, row) [px].

    Returns
    -------
    (n, 2) ndarray
        Mapped points (x, y) [px]; points at infinity become inf.
    """
    p = np.asarray(xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InputError(f"points must have shape (n, 2) as (x, y) = (col, row), got {p.shape}")
    return np.stack(transform_xy(h, p[:, 0], p[:, 1]), axis=1)


def transform_xy(h: ArrayLike, x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Map coordinate arrays of any (common) shape through a homography, element by element.

    Parameters
    ----------
    h : (3, 3) array_like
        Homography on (x, y) = (col, row).
    x, y : array_like
        Columns and rows of the points [px], broadcast against each other.

    Returns
    -------
    x', y' : ndarray
        Mapped columns and rows [px]; points at infinity become inf.

    Examples
    --------
    >>> transform_xy(np.diag([2.0, 2.0, 1.0]), np.array([1.0]), np.array([3.0]))
    (array([2.]), array([6.]))
    """
    m = np.asarray(h, dtype=np.float64)
    xa, ya = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = m[2, 0] * xa + m[2, 1] * ya + m[2, 2]
        return (m[0, 0] * xa + m[0, 1] * ya + m[0, 2]) / w, (m[1, 0] * xa + m[1, 1] * ya + m[1, 2]) / w
