"""Low-rank white-reference model (ours, beyond the paper).

White cubes of one camera under changing daylight lie close to a low-dimensional affine subspace:
the per-pixel attenuation (vignetting, filter response) is fixed, and only a few spectral degrees of
freedom of the illumination change. So

    white(S)[r, c, λ] ≈ mean[r, c, λ] + Σ_k c_k(S) · basis_k[r, c, λ],   k = 1 … K,

with an orthonormal basis from a streamed randomized SVD of the centred training cubes
(Halko–Martinsson–Tropp: range finder with ``oversample`` extra columns and ``power_iterations``
power iterations; every pass streams sample blocks, memory ∝ (rank + oversample) × rows·cols·bands),
and coefficients c_k(S) from ridge regression on the standardized features. The ridge α is chosen
per component, and the rank K from 0 … ``max_rank`` minimises the validation MSE — computed exactly
from one pass over the validation cubes using the orthonormality of the basis:

    MSE(K) = mean_s [ ‖y_s − mean‖² − Σ_{k≤K} p_sk² + Σ_{k≤K} (p_sk − ĉ_sk)² ] / (rows·cols·bands),

with p_sk the projection of a validation cube on basis k. The smallest K within 1e-4 of the best
improvement over K = 0 is kept (smaller model, same error).

Augmentation is *not* used here: per-band zeroing creates cubes outside the subspace and would
inflate the rank; this model's regularisation is the rank and α chosen on validation data.

Prediction is ``[1, c(S)] @ stacked`` with ``stacked = [mean; basis]`` (K+1, rows·cols·bands) float32.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Self

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import progress
from hyperdrive.calibration.models.base import Preprocessing, WhiteModel
from hyperdrive.errors import InputError

if TYPE_CHECKING:
    from hyperdrive.calibration.training import TrainingData

__all__ = ["LowRankWhiteModel"]

DEFAULTS: dict[str, Any] = {
    "max_rank": 16,
    "oversample": 8,
    "power_iterations": 1,
    "alphas": [1e-8, 1e-6, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0],
    "block": 16,
    "rank_tolerance": 1e-4,
}


class LowRankWhiteModel(WhiteModel):
    """Mean + rank-K basis with ridge-regressed coefficients (see module docstring).

    Parameters
    ----------
    preprocessing : Preprocessing
        Feature constants.
    stacked : (K+1, rows·cols·bands) array_like
        Row 0 the mean cube, rows 1.. the basis (float32).
    coef_weights : (n_bands, K) array_like
        Coefficients ``c = x @ coef_weights + coef_bias`` in raw feature units.
    coef_bias : (K,) array_like
    """

    kind = "lowrank"
    options = frozenset(DEFAULTS) - {"seed"}

    def __init__(
        self,
        preprocessing: Preprocessing,
        stacked: NDArray[np.floating],
        coef_weights: NDArray[np.floating],
        coef_bias: NDArray[np.floating],
        *,
        config: dict[str, Any] | None = None,
        metrics: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(preprocessing, config=config, metrics=metrics)
        rows, cols, bands = preprocessing.cube_shape
        s = np.asarray(stacked, dtype=np.float32)
        k = s.shape[0] - 1 if s.ndim == 2 else -1
        if s.ndim != 2 or s.shape[1] != rows * cols * bands or k < 0:
            raise InputError(f"low-rank stacked basis must be (K+1, {rows * cols * bands}), got {s.shape}")
        cw = np.asarray(coef_weights, dtype=np.float32).reshape(preprocessing.n_bands, k)
        cb = np.asarray(coef_bias, dtype=np.float32).reshape(k)
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(cw)) and np.all(np.isfinite(cb))):
            raise InputError("low-rank parameters contain NaN or inf")
        self.stacked = np.ascontiguousarray(s)
        self.coef_weights = cw
        self.coef_bias = cb

    @property
    def rank(self) -> int:
        """Number of basis cubes K."""
        return int(self.stacked.shape[0] - 1)

    def coefficients(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """``[1, c_1(S), …, c_K(S)]`` for features ``x`` (n, n_bands) → (n, K+1)."""
        x = np.asarray(x, dtype=np.float32)
        c = np.empty((x.shape[0], self.rank + 1), dtype=np.float32)
        c[:, 0] = 1.0
        c[:, 1:] = x @ self.coef_weights + self.coef_bias
        return c

    def predict_features(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """(n, n_bands) features → (n, rows, cols, bands) float32 white references."""
        out = self.coefficients(x) @ self.stacked
        return out.reshape(out.shape[0], *self.cube_shape)

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """``stacked`` (K+1, P), ``coef_weights`` (n_bands, K), ``coef_bias`` (K,)."""
        return {"stacked": self.stacked, "coef_weights": self.coef_weights, "coef_bias": self.coef_bias}

    @classmethod
    def from_arrays(cls, preprocessing: Preprocessing, arrays: dict[str, NDArray[Any]], config: dict[str, Any]) -> Self:
        """Rebuild from :meth:`to_arrays`."""
        return cls(preprocessing, arrays["stacked"], arrays["coef_weights"], arrays["coef_bias"], config=config)

    @classmethod
    def fit(cls, data: TrainingData, *, config: dict[str, Any], show_progress: bool = True) -> Self:
        """Streamed randomized SVD of the training cubes, ridge coefficients, rank on validation data.

        Config keys (defaults in :data:`DEFAULTS`): ``max_rank``, ``oversample``, ``power_iterations``,
        ``alphas`` (ridge strengths relative to the sample count, on standardized features), ``block``,
        ``rank_tolerance``, ``seed``.
        """
        opts = {**DEFAULTS, **{k: v for k, v in config.items() if k in DEFAULTS}}
        start = time.perf_counter()
        block = int(opts["block"])
        n = data.n_samples("train", augmented=False)
        if n < 2:
            raise InputError(f"low-rank fit needs at least 2 training samples, got {n}")
        rows, cols, bands = data.cube_shape
        n_out = rows * cols * bands
        max_rank = int(min(opts["max_rank"], n - 1))
        width = int(min(max_rank + int(opts["oversample"]), n))
        rng = np.random.default_rng(int(config.get("seed", 0)))
        n_blocks = -(-data.campaign.n_samples // block)

        def passes(label: str) -> Any:
            it = data.sample_blocks("train", block, augmented=False)
            return progress(it, total=n_blocks, description=label, enabled=show_progress)

        # pass 1: mean and the sketch Y Ω (centred afterwards)
        omega = rng.standard_normal((n_out, width), dtype=np.float32)
        total = np.zeros(n_out, dtype=np.float64)
        sketch_rows = []
        for _, y in passes("low-rank: sketch"):
            flat = y.reshape(y.shape[0], n_out)
            total += flat.sum(axis=0, dtype=np.float64)
            sketch_rows.append((flat @ omega).astype(np.float64))
        mean = (total / n).astype(np.float32)
        sketch = np.concatenate(sketch_rows) - (mean @ omega).astype(np.float64)[None, :]

        def project_back(q: NDArray[np.float64], label: str) -> NDArray[np.float32]:
            """Ycᵀ Q  (n_out, width), streamed."""
            out = np.zeros((n_out, q.shape[1]), dtype=np.float32)
            pos = 0
            for _, y in passes(label):
                flat = y.reshape(y.shape[0], n_out) - mean
                out += flat.T @ q[pos : pos + flat.shape[0]].astype(np.float32)
                pos += flat.shape[0]
            return out

        q = np.linalg.qr(sketch)[0]
        bt = project_back(q, "low-rank: range")
        for it in range(int(opts["power_iterations"])):
            again = []
            for _, y in passes(f"low-rank: power {it + 1}"):
                flat = y.reshape(y.shape[0], n_out) - mean
                again.append((flat @ bt).astype(np.float64))
            q = np.linalg.qr(np.concatenate(again))[0]
            bt = project_back(q, f"low-rank: range {it + 1}")
        # thin SVD of Ycᵀ ≈ Bt Qᵀ through the small Gram matrix of Bt
        gram = bt.T.astype(np.float64) @ bt.astype(np.float64)
        evals, w = np.linalg.eigh(gram)
        order = np.argsort(evals)[::-1][:max_rank]
        sing = np.sqrt(np.maximum(evals[order], 0.0))
        keep = sing > 1e-6 * max(float(sing[0]) if sing.size else 0.0, 1e-30)
        w, sing = w[:, order][:, keep], sing[keep]
        basis = ((bt.astype(np.float64) @ w) / sing).T.astype(np.float32)  # (K_max, n_out), orthonormal rows
        train_coef = q @ w * sing  # (n, K_max): Yc ≈ train_coef @ basis

        # validation projections (fall back to the training data when there is no validation subset)
        val_subset = "val" if data.n_samples("val") > 0 else "train"
        proj_rows, resid_rows = [], []
        for _, y in data.sample_blocks(val_subset, block, augmented=False):
            flat = y.reshape(y.shape[0], n_out) - mean
            proj_rows.append((flat @ basis.T).astype(np.float64))
            resid_rows.append(np.einsum("ij,ij->i", flat, flat, dtype=np.float64))
        proj, norm2 = np.concatenate(proj_rows), np.concatenate(resid_rows)

        x_train = data.features("train", augmented=False).astype(np.float64)
        x_val = data.features(val_subset, augmented=False).astype(np.float64)
        mu, sd = x_train.mean(axis=0), x_train.std(axis=0)
        sd = np.where(sd > 0, sd, 1.0)
        xs, xv = (x_train - mu) / sd, (x_val - mu) / sd
        c_mean = train_coef.mean(axis=0)
        u, s, vt = np.linalg.svd(xs, full_matrices=False)
        uc = u.T @ (train_coef - c_mean)
        k_max = basis.shape[0]
        best_err = np.full(k_max, np.inf)
        best_w = np.zeros((xs.shape[1], k_max))
        best_alpha = np.zeros(k_max)
        for alpha in opts["alphas"]:
            wa = vt.T @ ((s / (s**2 + float(alpha) * n))[:, None] * uc)
            err = np.sum((proj - (c_mean + xv @ wa)) ** 2, axis=0)
            better = err < best_err
            best_err[better], best_w[:, better], best_alpha[better] = err[better], wa[:, better], float(alpha)
        pred_val = c_mean + xv @ best_w
        gain = np.cumsum(np.mean(proj**2 - (proj - pred_val) ** 2, axis=0))  # MSE reduction ×n_out, per K
        mse_by_rank = (np.mean(norm2) - np.concatenate([[0.0], gain])) / n_out
        improvement = mse_by_rank[0] - mse_by_rank.min()
        rank = int(np.flatnonzero(mse_by_rank <= mse_by_rank.min() + float(opts["rank_tolerance"]) * improvement)[0])

        coef_w = (best_w[:, :rank] / sd[:, None]).astype(np.float32)
        coef_b = (c_mean[:rank] - mu / sd @ best_w[:, :rank]).astype(np.float32)
        stacked = np.concatenate([mean[None], basis[:rank]], axis=0)
        metrics = {
            "rank": rank,
            "val_mse_by_rank": [float(v) for v in mse_by_rank],
            "ridge_alpha": [float(a) for a in best_alpha[:rank]],
            "singular_values": [float(v) for v in sing],
            "n_train_rows": n,
            "rank_selected_on": val_subset,
            "fit_seconds": time.perf_counter() - start,
        }
        return cls(data.preprocessing, stacked, coef_w, coef_b, config=dict(config), metrics=metrics)
