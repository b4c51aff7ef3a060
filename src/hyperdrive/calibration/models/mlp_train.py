"""Training of the batched per-pixel MLPs: one tile, with the fused CPU kernels or the torch engine.

:func:`train_tile` draws the initial weights and the shuffle seed (NumPy,
:mod:`~hyperdrive.calibration.models.mlp_numpy`), then trains with the lanes engine
(:mod:`~hyperdrive.calibration.models.mlp_cpu`, ``[mlp]`` extra) on the CPU or the torch engine
(:mod:`~hyperdrive.calibration.models.mlp_torch`, ``[gpu]`` extra) on a GPU. The torch engine is
organised as follows (hand-written backward, fused Adam, per-pixel early stopping).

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
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.calibration.models.mlp_numpy import (
    OUTPUT_WEIGHT_SCALE,
    TorchCompatibleGenerator,
    init_params,
    mean_target,
)

if TYPE_CHECKING:
    from hyperdrive.calibration.models.mlp_cpu import LaneFit

__all__ = ["COMPACT_FRACTION", "ENGINES", "TileFit", "train_tile"]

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


def _device_of(a: Any) -> str:
    """``"cpu"`` for a NumPy array, the device type (``"cpu"``, ``"cuda"``) of a torch tensor."""
    device = getattr(a, "device", None)
    return "cpu" if device is None or isinstance(a, np.ndarray) else str(getattr(device, "type", device))


def _host(a: Any) -> NDArray[np.float32]:
    """A CPU array (NumPy, or a CPU torch tensor) as a NumPy view."""
    return a if isinstance(a, np.ndarray) else a.numpy()


def train_tile(
    x_train: Any,
    y_train: Any,
    x_val: Any | None,
    y_val: Any | None,
    *,
    hidden: tuple[int, ...],
    alpha: float,
    lr: float,
    max_epochs: int,
    patience: int,
    min_delta: float,
    batch_size: int,
    generator: TorchCompatibleGenerator,
    early_stopping: bool = True,
    chunk_pixels: int | None = None,
    workers: int = 1,
    engine: str = "auto",
) -> TileFit:
    """Train one independent network per pixel of a tile (loss: paper eq. 14).

    Parameters
    ----------
    x_train : (n_train, n_in) float32 array
        Standardised inputs shared by every pixel. Arrays are NumPy, or torch tensors on the device
        the torch engine should train on (``y_train``'s device decides).
    y_train : (n_pixels, n_out, n_train) float32 array
        Targets of every pixel [normalised counts] (may be a strided view).
    x_val, y_val : (n_val, n_in) and (n_pixels, n_out, n_val) arrays, or None
        Validation data; without it early stopping monitors the epoch's training loss (scikit-learn's
        behaviour with ``early_stopping=False``).
    hidden : tuple of int
        Hidden layer widths (paper: 24, 10, 10).
    alpha, lr, max_epochs, patience, min_delta, batch_size
        Loss weight α, Adam step size, epoch limit, epochs without an improvement of at least
        ``min_delta`` before a pixel stops, and samples per mini-batch.
    generator : TorchCompatibleGenerator
        Generator for the initial weights and the per-epoch shuffles (the numbers
        ``torch.Generator().manual_seed(seed)`` gives, without torch).
    early_stopping : bool
        False trains every pixel for exactly ``max_epochs`` epochs (benchmarks).
    chunk_pixels : int, optional
        Pixels stepped together by the torch engine. The tile's pixels are trained chunk after chunk,
        each through all its epochs, so that a chunk's buffers stay in the CPU cache (default
        :data:`~mlp_torch.CPU_CHUNK_PIXELS` on the CPU, the whole tile on a GPU).
    workers : int
        Threads that train concurrently (the kernels release the GIL). With the torch engine each
        chunk's ops are too small to split across threads, so on the CPU run with
        ``torch.set_num_threads(1)`` and ``workers`` = number of cores.
    engine : {"auto", "lanes", "torch"}
        ``"lanes"``: the fused CPU kernels of :mod:`~hyperdrive.calibration.models.mlp_kernels`
        (16 pixels per SIMD vector, ``[mlp]`` extra); ``"torch"``: batched torch ops
        (:mod:`~hyperdrive.calibration.models.mlp_torch`, ``[gpu]`` extra), the only engine on a GPU;
        ``"auto"``: lanes on the CPU, torch elsewhere. Both draw the same initial weights and the
        same per-epoch shuffles (one order for every pixel of the tile), and agree to float32 rounding.

    Returns
    -------
    TileFit
        Best weights per pixel: a pixel's weights are snapshotted whenever its monitored loss reaches
        a new minimum, and its patience counter resets only on an improvement of at least
        ``min_delta`` (Keras' ``EarlyStopping(restore_best_weights=True)`` semantics).

    Raises
    ------
    MissingExtraError
        The engine's extra (``[mlp]`` for lanes, ``[gpu]`` for torch) is not installed.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {sorted(ENGINES)}, got {engine!r}")
    device = _device_of(y_train)
    if engine == "lanes" and device != "cpu":
        raise ValueError(f"the lanes engine runs on the CPU; targets are on {device} (use engine='torch')")
    n_pixels, n_out, _ = y_train.shape
    sizes = (int(x_train.shape[1]), *hidden, n_out)
    # the output bias starts at the mean target: summed in torch's order on the CPU (bit-identical
    # seeded fits with or without torch), by torch on a GPU
    bias = mean_target(_host(y_train)) if device == "cpu" else y_train.mean(dim=2).cpu().numpy()
    weights, biases = init_params(
        n_pixels, sizes, generator=generator, output_bias=bias, output_weight_scale=OUTPUT_WEIGHT_SCALE
    )
    # one shuffle generator seed for the whole tile: every pixel sees the same mini-batches, as the
    # paper's scikit-learn models with one random_state do, whichever engine, chunk or lane trains it
    shuffle_seed = generator.randint64(2**62)
    has_val = x_val is not None and y_val is not None and y_val.shape[2] > 0
    if engine == "lanes" or (engine == "auto" and device == "cpu"):
        from hyperdrive.calibration.models.mlp_cpu import train_tile_lanes

        lane_fit = train_tile_lanes(
            _host(x_train),
            _host(y_train),
            _host(x_val) if has_val else None,
            _host(y_val) if has_val else None,
            weights,
            biases,
            alpha=alpha,
            lr=lr,
            max_epochs=max_epochs,
            patience=patience,
            min_delta=min_delta,
            batch_size=batch_size,
            shuffle=TorchCompatibleGenerator(shuffle_seed),
            early_stopping=early_stopping,
            workers=workers,
            compact_fraction=COMPACT_FRACTION,
        )
        return _tile_fit_from_lanes(lane_fit, sizes)
    from hyperdrive.calibration.models.mlp_torch import train_chunks

    best, epochs, best_loss, stopped = train_chunks(
        x_train,
        y_train,
        x_val if has_val else None,
        y_val if has_val else None,
        weights,
        biases,
        device=device,
        alpha=alpha,
        lr=lr,
        max_epochs=max_epochs,
        patience=patience,
        min_delta=min_delta,
        batch_size=batch_size,
        shuffle_seed=shuffle_seed,
        early_stopping=early_stopping,
        chunk_pixels=chunk_pixels,
        workers=workers,
        compact_fraction=COMPACT_FRACTION,
    )
    return TileFit(
        weights=best[: len(weights)],
        biases=best[len(weights) :],
        epochs=epochs,
        best_loss=best_loss,
        stopped_early=stopped,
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
