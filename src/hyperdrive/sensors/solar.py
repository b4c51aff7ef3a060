"""The sun for the calibration path, in plain NumPy: position, clear-sky irradiance, direct/diffuse split.

The tile's attitude correction (:mod:`hyperdrive.calibration.attitude`) runs in ``calibrate`` and on
the robot, so it must not need the simulator's extra (pvlib). These are the standard published
formulas, vectorised:

* :func:`sun_position` — NOAA's solar calculator (Meeus' low-precision series, with NOAA's
  refraction): apparent zenith within ≈ 0.02° of NREL SPA for 1900–2100, far below the tile's tilt;
* :func:`clear_sky_ghi` — Haurwitz (1945): ``1098 cos z exp(−0.059 / cos z)`` [W m⁻²];
* :func:`erbs_direct_share` — Erbs, Klein & Duffie (1982): the diffuse fraction from the clearness
  index ``kt = GHI / (E₀ cos z)``, with Spencer's (1971) extraterrestrial irradiance ``E₀``.

The simulator keeps pvlib's NREL SPA (:func:`hyperdrive.sensors.geometry.sun_position`) as its truth;
the tests compare these with pvlib where it is installed.

Times [ns since the epoch, UTC], angles [deg], irradiance [W m⁻²].
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["clear_sky_ghi", "day_of_year", "erbs_direct_share", "extraterrestrial_irradiance", "sun_position"]

#: below this cosine of the zenith the clearness index is not divided further (pvlib's default) [unitless]
MIN_COS_ZENITH = 0.065
#: clearness index cap [unitless]
MAX_CLEARNESS_INDEX = 2.0


def day_of_year(time_ns: ArrayLike) -> NDArray[np.int64]:
    """Day of the year, 1–366, of UTC times [ns since the epoch]."""
    t = np.asarray(time_ns, dtype=np.int64).astype("datetime64[ns]")
    return np.asarray((t.astype("datetime64[D]") - t.astype("datetime64[Y]")).astype(np.int64) + 1)


def _refraction_deg(elevation_deg: NDArray[np.float64]) -> NDArray[np.float64]:
    """NOAA's atmospheric refraction [deg] at a geometric elevation [deg]."""
    e = np.asarray(elevation_deg, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = np.tan(np.radians(e))
        high = 58.1 / t - 0.07 / t**3 + 0.000086 / t**5
        low = 1735.0 + e * (-518.2 + e * (103.4 + e * (-12.79 + e * 0.711)))
        below = -20.772 / t
    arcsec = np.where(e > 85.0, 0.0, np.where(e > 5.0, high, np.where(e > -0.575, low, below)))
    return np.asarray(arcsec / 3600.0)


def sun_position(
    time_ns: ArrayLike, latitude_deg: float, longitude_deg: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Apparent solar zenith and azimuth (clockwise from north) [deg] at UTC times [ns since the epoch].

    Arrays of the shape of ``time_ns`` (0-d for a scalar); longitude east positive.
    """
    t = np.asarray(time_ns, dtype=np.int64)
    jd = t / 86_400e9 + 2_440_587.5
    jc = (jd - 2_451_545.0) / 36_525.0
    l0 = np.mod(280.46646 + jc * (36000.76983 + jc * 0.0003032), 360.0)
    m = np.radians(357.52911 + jc * (35999.05029 - 0.0001537 * jc))
    ecc = 0.016708634 - jc * (0.000042037 + 0.0000001267 * jc)
    centre = (
        np.sin(m) * (1.914602 - jc * (0.004817 + 0.000014 * jc))
        + np.sin(2 * m) * (0.019993 - 0.000101 * jc)
        + np.sin(3 * m) * 0.000289
    )
    omega = np.radians(125.04 - 1934.136 * jc)
    apparent_long = np.radians(l0 + centre - 0.00569 - 0.00478 * np.sin(omega))
    mean_obliquity = 23.0 + (26.0 + (21.448 - jc * (46.815 + jc * (0.00059 - jc * 0.001813))) / 60.0) / 60.0
    obliquity = np.radians(mean_obliquity + 0.00256 * np.cos(omega))
    decl = np.arcsin(np.sin(obliquity) * np.sin(apparent_long))
    y = np.tan(obliquity / 2.0) ** 2
    l0r = np.radians(l0)
    eq_time_min = 4.0 * np.degrees(
        y * np.sin(2 * l0r)
        - 2 * ecc * np.sin(m)
        + 4 * ecc * y * np.sin(m) * np.cos(2 * l0r)
        - 0.5 * y * y * np.sin(4 * l0r)
        - 1.25 * ecc * ecc * np.sin(2 * m)
    )
    minutes_utc = np.mod(t, 86_400_000_000_000) / 60e9
    true_solar_min = np.mod(minutes_utc + eq_time_min + 4.0 * longitude_deg, 1440.0)
    hour_angle = np.radians(true_solar_min / 4.0 - 180.0)
    lat = np.radians(latitude_deg)
    cos_z = np.clip(np.sin(lat) * np.sin(decl) + np.cos(lat) * np.cos(decl) * np.cos(hour_angle), -1.0, 1.0)
    zenith = np.degrees(np.arccos(cos_z))
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_a = (np.sin(lat) * cos_z - np.sin(decl)) / (np.cos(lat) * np.sin(np.radians(zenith)))
    a = np.degrees(np.arccos(np.clip(np.nan_to_num(cos_a), -1.0, 1.0)))
    azimuth = np.where(hour_angle > 0, np.mod(a + 180.0, 360.0), np.mod(540.0 - a, 360.0))
    apparent = zenith - _refraction_deg(90.0 - zenith)
    return np.asarray(apparent, dtype=np.float64), np.asarray(azimuth, dtype=np.float64)


def clear_sky_ghi(zenith_deg: ArrayLike) -> NDArray[np.float64]:
    """Haurwitz clear-sky global horizontal irradiance [W m⁻²] at apparent zeniths [deg] (0 at night)."""
    cos_z = np.cos(np.radians(np.asarray(zenith_deg, dtype=np.float64)))
    with np.errstate(divide="ignore", invalid="ignore"):
        ghi = 1098.0 * cos_z * np.exp(-0.059 / cos_z)
    return np.asarray(np.where(cos_z > 0, ghi, 0.0))


def extraterrestrial_irradiance(doy: ArrayLike) -> NDArray[np.float64]:
    """Spencer's extraterrestrial normal irradiance [W m⁻²] on day of year ``doy``."""
    b = 2.0 * np.pi * np.asarray(doy, dtype=np.float64) / 365.0
    rover = 1.00011 + 0.034221 * np.cos(b) + 0.00128 * np.sin(b) + 0.000719 * np.cos(2 * b) + 0.000077 * np.sin(2 * b)
    return np.asarray(1366.1 * rover)


def erbs_direct_share(ghi: ArrayLike, zenith_deg: ArrayLike, doy: ArrayLike) -> NDArray[np.float64]:
    """Direct share ``1 − DHI/GHI`` [0–1] of global horizontal irradiance ``ghi`` [W m⁻²] (Erbs et al.).

    0 where the sun is below 87° of zenith's complement (``zenith ≥ 87°``) or ``ghi`` is not positive.
    """
    g = np.asarray(ghi, dtype=np.float64)
    z = np.asarray(zenith_deg, dtype=np.float64)
    cos_z = np.maximum(np.cos(np.radians(z)), MIN_COS_ZENITH)
    with np.errstate(divide="ignore", invalid="ignore"):
        kt = np.clip(g / (cos_z * extraterrestrial_irradiance(doy)), 0.0, MAX_CLEARNESS_INDEX)
    diffuse = np.where(
        kt <= 0.22,
        1.0 - 0.09 * kt,
        np.where(kt <= 0.8, 0.9511 - 0.1604 * kt + 4.388 * kt**2 - 16.638 * kt**3 + 12.336 * kt**4, 0.165),
    )
    share = np.where((g > 0) & (z < 87.0), 1.0 - diffuse, 0.0)
    return np.asarray(np.clip(share, 0.0, 1.0))
