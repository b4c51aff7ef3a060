"""Figures of the HTML report, drawn with matplotlib's Agg backend into PNG bytes.

Each function takes plain arrays (documented shapes and units) and returns the PNG as ``bytes``;
none touches the screen or a file. They mirror the paper's figures: error maps and the radial
error profile (Section V), white spectra predicted vs true, Spectralon / grey-tile recovery against
naive min–max normalization (Fig. 7), NDVI raw vs calibrated with Otsu masks (Fig. 8), and the soil
testbed spectra, band-pair choice and regression (Fig. 9).
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive._extras import require_extra

require_extra("report")  # matplotlib: a missing one is a MissingExtraError naming the extra

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

__all__ = [
    "FIGURE_DPI",
    "accuracy_figure",
    "band_error_figure",
    "error_maps_figure",
    "moisture_figure",
    "ndvi_figure",
    "radial_profile_figure",
    "to_png",
    "white_spectra_figure",
]

#: resolution of every report figure [dots per inch]
FIGURE_DPI = 80


def to_png(fig: Figure) -> bytes:
    """Render ``fig`` to PNG bytes and close it (deterministic: no timestamps in the metadata)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=FIGURE_DPI, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def error_maps_figure(maps: Mapping[str, NDArray[np.floating[Any]]], *, title: str = "per-pixel MSE") -> bytes:
    """One panel per model: a (rows, cols) error map [normalized counts²], shared colour scale.

    Parameters
    ----------
    maps : dict label → (rows, cols) array
        Error maps, e.g. ``{"vnir mlr": mse_map}``.
    title : str
        Colour-bar label.
    """
    labels = list(maps)
    n = max(len(labels), 1)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 2.6), squeeze=False)
    finite = [np.asarray(m)[np.isfinite(m)] for m in maps.values()]
    vmax = max((float(np.percentile(v, 99)) for v in finite if v.size), default=1.0)
    for ax, label in zip(axes[0], labels, strict=False):
        im = ax.imshow(np.asarray(maps[label]), cmap="magma", vmin=0.0, vmax=vmax or 1.0)
        ax.set_title(label, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label=title)
    return to_png(fig)


def radial_profile_figure(
    profiles: Mapping[str, tuple[NDArray[np.floating[Any]], NDArray[np.floating[Any]]]],
) -> bytes:
    """Error against distance from the image centre, one line per model.

    Parameters
    ----------
    profiles : dict label → (radius, error)
        ``radius`` (n,) as a fraction of the half-diagonal [0–1], ``error`` (n,) mean MSE in that
        ring [normalized counts²].
    """
    fig, ax = plt.subplots(figsize=(5.0, 3.0))
    for label, (r, e) in profiles.items():
        ax.plot(np.asarray(r), np.asarray(e), marker=".", label=label)
    ax.set_xlabel("distance from centre [fraction of half-diagonal]")
    ax.set_ylabel("MSE")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return to_png(fig)


def white_spectra_figure(
    wavelength_nm: NDArray[np.floating[Any]],
    truth: NDArray[np.floating[Any]],
    predictions: Mapping[str, NDArray[np.floating[Any]]],
    *,
    title: str = "",
) -> bytes:
    """White-reference spectrum of one pixel (or the image mean), true vs each model.

    Parameters
    ----------
    wavelength_nm : (bands,) array [nm]
    truth : (bands,) array
        Noise-free white [normalized counts].
    predictions : dict method → (bands,) array [normalized counts]
    """
    fig, ax = plt.subplots(figsize=(5.0, 3.0))
    ax.plot(wavelength_nm, truth, "k-", lw=2.0, label="true (noise-free)")
    for label, p in predictions.items():
        ax.plot(wavelength_nm, p, marker="o", ms=3, lw=1.0, label=label)
    ax.set_xlabel("wavelength [nm]")
    ax.set_ylabel("white [normalized counts]")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return to_png(fig)


def accuracy_figure(summary: Mapping[str, Mapping[str, Mapping[str, Any]]], *, title: str = "") -> bytes:
    """Held-out accuracy of every method per camera: mean absolute per-band error [%] as bars.

    Parameters
    ----------
    summary : dict camera → {method → {"mean": float, "median": float, ...}}
        :func:`hyperdrive.evaluation.summarize` output (errors as fractions).
    """
    cams = list(summary)
    methods = list(next(iter(summary.values()))) if summary else []
    fig, axes = plt.subplots(1, max(len(cams), 1), figsize=(3.4 * max(len(cams), 1), 3.2), squeeze=False)
    for ax, cam in zip(axes[0], cams, strict=False):
        vals = [100.0 * summary[cam][m]["mean"] for m in methods if m in summary[cam]]
        names = [m for m in methods if m in summary[cam]]
        colors = ["#4c72b0" if m not in ("static", "ratio", "ratio-weighted", "oracle") else
                  ("#999999" if m != "oracle" else "#55a868") for m in names]  # fmt: skip
        ax.barh(names[::-1], vals[::-1], color=colors[::-1])
        for y, v in enumerate(vals[::-1]):
            ax.text(v, y, f" {v:.1f}", va="center", fontsize=7)
        ax.set_xscale("log")
        ax.set_xlabel("mean |error| per band [%] (log)")
        ax.set_title(cam.upper(), fontsize=9)
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle(title, fontsize=9)
    return to_png(fig)


def band_error_figure(
    wavelength_nm: NDArray[np.floating[Any]], per_band: Mapping[str, NDArray[np.floating[Any]]], *, title: str = ""
) -> bytes:
    """Mean absolute error per band [%] of each method against wavelength [nm]."""
    fig, ax = plt.subplots(figsize=(6.0, 3.0))
    for method, values in per_band.items():
        ax.plot(wavelength_nm, 100.0 * np.asarray(values), marker=".", label=method,
                ls="--" if method in ("static", "ratio", "ratio-weighted", "oracle") else "-")  # fmt: skip
    ax.set_yscale("log")
    ax.set_xlabel("wavelength [nm]")
    ax.set_ylabel("mean |error| [%]")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=3)
    return to_png(fig)


def ndvi_figure(
    rgb: NDArray[np.floating[Any]] | None,
    ndvi_raw: NDArray[np.floating[Any]],
    ndvi_cal: NDArray[np.floating[Any]],
    mask_raw: NDArray[np.bool_],
    mask_cal: NDArray[np.bool_],
    mask_truth: NDArray[np.bool_] | None,
    *,
    iou_raw: float | None = None,
    iou_cal: float | None = None,
) -> bytes:
    """The paper's Fig. 8 row: RGB, NDVI raw / calibrated, Otsu raw / calibrated, truth.

    Parameters
    ----------
    rgb : (rows, cols, 3) array in [0, 1], optional
    ndvi_raw, ndvi_cal : (rows, cols) arrays [−1, 1]
    mask_raw, mask_cal : (rows, cols) bool
        Otsu vegetation masks.
    mask_truth : (rows, cols) bool, optional
        True vegetation.
    iou_raw, iou_cal : float, optional
        Intersection over union with the truth [0–1].
    """
    panels: list[tuple[str, NDArray[Any], dict[str, Any]]] = []
    if rgb is not None:
        panels.append(("RGB", np.clip(np.asarray(rgb, dtype=float), 0, 1), {}))
    nd = {"cmap": "RdYlGn", "vmin": -1.0, "vmax": 1.0}
    panels.append(("NDVI raw", ndvi_raw, nd))
    panels.append(("NDVI calibrated", ndvi_cal, nd))
    iou = lambda v: "" if v is None else f" (IoU {v:.3f})"  # noqa: E731
    panels.append(("Otsu raw" + iou(iou_raw), mask_raw.astype(float), {"cmap": "viridis"}))
    panels.append(("Otsu calibrated" + iou(iou_cal), mask_cal.astype(float), {"cmap": "viridis"}))
    if mask_truth is not None:
        panels.append(("true vegetation", mask_truth.astype(float), {"cmap": "viridis"}))
    fig, axes = plt.subplots(1, len(panels), figsize=(2.6 * len(panels), 2.4), squeeze=False)
    for ax, (label, img, kw) in zip(axes[0], panels, strict=True):
        ax.imshow(img, **kw)
        ax.set_title(label, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    return to_png(fig)


def moisture_figure(
    wavelength_nm: NDArray[np.floating[Any]],
    box_mean: NDArray[np.floating[Any]],
    box_std: NDArray[np.floating[Any]],
    box_moisture: Sequence[float],
    *,
    pair_nm: tuple[float, float],
    pair_scores: NDArray[np.floating[Any]] | None,
    index_values: NDArray[np.floating[Any]],
    moisture_values: NDArray[np.floating[Any]],
    slope: float,
    intercept: float,
    r2: float,
) -> bytes:
    """Fig. 9: testbed spectra per box, band-pair scores (eq. 16) and the index → moisture fit.

    Parameters
    ----------
    wavelength_nm : (bands,) array [nm]
    box_mean, box_std : (n_boxes, bands) arrays
        Mean and σ of the reflectance of each box [0–1].
    box_moisture : (n_boxes,) sequence
        Probe moisture of each box [%].
    pair_nm : (float, float)
        Chosen band pair (i, j) [nm].
    pair_scores : (bands, bands) array, optional
        Objective f(i, j) of eq. 16.
    index_values, moisture_values : (n,) arrays
        Index per sample [unitless] and its moisture [%] for the regression panel.
    slope, intercept, r2 : float
        Fitted line moisture = slope · index + intercept [%], and its R².
    """
    fig, axes = plt.subplots(1, 3, figsize=(13.0, 3.4))
    cmap = plt.get_cmap("viridis")
    mmax = max(max(box_moisture), 1e-9)
    for k, m in enumerate(box_moisture):
        c = cmap(m / mmax)
        axes[0].plot(wavelength_nm, box_mean[k], color=c, label=f"{m:.1f} %")
        axes[0].fill_between(wavelength_nm, box_mean[k] - box_std[k], box_mean[k] + box_std[k], color=c, alpha=0.15)
    for w in pair_nm:
        axes[0].axvline(w, color="k", lw=0.6, ls=":")
    axes[0].set_xlabel("wavelength [nm]")
    axes[0].set_ylabel("reflectance")
    axes[0].legend(fontsize=6, ncol=2)
    axes[0].set_title("testbed spectra per box (±1σ)", fontsize=9)
    if pair_scores is not None:
        im = axes[1].imshow(
            pair_scores,
            origin="lower",
            cmap="cividis",
            extent=(wavelength_nm[0], wavelength_nm[-1], wavelength_nm[0], wavelength_nm[-1]),
            aspect="auto",
        )
        axes[1].plot([pair_nm[1]], [pair_nm[0]], "r+", ms=12)
        fig.colorbar(im, ax=axes[1], shrink=0.8, label="f(i, j) (eq. 16)")
        axes[1].set_xlabel("band j [nm]")
        axes[1].set_ylabel("band i [nm]")
    axes[1].set_title(f"band-pair search: {pair_nm[0]:.0f} / {pair_nm[1]:.0f} nm", fontsize=9)
    axes[2].scatter(index_values, moisture_values, s=8, alpha=0.6)
    xs = np.linspace(float(np.min(index_values)), float(np.max(index_values)), 50)
    axes[2].plot(xs, slope * xs + intercept, "r-", label=f"fit, R² = {r2:.3f}")
    axes[2].set_xlabel("moisture index")
    axes[2].set_ylabel("moisture [%]")
    axes[2].legend(fontsize=8)
    axes[2].set_title("index → moisture regression", fontsize=9)
    return to_png(fig)
