"""Per-pixel multiple linear regression (the paper's MLR), fitted from streamed sufficient statistics.

Every pixel (r, c) and band λ gets its own ordinary-least-squares model with intercept,
``y(r, c, λ) = b(r, c, λ) + Σ_j w_j(r, c, λ) · x_j``. The features x of a sample are shared by all
pixels, so one pass over the campaign accumulates, in float64,

* ``XᵀX`` — (p+1, p+1) with the intercept column first (it holds n and Σx), shared by every pixel;
* ``XᵀY`` — (p+1, rows·cols·bands), one column per output,

and one solve gives all pixels at once. Solve (:func:`solve_mlr`): centre the statistics
(``Sxx = XᵀX − n·x̄x̄ᵀ``, ``Sxy = XᵀY − n·x̄ȳᵀ``, as scikit-learn centres before its lstsq),
scale features to unit variance, and solve with the eigendecomposition of the correlation matrix.
Constant features get weight 0. When that matrix is rank-deficient (smallest eigenvalue below
``RANK_TOL`` × the largest, e.g. a spectrometer band that is always 0), a tiny ridge
``RIDGE × λ_max`` is added to every eigenvalue — only then — so the weights stay finite; predictions
on the training span are unaffected to ~1e-8.

Scale-out contract (Dask fits by pixel tile): the solve of a pixel uses only ``XᵀX`` and that pixel's
columns of ``XᵀY``. :func:`mlr_sufficient_statistics` accepts a pixel window (``rows``, ``cols``) and
reads sample blocks with the same boundaries whatever the window, in store order, so the statistics
of a window equal the corresponding columns of the whole-image statistics, and
``solve_mlr(xtx, xty_window)`` equals the window of the whole-image solve bit for bit (tested).
Assemble a model from per-tile weights with :meth:`MLRWhiteModel.from_tiles`.

Weights are stored as float32 (p+1, rows·cols·bands), so prediction is one matrix product.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Self

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import progress
from hyperdrive.calibration.models.base import Preprocessing, WhiteModel
from hyperdrive.errors import InputError

if TYPE_CHECKING:
    from hyperdrive.calibration.training import TrainingData

__all__ = ["MLRStatistics", "MLRWhiteModel", "mlr_sufficient_statistics", "solve_mlr"]

#: relative eigenvalue below which the feature correlation matrix counts as rank-deficient
RANK_TOL = 1e-12
#: ridge (relative to the largest eigenvalue) added only in the rank-deficient case
RIDGE = 1e-10
#: default campaign samples per streamed block
DEFAULT_BLOCK = 16
#: outputs per float64 chunk when accumulating XᵀY (bounds the float64 copy of a block)
_COLUMN_CHUNK = 1 << 18


@dataclass
class MLRStatistics:
    """Sufficient statistics of a least-squares fit with intercept.

    Attributes
    ----------
    xtx : (p+1, p+1) ndarray of float64
        ``XaᵀXa`` with ``Xa = [1, X]``.
    xty : (p+1, rows, cols, bands) ndarray of float64
        ``XaᵀY`` for the pixel window.
    """

    xtx: NDArray[np.float64]
    xty: NDArray[np.float64]

    @property
    def n(self) -> int:
        """Number of samples accumulated."""
        return int(np.rint(self.xtx[0, 0]))


def _augment(x: NDArray[np.floating]) -> NDArray[np.float64]:
    xa = np.empty((x.shape[0], x.shape[1] + 1), dtype=np.float64)
    xa[:, 0] = 1.0
    xa[:, 1:] = x
    return xa


def mlr_sufficient_statistics(
    data: TrainingData,
    subset: str = "train",
    *,
    rows: slice = slice(None),
    cols: slice = slice(None),
    block: int = DEFAULT_BLOCK,
    augmented: bool = True,
    show_progress: bool = False,
) -> MLRStatistics:
    """Accumulate ``XᵀX`` and ``XᵀY`` over ``subset`` in one pass (sample blocks in store order).

    Parameters
    ----------
    data : TrainingData
        Streamed campaign view.
    subset : str
        ``"train"``, ``"val"`` or ``"test"``.
    rows, cols : slice
        Pixel window (step 1); the result equals the window of the whole-image statistics.
    block : int
        Campaign samples per block (use the same value for tile-wise and whole-image fits).
    augmented : bool
        Use the augmented training rows.
    show_progress : bool
        Progress bar over blocks.

    Returns
    -------
    MLRStatistics
    """
    n_rows, n_cols, bands = data.cube_shape
    r = range(n_rows)[rows]
    c = range(n_cols)[cols]
    if r.step != 1 or c.step != 1 or len(r) == 0 or len(c) == 0:
        raise InputError(f"pixel window must be a non-empty contiguous slice, got rows={rows}, cols={cols}")
    p = data.preprocessing.n_bands + 1
    m = len(r) * len(c) * bands
    xtx = np.zeros((p, p), dtype=np.float64)
    xty = np.zeros((p, m), dtype=np.float64)
    n_blocks = -(-data.campaign.n_samples // block)
    blocks = data.sample_blocks(subset, block, augmented=augmented, rows=rows, cols=cols)
    for x, y in progress(blocks, total=n_blocks, description="MLR statistics", enabled=show_progress):
        xa = _augment(x)
        xtx += xa.T @ xa
        flat = y.reshape(y.shape[0], m)
        for start in range(0, m, _COLUMN_CHUNK):
            stop = min(start + _COLUMN_CHUNK, m)
            xty[:, start:stop] += xa.T @ flat[:, start:stop].astype(np.float64)
    return MLRStatistics(xtx, xty.reshape(p, len(r), len(c), bands))


def solve_mlr(xtx: NDArray[np.float64], xty: NDArray[np.float64]) -> tuple[NDArray[np.float64], bool]:
    """Least-squares weights from sufficient statistics (see module docstring).

    Parameters
    ----------
    xtx : (p+1, p+1) ndarray
        ``XaᵀXa`` (intercept first).
    xty : (p+1, ...) ndarray
        ``XaᵀY`` for any number of outputs (trailing dims kept).

    Returns
    -------
    weights : (p+1, ...) ndarray of float64
        Row 0 is the intercept, rows 1.. the feature weights.
    rank_deficient : bool
        True when the tiny ridge was needed.
    """
    xtx = np.asarray(xtx, dtype=np.float64)
    xty = np.asarray(xty, dtype=np.float64)
    p = xtx.shape[0]
    if xtx.shape != (p, p) or xty.shape[0] != p or p < 1:
        raise InputError(f"xtx must be (p+1, p+1) and xty (p+1, ...), got {xtx.shape} and {xty.shape}")
    n = xtx[0, 0]
    if n < 1:
        raise InputError("no samples in the statistics; the training subset is empty")
    shape = xty.shape[1:]
    rhs_all = xty.reshape(p, -1)
    sx = xtx[0, 1:]
    sy = rhs_all[0]
    sxx = xtx[1:, 1:] - np.outer(sx, sx) / n
    sxy = rhs_all[1:] - np.outer(sx, sy) / n
    var = np.diag(sxx).copy()
    active = var > 1e-14 * max(float(var.max(initial=0.0)), 1e-300)
    w = np.zeros((p - 1, rhs_all.shape[1]), dtype=np.float64)
    deficient = False
    if np.any(active):
        d = np.sqrt(var[active])
        corr = sxx[np.ix_(active, active)] / np.outer(d, d)
        evals, evecs = np.linalg.eigh(corr)
        if evals[0] <= RANK_TOL * evals[-1]:
            deficient = True
            evals = np.maximum(evals, 0.0) + RIDGE * evals[-1]
        inv = (evecs / evals) @ evecs.T
        w[active] = (inv @ (sxy[active] / d[:, None])) / d[:, None]
    intercept = sy / n - (sx / n) @ w
    weights = np.concatenate([intercept[None], w], axis=0)
    return weights.reshape(p, *shape), deficient


class MLRWhiteModel(WhiteModel):
    """Per-pixel OLS white-reference model (paper Sec. IV-B, "Regression Modeling").

    Parameters
    ----------
    preprocessing : Preprocessing
        Feature constants.
    weights : (n_bands+1, rows·cols·bands) array_like
        Intercept row first; stored as float32.
    """

    kind = "mlr"

    def __init__(
        self,
        preprocessing: Preprocessing,
        weights: NDArray[np.floating],
        *,
        config: dict[str, Any] | None = None,
        metrics: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(preprocessing, config=config, metrics=metrics)
        rows, cols, bands = preprocessing.cube_shape
        expected = (preprocessing.n_bands + 1, rows * cols * bands)
        w = np.asarray(weights)
        if w.shape != expected:
            w = w.reshape(w.shape[0], -1) if w.ndim > 2 else w
            if w.shape != expected:
                raise InputError(f"MLR weights must be {expected}, got {np.asarray(weights).shape}")
        if not np.all(np.isfinite(w)):
            raise InputError("MLR weights contain NaN or inf")
        self.weights = np.ascontiguousarray(w, dtype=np.float32)
        self._bias = self.weights[0]
        self._w = np.ascontiguousarray(self.weights[1:])

    def predict_features(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """One matrix product: ``[1, x] @ W`` → (n, rows, cols, bands) float32."""
        x = np.asarray(x, dtype=np.float32)
        out = x @ self._w
        out += self._bias
        return out.reshape(x.shape[0], *self.cube_shape)

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """``{"weights": (n_bands+1, rows·cols·bands) float32}``."""
        return {"weights": self.weights}

    @classmethod
    def from_arrays(cls, preprocessing: Preprocessing, arrays: dict[str, NDArray[Any]], config: dict[str, Any]) -> Self:
        """Rebuild from :meth:`to_arrays`."""
        return cls(preprocessing, arrays["weights"], config=config)

    @classmethod
    def from_tiles(
        cls,
        preprocessing: Preprocessing,
        tiles: Iterable[tuple[slice, slice, NDArray[np.floating]]],
        *,
        config: dict[str, Any] | None = None,
        metrics: dict[str, Any] | None = None,
    ) -> Self:
        """Assemble a model from per-tile weights ``(row_slice, col_slice, (p+1, tr, tc, bands))``.

        Raises :class:`InputError` when the tiles do not cover every pixel exactly once.
        """
        rows, cols, bands = preprocessing.cube_shape
        p = preprocessing.n_bands + 1
        full = np.zeros((p, rows, cols, bands), dtype=np.float32)
        covered = np.zeros((rows, cols), dtype=np.int32)
        for rs, cs, w in tiles:
            w = np.asarray(w)
            target = full[:, rs, cs, :]
            if w.shape != target.shape:
                raise InputError(f"tile weights for rows {rs}, cols {cs} must be {target.shape}, got {w.shape}")
            full[:, rs, cs, :] = w
            covered[rs, cs] += 1
        if not np.all(covered == 1):
            raise InputError(
                f"tiles must cover every pixel exactly once; {int(np.sum(covered == 0))} pixels missing, "
                f"{int(np.sum(covered > 1))} covered twice"
            )
        return cls(preprocessing, full.reshape(p, -1), config=config, metrics=metrics)

    @classmethod
    def fit(cls, data: TrainingData, *, config: dict[str, Any], show_progress: bool = True) -> Self:
        """One streamed pass over the training subset, then one solve (config: ``block``)."""
        block = int(config.get("block", DEFAULT_BLOCK))
        start = time.perf_counter()
        stats = mlr_sufficient_statistics(data, "train", block=block, show_progress=show_progress)
        weights, deficient = solve_mlr(stats.xtx, stats.xty)
        p = data.preprocessing.n_bands + 1
        metrics = {
            "n_train_rows": stats.n,
            "rank_deficient": deficient,
            "fit_seconds": time.perf_counter() - start,
        }
        return cls(data.preprocessing, weights.reshape(p, -1), config=dict(config), metrics=metrics)
