"""Honest accuracy: reflectance of drive targets on held-out days, beside the baselines and the oracle.

* :mod:`~hyperdrive.evaluation.references` — calibrators: white models and the baselines a user would
  pick instead (static white, spectrometer ratio naive and response-weighted, oracle);
* :mod:`~hyperdrive.evaluation.targets` — per-band scores of the Spectralon and grey tiles of a drive;
* :mod:`~hyperdrive.evaluation.heldout` — leave-one-day-out over a simulated campaign.
"""

from hyperdrive.evaluation.heldout import HeldOutReport, leave_one_day_out, summarize
from hyperdrive.evaluation.references import BASELINES, FrameData, baseline_calibrators, model_calibrator, noon_capture
from hyperdrive.evaluation.targets import SCORED_TARGETS, drive_frames, score_frame, target_band_errors, target_masks

__all__ = [
    "BASELINES",
    "SCORED_TARGETS",
    "FrameData",
    "HeldOutReport",
    "baseline_calibrators",
    "drive_frames",
    "leave_one_day_out",
    "model_calibrator",
    "noon_capture",
    "score_frame",
    "summarize",
    "target_band_errors",
    "target_masks",
]
