"""Pixel footprints of the rig's cameras on the native RGB grid (simulated drives and the testbed).

A cube pixel of a binned grid covers ``binning`` native cube pixels per axis; its footprint is
sampled by ``supersample²`` points and mapped to the RGB grid through the shipped cube → RGB
homography ((x, y) = (col, row)). Labels of mixed footprints are decided by majority.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.registration.homography import RGB_NATIVE_SHAPE, load_homography, transform_xy
from hyperdrive.sensors.camera import load_camera

__all__ = ["SUPERSAMPLE", "footprint_points", "majority"]

#: Points per axis averaged in each cube pixel footprint.
SUPERSAMPLE = 4


def footprint_points(
    grid: str, binning: int, rows: slice, *, supersample: int = SUPERSAMPLE, pad: int = 0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Native RGB coordinates of the points averaged in each pixel of a binned grid.

    Parameters
    ----------
    grid : str
        ``"vnir"`` or ``"swir"`` (cube pixels, through the shipped homography) or ``"rgb"``.
    binning : int
        Binning factor of the grid (≥ 1).
    rows : slice
        Rows of the binned grid to cover (``slice(start, stop)``; ``start`` may be negative).
    supersample : int
        Points per axis and native-size footprint of ``binning`` pixels.
    pad : int
        Extra pixels on both sides of every row (columns ``-pad … cols + pad - 1``): the
        border mosaic cells outside the cube, for raw sensor frames.

    Returns
    -------
    x, y : (n_rows, cols + 2·pad, supersample²) ndarray
        (col, row) in native RGB pixels.
    """
    n_cols = RGB_NATIVE_SHAPE[1] // binning if grid == "rgb" else load_camera(grid).cube_shape()[1] // binning
    offsets = (np.arange(supersample) + 0.5) * binning / supersample - 0.5
    r = np.arange(rows.start, rows.stop)
    c = np.arange(-pad, n_cols + pad)
    yn = (binning * r[:, None, None, None] + offsets[None, None, :, None]) + 0.0 * c[None, :, None, None]
    xn = binning * c[None, :, None, None] + offsets[None, None, None, :] + 0.0 * r[:, None, None, None]
    xn, yn = np.broadcast_arrays(xn, yn)
    shape = (len(r), len(c), supersample * supersample)
    xn, yn = xn.reshape(shape), yn.reshape(shape)
    if grid == "rgb":
        return xn.astype(np.float64), yn.astype(np.float64)
    return transform_xy(load_homography(grid), xn, yn)


def majority(values: NDArray[np.integer[Any]], n_classes: int) -> NDArray[np.int64]:
    """Most frequent value along the last axis (ties → smallest value)."""
    if values.shape[-1] == 1:
        return np.asarray(values[..., 0], dtype=np.int64)
    counts = (values[..., None] == np.arange(n_classes)).sum(axis=-2)
    return np.asarray(np.argmax(counts, axis=-1))
