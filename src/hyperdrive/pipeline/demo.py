"""``hyperdrive demo``: from simulated raw data to terrain maps and an HTML report, in one call.

Stages (:data:`STAGES`, run in order, each timed and shown with a progress line):

1. ``campaigns`` — simulate a VNIR and a SWIR calibration campaign (``simulation.campaign``);
2. ``models`` — train ``mlr``, ``mlp`` and ``lowrank`` white models for both cameras;
3. ``evaluate`` — Table III numbers, error maps, radial profile, white spectra vs truth;
4. ``drive`` — simulate a short field drive over the day (HYPER DRIVE layout);
5. ``calibrate`` — stream the drive through :class:`~hyperdrive.pipeline.streaming.Calibrator`
   (``mlr`` models), register VNIR+SWIR, NDVI + Otsu against truth, Spectralon / grey tiles
   against naive min–max (eq. 1), exposure suggestions;
6. ``moisture`` — band-pair search (eq. 15) and index → moisture regression on the drive's soil
   and sand pixels with their true moisture;
7. ``report`` — ``report.html`` + ``summary.json``.

Everything is written under ``out``; nothing is opened. MLP training is capped per preset
(:data:`MLP_MAX_EPOCHS`) so the ``demo`` preset stays within minutes on two cores.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.errors import ConfigurationError
from hyperdrive.pipeline.streaming import Calibrator, normalized_difference_nearest, otsu_mask

__all__ = ["DEMO_FRAMES", "METHODS", "MLP_MAX_EPOCHS", "STAGES", "DemoResult", "run_demo"]

METHODS = ("mlr", "mlp", "lowrank")
CAMERAS = ("vnir", "swir")
#: MLP epoch cap per preset (the paper's 1000 only at paper scale) [epochs]
MLP_MAX_EPOCHS: dict[str, int] = {"tiny": 15, "demo": 100, "paper": 1000}
#: drive frames per preset [frames]
DEMO_FRAMES: dict[str, int] = {"tiny": 4, "demo": 12, "paper": 24}
#: vegetation labels for the NDVI truth (dry vegetation is not green: NDVI cannot see it)
VEGETATION = ("vegetation_healthy", "vegetation_stressed")
GREY_TRUTH_NAMES = tuple(f"checker_grey_{k}" for k in range(1, 7))


@dataclass
class DemoResult:
    """What the demo wrote and measured.

    Attributes
    ----------
    out : Path
        Output folder.
    report : Path
        ``report.html``.
    summary : dict
        Key numbers (also in ``summary.json``).
    stage_seconds : dict stage → float [s]
    """

    out: Path
    report: Path
    summary: dict[str, Any]
    stage_seconds: dict[str, float] = field(default_factory=dict)


@dataclass
class _State:
    out: Path
    preset: str
    seed: int
    show_progress: bool
    campaigns: dict[str, Path] = field(default_factory=dict)
    models: dict[tuple[str, str], Any] = field(default_factory=dict)
    table: list[dict[str, Any]] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)
    drive: Path | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    notes: dict[str, list[str]] = field(default_factory=dict)
    moisture_samples: list[tuple[NDArray[np.float32], NDArray[np.float32]]] = field(default_factory=list)


def _stage_campaigns(st: _State) -> None:
    from hyperdrive.simulation.campaign import simulate_campaign

    for k, cam in enumerate(CAMERAS):
        path = st.out / "campaigns" / f"{cam}.zarr"
        simulate_campaign(path, camera=cam, preset=st.preset, seed=st.seed + k, overwrite=True, show_progress=False)
        st.campaigns[cam] = path


def _stage_models(st: _State) -> None:
    from hyperdrive.calibration.models import train_white_model

    for cam in CAMERAS:
        for method in METHODS:
            config: dict[str, Any] = {"max_epochs": MLP_MAX_EPOCHS[st.preset]} if method == "mlp" else {}
            model = train_white_model(st.campaigns[cam], method, seed=st.seed, show_progress=st.show_progress, **config)
            model.save(st.out / "models" / f"{cam}_{method}.npz")
            st.models[(cam, method)] = model


def _stage_evaluate(st: _State) -> None:
    from hyperdrive.calibration.evaluate import evaluate_white_model
    from hyperdrive.io.campaign import open_campaign

    for cam in CAMERAS:
        campaign = open_campaign(st.campaigns[cam])
        spectra = campaign.load_small("spectrometer_counts")
        t_spec = campaign.load_small("spectrometer_integration_time_ms")
        t_cam = campaign.load_small("camera_integration_time_ms")
        k = campaign.n_samples // 2  # a midday sample for the spectra figure
        truth_sig = None
        if campaign.has_truth:
            ds = campaign.dataset
            gain = np.asarray(ds["truth_pixel_gain"].values, dtype=np.float64).mean(axis=(0, 1))
            sig = np.asarray(ds["truth_band_signal"].isel(sample=k).values, dtype=np.float64)
            base = st.models[(cam, "mlr")].preprocessing.camera_base_integration_time_ms
            truth_sig = gain * sig / campaign.camera_saturation_count * base / float(t_cam[k])
        preds = {}
        for method in METHODS:
            model = st.models[(cam, method)]
            ev = evaluate_white_model(model, campaign, subset="test")
            errs = ev.truth if ev.truth is not None else ev.noisy
            maps = ev.truth_maps if ev.truth_maps is not None else ev.maps
            st.table.append(
                {
                    "sensor": cam,
                    "method": method,
                    "against": "noise-free truth" if ev.truth is not None else "noisy held-out cubes",
                    "mse": errs.mse,
                    "mse_std": errs.mse_std,
                    "mae": errs.mae,
                    "mae_std": errs.mae_std,
                    "sam": errs.sam,
                    "sam_std": errs.sam_std,
                    "bytes_per_pixel": ev.size_bytes_per_pixel,
                    "inference_ms": 1e3 * ev.inference_seconds,
                }
            )
            st.figures.setdefault(f"maps/{cam}", {})[method] = maps.mse
            edges = np.asarray(ev.radial_edges, dtype=float)
            mse = np.array([np.nan if v is None else v for v in ev.radial_mse], dtype=float)
            st.figures.setdefault("radial", {})[f"{cam} {method}"] = (0.5 * (edges[:-1] + edges[1:]), mse)
            white = model.predict(spectra[k], float(t_spec[k]))
            preds[method] = (white - model.preprocessing.camera_dark_norm).mean(axis=(0, 1))
        wl = campaign.band_wavelength_nm
        st.figures[f"white/{cam}"] = (wl, truth_sig, preds)


def _stage_drive(st: _State) -> None:
    from hyperdrive.simulation.drive import simulate_drive

    frames = DEMO_FRAMES[st.preset]
    st.drive = simulate_drive(
        st.out / "drive",
        frames=frames,
        preset=st.preset,
        seed=st.seed,
        frame_interval_s=10 * 3600 / frames,  # spread over the day: the light changes between frames
        overwrite=True,
        show_progress=False,
    )


def _registrar(drive: dict[str, Any]) -> Any:
    try:
        from hyperdrive.registration.warp import Registrar
    except ImportError:
        return None
    h = drive["homographies"]
    return Registrar(
        tuple(drive["vnir_shape"]), tuple(drive["swir_shape"]), tuple(drive["rgb_shape"]),
        (np.asarray(h["vnir_to_rgb"]), np.asarray(h["swir_to_rgb"])),
    )  # fmt: skip


def _iou(a: NDArray[np.bool_], b: NDArray[np.bool_]) -> float:
    union = int(np.sum(a | b))
    return float(np.sum(a & b)) / union if union else 1.0


def _stage_calibrate(st: _State) -> None:
    assert st.drive is not None
    d = st.drive
    drive = json.loads((d / "drive.json").read_text())
    materials = {v: int(k) for k, v in json.loads((d / "TRUTH" / "materials.json").read_text()).items()}
    mv, ms = st.models[("vnir", "mlr")], st.models[("swir", "mlr")]
    registrar = _registrar(drive)
    cal = Calibrator(mv, ms, registrar=registrar, max_queue=64, max_skew_ns=10**9)
    meta: dict[str, dict[str, Any]] = {}
    for name in drive["frames"]:
        m = json.loads((d / "METADATA" / f"{name}.json").read_text())
        meta[name] = m
        spec = np.load(d / "SOLAR_SPECTRA" / f"{name}.npy")
        ts, tsp = int(m["timestamp_ns"]), int(m["spectrometer_timestamp_ns"])
        cal.push_spectrum("vis-nir", spec[:256], tsp, float(m["vis_nir_integration_time_ms"]))
        cal.push_spectrum("nir", spec[256:], tsp, float(m["nir_integration_time_ms"]))
        cal.push_frame("vnir", np.load(d / "VNIR_RAW" / f"{name}.npy"), ts, float(m["vnir_integration_time_ms"]))
        cal.push_frame("swir", np.load(d / "SWIR_RAW" / f"{name}.npy"), ts, float(m["swir_integration_time_ms"]))
    results = list(cal.flush())
    by_ts = {int(m["timestamp_ns"]): n for n, m in meta.items()}
    out = st.out / "calibrated"
    out.mkdir(parents=True, exist_ok=True)
    pre = mv.preprocessing
    hours, ious_raw, ious_cal = [], [], []
    targets: dict[str, dict[str, list[float]]] = {}
    truth_vals: dict[str, list[float]] = {}
    white0: NDArray[np.float64] | None = None
    veg_ids = [materials[v] for v in VEGETATION if v in materials]
    for k, r in enumerate(results):
        name = by_ts[r.frame_timestamp_ns["vnir"]]
        for cam, cube in r.reflectance.items():
            np.save(out / f"{name}_{cam}_reflectance.npy", cube)
        labels = np.load(d / "TRUTH" / f"{name}_vnir_labels.npy")
        true_refl = np.load(d / "TRUTH" / f"{name}_vnir_reflectance.npy")
        raw = np.load(d / "VNIR_RAW" / f"{name}.npy").astype(np.float32)
        raw_norm = raw / np.float32(pre.camera_saturation_count) - pre.camera_dark_norm
        wl = r.wavelength_nm["vnir"]
        nd_raw = normalized_difference_nearest(raw_norm, wl, 901.0, 661.0)
        nd_cal = normalized_difference_nearest(r.reflectance["vnir"], wl, 901.0, 661.0)
        m_raw, m_cal = otsu_mask(nd_raw), otsu_mask(nd_cal)
        truth_mask = np.isin(labels, veg_ids)
        ious_raw.append(_iou(m_raw, truth_mask))
        ious_cal.append(_iou(m_cal, truth_mask))
        np.save(out / f"{name}_ndvi.npy", nd_cal)
        if k == 0:
            st.figures["ndvi"] = (nd_raw, nd_cal, m_raw, m_cal, truth_mask, ious_raw[0], ious_cal[0])
        m = meta[name]
        hours.append(((int(m["timestamp_ns"]) // 10**9) % 86400) / 3600.0)
        spectralon = labels == materials.get("spectralon", -1)
        if white0 is None and spectralon.any():
            white0 = raw_norm[spectralon].mean(axis=0)
        for target in ("spectralon", *GREY_TRUTH_NAMES[::2]):
            mask = labels == materials.get(target, -1)
            series = targets.setdefault(target, {"calibrated": [], "min-max": []})
            if not mask.any() or white0 is None:
                series["calibrated"].append(np.nan)
                series["min-max"].append(np.nan)
                truth_vals.setdefault(target, []).append(np.nan)
                continue
            series["calibrated"].append(float(np.nanmean(r.reflectance["vnir"][mask])))
            series["min-max"].append(float(np.nanmean(raw_norm[mask] / white0)))  # eq. 1, white of frame 0
            truth_vals.setdefault(target, []).append(float(np.mean(true_refl[mask])))
        if "swir" in r.reflectance:
            moist = np.load(d / "TRUTH" / f"{name}_swir_moisture.npy")
            ok = np.isfinite(moist) & np.isfinite(r.reflectance["swir"]).all(axis=-1)
            st.moisture_samples.append((r.reflectance["swir"][ok], moist[ok]))
        if r.exposure:
            st.summary.setdefault("exposure_suggestions_ms", {}).update(
                {c: round(e.suggested_ms, 4) for c, e in r.exposure.items()}
            )
    order = np.argsort(hours)
    st.figures["targets"] = (
        np.asarray(hours)[order],
        {t: {k: np.asarray(v)[order] for k, v in s.items()} for t, s in targets.items()},
        {t: float(np.nanmean(v)) for t, v in truth_vals.items() if np.isfinite(v).any()},
    )
    s = cal.stats
    st.summary.update(
        frames=len(drive["frames"]),
        results=len(results),
        registered=bool(results and results[0].registered is not None),
        registered_shape=list(results[0].registered.shape) if results and results[0].registered is not None else None,
        ndvi_iou_raw=float(np.mean(ious_raw)) if ious_raw else None,
        ndvi_iou_calibrated=float(np.mean(ious_cal)) if ious_cal else None,
        stream_stats={"received": s.received, "calibrated": s.calibrated, "white_regenerations": s.white_regenerations},
    )
    for t, by in targets.items():
        truth = float(np.nanmean(truth_vals[t])) if np.isfinite(truth_vals[t]).any() else np.nan
        for method, vals in by.items():
            err = np.abs(np.asarray(vals) - truth) / truth if truth > 0 else np.full(len(vals), np.nan)
            if np.isfinite(err).any():
                st.summary[f"{t}_{method}_max_rel_error"] = float(np.nanmax(err))
    if registrar is None:
        st.notes.setdefault("calibrate", []).append("registration module not available: no registered cube")


def _stage_moisture(st: _State) -> None:
    if not st.moisture_samples:
        st.notes.setdefault("moisture", []).append("no soil or sand pixels with moisture truth in the drive")
        return
    x = np.concatenate([a for a, _ in st.moisture_samples])
    y = np.concatenate([b for _, b in st.moisture_samples])
    wl = np.asarray(st.models[("swir", "mlr")].preprocessing.band_wavelength_nm, dtype=float)
    dry, wet = y <= np.percentile(y, 20), y >= np.percentile(y, 80)
    pd, pw = x[dry].mean(axis=0), x[wet].mean(axis=0)
    nd = lambda p: (p[:, None] - p[None, :]) / (p[:, None] + p[None, :])  # noqa: E731
    scores = np.abs(nd(pw) - nd(pd))  # eq. 15 on the box means
    np.fill_diagonal(scores, -np.inf)
    i, j = np.unravel_index(int(np.argmax(scores)), scores.shape)
    index = (x[:, i] - x[:, j]) / (x[:, i] + x[:, j])
    slope, intercept = np.polyfit(index, y, 1)
    pred = slope * index + intercept
    r2 = 1.0 - float(np.sum((y - pred) ** 2)) / max(float(np.sum((y - y.mean()) ** 2)), 1e-12)
    levels = np.unique(np.round(y, 1))
    groups = np.digitize(y, np.quantile(y, [0.25, 0.5, 0.75]))
    mean = np.array([x[groups == g].mean(axis=0) for g in range(4) if np.any(groups == g)])
    std = np.array([x[groups == g].std(axis=0) for g in range(4) if np.any(groups == g)])
    moist = [float(y[groups == g].mean()) for g in range(4) if np.any(groups == g)]
    scores[~np.isfinite(scores)] = 0.0
    st.figures["moisture"] = (wl, mean, std, moist, (wl[i], wl[j]), scores, index, y, slope, intercept, r2)
    st.summary.update(moisture_pair_nm=[float(wl[i]), float(wl[j])], moisture_r2=r2, moisture_levels=int(levels.size))


def _stage_report(st: _State) -> Path:
    from hyperdrive.report import write_report

    sections = _sections(st)
    summary = [(k, json.dumps(v) if not isinstance(v, str) else v) for k, v in st.summary.items()]
    (st.out / "summary.json").write_text(json.dumps({"summary": st.summary, "table3": st.table}, indent=1))
    return write_report(st.out / "report.html", "hyperdrive demo report", sections, summary=summary)


def _sections(st: _State) -> list[Any]:
    from hyperdrive.report import Figure, Section, Table
    from hyperdrive.report import figures as F

    cols = ["sensor", "method", "against", "MSE", "σ", "MAE", "σ", "SAM [rad]", "σ", "bytes/pixel", "inference [ms]"]
    keys = ["sensor", "method", "against", "mse", "mse_std", "mae", "mae_std", "sam", "sam_std", "bytes_per_pixel"]
    rows = [[r[k] for k in keys] + [r["inference_ms"]] for r in st.table]
    out = [
        Section(
            "Table III: white-reference models on held-out samples",
            paragraphs=[
                f"Preset {st.preset!r}, seed {st.seed}. Errors in normalized counts (MSE, MAE) and radians "
                "(SAM: mean spectral angle per pixel, averaged over pixels); σ over pixels.",
                f"MLP training is capped at {MLP_MAX_EPOCHS[st.preset]} epochs in this preset.",
            ],
            tables=[Table(cols, rows, caption="per method and sensor")],
        )
    ]
    figs = []
    for cam in CAMERAS:
        if f"maps/{cam}" in st.figures:
            figs.append(Figure(F.error_maps_figure(st.figures[f"maps/{cam}"]), f"{cam}: per-pixel MSE maps"))
    if "radial" in st.figures:
        figs.append(Figure(F.radial_profile_figure(st.figures["radial"]), "radial error profile"))
    for cam in CAMERAS:
        if f"white/{cam}" in st.figures:
            wl, truth, preds = st.figures[f"white/{cam}"]
            if truth is not None:
                png = F.white_spectra_figure(wl, truth, preds, title=f"{cam}: image-mean white above dark, midday")
                figs.append(Figure(png, f"{cam}: white spectra predicted vs true"))
    out.append(Section("Error maps, radial profile and white spectra", figures=figs))
    if "targets" in st.figures:
        hours, series, truth = st.figures["targets"]
        png = F.targets_figure(hours, series, truth=truth, title="VNIR, mean over bands")
        out.append(
            Section(
                "Spectralon and grey tiles over the day",
                paragraphs=[
                    "Calibrated (spectrometer-driven white) vs naive min–max (eq. 1) with the white of the first frame."
                ],
                figures=[Figure(png, "target recovery; thin lines: true reflectance")],
                notes=st.notes.get("calibrate", []),
            )
        )
    if "ndvi" in st.figures:
        nd_raw, nd_cal, m_raw, m_cal, truth, i_raw, i_cal = st.figures["ndvi"]
        png = F.ndvi_figure(None, nd_raw, nd_cal, m_raw, m_cal, truth, iou_raw=i_raw, iou_cal=i_cal)
        txt = f"Mean IoU over frames: raw {st.summary.get('ndvi_iou_raw')}, calibrated {st.summary.get('ndvi_iou_calibrated')}."
        out.append(Section("NDVI and Otsu vegetation masks", paragraphs=[txt], figures=[Figure(png, "first frame")]))
    if "moisture" in st.figures:
        wl, mean, std, moist, pair, scores, idx, y, slope, icpt, r2 = st.figures["moisture"]
        png = F.moisture_figure(
            wl, mean, std, moist, pair_nm=pair, pair_scores=scores, index_values=idx, moisture_values=y,
            slope=slope, intercept=icpt, r2=r2,
        )  # fmt: skip
        out.append(
            Section(
                "Soil moisture: spectra, band-pair choice (eq. 15), regression",
                paragraphs=["SWIR soil and sand pixels of the drive grouped by true moisture quartile."],
                figures=[Figure(png, "moisture")],
                notes=st.notes.get("moisture", []),
            )
        )
    return out


#: the demo's stages in order: name → function of the shared state
STAGES: dict[str, Callable[[_State], Any]] = {
    "campaigns": _stage_campaigns,
    "models": _stage_models,
    "evaluate": _stage_evaluate,
    "drive": _stage_drive,
    "calibrate": _stage_calibrate,
    "moisture": _stage_moisture,
    "report": _stage_report,
}


def run_demo(
    out: str | Path = "hyperdrive-demo", *, preset: str = "demo", seed: int = 0, show_progress: bool = True
) -> DemoResult:
    """Run every stage of the demo and write its outputs under ``out``.

    Parameters
    ----------
    out : str or Path
        Output folder (created; existing demo outputs are overwritten).
    preset : {"tiny", "demo", "paper"}
        Sizes of the simulated data (see ``simulation.presets``) and the MLP epoch cap.
    seed : int
        Seeds every simulation and training; same seed → same outputs.
    show_progress : bool
        One status line per stage on stderr.

    Returns
    -------
    DemoResult
    """
    if preset not in MLP_MAX_EPOCHS:
        raise ConfigurationError(f"unknown demo preset {preset!r}; choose one of {sorted(MLP_MAX_EPOCHS)}")
    out_p = Path(out)
    out_p.mkdir(parents=True, exist_ok=True)
    st = _State(out_p, preset, int(seed), show_progress)
    seconds: dict[str, float] = {}
    report = out_p / "report.html"
    from rich.console import Console

    console = Console(stderr=True, quiet=not show_progress)
    for k, (name, fn) in enumerate(STAGES.items(), start=1):
        start = time.perf_counter()
        if name == "report":
            st.summary["demo_seconds_before_report"] = round(sum(seconds.values()), 1)
        value = fn(st)
        seconds[name] = time.perf_counter() - start
        console.print(f"[{k}/{len(STAGES)}] {name}: {seconds[name]:.1f} s")
        if name == "report":
            report = value
    sys.stderr.flush()
    return DemoResult(out_p, report, st.summary, seconds)
