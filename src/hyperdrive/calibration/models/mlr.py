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
columns of ``XᵀY``. :func:`mlr_sufficient_statistics` accepts a pixel window (``rows``, ``cols``);
``XᵀX`` is computed identically for every window, ``XᵀY`` is accumulated *exactly* (integer-valued
float64 fixed point, see the function) so it is independent of window, block order and BLAS, and
:func:`solve_mlr` applies the per-pixel solve with elementwise operations in a fixed order. Hence
``solve_mlr(xtx, mlr_sufficient_statistics(data, rows=rs, cols=cs).xty)`` equals the ``[:, rs, cs]``
window of the whole-image weights bit for bit (tested). Plain BLAS matrix products do *not* give
this: their result for a column depends on its position in the matrix.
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
DEFAULT_BLOCK = 64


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


def _exact_split(
    a: NDArray[np.float64], bits: int, e: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Split ``a`` (n, p, bands) into integer-valued hi/lo parts: ``a ≈ (hi + lo·2^-bits) · 2^-e`` per (p, band).

    ``e`` defaults to the exponent of ``a``'s own largest magnitudes (:func:`_split_exponent`); pass the
    whole subset's to split it block by block (elementwise, so the parts are the same).
    """
    if e is None:
        e = _split_exponent(np.max(np.abs(a), axis=0), bits)
    scaled = a * np.exp2(e)
    hi = np.rint(scaled)
    lo = np.rint((scaled - hi) * np.exp2(bits))
    return hi, lo, e


def _split_exponent(amax: NDArray[np.float64], bits: int) -> NDArray[np.float64]:
    """Per (p, band) exponent of :func:`_exact_split` for coefficients of largest magnitude ``amax``."""
    _, k = np.frexp(amax)  # amax < 2^k
    return (bits - k).astype(np.float64)


#: augmented rows whose exact coefficients are formed at a time (memory ∝ this, not the campaign)
_COEF_BLOCK_ROWS = 4096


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

    ``XᵀY`` is computed *exactly* so that it does not depend on the pixel window, the block order or
    the BLAS kernel: every target is ``y = counts · g`` with integer counts and a per-row, per-band
    factor g (:meth:`TrainingData.gains`), so ``Σ_s x_sj y_sm = Σ_s (x_sj g_sb) · counts_sm``. The
    coefficients ``a_sjb = x_sj g_sb`` are split into two integer-valued float64 parts of ``q`` bits
    each (fixed point with one exponent per (j, b) over the whole subset, ~2q ≈ 46 significant bits);
    their products with 16-bit counts and the sums over ≤ 2^(52−16−q) rows are exact in float64, so
    any summation order gives the same bits. Float rounding happens once, when the parts are combined.
    Augmented replicas share their sample's counts, so their integer coefficients are summed first
    (exact) and each sample's cube is read and multiplied once.

    Parameters
    ----------
    data : TrainingData
        Streamed campaign view.
    subset : str
        ``"train"``, ``"val"`` or ``"test"``.
    rows, cols : slice
        Pixel window (step 1); the result equals the window of the whole-image statistics bit for bit.
    block : int
        Campaign samples per block.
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
    n_total = data.n_samples(subset, augmented=augmented)
    if n_total == 0:
        raise InputError(f"subset {subset!r} is empty; nothing to fit")
    bits = 52 - 16 - int(np.ceil(np.log2(n_total + 1)))
    if bits < 16:
        raise InputError(f"{n_total} rows are too many for one exact accumulation; fit at most 2^20 rows")
    xa_all = _augment(data.features(subset, augmented=augmented))
    gains = data.gains(subset, augmented=augmented)
    # coefficients a = x·g (rows, p, bands) are formed block by block, never for the whole subset:
    # first the largest magnitude per (p, band), for the exponent of the exact split
    amax = np.zeros((xa_all.shape[1], bands))
    for a in range(0, n_total, _COEF_BLOCK_ROWS):
        coef = xa_all[a : a + _COEF_BLOCK_ROWS, :, None] * gains[a : a + _COEF_BLOCK_ROWS, None, :]
        np.maximum(amax, np.max(np.abs(coef), axis=0), out=amax)
    exponent = _split_exponent(amax, bits)
    n_unique = data.n_samples(subset, augmented=False)
    reps = n_total // n_unique  # replicas of a sample share its counts: their coefficients are summed

    def split_block(first: int, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Exact hi/lo coefficient parts of unique samples [first, first + n): (bands, p, n) each."""
        rows_ = slice(first * reps, (first + n) * reps)
        coef = xa_all[rows_, :, None] * gains[rows_, None, :]
        hi, lo, _ = _exact_split(coef, bits, exponent)
        if reps > 1:  # integer-valued parts: the sum over replicas is exact
            hi = hi.reshape(n, reps, *hi.shape[1:]).sum(axis=1)
            lo = lo.reshape(n, reps, *lo.shape[1:]).sum(axis=1)
        return np.ascontiguousarray(hi.transpose(2, 1, 0)), np.ascontiguousarray(lo.transpose(2, 1, 0))

    p = xa_all.shape[1]
    n_pix = len(r) * len(c)
    xtx = xa_all.T @ xa_all
    # band-major accumulators keep every update contiguous
    acc_hi = np.zeros((bands, p, n_pix), dtype=np.float64)
    acc_lo = np.zeros((bands, p, n_pix), dtype=np.float64)
    n_blocks = -(-data.campaign.n_samples // block)
    blocks = data.count_blocks(subset, block, augmented=False, rows=rows, cols=cols)
    pos = 0
    for _, counts, _ in progress(blocks, total=n_blocks, description="MLR statistics", enabled=show_progress):
        n = counts.shape[0]
        flat = counts.reshape(n, n_pix, bands)
        hi_t, lo_t = split_block(pos, n)
        for band in range(bands):
            cb = flat[:, :, band].astype(np.float64)
            acc_hi[band] += hi_t[band] @ cb
            acc_lo[band] += lo_t[band] @ cb
        pos += n
    scale = np.exp2(-exponent).T[:, :, None]  # (bands, p, 1)
    acc_hi *= scale
    acc_lo *= scale * np.exp2(-bits)
    acc_hi += acc_lo
    del acc_lo
    xty = np.ascontiguousarray(np.moveaxis(acc_hi, 0, 2))  # (p, n_pix, bands)
    xty = xty.reshape(p, len(r), len(c), bands)
    corr = data.dark_correction(subset, augmented=augmented)
    if corr is not None:
        # dark-model targets: y = counts·g − g·bias − g·k·current + d_ref, per pixel with elementwise
        # operations in a fixed order (window independent, like the exact part)
        g, gk, ones = corr
        pre = data.preprocessing
        assert pre.camera_dark is not None
        bias = pre.camera_dark.bias_counts[rows, cols].astype(np.float64)
        current = pre.camera_dark.current_counts_per_ms[rows, cols].astype(np.float64)
        d_ref = pre.camera_dark_norm[rows, cols].astype(np.float64)
        a_g = xa_all.T @ g  # (p, bands)
        a_gk = xa_all.T @ gk
        a_1 = xa_all.T @ ones  # (p, bands)
        xty -= a_g[:, None, None, :] * bias[None]
        xty -= a_gk[:, None, None, :] * current[None]
        xty += a_1[:, None, None, :] * d_ref[None]
    return MLRStatistics(xtx, xty)


def _per_item_matmul(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a (k, p) @ b (p, items, width)`` as one small product per item → (k, items, width).

    A single BLAS product's result for a column depends on the column's position in the matrix;
    a stack of identical small products does not, which keeps tile-wise solves bit-identical.
    """
    stacked = np.ascontiguousarray(np.moveaxis(b, 0, 1))  # (items, p, width)
    return np.moveaxis(np.matmul(a[None], stacked), 0, 1)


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
        Row 0 is the intercept, rows 1.. the feature weights. Every output column is computed with
        the same operations whatever the other columns (bit-identical tile-wise solves).
    rank_deficient : bool
        True when the tiny ridge was needed.
    """
    xtx = np.asarray(xtx, dtype=np.float64)
    xty = np.asarray(xty, dtype=np.float64)
    p = xtx.shape[0]
    if xtx.ndim != 2 or xtx.shape != (p, p) or xty.shape[:1] != (p,) or p < 1:
        raise InputError(f"xtx must be (p+1, p+1) and xty (p+1, ...), got {xtx.shape} and {xty.shape}")
    n = xtx[0, 0]
    if n < 1:
        raise InputError("no samples in the statistics; the training subset is empty")
    shape = xty.shape[1:]
    width = shape[-1] if len(shape) >= 1 else 1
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
        rhs = (sxy[active] / d[:, None]).reshape(int(active.sum()), -1, width)
        w[active] = _per_item_matmul(inv, rhs).reshape(int(active.sum()), -1) / d[:, None]
    intercept = sy / n - _per_item_matmul((sx / n)[None, :], w.reshape(p - 1, -1, width)).reshape(-1)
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
    options = frozenset({"block"})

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

    def predict_features(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """One matrix product: ``[1, x] @ W`` → (n, rows, cols, bands) float32."""
        x = np.asarray(x, dtype=np.float32)
        xa = np.empty((x.shape[0], x.shape[1] + 1), dtype=np.float32)
        xa[:, 0] = 1.0
        xa[:, 1:] = x
        return (xa @ self.weights).reshape(x.shape[0], *self.cube_shape)  # one pass over the weights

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
