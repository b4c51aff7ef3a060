"""Sections of the demo's ``report.html``, built from the demo state (:mod:`hyperdrive.demo.run`).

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

__all__ = ["demo_sections", "plain_summary", "summary_rows"]


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return v if isinstance(v, str) else json.dumps(v)


def _pct(v: Any) -> str:
    return "—" if v is None else f"{v:.1f} %"


def _best_line(s: dict[str, Any], cam: str) -> tuple[str, str] | None:
    acc = s.get("held_out_accuracy", {}).get(cam)
    best = s.get("best_model", {}).get(cam)
    if not acc or best not in acc:
        return None
    b = acc[best]
    static, ratio = acc.get("static", {}), acc.get("ratio-weighted", {})
    oracle = acc.get("oracle", {})
    text = (
        f"{_pct(b['mean_abs_band_error_pct'])} with {best} — static white {_pct(static.get('mean_abs_band_error_pct'))}, "
        f"spectrometer ratio {_pct(ratio.get('mean_abs_band_error_pct'))}, truth floor (oracle) "
        f"{_pct(oracle.get('mean_abs_band_error_pct'))}"
    )
    return (f"{cam.upper()} reflectance error on days the models never saw (mean per band)", text)


def summary_rows(st: Any) -> list[tuple[str, str]]:
    """(label, value) rows of the key numbers shown at the top of the report, in plain language with units."""
    return [("preset / seed", f"{st.preset} / {st.seed}"), *plain_summary(st.summary)]


def plain_summary(s: dict[str, Any]) -> list[tuple[str, str]]:
    """(label, value) rows of a demo summary (``summary.json``'s ``summary``), plain language with units."""
    rows: list[tuple[str, str]] = []
    if s.get("held_out_days"):
        rows.append(("days held out of training (the drives)", ", ".join(s["held_out_days"])))
        rows.append(("days the models trained on", ", ".join(s.get("training_days", []))))
    for cam in ("vnir", "swir"):
        line = _best_line(s, cam)
        if line:
            rows.append(line)
    if s.get("ndvi_iou_calibrated") is not None:
        rows.append(("vegetation mask overlap with the truth (IoU), calibrated / raw counts / true reflectance",
                     f"{s['ndvi_iou_calibrated']:.3f} / {s.get('ndvi_iou_raw') or float('nan'):.3f} / "
                     f"{s.get('ndvi_iou_true_reflectance') or float('nan'):.3f}"))  # fmt: skip
    if s.get("moisture_r2") is not None:
        rows.append(("soil moisture fit (R²) / moisture class accuracy",
                     f"{s['moisture_r2']:.3f} / {100 * s.get('moisture_class_accuracy', float('nan')):.0f} %"))  # fmt: skip
    if s.get("registered_shape"):
        rows.append(("registered VIS–SWIR cube (rows × cols × bands)", " × ".join(map(str, s["registered_shape"]))))
    if s.get("demo_seconds_before_report") is not None:
        rows.append(("demo run time", f"{s['demo_seconds_before_report']:.0f} s"))
    return rows


def _table3(st: Any) -> Section:
    cols = ["sensor", "method", "against", "samples", "MSE", "σ", "MAE", "σ", "SAM [rad]", "σ", "bytes/pixel",
            "inference [ms]", "training [s]"]  # fmt: skip
    keys = ["sensor", "method", "against", "n_samples", "mse", "mse_std", "mae", "mae_std", "sam", "sam_std",
            "bytes_per_pixel", "inference_ms", "train_s"]  # fmt: skip
    best = ", ".join(f"{c}: {m}" for c, m in st.best.items())
    return Section(
        "Table III: white-reference models on the held-out days",
        paragraphs=[
            f"Preset {st.preset!r}, seed {st.seed}. Errors in normalized counts (MSE, MAE) and radians (SAM), "
            "σ over pixels, on the test split recorded at training time. 'noisy held-out cubes' is what the paper "
            "could measure; 'noise-free white' compares with the simulator's expected white, which no field "
            "experiment can observe.",
            f"MLP training is capped at {st.summary.get('mlp_max_epochs')} epochs in this preset (paper: 1000).",
            "Every model trains without the held-out days (the drive days); one other day validates. The model "
            "used for the drive and the testbed has the lowest noise-free error on that validation day, so the "
            f"choice never looks at the drive days. Chosen: {best}.",
        ],
        tables=[
            Table(cols, [[r[k] for k in keys] for r in st.table], caption="per method and sensor, held-out days"),
            Table(
                ["sensor", "method", "validation-day MSE", "SAM [rad]", "samples"],
                [[r["sensor"], r["method"], r["val_day_mse"], r["val_day_sam"], r["n_samples"]] for r in st.selection],
                caption="model selection on the validation day",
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
    summary = st.figures.get("target_summary")
    if not summary:
        return None
    figs = [Figure(F.accuracy_figure(summary, title="held-out days: Spectralon and grey tiles"),
                   "mean absolute per-band error of each method (blue: white models, grey: baselines, green: oracle)")]  # fmt: skip
    cols = ["camera", "method", "mean |error| [%]", "median [%]", "frames with every band within 2 %",
            "flatness (median)", *[f"day {d}" for d in st.held_out], "vs oracle [%]"]  # fmt: skip
    rows = []
    for cam, per in summary.items():
        for m, v in per.items():
            vs = float("nan") if m == "oracle" else 100 * v.get("vs_oracle_mean", float("nan"))
            rows.append([cam, m, 100 * v["mean"], 100 * v["median"], v["frames_all_bands_within_2pct"],
                         v["flatness_median"], *[100 * v["per_day_mean"].get(d, float("nan")) for d in st.held_out],
                         vs])  # fmt: skip
        wl = np.asarray(st.models[(cam, st.best[cam])].preprocessing.band_wavelength_nm)
        figs.append(Figure(F.band_error_figure(wl, {m: np.asarray(v["per_band_mean"]) for m, v in per.items()},
                                               title=f"{cam.upper()}: error per band"),
                           f"{cam}: mean absolute error per band [%]"))  # fmt: skip
    return Section(
        "Reflectance on days the models never saw: Spectralon and grey tiles (Fig. 7)",
        paragraphs=[
            "Every drive frame of the held-out days, calibrated by every white model (trained without those days) "
            "and by the baselines a user would pick instead: 'static' — eq. 1 with one fixed white capture of the "
            "campaign (the training capture nearest noon) scaled by integration time; 'ratio' — that white scaled "
            "per band by the spectrometer's nearest pixel now vs then; 'ratio-weighted' — the same with the "
            "spectrometer spectrum weighted by each band's XML response; 'oracle' — the simulator's true white and "
            "dark, the floor the truth definition leaves (tilted targets, noise).",
            "Error: |median reflectance of the target's pure sunlit pixels − true reflectance| / true reflectance, "
            "per band, averaged over bands, targets (Spectralon, grey 1, grey 3) and frames. Flatness (the paper's "
            "'within 5 % of the mean' test, which ignores the absolute level) is secondary. 'vs oracle': "
            "|median reflectance / the oracle's on the same pixels − 1|, the error of the white reference alone "
            "(the truth definition's floor cancels out).",
        ],
        tables=[Table(cols, rows, caption="held-out accuracy per method")],
        figures=figs,
        notes=st.notes.get("calibrate", []),
    )


def _vegetation(st: Any) -> Section | None:
    rows = st.figures.get("ndvi_rows")
    if not rows:
        return None
    cols = ["day", "frame", "local time [h]", "vegetation share", "scored", "IoU raw", "IoU true reflectance",
            "IoU calibrated", "Otsu raw", "Otsu calibrated"]  # fmt: skip
    keys = [
        "day",
        "frame",
        "hour",
        "vegetation_fraction",
        "scored",
        "iou_raw",
        "iou_true_reflectance",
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
            "Registered 33-band cubes (calibrated reflectance, and raw counts as recorded), NDVI (eq. 15, "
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
        "Soil testbed: spectra, band-pair choice (eq. 16), regression (Fig. 9)",
        paragraphs=[
            "Nine sand boxes (48.1 % … 0 %), three captures, calibrated and registered; moisture = mean of the ten "
            "probe readings per box. The band pair comes from the eq. 16 search between the wettest and the driest "
            "box; classes dry (< 8 %) / moist / saturated (> 40 %) with thresholds fitted on the boxes."
        ],
        tables=[Table(cols, rows, caption="regression on all box pixels")],
        figures=[Figure(png, "testbed spectra per box, band-pair scores, index → moisture fit")],
    )


def demo_sections(st: Any) -> list[Section]:
    """All report sections for a finished demo state (sections without data are left out)."""
    # what a person looks at first: held-out accuracy beside the baselines, then the maps; tables follow
    parts = [_targets(st), _vegetation(st), _moisture(st), _table3(st), _models_figures(st)]
    return [p for p in parts if p is not None]
