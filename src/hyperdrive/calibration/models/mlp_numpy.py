"""The per-pixel MLPs in plain NumPy: torch's CPU random stream, initialisation and inference.

Everything the CPU path of :class:`~hyperdrive.calibration.models.mlp.MLPWhiteModel` needs besides the
fused training kernels lives here, so that it runs without torch (torch is the ``[gpu]`` extra, used
only by the CUDA training engine). Layouts are those of :mod:`~hyperdrive.calibration.models.mlp_core`:
``weights[k] : (n_pixels, out_k, in_k)``, ``biases[k] : (n_pixels, out_k)``.

Random numbers
--------------
Models trained before torch became optional drew their initial weights and per-epoch shuffles from
``torch.Generator().manual_seed(seed)``. :class:`TorchCompatibleGenerator` draws exactly the same
numbers with NumPy's MT19937 bit generator (torch's CPU generator is a standard 32-bit Mersenne Twister
seeded with ``init_genrand(seed mod 2³²)``), so a seeded fit gives bit-identical weights with or
without torch installed (checked against torch in the tests where torch is present).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "COS_CLAMP",
    "NORM_EPS",
    "OUTPUT_WEIGHT_SCALE",
    "TorchCompatibleGenerator",
    "forward_numpy",
    "init_params",
    "mean_target",
    "pixel_last",
    "predict_chunked",
    "predict_one",
]

#: cosines are clamped to ±COS_CLAMP before arccos: the derivative of arccos is infinite at ±1
COS_CLAMP = 1.0 - 1e-6
#: lower bound on the product of spectrum norms in the SAM (guards all-zero spectra)
NORM_EPS = 1e-12
#: initial output weights are scaled by this (see :func:`init_params`)
OUTPUT_WEIGHT_SCALE = 0.1
#: MT19937 state words, and the multiplier of its ``init_genrand`` seeding
_MT_N = 624
_MT_INIT_MULT = 1812433253
#: torch's float32 uniform keeps the low 24 bits of a 32-bit draw (float32's mantissa digits)
_FLOAT24_MASK = (1 << 24) - 1
#: torch's CPU sum kernel: levels of its cascade, smallest level size (log2), rows interleaved in
#: its scalar path, and outputs per vectorised block (4 rows × 8 float32 lanes of AVX2)
_CASCADE_LEVELS = 4
_CASCADE_MIN_POWER = 4
_CASCADE_ILP = 4
_CASCADE_BLOCK = 32


class TorchCompatibleGenerator:
    """Random numbers identical to ``torch.Generator().manual_seed(seed)`` on the CPU, in NumPy.

    Parameters
    ----------
    seed : int
        Seed ≥ 0; like torch, only its low 32 bits are used.

    Notes
    -----
    The draws reproduce torch ≥ 2.0's CPU kernels: ``torch.rand`` (float32) keeps the low 24 bits of one
    32-bit draw per value times 2⁻²⁴; ``torch.randint(0, high)`` with ``high ≥ 2³²`` takes one 64-bit value
    (two 32-bit draws, the first the high word) modulo ``high``; ``torch.randperm(n)`` (``n`` below
    2³²/20) swaps element ``i`` with ``i + draw mod (n − i)`` for ``i = 0 … n − 2``.
    """

    def __init__(self, seed: int) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be an integer ≥ 0, got {seed!r}")
        key = np.empty(_MT_N, np.uint32)
        s = int(seed) & 0xFFFFFFFF
        for j in range(_MT_N):  # MT19937 init_genrand
            key[j] = s
            s = (_MT_INIT_MULT * (s ^ (s >> 30)) + j + 1) & 0xFFFFFFFF
        self._bits = np.random.MT19937()
        self._bits.state = {"bit_generator": "MT19937", "state": {"key": key, "pos": _MT_N}}

    def _raw32(self, n: int) -> NDArray[np.uint64]:
        return self._bits.random_raw(n)

    def rand_float32(self, shape: tuple[int, ...]) -> NDArray[np.float32]:
        """``torch.rand(shape, dtype=torch.float32, generator=g)``: uniform on [0, 1)."""
        raw = self._raw32(math.prod(shape)) & np.uint64(_FLOAT24_MASK)
        return (raw.astype(np.float32) * np.float32(2.0**-24)).reshape(shape)

    def randint64(self, high: int) -> int:
        """``int(torch.randint(0, high, (1,), generator=g))`` for ``2³² ≤ high < 2⁶³``."""
        if not 2**32 <= high < 2**63:
            raise ValueError(f"high must be in [2**32, 2**63), got {high}")
        hi, lo = (int(v) for v in self._raw32(2))
        return ((hi << 32) | lo) % high

    def randperm(self, n: int) -> NDArray[np.int64]:
        """``torch.randperm(n, generator=g).numpy()``: a permutation of ``0 … n − 1``."""
        if not 0 <= n < 2**32 // 20:
            raise ValueError(f"n must be in [0, 2**32 / 20), got {n}")
        out = np.arange(n, dtype=np.int64)
        if n < 2:
            return out
        offsets = (self._raw32(n - 1) % np.arange(n, 1, -1, dtype=np.uint64)).astype(np.int64)
        targets = (offsets + np.arange(n - 1)).tolist()
        perm = out.tolist()
        for i, z in enumerate(targets):  # the swaps depend on each other: a plain loop over Python ints
            perm[i], perm[z] = perm[z], perm[i]
        return np.asarray(perm, dtype=np.int64)


def _cascade_sum(rows: NDArray[np.float32]) -> NDArray[np.float32]:
    """Sum over axis 0 in float32, in the order of torch's CPU ``multi_row_sum`` cascade."""
    size = rows.shape[0]
    power = max(_CASCADE_MIN_POWER, (size - 1).bit_length() // _CASCADE_LEVELS if size > 1 else 0)
    step, mask = 1 << power, (1 << power) - 1
    acc = np.zeros((_CASCADE_LEVELS, *rows.shape[1:]), np.float32)
    i = 0
    while i + step <= size:
        for _ in range(step):
            acc[0] += rows[i]
            i += 1
        for j in range(1, _CASCADE_LEVELS):
            acc[j] += acc[j - 1]
            acc[j - 1] = 0
            if i & (mask << (j * power)):
                break
    for k in range(i, size):
        acc[0] += rows[k]
    for j in range(1, _CASCADE_LEVELS):
        acc[0] += acc[j]
    return acc[0]


def _interleaved_sum(rows: NDArray[np.float32]) -> NDArray[np.float32]:
    """Sum over axis 0 as torch's scalar ``row_sum``: 4 interleaved cascades, the rest, then the partials."""
    size = rows.shape[0] // _CASCADE_ILP
    partial = _cascade_sum(rows[: size * _CASCADE_ILP].reshape(size, _CASCADE_ILP, *rows.shape[1:]))
    for k in range(size * _CASCADE_ILP, rows.shape[0]):
        partial[0] += rows[k]
    for j in range(1, _CASCADE_ILP):
        partial[0] += partial[j]
    return partial[0]


def mean_target(y: NDArray[np.float32]) -> NDArray[np.float32]:
    """Mean target ``(P, B)`` of ``(P, B, n)`` targets in float32, summed in torch's order.

    The initial output bias of every pixel (:func:`init_params`). It used to be
    ``torch.from_numpy(tile).permute(1, 2, 0).mean(dim=2)`` on the ``(n, P, B)`` tile; torch's CPU kernel
    sums such a strided (outer) reduction as a cascade over samples for every block of 32 outputs and
    with 4 interleaved cascades for the remaining ``P·B mod 32``, then divides by ``n`` in float32. The
    same order here keeps seeded fits bit-identical to the models torch trained (on AVX2 torch builds;
    on AVX-512 ones too wherever ``P·B`` is a multiple of 64, as in full tiles).
    """
    p, b, n = y.shape
    rows = np.moveaxis(y, 2, 0).reshape(n, p * b)  # (n, P·B), a view of the tile's memory
    if n == 0:
        raise ValueError("need at least one sample for the mean target")
    full = (p * b) // _CASCADE_BLOCK * _CASCADE_BLOCK
    total = np.empty(p * b, np.float32)
    total[:full] = _cascade_sum(rows[:, :full])
    if full < p * b:
        total[full:] = _interleaved_sum(rows[:, full:])
    total /= np.float32(n)  # float32 division, as torch's mean
    return total.reshape(p, b)


def init_params(
    n_pixels: int,
    sizes: tuple[int, ...],
    *,
    generator: TorchCompatibleGenerator,
    output_bias: NDArray[np.float32] | None = None,
    output_weight_scale: float = 1.0,
) -> tuple[list[NDArray[np.float32]], list[NDArray[np.float32]]]:
    """Glorot-uniform initial weights for ``n_pixels`` independent networks.

    Parameters
    ----------
    n_pixels : int
        Number of independent networks.
    sizes : tuple of int
        Layer widths ``(n_in, h₁, …, n_out)``.
    generator : TorchCompatibleGenerator
        The same seed gives the same weights (and the weights torch's generator gave).
    output_bias : (n_pixels, n_out) array, optional
        Initial output bias. With a ReLU on the output, a random bias leaves about half of the output
        bands of a pixel negative for every input (white spectra vary little), i.e. dead from the first
        epoch; starting from the mean training target keeps every output in the active region.
    output_weight_scale : float
        Factor on the initial output weights. With the bias at the mean target, full-size random output
        weights only add noise, and the optimiser's quickest way to remove it is to kill the last hidden
        layer (≈10% of pixels end up constant); scaling them by 0.1 avoids that (see ``OUTPUT_WEIGHT_SCALE``).

    Returns
    -------
    weights : list of (n_pixels, out_k, in_k) float32 arrays
    biases : list of (n_pixels, out_k) float32 arrays
        Uniform in ``±sqrt(6 / (in_k + out_k))``, scikit-learn's initialisation for ReLU networks.
    """
    weights: list[NDArray[np.float32]] = []
    biases: list[NDArray[np.float32]] = []
    for fan_in, fan_out in itertools.pairwise(sizes):
        bound = np.float32(math.sqrt(6.0 / (fan_in + fan_out)))
        w = generator.rand_float32((n_pixels, fan_out, fan_in))
        b = generator.rand_float32((n_pixels, fan_out))
        # the float32 arithmetic of torch's in-place `mul_(2 * bound).sub_(bound)`
        weights.append(w * np.float32(2 * float(bound)) - bound)
        biases.append(b * np.float32(2 * float(bound)) - bound)
    weights[-1] *= np.float32(output_weight_scale)
    if output_bias is not None:
        biases[-1] = np.array(output_bias, dtype=np.float32)
    return weights, biases


def forward_numpy(weights: list[NDArray[np.float32]], biases: list[NDArray[np.float32]], x: NDArray) -> NDArray:
    """Plain NumPy reference of the batched forward pass (one einsum per layer), for tests and checks.

    Shapes as in :func:`mlp_core.forward`; returns ``(n_pixels, n_out, n_samples)``.
    """
    h = np.maximum(np.einsum("poi,ni->pon", weights[0], x) + biases[0][:, :, None], 0.0)
    for w, b in zip(weights[1:], biases[1:], strict=True):
        h = np.maximum(np.einsum("poi,pin->pon", w, h) + b[:, :, None], 0.0)
    return h


def _over_chunks(run: Callable[[int], None], n_pixels: int, chunk_pixels: int, workers: int) -> None:
    """Call ``run(start)`` for every chunk start, on ``workers`` threads when there is more than one chunk."""
    starts = range(0, n_pixels, chunk_pixels)
    if workers > 1 and len(starts) > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(run, starts))
    else:
        for start in starts:
            run(start)


def predict_chunked(
    weights: list[NDArray[np.float32]],
    biases: list[NDArray[np.float32]],
    x: NDArray[np.float32],
    *,
    chunk_pixels: int = 8192,
    workers: int = 1,
) -> NDArray[np.float32]:
    """Inference over many pixels, ``chunk_pixels`` at a time so activations stay in cache.

    Parameters
    ----------
    weights, biases : lists of (n_pixels, out_k, in_k) and (n_pixels, out_k) float32 arrays
    x : (n_samples, n_in) float32 array
        Standardised features shared by all pixels.
    chunk_pixels : int
        Pixels evaluated together.
    workers : int
        Threads evaluating chunks concurrently (NumPy releases the GIL in its products).

    Returns
    -------
    (n_samples, n_pixels, n_out) float32 array
    """
    n_pixels, h1, n_in = weights[0].shape
    n_out = weights[-1].shape[1]
    out = np.empty((x.shape[0], n_pixels, n_out), dtype=np.float32)
    xt = np.ascontiguousarray(x.T, dtype=np.float32)

    def run(start: int) -> None:
        stop = min(n_pixels, start + chunk_pixels)
        n = stop - start
        h = (weights[0][start:stop].reshape(n * h1, n_in) @ xt).reshape(n, h1, x.shape[0])
        h += biases[0][start:stop, :, None]
        np.maximum(h, 0.0, out=h)
        for w, b in zip(weights[1:], biases[1:], strict=True):
            h = np.matmul(w[start:stop], h)
            h += b[start:stop, :, None]
            np.maximum(h, 0.0, out=h)
        out[:, start:stop, :] = h.transpose(2, 0, 1)

    _over_chunks(run, n_pixels, chunk_pixels, workers)
    return out


def pixel_last(
    weights: list[NDArray[np.float32]], biases: list[NDArray[np.float32]]
) -> tuple[list[NDArray[np.float32]], list[NDArray[np.float32]]]:
    """Copies of layers 2… in the pixel-last layout ``(in_k, out_k, n_pixels)`` / ``(out_k, n_pixels)``.

    For a single sample every later layer is a per-pixel matrix–vector product; in this layout it
    is ``in_k`` multiply-adds over contiguous ``(out_k, pixels)`` rows, which runs at memory speed,
    where a batched product of tiny matrices is several times slower than reading the weights.
    """
    return (
        [np.ascontiguousarray(w.transpose(2, 1, 0)) for w in weights[1:]],
        [np.ascontiguousarray(b.T) for b in biases[1:]],
    )


def predict_one(
    weights: list[NDArray[np.float32]],
    biases: list[NDArray[np.float32]],
    later: tuple[list[NDArray[np.float32]], list[NDArray[np.float32]]],
    x: NDArray[np.float32],
    *,
    chunk_pixels: int = 8192,
    workers: int = 1,
) -> NDArray[np.float32]:
    """Inference for one sample ``x (n_in,)``; same result as :func:`predict_chunked` (to rounding).

    Parameters
    ----------
    weights, biases : as in :func:`predict_chunked` (only the first layer is read)
    later : the output of :func:`pixel_last` for the same parameters
    x : (n_in,) float32 array
    chunk_pixels, workers : as in :func:`predict_chunked`

    Returns
    -------
    (1, n_pixels, n_out) float32 array
    """
    w0, b0 = weights[0], biases[0]
    n_pixels, h1, n_in = w0.shape
    wt, bt = later
    n_out = bt[-1].shape[0] if bt else h1
    out = np.empty((1, n_pixels, n_out), dtype=np.float32)
    xv = np.ascontiguousarray(x, dtype=np.float32)

    def run(start: int) -> None:
        stop = min(n_pixels, start + chunk_pixels)
        n = stop - start
        h = w0[start:stop].reshape(n * h1, n_in) @ xv
        h += b0[start:stop].reshape(-1)
        h = np.maximum(h, 0.0, out=h).reshape(n, h1).T  # (h1, n)
        for w, b in zip(wt, bt, strict=True):
            acc = b[:, start:stop].copy()
            tmp = np.empty_like(acc)
            for i in range(w.shape[0]):
                np.multiply(w[i, :, start:stop], h[i], out=tmp)
                acc += tmp
            h = np.maximum(acc, 0.0, out=acc)
        out[0, start:stop, :] = h.T

    _over_chunks(run, n_pixels, chunk_pixels, workers)
    return out
