"""Render light through the real sensor models: snapshot cameras and point spectrometers.

Camera counts of pixel (r, c) in band b (unit-gain signal ``s_b``, see :meth:`CameraSimulator.band_signal`)::

    counts = clip(round(g[r,c,b] · s_b + bias[r,c,b] + i[r,c,b] · k(t, T) + noise), 0, D_I)

with ``g`` the fixed-pattern gain (vignetting × PRNU), ``bias`` the stable offset, ``i`` the dark
current at 25 °C and ``k = t · 2^((T − 25 °C) / doubling)`` its growth with integration time t and
temperature T (:meth:`CameraSimulator.dark_scale`); the settings and their sources are in
:mod:`hyperdrive.simulation.camera_physics`. Shot noise in electrons on signal + dark current (the
bias is an electronic offset: no shot noise), Poisson below ``POISSON_BELOW_E`` electrons, its
Gaussian limit above (same mean and variance, 20× faster on full frames), and Gaussian read noise.
The fixed patterns depend only on (camera, binning, unit_seed): the campaign and every drive of one
unit share them.

Photon weighting: the vendor responses are quantum efficiencies, so the integrand carries the
photon count per joule, ∝ λ (normalised as λ / 1000 nm).
"""

from __future__ import annotations

import zlib
from functools import cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import InputError
from hyperdrive.sensors.camera import CameraModel
from hyperdrive.sensors.spectrometer import SpectrometerModel
from hyperdrive.simulation.camera_physics import (
    CAMERA_PHYSICS,
    DARK_REFERENCE_TEMPERATURE_C,
    CameraPhysics,
    dark_current_maps,
    gain_maps,
)
from hyperdrive.simulation.sun import DAYS, WAVELENGTH_NM, solar_spectrum

__all__ = [
    "REFERENCE_INTEGRATION_TIME_MS",
    "CameraSimulator",
    "SpectrometerSimulator",
    "noon_reference_irradiance",
]

#: Table I camera integration times, at which the gains are set [ms]
REFERENCE_INTEGRATION_TIME_MS: dict[str, float] = {"vnir": 0.5, "swir": 1.0}
#: brightest spectrometer pixel at noon at its default integration time [fraction of saturation]
SPECTROMETER_NOON_FILL = 0.65
#: spectrometer dark current doubles every this many degrees [°C] (between InGaAs and Si, see camera_physics)
SPECTROMETER_DARK_DOUBLING_C = 7.0
#: share of the spectrometer's reference dark that is a fixed offset (does not grow with integration time)
SPECTROMETER_DARK_FIXED_SHARE = 0.6
#: shot noise is drawn exactly (Poisson) below this many electrons
POISSON_BELOW_E = 50.0
#: camera full-field angle across the columns (paper Sec. III: 25°) [deg]
FIELD_OF_VIEW_DEG = 25.0
#: full-well capacity where the vendor XML gives none (the SWIR's): the VNIR's order of magnitude [e⁻]
DEFAULT_FULL_WELL_E = 11000.0
_REFERENCE_TEMPERATURE_C = DARK_REFERENCE_TEMPERATURE_C
_SPECTRALON = 0.99


def _seed(*parts: int | str) -> list[int]:
    return [zlib.crc32(p.encode()) if isinstance(p, str) else int(p) & 0xFFFFFFFF for p in parts]


@cache
def noon_reference_irradiance() -> NDArray[np.float64]:
    """Global horizontal irradiance at 13:00 local on the clear built-in day [W m⁻² nm⁻¹], (n_wl,).

    The "full noon sun" at which camera and spectrometer gains are set.
    """
    day = DAYS["clear"]
    return np.asarray(solar_spectrum(day.time_ns(13.0), weather=day.weather).global_horizontal)


def _interp_on_grid(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(np.clip(np.interp(WAVELENGTH_NM, x, y, left=0.0, right=0.0), 0.0, None))


def _check_array(name: str, value: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} contains NaN or inf")
    if np.any(arr < 0):
        raise InputError(f"{name} must be ≥ 0")
    return arr


def _check_time(integration_time_ms: float) -> float:
    t = float(integration_time_ms)
    if not (np.isfinite(t) and t > 0):
        raise InputError(f"integration_time_ms must be finite and > 0 ms, got {integration_time_ms}")
    return t


class CameraSimulator:
    """One physical snapshot camera unit.

    Parameters
    ----------
    camera : CameraModel
        The vendor model (band responses, optics, bit depth).
    binning : int
        Spatial decimation of the demosaiced cube: rows and cols are ``cube_shape() // binning``.
    unit_seed : int
        Identity of the unit: seeds the fixed-pattern maps.
    physics : CameraPhysics, optional
        Physical settings; default :data:`~hyperdrive.simulation.camera_physics.CAMERA_PHYSICS` of the
        camera's name (an unknown name: the SWIR's if every band lies beyond 1000 nm, else the VNIR's).

    Attributes
    ----------
    shape : (rows, cols, bands)
    pixel_gain : (rows, cols, bands) float32 ndarray
        Vignetting × photo-response non-uniformity [unitless].
    dark_bias : (rows, cols, bands) float32 ndarray
        Stable dark offset [counts].
    dark_current : (rows, cols, bands) float32 ndarray
        Dark current at 25 °C [counts/ms].
    gain_counts_per_unit : float
        Counts per unit of the photon-weighted band integral per ms [counts].
    electrons_per_count : float
        Conversion gain [e⁻ / count].
    weights : (bands, n_wl) ndarray
        Response × optics × photon weight × dλ / π on :data:`WAVELENGTH_NM` [per sr].

    Examples
    --------
    >>> from hyperdrive.sensors.camera import load_camera
    >>> sim = CameraSimulator(load_camera("swir"), binning=8)
    >>> sim.shape
    (21, 26, 9)
    """

    def __init__(
        self, camera: CameraModel, *, binning: int = 1, unit_seed: int = 0, physics: CameraPhysics | None = None
    ) -> None:
        if int(binning) != binning or binning < 1:
            raise InputError(f"binning must be an integer ≥ 1, got {binning}")
        self.camera = camera
        self.binning = int(binning)
        self.unit_seed = int(unit_seed)
        if physics is None:  # an unknown camera: InGaAs beyond 1000 nm, silicon below
            fallback = "swir" if float(np.min(camera.wavelength_nm)) > 1000.0 else "vnir"
            physics = CAMERA_PHYSICS.get(camera.name, CAMERA_PHYSICS[fallback])
        self.physics = physics
        rows, cols, bands = camera.cube_shape()
        if rows // self.binning < 1 or cols // self.binning < 1:
            raise InputError(f"binning {binning} leaves no pixels of the {rows}×{cols} cube")
        self.shape: tuple[int, int, int] = (rows // self.binning, cols // self.binning, bands)
        self.reference_integration_time_ms = REFERENCE_INTEGRATION_TIME_MS.get(camera.name, 1.0)
        self.weights = self._weights()
        self.anchor_band = self._anchor_band()
        unit_noon = (noon_reference_irradiance() * _SPECTRALON) @ self.weights.T
        self.gain_counts_per_unit = float(
            self.physics.anchor_fill
            * camera.saturation_count
            / (unit_noon[self.anchor_band] * self.reference_integration_time_ms)
        )
        full_well = camera.full_well_capacity_e or DEFAULT_FULL_WELL_E
        self.electrons_per_count = float(full_well) / camera.saturation_count
        self.read_noise_counts = self.physics.read_noise_counts
        rng = np.random.default_rng(_seed(self.unit_seed, self.camera.name, self.binning, "camera-fpn"))
        self.pixel_gain = gain_maps(self.physics, self.shape, FIELD_OF_VIEW_DEG, rng)
        self.dark_bias, self.dark_current = dark_current_maps(self.physics, self.shape, rng)

    def _anchor_band(self) -> int:
        """Band whose noon signal sets the absolute scale (nearest the physics' anchor wavelength)."""
        wl = self.physics.anchor_wavelength_nm
        if wl is None:
            unit_noon = (noon_reference_irradiance() * _SPECTRALON) @ self.weights.T
            return int(np.argmax(unit_noon))
        return int(np.argmin(np.abs(self.camera.wavelength_nm - wl)))

    def _weights(self) -> NDArray[np.float64]:
        cam = self.camera
        optics = np.ones_like(WAVELENGTH_NM)
        for comp in cam.optical_components:
            optics *= np.clip(_interp_on_grid(comp.sample_points_nm, comp.transmission), 0.0, 1.0)
        resp = np.stack([_interp_on_grid(cam.sample_points_nm, r) for r in cam.responses])
        dlam = np.gradient(WAVELENGTH_NM)
        return np.asarray(resp * optics * (WAVELENGTH_NM / 1000.0) * dlam / np.pi)

    def band_signal(
        self, irradiance: ArrayLike, reflectance: ArrayLike = 1.0, integration_time_ms: float = 1.0
    ) -> NDArray[np.float64]:
        """Noise-free counts of a unit-gain pixel seeing a Lambertian surface.

        ``s_b = gain · t · ∫ E(λ) ρ(λ)/π · R_b(λ) · T_optics(λ) · λ/1000 dλ``.

        Parameters
        ----------
        irradiance : (..., n_wl) array
            Irradiance on the surface, on :data:`WAVELENGTH_NM` [W m⁻² nm⁻¹].
        reflectance : float or (..., n_wl) array
            Surface reflectance [0–1]; broadcasts against ``irradiance``.
        integration_time_ms : float
            Exposure [ms].

        Returns
        -------
        (..., bands) ndarray of float64
            [counts] before pixel gain, dark and noise.
        """
        e = _check_array("irradiance", irradiance)
        rho = _check_array("reflectance", reflectance)
        if e.shape[-1:] != WAVELENGTH_NM.shape or (rho.ndim and rho.shape[-1] != WAVELENGTH_NM.size):
            raise InputError(f"irradiance and reflectance must end with {WAVELENGTH_NM.size} wavelengths (400–1800 nm)")
        t = _check_time(integration_time_ms)
        return np.asarray(((e * rho) @ self.weights.T) * (self.gain_counts_per_unit * t))

    def dark_scale(
        self, integration_time_ms: ArrayLike, temperature_c: ArrayLike = 25.0
    ) -> float | NDArray[np.float64]:
        """Multiplier of ``dark_current``: expected dark = dark_bias + dark_current × dark_scale [ms].

        ``t · 2^((T − 25 °C) / dark_doubling_c)``: linear in the exposure, exponential in temperature.

        Parameters
        ----------
        integration_time_ms : float or array [ms]
        temperature_c : float or array [°C]

        Returns
        -------
        float, or ndarray of the broadcast input shape [ms]
        """
        t = np.asarray(integration_time_ms, dtype=np.float64)
        temp = np.asarray(temperature_c, dtype=np.float64)
        if not (np.all(np.isfinite(t) & (t > 0)) and np.all(np.isfinite(temp))):
            raise InputError("integration_time_ms must be > 0 ms and temperature_c finite")
        scale = np.asarray(t * 2.0 ** ((temp - _REFERENCE_TEMPERATURE_C) / self.physics.dark_doubling_c))
        return float(scale) if scale.ndim == 0 else scale

    def expected_dark(self, integration_time_ms: float, temperature_c: float = 25.0) -> NDArray[np.float32]:
        """``dark_bias + dark_current × dark_scale``, (rows, cols, bands) float32 [counts]."""
        scale = np.float32(self.dark_scale(integration_time_ms, temperature_c))
        return np.asarray(self.dark_bias + self.dark_current * scale, dtype=np.float32)

    def expected_counts(
        self, signal: ArrayLike, integration_time_ms: float, temperature_c: float = 25.0
    ) -> NDArray[np.float32]:
        """``pixel_gain × signal + expected_dark`` for (rows, cols, bands) signal [counts]."""
        s = np.asarray(signal, dtype=np.float32)
        return np.asarray(self.pixel_gain * s + self.expected_dark(integration_time_ms, temperature_c), np.float32)

    def expose(
        self,
        signal: ArrayLike,
        integration_time_ms: float,
        *,
        temperature_c: float = 25.0,
        rng: np.random.Generator,
    ) -> NDArray[np.uint16]:
        """One noisy, quantised frame.

        Parameters
        ----------
        signal : (rows, cols, bands) array, or (bands,) for a uniform scene
            Unit-gain signal from :meth:`band_signal` [counts].
        integration_time_ms : float
            Exposure, for the dark level [ms].
        temperature_c : float
            Sensor temperature [°C].
        rng : numpy.random.Generator

        Returns
        -------
        (rows, cols, bands) ndarray of uint16
            [counts], clipped at ``camera.saturation_count``.
        """
        s = np.asarray(signal, dtype=np.float32)
        if s.shape not in (self.shape, self.shape[-1:]):
            raise InputError(f"signal must have shape {self.shape} or ({self.shape[-1]},), got {s.shape}")
        if not np.all(np.isfinite(s)):
            raise InputError("signal contains NaN or inf")
        t = _check_time(integration_time_ms)
        mean = np.maximum(self.expected_counts(np.broadcast_to(s, self.shape), t, temperature_c), 0.0)
        return self._noisy(mean, self.dark_bias, rng)

    def _noisy(
        self, mean_counts: NDArray[np.float32], bias: NDArray[np.float32], rng: np.random.Generator
    ) -> NDArray[np.uint16]:
        """Shot noise on ``mean_counts − bias`` (signal + dark current), read noise, rounding, clipping."""
        epc = np.float32(self.electrons_per_count)
        collected = np.maximum(mean_counts - bias, np.float32(0.0))
        electrons = collected * epc
        noise = rng.standard_normal(mean_counts.shape, dtype=np.float32)
        counts = mean_counts + noise * np.sqrt(collected / epc + np.float32(self.read_noise_counts**2))
        low = electrons < POISSON_BELOW_E
        if np.any(low):
            shot = rng.poisson(electrons[low]).astype(np.float32) / epc
            read = rng.standard_normal(int(low.sum()), dtype=np.float32) * np.float32(self.read_noise_counts)
            counts[low] = (mean_counts[low] - collected[low]) + shot + read
        return np.clip(np.rint(counts), 0, self.camera.saturation_count).astype(np.uint16)

    def dark_frame(
        self, integration_time_ms: float, *, temperature_c: float = 25.0, rng: np.random.Generator
    ) -> NDArray[np.uint16]:
        """A capped-lens frame [counts], (rows, cols, bands) uint16."""
        return self.expose(
            np.zeros(self.shape[-1:], dtype=np.float32), integration_time_ms, temperature_c=temperature_c, rng=rng
        )


class SpectrometerSimulator:
    """One point-spectrometer unit looking at a white tile through a fibre.

    Each pixel integrates a Gaussian line spread (``fwhm_nm``) around its centre wavelength, times
    the detector quantum efficiency and a fixed per-unit pixel response ripple (~2 %).

    Parameters
    ----------
    spectrometer : SpectrometerModel
    unit_seed : int

    Attributes
    ----------
    lsf : (n_pixels, n_wl) ndarray
        Line spread × QE × photon weight × dλ on :data:`WAVELENGTH_NM` [unitless].
    gain_counts_per_unit : float
        [counts per unit of the weighted integral per ms].
    dark_offset : (n_pixels,) ndarray
        Expected dark at the default integration time, 25 °C [counts].
    """

    def __init__(self, spectrometer: SpectrometerModel, *, unit_seed: int = 0) -> None:
        self.spectrometer = spectrometer
        self.unit_seed = int(unit_seed)
        rng = np.random.default_rng(_seed(self.unit_seed, spectrometer.name, "spectrometer-fpn"))
        wl = spectrometer.wavelength_nm
        sigma = spectrometer.fwhm_nm / (2.0 * np.sqrt(2.0 * np.log(2.0)))
        g = np.exp(-0.5 * ((WAVELENGTH_NM[None, :] - wl[:, None]) / sigma) ** 2)
        g /= g.sum(axis=1, keepdims=True)
        ripple = 1.0 + 0.02 * rng.standard_normal(wl.size)
        qe = spectrometer.quantum_efficiency(WAVELENGTH_NM)
        self.lsf = np.asarray(g * (qe * WAVELENGTH_NM / 1000.0)[None, :] * ripple[:, None])
        t0 = spectrometer.default_integration_time_ms
        noon = self.lsf @ (noon_reference_irradiance() * _SPECTRALON)
        self.gain_counts_per_unit = float(SPECTROMETER_NOON_FILL * spectrometer.saturation_count / (noon.max() * t0))
        level = 0.01 * spectrometer.saturation_count if spectrometer.detector == "InGaAs" else 0.004 * 65535
        self.dark_offset = np.asarray(level * (0.8 + 0.4 * rng.random(wl.size)))
        self.electrons_per_count = 4.0
        self.read_noise_counts = 6.0

    def signal(
        self, irradiance: ArrayLike, integration_time_ms: float, *, reflectance: ArrayLike = 1.0
    ) -> NDArray[np.float64]:
        """Noise-free counts without dark, (..., n_pixels) [counts].

        Parameters
        ----------
        irradiance : (..., n_wl) array [W m⁻² nm⁻¹] on the tile
        integration_time_ms : float [ms]
        reflectance : float or (..., n_wl) array, tile reflectance [0–1]
        """
        e = _check_array("irradiance", irradiance)
        rho = _check_array("reflectance", reflectance)
        if e.shape[-1:] != WAVELENGTH_NM.shape:
            raise InputError(f"irradiance must end with {WAVELENGTH_NM.size} wavelengths (400–1800 nm), got {e.shape}")
        t = _check_time(integration_time_ms)
        return np.asarray(((e * rho) @ self.lsf.T) * (self.gain_counts_per_unit * t))

    def dark_level(self, integration_time_ms: float, temperature_c: float = 25.0) -> NDArray[np.float64]:
        """Expected dark (n_pixels,) [counts] at ``integration_time_ms`` [ms] and ``temperature_c`` [°C]."""
        t = _check_time(integration_time_ms)
        growth = (
            SPECTROMETER_DARK_FIXED_SHARE
            + (1.0 - SPECTROMETER_DARK_FIXED_SHARE) * t / self.spectrometer.default_integration_time_ms
        )
        return np.asarray(
            self.dark_offset
            * growth
            * 2.0 ** ((temperature_c - _REFERENCE_TEMPERATURE_C) / SPECTROMETER_DARK_DOUBLING_C)
        )

    def _noisy(self, mean: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float32]:
        epc = self.electrons_per_count
        shot = rng.poisson(np.maximum(mean, 0.0) * epc) / epc
        counts = shot + rng.normal(0.0, self.read_noise_counts, size=mean.shape)
        return np.clip(np.rint(counts), 0, self.spectrometer.saturation_count).astype(np.float32)

    def measure(
        self,
        irradiance: ArrayLike,
        integration_time_ms: float,
        *,
        rng: np.random.Generator,
        reflectance: ArrayLike = 1.0,
        temperature_c: float = 25.0,
    ) -> NDArray[np.float32]:
        """A noisy, 16-bit-clipped reading, (..., n_pixels) float32 [counts] (dark included)."""
        mean = self.signal(irradiance, integration_time_ms, reflectance=reflectance)
        return self._noisy(mean + self.dark_level(integration_time_ms, temperature_c), rng)

    def dark(
        self, integration_time_ms: float, *, rng: np.random.Generator, temperature_c: float = 25.0
    ) -> NDArray[np.float32]:
        """A capped-fibre reading, (n_pixels,) float32 [counts]."""
        return self._noisy(self.dark_level(integration_time_ms, temperature_c), rng)
