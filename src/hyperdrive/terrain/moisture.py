"""Soil moisture from a normalized-difference index (paper Section VII-B, eqs. 16–17).

1. :func:`band_pair_search` — eq. 16: over all band pairs i ≠ j, the L2 distance between the
   per-pixel index vectors of the wet and the dry pixel sets; the pair with the largest distance wins.
2. :func:`fit_moisture_model` — linear regression moisture % = slope · index + intercept, with R²
   and residuals, and dry / moist / saturated thresholds fitted from labelled boxes.
3. :class:`SoilMoistureModels` — one fitted model per soil label (the paper's future work), saved as
   JSON (never pickle) and reloadable.

Unequal wet/dry set sizes (eq. 16 needs two vectors of one length): ``pairing="quantile"`` (default)
compares the sorted index values of both sets at the same ``n = min(n_wet, n_dry)`` quantile levels,
an order-free comparison of the two distributions; ``"paired"`` requires equal sizes and compares
pixel k with pixel k (eq. 16 literally); ``"mean"`` compares the mean index values. All three return
an RMS (the L2 norm divided by √n), so scores do not grow with the number of pixels.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive._util import atomic_path
from hyperdrive.errors import ConfigurationError, InputError, ModelFileError
from hyperdrive.terrain.indices import normalized_difference

__all__ = [
    "MOISTURE_CLASSES",
    "PAIRINGS",
    "BandPairSearch",
    "MoistureModel",
    "SoilMoistureModels",
    "band_pair_search",
    "fit_class_thresholds",
    "fit_moisture_model",
    "load_moisture_models",
]

#: the three classes the paper proposes, driest first
MOISTURE_CLASSES: tuple[str, ...] = ("dry", "moist", "saturated")

_FORMAT = "hyperdrive-soil-moisture"
_VERSION = 1


def _pair_indices(pixels: NDArray[np.float64]) -> NDArray[np.float64]:
    # (n, B) → (n, B, B): ND[k, i, j] = (p_i − p_j) / (p_i + p_j), NaN for a zero denominator
    a = pixels[:, :, None]
    b = pixels[:, None, :]
    den = a + b
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (a - b) / den
    out[den == 0] = np.nan
    return out


def _linear_quantiles(values: NDArray[np.float64], levels: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.quantile(values, levels, axis=0)`` (linear method) from one sort instead of a partition per level."""
    ordered = np.sort(values, axis=0)
    pos = levels * (len(ordered) - 1)
    lo = np.floor(pos).astype(np.intp)
    hi = np.minimum(lo + 1, len(ordered) - 1)
    frac = (pos - lo).reshape((-1,) + (1,) * (ordered.ndim - 1))
    return np.asarray(ordered[lo] * (1.0 - frac) + ordered[hi] * frac)


def _quantile(wet: NDArray[np.float64], dry: NDArray[np.float64]) -> NDArray[np.float64]:
    n = min(len(wet), len(dry))
    levels = (np.arange(n) + 0.5) / n
    qw = _linear_quantiles(_pair_indices(wet), levels)
    qd = _linear_quantiles(_pair_indices(dry), levels)
    return np.asarray(np.sqrt(np.mean((qw - qd) ** 2, axis=0)))


def _paired(wet: NDArray[np.float64], dry: NDArray[np.float64]) -> NDArray[np.float64]:
    if len(wet) != len(dry):
        raise InputError(f"pairing='paired' needs equal wet and dry set sizes, got {len(wet)} and {len(dry)}")
    return np.asarray(np.sqrt(np.mean((_pair_indices(wet) - _pair_indices(dry)) ** 2, axis=0)))


def _mean(wet: NDArray[np.float64], dry: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(np.abs(_pair_indices(wet).mean(axis=0) - _pair_indices(dry).mean(axis=0)))


#: how eq. 16 compares wet and dry pixel sets (see the module docstring)
PAIRINGS: dict[str, Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]] = {
    "quantile": _quantile,
    "paired": _paired,
    "mean": _mean,
}


@dataclass(frozen=True)
class BandPairSearch:
    """Outcome of the eq. 16 band-pair search.

    Attributes
    ----------
    band_a, band_b : int
        Chosen band indices, ordered so that the index (I_a − I_b)/(I_a + I_b) is larger on the wet set.
    band_a_nm, band_b_nm : float
        Their wavelengths [nm].
    score : float
        f(a, b) of eq. 16 (RMS form) [dimensionless].
    scores : (bands, bands) ndarray
        f(i, j) for every pair (symmetric; NaN on the diagonal).
    """

    band_a: int
    band_b: int
    band_a_nm: float
    band_b_nm: float
    score: float
    scores: NDArray[np.float64]


def _pixels(values: ArrayLike, name: str, n_bands: int | None = None) -> NDArray[np.float64]:
    p = np.asarray(values, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] == 0:
        raise InputError(f"{name} must be a (n_pixels, bands) array with at least one pixel, got shape {p.shape}")
    if n_bands is not None and p.shape[1] != n_bands:
        raise InputError(f"{name} has {p.shape[1]} bands, expected {n_bands}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{name} contains NaN or inf; drop invalid pixels first")
    return p


def band_pair_search(
    wet_pixels: ArrayLike, dry_pixels: ArrayLike, wavelength_nm: ArrayLike, *, pairing: str = "quantile"
) -> BandPairSearch:
    """Choose the band pair whose normalized difference best separates wet from dry soil (eq. 16).

    Parameters
    ----------
    wet_pixels, dry_pixels : (n_wet, bands), (n_dry, bands) array_like
        Spectra of the wet and dry sets (e.g. the paper's boxes 1 and 9).
    wavelength_nm : (bands,) array_like
        Band centres [nm].
    pairing : {"quantile", "paired", "mean"}
        How sets of unequal size are compared (module docstring).

    Returns
    -------
    BandPairSearch

    Notes
    -----
    Fully vectorised: all B² indices of all pixels are formed at once ((n, B, B) floats; keep pixel
    sets to ~10⁴ each, subsampling larger boxes).
    """
    if pairing not in PAIRINGS:
        raise ConfigurationError(f"unknown pairing {pairing!r}; use one of {sorted(PAIRINGS)}")
    wl = np.asarray(wavelength_nm, dtype=np.float64)
    if wl.ndim != 1 or wl.size < 2:
        raise InputError("wavelength_nm must be 1-D with at least 2 bands [nm]")
    wet = _pixels(wet_pixels, "wet_pixels", wl.size)
    dry = _pixels(dry_pixels, "dry_pixels", wl.size)
    scores = PAIRINGS[pairing](wet, dry)
    np.fill_diagonal(scores, np.nan)
    if not np.isfinite(scores).any():
        raise InputError("no band pair gives a finite index (all denominators zero)")
    i, j = np.unravel_index(int(np.nanargmax(scores)), scores.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        wet_mean = np.nanmean((wet[:, i] - wet[:, j]) / (wet[:, i] + wet[:, j]))
        dry_mean = np.nanmean((dry[:, i] - dry[:, j]) / (dry[:, i] + dry[:, j]))
    if wet_mean < dry_mean:
        i, j = j, i
    return BandPairSearch(int(i), int(j), float(wl[i]), float(wl[j]), float(scores[i, j]), scores)


def fit_class_thresholds(
    values: ArrayLike, labels: Sequence[str], *, classes: Sequence[str] = MOISTURE_CLASSES
) -> tuple[float, ...]:
    """Thresholds between ordered classes that minimise misclassification of labelled samples.

    Parameters
    ----------
    values : (n,) array_like
        Predicted moisture per sample (pixel or box) [%].
    labels : sequence of str, length n
        Class of each sample, one of ``classes``.
    classes : sequence of str
        Class names in increasing moisture.

    Returns
    -------
    tuple of float
        ``len(classes) − 1`` increasing thresholds [%]; class k holds values in
        ``(t[k−1], t[k]]``. Each threshold is fitted on the two neighbouring classes only, at the
        midpoint of the best split.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    lab = np.asarray(list(labels))
    if lab.shape != v.shape:
        raise InputError(f"labels must have one entry per value ({v.size}), got {lab.size}")
    unknown = sorted(set(lab.tolist()) - set(classes))
    if unknown:
        raise InputError(f"unknown class labels {unknown}; use {list(classes)}")
    thresholds: list[float] = []
    for lower, upper in itertools.pairwise(classes):
        lo, hi = np.sort(v[lab == lower]), np.sort(v[lab == upper])
        if lo.size == 0 or hi.size == 0:
            raise InputError(f"classes {lower!r} and {upper!r} both need labelled samples to fit their threshold")
        cand = np.unique(np.concatenate([lo, hi]))
        # errors(t) = #lower above t + #upper at or below t, for t at each candidate value
        err = (lo.size - np.searchsorted(lo, cand, side="right")) + np.searchsorted(hi, cand, side="right")
        k = int(np.argmin(err))
        nxt = cand[k + 1] if k + 1 < cand.size else cand[k]
        thresholds.append(float((cand[k] + nxt) / 2))
    return tuple(float(t) for t in np.maximum.accumulate(thresholds))


@dataclass(frozen=True)
class MoistureModel:
    """Linear model moisture % = slope · index + intercept on one normalized difference.

    Attributes
    ----------
    band_a_nm, band_b_nm : float
        Index bands, (I_a − I_b)/(I_a + I_b) [nm].
    slope, intercept : float
        Regression coefficients [% per index unit], [%].
    r2 : float
        Coefficient of determination on the fitting samples.
    rmse_pct : float
        RMS residual [%].
    n_samples : int
        Samples fitted.
    class_names : tuple of str
        Ordered moisture classes.
    class_thresholds_pct : tuple of float
        Thresholds between them on predicted moisture [%] (empty when not fitted).
    soil : str
        Terrain label the model applies to.
    residuals_pct : tuple of float
        Residuals (truth − prediction) of the fitting samples [%] (not saved when very long).
    """

    band_a_nm: float
    band_b_nm: float
    slope: float
    intercept: float
    r2: float
    rmse_pct: float
    n_samples: int
    class_names: tuple[str, ...] = MOISTURE_CLASSES
    class_thresholds_pct: tuple[float, ...] = ()
    soil: str = "sand"
    residuals_pct: tuple[float, ...] = field(default=(), repr=False)

    def index(self, cube: ArrayLike, wavelength_nm: ArrayLike) -> NDArray[np.float32]:
        """The model's normalized difference of ``cube`` (..., bands) [dimensionless]."""
        return normalized_difference(cube, wavelength_nm, self.band_a_nm, self.band_b_nm, max_distance_nm=15.0).map

    def predict_from_index(self, index: ArrayLike) -> NDArray[np.float32]:
        """Moisture [%] from index values (NaN stays NaN)."""
        return (self.slope * np.asarray(index, dtype=np.float32) + self.intercept).astype(np.float32)

    def predict(self, cube: ArrayLike, wavelength_nm: ArrayLike) -> NDArray[np.float32]:
        """Moisture map [%] of a cube (rows, cols, bands) or pixel list (n, bands)."""
        return self.predict_from_index(self.index(cube, wavelength_nm))

    def classify(self, moisture_pct: ArrayLike) -> NDArray[np.int8]:
        """Class number per value (index into ``class_names``; −1 for NaN)."""
        if len(self.class_thresholds_pct) != len(self.class_names) - 1:
            raise ConfigurationError("this model has no fitted class thresholds; fit it with class labels")
        m = np.asarray(moisture_pct, dtype=np.float64)
        out = np.searchsorted(np.asarray(self.class_thresholds_pct), m, side="left").astype(np.int8)
        out[np.isnan(m)] = -1
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        d = asdict(self)
        d["class_names"] = list(self.class_names)
        d["class_thresholds_pct"] = list(self.class_thresholds_pct)
        d["residuals_pct"] = list(self.residuals_pct) if len(self.residuals_pct) <= 10000 else []
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MoistureModel:
        """Inverse of :meth:`to_dict`."""
        return cls(
            band_a_nm=float(d["band_a_nm"]),
            band_b_nm=float(d["band_b_nm"]),
            slope=float(d["slope"]),
            intercept=float(d["intercept"]),
            r2=float(d["r2"]),
            rmse_pct=float(d["rmse_pct"]),
            n_samples=int(d["n_samples"]),
            class_names=tuple(str(c) for c in d.get("class_names", MOISTURE_CLASSES)),
            class_thresholds_pct=tuple(float(t) for t in d.get("class_thresholds_pct", ())),
            soil=str(d.get("soil", "sand")),
            residuals_pct=tuple(float(r) for r in d.get("residuals_pct", ())),
        )


def fit_moisture_model(
    boxes: Sequence[tuple[ArrayLike, float]],
    wavelength_nm: ArrayLike,
    *,
    band_pair_nm: tuple[float, float] | None = None,
    class_labels: Sequence[str] | None = None,
    classes: Sequence[str] = MOISTURE_CLASSES,
    soil: str = "sand",
    pairing: str = "quantile",
    max_pixels_per_box: int = 4000,
    seed: int = 0,
) -> tuple[MoistureModel, BandPairSearch | None]:
    """Fit the index → moisture regression (and class thresholds) from labelled boxes.

    Parameters
    ----------
    boxes : sequence of (pixels, moisture_pct)
        Per box: its spectra (n_pixels, bands) and its probe moisture [%].
    wavelength_nm : (bands,) array_like
        Band centres [nm].
    band_pair_nm : (float, float), optional
        Use this index pair [nm]; default: run :func:`band_pair_search` with the wettest box as the
        wet set and the driest as the dry set (the paper's boxes 1 and 9).
    class_labels : sequence of str, optional
        Class of each box (from ``classes``); when given, class thresholds are fitted on the pixels'
        predicted moisture.
    classes : sequence of str
        Ordered class names.
    soil : str
        Terrain label of these boxes.
    pairing : str
        See :func:`band_pair_search`.
    max_pixels_per_box : int
        Larger boxes are subsampled (seeded) for the band search and the fit.
    seed : int
        Subsampling seed.

    Returns
    -------
    (MoistureModel, BandPairSearch or None)
        The fitted model (regression on every pixel, each labelled with its box moisture) and the
        search result (None when ``band_pair_nm`` was given).
    """
    if len(boxes) < 2:
        raise InputError(f"need at least two boxes of different moisture, got {len(boxes)}")
    wl = np.asarray(wavelength_nm, dtype=np.float64)
    rng = np.random.default_rng(seed)
    pix: list[NDArray[np.float64]] = []
    moist: list[float] = []
    for k, (p, m) in enumerate(boxes):
        arr = _pixels(p, f"boxes[{k}] pixels", wl.size)
        if arr.shape[0] > max_pixels_per_box:
            arr = arr[np.sort(rng.choice(arr.shape[0], max_pixels_per_box, replace=False))]
        if not np.isfinite(m):
            raise InputError(f"boxes[{k}] moisture must be finite [%], got {m}")
        pix.append(arr)
        moist.append(float(m))
    if max(moist) == min(moist):
        raise InputError("all boxes have the same moisture; a regression needs different values")
    search = None
    if band_pair_nm is None:
        wet, dry = int(np.argmax(moist)), int(np.argmin(moist))
        search = band_pair_search(pix[wet], pix[dry], wl, pairing=pairing)
        band_pair_nm = (search.band_a_nm, search.band_b_nm)
    a_nm, b_nm = float(band_pair_nm[0]), float(band_pair_nm[1])
    x = np.concatenate([normalized_difference(p, wl, a_nm, b_nm).map for p in pix]).astype(np.float64)
    y = np.concatenate([np.full(len(p), m) for p, m in zip(pix, moist, strict=True)])
    ok = np.isfinite(x)
    x, y = x[ok], y[ok]
    if np.ptp(x) == 0:
        raise InputError("the index is constant over all boxes; choose another band pair")
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (slope * x + intercept)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot
    thresholds: tuple[float, ...] = ()
    if class_labels is not None:
        if len(class_labels) != len(boxes):
            raise InputError(f"class_labels needs one label per box ({len(boxes)}), got {len(class_labels)}")
        sizes = [int(np.isfinite(normalized_difference(p, wl, a_nm, b_nm).map).sum()) for p in pix]
        labels = np.repeat(np.asarray(list(class_labels)), sizes)
        thresholds = fit_class_thresholds(slope * x + intercept, labels.tolist(), classes=classes)
    model = MoistureModel(
        band_a_nm=_used(wl, a_nm),
        band_b_nm=_used(wl, b_nm),
        slope=float(slope),
        intercept=float(intercept),
        r2=r2,
        rmse_pct=float(np.sqrt(np.mean(resid**2))),
        n_samples=int(x.size),
        class_names=tuple(classes),
        class_thresholds_pct=thresholds,
        soil=soil,
        residuals_pct=tuple(float(r) for r in resid),
    )
    return model, search


def _used(wl: NDArray[np.float64], target: float) -> float:
    return float(wl[int(np.argmin(np.abs(wl - target)))])


@dataclass(frozen=True)
class SoilMoistureModels:
    """One :class:`MoistureModel` per soil (terrain) label, saved as JSON.

    Attributes
    ----------
    models : dict of str to MoistureModel
        Soil label → model.
    """

    models: dict[str, MoistureModel]

    def __getitem__(self, soil: str) -> MoistureModel:
        if soil not in self.models:
            raise ConfigurationError(f"no moisture model for soil {soil!r}; fitted soils: {sorted(self.models)}")
        return self.models[soil]

    def predict(
        self, cube: ArrayLike, wavelength_nm: ArrayLike, labels: ArrayLike, label_names: Mapping[int, str]
    ) -> NDArray[np.float32]:
        """Moisture map [%] applying each soil's model to its pixels (NaN elsewhere).

        Parameters
        ----------
        cube : (rows, cols, bands) array_like
            Registered cube.
        wavelength_nm : (bands,) array_like
            Band centres [nm].
        labels : (rows, cols) array_like of int
            Terrain label per pixel.
        label_names : mapping of int to str
            Label value → soil name; labels without a fitted model stay NaN.
        """
        lab = np.asarray(labels)
        c = np.asarray(cube)
        if lab.shape != c.shape[:-1]:
            raise InputError(f"labels must have shape {c.shape[:-1]}, got {lab.shape}")
        out = np.full(lab.shape, np.nan, dtype=np.float32)
        for value, name in label_names.items():
            if name in self.models:
                sel = lab == value
                if sel.any():
                    out[sel] = self.models[name].predict(c[sel], wavelength_nm)
        return out

    def to_json(self) -> str:
        """JSON text (format tag, version, models)."""
        doc = {"format": _FORMAT, "version": _VERSION, "models": {k: m.to_dict() for k, m in self.models.items()}}
        return json.dumps(doc, indent=2)

    def save(self, path: str | Path) -> None:
        """Write :meth:`to_json` to ``path`` atomically."""
        with atomic_path(path) as tmp:
            Path(tmp).write_text(self.to_json(), encoding="utf-8")


def load_moisture_models(path: str | Path) -> SoilMoistureModels:
    """Load models written by :meth:`SoilMoistureModels.save`.

    Raises
    ------
    ModelFileError
        Missing, non-JSON, foreign or newer-version file (the message names the file).
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ModelFileError(f"{p}: no such moisture-model file") from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{p}: not a JSON moisture-model file ({exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != _FORMAT:
        raise ModelFileError(f"{p}: not a hyperdrive soil-moisture model (format tag missing)")
    if int(doc.get("version", 0)) > _VERSION:
        raise ModelFileError(f"{p}: model version {doc.get('version')} is newer than supported ({_VERSION}); upgrade")
    try:
        models = {str(k): MoistureModel.from_dict(v) for k, v in doc["models"].items()}
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ModelFileError(f"{p}: malformed model entry ({exc})") from exc
    return SoilMoistureModels(models)
