"""Option checks at the CLI boundary: the error names the option (``Invalid value for '--x': …``).

Integer ranges use typer's own ``min=``; these callbacks cover what click's ranges let through
(NaN and inf pass ``FloatRange``) and paths that must exist.

Name lists come from their registries, read on use (so that ``import`` stays cheap and a model
registered at run time is a choice): a ``choice`` callback checks the value against the registry,
and ``{NAME}`` in an option's help (``NAME`` a key of :data:`HELP_NAMES`) is replaced by the
registry's names when ``--help`` is printed, for commands registered with ``cls=RegistryHelp``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from typing import Any

import typer
from typer.core import TyperCommand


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


#: registries behind the options' choices, by the name their help text writes as ``{NAME}``
HELP_NAMES: dict[str, Callable[[], Iterable[str]]] = {
    "CUBE_FORMATS": _registry("hyperdrive.io.cubefile", "CUBE_FORMATS"),
    "CUBE_SUFFIXES": _registry("hyperdrive.io.cubefile", "CUBE_SUFFIXES"),
    "WHITE_MODELS": _registry("hyperdrive.calibration.models.registry", "WHITE_MODELS"),
    "SPLITS": _registry("hyperdrive.calibration.split", "SPLITS"),
    "DEVICES": _registry("hyperdrive.calibration.models.registry", "DEVICES"),
    "FEATURE_KINDS": _registry("hyperdrive.calibration.preprocessing", "FEATURE_KINDS"),
    "DARK_MODES": _registry("hyperdrive.calibration.preprocessing", "DARK_MODES"),
    "AUGMENT_MODES": _registry("hyperdrive.calibration.augment", "AUGMENT_MODES"),
    "INTERPOLATIONS": _registry("hyperdrive.registration.warp", "INTERPOLATIONS"),
    "THRESHOLD_METHODS": _registry("hyperdrive.terrain.segmentation", "THRESHOLD_METHODS"),
    "DEMO_PRESETS": _registry("hyperdrive.demo.run", "MLP_MAX_EPOCHS"),
}

_PLACEHOLDER = re.compile(r"\{([A-Z_]+)\}")


def fill_help(text: str) -> str:
    """``text`` with each ``{NAME}`` of :data:`HELP_NAMES` replaced by the registry's names (``a | b | c``)."""

    def names(match: re.Match[str]) -> str:
        registry = HELP_NAMES.get(match[1])
        return match[0] if registry is None else " | ".join(registry())

    return _PLACEHOLDER.sub(names, text)


class RegistryHelp(TyperCommand):
    """A command whose options' help lists the current names of their registries (see :func:`fill_help`)."""

    def format_help(self, ctx: Any, formatter: Any) -> None:
        for param in self.params:  # the template is kept: a later --help shows a later registry
            template = getattr(param, "_help_template", None) or getattr(param, "help", None)
            if isinstance(template, str) and "{" in template:
                param._help_template = template  # type: ignore[attr-defined]
                param.help = fill_help(template)  # type: ignore[attr-defined]
        super().format_help(ctx, formatter)


#: choices of options that several commands share
CUBE_FORMATS = choice(HELP_NAMES["CUBE_FORMATS"])
DARK_SCALINGS = choice(_registry("hyperdrive.calibration.gain", "DARK_SCALINGS"))
BAG_FORMATS = choice(_registry("hyperdrive.io.rosbag", "BAG_FORMATS"))
SPLITS = choice(HELP_NAMES["SPLITS"])
WHITE_MODELS = choice(HELP_NAMES["WHITE_MODELS"])
FEATURES = choice(lambda: ("default", *HELP_NAMES["FEATURE_KINDS"]()))
DARK_MODES = choice(HELP_NAMES["DARK_MODES"])
AUGMENT_MODES = choice(HELP_NAMES["AUGMENT_MODES"])
PRESETS = choice(_registry("hyperdrive.simulation.presets", "PRESETS"))
DAYS = choice(_registry("hyperdrive.simulation.sun", "DAYS"))
CAMERAS = choice(lambda: ("vnir", "swir"))
DEVICES = choice(HELP_NAMES["DEVICES"])
INTERPOLATIONS = choice(HELP_NAMES["INTERPOLATIONS"])
THRESHOLD_METHODS = choice(HELP_NAMES["THRESHOLD_METHODS"])
DEMO_PRESETS = choice(HELP_NAMES["DEMO_PRESETS"])
