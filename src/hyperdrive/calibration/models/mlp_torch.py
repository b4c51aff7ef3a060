"""The torch training engine of the per-pixel MLPs (``[gpu]`` extra): the only engine on a CUDA GPU.

Called by :func:`~hyperdrive.calibration.models.mlp_train.train_tile` with ``engine="torch"`` (or
``"auto"`` on a GPU). How a step is organised is described in :mod:`~hyperdrive.calibration.models.mlp_train`.
"""

from __future__ import annotations

import itertools
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import NDArray

from hyperdrive._extras import require_extra

require_extra("gpu")  # torch: a missing one is a MissingExtraError naming the extra

import torch  # noqa: E402

from hyperdrive.calibration.models.mlp_core import forward, pixel_loss  # noqa: E402
from hyperdrive.calibration.models.mlp_step import (  # noqa: E402
    StepBuffers,
    backward,
    const_tensor,
    forward_cached,
    loss_gradient,
)

__all__ = ["ADAM_BETA1", "ADAM_BETA2", "ADAM_EPS", "CPU_CHUNK_PIXELS", "train_chunks"]

#: Adam constants (Kingma & Ba; scikit-learn's defaults)
ADAM_BETA1 = 0.9
ADAM_BETA2 = 0.999
ADAM_EPS = 1e-8
#: pixels stepped together on the CPU: 32 and 64 measured alike, 128 ≈ 20 % slower (buffers leave L2)
CPU_CHUNK_PIXELS = 32


def as_tensor(a: object, device: torch.device) -> torch.Tensor:
    """A NumPy array (or a tensor) as a float32 tensor on ``device`` (zero-copy for CPU arrays)."""
    t = a if isinstance(a, torch.Tensor) else torch.from_numpy(np.asarray(a))
    return t.to(device=device, dtype=torch.float32)


def train_chunks(
    x_train: object,
    y_train: object,
    x_val: object | None,
    y_val: object | None,
    weights: list[NDArray[np.float32]],
    biases: list[NDArray[np.float32]],
    *,
    device: str,
    alpha: float,
    lr: float,
    max_epochs: int,
    patience: int,
    min_delta: float,
    batch_size: int,
    shuffle_seed: int,
    early_stopping: bool,
    chunk_pixels: int | None,
    workers: int,
    compact_fraction: float,
) -> tuple[list[NDArray[np.float32]], NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]]:
    """Train the tile chunk by chunk with batched torch ops (arguments as :func:`mlp_train.train_tile`).

    Returns the best parameters (weights then biases, NumPy), epochs, best loss and stopped flags per pixel.
    """
    dev = torch.device(device)
    x_t = as_tensor(x_train, dev)
    y_t = as_tensor(y_train, dev)
    has_val = x_val is not None and y_val is not None
    xv_t = as_tensor(x_val, dev) if has_val else None
    yv_t = as_tensor(y_val, dev) if has_val else None
    n_pixels = int(y_t.shape[0])
    params = [torch.from_numpy(np.ascontiguousarray(p)).to(dev) for p in (*weights, *biases)]
    if chunk_pixels is None:
        chunk_pixels = CPU_CHUNK_PIXELS if dev.type == "cpu" else n_pixels
    bounds = [(start, min(n_pixels, start + chunk_pixels)) for start in range(0, n_pixels, chunk_pixels)]

    def train(i: int) -> tuple[list[torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor]:
        sl = slice(*bounds[i])
        return _ChunkTrainer(
            [p[sl] for p in params],
            x_t,
            y_t[sl],
            alpha=alpha,
            lr=lr,
            batch_size=batch_size,
            generator=torch.Generator().manual_seed(shuffle_seed),
            compact_fraction=compact_fraction,
        ).run(
            xv_t,
            yv_t[sl].contiguous() if yv_t is not None else None,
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
    return (
        [b.cpu().numpy().astype(np.float32, copy=False) for b in best],
        torch.cat([part[1] for part in parts]).cpu().numpy(),
        torch.cat([part[2] for part in parts]).cpu().numpy(),
        torch.cat([part[3] for part in parts]).cpu().numpy(),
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
        compact_fraction: float,
    ) -> None:
        self.n_layers = len(params) // 2
        self.device = y_train.device
        self.alpha, self.lr, self.generator = alpha, lr, generator
        self.compact_fraction = compact_fraction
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
            if n_alive <= (1.0 - self.compact_fraction) * active.shape[0]:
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
