"""Spectral sunlight: SPECTRL2 clear sky from the solar position, plus a stochastic cloud layer.

Three layers (pvlib style): pure functions (:func:`solar_spectrum`, :func:`irradiance_on_plane`),
a small seeded object (:class:`CloudProcess`) and frozen records (:class:`Site`, :class:`Weather`,
:class:`Day`, :class:`SolarSpectrum`) whose fields carry their units.

Clear-sky direct-normal and diffuse-horizontal spectral irradiance come from the Bird simple
spectral model (``pvlib.spectrum.spectrl2``) at the apparent solar zenith of
``pvlib.solarposition``. SPECTRL2 works on 122 irregular wavelengths (≈10–50 nm apart, denser in
the absorption bands); we interpolate linearly onto the 1 nm grid :data:`WAVELENGTH_NM`, which
keeps its water-vapour dips at 940, 1130 and 1400 nm. Below the horizon every value is 0.

Clouds are a grey layer of optical depth τ (no spectral dependence: droplets are much larger than
the wavelength). The direct beam is attenuated by Beer–Lambert along the slant path,
``exp(-τ / cos z)``; a share ``CLOUD_FORWARD_SCATTER / (1 + CLOUD_DIFFUSE_LOSS · τ)`` of the
removed horizontal beam reappears as diffuse light, and the clear-sky diffuse part is dimmed by
``1 / (1 + CLOUD_DIFFUSE_LOSS · τ)``: thin clouds raise the diffuse share, thick ones dim
everything (an empirical two-stream-like parameterisation, not a radiative-transfer solution).
"""

from __future__ import annotations

import datetime as _dt
import zlib
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import InputError
from hyperdrive.sensors.geometry import incidence_cosine, sun_position

__all__ = [
    "BOSTON",
    "DAYS",
    "WAVELENGTH_NM",
    "CloudProcess",
    "Day",
    "Site",
    "SolarSpectrum",
    "Weather",
    "irradiance_on_plane",
    "solar_spectrum",
]

#: Simulation wavelength grid, 400–1800 nm in 1 nm steps [nm].
WAVELENGTH_NM: NDArray[np.float64] = np.arange(400, 1801, dtype=np.float64)

#: share of the cloud-removed direct beam that reaches the ground as diffuse light [unitless]
CLOUD_FORWARD_SCATTER = 0.8
#: how fast a thickening cloud dims the diffuse light [1 / optical depth]
CLOUD_DIFFUSE_LOSS = 0.12

_NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class Site:
    """Where the sun is observed.

    Attributes
    ----------
    name : str
    latitude_deg : float
        Geodetic latitude, north positive [deg].
    longitude_deg : float
        Longitude, east positive [deg].
    altitude_m : float
        Height above sea level [m].
    utc_offset_h : float
        Local clock offset from UTC used by :meth:`Day.time_ns` [h] (Boston summer time: −4).
    """

    name: str = "Boston"
    latitude_deg: float = 42.34
    longitude_deg: float = -71.09
    altitude_m: float = 10.0
    utc_offset_h: float = -4.0

    @property
    def surface_pressure_pa(self) -> float:
        """Barometric surface pressure of a standard atmosphere at ``altitude_m`` [Pa]."""
        return float(101325.0 * (1.0 - 2.25577e-5 * self.altitude_m) ** 5.25588)


#: Default site (Northeastern University, Boston).
BOSTON = Site()


@dataclass(frozen=True)
class Weather:
    """Atmosphere of one day.

    Attributes
    ----------
    name : str
    precipitable_water_cm : float
        Column water vapour [cm].
    aerosol_turbidity_500nm : float
        Aerosol optical depth at 500 nm [unitless].
    ozone_cm : float
        Ozone column [atm-cm].
    cloud_mean : float
        Mean cloud optical depth [unitless]; 0 for a cloudless sky.
    cloud_variability : float
        Standard deviation of log optical depth [unitless].
    cloud_timescale_s : float
        Correlation time of the cloud process [s].
    ground_albedo : float
        Broadband ground albedo seen by tilted planes [0–1].
    cloud_step_s : float
        Grid step of the exact cloud-process sampling [s]; a few seconds resolve passing cumulus.
    """

    name: str
    precipitable_water_cm: float
    aerosol_turbidity_500nm: float
    ozone_cm: float
    cloud_mean: float = 0.0
    cloud_variability: float = 0.0
    cloud_timescale_s: float = 1200.0
    ground_albedo: float = 0.2
    cloud_step_s: float = 30.0


@dataclass(frozen=True)
class Day:
    """One simulated day: a date and its weather.

    Attributes
    ----------
    date : datetime.date
        Calendar date (local).
    weather : Weather
    """

    date: _dt.date
    weather: Weather

    def time_ns(self, local_hour: ArrayLike, *, site: Site = BOSTON) -> NDArray[np.int64]:
        """Timestamps of local clock hours on this day.

        Parameters
        ----------
        local_hour : array
            Local clock time [h], e.g. 12.5 for 12:30.
        site : Site
            Provides the UTC offset [h].

        Returns
        -------
        ndarray of int64
            Same shape as ``local_hour`` [ns since epoch, UTC].
        """
        midnight = _dt.datetime(self.date.year, self.date.month, self.date.day, tzinfo=_dt.UTC)
        base_s = int(midnight.timestamp()) - round(site.utc_offset_h * 3600)
        seconds = np.asarray(local_hour, dtype=np.float64) * 3600.0
        return (base_s * _NS_PER_S + np.round(seconds * _NS_PER_S)).astype(np.int64)


#: Three built-in campaign days with different weather (one wet), early summer in Boston.
DAYS: dict[str, Day] = {
    "clear": Day(
        _dt.date(2023, 6, 14),
        Weather("clear", 1.2, 0.06, 0.32, cloud_mean=0.05, cloud_variability=0.5),
    ),
    "hazy": Day(
        _dt.date(2023, 6, 15),
        Weather("hazy", 2.4, 0.22, 0.30, cloud_mean=0.8, cloud_variability=1.0, cloud_timescale_s=900.0),
    ),
    "wet": Day(
        _dt.date(2023, 6, 16),
        Weather("wet", 4.2, 0.12, 0.29, cloud_mean=6.0, cloud_variability=0.9, cloud_timescale_s=1800.0),
    ),
}


@dataclass(frozen=True)
class SolarSpectrum:
    """Spectral irradiance at the ground.

    Fields are ``(n_wl,)`` for one timestamp or ``(n_times, n_wl)`` for an array of timestamps.

    Attributes
    ----------
    wavelength_nm : (n_wl,) ndarray [nm]
    direct_normal : (..., n_wl) ndarray
        Direct beam on a plane facing the sun [W m⁻² nm⁻¹].
    diffuse_horizontal : (..., n_wl) ndarray
        Sky diffuse on a horizontal plane [W m⁻² nm⁻¹].
    zenith_deg, azimuth_deg : 0-d or (n_times,) ndarray
        Apparent solar zenith and azimuth (clockwise from north) [deg].
    time_ns : int or (n_times,) ndarray [ns since epoch, UTC]
    cloud_optical_depth : 0-d or (n_times,) ndarray [unitless]
    """

    wavelength_nm: NDArray[np.float64] = field(repr=False)
    direct_normal: NDArray[np.float64] = field(repr=False)
    diffuse_horizontal: NDArray[np.float64] = field(repr=False)
    zenith_deg: NDArray[np.float64]
    azimuth_deg: NDArray[np.float64]
    time_ns: NDArray[np.int64]
    cloud_optical_depth: NDArray[np.float64]

    @property
    def global_horizontal(self) -> NDArray[np.float64]:
        """Direct + diffuse on a horizontal plane [W m⁻² nm⁻¹]."""
        cosz = np.clip(np.cos(np.radians(self.zenith_deg)), 0.0, None)
        return np.asarray(self.direct_normal * np.asarray(cosz)[..., None] + self.diffuse_horizontal)


class CloudProcess:
    """Seeded stochastic cloud optical depth through the day.

    ``log τ`` follows an Ornstein–Uhlenbeck process of unit variance and correlation time
    ``timescale_s``, sampled exactly on a ``step_s`` grid for each UTC day and interpolated in
    between; τ = ``mean · exp(variability · X − variability² / 2)`` so that E[τ] = ``mean``.
    Each day's path depends only on (seed, day), so querying any set of times is reproducible.

    Parameters
    ----------
    seed : int
    mean : float
        Mean optical depth [unitless] (≥ 0).
    variability : float
        Standard deviation of the log optical depth [unitless] (≥ 0).
    timescale_s : float
        Correlation time [s].
    step_s : float
        Grid step of the exact OU sampling [s].

    Examples
    --------
    >>> clouds = CloudProcess.from_weather(DAYS["wet"].weather, seed=1)
    >>> tau = clouds.optical_depth(DAYS["wet"].time_ns([9.0, 12.0]))
    """

    def __init__(
        self,
        seed: int,
        *,
        mean: float = 1.0,
        variability: float = 1.0,
        timescale_s: float = 1200.0,
        step_s: float = 30.0,
    ) -> None:
        for label, value in (("mean", mean), ("variability", variability)):
            if not np.isfinite(value) or value < 0:
                raise InputError(f"cloud {label} must be finite and ≥ 0, got {value}")
        if not (timescale_s > 0 and step_s > 0):
            raise InputError(f"cloud timescale_s and step_s must be > 0 s, got {timescale_s} and {step_s}")
        self.seed = int(seed)
        self.mean = float(mean)
        self.variability = float(variability)
        self.timescale_s = float(timescale_s)
        self.step_s = float(step_s)
        self._paths: dict[int, NDArray[np.float64]] = {}

    @classmethod
    def from_weather(cls, weather: Weather, *, seed: int) -> CloudProcess:
        """The cloud process of a :class:`Weather` (its ``cloud_*`` fields)."""
        return cls(
            seed,
            mean=weather.cloud_mean,
            variability=weather.cloud_variability,
            timescale_s=weather.cloud_timescale_s,
            step_s=weather.cloud_step_s,
        )

    def _path(self, day: int) -> NDArray[np.float64]:
        if day not in self._paths:
            n = int(np.ceil(86400.0 / self.step_s)) + 2
            rng = np.random.default_rng([self.seed & 0xFFFFFFFF, day & 0xFFFFFFFF, zlib.crc32(b"clouds")])
            phi = np.exp(-self.step_s / self.timescale_s)
            noise = rng.standard_normal(n)
            x = np.empty(n)
            x[0] = noise[0]
            scale = np.sqrt(1.0 - phi * phi)
            for i in range(1, n):
                x[i] = phi * x[i - 1] + scale * noise[i]
            self._paths[day] = x
        return self._paths[day]

    def optical_depth(self, time_ns: ArrayLike) -> NDArray[np.float64]:
        """Cloud optical depth at ``time_ns`` [ns since epoch, UTC] → same shape [unitless]."""
        t = np.asarray(time_ns, dtype=np.int64)
        days = t // (86400 * _NS_PER_S)
        seconds = (t - days * 86400 * _NS_PER_S) / _NS_PER_S
        x = np.empty(t.shape, dtype=np.float64)
        for day in np.unique(days):
            sel = days == day
            path = self._path(int(day))
            grid = np.arange(path.size) * self.step_s
            x[sel] = np.interp(seconds[sel], grid, path)
        v = self.variability
        return np.asarray(self.mean * np.exp(v * x - 0.5 * v * v))


def _check_times(time_ns: ArrayLike) -> NDArray[np.int64]:
    t = np.asarray(time_ns)
    if not np.issubdtype(t.dtype, np.integer):
        raise InputError(f"time_ns must be integer nanoseconds since the epoch (UTC), got dtype {t.dtype}")
    if t.ndim > 1:
        raise InputError(f"time_ns must be a scalar or 1-D array, got shape {t.shape}")
    return t.astype(np.int64)


def solar_spectrum(
    time_ns: ArrayLike,
    *,
    site: Site = BOSTON,
    weather: Weather = DAYS["clear"].weather,
    cloud: CloudProcess | ArrayLike | None = None,
) -> SolarSpectrum:
    """Direct-normal and diffuse-horizontal spectral irradiance at the ground.

    Parameters
    ----------
    time_ns : int or (n_times,) array of int
        Timestamps [ns since epoch, UTC].
    site : Site
        Location [deg, m].
    weather : Weather
        Water vapour [cm], aerosol turbidity at 500 nm, ozone [atm-cm].
    cloud : CloudProcess, float or (n_times,) array, optional
        Cloud optical depth [unitless] or a process giving it; ``None`` is a cloudless sky.

    Returns
    -------
    SolarSpectrum
        Fields on :data:`WAVELENGTH_NM` [W m⁻² nm⁻¹]; ``(n_wl,)`` for a scalar time, else
        ``(n_times, n_wl)``. Zero while the sun is below the horizon.

    Examples
    --------
    >>> noon = solar_spectrum(DAYS["clear"].time_ns(13.0))
    >>> noon.direct_normal.shape
    (1401,)
    """
    import pandas as pd

    from hyperdrive._extras import require_extra

    require_extra("sim")
    from pvlib.atmosphere import get_relative_airmass
    from pvlib.spectrum import spectrl2

    t = _check_times(time_ns)
    scalar = t.ndim == 0
    t1 = np.atleast_1d(t)
    index = pd.DatetimeIndex(t1.astype("datetime64[ns]"), tz="UTC")
    zenith, azimuth = sun_position(t1, site.latitude_deg, site.longitude_deg, site.altitude_m)
    up = zenith < 89.5
    z_calc = np.where(up, zenith, 89.5)
    airmass = np.asarray(get_relative_airmass(z_calc, model="kasten1966"), dtype=np.float64)
    res = spectrl2(
        apparent_zenith=z_calc,
        aoi=z_calc,
        surface_tilt=0.0,
        ground_albedo=weather.ground_albedo,
        surface_pressure=site.surface_pressure_pa,
        relative_airmass=airmass,
        precipitable_water=weather.precipitable_water_cm,
        ozone=weather.ozone_cm,
        aerosol_turbidity_500nm=weather.aerosol_turbidity_500nm,
        dayofyear=np.asarray(index.day_of_year, dtype=np.float64),
    )
    wl_model = np.asarray(res["wavelength"], dtype=np.float64)
    dni = np.stack([np.interp(WAVELENGTH_NM, wl_model, col, left=0.0, right=0.0) for col in np.asarray(res["dni"]).T])
    dhi = np.stack([np.interp(WAVELENGTH_NM, wl_model, col, left=0.0, right=0.0) for col in np.asarray(res["dhi"]).T])
    dni = np.nan_to_num(np.clip(dni, 0.0, None)) * up[:, None]
    dhi = np.nan_to_num(np.clip(dhi, 0.0, None)) * up[:, None]

    if cloud is None:
        tau = np.zeros(t1.shape)
    elif isinstance(cloud, CloudProcess):
        tau = cloud.optical_depth(t1)
    else:
        tau = np.broadcast_to(np.asarray(cloud, dtype=np.float64), t1.shape).copy()
        if not np.all(np.isfinite(tau) & (tau >= 0)):
            raise InputError("cloud optical depth must be finite and ≥ 0")
    cosz = np.cos(np.radians(z_calc))
    beam = np.exp(-tau / cosz)
    dim = 1.0 / (1.0 + CLOUD_DIFFUSE_LOSS * tau)
    removed_horizontal = dni * (cosz * (1.0 - beam))[:, None]
    dhi = dhi * dim[:, None] + CLOUD_FORWARD_SCATTER * dim[:, None] * removed_horizontal
    dni = dni * beam[:, None]

    if scalar:
        return SolarSpectrum(
            WAVELENGTH_NM, dni[0], dhi[0], np.asarray(zenith[0]), np.asarray(azimuth[0]), t, np.asarray(tau[0])
        )
    return SolarSpectrum(WAVELENGTH_NM, dni, dhi, zenith, azimuth, t1, tau)


def irradiance_on_plane(
    spectrum: SolarSpectrum,
    *,
    tilt_deg: float,
    azimuth_deg: float,
    sky_view: float = 1.0,
    shadowed: bool | ArrayLike = False,
    ground_albedo: float = 0.0,
) -> NDArray[np.float64]:
    """Spectral irradiance on a tilted plane.

    ``E = DNI · max(cos θᵢ, 0) · (not shadowed) + DHI · (1 + cos β)/2 · sky_view
    + GHI · albedo · (1 − cos β)/2`` with θᵢ the angle of incidence and β the tilt (isotropic sky).

    Parameters
    ----------
    spectrum : SolarSpectrum
    tilt_deg : float
        Plane tilt from horizontal [deg], 0–180.
    azimuth_deg : float
        Direction the plane faces, clockwise from north [deg].
    sky_view : float
        Fraction of the (tilted) sky dome the plane sees [0–1].
    shadowed : bool or (n_times,) array of bool
        Direct beam blocked.
    ground_albedo : float
        Broadband albedo of the ground the plane sees [0–1].

    Returns
    -------
    (..., n_wl) ndarray
        Same leading shape as ``spectrum.direct_normal`` [W m⁻² nm⁻¹].
    """
    if not (0.0 <= tilt_deg <= 180.0) or not np.isfinite(azimuth_deg):
        raise InputError(f"tilt_deg must be in [0, 180] and azimuth_deg finite, got {tilt_deg}, {azimuth_deg}")
    if not (0.0 <= sky_view <= 1.0) or not (0.0 <= ground_albedo <= 1.0):
        raise InputError(f"sky_view and ground_albedo must be in [0, 1], got {sky_view}, {ground_albedo}")
    b = np.radians(tilt_deg)
    cos_inc = incidence_cosine(spectrum.zenith_deg, spectrum.azimuth_deg, tilt_deg, azimuth_deg)
    lit = np.clip(cos_inc, 0.0, None) * (1.0 - np.asarray(shadowed, dtype=np.float64))
    direct = spectrum.direct_normal * np.asarray(lit)[..., None]
    diffuse = spectrum.diffuse_horizontal * (0.5 * (1.0 + np.cos(b)) * sky_view)
    ground = spectrum.global_horizontal * (ground_albedo * 0.5 * (1.0 - np.cos(b)))
    return np.asarray(direct + diffuse + ground)
