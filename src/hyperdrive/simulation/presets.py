"""Sizes of simulated campaigns (and the binning the scene simulators share).

================  =======  =========  ===================================================
preset            binning  samples    use
================  =======  =========  ===================================================
``tiny``          8        60         unit tests (a couple of seconds); the 3 built-in days
``demo``          4        180        ``hyperdrive demo``; 6 generated days
``paper``         1        2500       full sensor (215×407×24 / 168×211×9); 8 generated days
================  =======  =========  ===================================================

Every preset spreads its samples from early morning to early evening over its days and uses the
Table I integration times. ``tiny`` uses the three built-in days of
:data:`hyperdrive.simulation.sun.DAYS`; the others draw their days from the seeded weather generator
(:func:`hyperdrive.simulation.weather.generate_days`, seed ``weather_seed``), at least one clear, one
broken-cloud and one overcast, so that a day held out of training is not an atmosphere seen before
(the paper recorded three days; five or more let every held-out day be scored against four others).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hyperdrive.errors import ConfigurationError

__all__ = ["PRESETS", "Preset", "get_preset", "preset_days"]


@dataclass(frozen=True)
class Preset:
    """A campaign size.

    Attributes
    ----------
    name : str
    binning : int
        Spatial decimation of the demosaiced cube (rows, cols // binning).
    n_samples : int
        Synchronized samples over all days.
    days : tuple of str
        Keys of :data:`~hyperdrive.simulation.sun.DAYS`, in order (used when ``n_days`` is 0).
    n_days : int
        Number of generated days (0: use ``days``).
    weather_seed : int
        Seed of the generated days (shared by the VNIR and the SWIR campaign and by drives).
    start_hour, end_hour : float
        Local clock time of the first and last sample of each day [h].
    n_dark : int
        Dark captures per day (camera and spectrometer each).
    block : int
        Samples generated and appended per write (bounds memory).
    """

    name: str
    binning: int
    n_samples: int
    days: tuple[str, ...] = ("clear", "hazy", "wet")
    n_days: int = 0
    weather_seed: int = 0
    start_hour: float = 6.0
    end_hour: float = 18.0
    n_dark: int = 2
    block: int = 16


#: Built-in presets by name.
PRESETS: dict[str, Preset] = {
    "tiny": Preset("tiny", binning=8, n_samples=60, n_dark=1),
    "demo": Preset("demo", binning=4, n_samples=180, n_days=6),
    "paper": Preset("paper", binning=1, n_samples=2500, n_dark=4, n_days=8),
}


def get_preset(name: str) -> Preset:
    """Look up a preset; unknown names raise :class:`~hyperdrive.errors.ConfigurationError`."""
    if name not in PRESETS:
        raise ConfigurationError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]


def preset_days(preset: Preset | str) -> dict[str, Any]:
    """The preset's days, key → :class:`~hyperdrive.simulation.sun.Day`, in order."""
    from hyperdrive.simulation.weather import resolve_days

    p = get_preset(preset) if isinstance(preset, str) else preset
    return resolve_days(p.days, p.n_days, seed=p.weather_seed)
