"""Sizes of simulated campaigns (and the binning the scene simulators share).

================  =======  =========  ===================================================
preset            binning  samples    use
================  =======  =========  ===================================================
``tiny``          8        60         unit tests (a couple of seconds)
``demo``          4        180        ``hyperdrive demo`` (well under a minute)
``paper``         1        2500       full sensor (215×407×24 / 168×211×9), paper scale
================  =======  =========  ===================================================

Every preset spreads its samples from early morning to early evening over the three built-in
days of :data:`hyperdrive.simulation.sun.DAYS` (different weather, one wet) and uses the Table I
integration times.
"""

from __future__ import annotations

from dataclasses import dataclass

from hyperdrive.errors import ConfigurationError

__all__ = ["PRESETS", "Preset", "get_preset"]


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
        Keys of :data:`~hyperdrive.simulation.sun.DAYS`, in order.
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
    start_hour: float = 6.0
    end_hour: float = 18.0
    n_dark: int = 2
    block: int = 16


#: Built-in presets by name.
PRESETS: dict[str, Preset] = {
    "tiny": Preset("tiny", binning=8, n_samples=60, n_dark=1),
    "demo": Preset("demo", binning=4, n_samples=180),
    "paper": Preset("paper", binning=1, n_samples=2500, n_dark=4),
}


def get_preset(name: str) -> Preset:
    """Look up a preset; unknown names raise :class:`~hyperdrive.errors.ConfigurationError`."""
    if name not in PRESETS:
        raise ConfigurationError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]
