"""Batched per-pixel MLPs in torch: initialisation, forward pass, loss and inference.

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
:mod:`~hyperdrive.calibration.models.mlp_train`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
from numpy.typing import NDArray

__all__ = [
    "forward",
    "forward_numpy",
    "init_params",
    "pixel_last",
    "pixel_loss",
    "predict_chunked",
    "predict_one",
    "spectral_angle",
]

#: cosines are clamped to ±COS_CLAMP before arccos: the derivative of arccos is infinite at ±1
COS_CLAMP = 1.0 - 1e-6
#: lower bound on the product of spectrum norms in the SAM (guards all-zero spectra)
NORM_EPS = 1e-12
#: initial output weights are scaled by this (see :func:`init_params`)
OUTPUT_WEIGHT_SCALE = 0.1


def init_params(
    n_pixels: int,
    sizes: tuple[int, ...],
    *,
    generator: torch.Generator,
    output_bias: torch.Tensor | None = None,
    output_weight_scale: float = 1.0,
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Glorot-uniform initial weights for ``n_pixels`` independent networks.

    Parameters
    ----------
    n_pixels : int
        Number of independent networks.
    sizes : tuple of int
        Layer widths ``(n_in, h₁, …, n_out)``.
    generator : torch.Generator
        CPU generator; the same seed gives the same weights.
    output_bias : (n_pixels, n_out) tensor, optional
        Initial output bias. With a ReLU on the output, a random bias leaves about half of the output
        bands of a pixel negative for every input (white spectra vary little), i.e. dead from the first
        epoch; starting from the mean training target keeps every output in the active region.
    output_weight_scale : float
        Factor on the initial output weights. With the bias at the mean target, full-size random output
        weights only add noise, and the optimiser's quickest way to remove it is to kill the last hidden
        layer (≈10% of pixels end up constant); scaling them by 0.1 avoids that (see ``OUTPUT_WEIGHT_SCALE``).

    Returns
    -------
    weights : list of (n_pixels, out_k, in_k) float32 tensors
    biases : list of (n_pixels, out_k) float32 tensors
        Uniform in ``±sqrt(6 / (in_k + out_k))``, scikit-learn's initialisation for ReLU networks.
    """
    weights: list[torch.Tensor] = []
    biases: list[torch.Tensor] = []
    for fan_in, fan_out in itertools.pairwise(sizes):
        bound = math.sqrt(6.0 / (fan_in + fan_out))
        w = torch.rand((n_pixels, fan_out, fan_in), generator=generator, dtype=torch.float32)
        b = torch.rand((n_pixels, fan_out), generator=generator, dtype=torch.float32)
        weights.append(w.mul_(2 * bound).sub_(bound))
        biases.append(b.mul_(2 * bound).sub_(bound))
    weights[-1].mul_(output_weight_scale)
    if output_bias is not None:
        biases[-1] = output_bias.to(torch.float32).clone()
    return weights, biases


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


def forward_numpy(weights: list[NDArray[np.float32]], biases: list[NDArray[np.float32]], x: NDArray) -> NDArray:
    """Plain NumPy reference of :func:`forward` (one einsum per layer), for tests and checks.

    Shapes as in :func:`forward`; returns ``(n_pixels, n_out, n_samples)``.
    """
    h = np.maximum(np.einsum("poi,ni->pon", weights[0], x) + biases[0][:, :, None], 0.0)
    for w, b in zip(weights[1:], biases[1:], strict=True):
        h = np.maximum(np.einsum("poi,pin->pon", w, h) + b[:, :, None], 0.0)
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


def _over_chunks(run: Callable[[int], None], n_pixels: int, chunk_pixels: int, workers: int) -> None:
    """Call ``run(start)`` for every chunk start, on ``workers`` threads when there is more than one chunk."""
    starts = range(0, n_pixels, chunk_pixels)
    if workers > 1 and len(starts) > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(run, starts))
    else:
        for start in starts:
            run(start)


@torch.no_grad()
def predict_chunked(
    weights: list[torch.Tensor],
    biases: list[torch.Tensor],
    x: torch.Tensor,
    *,
    chunk_pixels: int = 8192,
    workers: int = 1,
) -> torch.Tensor:
    """Inference over many pixels, ``chunk_pixels`` at a time so activations stay in cache.

    Parameters
    ----------
    weights, biases : as in :func:`forward`
    x : (n_samples, n_in) tensor
    chunk_pixels : int
        Pixels evaluated together.
    workers : int
        Threads evaluating chunks concurrently (run them with ``torch.set_num_threads(1)``: unlike
        intra-op threads they never wait for each other, which matters on a loaded machine).

    Returns
    -------
    (n_samples, n_pixels, n_out) float32 tensor
    """
    n_pixels, h1, n_in = weights[0].shape
    n_out = weights[-1].shape[1]
    out = torch.empty((x.shape[0], n_pixels, n_out), dtype=torch.float32, device=x.device)
    xt = x.T.contiguous()

    def run(start: int) -> None:
        stop = min(n_pixels, start + chunk_pixels)
        n = stop - start
        h = torch.mm(weights[0][start:stop].reshape(n * h1, n_in), xt).view(n, h1, x.shape[0])
        h = torch.relu_(h.add_(biases[0][start:stop, :, None]))
        for w, b in zip(weights[1:], biases[1:], strict=True):
            h = torch.relu_(torch.baddbmm(b[start:stop, :, None], w[start:stop], h))
        out[:, start:stop, :] = h.permute(2, 0, 1)

    _over_chunks(run, n_pixels, chunk_pixels, workers)
    return out


def pixel_last(
    weights: list[torch.Tensor], biases: list[torch.Tensor]
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Copies of layers 2… in the pixel-last layout ``(in_k, out_k, n_pixels)`` / ``(out_k, n_pixels)``.

    For a single sample every later layer is a per-pixel matrix–vector product; in this layout it
    is ``in_k`` fused multiply-adds over contiguous ``(out_k, pixels)`` rows, which runs at memory
    speed, where ``bmm`` over tiny matrices is 2–3× slower than reading the weights.
    """
    return (
        [w.permute(2, 1, 0).contiguous() for w in weights[1:]],
        [b.T.contiguous() for b in biases[1:]],
    )


@torch.no_grad()
def predict_one(
    weights: list[torch.Tensor],
    biases: list[torch.Tensor],
    later: tuple[list[torch.Tensor], list[torch.Tensor]],
    x: torch.Tensor,
    *,
    chunk_pixels: int = 8192,
    workers: int = 1,
) -> torch.Tensor:
    """Inference for one sample ``x (n_in,)``; same result as :func:`predict_chunked` (to rounding).

    Parameters
    ----------
    weights, biases : as in :func:`forward` (only the first layer is read)
    later : the output of :func:`pixel_last` for the same parameters
    x : (n_in,) tensor
    chunk_pixels, workers : as in :func:`predict_chunked`

    Returns
    -------
    (1, n_pixels, n_out) float32 tensor
    """
    w0, b0 = weights[0], biases[0]
    n_pixels, h1, n_in = w0.shape
    wt, bt = later
    n_out = bt[-1].shape[0] if bt else h1
    out = torch.empty((1, n_pixels, n_out), dtype=torch.float32, device=x.device)

    def run(start: int) -> None:
        stop = min(n_pixels, start + chunk_pixels)
        n = stop - start
        h = torch.addmv(b0[start:stop].reshape(-1), w0[start:stop].reshape(n * h1, n_in), x).view(n, h1)
        h = torch.relu_(h).T  # (h1, n)
        for w, b in zip(wt, bt, strict=True):
            acc = b[:, start:stop].clone()
            for i in range(w.shape[0]):
                acc.addcmul_(w[i, :, start:stop], h[i])
            h = torch.relu_(acc)
        out[0, start:stop, :] = h.T

    _over_chunks(run, n_pixels, chunk_pixels, workers)
    return out
