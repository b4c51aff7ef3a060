"""Evaluate a white-reference model on a campaign (paper Table III), streaming.

The held-out samples are those the model was trained without: ``model.config["split"]`` holds the
split kind, seed and indices recorded at training time. Errors are computed against the noisy
held-out cubes (normalized as in :mod:`~hyperdrive.calibration.training`) and, when the campaign
carries simulation ground truth, also against the noise-free expected white
``expected_white_counts / D_I · t_base,I / t_I``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.calibration.metrics import (
    ErrorAccumulator,
    ErrorSummary,
    PixelErrors,
    inference_seconds,
    radial_profile,
)
from hyperdrive.calibration.models.base import WhiteModel
from hyperdrive.calibration.split import SplitIndices, split_samples
from hyperdrive.calibration.training import TrainingData
from hyperdrive.errors import InputError
from hyperdrive.io.campaign import Campaign, expected_white_counts

__all__ = ["SUBSETS", "EvaluationResult", "evaluate_white_model"]

#: subsets accepted by :func:`evaluate_white_model` ("all": every sample of the campaign)
SUBSETS = ("train", "val", "test", "all")


@dataclass(frozen=True)
class EvaluationResult:
    """Table III numbers of one model on one campaign subset.

    Attributes
    ----------
    kind, camera, spectrometer : str
        Model kind and device names.
    subset : str
        Evaluated subset; ``n_samples`` samples.
    noisy : ErrorSummary
        Errors against the recorded (noisy) cubes [normalized counts², normalized counts, rad].
    truth : ErrorSummary or None
        Errors against the noise-free expected white (simulated campaigns only).
    size_bytes_per_pixel : float
        Stored parameter bytes per pixel [bytes].
    inference_seconds : float
        Median time of one ``predict`` (one white reference) [s], measured on this machine.
    radial_edges, radial_mse, radial_sam : list of float
        Ring edges [normalized distance] and the mean MSE / SAM per ring (noisy targets).
    maps : PixelErrors
        Error maps (row, col) against the noisy targets (not part of :meth:`to_dict`).
    truth_maps : PixelErrors or None
    """

    kind: str
    camera: str
    spectrometer: str
    subset: str
    n_samples: int
    noisy: ErrorSummary
    truth: ErrorSummary | None
    size_bytes_per_pixel: float
    inference_seconds: float
    radial_edges: list[float]
    radial_mse: list[float | None]
    radial_sam: list[float | None]
    maps: PixelErrors = field(repr=False)
    truth_maps: PixelErrors | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (NaN → None; maps left out)."""
        return {
            "kind": self.kind,
            "camera": self.camera,
            "spectrometer": self.spectrometer,
            "subset": self.subset,
            "n_samples": self.n_samples,
            "noisy": self.noisy.to_dict(),
            "truth": None if self.truth is None else self.truth.to_dict(),
            "size_bytes_per_pixel": self.size_bytes_per_pixel,
            "inference_seconds": self.inference_seconds,
            "radial_edges": self.radial_edges,
            "radial_mse": self.radial_mse,
            "radial_sam": self.radial_sam,
        }


def _split_of(model: WhiteModel, campaign: Campaign, subset: str) -> SplitIndices:
    if subset == "all":
        return split_samples(campaign.time_ns, kind="none")
    stored = model.config.get("split")
    if not isinstance(stored, dict):
        raise InputError(
            f"the {model.kind} model records no training split, so its held-out samples are unknown; "
            "evaluate with subset='all' (CLI: --subset all)"
        )
    trained_on = model.config.get("n_campaign_samples")
    if trained_on is not None and int(trained_on) != campaign.n_samples:
        raise InputError(
            f"the model was trained on a campaign of {trained_on} samples, this one has {campaign.n_samples}; "
            "evaluate a different campaign with subset='all' (CLI: --subset all)"
        )
    return SplitIndices.from_dict(stored)


def _nan_list(values: NDArray[np.float64]) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in values]


def evaluate_white_model(
    model: WhiteModel, campaign: Campaign, *, subset: str = "test", block: int = 16, n_bins: int = 10
) -> EvaluationResult:
    """Table III metrics of ``model`` on a subset of ``campaign`` (streamed).

    Parameters
    ----------
    model : WhiteModel
        A trained model (its preprocessing is applied to the campaign's spectra).
    campaign : Campaign
        The campaign (the training campaign for ``"train"``/``"val"``/``"test"``).
    subset : str
        ``"test"`` (held out at training time), ``"val"``, ``"train"`` or ``"all"``.
    block : int
        Samples per streamed block.
    n_bins : int
        Rings of the radial profile.

    Returns
    -------
    EvaluationResult
    """
    if subset not in SUBSETS:
        raise InputError(f"unknown subset {subset!r}; choose one of {', '.join(SUBSETS)}")
    split = _split_of(model, campaign, subset)
    data = TrainingData(campaign, model.preprocessing, split=split, augment=False)
    data.to_whole_sky(model.config.get("panel_sky_view"))  # what the model was trained to predict
    name = "test" if subset == "all" else subset
    if data.n_samples(name) == 0:
        raise InputError(f"subset {subset!r} of this campaign is empty; choose another subset")
    noisy = ErrorAccumulator(model.cube_shape)
    truth = ErrorAccumulator(model.cube_shape) if campaign.has_truth else None
    d_i = np.float32(model.preprocessing.camera_saturation_count)
    for idx, x, y in data.indexed_blocks(name, block):
        pred = model.predict_features(x)
        noisy.update(pred, y)
        if truth is not None:
            expected = expected_white_counts(campaign, idx) / d_i
            expected *= data.target_scale(idx)[:, None, None, None]
            truth.update(pred, expected)
    maps = noisy.result()
    truth_maps = truth.result() if truth is not None else None
    edges, radial_mse = radial_profile(maps.mse, n_bins=n_bins)
    _, radial_sam = radial_profile(maps.sam, n_bins=n_bins)
    return EvaluationResult(
        kind=model.kind,
        camera=model.preprocessing.camera,
        spectrometer=model.preprocessing.spectrometer,
        subset=subset,
        n_samples=maps.n_samples,
        noisy=maps.summary(),
        truth=None if truth_maps is None else truth_maps.summary(),
        size_bytes_per_pixel=model.size_bytes_per_pixel(),
        inference_seconds=inference_seconds(model),
        radial_edges=[float(e) for e in edges],
        radial_mse=_nan_list(radial_mse),
        radial_sam=_nan_list(radial_sam),
        maps=maps,
        truth_maps=truth_maps,
    )
