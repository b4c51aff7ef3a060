"""Point spectrometer models (Ibsen Pebble VIS-NIR and NIR of the HYPER DRIVE system).

Pixel wavelengths are spaced evenly over the documented range; the quantum-efficiency curves are
smooth approximations of silicon and InGaAs detectors (peak-normalised shapes scaled to typical
peak QE), good enough for simulation. Real devices ship their own wavelength calibration: pass it
as ``wavelength_nm`` to :class:`SpectrometerModel` and nothing else changes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import ConfigurationError

__all__ = ["BUILTIN_SPECTROMETERS", "PAIRINGS", "SpectrometerModel", "load_spectrometer"]


@dataclass(frozen=True)
class SpectrometerModel:
    """A grating point spectrometer.

    Attributes
    ----------
    name : str
        ``"vis-nir"`` or ``"nir"`` for the built-ins.
    wavelength_nm : (n_pixels,) ndarray
        Centre wavelength of every pixel, ascending [nm].
    bit_depth : int
        ADC depth [bits]; counts saturate at ``2**bit_depth - 1``.
    detector : str
        ``"Si"`` or ``"InGaAs"``.
    default_integration_time_ms : float
        Integration time used in the calibration campaign (paper Table I) [ms].
    fwhm_nm : float
        Width of the Gaussian line-spread function [nm].
    """

    name: str
    wavelength_nm: NDArray[np.float64] = field(repr=False)
    bit_depth: int
    detector: str
    default_integration_time_ms: float
    fwhm_nm: float

    @property
    def n_pixels(self) -> int:
        """Number of spectral pixels."""
        return int(self.wavelength_nm.size)

    @property
    def saturation_count(self) -> int:
        """Largest digital count, ``2**bit_depth - 1`` [counts]."""
        return int(2**self.bit_depth - 1)

    def quantum_efficiency(self, wavelength_nm: ArrayLike) -> NDArray[np.float64]:
        """Detector quantum efficiency at ``wavelength_nm`` [nm] → [0–1].

        Si: peak ≈ 0.75 near 750 nm, falling to ~0 at 1100 nm; InGaAs: ≈ 0.8 plateau
        1000–1600 nm with cut-on below 950 nm and cut-off near 1700 nm.
        """
        wl = np.asarray(wavelength_nm, dtype=np.float64)
        if self.detector == "Si":
            rise = 1.0 / (1.0 + np.exp(-(wl - 420.0) / 30.0))
            fall = 1.0 / (1.0 + np.exp((wl - 1010.0) / 35.0))
            return np.asarray(0.78 * rise * fall * np.exp(-(((wl - 760.0) / 500.0) ** 2)))
        rise = 1.0 / (1.0 + np.exp(-(wl - 930.0) / 15.0))
        fall = 1.0 / (1.0 + np.exp((wl - 1690.0) / 12.0))
        return np.asarray(0.82 * rise * fall)


#: Built-in spectrometers (paper Sec. III-B and Table I).
BUILTIN_SPECTROMETERS: dict[str, SpectrometerModel] = {
    "vis-nir": SpectrometerModel(
        name="vis-nir",
        wavelength_nm=np.linspace(500.0, 1100.0, 256),
        bit_depth=16,
        detector="Si",
        default_integration_time_ms=0.5,
        fwhm_nm=8.0,
    ),
    "nir": SpectrometerModel(
        name="nir",
        wavelength_nm=np.linspace(950.0, 1700.0, 128),
        bit_depth=16,
        detector="InGaAs",
        default_integration_time_ms=50.0,
        fwhm_nm=12.0,
    ),
}

#: Which spectrometer calibrates which camera.
PAIRINGS: dict[str, str] = {"vnir": "vis-nir", "swir": "nir"}


def load_spectrometer(name: str) -> SpectrometerModel:
    """Return a built-in spectrometer model.

    Parameters
    ----------
    name : str
        ``"vis-nir"`` (Pebble VIS-NIR, 256 px, 500–1100 nm, Si) or ``"nir"`` (Pebble NIR,
        128 px, 950–1700 nm, InGaAs).

    Examples
    --------
    >>> load_spectrometer("nir").n_pixels
    128
    """
    key = name.lower()
    if key not in BUILTIN_SPECTROMETERS:
        raise ConfigurationError(f"unknown spectrometer {name!r}; choose one of {sorted(BUILTIN_SPECTROMETERS)}")
    return BUILTIN_SPECTROMETERS[key]
