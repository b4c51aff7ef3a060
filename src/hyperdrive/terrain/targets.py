"""Reflectance-target checks: Spectralon and colour-checker grey tiles (paper Section VI-A, Fig. 7).

From a mask per target the per-band mean (and spread) of the calibrated cube is taken and compared
with the target's known reflectance; the spectral flatness the paper claims is checked as pass/fail
("VNIR within 5 % of the mean", "SWIR within ±3 %", except the 1195 nm absorption band). The same
numbers are computed for the naive min–max normalization of eq. 1 with a fixed white reference
(:func:`hyperdrive.calibration.reflectance.minmax_reflectance`), so the dynamic calibration can be
compared against it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import InputError

__all__ = [
    "PAPER_CLAIMS",
    "FlatnessCheck",
    "TargetReport",
    "TargetStats",
    "check_targets",
    "flatness",
    "target_stats",
]


@dataclass(frozen=True)
class Claim:
    """A flatness claim of the paper: every band within ``tolerance`` (relative) of the spectrum mean."""

    tolerance: float
    exclude_nm: tuple[float, ...]
    text: str


#: the paper's Fig. 7 claims, per camera
PAPER_CLAIMS: dict[str, Claim] = {
    "vnir": Claim(0.05, (), "VNIR reference spectra within 5 % of the mean reflectance"),
    "swir": Claim(0.03, (1195.0,), "SWIR white reference within ±3 % (except the 1195 nm absorption band)"),
}


@dataclass(frozen=True)
class TargetStats:
    """Per-band statistics of one target.

    Attributes
    ----------
    mean, std : (bands,) ndarray
        Mean and standard deviation over the target's finite pixels [reflectance].
    n_pixels : int
        Pixels in the mask.
    """

    mean: NDArray[np.float64]
    std: NDArray[np.float64]
    n_pixels: int


@dataclass(frozen=True)
class FlatnessCheck:
    """How flat a spectrum is: largest relative deviation from its mean.

    Attributes
    ----------
    max_deviation : float
        max_b |r_b − r̄| / r̄ over the checked bands [fraction].
    worst_nm : float
        Wavelength of that band [nm].
    tolerance : float
        Allowed deviation [fraction].
    passed : bool
        ``max_deviation <= tolerance``.
    """

    max_deviation: float
    worst_nm: float
    tolerance: float
    passed: bool


@dataclass(frozen=True)
class TargetReport:
    """Check of one target under one calibration.

    Attributes
    ----------
    name : str
        Target name.
    stats : TargetStats
        Per-band mean/std.
    known : (bands,) ndarray
        Known reflectance per band [reflectance].
    deviation : (bands,) ndarray
        ``stats.mean − known`` [reflectance].
    mean_abs_deviation : float
        Mean |deviation| [reflectance].
    flatness : dict of str to FlatnessCheck
        Per camera range (``"vnir"``, ``"swir"``) that has bands.
    """

    name: str
    stats: TargetStats
    known: NDArray[np.float64]
    deviation: NDArray[np.float64]
    mean_abs_deviation: float
    flatness: dict[str, FlatnessCheck]


def target_stats(cube: ArrayLike, mask: ArrayLike) -> TargetStats:
    """Per-band mean and std of the finite pixels of ``cube`` under ``mask``.

    Parameters
    ----------
    cube : (rows, cols, bands) array_like
        Reflectance cube.
    mask : (rows, cols) array_like of bool
        Target pixels.
    """
    c = np.asarray(cube, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    if c.ndim != 3 or m.shape != c.shape[:2]:
        raise InputError(f"cube must be (rows, cols, bands) and mask (rows, cols); got {c.shape} and {m.shape}")
    if not m.any():
        raise InputError("target mask selects no pixels")
    px = c[m]
    finite = np.isfinite(px)
    if not finite.any(axis=0).all():
        raise InputError("some band has no finite pixel inside the target mask")
    px = np.where(finite, px, np.nan)
    return TargetStats(np.nanmean(px, axis=0), np.nanstd(px, axis=0), int(m.sum()))


def flatness(
    spectrum: ArrayLike, wavelength_nm: ArrayLike, *, tolerance: float, exclude_nm: Sequence[float] = ()
) -> FlatnessCheck:
    """Largest relative deviation of a spectrum from its own mean, excluding some bands.

    Parameters
    ----------
    spectrum : (bands,) array_like
        E.g. the mean Spectralon reflectance [reflectance].
    wavelength_nm : (bands,) array_like
        Band centres [nm].
    tolerance : float
        Allowed relative deviation [fraction].
    exclude_nm : sequence of float
        Bands nearest these wavelengths (within 10 nm) are left out [nm].
    """
    s = np.asarray(spectrum, dtype=np.float64)
    wl = np.asarray(wavelength_nm, dtype=np.float64)
    if s.shape != wl.shape or s.ndim != 1 or s.size == 0:
        raise InputError(f"spectrum and wavelength_nm must be 1-D of equal length, got {s.shape} and {wl.shape}")
    keep = np.ones(s.size, dtype=bool)
    for x in exclude_nm:
        keep &= np.abs(wl - x) > 10.0
    mean = float(np.mean(s[keep]))
    if mean <= 0:
        raise InputError("spectrum mean must be positive to judge its flatness")
    dev = np.where(keep, np.abs(s - mean) / mean, -np.inf)
    k = int(np.argmax(dev))
    return FlatnessCheck(float(dev[k]), float(wl[k]), float(tolerance), bool(dev[k] <= tolerance))


#: camera wavelength ranges for the claims [nm]
_RANGES: dict[str, tuple[float, float]] = {"vnir": (600.0, 1000.0), "swir": (1000.0, 1750.0)}


def check_targets(
    cube: ArrayLike,
    wavelength_nm: ArrayLike,
    masks: Mapping[str, ArrayLike],
    known_reflectance: Mapping[str, float | ArrayLike],
    *,
    flat_targets: Sequence[str] | None = None,
) -> dict[str, TargetReport]:
    """Check reflectance targets in a calibrated cube against their known values and the paper's claims.

    Parameters
    ----------
    cube : (rows, cols, bands) array_like
        Reflectance cube (dynamic calibration, or the eq. 1 baseline of
        :func:`~hyperdrive.calibration.reflectance.minmax_reflectance`).
    wavelength_nm : (bands,) array_like
        Band centres [nm].
    masks : mapping of str to (rows, cols) bool array
        Target name → pixels (``"spectralon"``, ``"grey_1"``, ...).
    known_reflectance : mapping of str to float or (bands,) array
        Target name → known reflectance (e.g. 0.99 for Spectralon) [reflectance].
    flat_targets : sequence of str, optional
        Targets whose spectral flatness is judged against :data:`PAPER_CLAIMS` (default: all — grey
        tiles and Spectralon are spectrally flat).

    Returns
    -------
    dict of str to TargetReport
    """
    wl = np.asarray(wavelength_nm, dtype=np.float64)
    c = np.asarray(cube)
    if c.ndim != 3 or wl.shape != (c.shape[2],):
        raise InputError(f"cube must be (rows, cols, bands) with one wavelength per band; got {c.shape}, {wl.shape}")
    missing = sorted(set(masks) - set(known_reflectance))
    if missing:
        raise InputError(f"no known reflectance for targets {missing}")
    flat = set(masks) if flat_targets is None else set(flat_targets)
    out: dict[str, TargetReport] = {}
    for name, mask in masks.items():
        stats = target_stats(c, mask)
        known = np.broadcast_to(np.asarray(known_reflectance[name], dtype=np.float64), wl.shape).copy()
        dev = stats.mean - known
        checks: dict[str, FlatnessCheck] = {}
        if name in flat:
            for cam, claim in PAPER_CLAIMS.items():
                lo, hi = _RANGES[cam]
                sel = (wl >= lo) & (wl < hi)
                if sel.any():
                    checks[cam] = flatness(
                        stats.mean[sel], wl[sel], tolerance=claim.tolerance, exclude_nm=claim.exclude_nm
                    )
        out[name] = TargetReport(name, stats, known, dev, float(np.mean(np.abs(dev))), checks)
    return out
