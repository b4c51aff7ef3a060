"""Option checks at the CLI boundary: the error names the option (``Invalid value for '--x': …``).

Integer ranges use typer's own ``min=``; these callbacks cover what click's ranges let through
(NaN and inf pass ``FloatRange``) and paths that must exist.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import typer


def finite(minimum: float | None = None, *, strict: bool = False, unit: str = "") -> Callable[..., float | None]:
    """Callback accepting a finite float ≥ ``minimum`` (> with ``strict``); None passes."""
    bound = "" if minimum is None else f" {'>' if strict else '≥'} {minimum:g}"
    suffix = f" [{unit}]" if unit else ""

    def check(value: float | None) -> float | None:
        if value is None:
            return None
        low = minimum is not None and (value <= minimum if strict else value < minimum)
        if not math.isfinite(value) or low:
            raise typer.BadParameter(f"{value} is not a finite number{bound}{suffix}")
        return value

    return check


def choice(allowed: Callable[[], Iterable[str]]) -> Callable[..., str | None]:
    """Callback accepting one of ``allowed()`` (called lazily: the registries import on use); None passes."""

    def check(value: str | None) -> str | None:
        names = sorted(allowed())
        if value is not None and value not in names:
            raise typer.BadParameter(f"{value!r} is not one of {', '.join(names)}")
        return value

    return check


def _registry(module: str, name: str) -> Callable[[], Iterable[str]]:
    def names() -> Iterable[str]:
        import importlib

        return list(getattr(importlib.import_module(module), name))

    return names


#: choices of options that several commands share
CUBE_FORMATS = choice(_registry("hyperdrive.pipeline.batch.outputs", "FORMATS"))
DARK_SCALINGS = choice(_registry("hyperdrive.calibration.gain", "DARK_SCALINGS"))
BAG_FORMATS = choice(_registry("hyperdrive.io.rosbag", "BAG_FORMATS"))
SPLITS = choice(_registry("hyperdrive.calibration.split", "SPLITS"))
PRESETS = choice(_registry("hyperdrive.simulation.presets", "PRESETS"))
DAYS = choice(_registry("hyperdrive.simulation.sun", "DAYS"))
CAMERAS = choice(lambda: ("vnir", "swir"))
DEVICES = choice(lambda: ("cpu", "cuda"))
INTERPOLATIONS = choice(_registry("hyperdrive.registration.warp", "INTERPOLATIONS"))
THRESHOLD_METHODS = choice(_registry("hyperdrive.terrain.segmentation", "THRESHOLD_METHODS"))
DEMO_PRESETS = choice(_registry("hyperdrive.demo.run", "MLP_MAX_EPOCHS"))
