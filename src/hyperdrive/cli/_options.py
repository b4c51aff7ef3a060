"""Option checks at the CLI boundary: the error names the option (``Invalid value for '--x': …``).

Integer ranges use typer's own ``min=``; these callbacks cover what click's ranges let through
(NaN and inf pass ``FloatRange``) and paths that must exist.
"""

from __future__ import annotations

import math
from collections.abc import Callable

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
