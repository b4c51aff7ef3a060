"""A seeded weather generator: campaign and drive days whose atmospheres differ from each other.

Three hand-made days (:data:`~hyperdrive.simulation.sun.DAYS`) let a model held out on one of them
see only two other atmospheres. :func:`generate_days` draws as many days as a campaign needs from a
simple climatology of the site's season, each with a sky type:

=============  ===========  ===============================  ==================  ======================
sky type       probability  cloud optical depth τ (mean)      log-τ variability   correlation time
=============  ===========  ===============================  ==================  ======================
``clear``      0.27         0.02–0.10                        0.5                 20 min
``broken``     0.45         0.5–5 (log-uniform)              1.0–1.6             1–5 min (2 s grid)
``overcast``   0.28         8–30 (log-uniform)               0.2–0.5             30 min
=============  ===========  ===============================  ==================  ======================

* Sky-type shares: Boston's annual count of clear / partly cloudy / cloudy days (≈ 98 / 164 / 103,
  NOAA Comparative Climatic Data); broken-cloud days let cumulus pass in minutes, so a cloud edge can
  fall between a camera and a spectrometer exposure; overcast stratus has τ ≈ 10–30 (Rossow & Schiffer,
  ISCCP cloud classes) and almost no direct beam.
* Precipitable water follows the season (monthly means for Boston, ≈ 0.8 cm in January to ≈ 3 cm in
  July, AERONET/radiosonde climatology), ×U(0.7, 1.3) per day and ×1.3 under overcast skies; aerosol
  optical depth at 500 nm is log-normal (median 0.10, σ_log 0.5); ozone follows its spring maximum
  (0.36 atm-cm in April) and autumn minimum (0.29 in October); broadband ground albedo U(0.15, 0.25).

With ``n ≥ 3`` every sky type appears at least once (the first three draws are one of each, then the
days are shuffled), so a leave-one-day-out evaluation always holds out an overcast day once.
"""

from __future__ import annotations

import datetime as _dt
import zlib
from typing import Any

import numpy as np

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.simulation.sun import DAYS, Day, Weather

__all__ = ["SKY_TYPES", "day_from_dict", "day_to_dict", "generate_days", "resolve_days"]

#: sky type → probability of a day (Boston: 98 clear, 164 partly cloudy, 103 cloudy days a year)
SKY_TYPES: dict[str, float] = {"clear": 0.27, "broken": 0.45, "overcast": 0.28}
#: monthly mean precipitable water for Boston, January … December [cm]
MONTHLY_WATER_CM = (0.8, 0.8, 1.0, 1.3, 1.8, 2.4, 3.0, 2.9, 2.3, 1.6, 1.2, 0.9)
#: monthly mean ozone column, January … December [atm-cm]
MONTHLY_OZONE_CM = (0.34, 0.35, 0.36, 0.36, 0.35, 0.33, 0.32, 0.31, 0.30, 0.29, 0.30, 0.32)
#: median and log-σ of the aerosol optical depth at 500 nm [unitless]
AEROSOL_MEDIAN, AEROSOL_LOG_SIGMA = 0.10, 0.5
#: grid step of the cloud process on broken-cloud days [s]: cumulus edges on the scale of seconds
BROKEN_CLOUD_STEP_S = 2.0


def _draw_weather(name: str, sky: str, month: int, rng: np.random.Generator) -> Weather:
    water = MONTHLY_WATER_CM[month - 1] * rng.uniform(0.7, 1.3)
    aerosol = float(np.clip(AEROSOL_MEDIAN * np.exp(AEROSOL_LOG_SIGMA * rng.standard_normal()), 0.02, 0.6))
    ozone = MONTHLY_OZONE_CM[month - 1] + rng.normal(0.0, 0.01)
    albedo = rng.uniform(0.15, 0.25)
    if sky == "clear":
        cloud = {"cloud_mean": rng.uniform(0.02, 0.1), "cloud_variability": 0.5, "cloud_timescale_s": 1200.0}
    elif sky == "broken":
        cloud = {
            "cloud_mean": float(np.exp(rng.uniform(np.log(0.5), np.log(5.0)))),
            "cloud_variability": rng.uniform(1.0, 1.6),
            "cloud_timescale_s": rng.uniform(60.0, 300.0),
            "cloud_step_s": BROKEN_CLOUD_STEP_S,
        }
    else:
        water *= 1.3
        cloud = {
            "cloud_mean": float(np.exp(rng.uniform(np.log(8.0), np.log(30.0)))),
            "cloud_variability": rng.uniform(0.2, 0.5),
            "cloud_timescale_s": 1800.0,
        }
    return Weather(
        name,
        round(float(water), 3),
        round(float(aerosol), 4),
        round(float(ozone), 4),
        ground_albedo=round(float(albedo), 3),
        **{k: round(float(v), 4) for k, v in cloud.items()},
    )


def generate_days(
    n: int, *, seed: int = 0, start: _dt.date = _dt.date(2023, 6, 10), spacing_days: int = 2
) -> dict[str, Day]:
    """Draw ``n`` days of weather from the season's climatology.

    Parameters
    ----------
    n : int
        Number of days (≥ 1).
    seed : int
        Same seed → the same days.
    start : datetime.date
        Date of the first day (local).
    spacing_days : int
        Days between consecutive campaign days (≥ 1); wider spacing spreads the campaign over the
        season (sun path, water vapour, ozone).

    Returns
    -------
    dict
        ``"<date>-<sky type>"`` → :class:`~hyperdrive.simulation.sun.Day`, in date order.

    Examples
    --------
    >>> days = generate_days(5, seed=1)
    >>> len(days), any(k.endswith("overcast") for k in days)
    (5, True)
    """
    if int(n) != n or n < 1:
        raise InputError(f"the number of days must be a positive integer, got {n!r}")
    if int(spacing_days) != spacing_days or spacing_days < 1:
        raise InputError(f"spacing_days must be a positive integer, got {spacing_days!r}")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(b"weather-days")])
    names = list(SKY_TYPES)
    skies = list(names[: min(n, 3)]) if n >= 3 else []
    skies += list(rng.choice(names, size=n - len(skies), p=list(SKY_TYPES.values())))
    rng.shuffle(skies)
    days: dict[str, Day] = {}
    for i, sky in enumerate(skies):
        date = start + _dt.timedelta(days=i * int(spacing_days))
        key = f"{date.isoformat()}-{sky}"
        days[key] = Day(date, _draw_weather(key, str(sky), date.month, rng))
    return days


def day_to_dict(day: Day) -> dict[str, Any]:
    """JSON-able record of a day (stored in campaign and drive metadata)."""
    w = day.weather
    return {
        "date": day.date.isoformat(),
        "weather": {k: getattr(w, k) for k in w.__dataclass_fields__},
    }


def day_from_dict(record: dict[str, Any]) -> Day:
    """Inverse of :func:`day_to_dict`; a malformed record raises :class:`~hyperdrive.errors.InputError`."""
    try:
        return Day(_dt.date.fromisoformat(str(record["date"])), Weather(**record["weather"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"malformed day record {record!r}: {exc}; rewrite it with day_to_dict") from exc


def resolve_days(keys: tuple[str, ...], n_generated: int, *, seed: int) -> dict[str, Day]:
    """The days of a preset: built-in keys of :data:`~hyperdrive.simulation.sun.DAYS`, or generated ones.

    ``n_generated > 0`` draws that many days with :func:`generate_days` (``seed``); otherwise every
    key must be a built-in day.
    """
    if n_generated > 0:
        return generate_days(n_generated, seed=seed)
    unknown = [k for k in keys if k not in DAYS]
    if unknown:
        raise ConfigurationError(f"unknown day(s) {', '.join(unknown)}; choose from {sorted(DAYS)}")
    return {k: DAYS[k] for k in keys}
