"""Terrain stages of ``hyperdrive demo``: NDVI + Otsu, reflectance targets, soil moisture.

* ``vegetation`` — every drive frame registered twice (calibrated reflectance and raw counts),
  NDVI + binary Otsu (:func:`~hyperdrive.terrain.vegetation_iou`) against the true vegetation on
  the RGB grid.
* ``targets`` — Spectralon and grey tiles of every frame on the native camera grids
  (:func:`~hyperdrive.terrain.check_targets`), calibrated vs naive min–max (eq. 1,
  :func:`~hyperdrive.terrain.min_max_normalize`) with **one fixed white reference**: the campaign's
  white-target capture nearest noon on its first (clear) day, scaled by integration time (eq. 12).
  Its dark is the model's, so the two differ only in the white reference.
* ``moisture`` — the soil testbed (calibrated, registered): band-pair search (eq. 15), regression
  on the probe means, dry / moist / saturated classes (:func:`~hyperdrive.terrain.fit_moisture_model`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.pipeline.demo_stages import (
    CAMERAS,
    DRY_MAX_PCT,
    MIN_VEGETATION_FRACTION,
    SATURATED_MIN_PCT,
    TARGETS,
    VEGETATION,
    DemoState,
    _json,
    load_calibrated,
    load_raw,
)

#: pixels per testbed box used by the band-pair search and the fit (seeded subsample) [pixels]
MOISTURE_PIXELS = 1500

__all__ = ["fixed_white", "stage_moisture", "stage_targets", "stage_vegetation", "target_masks"]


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

    assert st.drive is not None
    reg = st.registrars["drive"]
    ids = _materials(st.drive)
    veg = [ids[v] for v in VEGETATION]
    r0, r1, c0, c1 = reg.box
    maps = st.out / "maps"
    maps.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    shown = False
    for frame in _json(st.drive / "drive.json")["frames"]:
        meta = _json(st.drive / "METADATA" / f"{frame}.json")
        truth = np.isin(np.load(st.drive / "TRUTH" / f"{frame}_rgb_labels.npy")[r0:r1, c0:c1], veg)
        cal, raw = load_calibrated(st, "drive", frame), load_raw(st.drive, frame)
        i_cal, s_cal = vegetation_iou(reg(cal["vnir"], cal["swir"]).cube, reg.wavelength_nm, truth)
        i_raw, s_raw = vegetation_iou(reg(raw["vnir"], raw["swir"]).cube, reg.wavelength_nm, truth)
        fraction = float(truth.mean())
        scored = MIN_VEGETATION_FRACTION <= fraction <= 1.0 - MIN_VEGETATION_FRACTION
        rows.append(
            {"frame": frame, "hour": _hour(meta), "vegetation_fraction": fraction, "scored": scored,
             "iou_calibrated": i_cal, "iou_raw": i_raw,
             "otsu_calibrated": s_cal.threshold, "otsu_raw": s_raw.threshold}
        )  # fmt: skip
        np.savez_compressed(maps / f"{frame}_ndvi.npz", ndvi=s_cal.ndvi, vegetation=s_cal.mask, box_rgb=reg.box)
        if scored and not shown:
            st.figures["ndvi"] = (_rgb(st.drive, frame, reg.box), s_raw.ndvi, s_cal.ndvi, s_raw.mask, s_cal.mask,
                                  truth, i_raw, i_cal, frame)  # fmt: skip
            shown = True
    st.figures["ndvi_rows"] = rows
    used = [r for r in rows if r["scored"]]
    st.summary["ndvi_frames_scored"] = len(used)
    st.summary["ndvi_iou_calibrated"] = float(np.mean([r["iou_calibrated"] for r in used])) if used else None
    st.summary["ndvi_iou_raw"] = float(np.mean([r["iou_raw"] for r in used])) if used else None
    st.summary["ndvi_iou_calibrated_min"] = float(min(r["iou_calibrated"] for r in used)) if used else None
    if len(used) < len(rows):
        st.notes.setdefault("vegetation", []).append(
            f"{len(rows) - len(used)} frame(s) hold less than {MIN_VEGETATION_FRACTION:.0%} (or more than "
            f"{1 - MIN_VEGETATION_FRACTION:.0%}) vegetation; binary Otsu needs both classes, so they are left out of "
            "the mean IoU"
        )


def _hour(meta: dict[str, Any]) -> float:
    from hyperdrive.simulation.sun import BOSTON

    return float(((int(meta["timestamp_ns"]) // 10**9 + round(BOSTON.utc_offset_h * 3600)) % 86400) / 3600.0)


def target_masks(labels: NDArray[np.integer[Any]], shadow: NDArray[np.bool_], ids: dict[str, int]) -> dict[str, Any]:
    """Pure, sunlit pixels of each target: its label eroded by one pixel (no mixed edge pixels)."""
    from scipy import ndimage

    masks = {}
    for t in TARGETS:
        m = ndimage.binary_erosion((labels == ids[t]) & ~shadow)
        if m.sum() >= 1:
            masks[t] = m
    return masks


def fixed_white(st: DemoState, camera: str) -> tuple[NDArray[np.float64], float, int]:
    """The campaign's white capture nearest noon of its first day: (counts (rows, cols, bands), t [ms], sample)."""
    from hyperdrive.io.campaign import open_campaign
    from hyperdrive.simulation.sun import BOSTON

    campaign = open_campaign(st.campaigns[camera])
    t = campaign.time_ns
    first_day = np.flatnonzero(t < t[0] + 14 * 3600 * 10**9)
    hours = ((t[first_day] // 10**9 + round(BOSTON.utc_offset_h * 3600)) % 86400) / 3600.0
    k = int(first_day[int(np.argmin(np.abs(hours - 12.0)))])
    counts = np.asarray(campaign.dataset["camera_counts"].isel(sample=k).values, dtype=np.float64)
    t_ms = float(campaign.load_small("camera_integration_time_ms")[k])
    return counts, t_ms, k


def stage_targets(st: DemoState) -> None:
    """Spectralon / grey tiles per frame and camera: calibrated vs min–max with a fixed white."""
    from hyperdrive.terrain import check_targets, min_max_normalize

    assert st.drive is not None
    ids = _materials(st.drive)
    whites = {c: fixed_white(st, c) for c in CAMERAS}
    st.summary["minmax_white"] = {c: {"campaign_sample": w[2], "integration_time_ms": w[1]} for c, w in whites.items()}
    rows: list[dict[str, Any]] = []
    for frame in _json(st.drive / "drive.json")["frames"]:
        meta = _json(st.drive / "METADATA" / f"{frame}.json")
        cal, raw = load_calibrated(st, "drive", frame), load_raw(st.drive, frame)
        for cam in CAMERAS:
            pre = st.models[(cam, st.best[cam])].preprocessing
            wl = np.asarray(pre.band_wavelength_nm, dtype=np.float64)
            labels = np.load(st.drive / "TRUTH" / f"{frame}_{cam}_labels.npy")
            shadow = np.load(st.drive / "TRUTH" / f"{frame}_{cam}_shadow.npy")
            truth = np.load(st.drive / "TRUTH" / f"{frame}_{cam}_reflectance.npy")
            masks = target_masks(labels, shadow, ids)
            if not masks:
                continue
            known = {t: np.median(truth[m], axis=0) for t, m in masks.items()}
            dark = np.asarray(pre.camera_dark_norm, dtype=np.float64) * pre.camera_saturation_count
            white, t_white, _ = whites[cam]
            t_frame = float(meta[f"{cam}_integration_time_ms"])
            scaled = dark + (raw[cam] - dark) * (t_white / t_frame)  # eq. 12: counts linear in time
            cubes = {"calibrated": cal[cam], "min-max": min_max_normalize(scaled, white, dark)}
            for method, cube in cubes.items():
                for t, rep in check_targets(cube, wl, masks, known).items():
                    rel = np.abs(rep.deviation) / np.maximum(rep.known, 1e-6)
                    rows.append(
                        {"frame": frame, "hour": _hour(meta), "camera": cam, "target": t, "method": method,
                         "n_pixels": rep.stats.n_pixels, "known_mean": float(rep.known.mean()),
                         "mean": float(rep.stats.mean.mean()), "mean_rel_error": float(rel.mean()),
                         "max_rel_error": float(rel.max()),
                         "flat_pass": bool(rep.flatness[cam].passed) if cam in rep.flatness else None,
                         "flat_max_dev": float(rep.flatness[cam].max_deviation) if cam in rep.flatness else None}
                    )  # fmt: skip
    st.figures["target_rows"] = rows
    for cam in CAMERAS:
        for method in ("calibrated", "min-max"):
            sel = [r for r in rows if r["camera"] == cam and r["method"] == method]
            for t in TARGETS:
                errs = [r["mean_rel_error"] for r in sel if r["target"] == t]
                if errs:
                    st.summary[f"{cam}_{t}_{method}_mean_rel_error_max"] = float(max(errs))
            spec = [r for r in sel if r["target"] == "spectralon" and r["flat_pass"] is not None]
            if spec:
                st.summary[f"{cam}_spectralon_{method}_flat_pass_frames"] = (
                    f"{sum(r['flat_pass'] for r in spec)}/{len(spec)}"
                )


def _box_pixels(st: DemoState, kind: str) -> tuple[list[tuple[NDArray[np.float32], float]], list[str], Any]:
    assert st.testbed is not None
    reg = st.registrars["testbed"]
    r0, r1, c0, c1 = reg.box
    boxes = _json(st.testbed / "TESTBED" / "boxes.json")["boxes"]
    pixels: dict[int, list[NDArray[np.float32]]] = {b["id"]: [] for b in boxes}
    for frame in _json(st.testbed / "drive.json")["frames"]:
        cubes = load_calibrated(st, "testbed", frame) if kind == "calibrated" else load_raw(st.testbed, frame)
        cube = reg(cubes["vnir"], cubes["swir"]).cube
        mask = np.load(st.testbed / "TESTBED" / f"{frame}_box_mask_rgb.npy")[r0:r1, c0:c1]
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
    """Band-pair search (eq. 15), regression and classes on the calibrated, registered testbed."""
    from hyperdrive.terrain import fit_moisture_model

    results: dict[str, dict[str, Any]] = {}
    for kind in ("calibrated", "raw"):
        data, labels, wl = _box_pixels(st, kind)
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
