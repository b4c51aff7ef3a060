"""Correct the spectrometer tile's reading for the robot's pitch and roll (an IMU per frame).

The models learn the camera's white from the tile's spectrum on a level robot (the campaign). On a
drive the robot pitches and rolls (σ ≈ 2° off-road), which turns the tile towards or away from the sun:
its direct-sun term changes by ``cos θ_tilted / cos z`` while the scene, which lies on the ground, does
not move with the robot. With the tile's irradiance ``E = D cos θ + V S`` (direct normal ``D``, diffuse
horizontal ``S``, sky view ``V`` under the fibre ferrule) and ``f = D cos z / GHI`` the direct share of
the global horizontal irradiance, the reading of a level tile is the tilted reading times

    k = (f + V (1 − f)) / (f cos θ / cos z + V (1 − f)).

``f`` is estimated per reading from how bright it is against a clear sky: the dark-corrected signal,
scaled to W m⁻² by :attr:`TileCorrection.clear_sky_scale` (fitted on the campaign's brightest readings,
:func:`fit_tile_correction`), is split into direct and diffuse by the Erbs model, using the Haurwitz
clear-sky irradiance at the apparent solar zenith of the reading's time at the site
(:mod:`hyperdrive.sensors.solar`: plain NumPy, no extra needed).
Under a cloud-covered sun ``f`` → 0 and nothing changes. One broadband factor multiplies the whole
spectrum: the direct share is lower in the blue than in the NIR, which leaves a second-order error
(≈ 0.1 × the correction).

**Whole sky.** The ferrule hides ``1 − V`` of the sky from the tile, and how much of the reading that
removes depends on the split too (1.5 % under an overcast sky, 0.2 % in clear sun), which no model
linear in the tile's reading can learn. A correction with ``whole_sky`` (every model trained by this
version) brings the reading to that of a level tile under the *whole* sky instead,

    k = 1 / (f cos θ / cos z + V (1 − f)),

applied to every reading (a level attitude where none is recorded), the campaign's readings included
(:meth:`TileCorrection.whole_sky_factors`); together with the panel's own factor
(:mod:`~hyperdrive.calibration.panel`) the models then learn ``white = g · irradiance`` with both sides
under the same sky.

Angles [deg], times [ns since the epoch, UTC], signals [counts/ms].
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.sensors import solar
from hyperdrive.sensors.geometry import TILE_SKY_VIEW, incidence_cosine, tilted_plane

__all__ = ["Attitude", "TileCorrection", "fit_tile_correction", "level_for_model", "level_spectrum", "signal_per_ms"]

#: zenith beyond which no correction is made (the sun grazes the tile; Erbs is undefined) [deg]
MAX_ZENITH_DEG = 85.0
#: share of the campaign's readings brighter than the fitted clear sky [unitless]: the 90th percentile
#: of signal / clear-sky irradiance, so a few cloud-enhanced readings do not set the scale
CLEAR_SKY_PERCENTILE = 90.0


@dataclass(frozen=True)
class Attitude:
    """The robot's orientation when a spectrum was read (an IMU sample).

    Attributes
    ----------
    time_ns : int
        Time of the spectrometer reading [ns since the epoch, UTC].
    pitch_deg, roll_deg : float
        Nose up and right side down positive [deg].
    heading_deg : float
        Clockwise from north [deg].
    """

    time_ns: int
    pitch_deg: float
    roll_deg: float
    heading_deg: float

    def __post_init__(self) -> None:
        values = (self.pitch_deg, self.roll_deg, self.heading_deg)
        if not all(math.isfinite(float(v)) for v in values) or max(abs(self.pitch_deg), abs(self.roll_deg)) > 45:
            raise InputError(
                f"attitude must be finite with |pitch|, |roll| ≤ 45°, got pitch {self.pitch_deg}, roll "
                f"{self.roll_deg}, heading {self.heading_deg}; check the IMU's units (degrees)"
            )

    @classmethod
    def from_metadata(cls, meta: dict[str, Any], time_ns: int) -> Attitude | None:
        """From a frame's METADATA (``pitch_deg``, ``roll_deg``, ``heading_deg``); None when absent."""
        keys = ("pitch_deg", "roll_deg", "heading_deg")
        if any(meta.get(k) is None for k in keys):
            return None
        try:
            return cls(int(time_ns), *(float(meta[k]) for k in keys))
        except (TypeError, ValueError) as exc:
            raise InputError(f"frame METADATA pitch/roll/heading must be numbers [deg]: {exc}") from None


@dataclass(frozen=True)
class TileCorrection:
    """How to bring a tilted tile's reading to what a level tile would read.

    Attributes
    ----------
    latitude_deg, longitude_deg : float
        Site [deg, north and east positive].
    altitude_m : float
        Site height [m].
    clear_sky_scale : float
        Dark-corrected spectrometer signal summed over pixels [counts/ms] per W m⁻² of clear-sky global
        horizontal irradiance.
    sky_view : float
        The tile's sky view [0–1] (default: the ferrule geometry, 0.985).
    tile_tilt_deg, tile_azimuth_deg : float
        The tile's mounting on the robot [deg] (azimuth in the robot frame, 0 = forward).
    whole_sky : bool
        Bring readings to a level tile under the whole sky (module docstring), not a level tile under
        its ferrule; False in model files of earlier versions.
    """

    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    clear_sky_scale: float
    sky_view: float = TILE_SKY_VIEW
    tile_tilt_deg: float = 0.0
    tile_azimuth_deg: float = 0.0
    whole_sky: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.clear_sky_scale) and self.clear_sky_scale > 0):
            raise ConfigurationError(f"clear_sky_scale must be > 0 counts/ms per W/m², got {self.clear_sky_scale}")
        if not (0.0 < self.sky_view <= 1.0):
            raise ConfigurationError(f"sky_view must be in (0, 1], got {self.sky_view}")
        if not (abs(self.latitude_deg) <= 90 and abs(self.longitude_deg) <= 180 and math.isfinite(self.altitude_m)):
            raise ConfigurationError(
                f"site must have |latitude| ≤ 90° and |longitude| ≤ 180°, got {self.latitude_deg}, {self.longitude_deg}"
            )

    def direct_share(self, signal_per_ms: float, time_ns: int) -> tuple[float, float, float]:
        """``(f, zenith, azimuth)``: direct share of the global irradiance [0–1] and the sun [deg]."""
        f, zenith, azimuth = self._shares(np.asarray([signal_per_ms]), np.asarray([time_ns]))
        return float(f[0]), float(zenith[0]), float(azimuth[0])

    def direct_shares(self, signal_per_ms: ArrayLike, time_ns: ArrayLike) -> NDArray[np.float64]:
        """Direct share ``f`` [0–1] of readings: dark-corrected signals [counts/ms] at UTC times [ns].

        The signal over :attr:`clear_sky_scale` is the global horizontal irradiance [W m⁻²], split by the
        Erbs model at the reading's apparent solar zenith; 0 where the sun is beyond
        :data:`MAX_ZENITH_DEG` or the signal is not positive.
        """
        return self._shares(signal_per_ms, time_ns)[0]

    def _shares(
        self, signal_per_ms: ArrayLike, time_ns: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(f, zenith, azimuth)`` arrays (:meth:`direct_shares`), the sun's position computed once."""
        sig = np.asarray(signal_per_ms, dtype=np.float64)
        t = np.asarray(time_ns, dtype=np.int64)
        zenith, azimuth = solar.sun_position(t, *self._site())
        with np.errstate(invalid="ignore"):
            ghi = np.where(sig > 0, sig, 0.0) / self.clear_sky_scale  # on the Haurwitz clear-sky scale
        f = solar.erbs_direct_share(ghi, zenith, solar.day_of_year(t))
        return np.asarray(np.where((zenith < MAX_ZENITH_DEG) & (sig > 0), f, 0.0)), zenith, azimuth

    def factor(self, signal_per_ms: float, attitude: Attitude) -> float:
        """Level-over-tilted factor ``k`` for a reading [unitless]: 1 where the sun is low or hidden, and
        ``1 / V`` there with :attr:`whole_sky`."""
        f, zenith, azimuth = self.direct_share(signal_per_ms, attitude.time_ns)
        v = self.sky_view
        if f <= 0.0:
            return 1.0 / v if self.whole_sky else 1.0
        tilt, facing = tilted_plane(
            self.tile_tilt_deg, self.tile_azimuth_deg, attitude.heading_deg, attitude.pitch_deg, attitude.roll_deg
        )
        cos_t = max(float(incidence_cosine(zenith, azimuth, tilt, facing)), 0.0)
        cos_z = math.cos(math.radians(zenith))
        level = 1.0 if self.whole_sky else f + v * (1.0 - f)
        return float(level / (f * cos_t / cos_z + v * (1.0 - f)))

    def whole_sky_factors(
        self, signal_per_ms: ArrayLike, time_ns: ArrayLike, *, sky_view: float | None = None
    ) -> NDArray[np.float64]:
        """``1 / (f + V (1 − f))`` of level readings [unitless]: what a level white of sky view ``V`` (default
        the tile's :attr:`sky_view`; the campaign panel's in :mod:`~hyperdrive.calibration.panel`) reads,
        brought to the whole sky, with ``f`` the readings' direct share (:meth:`direct_shares`)."""
        v = self.sky_view if sky_view is None else float(sky_view)
        f = self.direct_shares(signal_per_ms, time_ns)
        return np.asarray(1.0 / (f + v * (1.0 - f)))

    def _site(self) -> tuple[float, float]:
        return self.latitude_deg, self.longitude_deg

    def to_metadata(self) -> dict[str, float | bool]:
        """JSON-ready fields (model file metadata)."""
        return {k: v if isinstance(v, bool) else float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_metadata(cls, meta: dict[str, Any]) -> TileCorrection:
        """Inverse of :meth:`to_metadata`; a one-line error for a malformed record."""
        try:
            fields = {k: float(meta[k]) for k in cls.__dataclass_fields__ if k in meta and k != "whole_sky"}
            whole = meta.get("whole_sky", False)
            if not isinstance(whole, bool):
                raise TypeError(f"whole_sky must be true or false, got {whole!r}")
            return cls(**fields, whole_sky=whole)
        except (TypeError, ValueError, KeyError) as exc:
            raise ConfigurationError(f"malformed tile correction record {meta!r}: {exc}") from None


def signal_per_ms(pre: Any, spectrum: ArrayLike, integration_time_ms: ArrayLike, temperature_c: Any) -> Any:
    """``(signal, dark)``: dark-corrected spectrometer signal summed over pixels [counts/ms] per reading, and
    the spectrometer dark [counts] of the preprocessing at each reading's exposure and temperature."""
    counts = np.asarray(spectrum, dtype=np.float64)
    t = np.asarray(integration_time_ms, dtype=np.float64)
    dark = np.asarray(pre.spectrometer_dark_counts(t, temperature_c), dtype=np.float64)
    return (np.clip(counts - dark, 0.0, None).sum(axis=-1)) / t, dark


def level_spectrum(
    correction: TileCorrection,
    pre: Any,
    spectrum: ArrayLike,
    integration_time_ms: float,
    attitude: Attitude,
    temperature_c: float | None = None,
) -> NDArray[np.float64]:
    """The raw spectrum a level tile would have read [counts]: ``dark + (counts − dark) · k``.

    Parameters
    ----------
    correction : TileCorrection
    pre : Preprocessing
        The model's preprocessing (its spectrometer dark).
    spectrum : (n_pixels,) array
        Raw spectrum [counts].
    integration_time_ms : float
        Spectrometer exposure [ms].
    attitude : Attitude
        The robot's attitude at the reading.
    temperature_c : float, optional
        Spectrometer temperature [°C].
    """
    signal, dark = signal_per_ms(pre, spectrum, integration_time_ms, temperature_c)
    k = correction.factor(float(signal), attitude)
    counts = np.asarray(spectrum, dtype=np.float64)
    return np.asarray(dark + (counts - dark) * k)


def level_for_model(
    model: Any,
    spectrum: ArrayLike,
    integration_time_ms: float,
    attitude: Attitude | None,
    temperature_c: float | None = None,
    *,
    time_ns: int | None = None,
) -> NDArray[np.float64]:
    """:func:`level_spectrum` with a white model's own correction [counts].

    A reading without an attitude is taken as level at ``time_ns`` (the spectrum's time [ns]), which a
    :attr:`~TileCorrection.whole_sky` correction needs; the spectrum is returned as it is when the model
    has no :attr:`~hyperdrive.calibration.preprocessing.Preprocessing.tile_correction`, or without an
    attitude when the correction is not whole-sky or no time is known.
    """
    pre = getattr(model, "preprocessing", None)
    correction = getattr(pre, "tile_correction", None)
    if correction is not None and attitude is None and correction.whole_sky and time_ns is not None:
        attitude = Attitude(int(time_ns), 0.0, 0.0, 0.0)
    if correction is None or attitude is None:
        return np.asarray(spectrum, dtype=np.float64)
    return level_spectrum(correction, pre, spectrum, integration_time_ms, attitude, temperature_c)


def fit_tile_correction(
    campaign: Any,
    pre: Any,
    *,
    latitude_deg: float | None = None,
    longitude_deg: float | None = None,
    altitude_m: float | None = None,
    samples: NDArray[np.int64] | None = None,
    whole_sky: bool = True,
) -> TileCorrection:
    """Fit :attr:`TileCorrection.clear_sky_scale` on a campaign (level tile, readings of several days).

    ``whole_sky`` sets :attr:`TileCorrection.whole_sky` (then the campaign's features must be brought to
    the whole sky as well: :func:`~hyperdrive.calibration.models.train_white_model` does).

    The scale is the 90th percentile (:data:`CLEAR_SKY_PERCENTILE`) over daytime readings (zenith < 80°)
    of the dark-corrected signal over the Haurwitz clear-sky irradiance: the campaign's clear moments.
    The site defaults to the store's ``site_latitude_deg`` / ``site_longitude_deg`` / ``site_altitude_m``.
    """
    attrs = campaign.dataset.attrs
    lat = attrs.get("site_latitude_deg") if latitude_deg is None else latitude_deg
    lon = attrs.get("site_longitude_deg") if longitude_deg is None else longitude_deg
    alt = attrs.get("site_altitude_m", 0.0) if altitude_m is None else altitude_m
    if lat is None or lon is None:
        raise ConfigurationError(
            "the campaign records no site; give latitude_deg and longitude_deg (the tilt correction needs the sun)"
        )
    idx = np.arange(campaign.n_samples) if samples is None else np.asarray(samples, dtype=np.int64)
    from hyperdrive.calibration.preprocessing import campaign_sample_temperatures

    temps = campaign_sample_temperatures(campaign, "spectrometer")
    spectra = np.asarray(campaign.load_small("spectrometer_counts"), dtype=np.float64)[idx]
    times = np.asarray(campaign.load_small("spectrometer_integration_time_ms"), dtype=np.float64)[idx]
    signal, _ = signal_per_ms(pre, spectra, times, None if temps is None else temps[idx])
    zenith, _ = solar.sun_position(campaign.time_ns[idx], float(lat), float(lon))
    day = zenith < 80.0
    clear = solar.clear_sky_ghi(zenith[day])
    ratio = signal[day] / np.where(clear > 0, clear, np.nan)
    ratio = ratio[np.isfinite(ratio) & (ratio > 0)]
    if ratio.size < 3:
        raise InputError("fewer than 3 daytime campaign readings: cannot fit the tile correction's clear-sky scale")
    return TileCorrection(
        float(lat), float(lon), float(alt), float(np.percentile(ratio, CLEAR_SKY_PERCENTILE)), whole_sky=whole_sky
    )
