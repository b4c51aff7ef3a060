"""Calibration pipelines: batch runs over recordings (:mod:`.batch`), streaming on the robot (:mod:`.streaming`) and Dask (:mod:`.distributed`).

Names load lazily so that ``import hyperdrive.pipeline`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name → submodule that defines it
_LAZY: dict[str, str] = {
    "Calibrator": "hyperdrive.pipeline.streaming.calibrator",
    "calibrate_run": "hyperdrive.pipeline.batch.run",
    "RunSummary": "hyperdrive.pipeline.batch.run",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'hyperdrive.pipeline' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
