"""Vegetation masks: Otsu's threshold on NDVI (paper Section VII-A), multi-Otsu, IoU.

NaN pixels are ignored by the thresholds and are never vegetation. The same functions work on
calibrated (reflectance) and uncalibrated (counts) cubes, so the two can be compared.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.terrain.indices import ndvi

__all__ = [
    "THRESHOLD_METHODS",
    "VegetationSegmentation",
    "iou",
    "multi_otsu_thresholds",
    "otsu_threshold",
    "vegetation_iou",
    "vegetation_mask",
]


def _histogram(values: NDArray[np.float32], nbins: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    # min/max propagate NaN and are much faster than nanmin/nanmax, so NaN costs extra passes only when present
    finite_mask = None
    lo, hi = float(values.min()), float(values.max())
    if np.isnan(lo) or np.isnan(hi):
        finite = np.isfinite(values)
        if not finite.any():
            raise InputError("no finite values to threshold (all NaN or empty)")
        finite_mask = finite.astype(np.uint8)
        lo, hi = float(values[finite].min()), float(values[finite].max())
    if np.isinf(lo) or np.isinf(hi):
        raise InputError("values contain inf; mark invalid pixels with NaN")
    if hi == lo:
        n = values.size if finite_mask is None else int(finite_mask.sum())
        return np.array([float(n)]), np.array([lo])
    # same bins as np.histogram(range=(lo, hi)); the top edge is nudged up so the maximum falls in the last bin
    top = hi + (hi - lo) * 1e-6
    img = values.reshape(values.shape[0], -1) if values.ndim > 1 else values[None, :]
    img = np.ascontiguousarray(img)
    mask = None if finite_mask is None else finite_mask.reshape(img.shape)
    counts = cv2.calcHist([img], [0], mask, [nbins], [lo, top]).ravel().astype(np.float64)
    edges = np.linspace(lo, hi, nbins + 1)
    return counts, (edges[:-1] + edges[1:]) / 2


def otsu_threshold(values: ArrayLike, *, nbins: int = 256) -> float:
    """Otsu's threshold of the finite values (NaN ignored), as ``skimage.filters.threshold_otsu``.

    Parameters
    ----------
    values : array_like
        Any shape, e.g. an NDVI map (rows, cols).
    nbins : int
        Histogram bins over [min, max].

    Returns
    -------
    float
        Threshold; values ``> threshold`` form the upper class (Otsu 1979).
    """
    v = np.asarray(values, dtype=np.float32)
    if nbins < 2:
        raise InputError(f"nbins must be at least 2, got {nbins}")
    if v.size == 0:
        raise InputError("no finite values to threshold (all NaN or empty)")
    counts, centres = _histogram(v, nbins)
    if counts.size == 1:
        return float(centres[0])
    w1 = np.cumsum(counts)
    w2 = np.cumsum(counts[::-1])[::-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        m1 = np.cumsum(counts * centres) / w1
        m2 = (np.cumsum((counts * centres)[::-1]) / w2[::-1])[::-1]
    var12 = w1[:-1] * w2[1:] * (m1[:-1] - m2[1:]) ** 2
    return float(centres[int(np.nanargmax(var12))])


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
        NDVI map (eq. 14) [dimensionless].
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
    thresholds = THRESHOLD_METHODS[method](index, nbins, classes)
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
