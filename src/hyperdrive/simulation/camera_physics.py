"""Physical settings of the simulated snapshot cameras, and the fixed patterns they draw.

Every setting that decides how hard calibration is lives in one :class:`CameraPhysics` per camera
(:data:`CAMERA_PHYSICS`), with the measurement, datasheet or paper statement behind its value.
The only real sensor data are one SWIR dark frame (640×512, 5 ms, 25 °C) and one SWIR white cube
(168×211×9) of the HYPER DRIVE unit (``shared/sensors/hyper_drive/measured/``, not shipped);
``benchmarks/fit_measured_dark.py`` fits the dark settings below to that frame and prints them.

Dark model (per pixel, counts)::

    dark(t, T) = bias + current · t · 2^((T − 25 °C) / dark_doubling_c)

with a stable ``bias`` (electronic offset: no shot noise, no growth) and a ``current`` [counts/ms
at 25 °C] drawn from three populations: normal pixels (log-normal), hot pixels (log-normal,
brighter) and defect pixels (near the top of the range at 5 ms).

Why the measured 5 ms mean (623 counts) splits into 525 counts of bias and 98 of dark current:
one frame cannot separate a constant from a current, but its *shape* can. Dark current is ≥ 0 and
multiplicative across pixels (log-normal), bias spread and noise are symmetric; the core of the
measured histogram is skewed (p10 − p50 = −30, p90 − p50 = +47 counts), and a three-parameter
(shifted) log-normal fitted to it puts the shift — the bias — at 525 counts (84 % of the mean).
As a check, 19.5 counts/ms at the simulator's 1.34 e⁻/count is 26 ke⁻/s per 15 µm pixel
(≈ 4 fA, ≈ 1.9 nA/cm²), inside the 1–10 nA/cm² of room-temperature InGaAs arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hyperdrive.errors import InputError

__all__ = [
    "CAMERA_PHYSICS",
    "DARK_REFERENCE_TEMPERATURE_C",
    "CameraPhysics",
    "dark_current_maps",
    "dark_doubling_c",
    "gain_maps",
]

#: temperature of the measured SWIR dark frame, at which ``current`` is given [°C]
DARK_REFERENCE_TEMPERATURE_C = 25.0
_BOLTZMANN_EV_PER_K = 8.617333262e-5


def dark_doubling_c(activation_energy_ev: float, exponent: float, temperature_c: float = 25.0) -> float:
    """Temperature step that doubles a dark current ``∝ T^exponent · exp(−E_a / kT)`` [°C].

    ``ln 2 / (n / T + E_a / (k T²))`` at ``temperature_c``.

    Parameters
    ----------
    activation_energy_ev : float
        E_a [eV]: the band gap for diffusion-limited current, half of it for depletion generation.
    exponent : float
        n of the T^n prefactor [unitless]: 3 (diffusion), 1.5 (generation).
    temperature_c : float
        Where the doubling is evaluated [°C].

    Examples
    --------
    >>> round(dark_doubling_c(0.75, 3.0), 1)  # InGaAs, diffusion-limited, 25 °C
    6.4
    """
    t_k = float(temperature_c) + 273.15
    if not (activation_energy_ev > 0 and t_k > 0):
        raise InputError("activation_energy_ev must be > 0 eV and temperature_c above absolute zero")
    return float(np.log(2.0) / (exponent / t_k + activation_energy_ev / (_BOLTZMANN_EV_PER_K * t_k**2)))


@dataclass(frozen=True)
class CameraPhysics:
    """Physical settings of one camera kind (see the module docstring for the dark model).

    Attributes
    ----------
    anchor_wavelength_nm : float or None
        Band (nearest centre) whose noon Spectralon signal sets the absolute sensitivity [nm];
        None: the brightest band.
    anchor_fill : float
        That band's unit-gain signal for 99 % Spectralon under the noon reference irradiance at the
        Table I integration time [fraction of ``saturation_count``].
    bias_counts, bias_sigma_counts : float
        Mean and pixel-to-pixel spread of the stable offset [counts].
    dark_current_counts_per_ms : float
        Median dark current of normal pixels at 25 °C [counts/ms].
    dark_current_sigma_log : float
        Log-normal spread of the normal pixels' current [unitless, natural log].
    hot_pixel_fraction : float
        Share of pixels with a brighter current [0–1].
    hot_pixel_factor, hot_pixel_sigma_log : float
        Median current of hot pixels over that of normal ones, and their log-normal spread [unitless].
    defect_pixel_fraction : float
        Share of defect pixels [0–1].
    defect_current_counts_per_ms : (float, float)
        Uniform range of the defect pixels' current at 25 °C [counts/ms].
    dark_doubling_c : float
        Temperature step that doubles the dark current [°C].
    read_noise_counts : float
        Gaussian read noise [counts].
    prnu_sigma_range : (float, float)
        Per-band photo-response non-uniformity is drawn uniformly in this range [relative].
    corner_ratio_mean, corner_ratio_sigma : float
        Per-band vignetting at the image corner over the centre, drawn normal [unitless].
    """

    anchor_wavelength_nm: float | None
    anchor_fill: float
    bias_counts: float
    bias_sigma_counts: float
    dark_current_counts_per_ms: float
    dark_current_sigma_log: float
    hot_pixel_fraction: float
    hot_pixel_factor: float
    hot_pixel_sigma_log: float
    defect_pixel_fraction: float
    defect_current_counts_per_ms: tuple[float, float]
    dark_doubling_c: float
    read_noise_counts: float
    prnu_sigma_range: tuple[float, float]
    corner_ratio_mean: float
    corner_ratio_sigma: float

    @property
    def mean_dark_current_counts_per_ms(self) -> float:
        """Expected pixel-mean dark current at 25 °C, all populations [counts/ms]."""
        normal = self.dark_current_counts_per_ms * np.exp(0.5 * self.dark_current_sigma_log**2)
        hot = self.dark_current_counts_per_ms * self.hot_pixel_factor * np.exp(0.5 * self.hot_pixel_sigma_log**2)
        defect = float(np.mean(self.defect_current_counts_per_ms))
        f_hot, f_def = self.hot_pixel_fraction, self.defect_pixel_fraction
        return float((1.0 - f_hot - f_def) * normal + f_hot * hot + f_def * defect)


#: Fitted to the measured SWIR dark frame (``benchmarks/fit_measured_dark.py``): bias 525 ± 10 counts,
#: normal current 17.0 counts/ms (σ_log 0.32), 1.7 % hot pixels at 4.5× (σ_log 0.80), and the 10 of
#: 327 680 pixels that read 7100–7600 counts at 5 ms as defects. Doubling 6.4 °C: diffusion-limited
#: InGaAs, I ∝ T³ exp(−E_g/kT) with E_g = 0.75 eV (In0.53Ga0.47As) at 25 °C (:func:`dark_doubling_c`).
#: Absolute scale: paper Sec. V-A measured a mean SWIR signal of 4.5 ± 2 % of full scale at 1195 nm
#: at the Table I time; the 1193.6 nm band gets it under full noon sun, the brightest light of the
#: campaigns (any other hour is dimmer). Vignetting and PRNU: the measured white cube, corner/centre
#: 0.64–0.85 per band (mean 0.74, sd 0.065 over bands; its 10×10 corner patches sit ~0.02 above the
#: image corner, hence 0.72 here) and local non-uniformity 1.4–2.8 % per band.
SWIR_PHYSICS = CameraPhysics(
    anchor_wavelength_nm=1195.0,
    anchor_fill=0.045,
    bias_counts=525.2,
    bias_sigma_counts=10.3,
    dark_current_counts_per_ms=17.04,
    dark_current_sigma_log=0.318,
    hot_pixel_fraction=0.0167,
    hot_pixel_factor=4.49,
    hot_pixel_sigma_log=0.80,
    defect_pixel_fraction=3.05e-5,
    defect_current_counts_per_ms=(1315.0, 1415.0),
    dark_doubling_c=6.4,
    read_noise_counts=2.5,
    prnu_sigma_range=(0.014, 0.028),
    corner_ratio_mean=0.72,
    corner_ratio_sigma=0.065,
)

#: VNIR (XIMEA, CMOSIS CMV2000 silicon, 10 bit): no measured frame exists. Bias 8.2 counts (0.8 % of
#: full scale, the black-level offset of the earlier simulator: many σ of read noise above zero so
#: nothing clips), with the SWIR's relative spread (2 %). Current: the CMV2000 datasheet's 125 e⁻/s at
#: 25 °C over 11 470 e⁻ / 1023 counts = 0.011 counts/ms — negligible at the 0.5 ms of Table I, so
#: the hot/defect shape borrowed from the measured InGaAs frame hardly matters. Doubling 8.4 °C:
#: depletion generation in silicon, D ∝ T^1.5 exp(−E_g(T)/2kT), Varshni E_g(T) (Janesick, *Scientific
#: Charge-Coupled Devices*, SPIE 2001, dark-current formula). Defects at the same place in the range
#: as the SWIR's (≈ 0.87–0.93 of full scale at 5 ms). Absolute scale: no VNIR level was published;
#: Table I's 0.5 ms keeps full-sun Spectralon below saturation (paper Sec. IV-B: "integration times
#: are set low enough to avoid saturation"), so the brightest band sits at 0.75 of full scale at noon.
#: Vignetting and PRNU as the SWIR (both cameras carry IMEC filter-on-chip mosaics).
VNIR_PHYSICS = CameraPhysics(
    anchor_wavelength_nm=None,
    anchor_fill=0.75,
    bias_counts=8.18,
    bias_sigma_counts=0.16,
    dark_current_counts_per_ms=0.0112,
    dark_current_sigma_log=0.318,
    hot_pixel_fraction=0.0167,
    hot_pixel_factor=4.49,
    hot_pixel_sigma_log=0.80,
    defect_pixel_fraction=3.05e-5,
    defect_current_counts_per_ms=(176.0, 189.0),
    dark_doubling_c=8.4,
    read_noise_counts=0.6,
    prnu_sigma_range=(0.014, 0.028),
    corner_ratio_mean=0.72,
    corner_ratio_sigma=0.065,
)

#: Physics of the built-in cameras by name.
CAMERA_PHYSICS: dict[str, CameraPhysics] = {"vnir": VNIR_PHYSICS, "swir": SWIR_PHYSICS}


def dark_current_maps(
    physics: CameraPhysics, shape: tuple[int, ...], rng: np.random.Generator
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Draw a bias map [counts] and a dark-current map [counts/ms at 25 °C] of ``shape``, float32."""
    p = physics
    bias = p.bias_counts + p.bias_sigma_counts * rng.standard_normal(shape)
    z = rng.standard_normal(shape)
    u = rng.random(shape)
    current = p.dark_current_counts_per_ms * np.exp(p.dark_current_sigma_log * z)
    hot = u < p.hot_pixel_fraction
    current[hot] = p.dark_current_counts_per_ms * p.hot_pixel_factor * np.exp(p.hot_pixel_sigma_log * z[hot])
    defect = u > 1.0 - p.defect_pixel_fraction
    lo, hi = p.defect_current_counts_per_ms
    current[defect] = lo + (hi - lo) * rng.random(int(defect.sum()))
    return np.maximum(bias, 0.0).astype(np.float32), current.astype(np.float32)


def gain_maps(
    physics: CameraPhysics,
    shape: tuple[int, int, int],
    field_of_view_deg: float,
    rng: np.random.Generator,
) -> NDArray[np.float32]:
    """Vignetting × PRNU of a (rows, cols, bands) cube [unitless], float32.

    Per band, ``1 − (1 − v_b) · g(ρ)`` with ``g = (1 − cos⁴θ) / (1 − cos⁴θ_corner)`` the cos⁴ shape
    normalised to 1 at the image corner (θ: field angle of the pixel, the optical axis a little off
    centre) and ``v_b`` the band's corner/centre ratio; times ``1 + σ_b · N(0, 1)`` with a per-band σ_b.
    """
    rows, cols, bands = shape
    p = physics
    centre = rng.normal(0.0, 0.03, size=2)
    y = (np.arange(rows) + 0.5) / rows * 2.0 - 1.0 - centre[0]
    x = (np.arange(cols) + 0.5) / cols * 2.0 - 1.0 - centre[1]
    aspect = rows / cols
    tan_half = np.tan(np.radians(field_of_view_deg / 2.0))

    def falloff(rho: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(1.0 - (1.0 + (tan_half * rho) ** 2) ** -2.0)

    g = falloff(np.hypot(x[None, :], aspect * y[:, None])) / falloff(np.asarray(np.hypot(1.0, aspect)))
    corner = np.clip(rng.normal(p.corner_ratio_mean, p.corner_ratio_sigma, size=bands), 0.5, 0.95)
    vignetting = np.clip(1.0 - (1.0 - corner) * g[..., None], 0.05, None)
    sigma = rng.uniform(*p.prnu_sigma_range, size=bands)
    prnu = 1.0 + sigma * rng.standard_normal(shape)
    return (vignetting * prnu).astype(np.float32)
