"""Quality control of recorded calibration samples: darks, saturation, panel shape, illumination.

Rules (thresholds are :class:`QCThresholds` fields; each rejection has one of :data:`REASONS`):

* **capped (dark) frame** — a camera frame whose median is below ``dark_level_fraction`` (10 %)
  of the saturation count *and* whose coarse spatial structure is flat: the coefficient of
  variation of its :data:`GRID`×:data:`GRID` block means (band-averaged) is below
  ``dark_structure_cv`` (0.015). A white panel always shows the lens fall-off (CV ≳ 0.03 even at
  dawn); a capped lens shows only fixed-pattern noise, which block means average away.
  A spectrometer reading is capped when its 99th percentile is below ``dark_level_fraction / 2``
  (5 %) of saturation and its spectral CV is below ``dark_spectrum_cv`` (0.25): a white reading has
  the solar spectrum's shape (CV ≈ 0.4), a dark one only pixel offsets. A dark-looking reading
  within the skew limit of a white camera frame is that sample's reading (a dim dawn or a cloud
  edge), never a dark: darks are captured with both caps on.
* ``saturated`` — more than ``max_saturated_fraction`` of the values at or above saturation.
* ``panel_shape`` — the dark-subtracted block-mean shape (normalised to its median) differs
  from the campaign's median white shape by more than ``shape_tolerance`` (0.15) in some block:
  the panel does not fill the view, or a shadow or a person crosses it; also a frame whose
  signal (90th percentile of its dark-subtracted blocks) is below ``no_signal_fraction`` (3 %) of
  the build's median: no panel at all (e.g. an unrecognised capped frame).
* ``illumination_changed`` — ``log(camera / spectrometer brightness)`` (dark-subtracted, per ms)
  differs by more than ``ratio_tolerance`` (0.5, i.e. ×1.65) from the median of the same day's nearest
  samples (:data:`RATIO_NEIGHBOURS` each side): the light changed between the two exposures.
  Days are runs of samples separated by gaps over :data:`DAY_GAP_NS`, so time zones do not matter.
* Both checks compare a sample with the darks at its integration time and nearest temperature,
  and abstain (counted as undecided) when its dark-subtracted mean is below
  ``min_signal_fraction`` (50 %) of the build's median: there the dark's own variation is the signal.
* ``skew``, ``duplicate``, ``unreadable`` — decided while pairing (see :mod:`~hyperdrive.io.campaign_build`).
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import InputError

__all__ = [
    "DAY_GAP_NS",
    "GRID",
    "RATIO_NEIGHBOURS",
    "REASONS",
    "QCThresholds",
    "band_image",
    "block_shape",
    "day_groups",
    "image_blocks",
    "is_capped_cube",
    "is_capped_spectrum",
    "ratio_outliers",
    "saturated_fraction",
    "shape_deviation",
]

#: rejection reasons of a build, in report order
REASONS: tuple[str, ...] = (
    "unreadable",
    "skew",
    "duplicate",
    "saturated",
    "panel_shape",
    "illumination_changed",
)
#: blocks per axis of the coarse spatial shape
GRID = 6
#: same-day neighbours on each side compared in the illumination check
RATIO_NEIGHBOURS = 3
#: a gap longer than this starts a new day [ns] (4 h)
DAY_GAP_NS = 4 * 3600 * 1_000_000_000


@dataclass(frozen=True)
class QCThresholds:
    """Thresholds of the quality control (defaults documented in the module docstring).

    Attributes
    ----------
    max_saturated_fraction : float
        Largest accepted share of saturated values [0–1].
    shape_tolerance : float
        Largest accepted relative block deviation from the median white shape [unitless].
    ratio_tolerance : float
        Largest accepted |log ratio − same-day neighbour median| [natural log units].
    min_signal_fraction : float
        Shape and ratio checks abstain below this dark-subtracted signal [fraction of the build's
        median signal].
    no_signal_fraction : float
        Below this signal there is no white panel in view: ``panel_shape`` [fraction of the median].
    dark_level_fraction : float
        Camera frames below this fraction of saturation may be darks [0–1].
    dark_structure_cv : float
        ... if their block-mean CV is below this [unitless].
    dark_spectrum_cv : float
        Spectra below half ``dark_level_fraction`` with a spectral CV below this are darks [unitless].
    """

    max_saturated_fraction: float = 0.001
    shape_tolerance: float = 0.15
    ratio_tolerance: float = 0.5
    min_signal_fraction: float = 0.5
    no_signal_fraction: float = 0.03
    dark_level_fraction: float = 0.10
    dark_structure_cv: float = 0.015
    dark_spectrum_cv: float = 0.25

    def to_dict(self) -> dict[str, float]:
        """Field → value."""
        return {k: float(v) for k, v in asdict(self).items()}


def _edges(n: int, g: int) -> list[tuple[int, int]]:
    cuts = np.linspace(0, n, min(g, n) + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in itertools.pairwise(cuts)]


def band_image(cube: ArrayLike) -> NDArray[np.float64]:
    """Band-averaged image of a ``(rows, cols, bands)`` cube, (rows, cols) float64 [counts]."""
    arr = np.asarray(cube)
    if arr.ndim != 3:
        raise InputError(f"a cube is (rows, cols, bands); got shape {arr.shape}")
    return np.asarray(arr.mean(axis=2, dtype=np.float64))


def image_blocks(image: ArrayLike, *, grid: int = GRID) -> NDArray[np.float64]:
    """Block means of a (rows, cols) image, (g_rows, g_cols) float64 [counts] (fewer blocks when small)."""
    im = np.asarray(image, dtype=np.float64)
    rows, cols = _edges(im.shape[0], grid), _edges(im.shape[1], grid)
    return np.array([[im[r0:r1, c0:c1].mean() for c0, c1 in cols] for r0, r1 in rows])


def block_shape(cube: ArrayLike, dark: ArrayLike | None = None, *, grid: int = GRID) -> NDArray[np.float64]:
    """Band-averaged block means of a cube, optionally dark-subtracted.

    Parameters
    ----------
    cube : (rows, cols, bands) array_like
        [counts].
    dark : (rows, cols, bands) array_like, optional
        Dark reference subtracted first [counts].
    grid : int
        Blocks per axis (fewer when the cube is smaller).

    Returns
    -------
    (g_rows, g_cols) float64 ndarray
        Block means [counts].
    """
    image = band_image(cube)
    if dark is not None:
        image = image - band_image(dark)
    return image_blocks(image, grid=grid)


def saturated_fraction(cube: ArrayLike, saturation_count: float) -> float:
    """Share of values at or above ``saturation_count`` [counts] (0–1)."""
    arr = np.asarray(cube)
    return float(np.count_nonzero(arr >= saturation_count)) / max(arr.size, 1)


def is_capped_cube(
    cube: ArrayLike, saturation_count: float, thresholds: QCThresholds, *, image: ArrayLike | None = None
) -> tuple[bool, str]:
    """Whether a camera frame is a capped (dark) capture, and why (level, structure).

    ``image`` is the frame's :func:`band_image` when already computed; the level is the median of
    that band-averaged image [counts].
    """
    im = band_image(cube) if image is None else np.asarray(image, dtype=np.float64)
    level = float(np.median(im)) / saturation_count
    blocks = image_blocks(im)
    cv = float(blocks.std() / blocks.mean()) if blocks.mean() > 0 else 0.0
    capped = level < thresholds.dark_level_fraction and cv < thresholds.dark_structure_cv
    return capped, f"median {100 * level:.1f} % of saturation, block CV {cv:.4f}"


def is_capped_spectrum(counts: ArrayLike, saturation_count: float, thresholds: QCThresholds) -> tuple[bool, str]:
    """Whether a spectrometer reading is a capped (dark) capture, and why."""
    arr = np.asarray(counts, dtype=np.float64)
    p99 = float(np.percentile(arr, 99)) / saturation_count
    cv = float(arr.std() / arr.mean()) if arr.mean() > 0 else 0.0
    capped = p99 < thresholds.dark_level_fraction / 2 and cv < thresholds.dark_spectrum_cv
    return capped, f"99th percentile {100 * p99:.1f} % of saturation, spectral CV {cv:.3f}"


def shape_deviation(shapes: ArrayLike) -> NDArray[np.float64]:
    """Largest relative block deviation of each shape from the median shape.

    Parameters
    ----------
    shapes : (n, g_rows, g_cols) array_like
        Dark-subtracted block means [counts].

    Returns
    -------
    (n,) float64 ndarray
        ``max |s / median(s) − ref|`` with ``ref`` the median over samples of the normalised shapes
        [unitless]; inf where a shape has no positive signal.
    """
    s = np.asarray(shapes, dtype=np.float64)
    med = np.median(s.reshape(s.shape[0], -1), axis=1)
    out = np.full(s.shape[0], np.inf)
    ok = med > 0
    if not np.any(ok):
        return out
    norm = s[ok] / med[ok, None, None]
    ref = np.median(norm, axis=0)
    out[ok] = np.max(np.abs(norm - ref), axis=(1, 2))
    return out


def day_groups(time_ns: ArrayLike) -> NDArray[np.int64]:
    """Day index of each timestamp: days are runs separated by gaps over :data:`DAY_GAP_NS`."""
    t = np.asarray(time_ns, dtype=np.int64)
    order = np.argsort(t, kind="stable")
    day = np.zeros(t.size, dtype=np.int64)
    if t.size:
        day[order] = np.concatenate([[0], np.cumsum(np.diff(t[order]) > DAY_GAP_NS)])
    return day


def ratio_outliers(time_ns: ArrayLike, log_ratio: ArrayLike, *, tolerance: float) -> NDArray[np.float64]:
    """Deviation of each log brightness ratio from its same-day neighbours' median.

    Parameters
    ----------
    time_ns : (n,) array_like of int
        Sample times [ns].
    log_ratio : (n,) array_like
        ``log(camera / spectrometer brightness)`` [natural log]; NaN where undefined.
    tolerance : float
        Only used to validate the input (> 0) [log units].

    Returns
    -------
    (n,) float64 ndarray
        ``|log_ratio − median(neighbours)|``; NaN where the ratio is undefined or a day has fewer
        than 3 other samples with one (the check cannot decide).
    """
    if not tolerance > 0:
        raise InputError(f"ratio tolerance must be > 0, got {tolerance}")
    t = np.asarray(time_ns, dtype=np.int64)
    r = np.asarray(log_ratio, dtype=np.float64)
    dev = np.full(t.size, np.nan)
    days = day_groups(t)
    for d in np.unique(days):
        idx = np.flatnonzero(days == d)
        idx = idx[np.argsort(t[idx], kind="stable")]
        for pos, i in enumerate(idx):
            if not np.isfinite(r[i]):
                continue  # undefined ratio (too little signal): the check abstains
            near = np.concatenate(
                [idx[max(0, pos - RATIO_NEIGHBOURS) : pos], idx[pos + 1 : pos + 1 + RATIO_NEIGHBOURS]]
            )
            vals = r[near][np.isfinite(r[near])]
            if vals.size >= 3:
                dev[i] = abs(r[i] - float(np.median(vals)))
    return dev
