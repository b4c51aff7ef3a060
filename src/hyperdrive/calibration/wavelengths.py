"""Spectrometer pixels → camera bands: the paper's nearest wavelength (eqs. 4–5) and response weights.

For every camera band centre Λ_I^(b) the spectrometer pixel a* = argmin_a |Λ_S^(a) − Λ_I^(b)| is
chosen, which downsamples a spectrometer reading to one value per camera band. The mapping is only
meaningful when the spectrometer range spans the camera bands, so that is checked.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import InputError

__all__ = ["certified_reflectance", "nearest_indices", "response_weights"]


def _wavelengths(values: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise InputError(f"{name} must be a non-empty 1-D array of wavelengths [nm], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} contains NaN or inf; pass finite wavelengths [nm]")
    return arr


def nearest_indices(source_nm: ArrayLike, target_nm: ArrayLike) -> NDArray[np.int64]:
    """Index of the nearest source wavelength for every target wavelength (paper eqs. 4–5).

    Parameters
    ----------
    source_nm : (n_source,) array_like
        Wavelengths of the device being sampled, e.g. spectrometer pixel centres [nm].
    target_nm : (n_target,) array_like
        Wavelengths to map to, e.g. camera band centres [nm].

    Returns
    -------
    (n_target,) ndarray of int64
        ``idx[b] = argmin_a |source_nm[a] − target_nm[b]|``; on an exact tie the lower index wins.

    Raises
    ------
    InputError
        Empty, non-1-D or non-finite inputs, or a source range that does not span
        ``[min(target_nm), max(target_nm)]``.

    Examples
    --------
    >>> nearest_indices([500.0, 510.0, 520.0], [504.0, 516.0]).tolist()
    [0, 2]
    """
    src = _wavelengths(source_nm, "source_nm")
    tgt = _wavelengths(target_nm, "target_nm")
    if src.min() > tgt.min() or src.max() < tgt.max():
        raise InputError(
            f"source wavelengths [{src.min():.1f}, {src.max():.1f}] nm do not span the target range "
            f"[{tgt.min():.1f}, {tgt.max():.1f}] nm; pair the camera with a spectrometer that covers its bands"
        )
    return np.argmin(np.abs(src[None, :] - tgt[:, None]), axis=1).astype(np.int64)


def response_weights(
    camera: Any,
    spectrometer_wavelength_nm: ArrayLike,
    *,
    spectrometer_qe: ArrayLike | None = None,
) -> NDArray[np.float32]:
    """Weights that turn a spectrometer spectrum into each camera band's expected signal (ours).

    A camera band integrates ``E(λ) · R_b(λ) · T(λ) · λ`` over its whole response (vendor XML
    responses ``R_b`` with their out-of-band lobes, optics transmission ``T``, photon counting); a
    spectrometer pixel a reads ``E(λ_a) · QE_S(λ_a) · λ_a``. So band b's signal is ∝
    ``Σ_a R_b(λ_a) T(λ_a) / QE_S(λ_a) · S_a · Δλ_a``. Each row is scaled so that a spectrum of
    constant irradiance gives the value of the band's nearest pixel (features keep the paper's
    scale). Response outside the spectrometer's range is lost; that share is small for the paired
    built-in devices.

    Parameters
    ----------
    camera : CameraModel
        Vendor model (:func:`hyperdrive.sensors.camera.load_camera`): ``responses`` on
        ``sample_points_nm`` [QE] and ``optical_components``.
    spectrometer_wavelength_nm : (n_pixels,) array_like
        Spectrometer pixel centres [nm].
    spectrometer_qe : (n_pixels,) array_like, optional
        Relative spectral sensitivity of the spectrometer [unitless]; default flat.

    Returns
    -------
    (n_bands, n_pixels) ndarray of float32
        Non-negative weights.

    Examples
    --------
    >>> from hyperdrive.sensors.camera import load_camera
    >>> w = response_weights(load_camera("swir"), np.linspace(950.0, 1700.0, 128))
    >>> w.shape
    (9, 128)
    """
    wl = _wavelengths(spectrometer_wavelength_nm, "spectrometer_wavelength_nm")
    qe = np.ones_like(wl) if spectrometer_qe is None else np.asarray(spectrometer_qe, dtype=np.float64)
    if qe.shape != wl.shape or not np.all(np.isfinite(qe)):
        raise InputError(f"spectrometer_qe must be finite with shape {wl.shape}, got {qe.shape}")
    qe = np.maximum(qe, 1e-3 * max(float(qe.max()), 1e-12))
    points = np.asarray(camera.sample_points_nm, dtype=np.float64)
    optics = np.ones_like(wl)
    for comp in camera.optical_components:
        optics *= np.clip(np.interp(wl, comp.sample_points_nm, comp.transmission, left=1.0, right=1.0), 0.0, 1.0)
    resp = np.stack([np.interp(wl, points, r, left=0.0, right=0.0) for r in camera.responses])
    w = np.clip(resp, 0.0, None) * optics * np.gradient(wl) / qe
    nearest = nearest_indices(wl, camera.wavelength_nm)
    # constant irradiance E gives spectra S_a ∝ QE_S(λ_a) λ_a: scale rows so that feature = S at the nearest pixel
    flat = qe * wl
    denom = w @ flat
    if np.any(denom <= 0):
        bad = camera.wavelength_nm[denom <= 0]
        raise InputError(f"camera bands at {bad} nm have no response inside the spectrometer range")
    w *= (flat[nearest] / denom)[:, None]
    return w.astype(np.float32)


def certified_reflectance(path: str | Path, band_wavelength_nm: ArrayLike) -> NDArray[np.float64]:
    """A white target's certified reflectance per camera band from its certificate file.

    Parameters
    ----------
    path : str or Path
        CSV with a header line and two columns, ``wavelength_nm,reflectance`` (reflectance as a
        fraction, 0–1, or in percent when any value exceeds 1.5), wavelengths ascending [nm].
    band_wavelength_nm : (n_bands,) array_like
        Camera band centres [nm]; the certificate is interpolated linearly onto them and must cover them.

    Returns
    -------
    (n_bands,) ndarray of float64 [unitless]
    """
    p = Path(path)
    try:
        table = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2, dtype=np.float64)
    except (OSError, ValueError) as exc:
        raise InputError(
            f"{p}: cannot read a white-target certificate ({exc}); write CSV 'wavelength_nm,reflectance'"
        ) from exc
    if table.shape[1] != 2 or table.shape[0] < 2 or not np.all(np.isfinite(table)):
        raise InputError(f"{p}: a certificate needs ≥ 2 finite rows of 'wavelength_nm,reflectance'")
    wl, rho = table[:, 0], table[:, 1]
    if np.any(np.diff(wl) <= 0):
        raise InputError(f"{p}: certificate wavelengths must increase")
    if rho.max() > 1.5:
        rho = rho / 100.0
    bands = _wavelengths(band_wavelength_nm, "band_wavelength_nm")
    if bands.min() < wl[0] or bands.max() > wl[-1]:
        raise InputError(
            f"{p}: certificate covers {wl[0]:.0f}–{wl[-1]:.0f} nm, not the bands {bands.min():.0f}–{bands.max():.0f} nm"
        )
    out = np.interp(bands, wl, rho)
    if not np.all((out > 0) & (out <= 1.5)):
        raise InputError(f"{p}: certified reflectance must lie in (0, 1.5]")
    return out
