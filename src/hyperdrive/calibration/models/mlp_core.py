"""Batched per-pixel MLPs in torch: forward pass and loss, for the torch training engine (``[gpu]`` extra).

Every pixel ``p`` of a tile owns an independent network ``n_in → h₁ → … → n_out`` with a ReLU after
every layer (the paper's "ReLU after each fully-connected layer", Section IV-B). The weights of all
pixels are stacked along a leading pixel axis in the ``torch.nn.Linear`` layout,
``weights[k] : (n_pixels, out_k, in_k)`` and ``biases[k] : (n_pixels, out_k)``, and activations are
carried as ``(n_pixels, features, n_samples)`` so that

* the first layer is one matrix product ``(n_pixels·h₁, n_in) @ (n_in, n_samples)``, because the
  input spectrum is shared by all pixels of a sample, and
* every later layer is one ``torch.baddbmm`` over the pixel batch.

The loss of pixel ``p`` is the paper's eq. (14), ``L = L_MSE + α·L_SAM`` (eqs. 12–13): the MSE over
samples and bands, plus α times the spectral angle between the predicted and the target spectrum of
each sample, averaged over samples (eq. 13 as printed sums over samples inside the arccos, which is
not a spectral angle; we use the standard per-spectrum SAM). Pixels are independent, so the tile loss
is the *sum* of the pixel losses: the gradient a pixel's weights receive is exactly the gradient of
its own loss.

Training (hand-written backward, fused Adam, per-pixel early stopping) is in
:mod:`~hyperdrive.calibration.models.mlp_train`; initialisation, the random stream and inference are
plain NumPy (:mod:`~hyperdrive.calibration.models.mlp_numpy`), so the CPU path needs no torch.
"""

from __future__ import annotations

from hyperdrive._extras import require_extra

require_extra("gpu")  # torch: a missing one is a MissingExtraError naming the extra

import torch  # noqa: E402

from hyperdrive.calibration.models.mlp_numpy import COS_CLAMP, NORM_EPS  # noqa: E402

__all__ = ["COS_CLAMP", "NORM_EPS", "forward", "pixel_loss", "spectral_angle"]


def forward(weights: list[torch.Tensor], biases: list[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """Evaluate all pixel networks on the shared inputs ``x``.

    Parameters
    ----------
    weights, biases : lists of (n_pixels, out_k, in_k) and (n_pixels, out_k) tensors
        Stacked per-pixel parameters (``torch.nn.Linear`` layout).
    x : (n_samples, n_in) tensor
        Inputs shared by every pixel (standardised spectrometer features).

    Returns
    -------
    (n_pixels, n_out, n_samples) tensor
        ReLU outputs of every pixel's network for every sample.
    """
    w0 = weights[0]
    n_pixels, h1, n_in = w0.shape
    h = torch.mm(w0.reshape(n_pixels * h1, n_in), x.T).view(n_pixels, h1, x.shape[0])
    h = torch.relu(h + biases[0][:, :, None])
    for w, b in zip(weights[1:], biases[1:], strict=True):
        h = torch.relu(torch.baddbmm(b[:, :, None], w, h))
    return h


def pixel_loss(pred: torch.Tensor, target: torch.Tensor, *, alpha: float) -> torch.Tensor:
    """Per-pixel loss ``MSE + α·SAM`` (paper eqs. 12–14).

    Parameters
    ----------
    pred, target : (n_pixels, n_bands, n_samples) tensors
        Predicted and target spectra [normalised counts].
    alpha : float
        Weight of the SAM term (0.1 in the paper).

    Returns
    -------
    (n_pixels,) tensor
        MSE over bands and samples plus α times the mean over samples of the spectral angle [rad]
        between the predicted and target spectrum (cosine clamped to ±``COS_CLAMP``; an all-zero
        spectrum has angle π/2 and no gradient).
    """
    mse = (pred - target).square().mean(dim=(1, 2))
    if alpha == 0.0:
        return mse
    return mse + alpha * spectral_angle(pred, target).mean(dim=1)


def spectral_angle(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Spectral angle [rad] between spectra along axis 1: ``(P, B, n) × (P, B, n) → (P, n)``."""
    dot = (pred * target).sum(dim=1)
    # clamp before the sqrt: its derivative is infinite at 0, the clamp's is 0 below the bound
    norms = torch.sqrt((pred.square().sum(dim=1) * target.square().sum(dim=1)).clamp_min(NORM_EPS**2))
    return torch.arccos((dot / norms).clamp(-COS_CLAMP, COS_CLAMP))
