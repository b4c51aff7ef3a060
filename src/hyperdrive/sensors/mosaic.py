"""Snapshot-mosaic raw frames ↔ hyperspectral cubes (demosaicing by decimation).

A snapshot-mosaic sensor repeats a ``pattern_rows × pattern_cols`` grid of Fabry–Pérot filters over
its filter area. Demosaicing by decimation takes, inside every whole mosaic cell of the filter area
(counted from the filter-area offset), the pixel at the band's mosaic position, so one cell becomes
one cube pixel. Band index *k* sits at mosaic position ``(k // pattern_cols, k % pattern_cols)``.

The cube keeps the selected bands only, sorted by centre wavelength (``camera.selected_bands``), and
drops ``border`` mosaic cells at each edge: with the default ``border=1`` the VNIR cube is
215×407×24 and the SWIR cube 168×211×9, the shapes of the published HYPER DRIVE dataset.

Spectral correction
-------------------
``correction="hsi_reflectance"`` or ``"hsi_irradiance"`` replaces the selected bands by the
vendor's virtual bands: virtual band *v* = Σₖ ``matrix[v, k]`` · (pixel at mosaic position *k*),
where *k* runs over **all** ``pattern_rows·pattern_cols`` positions in vendor band-index order,
unselected bands included (25 for the VNIR camera, 9 for the SWIR camera). The cube's band order is
then the order of the virtual bands in the XML (ascending wavelength for both cameras).

The gather is one fused pass (numba kernel of :mod:`hyperdrive._kernels`: each cube pixel's bands
read from its mosaic cell and converted to float32 as they are written) that demosaics a full VNIR
frame in about a millisecond; without numba, one precomputed flat index map per (camera, border)
and ``np.take`` give the same values.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Literal, cast, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from hyperdrive._kernels import kernel
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.sensors.camera import CameraModel

__all__ = ["CORRECTIONS", "demosaic", "demosaic_reference", "mosaic", "mosaic_grid_cube"]

#: spectral corrections understood by :func:`demosaic` (names of the vendor correction matrices)
CORRECTIONS: tuple[str, ...] = ("hsi_reflectance", "hsi_irradiance")

_Geometry = tuple[int, int, int, int, int, int, int, int]


def _geometry(camera: CameraModel) -> _Geometry:
    return (
        camera.sensor_rows,
        camera.sensor_cols,
        camera.filter_offset_row,
        camera.filter_offset_col,
        camera.mosaic_grid_shape[0],
        camera.mosaic_grid_shape[1],
        camera.pattern_rows,
        camera.pattern_cols,
    )


@lru_cache(maxsize=32)
def _index_map(geometry: _Geometry, positions: tuple[int, ...], border: int) -> NDArray[np.intp]:
    """Flat sensor index of every (cube row, cube col, position) sample, C-order."""
    _, sensor_cols, r0, c0, grid_rows, grid_cols, pr, pc = geometry
    pos = np.asarray(positions, dtype=np.intp)
    rows = (np.arange(border, grid_rows - border, dtype=np.intp) * pr + r0)[:, None, None] + (pos // pc)[None, None, :]
    cols = (np.arange(border, grid_cols - border, dtype=np.intp) * pc + c0)[None, :, None] + (pos % pc)[None, None, :]
    index = rows * sensor_cols + cols
    index.setflags(write=False)
    return index


#: frame dtypes the fused gather takes (others use ``np.take``)
_GATHER_DTYPES = frozenset(
    np.dtype(t) for t in (np.uint8, np.uint16, np.int16, np.int32, np.uint32, np.float32, np.float64)
)


@lru_cache(maxsize=32)
def _offsets(positions: tuple[int, ...], pattern_cols: int, sensor_cols: int) -> NDArray[np.intp]:
    """Flat sensor offset of each mosaic position from its cell's first pixel."""
    pos = np.asarray(positions, dtype=np.intp)
    return (pos // pattern_cols) * sensor_cols + pos % pattern_cols


@lru_cache(maxsize=32)
def _complement(geometry: _Geometry, positions: tuple[int, ...], border: int) -> NDArray[np.intp]:
    """Flat sensor index of every pixel the gather of ``positions`` does not read, increasing."""
    sensor_rows, sensor_cols = geometry[:2]
    unread = np.ones(sensor_rows * sensor_cols, dtype=bool)
    unread[_index_map(geometry, positions, border).reshape(-1)] = False
    index = np.flatnonzero(unread)
    index.setflags(write=False)
    return index


@lru_cache(maxsize=32)
def _runs(
    positions: tuple[int, ...], pattern_cols: int, sensor_cols: int
) -> tuple[tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]], int] | None:
    """``(sensor offset, first slot, length)`` of each run of ≤ 4 output bands that are consecutive
    mosaic columns of one mosaic row, in slot order, and the largest offset; None when runs would
    not pay (more than nb/2 runs, or fewer than 4 bands)."""
    runs: list[list[int]] = []
    for b, p in enumerate(positions):
        m, k = divmod(p, pattern_cols)
        last = runs[-1] if runs else None
        if last is not None and last[3] == m and last[4] + last[2] == k and last[2] < 4:
            last[2] += 1
        else:
            runs.append([m * sensor_cols + k, b, 1, m, k])
    if len(positions) < 4 or 2 * len(runs) > len(positions):
        return None
    src, dst, length = (np.asarray([r[i] for r in runs], dtype=np.intp) for i in range(3))
    return (src, dst, length), int(src.max())


#: (id(camera), positions, border) → (camera, the ``gather_runs`` arguments or None): one dict
#: look-up per frame instead of the geometry, the run table and the unread pixels (~10 µs)
_RUN_PLANS: dict[tuple[int, tuple[int, ...], int], tuple[CameraModel, tuple[Any, ...] | None]] = {}
_NO_INDEX = np.zeros(0, dtype=np.intp)


def _run_plan(camera: CameraModel, positions: tuple[int, ...], border: int) -> tuple[Any, ...] | None:
    key = (id(camera), positions, border)
    hit = _RUN_PLANS.get(key)
    if hit is not None and hit[0] is camera:
        return hit[1]
    geometry = _geometry(camera)
    sensor_rows, sensor_cols, r0, c0, grid_rows, grid_cols, pr, pc = geometry
    found = _runs(positions, pc, sensor_cols)
    plan = None
    if found is not None:
        runs, reach = found
        rows, cols = grid_rows - 2 * border, grid_cols - 2 * border
        first = (r0 + border * pr) * sensor_cols + c0 + border * pc
        # the spare lanes of the last runs must not read past the frame
        if first + (rows - 1) * pr * sensor_cols + (cols - 1) * pc + reach + 4 <= sensor_rows * sensor_cols:
            unread = _complement(geometry, positions, border)
            plan = (first, pr * sensor_cols, pc, *runs, rows, cols, len(positions), unread)
    if len(_RUN_PLANS) >= 64:
        _RUN_PLANS.clear()
    _RUN_PLANS[key] = (camera, plan)
    return plan


def _gather_runs(
    arr: NDArray[np.generic], camera: CameraModel, positions: tuple[int, ...], border: int
) -> NDArray[np.float32] | None:
    """:func:`_gather` by 4-lane runs (``gather_runs`` kernel) for uint16 / float32 frames with long
    runs, float32 frames checked finite on the way (whole frame); None where it does not apply."""
    if arr.dtype not in _RUN_DTYPES or not arr.flags.c_contiguous:
        return None
    fn = kernel("gather_runs")
    plan = _run_plan(camera, positions, border) if fn is not None else None
    if fn is None or plan is None:
        return None
    first, row_step, col_step, run_src, run_dst, run_len, rows, cols, nb, unread = plan
    out = np.empty((rows, cols, nb), dtype=np.float32)
    is_float = arr.dtype.kind == "f"
    bad = fn(arr.reshape(-1), first, row_step, col_step, run_src, run_dst, run_len, rows, cols, nb, out.reshape(-1),
             0x7F800000 if is_float else 0, unread if is_float else _NO_INDEX)  # fmt: skip
    if bad:
        raise InputError("raw frame holds NaN or inf; raw counts must be finite")
    return out


_RUN_DTYPES = (np.dtype(np.uint16), np.dtype(np.float32))


def _gather_finite(
    arr: NDArray[np.generic], camera: CameraModel, positions: tuple[int, ...], border: int
) -> NDArray[np.float32] | None:
    """:func:`_gather` of a float32 frame that also checks the whole frame is finite, in one pass.

    The kernel copies the gathered values' bits and counts the non-finite ones; the pixels it does
    not read (borders, unselected positions) are checked at their indices. None
    when the kernels are absent or the frame is not a C-contiguous float32 frame (check, then
    :func:`_gather`). Raises the NaN/inf InputError of :func:`_check_frame`.
    """
    if arr.dtype != np.float32 or not arr.flags.c_contiguous:
        return None
    fn, rest = kernel("gather_cells_bits"), kernel("count_nonfinite_at")
    if fn is None or rest is None:
        return None
    geometry = _geometry(camera)
    _, sensor_cols, r0, c0, grid_rows, grid_cols, pr, pc = geometry
    rows, cols = grid_rows - 2 * border, grid_cols - 2 * border
    out = np.empty((rows, cols, len(positions)), dtype=np.float32)
    first = (r0 + border * pr) * sensor_cols + c0 + border * pc
    bits = arr.reshape(-1).view(np.uint32)
    _, _, inf = _FLOAT_BITS[arr.dtype]  # the exponent bits
    n = fn(bits, first, pr * sensor_cols, pc, _offsets(positions, pc, sensor_cols), rows, cols,
           out.reshape(-1).view(np.uint32), inf)  # fmt: skip
    if n or rest(bits, _complement(geometry, positions, border), inf):
        raise InputError("raw frame holds NaN or inf; raw counts must be finite")
    return out


def _gather(
    arr: NDArray[np.generic], camera: CameraModel, positions: tuple[int, ...], border: int
) -> NDArray[np.float32]:
    """float32 ``(grid_rows − 2·border, grid_cols − 2·border, len(positions))`` cube of mosaic ``positions``."""
    geometry = _geometry(camera)
    fn = kernel("gather_cells") if arr.dtype in _GATHER_DTYPES else None
    if fn is None:
        cube = np.take(arr.reshape(-1), _index_map(geometry, positions, border))
        return cube if cube.dtype == np.float32 else cube.astype(np.float32)
    _, sensor_cols, r0, c0, grid_rows, grid_cols, pr, pc = geometry
    rows, cols = grid_rows - 2 * border, grid_cols - 2 * border
    out = np.empty((rows, cols, len(positions)), dtype=np.float32)
    first = (r0 + border * pr) * sensor_cols + c0 + border * pc
    flat = np.ascontiguousarray(arr).reshape(-1)
    fn(flat, first, pr * sensor_cols, pc, _offsets(positions, pc, sensor_cols), rows, cols, out.reshape(-1))
    return out


#: float dtype → (unsigned view, magnitude bits, magnitude bits of +inf)
_FLOAT_BITS = {
    np.dtype(np.float32): (np.uint32, np.uint32(0x7FFFFFFF), np.uint32(0x7F800000)),
    np.dtype(np.float64): (np.uint64, np.uint64(0x7FFFFFFFFFFFFFFF), np.uint64(0x7FF0000000000000)),
}


def _all_finite(arr: NDArray[np.floating]) -> bool:
    spec = _FLOAT_BITS.get(arr.dtype)
    fn = kernel("max_magnitude_bits") if spec is not None and arr.flags.c_contiguous else None
    if fn is None or spec is None or arr.size == 0:
        return bool(np.all(np.isfinite(arr)))
    view, magnitude, inf = spec
    return bool(fn(arr.reshape(-1).view(view), magnitude) < inf)


def _check_frame(frame: ArrayLike, camera: CameraModel, *, finite: bool = True) -> NDArray[np.floating | np.integer]:
    """The frame as an array, shape and dtype checked (and, with ``finite``, all values finite)."""
    arr = np.asarray(frame)
    if arr.ndim != 2 or arr.shape != (camera.sensor_rows, camera.sensor_cols):
        raise InputError(
            f"raw frame has shape {arr.shape}, but camera {camera.name!r} needs "
            f"({camera.sensor_rows}, {camera.sensor_cols}) (rows, cols); pass a full sensor frame"
        )
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise InputError(f"raw frame dtype {arr.dtype} is not numeric; pass uint16 or float32 counts")
    if finite and np.issubdtype(arr.dtype, np.floating) and not _all_finite(arr):
        raise InputError("raw frame holds NaN or inf; raw counts must be finite")
    return arr


#: id(camera) → (camera, its band positions): a camera model is frozen, and it is kept alive here
#: so its id cannot be reused while cached (tuples of ints per band cost ~20 µs to rebuild per frame)
_BAND_POSITIONS: dict[int, tuple[CameraModel, tuple[int, ...]]] = {}


def _positions(camera: CameraModel, correction: str | None) -> tuple[tuple[int, ...], NDArray[np.float64] | None]:
    if correction is None:
        hit = _BAND_POSITIONS.get(id(camera))
        if hit is None or hit[0] is not camera:
            if len(_BAND_POSITIONS) >= 32:
                _BAND_POSITIONS.clear()
            hit = _BAND_POSITIONS[id(camera)] = (camera, tuple(int(k) for k in camera.band_indices))
        return hit[1], None
    if correction not in camera.correction_matrices:
        raise ConfigurationError(
            f"camera {camera.name!r} has no correction {correction!r}; "
            f"choose one of {sorted(camera.correction_matrices)} or None"
        )
    return tuple(range(camera.n_mosaic)), camera.correction_matrices[correction].matrix


@overload
def demosaic(
    frame: ArrayLike,
    camera: CameraModel,
    *,
    border: int = ...,
    median: bool = ...,
    correction: str | None = ...,
    saturation_value: float | None = ...,
    return_mask: Literal[False] = ...,
) -> NDArray[np.float32]: ...


@overload
def demosaic(
    frame: ArrayLike,
    camera: CameraModel,
    *,
    border: int = ...,
    median: bool = ...,
    correction: str | None = ...,
    saturation_value: float | None = ...,
    return_mask: Literal[True],
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]: ...


def demosaic(
    frame: ArrayLike,
    camera: CameraModel,
    *,
    border: int = 1,
    median: bool = False,
    correction: str | None = None,
    saturation_value: float | None = None,
    return_mask: bool = False,
) -> NDArray[np.float32] | tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Turn a raw snapshot-mosaic frame into a ``(row, col, band)`` cube by decimation.

    Parameters
    ----------
    frame : (sensor_rows, sensor_cols) array_like
        Raw sensor frame (uint16 or float32) [counts].
    camera : CameraModel
        The camera that recorded the frame (``load_camera("vnir")`` / ``"swir"``).
    border : int
        Mosaic cells dropped at each edge; 1 matches the published dataset (215×407 / 168×211).
    median : bool
        Apply a 3×3 median per band on the decimated grid (before cropping, so interior cells see
        true neighbours; edges repeat the nearest cell).
    correction : {None, "hsi_reflectance", "hsi_irradiance"}
        Vendor spectral correction; coefficient *k* multiplies mosaic position *k* (vendor band
        index *k*, all positions incl. unselected bands) — see the module docstring.
    saturation_value : float, optional
        Raw count at or above which a pixel counts as saturated [counts]; default
        ``camera.saturation_count`` (``2**bit_depth - 1``). Pass the raw-frame header's
        ``saturation_value`` when you have it.
    return_mask : bool
        Also return the saturation mask.

    Returns
    -------
    cube : (rows, cols, bands) float32 ndarray
        Counts per band [counts]; bands in ``camera.selected_bands`` order (ascending wavelength),
        or in virtual-band order with a correction.
    mask : (rows, cols, bands) bool ndarray
        Only with ``return_mask``: True where the cube value depends on a saturated raw pixel
        (any position with a non-zero coefficient under a correction; any cell of the 3×3
        window under ``median``).

    Raises
    ------
    InputError
        Frame shape differs from the sensor, non-numeric dtype, NaN/inf, a bad ``border``, or a
        ``saturation_value`` that is not a finite count > 0.
    ConfigurationError
        Unknown correction name.

    Examples
    --------
    >>> from hyperdrive.sensors.camera import load_camera
    >>> cam = load_camera("swir")
    >>> demosaic(np.zeros((512, 640), np.uint16), cam).shape
    (168, 211, 9)
    """
    arr = _check_frame(frame, camera, finite=False)  # finite: below, fused with the gather where it can be
    grid_rows, grid_cols = camera.mosaic_grid_shape
    if not isinstance(border, int | np.integer) or border < 0 or 2 * border >= min(grid_rows, grid_cols):
        raise InputError(
            f"border={border!r} must be an integer ≥ 0 smaller than half the mosaic grid {grid_rows}×{grid_cols}"
        )
    if saturation_value is not None:
        try:
            ok = bool(np.isfinite(float(saturation_value)) and float(saturation_value) > 0)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError(
                f"saturation_value={saturation_value!r} must be a finite count > 0 (the raw-frame sidecar's "
                "saturation_value, or None for 2**bit_depth - 1) [counts]"
            )
    positions, matrix = _positions(camera, correction)
    # the median needs the neighbours of the border cells: decimate the whole grid, crop afterwards
    gather_border = 0 if median else int(border)
    cube = _gather_runs(arr, camera, positions, gather_border)
    if cube is None:
        cube = _gather_finite(arr, camera, positions, gather_border)
    if cube is None:
        if np.issubdtype(arr.dtype, np.floating) and not _all_finite(cast("NDArray[np.floating]", arr)):
            raise InputError("raw frame holds NaN or inf; raw counts must be finite")
        cube = _gather(arr, camera, positions, gather_border)
    mask: NDArray[np.bool_] | None = None
    if return_mask:
        sat = float(camera.saturation_count if saturation_value is None else saturation_value)
        mask = np.take(arr.reshape(-1) >= sat, _index_map(_geometry(camera), positions, gather_border))
    if matrix is not None:
        rows, cols, _ = cube.shape
        cube = (cube.reshape(-1, cube.shape[-1]) @ matrix.T.astype(np.float32)).reshape(rows, cols, -1)
        if mask is not None:
            used = (matrix != 0).T.astype(np.uint8)
            mask = (mask.reshape(-1, mask.shape[-1]).astype(np.uint8) @ used).reshape(rows, cols, -1) > 0
    if median:
        cube = ndimage.median_filter(cube, size=(3, 3, 1), mode="nearest")
        if mask is not None:
            mask = ndimage.maximum_filter(mask, size=(3, 3, 1), mode="nearest")
        if border:
            crop = (slice(border, -border), slice(border, -border))
            cube = np.ascontiguousarray(cube[crop])
            mask = None if mask is None else np.ascontiguousarray(mask[crop])
    if return_mask:
        assert mask is not None
        return cube, mask
    return cube


def mosaic_grid_cube(frame: ArrayLike, camera: CameraModel, *, border: int = 0) -> NDArray[np.float32]:
    """Decimate a raw frame into every mosaic position, vendor band-index order.

    Parameters
    ----------
    frame : (sensor_rows, sensor_cols) array_like
        Raw sensor frame [counts].
    camera : CameraModel
    border : int
        Mosaic cells dropped at each edge (0 keeps the whole grid).

    Returns
    -------
    (grid_rows - 2·border, grid_cols - 2·border, pattern_rows·pattern_cols) float32 ndarray
        Position *k* along the last axis is vendor band index *k* [counts].
    """
    arr = _check_frame(frame, camera)
    return _gather(arr, camera, tuple(range(camera.n_mosaic)), int(border))


def mosaic(
    cube_full: ArrayLike,
    camera: CameraModel,
    *,
    fill_value: float = 0.0,
    background: ArrayLike | None = None,
    dtype: type[np.generic] | np.dtype[np.generic] = np.float32,
) -> NDArray[np.generic]:
    """Build a raw sensor frame from a per-position cube (the inverse of decimation).

    Parameters
    ----------
    cube_full : (grid_rows, grid_cols, pattern_rows·pattern_cols) array_like
        Value of every mosaic position of every whole mosaic cell (``camera.mosaic_grid_shape``),
        vendor band-index order along the last axis (position *k* = band index *k*) [counts].
    camera : CameraModel
    fill_value : float
        Value of sensor pixels outside the whole mosaic cells of the filter area [counts].
    background : (sensor_rows, sensor_cols) array_like, optional
        Per-pixel values outside the whole mosaic cells instead of ``fill_value`` (e.g. a dark
        frame) [counts]; pixels inside the cells are taken from ``cube_full``.
    dtype : numpy dtype
        Output dtype (``np.uint16`` for integer counts; values are rounded and clipped).

    Returns
    -------
    (sensor_rows, sensor_cols) ndarray
        Raw frame; ``demosaic(mosaic(c, cam), cam, border=0)`` equals ``c[..., cam.band_indices]``.
    """
    cube = np.asarray(cube_full)
    grid_rows, grid_cols = camera.mosaic_grid_shape
    expected = (grid_rows, grid_cols, camera.n_mosaic)
    if cube.shape != expected:
        raise InputError(
            f"per-position cube has shape {cube.shape}, expected {expected} (grid rows, grid cols, mosaic positions)"
        )
    if not np.all(np.isfinite(cube)):
        raise InputError("per-position cube holds NaN or inf")
    out_dtype = np.dtype(dtype)
    sensor = (camera.sensor_rows, camera.sensor_cols)
    if background is None:
        frame = np.full(sensor, fill_value, dtype=np.float64)
    else:
        frame = np.array(background, dtype=np.float64)
        if frame.shape != sensor:
            raise InputError(f"background has shape {frame.shape}, expected the sensor size {sensor} (rows, cols)")
        if not np.all(np.isfinite(frame)):
            raise InputError("background holds NaN or inf")
    index = _index_map(_geometry(camera), tuple(range(camera.n_mosaic)), 0)
    frame.reshape(-1)[index.reshape(-1)] = cube.reshape(-1)
    if np.issubdtype(out_dtype, np.integer):
        info = np.iinfo(out_dtype)  # type: ignore[type-var]
        frame = np.clip(np.rint(frame), info.min, info.max)
    return frame.astype(out_dtype)


def demosaic_reference(
    frame: NDArray[np.floating | np.integer], camera: CameraModel, border: int = 1
) -> NDArray[np.float32]:
    """The plain NumPy demosaic, one strided slice per selected band (no correction) [counts].

    What a user writes by hand; :func:`demosaic` gives the same values faster, and the tests and the
    benchmarks compare it with this. ``frame`` is the raw (rows, cols) sensor frame; returns the
    ``camera.cube_shape(border=border)`` float32 cube.
    """
    grid_rows, grid_cols = camera.mosaic_grid_shape
    out = np.empty(camera.cube_shape(border=border), np.float32)
    for b, band in enumerate(camera.selected_bands):
        plane = frame[
            camera.filter_offset_row + band.mosaic_row :: camera.pattern_rows,
            camera.filter_offset_col + band.mosaic_col :: camera.pattern_cols,
        ]
        out[..., b] = plane[:grid_rows, :grid_cols][border : grid_rows - border, border : grid_cols - border]
    return out
