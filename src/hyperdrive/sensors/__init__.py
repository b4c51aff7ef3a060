"""Sensor models: snapshot-mosaic cameras (vendor XML) and point spectrometers."""

from hyperdrive.sensors.camera import (
    BUILTIN_CAMERAS,
    Band,
    CameraModel,
    CorrectionMatrix,
    VirtualBand,
    load_camera,
)
from hyperdrive.sensors.spectrometer import (
    BUILTIN_SPECTROMETERS,
    PAIRINGS,
    SpectrometerModel,
    load_spectrometer,
)

__all__ = [
    "BUILTIN_CAMERAS",
    "BUILTIN_SPECTROMETERS",
    "PAIRINGS",
    "Band",
    "CameraModel",
    "CorrectionMatrix",
    "SpectrometerModel",
    "VirtualBand",
    "load_camera",
    "load_spectrometer",
]
