"""Batched per-pixel MLPs in torch: initialisation, forward pass, loss, Adam and early stopping.

Every pixel ``p`` of a tile owns an independent network ``n_in → h₁ → … → n_out`` with a ReLU after
every layer (the paper's "ReLU after each fully-connected layer", Section IV-B). The weights of all
pixels are stacked along a leading pixel axis in the ``torch.nn.Linear`` layout,
``weights[k] : (n_pixels, out_k, in_k)`` and ``biases[k] : (n_pixels, out_k)``, and activations are
carried as ``(n_pixels, features, n_samples)`` so that

* the first layer is one matrix product ``(n_pixels·h₁, n_in) @ (n_in, n_samples)``, because the
  input spectrum is shared by all pixels of a sample, and
* every later layer is one ``torch.baddbmm`` over the pixel batch.

The loss of pixel ``p`` is the paper's eq. (18), ``L = L_MSE + α·L_SAM`` (eqs. 16, 17): the MSE over
samples and bands, plus α times the spectral angle between the predicted and the target spectrum of
each sample, averaged over samples (eq. 17 as printed sums over samples inside the arccos, which is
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
from concurrent.futures import ThreadPoolExecutor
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
#: pixels stepped together on the CPU: a chunk's activations (≈ 75 kB per pixel at batch 200) stay in L2
CPU_CHUNK_PIXELS = 32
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
    """Per-pixel loss ``MSE + α·SAM`` (paper eqs. 16–18).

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

    starts = range(0, n_pixels, chunk_pixels)
    if workers > 1 and len(starts) > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(run, starts))
    else:
        for start in starts:
            run(start)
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
    chunk_pixels: int | None = None,
    workers: int = 1,
) -> TileFit:
    """Train one independent network per pixel of a tile.

    Parameters
    ----------
    x_train : (n_train, n_in) float32 tensor
        Standardised inputs shared by every pixel.
    y_train : (n_pixels, n_out, n_train) float32 tensor
        Targets of every pixel [normalised counts] (may be a strided view).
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
    chunk_pixels : int, optional
        Pixels stepped together. The tile's pixels are trained chunk after chunk, each through all its
        epochs, so that a chunk's activations stay in the CPU cache (default :data:`CPU_CHUNK_PIXELS`
        on the CPU, the whole tile on a GPU).
    workers : int
        Threads that train chunks concurrently (torch releases the GIL inside its kernels). Each
        chunk's ops are too small to split across threads, so on the CPU run with
        ``torch.set_num_threads(1)`` and ``workers`` = number of cores.

    Returns
    -------
    TileFit
        Best weights per pixel: a pixel's weights are snapshotted whenever its monitored loss reaches
        a new minimum, and its patience counter resets only on an improvement of at least
        ``min_delta`` (Keras' ``EarlyStopping(restore_best_weights=True)`` semantics).
    """
    device = y_train.device
    n_pixels, n_out, _ = y_train.shape
    sizes = (int(x_train.shape[1]), *hidden, n_out)
    weights, biases = init_params(
        n_pixels,
        sizes,
        generator=generator,
        output_bias=y_train.mean(dim=2).cpu(),
        output_weight_scale=OUTPUT_WEIGHT_SCALE,
    )
    params = [p.to(device) for p in (*weights, *biases)]
    if chunk_pixels is None:
        chunk_pixels = CPU_CHUNK_PIXELS if device.type == "cpu" else n_pixels
    has_val = x_val is not None and y_val is not None and y_val.shape[2] > 0
    bounds = [(start, min(n_pixels, start + chunk_pixels)) for start in range(0, n_pixels, chunk_pixels)]
    # one generator per chunk, seeded in order from ``generator``: results do not depend on which
    # worker thread trains which chunk, or when
    seeds = torch.randint(0, 2**62, (len(bounds),), generator=generator).tolist()

    def train(i: int) -> tuple[list[torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor]:
        sl = slice(*bounds[i])
        return _train_chunk(
            [p[sl].contiguous() for p in params],
            x_train,
            y_train[sl],
            x_val if has_val else None,
            y_val[sl].contiguous() if has_val and y_val is not None else None,
            n_layers=len(weights),
            alpha=alpha,
            lr=lr,
            max_epochs=max_epochs,
            patience=patience,
            min_delta=min_delta,
            batch_size=batch_size,
            generator=torch.Generator().manual_seed(int(seeds[i])),
            early_stopping=early_stopping,
        )

    if workers > 1 and len(bounds) > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            parts = list(pool.map(train, range(len(bounds))))
    else:
        parts = [train(i) for i in range(len(bounds))]
    best = [torch.cat([part[0][k] for part in parts]) for k in range(len(params))]
    epochs = torch.cat([part[1] for part in parts])
    best_loss = torch.cat([part[2] for part in parts])
    stopped = torch.cat([part[3] for part in parts])
    arrays = [b.cpu().numpy().astype(np.float32, copy=False) for b in best]
    return TileFit(
        weights=arrays[: len(weights)],
        biases=arrays[len(weights) :],
        epochs=epochs.cpu().numpy(),
        best_loss=best_loss.cpu().numpy(),
        stopped_early=stopped.cpu().numpy(),
    )


@torch.no_grad()
def _train_chunk(
    params: list[torch.Tensor],
    x_train: torch.Tensor,
    y_train: torch.Tensor,
    x_val: torch.Tensor | None,
    y_val: torch.Tensor | None,
    *,
    n_layers: int,
    alpha: float,
    lr: float,
    max_epochs: int,
    patience: int,
    min_delta: float,
    batch_size: int,
    generator: torch.Generator,
    early_stopping: bool,
) -> tuple[list[torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor]:
    """Adam + per-pixel early stopping for one chunk; returns (best params, epochs, best loss, stopped)."""
    device = y_train.device
    n_pixels, _, n_train = y_train.shape
    moment1 = [torch.zeros_like(p) for p in params]
    moment2 = [torch.zeros_like(p) for p in params]
    best = [p.clone() for p in params]  # full chunk size, indexed by original pixel
    monitor_train = x_val is None or y_val is None

    active = torch.arange(n_pixels, device=device)  # original index of each row of the working tensors
    alive = torch.ones(n_pixels, dtype=torch.bool, device=device)
    best_loss = torch.full((n_pixels,), math.inf, dtype=torch.float64, device=device)
    ref_loss = torch.full((n_pixels,), math.inf, dtype=torch.float64, device=device)
    wait = torch.zeros(n_pixels, dtype=torch.int64, device=device)
    epochs = torch.zeros(n_pixels, dtype=torch.int64, device=device)
    stopped = torch.zeros(n_pixels, dtype=torch.bool, device=device)
    y_rows, yv_work = y_train.transpose(1, 2).contiguous(), y_val  # (P, n, B): one spectrum per row
    t_sq = y_rows.square().sum(dim=2)  # (P, n): |target|² of every training spectrum, reused every epoch
    step = 0
    batch = max(1, min(batch_size, n_train))
    want_train_loss = early_stopping and monitor_train

    for _epoch in range(max_epochs):
        order = torch.randperm(n_train, generator=generator).to(device)
        epoch_loss = torch.zeros(active.shape[0], dtype=torch.float64, device=device)
        # shuffle once per epoch: gathering whole spectra (rows of y_rows) and transposing is far
        # cheaper than gathering single floats along the last axis batch by batch
        y_epoch = y_rows.index_select(1, order).transpose(1, 2).contiguous()
        x_epoch = x_train.index_select(0, order)
        sq_epoch = t_sq.index_select(1, order)
        for start in range(0, n_train, batch):
            stop = min(n_train, start + batch)
            xb = x_epoch[start:stop]
            acts = _forward_cached(params[:n_layers], params[n_layers:], xb)
            grad_out, loss = loss_gradient(
                acts[-1], y_epoch[:, :, start:stop], sq_epoch[:, start:stop], alpha=alpha, want_loss=want_train_loss
            )
            grads = _backward(params[:n_layers], acts, xb, grad_out)
            if loss is not None:
                epoch_loss += loss.double() * (stop - start)
            step += 1
            _adam_step(params, grads, moment1, moment2, step=step, lr=lr)
        epochs[active[alive]] += 1
        if not early_stopping:
            continue
        if monitor_train:
            current = epoch_loss / n_train
        else:
            assert x_val is not None
            assert yv_work is not None
            pred = forward(params[:n_layers], params[n_layers:], x_val)
            current = pixel_loss(pred, yv_work, alpha=alpha).double()
        orig = active[alive]
        cur = current[alive]
        better = cur < best_loss[orig]
        if bool(better.any()):
            rows = torch.nonzero(alive).squeeze(1)[better]
            for snap, p in zip(best, params, strict=True):
                snap[active[rows]] = p[rows]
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
            params = [p[keep].contiguous() for p in params]
            moment1 = [m[keep].contiguous() for m in moment1]
            moment2 = [m[keep].contiguous() for m in moment2]
            y_rows = y_rows[keep].contiguous()
            t_sq = t_sq[keep].contiguous()
            if yv_work is not None:
                yv_work = yv_work[keep].contiguous()
            active = active[keep]
            alive = torch.ones(active.shape[0], dtype=torch.bool, device=device)

    if not early_stopping:
        best = params
        best_loss[:] = math.nan
    return best, epochs, best_loss, stopped


def _forward_cached(weights: list[torch.Tensor], biases: list[torch.Tensor], x: torch.Tensor) -> list[torch.Tensor]:
    """:func:`forward` keeping every layer's ReLU output ``(P, out_k, n)`` for the backward pass."""
    w0 = weights[0]
    n_pixels, h1, n_in = w0.shape
    h = torch.addmm(biases[0].reshape(n_pixels * h1, 1), w0.view(n_pixels * h1, n_in), x.T)
    acts = [h.view(n_pixels, h1, x.shape[0]).relu_()]
    for w, b in zip(weights[1:], biases[1:], strict=True):
        acts.append(torch.baddbmm(b[:, :, None], w, acts[-1]).relu_())
    return acts


def loss_gradient(
    pred: torch.Tensor,
    target: torch.Tensor,
    target_sq: torch.Tensor,
    *,
    alpha: float,
    want_loss: bool = False,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Gradient of ``Σ_pixels pixel_loss`` with respect to the output layer's *pre-activation*.

    Written out rather than left to autograd: it takes a handful of passes over ``(P, B, n)`` where
    autograd takes about twenty, and training is memory-bound.

    Parameters
    ----------
    pred, target : (P, B, n) tensors
        ReLU outputs and targets.
    target_sq : (P, n) tensor
        ``|target|²`` per spectrum.
    alpha : float
        SAM weight.
    want_loss : bool
        Also return the per-pixel loss (P,).

    Returns
    -------
    grad : (P, B, n) tensor
        ``∂L/∂pred`` masked by the output ReLU (zero where ``pred == 0``).
    loss : (P,) tensor or None
    """
    _, n_bands, n = pred.shape
    c_mse = 2.0 / (n_bands * n)
    loss = (pred - target).square().mean(dim=(1, 2)) if want_loss else None
    if alpha == 0.0:
        grad = torch.sub(pred, target).mul_(c_mse)
    else:
        dot = torch.linalg.vecdot(pred, target, dim=1)
        p_sq = torch.linalg.vecdot(pred, pred, dim=1)
        norms = torch.sqrt((p_sq * target_sq).clamp_min(NORM_EPS**2))
        cos = dot / norms
        clamped = cos.clamp(-COS_CLAMP, COS_CLAMP)
        live = (cos.abs() <= COS_CLAMP) & (p_sq * target_sq >= NORM_EPS**2)
        # d arccos(c)/d pred = −(1 − c²)^(−½) · (target/norms − c·pred/|pred|²); together with the MSE
        # term the gradient is a per-spectrum combination a·pred + b·target: two passes over (P, B, n)
        k = torch.where(live, -(alpha / n) * torch.rsqrt(1.0 - clamped.square()), 0.0)
        a = (c_mse - k * cos / p_sq.clamp_min(NORM_EPS**2))[:, None, :]
        b = (k / norms - c_mse)[:, None, :]
        grad = torch.mul(pred, a).addcmul_(b, target)
        if loss is not None:
            loss = loss + alpha * torch.arccos(clamped).mean(dim=1)
    return torch.ops.aten.threshold_backward(grad, pred, 0.0), loss


def _backward(
    weights: list[torch.Tensor], acts: list[torch.Tensor], x: torch.Tensor, grad_out: torch.Tensor
) -> list[torch.Tensor]:
    """Parameter gradients (weights then biases) from the output pre-activation gradient."""
    n_layers = len(weights)
    g_w: list[torch.Tensor] = [grad_out] * n_layers
    g_b: list[torch.Tensor] = [grad_out] * n_layers
    g = grad_out
    for k in range(n_layers - 1, 0, -1):
        g_w[k] = torch.bmm(g, acts[k - 1].transpose(1, 2))
        g_b[k] = g.sum(dim=2)
        g = torch.ops.aten.threshold_backward(torch.bmm(weights[k].transpose(1, 2), g), acts[k - 1], 0.0)
    n_pixels, h1, n = g.shape
    g_w[0] = torch.mm(g.reshape(n_pixels * h1, n), x).view(n_pixels, h1, x.shape[1])
    g_b[0] = g.sum(dim=2)
    return g_w + g_b


def _adam_step(
    params: list[torch.Tensor],
    grads: list[torch.Tensor],
    moment1: list[torch.Tensor],
    moment2: list[torch.Tensor],
    *,
    step: int,
    lr: float,
) -> None:
    """One Adam update, in place on ``params`` and the moments (``torch.optim.Adam``'s arithmetic)."""
    torch._foreach_mul_(moment1, ADAM_BETA1)
    torch._foreach_add_(moment1, grads, alpha=1.0 - ADAM_BETA1)
    torch._foreach_mul_(moment2, ADAM_BETA2)
    torch._foreach_addcmul_(moment2, grads, grads, value=1.0 - ADAM_BETA2)
    denom = torch._foreach_sqrt(moment2)
    torch._foreach_div_(denom, math.sqrt(1.0 - ADAM_BETA2**step))
    torch._foreach_add_(denom, ADAM_EPS)
    torch._foreach_addcdiv_(params, moment1, denom, value=-lr / (1.0 - ADAM_BETA1**step))
