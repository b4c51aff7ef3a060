"""hyperdrive: field calibration of snapshot hyperspectral cameras, and terrain inference.

Data flow, one function per step::

    raw frame ──demosaic──▶ cube ──WhiteModel.predict(spectrum)──▶ white reference
        ──reflectance──▶ reflectance cube ──register──▶ VIS–SWIR cube ──terrain──▶ maps

Heavy submodules (OpenCV, xarray) load on first use of the names below; optional dependency groups
(``[mlp]``, ``[gpu]``, ``[dask]``, ``[sim]``, ``[report]``) only where a feature needs them.
"""

from __future__ import annotations

import importlib
from typing import Any

from hyperdrive.errors import HyperdriveError

__version__ = "0.1.0"

#: public name → module that defines it (imported lazily)
_LAZY: dict[str, str] = {
    "load_camera": "hyperdrive.sensors.camera",
    "CameraModel": "hyperdrive.sensors.camera",
    "load_spectrometer": "hyperdrive.sensors.spectrometer",
    "SpectrometerModel": "hyperdrive.sensors.spectrometer",
    "demosaic": "hyperdrive.sensors.mosaic",
    "read_raw_frame": "hyperdrive.io.rawframe",
    "open_campaign": "hyperdrive.io.campaign",
    "CampaignWriter": "hyperdrive.io.campaign",
    "train_white_model": "hyperdrive.calibration.models",
    "load_white_model": "hyperdrive.calibration.models",
    "reflectance": "hyperdrive.calibration.reflectance",
    "register": "hyperdrive.registration",
    "ndvi": "hyperdrive.terrain",
    "normalized_difference": "hyperdrive.terrain",
    "vegetation_mask": "hyperdrive.terrain",
    "Calibrator": "hyperdrive.pipeline",
}

__all__ = ["HyperdriveError", "__version__", *sorted(_LAZY)]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'hyperdrive' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
