"""Sections of the demo's ``report.html``, built from the demo state (:mod:`hyperdrive.pipeline.demo`).

They mirror the paper: Table III per method and sensor, error maps and the radial error profile,
white spectra predicted vs true, Spectralon / grey-tile recovery against naive min–max over the day
(Fig. 7), NDVI raw vs calibrated with Otsu masks against truth (Fig. 8), and the soil testbed
spectra, band-pair choice and regression (Fig. 9).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from hyperdrive.report import figures as F
from hyperdrive.report.html import Figure, Section, Table

__all__ = ["demo_sections", "summary_rows"]

_SUMMARY_KEYS = (
    "best_model",
    "mlp_max_epochs",
    "registered_shape",
    "ndvi_iou_raw",
    "ndvi_iou_calibrated",
    "ndvi_frames_scored",
    "moisture_r2",
    "moisture_class_accuracy",
    "vnir_spectralon_calibrated_mean_rel_error_max",
    "vnir_spectralon_min-max_mean_rel_error_max",
    "swir_spectralon_calibrated_mean_rel_error_max",
    "swir_spectralon_min-max_mean_rel_error_max",
    "demo_seconds_before_report",
)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return v if isinstance(v, str) else json.dumps(v)


def summary_rows(st: Any) -> list[tuple[str, str]]:
    """(label, value) rows of the key numbers shown at the top of the report."""
    rows = [("preset / seed", f"{st.preset} / {st.seed}")]
    rows += [(k, _fmt(st.summary[k])) for k in _SUMMARY_KEYS if st.summary.get(k) is not None]
    return rows


def _table3(st: Any) -> Section:
    cols = ["sensor", "method", "against", "samples", "MSE", "σ", "MAE", "σ", "SAM [rad]", "σ", "bytes/pixel",
            "inference [ms]", "training [s]"]  # fmt: skip
    keys = ["sensor", "method", "against", "n_samples", "mse", "mse_std", "mae", "mae_std", "sam", "sam_std",
            "bytes_per_pixel", "inference_ms", "train_s"]  # fmt: skip
    best = ", ".join(f"{c}: {m}" for c, m in st.best.items())
    return Section(
        "Table III: white-reference models on held-out samples",
        paragraphs=[
            f"Preset {st.preset!r}, seed {st.seed}. Errors in normalized counts (MSE, MAE) and radians (SAM), "
            "σ over pixels, on the test split recorded at training time. 'noisy held-out cubes' is what the paper "
            "could measure; 'noise-free white' compares with the simulator's expected white, which no field "
            "experiment can observe.",
            f"MLP training is capped at {st.summary.get('mlp_max_epochs')} epochs in this preset (paper: 1000).",
            "Model choice for the drive and the testbed: a copy of each model is trained without one whole day "
            "(split='by-day') and scored on that day's noise-free white; the lowest error wins. A random split "
            "keeps test samples minutes from training samples and rewards interpolation; a drive happens on "
            f"another day. Chosen: {best}.",
        ],
        tables=[
            Table(cols, [[r[k] for k in keys] for r in st.table], caption="per method and sensor (random split)"),
            Table(
                ["sensor", "method", "held-out-day MSE", "SAM [rad]", "samples"],
                [
                    [r["sensor"], r["method"], r["held_out_day_mse"], r["held_out_day_sam"], r["n_samples"]]
                    for r in st.selection
                ],
                caption="model selection: trained without one day, scored on it",
            ),
        ],
    )


def _models_figures(st: Any) -> Section:
    figs = []
    for cam in ("vnir", "swir"):
        if f"maps/{cam}" in st.figures:
            maps = {f"{cam} {m}": v for m, v in st.figures[f"maps/{cam}"].items()}
            figs.append(Figure(F.error_maps_figure(maps), f"{cam}: per-pixel MSE against the noise-free white"))
    if "radial" in st.figures:
        figs.append(Figure(F.radial_profile_figure(st.figures["radial"]), "radial error profile (MSE per ring)"))
    for cam in ("vnir", "swir"):
        if f"white/{cam}" in st.figures:
            wl, truth, preds, k = st.figures[f"white/{cam}"]
            if truth is not None:
                png = F.white_spectra_figure(wl, truth, preds, title=f"{cam}: image-mean white, test sample {k} (noon)")
                figs.append(Figure(png, f"{cam}: white-reference spectrum predicted vs true"))
    return Section("Error maps, radial profile and white spectra", figures=figs)


def _targets(st: Any) -> Section | None:
    rows = st.figures.get("target_rows")
    if not rows:
        return None
    figs = []
    for cam in ("vnir", "swir"):
        sel = [r for r in rows if r["camera"] == cam]
        hours = sorted({r["hour"] for r in sel})
        series: dict[str, dict[str, np.ndarray]] = {}
        truth: dict[str, float] = {}
        for t in sorted({r["target"] for r in sel}):
            for method in ("calibrated", "min-max"):
                by_hour = {r["hour"]: r["mean"] for r in sel if r["target"] == t and r["method"] == method}
                series.setdefault(t, {})[method] = np.array([by_hour.get(h, np.nan) for h in hours])
            truth[t] = float(np.mean([r["known_mean"] for r in sel if r["target"] == t]))
        png = F.targets_figure(np.asarray(hours), series, truth=truth, title=f"{cam.upper()}, mean over bands")
        figs.append(Figure(png, f"{cam}: target recovery over the day; thin lines: true reflectance"))
    cols = ["camera", "target", "method", "frames", "mean |rel. error|", "worst frame", "flatness pass"]
    table_rows = []
    for cam in ("vnir", "swir"):
        for t in sorted({r["target"] for r in rows}):
            for method in ("calibrated", "min-max"):
                sel = [r for r in rows if r["camera"] == cam and r["target"] == t and r["method"] == method]
                if sel:
                    err = [r["mean_rel_error"] for r in sel]
                    flat = [r["flat_pass"] for r in sel if r["flat_pass"] is not None]
                    table_rows.append([cam, t, method, len(sel), float(np.mean(err)), float(np.max(err)),
                                       f"{sum(flat)}/{len(flat)}"])  # fmt: skip
    white = st.summary.get("minmax_white", {})
    return Section(
        "Spectralon and grey tiles over the day (Fig. 7)",
        paragraphs=[
            "Calibrated: spectrometer-driven white reference (eq. 19). Min–max: eq. 1 with one fixed white "
            f"reference, the campaign's white-target capture nearest noon of its first day ({white}), scaled by "
            "integration time (eq. 12); same dark as the calibrated path. Errors relative to the true band "
            "reflectance of each target's pure sunlit pixels (label eroded by one pixel), mean over bands.",
            "Flatness: the paper's claim 'VNIR within 5 % of the mean', 'SWIR within ±3 % (1195 nm excluded)' "
            "checked on each frame's mean target spectrum (check_targets).",
        ],
        tables=[Table(cols, table_rows, caption="relative error of the mean target reflectance")],
        figures=figs,
        notes=st.notes.get("calibrate", []),
    )


def _vegetation(st: Any) -> Section | None:
    rows = st.figures.get("ndvi_rows")
    if not rows:
        return None
    cols = ["frame", "local time [h]", "vegetation share", "scored", "IoU raw", "IoU calibrated", "Otsu raw",
            "Otsu calibrated"]  # fmt: skip
    keys = [
        "frame",
        "hour",
        "vegetation_fraction",
        "scored",
        "iou_raw",
        "iou_calibrated",
        "otsu_raw",
        "otsu_calibrated",
    ]
    figs = []
    if "ndvi" in st.figures:
        rgb, nd_raw, nd_cal, m_raw, m_cal, truth, i_raw, i_cal, frame = st.figures["ndvi"]
        png = F.ndvi_figure(rgb, nd_raw, nd_cal, m_raw, m_cal, truth, iou_raw=i_raw, iou_cal=i_cal)
        figs.append(Figure(png, f"{frame}: RGB, NDVI raw / calibrated, Otsu masks, true vegetation"))
    s = st.summary
    return Section(
        "NDVI and Otsu vegetation masks (Fig. 8)",
        paragraphs=[
            "Registered 33-band cubes (calibrated reflectance, and raw counts as recorded), NDVI (eq. 14, "
            "nearest bands to 901 / 661 nm), binary Otsu; truth = any vegetation material on the RGB grid.",
            f"Mean IoU over {s.get('ndvi_frames_scored')} scored frames: raw {_fmt(s.get('ndvi_iou_raw'))}, "
            f"calibrated {_fmt(s.get('ndvi_iou_calibrated'))}.",
        ],
        tables=[Table(cols, [[r[k] for k in keys] for r in rows], caption="per frame")],
        figures=figs,
        notes=st.notes.get("vegetation", []),
    )


def _moisture(st: Any) -> Section | None:
    if "moisture" not in st.figures:
        return None
    wl, mean, std, moist, pair, scores, idx, y, slope, icpt, r2 = st.figures["moisture"]
    png = F.moisture_figure(
        wl, mean, std, moist, pair_nm=pair, pair_scores=scores, index_values=idx, moisture_values=y,
        slope=slope, intercept=icpt, r2=r2,
    )  # fmt: skip
    res = st.summary.get("moisture", {})
    cols = ["cube", "band pair [nm]", "R²", "RMSE [%]", "class accuracy", "SMC 1300/1119 R²", "SMC class accuracy"]
    rows = [
        [k, " / ".join(f"{v:.0f}" for v in r["pair_nm"]), r["r2"], r["rmse_pct"], r["class_accuracy"], r["smc_r2"],
         r["smc_class_accuracy"]]
        for k, r in res.items()
    ]  # fmt: skip
    return Section(
        "Soil testbed: spectra, band-pair choice (eq. 15), regression (Fig. 9)",
        paragraphs=[
            "Nine sand boxes (48.1 % … 0 %), three captures, calibrated and registered; moisture = mean of the ten "
            "probe readings per box. The band pair comes from the eq. 15 search between the wettest and the driest "
            "box; classes dry (< 8 %) / moist / saturated (> 40 %) with thresholds fitted on the boxes."
        ],
        tables=[Table(cols, rows, caption="regression on all box pixels")],
        figures=[Figure(png, "testbed spectra per box, band-pair scores, index → moisture fit")],
    )


def demo_sections(st: Any) -> list[Section]:
    """All report sections for a finished demo state (sections without data are left out)."""
    parts = [_table3(st), _models_figures(st), _targets(st), _vegetation(st), _moisture(st)]
    return [p for p in parts if p is not None]
