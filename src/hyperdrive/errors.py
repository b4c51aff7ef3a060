"""Exception hierarchy of hyperdrive.

Every error that hyperdrive raises on purpose derives from :class:`HyperdriveError`, so
callers (and the command line) can catch one type. Subpackages define their own subclasses in
their ``errors.py``; the generic ones every subpackage may use live here.
"""

from __future__ import annotations


class HyperdriveError(Exception):
    """Root of every error hyperdrive raises on purpose.

    The message names the problem and, where one exists, the fix.
    """


class InputError(HyperdriveError, ValueError):
    """An argument has the wrong shape, dtype, range or value (NaN/inf, bad units, ...)."""


class FileFormatError(HyperdriveError):
    """A file is missing, truncated, malformed or not of the expected kind.

    Messages name the file (and the element, offset or field where known).
    """


class SensorFileError(FileFormatError):
    """A vendor sensor-calibration XML (or other sensor description) cannot be used."""


class CampaignError(FileFormatError):
    """A calibration campaign store does not follow the schema."""


class ModelFileError(FileFormatError):
    """A white-reference model file is corrupt, foreign or of an unsupported version."""


class ConfigurationError(HyperdriveError):
    """Options that cannot work together, or an unknown name in a registry."""


class DiskFullError(HyperdriveError, OSError):
    """An output could not be written because its disk (or quota) is full; the message names the file."""


class MissingExtraError(HyperdriveError, ImportError):
    """A feature needs an optional dependency group (an "extra") that is not installed.

    The message names the extra and the command that installs it, e.g.
    ``pip install "hyperdrive-hsi[mlp]"``.
    """
