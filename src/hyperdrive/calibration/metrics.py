"""Error metrics of white-reference models (paper Table III, eqs. 12–13), streamed over samples.

Per pixel (r, c), over the N evaluated samples s and the B bands λ:

* ``MSE(r, c) = 1/(N·B) Σ_s Σ_λ (I'_s − I_s)²`` and ``MAE(r, c) = 1/(N·B) Σ_s Σ_λ |I'_s − I_s|``
  (eq. 12, averaged over bands too so that numbers are comparable across cameras);
* ``SAM(r, c) = 1/N Σ_s arccos( ⟨I'_s, I_s⟩ / (‖I'_s‖ ‖I_s‖) )`` [rad] — the standard spectral angle
  between the predicted and true *spectrum* of the pixel in each sample, averaged over samples.
  The paper's eq. 13 sums over samples inside the arccos and squares sums instead of summing
  squares, which is not a spectral angle; we compute the standard one. A sample where either
  spectrum has zero norm has no angle: it is NaN and left out of the mean (a pixel with no valid
  sample has SAM NaN and is left out of the statistics over pixels).

Table III reports, for each metric, the mean and standard deviation (σ, ddof = 0) over pixels.
:func:`radial_profile` bins a per-pixel error map by normalized distance from the image centre
(0 at the centre, 1 at the corners), since errors grow towards the edges.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import InputError

if TYPE_CHECKING:
    from hyperdrive.calibration.models.base import WhiteModel

__all__ = [
    "ErrorAccumulator",
    "ErrorSummary",
    "PixelErrors",
    "inference_seconds",
    "radial_profile",
    "spectral_angle",
]


def spectral_angle(predicted: ArrayLike, target: ArrayLike) -> NDArray[np.float64]:
    """Spectral angle between spectra along the last axis [rad].

    Parameters
    ----------
    predicted, target : (..., bands) array_like
        Spectra (broadcastable).

    Returns
    -------
    (...) ndarray of float64
        ``arccos(⟨a, b⟩ / (‖a‖ ‖b‖))`` in [0, π]; NaN where either norm is 0 or an input is non-finite.

    Examples
    --------
    >>> float(spectral_angle([1.0, 0.0], [0.0, 2.0]))  # doctest: +ELLIPSIS
    1.5707963...
    """
    a = np.asarray(predicted, dtype=np.float64)
    b = np.asarray(target, dtype=np.float64)
    dot = np.sum(a * b, axis=-1)
    norm = np.sqrt(np.sum(a * a, axis=-1) * np.sum(b * b, axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.where(norm > 0, dot / np.where(norm > 0, norm, 1.0), np.nan)
    return np.arccos(np.clip(cos, -1.0, 1.0))


@dataclass(frozen=True)
class ErrorSummary:
    """Mean and σ over pixels of the per-pixel errors (one Table III row).

    Attributes
    ----------
    mse, mse_std : float
        [normalized counts²]
    mae, mae_std : float
        [normalized counts]
    sam, sam_std : float
        [rad]
    """

    mse: float
    mse_std: float
    mae: float
    mae_std: float
    sam: float
    sam_std: float

    def to_dict(self) -> dict[str, float | None]:
        """JSON-able (NaN → None)."""
        return {k: (None if not np.isfinite(v) else float(v)) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class PixelErrors:
    """Per-pixel error maps.

    Attributes
    ----------
    mse, mae, sam : (rows, cols) ndarray of float64
        Error maps (SAM NaN where no sample had a valid angle).
    n_samples : int
        Samples evaluated.
    """

    mse: NDArray[np.float64]
    mae: NDArray[np.float64]
    sam: NDArray[np.float64]
    n_samples: int

    def summary(self) -> ErrorSummary:
        """Mean and σ over pixels (NaN pixels excluded)."""

        def stats(m: NDArray[np.float64]) -> tuple[float, float]:
            v = m[np.isfinite(m)]
            return (float(v.mean()), float(v.std())) if v.size else (float("nan"), float("nan"))

        (a, b), (c, d), (e, f) = stats(self.mse), stats(self.mae), stats(self.sam)
        return ErrorSummary(a, b, c, d, e, f)


class ErrorAccumulator:
    """Accumulate per-pixel MSE / MAE / SAM over blocks of samples (bounded memory).

    Parameters
    ----------
    cube_shape : (rows, cols, bands)
    """

    def __init__(self, cube_shape: tuple[int, int, int]) -> None:
        rows, cols, bands = cube_shape
        self.cube_shape = (int(rows), int(cols), int(bands))
        self._sq = np.zeros((rows, cols), dtype=np.float64)
        self._abs = np.zeros((rows, cols), dtype=np.float64)
        self._sam = np.zeros((rows, cols), dtype=np.float64)
        self._sam_n = np.zeros((rows, cols), dtype=np.int64)
        self._n = 0

    def update(self, predicted: ArrayLike, target: ArrayLike) -> None:
        """Add a block ``(n, rows, cols, bands)`` of predictions and targets."""
        p = np.asarray(predicted, dtype=np.float64)
        t = np.asarray(target, dtype=np.float64)
        if p.shape != t.shape or p.ndim != 4 or p.shape[1:] != self.cube_shape:
            raise InputError(f"predicted and target must both be (n, {self.cube_shape}), got {p.shape} and {t.shape}")
        diff = p - t
        self._sq += np.sum(diff * diff, axis=(0, 3))
        self._abs += np.sum(np.abs(diff), axis=(0, 3))
        angle = spectral_angle(p, t)
        valid = np.isfinite(angle)
        self._sam += np.sum(np.where(valid, angle, 0.0), axis=0)
        self._sam_n += np.sum(valid, axis=0)
        self._n += p.shape[0]

    def result(self) -> PixelErrors:
        """Per-pixel maps of everything accumulated so far."""
        if self._n == 0:
            raise InputError("no samples were evaluated; the chosen subset is empty")
        denom = float(self._n * self.cube_shape[2])
        with np.errstate(invalid="ignore", divide="ignore"):
            sam = np.where(self._sam_n > 0, self._sam / np.maximum(self._sam_n, 1), np.nan)
        return PixelErrors(self._sq / denom, self._abs / denom, sam, self._n)


def radial_profile(error_map: ArrayLike, *, n_bins: int = 10) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean of a (rows, cols) error map in rings of normalized distance from the image centre.

    Parameters
    ----------
    error_map : (rows, cols) array_like
        Per-pixel error; NaN pixels are ignored.
    n_bins : int
        Equal-width rings over [0, 1]; distance 1 is a corner pixel centre.

    Returns
    -------
    bin_edges : (n_bins+1,) ndarray
        [normalized distance]
    mean_error : (n_bins,) ndarray
        Mean error per ring (NaN for an empty ring).
    """
    m = np.asarray(error_map, dtype=np.float64)
    if m.ndim != 2 or m.size == 0:
        raise InputError(f"error_map must be a non-empty (rows, cols) array, got shape {m.shape}")
    if n_bins < 1:
        raise InputError(f"n_bins must be ≥ 1, got {n_bins}")
    rows, cols = m.shape
    rc, cc = (rows - 1) / 2.0, (cols - 1) / 2.0
    r, c = np.mgrid[0:rows, 0:cols]
    radius = np.hypot(rc, cc)
    dist = np.hypot(r - rc, c - cc) / (radius if radius > 0 else 1.0)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    which = np.clip(np.digitize(dist, edges[1:-1]), 0, n_bins - 1)
    ok = np.isfinite(m)
    sums = np.bincount(which[ok], weights=m[ok], minlength=n_bins)
    counts = np.bincount(which[ok], minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    return edges, mean


def inference_seconds(model: WhiteModel, *, repeats: int = 5, spectrum: ArrayLike | None = None) -> float:
    """Median wall time of ``model.predict`` for one white reference [s] (measured, never asserted).

    ``spectrum`` defaults to a mid-range synthetic spectrum at the base integration time.
    """
    pre = model.preprocessing
    s = (
        np.full(pre.n_pixels, 0.5 * pre.spectrometer_saturation_count, dtype=np.float32)
        if spectrum is None
        else np.asarray(spectrum)
    )
    t = pre.spectrometer_base_integration_time_ms
    model.predict(s, t)  # warm-up (page faults, lazy buffers)
    times: list[float] = []
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        model.predict(s, t)
        times.append(time.perf_counter() - start)
    return float(np.median(times))
