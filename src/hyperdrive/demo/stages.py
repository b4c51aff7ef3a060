"""Stages of ``hyperdrive demo``: each is one library call (or one loop of them) on the shared state.

The demo owns no science of its own: simulation (:mod:`hyperdrive.simulation`), training and
Table III (:mod:`hyperdrive.calibration`), batch calibration (:func:`~hyperdrive.pipeline.batch.calibrate_run`),
registration (:class:`~hyperdrive.registration.Registrar`) and terrain inference
(:mod:`hyperdrive.terrain`) do the work; the stages only wire files between them and collect the
numbers and figure data for the report.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CAMERAS",
    "DEMO_FRAMES",
    "DRIVE_HOURS",
    "METHODS",
    "MIN_VEGETATION_FRACTION",
    "MLP_MAX_EPOCHS",
    "DemoState",
    "held_out_days",
]

METHODS = ("mlr", "mlp", "lowrank", "physical")
CAMERAS = ("vnir", "swir")
#: MLP epoch cap per preset (the paper's 1000 only at paper scale) [epochs]
MLP_MAX_EPOCHS: dict[str, int] = {"tiny": 15, "demo": 60, "paper": 1000}
#: drive frames per held-out day, per preset [frames]
DEMO_FRAMES: dict[str, int] = {"tiny": 2, "demo": 6, "paper": 12}
#: methods trained by the demo: the paper's three and ours
METHODS_ALL = ("mlr", "mlp", "lowrank", "physical")
#: local clock time of the first and the last drive frame [h]: the light changes over the day
DRIVE_HOURS = (7.5, 17.0)
#: NDVI truth: every vegetation material (dry vegetation still has NDVI ≈ 0.3, above bare ground)
VEGETATION = ("vegetation_healthy", "vegetation_stressed", "vegetation_dry")
#: frames with less (or more) vegetation than this share are left out of the IoU mean: binary Otsu
#: always splits two classes, so on a frame without vegetation its IoU means nothing
MIN_VEGETATION_FRACTION = 0.05
#: testbed classes from the probe means [%] (as ``hyperdrive moisture fit``)
DRY_MAX_PCT, SATURATED_MIN_PCT = 8.0, 40.0


@dataclass
class DemoState:
    """Everything the stages share (paths, models, numbers, figure data)."""

    out: Path
    preset: str
    seed: int
    show_progress: bool
    #: torch device of the MLP trainings ("cpu" or "cuda")
    device: str = "cpu"
    campaigns: dict[str, Path] = field(default_factory=dict)
    models: dict[tuple[str, str], Any] = field(default_factory=dict)
    model_paths: dict[tuple[str, str], Path] = field(default_factory=dict)
    best: dict[str, str] = field(default_factory=dict)
    table: list[dict[str, Any]] = field(default_factory=list)
    selection: list[dict[str, Any]] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)
    drive: Path | None = None
    #: held-out day → its drive recording (``drive`` is the first)
    drives: dict[str, Path] = field(default_factory=dict)
    #: the days held out of training (drives happen on them)
    held_out: list[str] = field(default_factory=list)
    splits: dict[str, Any] = field(default_factory=dict)
    testbed: Path | None = None
    calibrated: dict[str, Path] = field(default_factory=dict)
    registrars: dict[str, Any] = field(default_factory=dict)
    frames: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    notes: dict[str, list[str]] = field(default_factory=dict)


def _json(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


def held_out_days(days: list[str]) -> list[str]:
    """The days the demo holds out of training: an overcast day (when there is one) and, with five days or
    more, the last other day; at least two days are left to train and to validate on."""
    overcast = [d for d in days if d.endswith("overcast") or d == "wet"]
    other = [d for d in days if d not in overcast]
    held = [overcast[0]] if overcast else other[-1:]
    if len(days) >= 5 and overcast and other:
        held.append(other[-1])
    return held


def stage_campaigns(st: DemoState) -> None:
    """Simulate one calibration campaign per camera (same unit as the drive: ``unit_seed=0``) and pick
    the held-out days; every model trains without them, and the drives happen on them."""
    from hyperdrive.calibration.split import day_number, leave_day_out
    from hyperdrive.io.campaign import open_campaign
    from hyperdrive.simulation.campaign import campaign_days, simulate_campaign

    for k, cam in enumerate(CAMERAS):
        path = st.out / "campaigns" / f"{cam}.zarr"
        simulate_campaign(
            path, camera=cam, preset=st.preset, seed=st.seed + k, overwrite=True, show_progress=st.show_progress
        )
        st.campaigns[cam] = path
    days = campaign_days(open_campaign(st.campaigns["vnir"]))
    st.held_out = held_out_days(list(days))
    for cam in CAMERAS:
        c = open_campaign(st.campaigns[cam])
        st.splits[cam] = leave_day_out(c.time_ns, [day_number(days[d].date) for d in st.held_out], seed=st.seed)
    st.summary["held_out_days"] = list(st.held_out)
    st.summary["training_days"] = [d for d in days if d not in st.held_out]


def stage_models(st: DemoState) -> None:
    """Train every method for both cameras without the held-out days (one other day validates); save them."""
    from hyperdrive.calibration.models import train_white_model

    for cam in CAMERAS:
        for method in METHODS:
            config: dict[str, Any] = {"max_epochs": MLP_MAX_EPOCHS[st.preset]} if method == "mlp" else {}
            model = train_white_model(
                st.campaigns[cam], method, split=st.splits[cam], seed=st.seed, device=st.device,
                show_progress=st.show_progress, **config,
            )  # fmt: skip
            st.model_paths[(cam, method)] = Path(model.save(st.out / "models" / f"{cam}_{method}.npz"))
            st.models[(cam, method)] = model


def _noon_test_sample(model: Any, campaign: Any) -> int:
    from hyperdrive.simulation.sun import BOSTON

    test = np.asarray(model.config.get("split", {}).get("test", []), dtype=np.int64)
    idx = test if test.size else np.arange(campaign.n_samples)
    hours = ((campaign.time_ns[idx] // 10**9 + round(BOSTON.utc_offset_h * 3600)) % 86400) / 3600.0
    return int(idx[int(np.argmin(np.abs(hours - 12.0)))])


def stage_evaluate(st: DemoState) -> None:
    """Table III for every model on the held-out days (noisy cubes and noise-free white); pick each camera's model.

    The model used by ``calibrate`` is the one with the lowest noise-free error on the *validation* day
    (a training-side day, never a drive day), so choosing it does not peek at the days it is scored on.
    """
    from hyperdrive.calibration.evaluate import evaluate_white_model
    from hyperdrive.calibration.metrics import radial_profile
    from hyperdrive.io.campaign import expected_white_counts, open_campaign

    for cam in CAMERAS:
        campaign = open_campaign(st.campaigns[cam])
        spectra = campaign.load_small("spectrometer_counts")
        t_spec = campaign.load_small("spectrometer_integration_time_ms")
        t_cam = campaign.load_small("camera_integration_time_ms")
        k = _noon_test_sample(st.models[(cam, "mlr")], campaign)
        base = float(st.models[(cam, "mlr")].preprocessing.camera_base_integration_time_ms)
        truth_white = None
        if campaign.has_truth:
            expected = expected_white_counts(campaign, [k])[0] / campaign.camera_saturation_count
            truth_white = expected.mean(axis=(0, 1)) * base / float(t_cam[k])
        preds, maps, radial = {}, {}, {}
        for method in METHODS:
            model = st.models[(cam, method)]
            ev = evaluate_white_model(model, campaign, subset="test")
            for against, errs in (("noisy held-out cubes", ev.noisy), ("noise-free white", ev.truth)):
                if errs is None:
                    continue
                st.table.append(
                    {
                        "sensor": cam,
                        "method": method,
                        "against": against,
                        "n_samples": ev.n_samples,
                        **{key: getattr(errs, key) for key in ("mse", "mse_std", "mae", "mae_std", "sam", "sam_std")},
                        "bytes_per_pixel": ev.size_bytes_per_pixel,
                        "inference_ms": 1e3 * ev.inference_seconds,
                        "train_s": float(model.metrics.get("train_seconds", np.nan)),
                    }
                )
            m = ev.truth_maps if ev.truth_maps is not None else ev.maps
            maps[method] = m.mse
            radial[f"{cam} {method}"] = radial_profile(m.mse, n_bins=8)
            preds[method] = np.asarray(model.predict(spectra[k], float(t_spec[k]))).mean(axis=(0, 1))
        st.figures[f"maps/{cam}"] = maps
        st.figures.setdefault("radial", {}).update(
            {label: (0.5 * (e[:-1] + e[1:]), v) for label, (e, v) in radial.items()}
        )
        st.figures[f"white/{cam}"] = (campaign.band_wavelength_nm, truth_white, preds, int(k))
        st.best[cam] = _select(st, cam, campaign)
    st.summary["best_model"] = dict(st.best)
    st.summary["selection"] = st.selection
    st.summary["mlp_max_epochs"] = MLP_MAX_EPOCHS[st.preset]


def _select(st: DemoState, cam: str, campaign: Any) -> str:
    """The method with the lowest noise-free (else recorded) MSE on the validation day."""
    from hyperdrive.calibration.evaluate import evaluate_white_model

    scores: dict[str, float] = {}
    for method in METHODS:
        ev = evaluate_white_model(st.models[(cam, method)], campaign, subset="val")
        errs = ev.truth if ev.truth is not None else ev.noisy
        scores[method] = float(errs.mse)
        st.selection.append({"sensor": cam, "method": method, "val_day_mse": scores[method],
                             "val_day_sam": float(errs.sam), "n_samples": ev.n_samples})  # fmt: skip
    return min(scores, key=lambda m: scores[m])


def stage_simulate(st: DemoState) -> None:
    """A field drive on every held-out day (07:30–17:00, the light changes) and the soil-moisture testbed."""
    from hyperdrive.io.campaign import open_campaign
    from hyperdrive.simulation.campaign import campaign_days
    from hyperdrive.simulation.drive import simulate_drive
    from hyperdrive.simulation.testbed import simulate_testbed

    frames = DEMO_FRAMES[st.preset]
    days = campaign_days(open_campaign(st.campaigns["vnir"]))
    interval = 3600.0 * (DRIVE_HOURS[1] - DRIVE_HOURS[0]) / max(frames - 1, 1)
    for k, key in enumerate(st.held_out):
        day = days[key]
        st.drives[key] = simulate_drive(
            st.out / "drives" / key, frames=frames, preset=st.preset, seed=st.seed + k,
            start_time=int(day.time_ns(DRIVE_HOURS[0])), day=day, frame_interval_s=interval, overwrite=True,
            show_progress=st.show_progress,
        )  # fmt: skip
    st.drive = st.drives[st.held_out[0]]
    st.testbed = simulate_testbed(
        st.out / "testbed", preset=st.preset, seed=st.seed, overwrite=True, show_progress=st.show_progress
    )


def recordings(st: DemoState) -> list[tuple[str, Path]]:
    """``(name, folder)`` of every drive recording (``drive/<day>``) of the demo."""
    return [(f"drive/{k}", v) for k, v in st.drives.items()]


def stage_calibrate(st: DemoState) -> None:
    """``calibrate_run`` on the drive and the testbed with the best model of each camera."""
    from hyperdrive.pipeline.batch.run import calibrate_run

    for name, src in [*recordings(st), ("testbed", st.testbed)]:
        out = st.out / "calibrated" / name
        run = calibrate_run(
            src,
            out_dir=out,
            vnir_model=st.model_paths[("vnir", st.best["vnir"])],
            swir_model=st.model_paths[("swir", st.best["swir"])],
            show_progress=st.show_progress,
        )
        st.calibrated[name] = out
        st.summary[f"calibrate_{name.replace('/', '_')}"] = {
            "done": run.done,
            "failed": run.failed,
            "dropped": run.dropped,
        }
        if run.failed or run.dropped:
            st.notes.setdefault("calibrate", []).extend(run.warnings)


def _registrar(folder: Path) -> Any:
    from hyperdrive.registration import Registrar

    meta = _json(folder / "drive.json")
    h = meta["homographies"]
    return Registrar(
        tuple(meta["vnir_shape"]), tuple(meta["swir_shape"]), tuple(meta["rgb_shape"]),
        (np.asarray(h["vnir_to_rgb"]), np.asarray(h["swir_to_rgb"])),
    )  # fmt: skip


def stage_register(st: DemoState) -> None:
    """One :class:`Registrar` per recording; the first calibrated drive frame is written registered."""
    from hyperdrive.io.cubefile import write_cube
    from hyperdrive.io.npzio import CubeRecord

    assert st.drive is not None
    assert st.testbed is not None
    for name, folder in [*recordings(st), ("testbed", st.testbed)]:
        st.registrars[name] = _registrar(folder)
    name0 = recordings(st)[0][0]
    reg = st.registrars[name0]
    first = _json(st.drive / "drive.json")["frames"][0]
    cubes = load_calibrated(st, name0, first)
    res = reg(cubes["vnir"], cubes["swir"])
    write_cube(
        st.out / "registered" / f"{first}.npz",
        CubeRecord(cube=np.ascontiguousarray(res.cube), wavelength_nm=res.wavelength_nm, units="reflectance",
                   metadata={"frame": first, "box_rgb": list(res.box)}),
    )  # fmt: skip
    st.summary["registered_shape"] = list(reg.output_shape)
    st.summary["registered_box_rgb"] = list(reg.box)


def load_calibrated(st: DemoState, recording: str, frame: str) -> dict[str, NDArray[np.float32]]:
    """The calibrated VNIR and SWIR cubes of one frame (written by ``calibrate_run``)."""
    from hyperdrive.io.cubefile import read_cube_record

    folder = st.calibrated[recording]
    return {c: read_cube_record(folder / f"{c.upper()}_REFLECTANCE" / f"{frame}.npz").cube for c in CAMERAS}


def load_raw(folder: Path, frame: str) -> dict[str, NDArray[np.float32]]:
    """The raw VNIR and SWIR cubes of one frame of a simulated recording [counts]."""
    meta = _json(folder / "METADATA" / f"{frame}.json")
    out = {}
    for c in CAMERAS:
        raw = np.load(folder / f"{c.upper()}_RAW" / f"{frame}.npy")
        out[c] = np.asarray(raw, dtype=np.float32).reshape(tuple(meta[f"{c}_shape"]))
    return out
