"""Vegetation masks: Otsu's threshold on NDVI (paper Section VII-A), multi-Otsu, IoU.

NaN pixels are ignored by the thresholds and are never vegetation. The same functions work on
calibrated (reflectance) and uncalibrated (counts) cubes, so the two can be compared.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive._kernels import kernel
from hyperdrive._pool import ChunkPool
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.terrain.indices import ndvi

__all__ = [
    "INDEX_RANGE",
    "THRESHOLD_METHODS",
    "VegetationSegmentation",
    "iou",
    "multi_otsu_thresholds",
    "otsu_split",
    "otsu_threshold",
    "split_above",
    "vegetation_iou",
    "vegetation_mask",
]


#: a normalized difference of non-negative reflectances lies in [-1, 1]; values outside (noise on
#: near-zero or negative reflectance) are left out of a threshold's histogram, which they would stretch
#: until one bin holds the whole scene
INDEX_RANGE = (-1.0, 1.0)


def _in_range(index: NDArray[np.float32]) -> NDArray[np.float32]:
    """``index`` with values outside :data:`INDEX_RANGE` set to NaN (the array itself when none are)."""
    with np.errstate(invalid="ignore"):
        outside = (index < INDEX_RANGE[0]) | (index > INDEX_RANGE[1])
    if not outside.any():
        return index
    return np.where(outside, np.float32(np.nan), index).astype(np.float32, copy=False)


def split_above(index: ArrayLike, *, nbins: int = 256) -> tuple[float | None, NDArray[np.bool_]]:
    """Binary Otsu on a normalized-difference map: ``(threshold, index > threshold)``.

    The threshold (:func:`otsu_split`) is taken over the values within :data:`INDEX_RANGE` only; the
    mask covers every pixel (above 1 counts as above the threshold; NaN is False; no threshold: all False).
    """
    values = np.asarray(index, dtype=np.float32)
    fast = _split_above_fused(values, nbins)
    if fast is not None:
        return fast
    kept = _in_range(values)
    threshold, mask = otsu_split(kept, nbins=nbins)
    if threshold is None or kept is values:
        return threshold, mask
    with np.errstate(invalid="ignore"):
        return threshold, values > np.float32(threshold)


#: maps of at least this many values run their range and histogram passes as two halves on two
#: threads (the kernels release the GIL; extremes and counts combine exactly): a registered
#: 1012×1666 map is 1.7 M values, about 5 ms of one core
_SPLIT_MIN_VALUES = 1 << 19
_HALVES = ChunkPool(2 if (os.cpu_count() or 1) >= 2 else 1, name="hyperdrive-otsu")


def _on_halves(fn: Callable[..., Any], flat: NDArray[np.float32], *args: Any) -> list[Any]:
    """``fn(part, *args)`` for the two halves of ``flat`` on two threads; ``[fn(flat, *args)]`` for a small
    map or a one-core machine. Arrays among ``args`` that ``fn`` adds into are the caller's to split."""
    if flat.size < _SPLIT_MIN_VALUES or _HALVES.threads == 1:
        return [fn(flat, *args)]
    half = flat.size // 2
    return _HALVES.map(lambda part: fn(part, *args), (flat[:half], flat[half:]))


def _index_range(
    rng_fn: Callable[..., Any], flat: NDArray[np.float32], bounds: tuple[Any, Any]
) -> tuple[Any, Any, int]:
    """The ``index_range`` kernel's ``(min, max, count)`` over ``flat``, the halves combined as one pass
    would (a tie of ``-0.0`` and ``+0.0`` resolved as the kernel's bit order does)."""
    parts = [p for p in _on_halves(rng_fn, flat, *bounds) if p[2] > 0]
    if not parts:
        return np.float32(np.inf), np.float32(-np.inf), 0
    lo, hi, n = parts[0]
    for p_lo, p_hi, p_n in parts[1:]:
        if p_lo < lo or (p_lo == lo and np.signbit(p_lo)):
            lo = p_lo
        if p_hi > hi or (p_hi == hi and not np.signbit(p_hi)):
            hi = p_hi
        n += p_n
    return lo, hi, n


def _split_above_fused(values: NDArray[np.float32], nbins: int) -> tuple[float | None, NDArray[np.bool_]] | None:
    """:func:`split_above` in three passes with the numba kernels (range, histogram, mask), the same
    threshold and mask; None without the kernels, for non-contiguous maps and for ``nbins < 2``."""
    from skimage.filters import threshold_otsu

    rng_fn, hist_fn = kernel("index_range"), kernel("index_histogram")
    if rng_fn is None or hist_fn is None or not values.flags.c_contiguous or nbins < 2 or values.size == 0:
        return None
    flat = values.reshape(-1)
    bounds = np.float32(INDEX_RANGE[0]), np.float32(INDEX_RANGE[1])
    lo, hi, n = _index_range(rng_fn, flat, bounds)
    if n == 0:
        return None, np.zeros(values.shape, dtype=bool)
    lo, hi = np.float32(lo), np.float32(hi)
    if lo == hi:
        threshold = float(lo)
    else:
        # _exact_histogram's edges and centres
        edges = np.linspace(lo, hi, nbins + 1, endpoint=True, dtype=np.float32)
        centres = (edges[:-1] + edges[1:]) / np.float32(2.0)
        lower, upper = edges[:-1].copy(), edges[1:].copy()
        upper[-1] = np.inf
        scale = np.float32(float(nbins) / float(hi - lo))

        def histogram(part: NDArray[np.float32]) -> NDArray[np.float64]:
            counts = np.zeros(nbins, dtype=np.float64)
            hist_fn(part, *bounds, lo, scale, lower, upper, counts)
            return counts

        counts = np.sum(_on_halves(histogram, flat), axis=0)  # whole counts: exact in any order
        threshold = float(np.float32(threshold_otsu(hist=(counts, centres))))
    with np.errstate(invalid="ignore"):
        return threshold, np.asarray(values > np.float32(threshold))


def _finite_range(v: NDArray[np.float32]) -> tuple[np.float32, np.float32, NDArray[np.bool_] | None, bool] | None:
    """(min, max, finite mask or None when all finite, any inf) of the finite values; None when there are none."""
    if v.size == 0:
        return None
    # min/max propagate NaN and are much faster than nanmin/nanmax, so NaN costs extra passes only when present
    lo, hi = v.min(), v.max()
    if np.isfinite(lo) and np.isfinite(hi):
        return lo, hi, None, False
    finite = np.isfinite(v)
    if not finite.any():
        return None
    # one masked pass over the finite values, no gather (minMaxLoc returns the float32 values as doubles)
    lo_d, hi_d, _, _ = cv2.minMaxLoc(_as_2d(v), _as_2d(finite.view(np.uint8)))
    return np.float32(lo_d), np.float32(hi_d), finite, bool(np.isinf(v[~finite]).any())


def _as_2d(a: NDArray[Any]) -> NDArray[Any]:
    return np.ascontiguousarray(a.reshape(a.shape[0], -1) if a.ndim > 1 else a[None, :])


def _exact_histogram(
    v: NDArray[np.float32], lo: np.float32, hi: np.float32, finite: NDArray[np.bool_] | None, nbins: int
) -> tuple[NDArray[np.float64], NDArray[np.float32]]:
    """``np.histogram(v[finite], bins=nbins)`` exactly (counts, float32 bin centres), without gathering.

    NumPy's float32 edges; each value's bin is first guessed from ``(v − lo)·nbins/(hi − lo)``
    (within one bin) and then corrected against the edges as NumPy does, so values on an edge
    (ties) land in NumPy's bin. Up to 256 bins every pass is an OpenCV call on uint8 indices
    (a guess, two table look-ups, two compares, a masked integer ``calcHist``); more bins use NumPy.
    """
    edges = np.linspace(lo, hi, nbins + 1, endpoint=True, dtype=np.result_type(lo, hi, v))
    centres = (edges[:-1] + edges[1:]) / np.float32(2.0)
    # bin k is [edges[k], edges[k+1]), the last one closed: its upper bound is +inf here
    lower, upper = edges[:-1].copy(), edges[1:].copy()
    upper[-1] = np.inf
    scale = float(nbins) / float(hi - lo)
    if nbins > 256:
        with np.errstate(invalid="ignore"):
            t = v - lo  # subtract first (as NumPy): exact for values near lo, whatever lo's magnitude
            t *= np.float32(scale)
            np.minimum(t, np.float32(nbins - 1), out=t)
            if finite is not None:
                np.copyto(t, 0, where=~finite)  # NaN would cast to a wild index
            idx = t.astype(np.intp)
            idx -= v < np.take(lower, idx)
            idx += v >= np.take(upper, idx)
        flat = idx.ravel() if finite is None else idx[finite]
        return np.bincount(flat, minlength=nbins).astype(np.float64), centres
    v2 = _as_2d(v)
    # round(t − 0.5) saturated to 0…255, t = (v − lo)·scale ≥ 0: floor(t) within one bin. One fused pass
    # unless lo is so large against the bin width that float32 rounding of lo·scale could exceed ¼ bin.
    if (abs(float(lo)) * scale + nbins) * 2.0**-21 < 0.25:
        idx8 = cv2.convertScaleAbs(v2, alpha=scale, beta=-float(lo) * scale - 0.5)
    else:
        with np.errstate(invalid="ignore"):
            idx8 = cv2.convertScaleAbs(v2 - lo, alpha=scale, beta=-0.5)
    pad = np.full(256 - nbins, np.inf, np.float32)  # indices ≥ nbins (only v = hi can give one) step down
    low_at = cv2.LUT(idx8, np.concatenate([lower, pad]))
    up_at = cv2.LUT(idx8, np.concatenate([upper, pad]))
    cv2.subtract(idx8, 1, dst=idx8, mask=cv2.compare(v2, low_at, cv2.CMP_LT))  # type: ignore[call-overload]  # scalar src2
    cv2.add(idx8, 1, dst=idx8, mask=cv2.compare(v2, up_at, cv2.CMP_GE))
    mask = None if finite is None else _as_2d(finite.view(np.uint8))
    counts = cv2.calcHist([idx8], [0], mask, [nbins], [0, nbins]).ravel()
    return counts.astype(np.float64), centres


def _otsu_core(v: NDArray[np.float32], nbins: int) -> tuple[float | None, NDArray[np.bool_] | None, bool]:
    """(threshold or None without finite values, finite mask or None, any inf)."""
    from skimage.filters import threshold_otsu

    if nbins < 2:
        raise InputError(f"nbins must be at least 2, got {nbins}")
    found = _finite_range(v)
    if found is None:
        return None, None, False
    lo, hi, finite, has_inf = found
    if lo == hi:
        return float(lo), finite, has_inf
    counts, centres = _exact_histogram(v, lo, hi, finite, nbins)
    return float(np.float32(threshold_otsu(hist=(counts, centres)))), finite, has_inf


def otsu_split(values: ArrayLike, *, nbins: int = 256) -> tuple[float | None, NDArray[np.bool_]]:
    """Otsu's threshold and mask of the finite values: ``skimage.filters.threshold_otsu`` exactly.

    The histogram is NumPy's (``nbins`` bins over [min, max] of the finite float32 values, as
    ``skimage.exposure.histogram`` makes it), computed fast; the criterion is scikit-image's own
    (``threshold_otsu(hist=(counts, centres))``), so ties and plateaus resolve as there.

    Parameters
    ----------
    values : array_like
        Any shape, e.g. an NDVI map (rows, cols); cast to float32. NaN and ±inf are ignored.
    nbins : int
        Histogram bins (≥ 2).

    Returns
    -------
    threshold : float or None
        Values ``> threshold`` form the upper class (Otsu 1979); the single value when all finite
        values are equal; None when there is no finite value.
    mask : ndarray of bool, shape of ``values``
        ``values > threshold``; all False when fewer than two distinct finite values exist (NaN
        and inf are never True).

    Examples
    --------
    >>> threshold, vegetation = otsu_split(ndvi_map)  # doctest: +SKIP
    """
    v = np.asarray(values, dtype=np.float32)
    threshold, finite, _ = _otsu_core(v, nbins)
    if threshold is None:
        return None, np.zeros(v.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        mask = np.asarray(v > np.float32(threshold))
    if finite is not None:
        mask &= finite  # +inf is not a value of the split
    return threshold, mask


def otsu_threshold(values: ArrayLike, *, nbins: int = 256) -> float:
    """Otsu's threshold of the finite values (NaN ignored), as ``skimage.filters.threshold_otsu``.

    Parameters
    ----------
    values : array_like
        Any shape, e.g. an NDVI map (rows, cols); cast to float32.
    nbins : int
        Histogram bins over [min, max].

    Returns
    -------
    float
        Threshold; values ``> threshold`` form the upper class (Otsu 1979). See :func:`otsu_split`.

    Raises
    ------
    InputError
        No finite value, an inf value (mark invalid pixels with NaN), or ``nbins < 2``.
    """
    threshold, _, has_inf = _otsu_core(np.asarray(values, dtype=np.float32), nbins)
    if has_inf:
        raise InputError("values contain inf; mark invalid pixels with NaN")
    if threshold is None:
        raise InputError("no finite values to threshold (all NaN or empty)")
    return threshold


def multi_otsu_thresholds(values: ArrayLike, *, classes: int = 3, nbins: int = 256) -> NDArray[np.float64]:
    """Multi-Otsu thresholds of the finite values (Liao et al. 2001, via scikit-image).

    Returns
    -------
    (classes − 1,) ndarray
        Increasing thresholds.
    """
    from skimage.filters import threshold_multiotsu

    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise InputError("no finite values to threshold (all NaN or empty)")
    if classes < 2:
        raise InputError(f"classes must be at least 2, got {classes}")
    return np.asarray(threshold_multiotsu(v, classes=classes, nbins=nbins), dtype=np.float64)


def _otsu(index: NDArray[np.float32], nbins: int, classes: int) -> NDArray[np.float64]:
    return np.array([otsu_threshold(index, nbins=nbins)])


def _multi(index: NDArray[np.float32], nbins: int, classes: int) -> NDArray[np.float64]:
    return multi_otsu_thresholds(index, classes=classes, nbins=nbins)


#: thresholding method → function(index map, nbins, classes) → increasing thresholds; vegetation lies above the last
THRESHOLD_METHODS: dict[str, Callable[[NDArray[np.float32], int, int], NDArray[np.float64]]] = {
    "otsu": _otsu,
    "multi-otsu": _multi,
}


@dataclass(frozen=True)
class VegetationSegmentation:
    """A vegetation mask and how it was obtained.

    Attributes
    ----------
    mask : (rows, cols) ndarray of bool
        True for vegetation (NDVI above the top threshold; NaN pixels are False).
    ndvi : (rows, cols) ndarray of float32
        NDVI map (eq. 15) [dimensionless].
    thresholds : (k,) ndarray
        Thresholds on NDVI (one for binary Otsu) [dimensionless].
    method : str
        Key of :data:`THRESHOLD_METHODS`.
    """

    mask: NDArray[np.bool_]
    ndvi: NDArray[np.float32]
    thresholds: NDArray[np.float64]
    method: str

    @property
    def threshold(self) -> float:
        """The threshold separating vegetation (the top one for multi-Otsu)."""
        return float(self.thresholds[-1])


def vegetation_mask(
    cube: ArrayLike,
    wavelength_nm: ArrayLike,
    *,
    method: str = "otsu",
    nbins: int = 256,
    classes: int = 3,
) -> VegetationSegmentation:
    """Segment vegetation by thresholding NDVI (paper Section VII-A: binary Otsu, no post-processing).

    The threshold is computed over the NDVI values within :data:`INDEX_RANGE` (noise on near-zero
    reflectance gives values far outside, which would otherwise decide the threshold); the mask covers
    every pixel.

    Parameters
    ----------
    cube : (rows, cols, bands) array_like
        Calibrated (reflectance) or uncalibrated (counts) cube.
    wavelength_nm : (bands,) array_like
        Band centres [nm].
    method : {"otsu", "multi-otsu"}
        Threshold method; multi-Otsu labels the top of ``classes`` classes as vegetation.
    nbins : int
        Histogram bins.
    classes : int
        Classes for multi-Otsu.

    Returns
    -------
    VegetationSegmentation
    """
    if method not in THRESHOLD_METHODS:
        raise ConfigurationError(f"unknown threshold method {method!r}; use one of {sorted(THRESHOLD_METHODS)}")
    index = ndvi(cube, wavelength_nm)
    thresholds = THRESHOLD_METHODS[method](_in_range(index), nbins, classes)
    with np.errstate(invalid="ignore"):
        mask = index > thresholds[-1]
    return VegetationSegmentation(mask=mask, ndvi=index, thresholds=thresholds, method=method)


def iou(prediction: ArrayLike, truth: ArrayLike, *, valid: ArrayLike | None = None) -> float:
    """Intersection over union of two boolean masks.

    Parameters
    ----------
    prediction, truth : array_like of bool
        Same shape.
    valid : array_like of bool, optional
        Only these pixels count.

    Returns
    -------
    float
        |P ∩ T| / |P ∪ T|; 1.0 when both masks are empty.
    """
    p = np.asarray(prediction, dtype=bool)
    t = np.asarray(truth, dtype=bool)
    if p.shape != t.shape:
        raise InputError(f"prediction and truth must have the same shape, got {p.shape} and {t.shape}")
    if valid is not None:
        v = np.asarray(valid, dtype=bool)
        if v.shape != p.shape:
            raise InputError(f"valid must have shape {p.shape}, got {v.shape}")
        p, t = p & v, t & v
    union = int(np.count_nonzero(p | t))
    return 1.0 if union == 0 else int(np.count_nonzero(p & t)) / union


def vegetation_iou(
    cube: ArrayLike, wavelength_nm: ArrayLike, truth: ArrayLike, *, method: str = "otsu"
) -> tuple[float, VegetationSegmentation]:
    """IoU of the NDVI/Otsu vegetation mask of ``cube`` against a truth mask (acceptance helper).

    Parameters
    ----------
    cube : (rows, cols, bands) array_like
        Calibrated or uncalibrated cube.
    wavelength_nm : (bands,) array_like
        Band centres [nm].
    truth : (rows, cols) array_like of bool
        True vegetation pixels.
    method : str
        See :func:`vegetation_mask`.

    Returns
    -------
    (float, VegetationSegmentation)
    """
    seg = vegetation_mask(cube, wavelength_nm, method=method)
    return iou(seg.mask, truth), seg
