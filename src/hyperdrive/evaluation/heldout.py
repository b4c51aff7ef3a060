"""Leave-one-day-out: reflectance of drive targets on days the models never saw, beside the baselines.

For every held-out campaign day d:

1. each white model trains on the campaign samples of the other days (one of them validates,
   :func:`~hyperdrive.calibration.split.leave_day_out`);
2. a drive is simulated on day d (same atmosphere, its own clouds), ``frames`` frames spread from
   07:30 to 17:00 so the sun and the clouds change;
3. every frame is calibrated by every model and every baseline
   (:mod:`~hyperdrive.evaluation.references`), and the Spectralon and grey tiles are scored per band
   against the simulator's true reflectance (:mod:`~hyperdrive.evaluation.targets`).

The report's headline is the mean absolute per-band error of the scored targets over all frames of
all held-out days; per band, per day, and flatness follow.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hyperdrive._util import progress
from hyperdrive.errors import ConfigurationError
from hyperdrive.evaluation.references import BASELINES, baseline_calibrators, model_calibrator, noon_capture
from hyperdrive.evaluation.targets import drive_frames, score_frame

__all__ = ["DEFAULT_FRAMES", "DRIVE_HOURS", "HeldOutReport", "leave_one_day_out", "summarize"]

#: drive frames per held-out day: with 12, one or two frames of tilted targets under a low sun decide a
#: day's ranking (the oracle itself loses to the ratio baseline on a day); 48 rank the methods per day
DEFAULT_FRAMES = 48
#: local clock time of the first and the last drive frame of a held-out day [h]
DRIVE_HOURS = (7.5, 17.0)
CAMERAS = ("vnir", "swir")
#: a frame passes when every band of every scored target is within this absolute relative error
FRAME_BAND_TOLERANCE = 0.02


@dataclass
class HeldOutReport:
    """Rows of scores and their summary.

    Attributes
    ----------
    rows : list of dict
        One per (day, frame, camera, method, target): ``abs_rel_error`` per band [fraction], their mean
        and max, ``mean_rel_error`` (signed mean over bands: positive reads high), ``flatness``, ``hour`` [h],
        ``cloud_optical_depth``.
    days : dict
        Held-out day key → its weather name and the number of training samples.
    band_wavelength_nm : dict camera → list of float [nm]
    methods : list of str
        Models, then baselines.
    """

    rows: list[dict[str, Any]]
    days: dict[str, dict[str, Any]]
    band_wavelength_nm: dict[str, list[float]]
    methods: list[str]
    summary: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (the summary included)."""
        return {
            "days": self.days,
            "band_wavelength_nm": self.band_wavelength_nm,
            "methods": self.methods,
            "summary": self.summary or summarize(self.rows, self.methods),
            "rows": self.rows,
        }


def summarize(rows: list[dict[str, Any]], methods: list[str]) -> dict[str, Any]:
    """Per camera and method: mean / median absolute per-band error [fraction], per band and per day.

    ``frames_all_bands_within_2pct`` is the share of frames whose every band of every scored target is
    within :data:`FRAME_BAND_TOLERANCE`. ``vs_oracle_mean`` and ``per_day_vs_oracle`` are the mean of
    ``abs_error_vs_oracle`` (the white reference's own error, :func:`~hyperdrive.evaluation.targets.score_frame`)
    where the rows have it; ``per_day_wins_vs`` counts, per other method, the days on which this one's
    mean error is lower (against the truth, and against the oracle).
    """
    out: dict[str, Any] = {}
    for cam in CAMERAS:
        per: dict[str, Any] = {}
        for m in methods:
            sel = [r for r in rows if r["camera"] == cam and r["method"] == m]
            if not sel:
                continue
            errs = np.array([r["abs_rel_error"] for r in sel], dtype=np.float64)
            days = sorted({r["day"] for r in sel})
            frames = sorted({(r["day"], r["frame"]) for r in sel})
            ok = [all(max(r["abs_rel_error"]) <= FRAME_BAND_TOLERANCE for r in sel if (r["day"], r["frame"]) == f)
                  for f in frames]  # fmt: skip
            per[m] = {
                "mean": float(np.nanmean(errs)),
                "median": float(np.nanmedian(errs)),
                "per_band_mean": [float(v) for v in np.nanmean(errs, axis=0)],
                "per_day_mean": {
                    d: float(np.nanmean([r["abs_rel_error"] for r in sel if r["day"] == d])) for d in days
                },
                "flatness_median": float(np.nanmedian([r["flatness"] for r in sel])),
                **_vs_oracle(sel, days),
                "frames_all_bands_within_2pct": float(np.mean(ok)) if ok else None,
                "n_rows": len(sel),
            }
        for m, v in per.items():
            v["per_day_wins_vs"] = {
                other: {
                    "truth": sum(v["per_day_mean"][d] < w["per_day_mean"].get(d, np.inf) for d in v["per_day_mean"]),
                    "oracle": sum(
                        v.get("per_day_vs_oracle", {}).get(d, np.inf) < w.get("per_day_vs_oracle", {}).get(d, np.inf)
                        for d in v["per_day_mean"]
                    ),
                    "days": len(v["per_day_mean"]),
                }
                for other, w in per.items()
                if other not in (m, "oracle")
            }
        out[cam] = per
    return out


def _vs_oracle(sel: list[dict[str, Any]], days: list[str]) -> dict[str, Any]:
    """Mean error against the oracle, overall and per day (rows scored beside an oracle only)."""
    have = [r for r in sel if "abs_error_vs_oracle" in r]
    if not have:
        return {}
    return {
        "vs_oracle_mean": float(np.nanmean([r["abs_error_vs_oracle"] for r in have])),
        "per_day_vs_oracle": {
            d: float(np.nanmean([r["abs_error_vs_oracle"] for r in have if r["day"] == d]))
            for d in days
            if any(r["day"] == d for r in have)
        },
    }


#: suffix of a model scored without the attitude correction
NO_IMU = "-no-imu"


def leave_one_day_out(
    out: str | Path,
    *,
    preset: str = "demo",
    seed: int = 0,
    methods: tuple[str, ...] = ("mlr", "lowrank", "physical"),
    frames: int = DEFAULT_FRAMES,
    held_out: tuple[str, ...] | None = None,
    campaigns: dict[str, str | Path] | None = None,
    method_options: dict[str, dict[str, Any]] | None = None,
    device: str = "cpu",
    drive_options: dict[str, Any] | None = None,
    imu: bool = True,
    show_progress: bool = True,
) -> HeldOutReport:
    """Score every white model and baseline on drives of days held out of training.

    Parameters
    ----------
    out : str or Path
        Output folder: ``campaigns/`` (unless given), ``drives/<day>/`` and ``heldout.json``.
    preset : str
        Simulation preset (``tiny``, ``demo``, ``paper``).
    seed : int
        Seeds campaigns, trainings and drives.
    methods : tuple of str
        White models (:data:`~hyperdrive.calibration.models.WHITE_MODELS` names).
    frames : int
        Drive frames per held-out day, from 07:30 to 17:00 local time (:data:`DEFAULT_FRAMES`).
    held_out : tuple of str, optional
        Day keys to hold out (default: every campaign day).
    campaigns : dict camera → path, optional
        Existing simulated campaign stores of the same days (``vnir`` and ``swir``).
    method_options : dict method → dict, optional
        Extra options per method (e.g. ``{"mlp": {"max_epochs": 60}}``).
    device : {"cpu", "cuda"}
        Where MLPs train.
    drive_options : dict, optional
        Extra physical settings of the drives (:func:`~hyperdrive.simulation.drive.simulate_drive`
        keywords, e.g. ``attitude_std_deg``).
    imu : bool
        Correct each model's spectrum for the robot's recorded attitude
        (the model's :attr:`~hyperdrive.calibration.preprocessing.Preprocessing.tile_correction`, fitted on
        the training days) and also score the model without it, as ``<method>-no-imu``.
    show_progress : bool
        Progress on stderr.

    Returns
    -------
    HeldOutReport
        Also written to ``out/heldout.json``.
    """
    from hyperdrive.calibration.models import WHITE_MODELS, train_white_model
    from hyperdrive.calibration.preprocessing import Preprocessing
    from hyperdrive.calibration.split import day_number, leave_day_out
    from hyperdrive.io.campaign import open_campaign
    from hyperdrive.simulation.campaign import campaign_days, simulate_campaign
    from hyperdrive.simulation.drive import simulate_drive

    for m in methods:
        if m not in WHITE_MODELS:
            raise ConfigurationError(f"unknown white model {m!r}; choose from {', '.join(WHITE_MODELS)}")
    if int(frames) != frames or frames < 1:
        raise ConfigurationError(f"frames must be a positive integer, got {frames!r}")
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for k, cam in enumerate(CAMERAS):
        given = (campaigns or {}).get(cam)
        paths[cam] = Path(given) if given is not None else simulate_campaign(
            root / "campaigns" / f"{cam}.zarr", camera=cam, preset=preset, seed=seed + k, overwrite=True,
            show_progress=show_progress,
        )  # fmt: skip
    opened = {c: open_campaign(p) for c, p in paths.items()}
    days = campaign_days(opened["vnir"])
    keys = list(days) if held_out is None else list(held_out)
    unknown = [k for k in keys if k not in days]
    if unknown:
        raise ConfigurationError(f"unknown held-out day(s) {', '.join(unknown)}; the campaign has {', '.join(days)}")
    options = method_options or {}
    rows: list[dict[str, Any]] = []
    day_info: dict[str, dict[str, Any]] = {}
    for key in progress(keys, total=len(keys), description="leave one day out", enabled=show_progress):
        day = days[key]
        calibrators: dict[str, dict[str, Any]] = {}
        for cam in CAMERAS:
            c = opened[cam]
            split = leave_day_out(c.time_ns, day_number(day.date), seed=seed)
            cal: dict[str, Any] = {}
            for m in methods:
                model = train_white_model(
                    c, m, split=split, seed=seed, device=device, show_progress=False, **options.get(m, {})
                )
                tile = model.preprocessing.tile_correction
                cal[m] = model_calibrator(model, use_attitude=imu)
                if imu and tile is not None:
                    cal[f"{m}{NO_IMU}"] = model_calibrator(model, use_attitude=False)
            pre = Preprocessing.from_campaign(c)
            weighted = Preprocessing.from_campaign(c, features="response")
            capture = noon_capture(c, split.train)
            cal.update(baseline_calibrators(pre, capture, weighted))
            calibrators[cam] = cal
            day_info.setdefault(key, {"weather": day.weather.name})[f"{cam}_train_samples"] = int(split.train.size)
            day_info[key][f"{cam}_static_white_sample"] = capture.sample
        drive = simulate_drive(
            root / "drives" / key, frames=frames, preset=preset, seed=seed + zlib.crc32(key.encode()) % 10_000,
            start_time=int(day.time_ns(DRIVE_HOURS[0])), day=day, overwrite=True, show_progress=False,
            frame_interval_s=3600.0 * (DRIVE_HOURS[1] - DRIVE_HOURS[0]) / max(frames - 1, 1),
            **(drive_options or {}),
        )  # fmt: skip
        for cam in CAMERAS:
            for frame, info in drive_frames(drive, cam):
                for r in score_frame(frame, info, calibrators[cam]):
                    rows.append({"day": key, **r})
    scored = {r["method"] for r in rows}
    method_names = [*methods, *(f"{m}{NO_IMU}" for m in methods if f"{m}{NO_IMU}" in scored), *BASELINES]
    report = HeldOutReport(
        rows, day_info, {c: [float(v) for v in opened[c].band_wavelength_nm] for c in CAMERAS}, method_names
    )
    report.summary = summarize(rows, method_names)
    (root / "heldout.json").write_text(json.dumps(_clean(report.to_dict()), indent=1), encoding="utf-8")
    return report


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
