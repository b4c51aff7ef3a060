"""Errors of :mod:`hyperdrive.sensors` (re-exported from the root hierarchy)."""

from hyperdrive.errors import InputError, SensorFileError

__all__ = ["InputError", "SensorFileError"]
