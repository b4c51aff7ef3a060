"""Terrain stages of ``hyperdrive demo``: NDVI + Otsu, reflectance targets, soil moisture.

* ``vegetation`` — every drive frame registered twice (calibrated reflectance and raw counts),
  NDVI + binary Otsu (:func:`~hyperdrive.terrain.vegetation_iou`) against the true vegetation on
  the RGB grid.
* ``targets`` — Spectralon and grey tiles of every frame of the held-out days on the native camera
  grids, per band against the true reflectance, for every model beside the baselines (static white,
  spectrometer ratio, response-weighted ratio) and the oracle (:mod:`hyperdrive.evaluation`).
* ``moisture`` — the soil testbed (calibrated, registered): band-pair search (eq. 16), regression
  on the probe means, dry / moist / saturated classes (:func:`~hyperdrive.terrain.fit_moisture_model`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.demo.stages import (
    CAMERAS,
    DRY_MAX_PCT,
    METHODS,
    MIN_VEGETATION_FRACTION,
    SATURATED_MIN_PCT,
    VEGETATION,
    DemoState,
    _json,
    load_calibrated,
    load_raw,
    recordings,
)

#: pixels per testbed box used by the band-pair search and the fit (seeded subsample) [pixels]
MOISTURE_PIXELS = 1500

__all__ = ["box_pixels", "stage_moisture", "stage_targets", "stage_vegetation"]


def _materials(folder: Path) -> dict[str, int]:
    return {v: int(k) for k, v in _json(folder / "TRUTH" / "materials.json").items()}


def _rgb(folder: Path, frame: str, box: tuple[int, int, int, int]) -> NDArray[np.float32] | None:
    import cv2

    img = cv2.imread(str(folder / "RGB_RAW" / f"{frame}.jpg"), cv2.IMREAD_COLOR)
    if img is None:
        return None
    r0, r1, c0, c1 = box
    return np.asarray(img[r0:r1, c0:c1, ::-1], dtype=np.float32) / np.float32(255.0)


def stage_vegetation(st: DemoState) -> None:
    """NDVI + Otsu on registered calibrated and raw cubes of every drive frame; IoU against truth."""
    from hyperdrive.terrain import vegetation_iou

    maps = st.out / "maps"
    maps.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    shown = False
    frames = [(name, folder, f) for name, folder in recordings(st) for f in _json(folder / "drive.json")["frames"]]
    for name, folder, frame in frames:
        reg = st.registrars[name]
        r0, r1, c0, c1 = reg.box
        veg = [_materials(folder)[v] for v in VEGETATION]
        meta = _json(folder / "METADATA" / f"{frame}.json")
        truth = np.isin(np.load(folder / "TRUTH" / f"{frame}_rgb_labels.npy")[r0:r1, c0:c1], veg)
        cal, raw = load_calibrated(st, name, frame), load_raw(folder, frame)
        i_cal, s_cal = vegetation_iou(reg(cal["vnir"], cal["swir"]).cube, reg.wavelength_nm, truth)
        i_raw, s_raw = vegetation_iou(reg(raw["vnir"], raw["swir"]).cube, reg.wavelength_nm, truth)
        true = {c: np.load(folder / "TRUTH" / f"{frame}_{c}_reflectance.npy") for c in ("vnir", "swir")}
        i_true, _ = vegetation_iou(reg(true["vnir"], true["swir"]).cube, reg.wavelength_nm, truth)
        fraction = float(truth.mean())
        scored = MIN_VEGETATION_FRACTION <= fraction <= 1.0 - MIN_VEGETATION_FRACTION
        rows.append(
            {"frame": frame, "day": name.split("/", 1)[1], "hour": _hour(meta), "vegetation_fraction": fraction, "scored": scored,
             "iou_calibrated": i_cal, "iou_raw": i_raw, "iou_true_reflectance": i_true,
             "otsu_calibrated": s_cal.threshold, "otsu_raw": s_raw.threshold}
        )  # fmt: skip
        np.savez_compressed(maps / f"{name.split('/', 1)[1]}_{frame}_ndvi.npz", ndvi=s_cal.ndvi, vegetation=s_cal.mask,
                            box_rgb=reg.box)  # fmt: skip
        if scored and not shown:
            st.figures["ndvi"] = (_rgb(folder, frame, reg.box), s_raw.ndvi, s_cal.ndvi, s_raw.mask, s_cal.mask,
                                  truth, i_raw, i_cal, frame)  # fmt: skip
            shown = True
    st.figures["ndvi_rows"] = rows
    used = [r for r in rows if r["scored"]]
    st.summary["ndvi_frames_scored"] = len(used)
    st.summary["ndvi_iou_calibrated"] = float(np.mean([r["iou_calibrated"] for r in used])) if used else None
    st.summary["ndvi_iou_raw"] = float(np.mean([r["iou_raw"] for r in used])) if used else None
    st.summary["ndvi_iou_calibrated_min"] = float(min(r["iou_calibrated"] for r in used)) if used else None
    # the ceiling: the same NDVI + Otsu on the true reflectance
    st.summary["ndvi_iou_true_reflectance"] = (
        float(np.mean([r["iou_true_reflectance"] for r in used])) if used else None
    )
    st.summary["ndvi_iou_calibrated_over_true"] = (
        float(np.mean([r["iou_calibrated"] / r["iou_true_reflectance"] for r in used])) if used else None
    )
    if len(used) < len(rows):
        st.notes.setdefault("vegetation", []).append(
            f"{len(rows) - len(used)} frame(s) hold less than {MIN_VEGETATION_FRACTION:.0%} (or more than "
            f"{1 - MIN_VEGETATION_FRACTION:.0%}) vegetation; binary Otsu needs both classes, so they are left out of "
            "the mean IoU"
        )


def _hour(meta: dict[str, Any]) -> float:
    from hyperdrive.simulation.sun import BOSTON

    return float(((int(meta["timestamp_ns"]) // 10**9 + round(BOSTON.utc_offset_h * 3600)) % 86400) / 3600.0)


def stage_targets(st: DemoState) -> None:
    """Spectralon and grey tiles of every held-out drive frame, per band against the truth, for every model
    (trained without the held-out days) beside the baselines and the oracle (:mod:`hyperdrive.evaluation`)."""
    from hyperdrive.calibration.preprocessing import Preprocessing
    from hyperdrive.evaluation import (
        BASELINES,
        baseline_calibrators,
        drive_frames,
        model_calibrator,
        noon_capture,
        score_frame,
        summarize,
    )
    from hyperdrive.io.campaign import open_campaign

    rows: list[dict[str, Any]] = []
    calibrators: dict[str, dict[str, Any]] = {}
    for cam in CAMERAS:
        c = open_campaign(st.campaigns[cam])
        # each model's production path: the tile levelled by the frame's recorded attitude (IMU), as `calibrate`
        cal: dict[str, Any] = {m: model_calibrator(st.models[(cam, m)]) for m in METHODS if (cam, m) in st.models}
        capture = noon_capture(c, st.splits[cam].train)
        cal.update(baseline_calibrators(Preprocessing.from_campaign(c), capture,
                                        Preprocessing.from_campaign(c, features="response")))  # fmt: skip
        calibrators[cam] = cal
        st.summary.setdefault("static_white", {})[cam] = {"campaign_sample": capture.sample,
                                                          "integration_time_ms": capture.integration_time_ms}  # fmt: skip
    for day, folder in st.drives.items():
        for cam in CAMERAS:
            for frame, info in drive_frames(folder, cam):
                rows.extend({"day": day, **r} for r in score_frame(frame, info, calibrators[cam]))
    methods = [*(m for m in METHODS if ("vnir", m) in st.models), *BASELINES]
    summary = summarize(rows, methods)
    st.figures["target_rows"] = rows
    st.figures["target_summary"] = summary
    st.summary["held_out_accuracy"] = {
        cam: {m: {"mean_abs_band_error_pct": 100 * v["mean"], "median_abs_band_error_pct": 100 * v["median"],
                  "per_day_pct": {d: 100 * e for d, e in v["per_day_mean"].items()},
                  "frames_all_bands_within_2pct": v["frames_all_bands_within_2pct"],
                  "mean_abs_error_vs_oracle_pct": 100 * v["vs_oracle_mean"] if "vs_oracle_mean" in v else None}
              for m, v in per.items()}
        for cam, per in summary.items()
    }  # fmt: skip


def box_pixels(
    st: DemoState, kind: str, name: str = "testbed", folder: Path | None = None
) -> tuple[list[tuple[NDArray[np.float32], float]], list[str], Any]:
    """Registered pixels and probe mean [%] of every testbed box (calibrated or raw) of the testbed recording
    ``folder`` (default ``st.testbed``), calibrated as ``st.calibrated[name]`` and registered by ``st.registrars[name]``."""
    folder = st.testbed if folder is None else folder
    assert folder is not None
    reg = st.registrars[name]
    r0, r1, c0, c1 = reg.box
    boxes = _json(folder / "TESTBED" / "boxes.json")["boxes"]
    pixels: dict[int, list[NDArray[np.float32]]] = {b["id"]: [] for b in boxes}
    for frame in _json(folder / "drive.json")["frames"]:
        cubes = load_calibrated(st, name, frame) if kind == "calibrated" else load_raw(folder, frame)
        cube = reg(cubes["vnir"], cubes["swir"]).cube
        mask = np.load(folder / "TESTBED" / f"{frame}_box_mask_rgb.npy")[r0:r1, c0:c1]
        for b in boxes:
            p = cube[mask == b["id"]]
            pixels[b["id"]].append(p[np.isfinite(p).all(axis=1)])
    data, labels = [], []
    for b in boxes:
        probe = float(np.mean(b["probe_readings_pct"]))  # the probes are the ground truth, as in the paper
        data.append((np.concatenate(pixels[b["id"]]), probe))
        labels.append("dry" if probe < DRY_MAX_PCT else "saturated" if probe > SATURATED_MIN_PCT else "moist")
    return data, labels, reg.wavelength_nm


def _class_accuracy(model: Any, data: list[tuple[NDArray[np.float32], float]], labels: list[str], wl: Any) -> float:
    hits = [
        model.classify(model.predict(p, wl)) == model.class_names.index(lab)
        for (p, _), lab in zip(data, labels, strict=True)
    ]
    return float(np.mean(np.concatenate(hits)))


def stage_moisture(st: DemoState) -> None:
    """Band-pair search (eq. 16), regression and classes on the calibrated, registered testbed."""
    from hyperdrive.terrain import fit_moisture_model

    results: dict[str, dict[str, Any]] = {}
    for kind in ("calibrated", "raw"):
        data, labels, wl = box_pixels(st, kind)
        model, search = fit_moisture_model(
            data, wl, class_labels=labels, seed=st.seed, max_pixels_per_box=MOISTURE_PIXELS
        )
        smc, _ = fit_moisture_model(
            data,
            wl,
            band_pair_nm=(1300.0, 1119.0),
            class_labels=labels,
            seed=st.seed,
            max_pixels_per_box=MOISTURE_PIXELS,
        )
        results[kind] = {
            "pair_nm": [model.band_a_nm, model.band_b_nm], "r2": model.r2, "rmse_pct": model.rmse_pct,
            "class_accuracy": _class_accuracy(model, data, labels, wl),
            "smc_r2": smc.r2, "smc_class_accuracy": _class_accuracy(smc, data, labels, wl),
        }  # fmt: skip
        if kind == "calibrated":
            from hyperdrive.terrain import SoilMoistureModels

            SoilMoistureModels({"sand": model}).save(st.out / "models" / "moisture.json")
            rng = np.random.default_rng(st.seed)
            idx, moist = [], []
            for p, m in data:
                take = p[rng.choice(len(p), min(len(p), 300), replace=False)]
                idx.append(model.index(take, wl))
                moist.append(np.full(len(take), m))
            st.figures["moisture"] = (
                np.asarray(wl), np.stack([p.mean(axis=0) for p, _ in data]), np.stack([p.std(axis=0) for p, _ in data]),
                [m for _, m in data], (model.band_a_nm, model.band_b_nm),
                None if search is None else search.scores, np.concatenate(idx), np.concatenate(moist),
                model.slope, model.intercept, model.r2,
            )  # fmt: skip
    st.summary["moisture"] = results
    st.summary["moisture_r2"] = results["calibrated"]["r2"]
    st.summary["moisture_class_accuracy"] = results["calibrated"]["class_accuracy"]
