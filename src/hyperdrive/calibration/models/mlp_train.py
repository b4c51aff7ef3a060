"""Training of the batched per-pixel MLPs: hand-written backward, fused Adam, per-pixel early stopping.

The networks, loss and layouts are those of :mod:`~hyperdrive.calibration.models.mlp_core`; this module
trains them. Cost per step is dominated by small matrix products and a few element-wise passes over the
activations, so everything that is not one of those is removed from the loop:

* the parameters of a chunk of pixels live in **one flat float32 buffer** (one contiguous block per
  layer weight/bias, each ``(n_pixels, …)``), and so do their gradients and the two Adam moments: one
  Adam step is seven element-wise ops on four flat tensors, whatever the number of layers;
* every activation and gradient buffer of a step is **preallocated** and written with ``out=``;
* each epoch's targets are shuffled by **one gather** of the ``(n_pixels·n_out, n_train)`` rows, and a
  mini-batch reads its targets as a view (``batch`` contiguous samples per row) of the result;
* the hidden-layer gradients of the backward pass reuse activation buffers it no longer reads;
* the first layer's input is shared by all pixels, so its forward pass is one GEMM
  ``(n_pixels·h₁, n_in) @ (n_in, batch)`` and its weight gradient one GEMM ``(n_pixels·h₁, batch) @ (batch, n_in)``;
  the later, block-diagonal layers are one ``bmm`` each with the batch as the long, contiguous dimension.

Pixels are independent, so the chunk loss is the sum of the pixel losses (paper eq. 14) and each pixel's
weights receive exactly the gradient of its own loss; Adam (``torch.optim.Adam``'s arithmetic) is
element-wise, hence per pixel too. Early stopping is per pixel, as in the paper's independent
scikit-learn models; stopped pixels are dropped from every tensor once :data:`COMPACT_FRACTION` of a chunk
has stopped, so the work shrinks as pixels converge.
"""

from __future__ import annotations

import itertools
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from hyperdrive.calibration.models.mlp_core import OUTPUT_WEIGHT_SCALE, forward, init_params, pixel_loss
from hyperdrive.calibration.models.mlp_cpu import LaneFit, train_tile_lanes
from hyperdrive.calibration.models.mlp_step import StepBuffers, backward, const_tensor, forward_cached, loss_gradient

__all__ = ["TileFit", "backward", "forward_cached", "loss_gradient", "train_tile"]

#: Adam constants (Kingma & Ba; scikit-learn's defaults)
ADAM_BETA1 = 0.9
ADAM_BETA2 = 0.999
ADAM_EPS = 1e-8
#: pixels stepped together on the CPU: 32 and 64 measured alike, 128 ≈ 20 % slower (buffers leave L2)
CPU_CHUNK_PIXELS = 32
#: compact the active-pixel tensors once this fraction of them has stopped
COMPACT_FRACTION = 0.1
#: training engines of :func:`train_tile`
ENGINES = frozenset({"auto", "lanes", "torch"})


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
    engine: str = "auto",
) -> TileFit:
    """Train one independent network per pixel of a tile (loss: paper eq. 14).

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
        epochs, so that a chunk's buffers stay in the CPU cache (default :data:`CPU_CHUNK_PIXELS`
        on the CPU, the whole tile on a GPU).
    workers : int
        Threads that train concurrently (the kernels release the GIL). With the torch engine each
        chunk's ops are too small to split across threads, so on the CPU run with
        ``torch.set_num_threads(1)`` and ``workers`` = number of cores.
    engine : {"auto", "lanes", "torch"}
        ``"lanes"``: the fused CPU kernels of :mod:`~hyperdrive.calibration.models.mlp_kernels`
        (16 pixels per SIMD vector); ``"torch"``: batched torch ops (:class:`_ChunkTrainer`), the
        only engine on a GPU; ``"auto"``: lanes on the CPU, torch elsewhere. Both draw the same
        initial weights and the same per-epoch shuffles (one order for every pixel of the tile),
        and agree to float32 rounding.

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
    # one shuffle generator seed for the whole tile: every pixel sees the same mini-batches, as the
    # paper's scikit-learn models with one random_state do, whichever engine, chunk or lane trains it
    shuffle_seed = int(torch.randint(0, 2**62, (1,), generator=generator))
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {sorted(ENGINES)}, got {engine!r}")
    if engine == "lanes" and device.type != "cpu":
        raise ValueError(f"the lanes engine runs on the CPU; targets are on {device.type} (use engine='torch')")
    has_val = x_val is not None and y_val is not None and y_val.shape[2] > 0
    if engine == "lanes" or (engine == "auto" and device.type == "cpu"):
        lane_fit = train_tile_lanes(
            x_train.numpy(),
            y_train.numpy(),
            x_val.numpy() if has_val and x_val is not None else None,
            y_val.numpy() if has_val and y_val is not None else None,
            weights,
            biases,
            alpha=alpha,
            lr=lr,
            max_epochs=max_epochs,
            patience=patience,
            min_delta=min_delta,
            batch_size=batch_size,
            shuffle=torch.Generator().manual_seed(shuffle_seed),
            early_stopping=early_stopping,
            workers=workers,
            compact_fraction=COMPACT_FRACTION,
        )
        return _tile_fit_from_lanes(lane_fit, sizes)
    params = [p.to(device) for p in (*weights, *biases)]
    if chunk_pixels is None:
        chunk_pixels = CPU_CHUNK_PIXELS if device.type == "cpu" else n_pixels
    bounds = [(start, min(n_pixels, start + chunk_pixels)) for start in range(0, n_pixels, chunk_pixels)]

    def train(i: int) -> tuple[list[torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor]:
        sl = slice(*bounds[i])
        return _ChunkTrainer(
            [p[sl] for p in params],
            x_train,
            y_train[sl],
            alpha=alpha,
            lr=lr,
            batch_size=batch_size,
            generator=torch.Generator().manual_seed(shuffle_seed),
        ).run(
            x_val if has_val else None,
            y_val[sl].contiguous() if has_val and y_val is not None else None,
            max_epochs=max_epochs,
            patience=patience,
            min_delta=min_delta,
            early_stopping=early_stopping,
        )

    if workers > 1 and len(bounds) > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            parts = list(pool.map(train, range(len(bounds))))
    else:
        parts = [train(i) for i in range(len(bounds))]
    best = [torch.cat([part[0][k] for part in parts]) for k in range(len(params))]
    arrays = [b.cpu().numpy().astype(np.float32, copy=False) for b in best]
    return TileFit(
        weights=arrays[: len(weights)],
        biases=arrays[len(weights) :],
        epochs=torch.cat([part[1] for part in parts]).cpu().numpy(),
        best_loss=torch.cat([part[2] for part in parts]).cpu().numpy(),
        stopped_early=torch.cat([part[3] for part in parts]).cpu().numpy(),
    )


def _tile_fit_from_lanes(fit: LaneFit, sizes: tuple[int, ...]) -> TileFit:
    """Split the lane engine's per-pixel parameter rows into the ``mlp_core`` weight/bias arrays."""
    n_pixels = fit.params.shape[0]
    weights, biases = [], []
    start = 0
    for fan_in, fan_out in itertools.pairwise(sizes):
        weights.append(
            np.ascontiguousarray(fit.params[:, start : start + fan_out * fan_in].reshape(n_pixels, fan_out, fan_in))
        )
        start += fan_out * fan_in
        biases.append(np.ascontiguousarray(fit.params[:, start : start + fan_out]))
        start += fan_out
    return TileFit(
        weights=weights, biases=biases, epochs=fit.epochs, best_loss=fit.best_loss, stopped_early=fit.stopped
    )


class _FlatParams:
    """Per-layer weight and bias blocks of ``n`` pixels in one flat buffer, with typed views."""

    def __init__(self, shapes: list[tuple[int, ...]], n: int, device: torch.device) -> None:
        self.shapes = shapes
        self.n = n
        sizes = [n * math.prod(s) for s in shapes]
        self.flat = torch.zeros(sum(sizes), dtype=torch.float32, device=device)
        offsets = [0, *itertools.accumulate(sizes)]
        self.views = [self.flat[o : o + sz].view(n, *s) for o, sz, s in zip(offsets, sizes, shapes, strict=False)]

    def select(self, keep: torch.Tensor) -> _FlatParams:
        """The rows ``keep`` of every block, in a new buffer."""
        out = _FlatParams(self.shapes, int(keep.shape[0]), self.flat.device)
        for dst, src in zip(out.views, self.views, strict=True):
            torch.index_select(src, 0, keep, out=dst)
        return out


class _ChunkTrainer:
    """Adam on ``MSE + α·SAM`` for one chunk of pixels, all buffers preallocated."""

    def __init__(
        self,
        params: list[torch.Tensor],
        x_train: torch.Tensor,
        y_train: torch.Tensor,
        *,
        alpha: float,
        lr: float,
        batch_size: int,
        generator: torch.Generator,
    ) -> None:
        self.n_layers = len(params) // 2
        self.device = y_train.device
        self.alpha, self.lr, self.generator = alpha, lr, generator
        self.shapes = [tuple(p.shape[1:]) for p in params]
        n = int(y_train.shape[0])
        self.theta = _FlatParams(self.shapes, n, self.device)
        for dst, src in zip(self.theta.views, params, strict=True):
            dst.copy_(src)
        self.m1 = _FlatParams(self.shapes, n, self.device)
        self.m2 = _FlatParams(self.shapes, n, self.device)
        self.x_train = x_train
        self.y_cols = y_train.contiguous()  # (P, B, n): one band of every sample per row, for shuffling
        # (P, n): |target|² of every training spectrum, summed over contiguous rows as it always was
        self.t_sq = y_train.transpose(1, 2).contiguous().square_().sum(dim=2)
        self.n_train = int(x_train.shape[0])
        self.batch = max(1, min(batch_size, self.n_train))
        self.step = 0
        self.grads = _FlatParams(self.shapes, n, self.device)
        self.bufs = StepBuffers(self.shapes, n, self.batch, self.device)

    # -- one epoch ----------------------------------------------------------------------------------
    def epoch(self, *, want_loss: bool) -> torch.Tensor | None:
        """One pass over the shuffled training set; returns the mean per-pixel training loss if asked."""
        n, batch, dev = self.n_train, self.batch, self.device
        p, n_out = self.theta.n, self.shapes[self.n_layers - 1][0]
        order = torch.randperm(n, generator=self.generator).to(dev)
        n_full = n // batch
        # one gather per epoch into the layout the steps read: a mini-batch's targets are the view
        # y_sh[:, :, start:stop], contiguous rows of ``batch`` samples
        y_sh = self.y_cols.view(p * n_out, n).index_select(1, order).view(p, n_out, n)
        x_sh = self.x_train.index_select(0, order)
        sq_sh = self.t_sq.index_select(1, order)
        if self.grads.n != p:  # allocated once per chunk size (again after a compaction)
            self.grads = _FlatParams(self.shapes, p, dev)
            self.bufs = StepBuffers(self.shapes, p, batch, dev)
        grads, bufs = self.grads, self.bufs
        total = torch.zeros(p, dtype=torch.float64, device=dev) if want_loss else None
        starts = list(range(0, n, batch))
        for i, start in enumerate(starts):
            stop = min(n, start + batch)
            yb = y_sh[:, :, start:stop]
            # the short last batch (scikit-learn keeps it too) gets its own buffers
            b = bufs if i < n_full else StepBuffers(self.shapes, p, stop - start, dev)
            xb = x_sh[start:stop]
            acts = forward_cached(self.theta.views[: self.n_layers], self.theta.views[self.n_layers :], xb, out=b.acts)
            grad_out, loss = loss_gradient(
                acts[-1], yb, sq_sh[:, start:stop], alpha=self.alpha, want_loss=want_loss, out=b.grad_out
            )
            backward(self.theta.views[: self.n_layers], acts, xb, grad_out, out=grads.views, hidden=b.grad_hidden)
            if total is not None and loss is not None:
                total += loss.double() * (stop - start)
            self.step += 1
            self._adam(grads.flat)
        return None if total is None else total / n

    def _adam(self, grad: torch.Tensor) -> None:
        """One Adam update on the flat buffers (``torch.optim.Adam``'s arithmetic)."""
        m1, m2 = self.m1.flat, self.m2.flat
        m1.lerp_(grad, 1.0 - ADAM_BETA1)  # β₁·m + (1 − β₁)·g
        m2.mul_(const_tensor(ADAM_BETA2, grad.dtype, grad.device)).addcmul_(grad, grad, value=1.0 - ADAM_BETA2)
        denom = torch.sqrt(m2, out=grad).div_(math.sqrt(1.0 - ADAM_BETA2**self.step))
        denom.add_(const_tensor(ADAM_EPS, grad.dtype, grad.device))
        self.theta.flat.addcdiv_(m1, denom, value=-self.lr / (1.0 - ADAM_BETA1**self.step))

    # -- training with early stopping ----------------------------------------------------------------
    @torch.no_grad()
    def run(
        self,
        x_val: torch.Tensor | None,
        y_val: torch.Tensor | None,
        *,
        max_epochs: int,
        patience: int,
        min_delta: float,
        early_stopping: bool,
    ) -> tuple[list[torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor]:
        """Train up to ``max_epochs``; returns (best params, epochs, best loss, stopped) per pixel."""
        dev = self.device
        n_pixels = self.theta.n
        best = [v.clone() for v in self.theta.views]  # full chunk size, indexed by original pixel
        monitor_train = x_val is None or y_val is None
        active = torch.arange(n_pixels, device=dev)  # original index of each row of the working tensors
        alive = torch.ones(n_pixels, dtype=torch.bool, device=dev)
        best_loss = torch.full((n_pixels,), math.inf, dtype=torch.float64, device=dev)
        ref_loss = torch.full((n_pixels,), math.inf, dtype=torch.float64, device=dev)
        wait = torch.zeros(n_pixels, dtype=torch.int64, device=dev)
        epochs = torch.zeros(n_pixels, dtype=torch.int64, device=dev)
        stopped = torch.zeros(n_pixels, dtype=torch.bool, device=dev)
        yv_work = y_val
        nl = self.n_layers
        for _epoch in range(max_epochs):
            train_loss = self.epoch(want_loss=early_stopping and monitor_train)
            epochs[active[alive]] += 1
            if not early_stopping:
                continue
            if train_loss is not None:
                current = train_loss
            else:
                assert x_val is not None
                assert yv_work is not None
                pred = forward(self.theta.views[:nl], self.theta.views[nl:], x_val)
                current = pixel_loss(pred, yv_work, alpha=self.alpha).double()
            orig = active[alive]
            cur = current[alive]
            better = cur < best_loss[orig]
            if bool(better.any()):
                rows = torch.nonzero(alive).squeeze(1)[better]
                for snap, v in zip(best, self.theta.views, strict=True):
                    snap[active[rows]] = v[rows]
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
                self.theta, self.m1, self.m2 = (t.select(keep) for t in (self.theta, self.m1, self.m2))
                self.y_cols = self.y_cols[keep].contiguous()
                self.t_sq = self.t_sq[keep].contiguous()
                if yv_work is not None:
                    yv_work = yv_work[keep].contiguous()
                active = active[keep]
                alive = torch.ones(active.shape[0], dtype=torch.bool, device=dev)
        if not early_stopping:
            best = [v.clone() for v in self.theta.views]
            best_loss[:] = math.nan
        return best, epochs, best_loss, stopped
