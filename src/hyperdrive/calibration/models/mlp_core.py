"""Batched per-pixel MLPs in torch: initialisation, forward pass, loss, Adam and early stopping.

Every pixel ``p`` of a tile owns an independent network ``n_in → h₁ → … → n_out`` with a ReLU after
every layer (the paper's "ReLU after each fully-connected layer", Section IV-B). The weights of all
pixels are stacked along a leading pixel axis in the ``torch.nn.Linear`` layout,
``weights[k] : (n_pixels, out_k, in_k)`` and ``biases[k] : (n_pixels, out_k)``, and activations are
carried as ``(n_pixels, features, n_samples)`` so that

* the first layer is one matrix product ``(n_pixels·h₁, n_in) @ (n_in, n_samples)``, because the
  input spectrum is shared by all pixels of a sample, and
* every later layer is one ``torch.baddbmm`` over the pixel batch.

The loss of pixel ``p`` is the paper's eq. (19), ``L = L_MSE + α·L_SAM`` (eqs. 17, 18): the MSE over
samples and bands, plus α times the spectral angle between the predicted and the target spectrum of
each sample, averaged over samples (eq. 18 as printed sums over samples inside the arccos, which is
not a spectral angle; we use the standard per-spectrum SAM). Pixels are independent, so the tile loss
is the *sum* of the pixel losses: the gradient a pixel's weights receive is exactly the gradient of
its own loss.

Adam is written out here (not ``torch.optim``) so that pixels whose early stopping has triggered can
be dropped from every tensor — parameters, moments and data — and the remaining work shrinks as
pixels converge. Early stopping is per pixel, as in the paper's independent scikit-learn models.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

__all__ = [
    "TileFit",
    "forward",
    "forward_numpy",
    "init_params",
    "pixel_loss",
    "predict_chunked",
    "train_tile",
]

#: cosines are clamped to ±COS_CLAMP before arccos: the derivative of arccos is infinite at ±1
COS_CLAMP = 1.0 - 1e-6
#: lower bound on the product of spectrum norms in the SAM (guards all-zero spectra)
NORM_EPS = 1e-12
#: Adam constants (Kingma & Ba; scikit-learn's defaults)
ADAM_BETA1 = 0.9
ADAM_BETA2 = 0.999
ADAM_EPS = 1e-8
#: initial output weights are scaled by this (see :func:`init_params`)
OUTPUT_WEIGHT_SCALE = 0.1
#: compact the active-pixel tensors once this fraction of them has stopped
COMPACT_FRACTION = 0.1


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
    """Per-pixel loss ``MSE + α·SAM`` (paper eqs. 17–19).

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


@torch.no_grad()
def predict_chunked(
    weights: list[torch.Tensor],
    biases: list[torch.Tensor],
    x: torch.Tensor,
    *,
    chunk_pixels: int = 8192,
) -> torch.Tensor:
    """Inference over many pixels, ``chunk_pixels`` at a time so activations stay in cache.

    Parameters
    ----------
    weights, biases : as in :func:`forward`
    x : (n_samples, n_in) tensor
    chunk_pixels : int
        Pixels evaluated together.

    Returns
    -------
    (n_samples, n_pixels, n_out) float32 tensor
    """
    n_pixels, h1, n_in = weights[0].shape
    n_out = weights[-1].shape[1]
    out = torch.empty((x.shape[0], n_pixels, n_out), dtype=torch.float32, device=x.device)
    xt = x.T.contiguous()
    for start in range(0, n_pixels, chunk_pixels):
        stop = min(n_pixels, start + chunk_pixels)
        n = stop - start
        h = torch.mm(weights[0][start:stop].reshape(n * h1, n_in), xt).view(n, h1, x.shape[0])
        h = torch.relu_(h.add_(biases[0][start:stop, :, None]))
        for w, b in zip(weights[1:], biases[1:], strict=True):
            h = torch.relu_(torch.baddbmm(b[start:stop, :, None], w[start:stop], h))
        out[:, start:stop, :] = h.permute(2, 0, 1)
    return out


@dataclass(frozen=True)
class TileFit:
    """Result of :func:`train_tile` for one tile of pixels.

    Attributes
    ----------
    weights, biases : lists of (n_pixels, out_k, in_k) / (n_pixels, out_k) float32 arrays
        The best weights of every pixel (lowest monitored loss seen).
    epochs : (n_pixels,) int array
        Epochs each pixel trained before it stopped (≤ ``max_epochs``).
    best_loss : (n_pixels,) float array
        Lowest monitored loss (validation loss, or training loss without validation data).
    stopped_early : (n_pixels,) bool array
        Whether early stopping (rather than ``max_epochs``) ended the pixel's training.
    """

    weights: list[NDArray[np.float32]]
    biases: list[NDArray[np.float32]]
    epochs: NDArray[np.int64]
    best_loss: NDArray[np.float64]
    stopped_early: NDArray[np.bool_]


def train_tile(
    x_train: torch.Tensor,
    y_train: torch.Tensor,
    x_val: torch.Tensor | None,
    y_val: torch.Tensor | None,
    *,
    hidden: tuple[int, ...],
    alpha: float,
    lr: float,
    max_epochs: int,
    patience: int,
    min_delta: float,
    batch_size: int,
    generator: torch.Generator,
    early_stopping: bool = True,
) -> TileFit:
    """Train one independent network per pixel of a tile, all at once.

    Parameters
    ----------
    x_train : (n_train, n_in) float32 tensor
        Standardised inputs shared by every pixel.
    y_train : (n_pixels, n_out, n_train) float32 tensor
        Targets of every pixel [normalised counts].
    x_val, y_val : (n_val, n_in) and (n_pixels, n_out, n_val) tensors, or None
        Validation data; without it early stopping monitors the epoch's training loss (scikit-learn's
        behaviour with ``early_stopping=False``).
    hidden : tuple of int
        Hidden layer widths (paper: 24, 10, 10).
    alpha, lr, max_epochs, patience, min_delta, batch_size
        Loss weight α, Adam step size, epoch limit, epochs without an improvement of at least
        ``min_delta`` before a pixel stops, and samples per mini-batch.
    generator : torch.Generator
        CPU generator for the initial weights and the per-epoch shuffles.
    early_stopping : bool
        False trains every pixel for exactly ``max_epochs`` epochs (benchmarks).

    Returns
    -------
    TileFit
        Best weights per pixel: a pixel's weights are snapshotted whenever its monitored loss reaches
        a new minimum, and its patience counter resets only on an improvement of at least
        ``min_delta`` (Keras' ``EarlyStopping(restore_best_weights=True)`` semantics).
    """
    device = y_train.device
    n_pixels, n_out, n_train = y_train.shape
    sizes = (int(x_train.shape[1]), *hidden, n_out)
    weights, biases = init_params(
        n_pixels,
        sizes,
        generator=generator,
        output_bias=y_train.mean(dim=2).cpu(),
        output_weight_scale=OUTPUT_WEIGHT_SCALE,
    )
    params = [p.to(device) for p in (*weights, *biases)]
    n_layers = len(weights)
    moment1 = [torch.zeros_like(p) for p in params]
    moment2 = [torch.zeros_like(p) for p in params]
    best = [p.clone() for p in params]  # full-size, indexed by original pixel
    monitor_train = x_val is None or y_val is None or y_val.shape[2] == 0

    active = torch.arange(n_pixels, device=device)  # original index of each row of the working tensors
    alive = torch.ones(n_pixels, dtype=torch.bool, device=device)
    best_loss = torch.full((n_pixels,), math.inf, dtype=torch.float64, device=device)
    ref_loss = torch.full((n_pixels,), math.inf, dtype=torch.float64, device=device)
    wait = torch.zeros(n_pixels, dtype=torch.int64, device=device)
    epochs = torch.zeros(n_pixels, dtype=torch.int64, device=device)
    stopped = torch.zeros(n_pixels, dtype=torch.bool, device=device)
    y_work, yv_work = y_train, y_val
    step = 0
    batch = max(1, min(batch_size, n_train))

    for _epoch in range(max_epochs):
        order = torch.randperm(n_train, generator=generator).to(device)
        epoch_loss = torch.zeros(active.shape[0], dtype=torch.float64, device=device)
        for start in range(0, n_train, batch):
            idx = order[start : start + batch]
            for p in params:
                p.requires_grad_(True)
            pred = forward(params[:n_layers], params[n_layers:], x_train[idx])
            loss = pixel_loss(pred, y_work[:, :, idx], alpha=alpha)
            grads = torch.autograd.grad(loss.sum(), params)
            epoch_loss += loss.detach().double() * idx.shape[0]
            step += 1
            params = _adam_step(params, grads, moment1, moment2, step=step, lr=lr)
        epochs[active[alive]] += 1
        if not early_stopping:
            continue
        if monitor_train:
            current = epoch_loss / n_train
        else:
            assert x_val is not None
            assert yv_work is not None
            with torch.no_grad():
                current = pixel_loss(forward(params[:n_layers], params[n_layers:], x_val), yv_work, alpha=alpha)
            current = current.double()
        orig = active[alive]
        cur = current[alive]
        better = cur < best_loss[orig]
        if bool(better.any()):
            rows = torch.nonzero(alive).squeeze(1)[better]
            for snap, p in zip(best, params, strict=True):
                snap[active[rows]] = p.detach()[rows]
            best_loss[orig[better]] = cur[better]
        improved = cur < ref_loss[orig] - min_delta
        ref_loss[orig[improved]] = cur[improved]
        wait[orig] = torch.where(improved, 0, wait[orig] + 1)
        done = wait[orig] >= patience
        if bool(done.any()):
            stopped[orig[done]] = True
            alive[torch.nonzero(alive).squeeze(1)[done]] = False
        n_alive = int(alive.sum())
        if n_alive == 0:
            break
        if n_alive <= (1.0 - COMPACT_FRACTION) * active.shape[0]:
            keep = torch.nonzero(alive).squeeze(1)
            params = [p.detach()[keep].contiguous() for p in params]
            moment1 = [m[keep].contiguous() for m in moment1]
            moment2 = [m[keep].contiguous() for m in moment2]
            y_work = y_work[keep].contiguous()
            if yv_work is not None:
                yv_work = yv_work[keep].contiguous()
            active = active[keep]
            alive = torch.ones(active.shape[0], dtype=torch.bool, device=device)

    if not early_stopping:
        best = [p.detach() for p in params]
        best_loss[:] = math.nan
    arrays = [b.detach().cpu().numpy().astype(np.float32, copy=False) for b in best]
    return TileFit(
        weights=arrays[:n_layers],
        biases=arrays[n_layers:],
        epochs=epochs.cpu().numpy(),
        best_loss=best_loss.cpu().numpy(),
        stopped_early=stopped.cpu().numpy(),
    )


@torch.no_grad()
def _adam_step(
    params: list[torch.Tensor],
    grads: tuple[torch.Tensor, ...],
    moment1: list[torch.Tensor],
    moment2: list[torch.Tensor],
    *,
    step: int,
    lr: float,
) -> list[torch.Tensor]:
    """One Adam update (in place on ``params`` and the moments); returns the detached parameters."""
    correction1 = 1.0 - ADAM_BETA1**step
    correction2 = 1.0 - ADAM_BETA2**step
    step_size = lr / correction1
    out = []
    for p, g, m, v in zip(params, grads, moment1, moment2, strict=True):
        p = p.detach()
        m.mul_(ADAM_BETA1).add_(g, alpha=1.0 - ADAM_BETA1)
        v.mul_(ADAM_BETA2).addcmul_(g, g, value=1.0 - ADAM_BETA2)
        denom = (v / correction2).sqrt_().add_(ADAM_EPS)
        p.addcdiv_(m, denom, value=-step_size)
        out.append(p)
    return out
