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


def _import_numcodecs_quietly() -> None:
    """Drop one warning about the environment, in every process that imports hyperdrive.

    numcodecs ≥ 0.16.4 warns at import when the ``crc32c`` package (which zarr 3.0 installs) is there
    and ``google-crc32c`` is not, and forces that warning past every filter: it would precede each
    one-line CLI message and every Dask worker's output. Only then is numcodecs imported here, with that
    one warning dropped and any other shown; elsewhere nothing is imported.
    """
    import sys
    from importlib.util import find_spec

    if "numcodecs" in sys.modules or find_spec("crc32c") is None or find_spec("google_crc32c") is not None:
        return
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        importlib.import_module("numcodecs")
    for w in caught:
        if "crc32c usage is deprecated" not in str(w.message):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


_import_numcodecs_quietly()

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
