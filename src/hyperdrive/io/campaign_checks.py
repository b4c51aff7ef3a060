"""Pass-1 decisions of a campaign build: pairing by time, then the quality control of each candidate.

:func:`pair_and_check` pairs the candidate frames of a :class:`~hyperdrive.io.campaign_build.BuildState`
with spectrometer readings (bounded skew) and applies :mod:`~hyperdrive.io.campaign_qc`: saturation,
panel shape, illumination ratio, each sample judged against the darks at its integration time and
nearest temperature (:class:`DarkRef`). Appends borrow the store's samples where the new frames are
too few to judge by themselves.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.io.campaign import Campaign
from hyperdrive.io.campaign_qc import band_image, block_shape, image_blocks, ratio_outliers, shape_deviation
from hyperdrive.io.campaign_sources import SourceError
from hyperdrive.io.pairing import pair_nearest, seconds_to_ns

if TYPE_CHECKING:
    from hyperdrive.io.campaign_candidates import BuildState, Candidate

__all__ = ["MIN_SHAPE_REFERENCE", "DarkRef", "pair_and_check"]

#: fewer new frames than this borrow the existing store's samples for the median white shape
MIN_SHAPE_REFERENCE = 8


def pair_and_check(
    b: BuildState,
    darks: dict[str, Any],
    max_skew_s: float,
    min_interval_s: float | None,
    existing: Campaign | None = None,
) -> list[Candidate]:
    q = b.q
    if not b.candidates:
        return []
    if not b.spectra:
        raise SourceError(
            f"no {b.spec_model.name} spectrometer readings in the sources; the {b.camera} camera is calibrated against them"
        )
    times = np.array([s.timestamp_ns for s in b.spectra], dtype=np.int64)
    pairing = pair_nearest([c.rec.timestamp_ns for c in b.candidates], times, max_skew_ns=seconds_to_ns(max_skew_s))
    if pairing.n_dropped == len(b.candidates):
        raise SourceError(
            f"no {b.spec_model.name} reading within {max_skew_s} s of any {b.camera} frame; check the clocks or "
            "raise max_skew_s (CLI: --max-skew-s)"
        )
    alive: list[Candidate] = []
    for c, j, skew in zip(b.candidates, pairing.index, pairing.skew_ns, strict=True):
        if j < 0:
            near = int(np.min(np.abs(times - c.rec.timestamp_ns)))
            b._reject(c.rec, "skew", f"nearest reading {near / 1e9:.3f} s away (max {max_skew_s} s)")
            continue
        c.spectrum, c.skew_ns = b.spectra[int(j)], int(skew)
        if c.saturated > q.max_saturated_fraction:
            b._reject(
                c.rec,
                "saturated",
                f"{100 * c.saturated:.2f} % of values saturated (max {100 * q.max_saturated_fraction:.2f} %)",
            )
            continue
        alive.append(c)
    cam_ref = DarkRef(darks["camera"], lambda d: image_blocks(band_image(d)))
    spec_ref = DarkRef(darks["spectrometer"], lambda d: np.asarray([float(np.mean(d))]))

    def cam_dark(t_ms: float, temp: float | None) -> NDArray[np.float64]:
        return cam_ref.get(t_ms, temp)

    # signal of the brighter part of the panel (90th percentile of the dark-subtracted blocks):
    # a shadow or a person lowers the mean, not this
    signal = {
        id(c): float(np.percentile(c.blocks - cam_dark(b._cam_time(c.rec), c.rec.temperature_c), 90)) for c in alive
    }
    # below `low` dark-subtracted counts the shape and the ratio are noise: those checks abstain
    low = q.min_signal_fraction * float(np.median(list(signal.values()))) if signal else 0.0
    judged = [c for c in alive if signal[id(c)] >= low]
    shapes = [c.blocks - cam_dark(b._cam_time(c.rec), c.rec.temperature_c) for c in judged]
    if judged and len(judged) < MIN_SHAPE_REFERENCE and existing is not None:
        # too few new frames for a median white shape of their own: the store's samples join it
        picks = np.unique(np.linspace(0, existing.n_samples - 1, MIN_SHAPE_REFERENCE * 2).round().astype(int))
        t_old = existing.load_small("camera_integration_time_ms")
        for i in picks:
            cube = np.asarray(existing.dataset["camera_counts"][int(i)].values)
            shapes.append(block_shape(cube) - cam_dark(float(t_old[int(i)]), None))
    dev = dict(zip(map(id, judged), shape_deviation(np.stack(shapes))[: len(judged)], strict=True)) if judged else {}
    kept: list[Candidate] = []
    floor = q.no_signal_fraction * float(np.median(list(signal.values()))) if signal else 0.0
    for c in alive:
        d = dev.get(id(c))
        if signal[id(c)] < floor:
            b._reject(
                c.rec,
                "panel_shape",
                f"no white panel in view: signal {signal[id(c)]:.1f} counts above the dark "
                f"(< {100 * q.no_signal_fraction:.0f} % of the build's median)",
            )
            continue
        if d is None:
            b._ignore("low_signal_checks_undecided")
        elif d > q.shape_tolerance:
            b._reject(
                c.rec, "panel_shape", f"block deviation {d:.3f} from the median white shape (max {q.shape_tolerance})"
            )
            continue
        kept.append(c)

    def log_ratio(cam_mean: float, t_cam: float, temp: float | None, spec_mean: float, t_spec: float) -> float:
        mean_signal = cam_mean - float(cam_dark(t_cam, temp).mean())
        num, den = mean_signal / t_cam, (spec_mean - float(spec_ref.get(t_spec, None)[0])) / t_spec
        return float(np.log(num / den)) if mean_signal >= low and den > 0 else float("nan")

    ratio: list[float] = []
    r_times = [c.rec.timestamp_ns for c in kept]
    for c in kept:
        assert c.spectrum is not None
        t_s = c.spectrum.integration_time_ms or b.spec_model.default_integration_time_ms
        ratio.append(log_ratio(c.mean, b._cam_time(c.rec), c.rec.temperature_c, float(c.spectrum.counts.mean()), t_s))
    if existing is not None and kept:
        # the store's samples are neighbours too (a re-append or a short day has few of its own)
        t_old_ns, r_old = _store_ratios(existing, log_ratio)
        r_times, ratio = [*r_times, *t_old_ns], [*ratio, *r_old]
    devr = ratio_outliers(r_times, ratio, tolerance=q.ratio_tolerance)[: len(kept)] if kept else np.zeros(0)
    final: list[Candidate] = []
    for c, d in zip(kept, devr, strict=True):
        if np.isnan(d):
            b._ignore("illumination_check_undecided")
        elif d > q.ratio_tolerance:
            b._reject(
                c.rec,
                "illumination_changed",
                f"camera/spectrometer ratio {np.exp(d):.2f}× off its neighbours (max {np.exp(q.ratio_tolerance):.2f}×)",
            )
            continue
        final.append(c)
    final.sort(key=lambda c: c.rec.timestamp_ns)
    if min_interval_s is not None:
        spaced, last = [], None
        for c in final:
            if last is not None and c.rec.timestamp_ns - last < round(min_interval_s * 1e9):
                b._ignore("closer_than_min_interval")
                continue
            spaced.append(c)
            last = c.rec.timestamp_ns
        final = spaced
    return final


class DarkRef:
    """Dark reference of a sample: the darks at its integration time (±1 %), nearest in temperature.

    Darks at other integration times or temperatures differ by more than a dim white's signal, so
    each sample is compared with the darks that match it (all darks when none match).
    """

    def __init__(self, darks: tuple[NDArray[np.generic], list[str], dict[str, NDArray[np.generic]]], reduce: Any):
        self.counts = darks[0]
        self.t_ms = np.asarray(darks[2]["integration_time_ms"], np.float64)
        self.temp = np.asarray(darks[2]["temperature_c"], np.float64)
        self.reduce = reduce
        self.cache: dict[tuple[int, ...], NDArray[np.float64]] = {}

    def get(self, t_ms: float, temp_c: float | None) -> NDArray[np.float64]:
        idx = np.flatnonzero(np.abs(self.t_ms - t_ms) <= 0.01 * t_ms)
        if idx.size == 0:
            idx = np.arange(self.t_ms.size)
        known = idx[np.isfinite(self.temp[idx])]
        if temp_c is not None and np.isfinite(temp_c) and known.size:
            gap = np.abs(self.temp[known] - temp_c)
            idx = known[gap <= gap.min() + 1.0]
        key = tuple(int(i) for i in idx)
        if key not in self.cache:
            self.cache[key] = np.asarray(self.reduce(np.asarray(self.counts[idx], np.float64).mean(axis=0)))
        return self.cache[key]


def _store_ratios(existing: Campaign, log_ratio: Any) -> tuple[list[int], list[float]]:
    """Sample times [ns] and log brightness ratios of a store (cube means read where not stored)."""
    ds = existing.dataset
    cam_mean = (
        np.asarray(ds["camera_mean_counts"].values, np.float64)
        if "camera_mean_counts" in ds
        else np.full(existing.n_samples, np.nan)
    )
    for i in np.flatnonzero(~np.isfinite(cam_mean)):
        cam_mean[i] = float(np.asarray(ds["camera_counts"][int(i)].values).mean(dtype=np.float64))
    spec_mean = existing.load_small("spectrometer_counts").astype(np.float64).mean(axis=1)
    t_cam = existing.load_small("camera_integration_time_ms")
    t_spec = existing.load_small("spectrometer_integration_time_ms")
    temps = ds["camera_temperature_c"].values if "camera_temperature_c" in ds else np.full(existing.n_samples, np.nan)
    ratios = [
        log_ratio(float(a), float(b), float(e) if np.isfinite(e) else None, float(c), float(d))
        for a, b, e, c, d in zip(cam_mean, t_cam, temps, spec_mean, t_spec, strict=True)
    ]
    return [int(t) for t in existing.time_ns], ratios
