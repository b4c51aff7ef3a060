"""CPU training of a tile of per-pixel MLPs with the fused kernels of :mod:`mlp_kernels`.

The same training as :class:`mlp_train._ChunkTrainer` (Adam on ``MSE + α·SAM``, per-pixel early
stopping with the best weights kept), organised for the lane kernels: pixels are packed
``LANES`` to a *group*, and each worker thread trains its groups one after another, every group
:data:`SWEEP_EPOCHS` epochs in a row with its early-stopping bookkeeping after each (the kernels
release the GIL; pixels are independent, so no group waits for another). A group drops out once all
its pixels have stopped; between sweeps, when stopped pixels leave at least
:data:`~mlp_train.COMPACT_FRACTION` of the scheduled lanes idle, the still-training pixels are
repacked into fewer groups. A pixel's arithmetic does not depend on its group, its lane or the
sweep length, so none of this changes a result.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hyperdrive.calibration.models.mlp_kernels import LANES, kernels
from hyperdrive.calibration.models.mlp_numpy import TorchCompatibleGenerator

__all__ = ["SWEEP_EPOCHS", "LaneFit", "train_tile_lanes"]

#: epochs a group trains in a row before the next group (its targets stay in cache; 3 measured
#: ≈ 8 % faster than one epoch of every group in turn); repacking happens between sweeps
SWEEP_EPOCHS = 3


@dataclass(frozen=True)
class LaneFit:
    """Best parameters ``(n_pixels, n_params)`` (per pixel: every layer's weights then its bias, in
    ``mlp_core`` order), epochs trained, best monitored loss and early-stopping flags per pixel."""

    params: NDArray[np.float32]
    epochs: NDArray[np.int64]
    best_loss: NDArray[np.float64]
    stopped: NDArray[np.bool_]


def pack_params(
    weights: list[NDArray[np.float32]], biases: list[NDArray[np.float32]], pixels: NDArray[np.int64]
) -> NDArray:
    """Per-pixel ``(P, out, in)`` / ``(P, out)`` parameters → group vectors ``(G, n_params·LANES)``.

    ``pixels`` (G·LANES,) names the pixel of every lane (padding lanes repeat a pixel).
    """
    parts = []
    for w, b in zip(weights, biases, strict=True):
        for t in (w, b):
            a = np.asarray(t)[pixels]
            a = a.reshape(-1, LANES, int(np.prod(a.shape[1:])))
            parts.append(a.transpose(0, 2, 1).reshape(a.shape[0], -1))
    return np.ascontiguousarray(np.concatenate(parts, axis=1), dtype=np.float32)


def unpack_params(groups: NDArray[np.float32]) -> NDArray[np.float32]:
    """Group vectors ``(G, n_params·LANES)`` → per lane ``(G·LANES, n_params)``."""
    g = groups.shape[0]
    return np.ascontiguousarray(groups.reshape(g, -1, LANES).transpose(0, 2, 1).reshape(g * LANES, -1))


def _lane_targets(
    y: NDArray[np.float32], pixels: NDArray[np.int64], pool: ThreadPoolExecutor | None = None, workers: int = 1
) -> tuple[NDArray, NDArray]:
    """Targets ``(P, n_out, n)`` → per group ``(G, n, n_out, LANES)`` and their ``|t|²`` ``(G, n, LANES)``.

    With a ``pool``, ``workers`` of its threads copy interleaved groups (NumPy releases the GIL while
    copying).
    """
    n_groups = pixels.shape[0] // LANES
    _, n_out, n = y.shape
    out = np.empty((n_groups, n, n_out, LANES), np.float32)
    t_sq = np.empty((n_groups, n, LANES), np.float32)

    def copy(groups: range) -> None:
        for g in groups:
            lanes = pixels[g * LANES : (g + 1) * LANES]
            contiguous = bool(np.all(np.diff(lanes) == 1))
            # a slice reads the (strided) tile in place; the padded last group needs a gather
            out[g] = (y[lanes[0] : lanes[-1] + 1] if contiguous else y[lanes]).transpose(2, 1, 0)
            # |t|² summed over bands in float32, as the torch trainer sums it
            np.einsum("njl,njl->nl", out[g], out[g], out=t_sq[g])

    if pool is None or workers == 1:
        copy(range(n_groups))
    else:
        list(pool.map(copy, [range(w, n_groups, workers) for w in range(workers)]))
    return out, t_sq


class _Groups:
    """The packed state of the pixels still training: parameters, moments, targets, lane → pixel map."""

    def __init__(
        self,
        theta: NDArray,
        y: NDArray,
        t_sq: NDArray,
        yv: NDArray | None,
        tv_sq: NDArray | None,
        pixels: NDArray[np.int64],
        live: NDArray[np.bool_],
    ) -> None:
        self.theta, self.y, self.t_sq, self.yv, self.tv_sq = theta, y, t_sq, yv, tv_sq
        self.m1 = np.zeros_like(theta)
        self.m2 = np.zeros_like(theta)
        self.pixels = pixels.reshape(-1, LANES)  # (G, LANES) original pixel of each lane
        self.live = live.reshape(-1, LANES)  # lanes that still train (False for padding and stopped)

    def repack(self) -> None:
        """Move the live lanes into as few groups as possible (padding repeats the last live lane)."""
        g_idx, l_idx = np.nonzero(self.live)
        n_live = g_idx.shape[0]
        n_groups = math.ceil(n_live / LANES)
        pad = n_groups * LANES - n_live
        g_idx = np.concatenate([g_idx, np.repeat(g_idx[-1:], pad)])
        l_idx = np.concatenate([l_idx, np.repeat(l_idx[-1:], pad)])

        def lanes(a: NDArray) -> NDArray:  # (G, …, LANES) → same layout for the selected lanes
            picked = np.moveaxis(a, -1, 1)[g_idx, l_idx]  # (n, …)
            shaped = picked.reshape(n_groups, LANES, *picked.shape[1:])
            return np.ascontiguousarray(np.moveaxis(shaped, 1, -1))

        shape = self.theta.shape
        for name in ("theta", "m1", "m2"):
            flat = getattr(self, name).reshape(shape[0], -1, LANES)
            setattr(self, name, lanes(flat).reshape(n_groups, -1))
        for name in ("y", "t_sq", "yv", "tv_sq"):
            if getattr(self, name) is not None:
                setattr(self, name, lanes(getattr(self, name)))
        self.pixels = self.pixels[g_idx, l_idx].reshape(n_groups, LANES)
        live = np.ones(n_groups * LANES, bool)
        live[n_live:] = False
        self.live = live.reshape(n_groups, LANES)


def train_tile_lanes(
    x_train: NDArray[np.float32],
    y_train: NDArray[np.float32],
    x_val: NDArray[np.float32] | None,
    y_val: NDArray[np.float32] | None,
    weights: list[NDArray[np.float32]],
    biases: list[NDArray[np.float32]],
    *,
    alpha: float,
    lr: float,
    max_epochs: int,
    patience: int,
    min_delta: float,
    batch_size: int,
    shuffle: TorchCompatibleGenerator,
    early_stopping: bool,
    workers: int,
    compact_fraction: float,
) -> LaneFit:
    """Train ``P`` pixel networks from their initial parameters; the shuffle order is shared by all pixels.

    Parameters are those of :func:`mlp_train.train_tile` (``y_train`` ``(P, n_out, n)``, ``y_val``
    ``(P, n_out, n_val)`` or None), plus the initial ``weights``/``biases`` and the generator of the
    per-epoch shuffles (:meth:`~mlp_numpy.TorchCompatibleGenerator.randperm`, the order the torch trainer draws).
    """
    found = kernels()
    train_epoch, eval_loss = found["train_epoch"], found["eval_loss"]
    n_pixels, _, n = y_train.shape
    sizes = np.array([weights[0].shape[2], *(w.shape[1] for w in weights)], np.int64)
    n_groups = math.ceil(n_pixels / LANES)
    pixels = np.minimum(np.arange(n_groups * LANES), n_pixels - 1)
    live = np.arange(n_groups * LANES) < n_pixels
    workers = max(1, workers)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        x = np.ascontiguousarray(x_train, dtype=np.float32)
        y, t_sq = _lane_targets(y_train, pixels, pool, workers)
        has_val = early_stopping and x_val is not None and y_val is not None and y_val.shape[2] > 0
        xv, yv, tv_sq = None, None, None
        if has_val:
            assert x_val is not None
            assert y_val is not None
            xv = np.ascontiguousarray(x_val, dtype=np.float32)
            yv, tv_sq = _lane_targets(y_val, pixels, pool, workers)
        state = _Groups(pack_params(weights, biases, pixels), y, t_sq, yv, tv_sq, pixels, live)
        batch = max(1, min(batch_size, n))
        steps_per_epoch = math.ceil(n / batch)
        want_train_loss = early_stopping and not has_val

        best = unpack_params(state.theta)[:n_pixels].copy()
        best_loss = np.full(n_pixels, math.inf)
        ref_loss = np.full(n_pixels, math.inf)
        wait = np.zeros(n_pixels, np.int64)
        epochs = np.zeros(n_pixels, np.int64)
        stopped = np.zeros(n_pixels, bool)

        def monitor(g: int, loss: NDArray[np.float64]) -> None:
            """Early-stopping bookkeeping of group ``g`` after an epoch with per-lane ``loss``."""
            lanes = np.nonzero(state.live[g])[0]
            pix = state.pixels[g, lanes]
            cur = loss[lanes]
            better = cur < best_loss[pix]
            if better.any():
                best[pix[better]] = unpack_params(state.theta[g : g + 1])[lanes[better]]
                best_loss[pix[better]] = cur[better]
            improved = cur < ref_loss[pix] - min_delta
            ref_loss[pix[improved]] = cur[improved]
            wait[pix] = np.where(improved, 0, wait[pix] + 1)
            done = wait[pix] >= patience
            stopped[pix[done]] = True
            state.live[g, lanes[done]] = False

        def sweep(share: range, first_epoch: int, orders: list[NDArray[np.int64]]) -> None:
            """Train each group of ``share`` through the sweep's epochs, one group after another."""
            for g in share:
                for e, order in enumerate(orders):
                    if not state.live[g].any():
                        break
                    loss = np.zeros(LANES)
                    train_epoch(state.theta[g], state.m1[g], state.m2[g], x, state.y[g], state.t_sq[g], order,
                                sizes, batch, alpha, lr, (first_epoch + e) * steps_per_epoch, want_train_loss,
                                loss)  # fmt: skip
                    epochs[state.pixels[g][state.live[g]]] += 1
                    if not early_stopping:
                        continue
                    if state.yv is not None and state.tv_sq is not None:
                        eval_loss(state.theta[g], xv, state.yv[g], state.tv_sq[g], sizes, alpha, loss)
                    else:
                        loss /= n
                    monitor(g, loss)

        epoch = 0
        while epoch < max_epochs:
            orders = [shuffle.randperm(n) for _ in range(min(SWEEP_EPOCHS, max_epochs - epoch))]
            n_sched = state.theta.shape[0]
            shares = [range(w, n_sched, workers) for w in range(workers)]
            list(pool.map(sweep, shares, [epoch] * workers, [orders] * workers))
            epoch += len(orders)
            n_live = int(state.live.sum())
            if n_live == 0:
                break
            if n_live <= (1.0 - compact_fraction) * n_sched * LANES and math.ceil(n_live / LANES) < n_sched:
                state.repack()
    if not early_stopping:
        best = unpack_params(state.theta)[:n_pixels]  # never repacked: lanes are still in pixel order
        best_loss[:] = math.nan
    return LaneFit(params=best, epochs=epochs, best_loss=best_loss, stopped=stopped)
