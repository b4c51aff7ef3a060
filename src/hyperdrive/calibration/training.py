"""The streamed (x, y) view of a campaign from which every white-reference model is fitted.

* x — features of each sample's spectrum, ``Preprocessing.features`` (eqs. 3–6, 10), shared by all
  pixels of the sample: (n, n_bands) float32.
* y — the camera cube normalized and scaled to the base camera integration time,
  ``camera_counts / D_I · (t_base,I / t_I)`` (eqs. 3, 10), *including* dark (the white term of
  eq. 11 contains the dark): (n, rows, cols, bands) float32.

Subsets come from :mod:`~hyperdrive.calibration.split`; the training subset is augmented
(:mod:`~hyperdrive.calibration.augment`) unless ``augmented=False`` is asked for. Nothing holds more
than one block or one pixel tile of cubes: campaigns are ~10 GB.

Blocks are read in store order with fixed boundaries (``block`` samples of the *campaign*, whatever
the subset), so two passes with the same ``block`` over different pixel windows see the same samples
in the same groups — which is what makes tile-wise fits equal to whole-image fits.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.calibration.augment import AugmentConfig, AugmentPlan, plan_augmentation
from hyperdrive.calibration.preprocessing import Preprocessing
from hyperdrive.calibration.split import SUBSETS, SplitIndices, split_samples
from hyperdrive.errors import InputError
from hyperdrive.io.campaign import Campaign

__all__ = ["TILE_BLOCK_ROWS", "TrainingData"]

#: rows of a pixel tile's targets computed at a time (the temporaries of one block only)
TILE_BLOCK_ROWS = 64


class TrainingData:
    """Streamed training / validation / test data of one campaign.

    Parameters
    ----------
    campaign : Campaign
        An opened campaign store.
    preprocessing : Preprocessing
        Usually ``Preprocessing.from_campaign(campaign)``; a model's own preprocessing when
        evaluating it on another campaign.
    split : str or SplitIndices
        ``"random"`` (80/10/10), ``"by-day"``, ``"none"``, or explicit indices.
    augment : AugmentConfig or bool
        Augmentation of the training subset (True → paper defaults, False → none).
    seed : int
        Seeds the split (``seed``) and the augmentation (``seed + 1``).

    Examples
    --------
    >>> data = TrainingData(campaign, Preprocessing.from_campaign(campaign))  # doctest: +SKIP
    >>> for x, y in data.sample_blocks("train", block=32):  # doctest: +SKIP
    ...     pass
    """

    def __init__(
        self,
        campaign: Campaign,
        preprocessing: Preprocessing,
        *,
        split: str | SplitIndices = "random",
        augment: AugmentConfig | bool = True,
        seed: int = 0,
    ) -> None:
        if campaign.cube_shape != preprocessing.cube_shape:
            raise InputError(
                f"campaign cubes are {campaign.cube_shape} but the preprocessing expects {preprocessing.cube_shape}; "
                "use a model trained for this camera"
            )
        if campaign.dataset.sizes["spectral_pixel"] != preprocessing.n_pixels:
            raise InputError(
                f"campaign spectra have {campaign.dataset.sizes['spectral_pixel']} pixels, "
                f"the preprocessing expects {preprocessing.n_pixels}"
            )
        self.campaign = campaign
        self.preprocessing = preprocessing
        self.seed = int(seed)
        n = campaign.n_samples
        self.split = (
            split if isinstance(split, SplitIndices) else split_samples(campaign.time_ns, kind=split, seed=seed)
        )
        for name in SUBSETS:
            idx = self.split.subset(name)
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                raise InputError(f"{name} indices fall outside the campaign's {n} samples; is this the right campaign?")
        if isinstance(augment, bool):
            augment = AugmentConfig(enabled=augment)
        self.augment = augment
        from hyperdrive.calibration.preprocessing import campaign_sample_temperatures

        spec = campaign.load_small("spectrometer_counts")
        t_spec = campaign.load_small("spectrometer_integration_time_ms")
        spec_temp = campaign_sample_temperatures(campaign, "spectrometer")
        self._x = preprocessing.features(spec, t_spec, spec_temp)
        t_cam = np.asarray(campaign.load_small("camera_integration_time_ms"), dtype=np.float64)
        self._y_scale = (preprocessing.camera_base_integration_time_ms / t_cam).astype(np.float32)
        # with a dark model the targets lose each sample's own dark and carry the reference dark instead
        self._dark_k = preprocessing.camera_dark_scales(t_cam, campaign_sample_temperatures(campaign, "camera"))
        self._plan: AugmentPlan = plan_augmentation(
            self.split.train.size, preprocessing.n_bands, config=augment, seed=self.seed + 1
        )

    # -- bookkeeping --------------------------------------------------------------------------------
    def _check(self, subset: str) -> None:
        if subset not in SUBSETS:
            raise InputError(f"unknown subset {subset!r}; choose one of {', '.join(SUBSETS)}")

    def _is_augmented(self, subset: str, augmented: bool) -> bool:
        return subset == "train" and augmented and self.augment.enabled

    def indices(self, subset: str) -> NDArray[np.int64]:
        """Campaign sample indices of ``subset`` (sorted, before replication)."""
        self._check(subset)
        return self.split.subset(subset)

    def n_samples(self, subset: str, *, augmented: bool = True) -> int:
        """Rows that :meth:`features` / :meth:`sample_blocks` yield for ``subset``."""
        n = self.indices(subset).size
        return n * self._plan.replicas if self._is_augmented(subset, augmented) else n

    @property
    def cube_shape(self) -> tuple[int, int, int]:
        """(rows, cols, bands)."""
        return self.preprocessing.cube_shape

    def describe(self) -> dict[str, Any]:
        """JSON-able record of split and augmentation (stored in the model config)."""
        return {"split": self.split.to_dict(), "augment": self.augment.to_dict(), "seed": self.seed}

    # -- data ---------------------------------------------------------------------------------------
    def features(self, subset: str, *, augmented: bool = True) -> NDArray[np.float32]:
        """Features of ``subset``: (n, n_bands) float32 (augmented rows for ``"train"``)."""
        idx = self.indices(subset)
        x = self._x[idx]
        if self._is_augmented(subset, augmented):
            rows = np.arange(self._plan.source.size)
            return self._plan.apply_input(x[self._plan.source], rows)
        return x.copy()

    def _targets(
        self,
        counts: NDArray[Any],
        sample_idx: NDArray[np.int64],
        rows: slice = slice(None),
        cols: slice = slice(None),
    ) -> NDArray[np.float32]:
        pre = self.preprocessing
        d_i = np.float32(pre.camera_saturation_count)
        y = counts.astype(np.float32)
        if pre.camera_dark is not None:
            bias = pre.camera_dark.bias_counts[rows, cols]
            current = pre.camera_dark.current_counts_per_ms[rows, cols]
            k = self._dark_k[sample_idx].astype(np.float32)
            y -= bias
            y -= current[None] * k[:, None, None, None]
        y /= d_i
        y *= self._y_scale[sample_idx][:, None, None, None]
        if pre.camera_dark is not None:
            y += pre.camera_dark_norm[rows, cols]
        return y

    def dark_correction(
        self, subset: str, *, augmented: bool = True
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
        """Per-row terms of the dark-model targets ``y = counts·g − g·(bias + k·current) + d_ref``.

        Returns ``(g (n, bands), g·k (n, bands), f (n, bands))`` for the rows :meth:`gains` describes (f the
        augmentation's output factor, which also scales ``d_ref``), or None without a camera dark model
        (then ``y = counts · g`` exactly).
        """
        if self.preprocessing.camera_dark is None:
            return None
        g = self.gains(subset, augmented=augmented)
        idx = self.indices(subset)
        k = self._dark_k[idx]
        f = np.ones(g.shape)
        if self._is_augmented(subset, augmented):
            k = k[self._plan.source]
            f = self._plan.output_factor.astype(np.float64)
        return g, g * k[:, None], f

    def _select(
        self, subset: str, augmented: bool, lo: int, hi: int
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64] | None]:
        """Subset samples in [lo, hi): (campaign indices, local rows to take, augmented rows or None)."""
        idx = self.indices(subset)
        a, b = np.searchsorted(idx, [lo, hi])
        chosen = idx[a:b]
        if not self._is_augmented(subset, augmented):
            return chosen, chosen - lo, None
        r = self._plan.replicas
        aug_rows = np.arange(a * r, b * r, dtype=np.int64)
        return chosen, chosen[self._plan.source[aug_rows] - a] - lo, aug_rows

    def sample_blocks(
        self,
        subset: str,
        block: int = 32,
        *,
        augmented: bool = True,
        rows: slice = slice(None),
        cols: slice = slice(None),
    ) -> Iterator[tuple[NDArray[np.float32], NDArray[np.float32]]]:
        """Stream ``(x (n, n_bands), y (n, rows, cols, bands))`` blocks of ``subset`` in sample order.

        Parameters
        ----------
        subset : str
            ``"train"``, ``"val"`` or ``"test"``.
        block : int
            Campaign samples read per step (block boundaries do not depend on the subset or window).
        augmented : bool
            Apply the training augmentation (only affects ``"train"``).
        rows, cols : slice
            Pixel window (default: the whole cube).
        """
        self._check(subset)
        if block < 1:
            raise InputError(f"block must be ≥ 1, got {block}")
        var = self.campaign.dataset["camera_counts"]
        n = self.campaign.n_samples
        for lo in range(0, n, block):
            hi = min(lo + block, n)
            chosen, local, aug_rows = self._select(subset, augmented, lo, hi)
            if chosen.size == 0:
                continue
            counts = np.asarray(var.isel(sample=slice(lo, hi), row=rows, col=cols).values)
            sample_idx = chosen if aug_rows is None else local + lo
            y = self._targets(counts[local], sample_idx, rows, cols)
            x = self._x[sample_idx]
            if aug_rows is not None:
                x = self._plan.apply_input(x, aug_rows)
                y = self._plan.apply_output(y, aug_rows)
            yield x, y

    def gains(self, subset: str, *, augmented: bool = True) -> NDArray[np.float64]:
        """Per-row, per-band factor g with ``y = counts · g`` (before float32 rounding): (n, bands) float64.

        ``g = t_base,I / t_I / D_I`` times the augmentation output factor of the row.
        """
        idx = self.indices(subset)
        base = self._y_scale[idx].astype(np.float64) / self.preprocessing.camera_saturation_count
        if not self._is_augmented(subset, augmented):
            return np.repeat(base[:, None], self.preprocessing.n_bands, axis=1)
        return base[self._plan.source][:, None] * self._plan.output_factor.astype(np.float64)

    def count_blocks(
        self,
        subset: str,
        block: int = 32,
        *,
        augmented: bool = True,
        rows: slice = slice(None),
        cols: slice = slice(None),
    ) -> Iterator[tuple[NDArray[np.float32], NDArray[Any], NDArray[np.float64]]]:
        """Like :meth:`sample_blocks` but yield raw ``(x, counts, gain)`` with ``y = counts · gain[:, None, None, :]``.

        ``counts`` are the integer camera counts (uint16) of each row (replicated for augmented rows).
        Used by exact, order-independent accumulations (MLR).
        """
        self._check(subset)
        if block < 1:
            raise InputError(f"block must be ≥ 1, got {block}")
        gains = self.gains(subset, augmented=augmented)
        var = self.campaign.dataset["camera_counts"]
        n = self.campaign.n_samples
        pos = 0
        for lo in range(0, n, block):
            hi = min(lo + block, n)
            chosen, local, aug_rows = self._select(subset, augmented, lo, hi)
            if chosen.size == 0:
                continue
            counts = np.asarray(var.isel(sample=slice(lo, hi), row=rows, col=cols).values)[local]
            x = self._x[local + lo]
            if aug_rows is not None:
                x = self._plan.apply_input(x, aug_rows)
            yield x, counts, gains[pos : pos + local.size]
            pos += local.size

    def indexed_blocks(
        self, subset: str, block: int = 32
    ) -> Iterator[tuple[NDArray[np.int64], NDArray[np.float32], NDArray[np.float32]]]:
        """Stream ``(sample_indices, x, y)`` of ``subset`` without augmentation (for evaluation)."""
        self._check(subset)
        if block < 1:
            raise InputError(f"block must be ≥ 1, got {block}")
        var = self.campaign.dataset["camera_counts"]
        n = self.campaign.n_samples
        idx = self.indices(subset)
        for lo in range(0, n, block):
            hi = min(lo + block, n)
            a, b = np.searchsorted(idx, [lo, hi])
            chosen = idx[a:b]
            if chosen.size == 0:
                continue
            counts = np.asarray(var.isel(sample=slice(lo, hi)).values)[chosen - lo]
            yield chosen, self._x[chosen], self._targets(counts, chosen)

    def target_scale(self, sample_indices: NDArray[np.int64]) -> NDArray[np.float32]:
        """``t_base,I / t_I`` of the given samples (eq. 10), times their :meth:`scale_targets` factor."""
        return self._y_scale[sample_indices]

    def to_whole_sky(self, panel_sky_view: float | None) -> None:
        """Bring features and targets to a white under the whole sky, as training does.

        With a :attr:`~hyperdrive.calibration.attitude.TileCorrection.whole_sky` tile correction in the
        preprocessing, every (level) campaign reading gets its whole-sky factor (:meth:`scale_features`);
        with ``panel_sky_view`` [0–1], every target the panel's (:mod:`~hyperdrive.calibration.panel`,
        :meth:`scale_targets`). Call once.
        """
        from hyperdrive.calibration.panel import campaign_panel_factors

        c, pre = self.campaign, self.preprocessing
        tile = pre.tile_correction
        if tile is not None and tile.whole_sky:  # the tile is a level white of its own sky view
            self.scale_features(campaign_panel_factors(c, pre, tile.sky_view, tile=tile))
        if panel_sky_view is not None:
            self.scale_targets(campaign_panel_factors(c, pre, panel_sky_view, tile=tile, fit_samples=self.split.train))

    def scale_features(self, factor: NDArray[np.floating[Any]]) -> None:
        """Multiply every sample's features by ``factor`` (n_campaign_samples,) [unitless].

        Features are linear in the dark-corrected spectrum, so this is the spectrum above dark scaled:
        used to bring the tile's readings to the whole sky (:meth:`~hyperdrive.calibration.attitude.
        TileCorrection.whole_sky_factors`).
        """
        f = np.asarray(factor, dtype=np.float64)
        if f.shape != (self._x.shape[0],) or not np.all(np.isfinite(f) & (f > 0)):
            raise InputError(f"feature factors must be ({self._x.shape[0]},) finite and > 0, got shape {f.shape}")
        self._x = (self._x.astype(np.float64) * f[:, None]).astype(np.float32)

    def scale_targets(self, factor: NDArray[np.floating[Any]]) -> None:
        """Multiply every sample's target signal above dark by ``factor`` (n_campaign_samples,) [unitless].

        Used for the white panel's whole-sky factor (:mod:`~hyperdrive.calibration.panel`); the dark
        the targets carry is not scaled.
        """
        f = np.asarray(factor, dtype=np.float64)
        if f.shape != self._y_scale.shape or not np.all(np.isfinite(f) & (f > 0)):
            raise InputError(f"target factors must be {self._y_scale.shape} finite and > 0, got shape {f.shape}")
        self._y_scale = (self._y_scale.astype(np.float64) * f).astype(np.float32)

    def pixel_tiles(
        self, subset: str, tile_rows: int = 64, tile_cols: int = 64, *, augmented: bool = True
    ) -> Iterator[tuple[slice, slice, NDArray[np.float32], NDArray[np.float32]]]:
        """Stream ``(row_slice, col_slice, x (n, n_bands), y (n, tile_rows, tile_cols, bands))`` tiles.

        Every tile holds all samples of ``subset`` for its pixels: its targets are one float32 array
        (4 bytes × n × tile × bands) filled :data:`TILE_BLOCK_ROWS` rows at a time from the tile's
        stored counts (2 bytes per distinct sample), with no full-size temporary; callers size the
        tile to bound memory. The generator drops its reference to a tile when asked for the next.
        """
        self._check(subset)
        if tile_rows < 1 or tile_cols < 1:
            raise InputError(f"tile size must be ≥ 1, got {tile_rows}×{tile_cols}")
        idx = self.indices(subset)
        if idx.size == 0:
            return
        x = self.features(subset, augmented=augmented)
        aug = self._is_augmented(subset, augmented)
        src = idx[self._plan.source] if aug else idx
        all_rows = np.arange(src.size)
        var = self.campaign.dataset["camera_counts"]
        n_rows, n_cols, _ = self.cube_shape
        for r0 in range(0, n_rows, tile_rows):
            for c0 in range(0, n_cols, tile_cols):
                rs, cs = slice(r0, min(r0 + tile_rows, n_rows)), slice(c0, min(c0 + tile_cols, n_cols))
                counts = np.asarray(var.isel(sample=idx, row=rs, col=cs).values)
                pos = np.searchsorted(idx, src)
                y = np.empty((src.size, *counts.shape[1:]), np.float32)
                for a in range(0, src.size, TILE_BLOCK_ROWS):
                    b = min(a + TILE_BLOCK_ROWS, src.size)
                    part = self._targets(counts[pos[a:b]], src[a:b], rs, cs)
                    y[a:b] = self._plan.apply_output(part, all_rows[a:b]) if aug else part
                del counts
                yield rs, cs, x, y
                del y
