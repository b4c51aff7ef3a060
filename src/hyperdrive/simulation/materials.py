"""Reflectance spectra of the simulated world, and soil moisture (MARMIT water film).

The spectra live in ``hyperdrive/data/materials/materials.npz`` on a 1 nm grid 400–1800 nm: the
vegetation canopies come from PROSPECT-D + 4SAIL and the bare soils from the PROSAIL soil library
(via the GPL ``prosail`` package, used only by the developer script ``build_materials.py`` kept
beside the data with its parameters); Spectralon, the colour-checker greys, asphalt, concrete and
water are analytic spectra anchored to published values (see that script). The file's SHA-256 is
checked on load.

Wet soil follows MARMIT (Bablet et al. 2018, *Remote Sens. Environ.* 217, 1–17): a fraction ε of
the surface is covered by a water film of thickness L over the dry soil,

    R_wet = (1 − ε) R_dry + ε R_film,
    R_film = r₁₂ + t₁₂ t₂₁ R_dry T_w / (1 − r₂₁ R_dry T_w),    T_w = exp(−2 α_w L)

(Lekner & Dorf 1988), with α_w the water absorption coefficient that PROSPECT ships (``kw``,
[cm⁻¹]), t₁₂ the air→water diffuse transmittance (Stern's ``tav`` at 90°), t₂₁ = t₁₂ / n²,
r = 1 − t. Volumetric moisture θ [%] maps to the film by ``L = FILM_CM_PER_PCT · θ`` and
``ε = 1 − exp(−θ / COVER_SCALE_PCT)`` (the per-soil fits of MARMIT replaced by one monotone
parameterisation over the testbed range 0–48.1 %).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import ConfigurationError, FileFormatError, InputError
from hyperdrive.simulation.sun import WAVELENGTH_NM

__all__ = [
    "MATERIALS",
    "MATERIALS_SHA256",
    "MAX_MOISTURE_PCT",
    "Material",
    "material_reflectance",
    "soil_reflectance",
    "water_absorption_per_cm",
]

#: SHA-256 of the shipped ``materials.npz`` (update after running ``build_materials.py``).
MATERIALS_SHA256 = "cc332d72eff632501c79dbb5960702e37530ed2907c86b96c2ba5471f070b5a8"
#: wettest soil of the paper's testbed [%]
MAX_MOISTURE_PCT = 48.1
#: water film thickness per percent of moisture [cm / %]
FILM_CM_PER_PCT = 0.0012
#: moisture at which 63 % of the surface is covered by the film [%]
COVER_SCALE_PCT = 12.0
#: refractive index of water, constant over 400–1800 nm to ±1 % [unitless]
WATER_REFRACTIVE_INDEX = 1.333


@dataclass(frozen=True)
class Material:
    """A library entry.

    Attributes
    ----------
    name : str
    description : str
    source : str
        ``"prosail"`` or ``"analytic"``.
    wettable : bool
        Accepts ``moisture_pct`` (MARMIT water film).
    """

    name: str
    description: str
    source: str
    wettable: bool = False


def _m(name: str, description: str, source: str = "analytic", wettable: bool = False) -> tuple[str, Material]:
    return name, Material(name, description, source, wettable)


#: Material registry: name → :class:`Material`.
MATERIALS: dict[str, Material] = dict(
    [
        _m("spectralon", "Spectralon 99 % white reference"),
        *(_m(f"checker_grey_{k}", f"colour checker grey row patch {k} (1 = white … 6 = black)") for k in range(1, 7)),
        _m("vegetation_healthy", "green canopy, LAI 4 (PROSPECT-D + 4SAIL)", "prosail"),
        _m("vegetation_stressed", "chlorotic, water-stressed canopy, LAI 2 (PROSPECT-D + 4SAIL)", "prosail"),
        _m("vegetation_dry", "senescent dry canopy, LAI 1.5 (PROSPECT-D + 4SAIL)", "prosail"),
        _m("soil", "bare brown soil, dry (PROSAIL soil library)", "prosail", True),
        _m("sand", "bright sand, dry (PROSAIL soil library, brightened)", "prosail", True),
        _m("asphalt", "aged asphalt road"),
        _m("concrete", "concrete"),
        _m("water", "standing water, ~10 cm"),
    ]
)


@cache
def _library() -> dict[str, Any]:
    ref = resources.files("hyperdrive.data").joinpath("materials", "materials.npz")
    try:
        raw = ref.read_bytes()
    except OSError as exc:
        raise FileFormatError(f"{ref}: material library missing ({exc}); reinstall hyperdrive") from None
    digest = hashlib.sha256(raw).hexdigest()
    if digest != MATERIALS_SHA256:
        raise FileFormatError(
            f"{ref}: SHA-256 {digest} does not match the recorded {MATERIALS_SHA256}; the file is damaged "
            "or was rebuilt without updating MATERIALS_SHA256"
        )
    import io

    with np.load(io.BytesIO(raw), allow_pickle=False) as data:
        names = [str(n) for n in data["names"]]
        return {
            "wavelength_nm": np.asarray(data["wavelength_nm"], dtype=np.float64),
            "spectra": dict(zip(names, np.asarray(data["reflectance"], dtype=np.float64), strict=True)),
            "kw": np.asarray(data["water_absorption_per_cm"], dtype=np.float64),
            "parameters": json.loads(str(data["parameters"])),
        }


def _check_wavelength(wavelength_nm: ArrayLike) -> NDArray[np.float64]:
    wl = np.asarray(wavelength_nm, dtype=np.float64)
    if wl.ndim != 1 or wl.size == 0 or not np.all(np.isfinite(wl)):
        raise InputError(f"wavelength_nm must be a non-empty finite 1-D array [nm], got shape {wl.shape}")
    if wl.min() < WAVELENGTH_NM[0] or wl.max() > WAVELENGTH_NM[-1]:
        raise InputError(
            f"wavelength_nm spans {wl.min():.1f}–{wl.max():.1f} nm; the library covers "
            f"{WAVELENGTH_NM[0]:.0f}–{WAVELENGTH_NM[-1]:.0f} nm"
        )
    return wl


def water_absorption_per_cm(wavelength_nm: ArrayLike = WAVELENGTH_NM) -> NDArray[np.float64]:
    """Absorption coefficient of liquid water (PROSPECT-D ``kw``) at ``wavelength_nm`` [nm] → [cm⁻¹]."""
    wl = _check_wavelength(wavelength_nm)
    lib = _library()
    return np.asarray(np.interp(wl, lib["wavelength_nm"], lib["kw"]))


def _tav90(n: float) -> float:
    """Transmittance of isotropic light (incidence 0–90°) across a flat interface of index ratio ``n``.

    Stern (1964), *Appl. Opt.* 3, 111, in Allen's (1973) closed form for a full hemisphere.
    """
    n2 = n * n
    s, d = n2 + 1.0, n2 - 1.0
    a = (n + 1.0) ** 2 / 2.0
    k = -(d**2) / 4.0
    b = d / 2.0  # at 90° incidence the b-term of the general formula reduces to (n² − 1)/2
    ts = (k**2 / (6 * b**3) + k / b - b / 2) - (k**2 / (6 * a**3) + k / a - a / 2)
    tp = (
        -2 * n2 * (b - a) / s**2
        - 2 * n2 * s * np.log(b / a) / d**2
        + n2 * (1 / b - 1 / a) / 2
        + 16 * n2**2 * (n2**2 + 1) * np.log((2 * s * b - d**2) / (2 * s * a - d**2)) / (s**3 * d**2)
        + 16 * n2**3 * (1 / (2 * s * b - d**2) - 1 / (2 * s * a - d**2)) / s**3
    )
    return float((ts + tp) / 2.0)


def soil_reflectance(
    dry_reflectance: ArrayLike,
    moisture_pct: ArrayLike,
    *,
    wavelength_nm: ArrayLike = WAVELENGTH_NM,
    film_cm_per_pct: float = FILM_CM_PER_PCT,
    cover_scale_pct: float = COVER_SCALE_PCT,
) -> NDArray[np.float64]:
    """Wet-soil reflectance from the dry spectrum (MARMIT water film, see module docstring).

    Parameters
    ----------
    dry_reflectance : (n_wl,) array
        Dry soil reflectance on ``wavelength_nm`` [0–1].
    moisture_pct : float or (...) array
        Soil moisture [%], 0–48.1.
    wavelength_nm : (n_wl,) array
        Wavelengths of ``dry_reflectance`` [nm], within 400–1800.
    film_cm_per_pct : float
        Film thickness per percent of moisture [cm / %].
    cover_scale_pct : float
        Moisture scale of the wetted surface fraction ε [%].

    Returns
    -------
    (..., n_wl) ndarray of float64
        Wet reflectance [0–1]; equals ``dry_reflectance`` at 0 %.

    Examples
    --------
    >>> dry = material_reflectance("sand")
    >>> soil_reflectance(dry, [0.0, 48.1]).shape
    (2, 1401)
    """
    wl = _check_wavelength(wavelength_nm)
    dry = np.asarray(dry_reflectance, dtype=np.float64)
    if dry.shape != wl.shape:
        raise InputError(f"dry_reflectance must have shape {wl.shape} (one value per wavelength), got {dry.shape}")
    if not np.all(np.isfinite(dry) & (dry >= 0) & (dry <= 1)):
        raise InputError("dry_reflectance must be finite and within [0, 1]")
    m = np.asarray(moisture_pct, dtype=np.float64)
    if not np.all(np.isfinite(m) & (m >= 0) & (m <= MAX_MOISTURE_PCT)):
        raise InputError(f"moisture_pct must be within [0, {MAX_MOISTURE_PCT}] %, got {m.min()}–{m.max()}")
    if film_cm_per_pct < 0 or cover_scale_pct <= 0:
        raise InputError("film_cm_per_pct must be ≥ 0 and cover_scale_pct > 0")
    n = WATER_REFRACTIVE_INDEX
    t12 = _tav90(n)
    t21 = t12 / (n * n)
    r12, r21 = 1.0 - t12, 1.0 - t21
    alpha = water_absorption_per_cm(wl)
    film = (film_cm_per_pct * m)[..., None]
    tw = np.exp(-2.0 * alpha * film)
    r_film = r12 + t12 * t21 * dry * tw / (1.0 - r21 * dry * tw)
    eps = (1.0 - np.exp(-m / cover_scale_pct))[..., None]
    return np.asarray(np.clip((1.0 - eps) * dry + eps * r_film, 0.0, 1.0))


def material_reflectance(
    name: str, wavelength_nm: ArrayLike = WAVELENGTH_NM, *, moisture_pct: ArrayLike = 0.0
) -> NDArray[np.float64]:
    """Reflectance of a library material.

    Parameters
    ----------
    name : str
        A key of :data:`MATERIALS`.
    wavelength_nm : (n_wl,) array
        Wavelengths [nm] within 400–1800 (linear interpolation of the 1 nm library).
    moisture_pct : float or (...) array
        Soil moisture [%] (wettable materials only: ``soil``, ``sand``).

    Returns
    -------
    (n_wl,) or (..., n_wl) ndarray of float64
        Reflectance [0–1] (leading dims from ``moisture_pct`` when it is an array).

    Examples
    --------
    >>> material_reflectance("spectralon", [500.0, 1000.0])
    array([0.99, 0.99])
    """
    if name not in MATERIALS:
        raise ConfigurationError(f"unknown material {name!r}; choose one of {sorted(MATERIALS)}")
    wl = _check_wavelength(wavelength_nm)
    lib = _library()
    m = np.asarray(moisture_pct, dtype=np.float64)
    if m.ndim == 0 and m == 0.0:
        return np.asarray(np.interp(wl, lib["wavelength_nm"], lib["spectra"][name]))
    if not MATERIALS[name].wettable:
        wettable = sorted(k for k, v in MATERIALS.items() if v.wettable)
        raise InputError(f"material {name!r} takes no moisture_pct; only {wettable} do")
    dry = lib["spectra"][name]
    wet = soil_reflectance(dry, m, wavelength_nm=lib["wavelength_nm"])
    flat = wet.reshape(-1, wet.shape[-1])
    out = np.stack([np.interp(wl, lib["wavelength_nm"], row) for row in flat])
    return np.asarray(out.reshape(*m.shape, wl.size))


def library_parameters() -> dict[str, Any]:
    """The parameters ``build_materials.py`` recorded in the library file."""
    return dict(_library()["parameters"])
