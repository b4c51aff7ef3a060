"""Training-data augmentation, seeded: a physically consistent default and the paper's.

Two modes (:data:`AUGMENT_MODES`):

``"common"`` (default, ours)
    Each replica scales input and output by the *same* factor ``1 + U(−scale, scale)``: brighter or
    dimmer light scales the spectrometer reading and the white cube alike, so the replicas stay on
    the true mapping. No band is zeroed. The paper's independent scales and zeroing create samples that
    no illumination can produce; measured on held-out days they double MLR's error (9.9 → 20.9 %
    VNIR, issue 10).
``"paper"``
    The paper's (Sec. "Data Augmentation & Processing"), described below.

In ``"paper"`` mode every training sample is replicated ``replicas`` (3) times. Each replica gets

* an input scale ``1 + U(−scale, scale)`` and, drawn independently, an output scale
  ``1 + U(−scale, scale)`` (the paper prints U(−0.1, 1.0); its text says ±10 %, so U(−0.1, 0.1));
* a band mask: each band index is zeroed with probability ``zero_probability`` (0.1), the *same*
  indices in the input (mapped spectrometer bands) and the output (camera bands), since input and
  output are paired band by band;
* and values are clipped at ≥ 0.

The factors are per *sample* (one scale per replica, one mask per replica), and the same factors
apply to every pixel of that sample's cube. This keeps the input features shared by all pixels,
which is what lets MLR fit all pixels from one XᵀX and the MLP batch every pixel of a tile.

Replicas are ordered sample-major: augmented row ``replicas·i + k`` is replica ``k`` of the i-th
training sample, so the augmented set streams in the store's sample order.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from hyperdrive.errors import InputError

__all__ = ["AUGMENT_MODES", "AugmentConfig", "AugmentPlan", "plan_augmentation"]

#: augmentation modes: one common input/output scale (default), or the paper's independent scales + zeroing
AUGMENT_MODES = ("common", "paper")


@dataclass(frozen=True)
class AugmentConfig:
    """Augmentation settings (paper defaults).

    Attributes
    ----------
    enabled : bool
        Off → the training subset is used as is.
    replicas : int
        Copies of each sample (≥ 1).
    scale : float
        Half-width of the uniform scale noise [fraction], in [0, 1).
    zero_probability : float
        Probability that a band index is zeroed in a replica, in [0, 1) (``"paper"`` mode only).
    mode : {"common", "paper"}
        :data:`AUGMENT_MODES`.
    """

    enabled: bool = True
    replicas: int = 3
    scale: float = 0.1
    zero_probability: float = 0.1
    mode: str = "common"

    def __post_init__(self) -> None:
        if self.mode not in AUGMENT_MODES:
            raise InputError(f"unknown augmentation mode {self.mode!r}; choose one of {', '.join(AUGMENT_MODES)}")
        if self.replicas < 1:
            raise InputError(f"augmentation replicas must be ≥ 1, got {self.replicas}")
        if not 0.0 <= self.scale < 1.0:
            raise InputError(f"augmentation scale must be in [0, 1), got {self.scale}")
        if not 0.0 <= self.zero_probability < 1.0:
            raise InputError(f"augmentation zero_probability must be in [0, 1), got {self.zero_probability}")

    def to_dict(self) -> dict[str, object]:
        """JSON-able form."""
        return asdict(self)


@dataclass(frozen=True)
class AugmentPlan:
    """Per-replica factors for a subset of ``n`` samples.

    Attributes
    ----------
    source : (n_aug,) ndarray of int64
        Position (within the subset) of the sample each augmented row copies.
    input_factor : (n_aug, n_bands) ndarray of float32
        Multiplier of the features (scale × mask).
    output_factor : (n_aug, n_bands) ndarray of float32
        Multiplier of every pixel's spectrum (scale × mask).
    replicas : int
        Augmented rows per source sample.
    """

    source: NDArray[np.int64]
    input_factor: NDArray[np.float32]
    output_factor: NDArray[np.float32]
    replicas: int = 1

    def apply_input(self, x: NDArray[np.floating], rows: NDArray[np.int64] | slice) -> NDArray[np.float32]:
        """``clip(x · input_factor[rows], 0)`` for already replicated features ``x`` (n, n_bands)."""
        return np.maximum(x.astype(np.float32, copy=False) * self.input_factor[rows], np.float32(0.0))

    def apply_output(self, y: NDArray[np.floating], rows: NDArray[np.int64] | slice) -> NDArray[np.float32]:
        """``clip(y · output_factor[rows], 0)`` for replicated cubes ``y`` (n, rows, cols, bands)."""
        f = self.output_factor[rows][:, None, None, :]
        return np.maximum(y.astype(np.float32, copy=False) * f, np.float32(0.0))


def plan_augmentation(n_samples: int, n_bands: int, *, config: AugmentConfig, seed: int) -> AugmentPlan:
    """Draw the augmentation factors for ``n_samples`` training samples.

    Parameters
    ----------
    n_samples : int
        Samples in the training subset.
    n_bands : int
        Bands of input and output (they are paired by eqs. 4–5).
    config : AugmentConfig
        Settings; when ``config.enabled`` is False the plan is the identity (one replica, factor 1).
    seed : int
        Seed of ``numpy.random.default_rng``; same seed → identical factors.

    Returns
    -------
    AugmentPlan
    """
    if n_samples < 0 or n_bands < 1:
        raise InputError(f"need n_samples ≥ 0 and n_bands ≥ 1, got {n_samples}, {n_bands}")
    if not config.enabled:
        ones = np.ones((n_samples, n_bands), dtype=np.float32)
        return AugmentPlan(np.arange(n_samples, dtype=np.int64), ones, ones.copy())
    rng = np.random.default_rng(seed)
    n_aug = n_samples * config.replicas
    source = np.repeat(np.arange(n_samples, dtype=np.int64), config.replicas)
    scale_in = 1.0 + rng.uniform(-config.scale, config.scale, size=(n_aug, 1))
    if config.mode == "common":
        scale_out = scale_in
        keep = np.ones((n_aug, n_bands))
    else:
        scale_out = 1.0 + rng.uniform(-config.scale, config.scale, size=(n_aug, 1))
        keep = (rng.random((n_aug, n_bands)) >= config.zero_probability).astype(np.float64)
    return AugmentPlan(
        source,
        (scale_in * keep).astype(np.float32),
        (scale_out * keep).astype(np.float32),
        config.replicas,
    )
