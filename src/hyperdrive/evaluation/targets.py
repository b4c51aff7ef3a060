"""Reflectance targets of a drive scored against the truth: per band, per target, per frame.

The score of a target in one band is the absolute relative error of its median reflectance,
``|median(R) − ρ| / ρ``, over the target's pure sunlit pixels (:func:`target_masks`), with ρ the
target's true reflectance in that band. Flatness (the paper's "within 5 % of the mean" test, which
ignores the absolute level) is kept as a secondary number: the largest band deviation from the
target's own spectral mean.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.calibration.attitude import Attitude
from hyperdrive.errors import InputError
from hyperdrive.evaluation.references import FrameData

__all__ = ["SCORED_TARGETS", "drive_frames", "score_frame", "target_band_errors", "target_masks"]

#: targets scored (issue 10: Spectralon and the grey patches 1 and 3 of the colour checker)
SCORED_TARGETS = ("spectralon", "checker_grey_1", "checker_grey_3")


def target_masks(
    labels: NDArray[np.integer[Any]],
    shadow: NDArray[np.bool_],
    ids: dict[str, int],
    targets: tuple[str, ...] = SCORED_TARGETS,
) -> dict[str, NDArray[np.bool_]]:
    """Pure, sunlit pixels of each target: its label eroded by one pixel (no mixed edge pixels)."""
    from scipy import ndimage

    masks = {}
    for t in targets:
        if t not in ids:
            continue
        m = ndimage.binary_erosion((labels == ids[t]) & ~shadow)
        if m.sum() >= 1:
            masks[t] = m
    return masks


def target_band_errors(
    reflectance: NDArray[np.floating[Any]], truth: NDArray[np.floating[Any]], masks: dict[str, NDArray[np.bool_]]
) -> dict[str, dict[str, Any]]:
    """Per target: measured and true median reflectance per band, absolute relative error, flatness.

    Parameters
    ----------
    reflectance, truth : (rows, cols, bands) ndarray
        Calibrated and true reflectance [unitless].
    masks : dict of str → (rows, cols) bool ndarray

    Returns
    -------
    dict
        target → ``{"measured": (bands,), "known": (bands,), "rel_error": (bands,), "abs_rel_error": (bands,),
        "flatness": float}`` (``rel_error`` signed: positive reads high); a band with no finite pixel has NaN
        error.
    """
    if reflectance.shape != truth.shape:
        raise InputError(f"reflectance {reflectance.shape} and truth {truth.shape} differ in shape")
    out: dict[str, dict[str, Any]] = {}
    for t, m in masks.items():
        px = reflectance[m].astype(np.float64)
        known = np.median(truth[m].astype(np.float64), axis=0)
        measured = np.full(px.shape[1], np.nan)
        ok = np.isfinite(px).any(axis=0)
        measured[ok] = np.nanmedian(px[:, ok], axis=0)
        signed = (measured - known) / np.maximum(known, 1e-6)
        err = np.abs(signed)
        mean = np.nanmean(measured) if ok.any() else np.nan
        flat = float(np.nanmax(np.abs(measured / mean - known / known.mean()))) if ok.any() else np.nan
        out[t] = {"measured": measured, "known": known, "rel_error": signed, "abs_rel_error": err, "flatness": flat}
    return out


def _hour(metadata: dict[str, Any], utc_offset_h: float = -4.0) -> float:
    return float(((int(metadata["timestamp_ns"]) // 10**9 + round(utc_offset_h * 3600)) % 86400) / 3600.0)


def drive_frames(folder: str | Path, camera: str) -> Iterator[tuple[FrameData, dict[str, Any]]]:
    """Frames of a simulated drive with what scoring needs: ``(FrameData, info)``.

    ``info`` holds ``hour`` (local) [h], ``truth`` (rows, cols, bands) true reflectance and ``masks``.
    """
    from hyperdrive.io.dataset import open_dataset

    root = Path(folder)
    truth_dir = root / "TRUTH"
    if not (truth_dir / "materials.json").is_file():
        raise InputError(
            f"{root}: no TRUTH/materials.json; scoring needs a simulated drive (hyperdrive simulate drive)"
        )
    ids = {v: int(k) for k, v in json.loads((truth_dir / "materials.json").read_text()).items()}
    spectrometer = {"vnir": "vis-nir", "swir": "nir"}[camera]
    for frame in open_dataset(root):
        n = frame.name
        t_cam = frame.integration_time_ms(camera)
        t_spec = frame.integration_time_ms(spectrometer)
        assert t_cam is not None
        assert t_spec is not None
        t_ns = int(frame.metadata.get("spectrometer_timestamp_ns", frame.metadata["timestamp_ns"]))
        white_p, dark_p = truth_dir / f"{n}_{camera}_white.npy", truth_dir / f"{n}_{camera}_dark.npy"
        data = FrameData(
            n,
            camera,
            frame.cube(camera),
            float(t_cam),
            frame.spectrum_for(camera),
            float(t_spec),
            np.load(white_p) if white_p.is_file() else None,
            np.load(dark_p) if dark_p.is_file() else None,
            None if frame.metadata.get("temperature_c") is None else float(frame.metadata["temperature_c"]),
            Attitude.from_metadata(frame.metadata, t_ns),
            t_ns,
        )
        labels = np.load(truth_dir / f"{n}_{camera}_labels.npy")
        shadow = np.load(truth_dir / f"{n}_{camera}_shadow.npy")
        info = {
            "hour": _hour(frame.metadata),
            "truth": np.load(truth_dir / f"{n}_{camera}_reflectance.npy"),
            "masks": target_masks(labels, shadow, ids),
            "cloud_optical_depth": frame.metadata.get("cloud_optical_depth"),
        }
        yield data, info


def score_frame(
    frame: FrameData, info: dict[str, Any], calibrators: dict[str, Callable[[FrameData], NDArray[np.float32]]]
) -> list[dict[str, Any]]:
    """One row per (calibrator, target) of a frame: per-band errors and their mean, flatness.

    With an ``"oracle"`` among the calibrators, each row also holds ``abs_error_vs_oracle`` per band:
    ``|median(R) / median(R_oracle) − 1|``, the error of the white reference alone (what a perfect white
    and dark would have given on the same pixels; the truth definition's floor — tilted targets, mixed
    light — cancels out).
    """
    rows: list[dict[str, Any]] = []
    if not info["masks"]:
        return rows
    scored = {method: target_band_errors(fn(frame), info["truth"], info["masks"]) for method, fn in calibrators.items()}
    oracle = scored.get("oracle")
    for method, scores in scored.items():
        for target, sc in scores.items():
            extra: dict[str, Any] = {}
            if oracle is not None and target in oracle:
                vs = np.abs(
                    sc["measured"] / np.where(oracle[target]["measured"] > 0, oracle[target]["measured"], np.nan) - 1
                )
                extra = {
                    "abs_error_vs_oracle": [float(v) for v in vs],
                    "mean_abs_error_vs_oracle": _finite_stat(np.mean, vs),
                }
            rows.append(
                {
                    "frame": frame.name,
                    "camera": frame.camera,
                    "hour": round(info["hour"], 3),
                    "method": method,
                    "target": target,
                    "abs_rel_error": [float(v) for v in sc["abs_rel_error"]],
                    "mean_abs_rel_error": _finite_stat(np.mean, sc["abs_rel_error"]),
                    "max_abs_rel_error": _finite_stat(np.max, sc["abs_rel_error"]),
                    "mean_rel_error": _finite_stat(np.mean, sc["rel_error"]),
                    "flatness": sc["flatness"],
                    "cloud_optical_depth": info.get("cloud_optical_depth"),
                    **extra,
                }
            )
    return rows


def _finite_stat(fn: Callable[[NDArray[np.float64]], Any], values: NDArray[np.floating[Any]]) -> float:
    """``fn`` over the finite values (NaN when none: a target every pixel of which a method left NaN)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(fn(v)) if v.size else float("nan")
