"""Physically based white-reference model (ours, beyond the paper): per-pixel gain × band irradiance.

A camera pixel sees the white target through its band response; the spectrometer sees the tile. With
response-weighted features (:func:`~hyperdrive.calibration.wavelengths.response_weights`) the feature
``f_b(S)`` of band b is proportional to the irradiance that band integrates, so the white signal above
dark is

    W(r, c, b) − D(r, c, b) = g(r, c, b) · f_b(S) · (1 + Σ_k β_k(r, c, b) · z_k(S))

with a per-pixel, per-band gain g (vignetting, filter transmission, the two targets' geometry) fitted
through the origin by least squares — one number per pixel and band, so it extrapolates to dim and
bright light alike — and a small learned residual: ``z`` are the ``n_shape`` leading principal
components of the standardized log features (the spectral shape, which carries the direct/diffuse
split of the light), with ridge-regressed coefficients β whose strength is chosen on validation data
(``alphas``; the largest α, i.e. β ≈ 0, wins when shape adds nothing). ``n_shape=0`` is the pure
gain model.

Everything is accumulated in one streamed pass per stage (memory ∝ one block of cubes).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Self

import numpy as np
from numpy.typing import NDArray

from hyperdrive.calibration.models.base import Preprocessing, WhiteModel
from hyperdrive.errors import InputError

if TYPE_CHECKING:
    from hyperdrive.calibration.training import TrainingData

__all__ = ["PhysicalWhiteModel"]

DEFAULTS: dict[str, Any] = {
    "n_shape": 3,
    "alphas": [1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1e4],
    "block": 32,
}
#: floor of features inside the log of the shape descriptors [normalized counts]
_LOG_FLOOR = 1e-6


class PhysicalWhiteModel(WhiteModel):
    """Gain × response-weighted irradiance with a ridge residual on spectral shape (module docstring).

    Parameters
    ----------
    preprocessing : Preprocessing
        Feature constants (response-weighted features by default).
    gain : (rows, cols, bands) array_like of float32
        g [normalized counts per feature unit].
    shape_mean, shape_scale : (n_bands,) array_like
        Standardization of the log features.
    shape_basis : (n_bands, K) array_like
        Principal directions of the standardized log features.
    beta : (K, rows, cols, bands) array_like of float32
        Residual coefficients.
    """

    kind = "physical"
    options = frozenset(DEFAULTS)
    default_features = "response"

    def __init__(
        self,
        preprocessing: Preprocessing,
        gain: NDArray[np.floating],
        shape_mean: NDArray[np.floating],
        shape_scale: NDArray[np.floating],
        shape_basis: NDArray[np.floating],
        beta: NDArray[np.floating],
        *,
        config: dict[str, Any] | None = None,
        metrics: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(preprocessing, config=config, metrics=metrics)
        shape = preprocessing.cube_shape
        nb = preprocessing.n_bands
        g = np.asarray(gain, dtype=np.float32)
        basis = np.asarray(shape_basis, dtype=np.float64).reshape(nb, -1)
        k = basis.shape[1]
        b = np.asarray(beta, dtype=np.float32).reshape(k, *shape)
        mu = np.asarray(shape_mean, dtype=np.float64).reshape(nb)
        sd = np.asarray(shape_scale, dtype=np.float64).reshape(nb)
        if g.shape != shape:
            raise InputError(f"physical gain must be {shape}, got {g.shape}")
        arrays = (g, basis, b, mu, sd)
        if not all(np.all(np.isfinite(a)) for a in arrays) or np.any(sd <= 0):
            raise InputError("physical model parameters contain NaN/inf or a non-positive shape scale")
        self.gain, self.shape_basis, self.beta = g, basis, b
        self.shape_mean, self.shape_scale = mu, sd

    def shape_scores(self, x: NDArray[np.floating]) -> NDArray[np.float64]:
        """``z`` (n, K): principal-component scores of the standardized log features."""
        lx = np.log(np.maximum(np.asarray(x, dtype=np.float64), _LOG_FLOOR))
        return np.asarray(((lx - self.shape_mean) / self.shape_scale) @ self.shape_basis)

    def predict_features(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """(n, n_bands) features → (n, rows, cols, bands) float32 white references incl. dark."""
        x = np.asarray(x, dtype=np.float32)
        z = self.shape_scores(x).astype(np.float32)
        out = np.empty((x.shape[0], *self.cube_shape), dtype=np.float32)
        dark = self.preprocessing.camera_dark_norm
        for i in range(x.shape[0]):
            factor = np.tensordot(z[i], self.beta, axes=1) if self.beta.shape[0] else np.float32(0.0)
            out[i] = dark + self.gain * x[i] * (np.float32(1.0) + factor)
        return out

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """``gain``, ``shape_mean``, ``shape_scale``, ``shape_basis``, ``beta``."""
        return {
            "gain": self.gain,
            "shape_mean": self.shape_mean,
            "shape_scale": self.shape_scale,
            "shape_basis": self.shape_basis,
            "beta": self.beta,
        }

    @classmethod
    def from_arrays(cls, preprocessing: Preprocessing, arrays: dict[str, NDArray[Any]], config: dict[str, Any]) -> Self:
        """Rebuild from :meth:`to_arrays`."""
        return cls(
            preprocessing,
            arrays["gain"],
            arrays["shape_mean"],
            arrays["shape_scale"],
            arrays["shape_basis"],
            arrays["beta"],
            config=config,
        )

    @classmethod
    def fit(cls, data: TrainingData, *, config: dict[str, Any], show_progress: bool = True) -> Self:
        """Gain through the origin, then the ridge residual on shape scores chosen on validation data.

        Config keys (defaults in :data:`DEFAULTS`): ``n_shape`` (K, ≥ 0), ``alphas`` (ridge strengths,
        relative to the sample count, on standardized scores), ``block``.
        """
        opts = {**DEFAULTS, **{k: v for k, v in config.items() if k in DEFAULTS}}
        start = time.perf_counter()
        block = int(opts["block"])
        pre = data.preprocessing
        dark = pre.camera_dark_norm.astype(np.float64)
        x_train = data.features("train", augmented=False).astype(np.float64)
        n = x_train.shape[0]
        if n < 1:
            raise InputError("the physical model needs at least one training sample")
        if np.any(x_train.sum(axis=0) <= 0):
            raise InputError(
                "a band's spectrometer feature is 0 in every training sample; check the spectrometer range"
            )
        # stage 1: g = Σ f·(y − d) / Σ f² per pixel and band
        fy = np.zeros(pre.cube_shape, dtype=np.float64)
        for x, y in data.sample_blocks("train", block, augmented=False):
            fy += np.einsum("nb,nrcb->rcb", x.astype(np.float64), y.astype(np.float64) - dark)
        ff = np.sum(x_train**2, axis=0)
        gain = fy / ff

        # stage 2: shape descriptors and the multiplicative residual e = (y − d)/(g f) − 1 ≈ z β
        k = int(opts["n_shape"])
        nb = pre.n_bands
        lx = np.log(np.maximum(x_train, _LOG_FLOOR))
        mu, sd = lx.mean(axis=0), lx.std(axis=0)
        sd = np.where(sd > 1e-12, sd, 1.0)
        k = max(0, min(k, nb, n - 1))
        if k:
            _, _, vt = np.linalg.svd((lx - mu) / sd, full_matrices=False)
            basis = vt[:k].T
        else:
            basis = np.zeros((nb, 0))
        model = cls(pre, gain.astype(np.float32), mu, sd, basis, np.zeros((k, *pre.cube_shape)), config=dict(config))
        metrics: dict[str, Any] = {"n_train_rows": n, "n_shape": k}
        if k:
            beta, alpha, val_rel = _fit_residual(model, data, block, [float(a) for a in opts["alphas"]])
            model.beta = beta
            metrics.update({"ridge_alpha": alpha, "val_rel_mse_by_alpha": val_rel})
        metrics["fit_seconds"] = time.perf_counter() - start
        model.metrics = metrics
        return model


def _fit_residual(
    model: PhysicalWhiteModel, data: TrainingData, block: int, alphas: list[float]
) -> tuple[NDArray[np.float32], float | None, list[float]]:
    """Ridge β per pixel-band of ``e = (y − d)/(g f) − 1`` on the scores z; α chosen on validation."""
    pre = model.preprocessing
    dark = pre.camera_dark_norm.astype(np.float64)
    g = model.gain.astype(np.float64)
    k = model.shape_basis.shape[1]
    zz = np.zeros((k, k))
    ze = np.zeros((k, *pre.cube_shape))
    for x, y in data.sample_blocks("train", block, augmented=False):
        z = model.shape_scores(x)
        pred = g * x.astype(np.float64)[:, None, None, :]
        e = np.where(pred > 1e-9, (y - dark) / np.maximum(pred, 1e-9) - 1.0, 0.0)
        zz += z.T @ z
        ze += np.tensordot(z, e, axes=(0, 0))
    n = data.n_samples("train", augmented=False)
    val = "val" if data.n_samples("val") > 0 else "train"
    scores = []
    betas = []
    evals, evecs = np.linalg.eigh(zz)
    for a in alphas:
        inv = evecs @ np.diag(1.0 / (evals + a * n)) @ evecs.T
        beta = np.tensordot(inv, ze, axes=(1, 0))
        err, base = 0.0, 0.0
        for x, y in data.sample_blocks(val, block, augmented=False):
            z = model.shape_scores(x)
            pred0 = g * x.astype(np.float64)[:, None, None, :]
            pred = pred0 * (1.0 + np.tensordot(z, beta, axes=(1, 0)))
            target = y.astype(np.float64) - dark
            err += float(np.sum((pred - target) ** 2))
            base += float(np.sum((pred0 - target) ** 2))
        scores.append(err / max(base, 1e-30))
        betas.append(beta)
    best = int(np.argmin(scores))
    if scores[best] >= 1.0:  # shape does not help on validation data: the pure gain model
        return np.zeros((k, *pre.cube_shape), dtype=np.float32), None, scores
    return betas[best].astype(np.float32), alphas[best], scores
