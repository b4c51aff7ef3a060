"""Errors of :mod:`hyperdrive.io` (all derive from :class:`hyperdrive.errors.HyperdriveError`).

Every message names the file (and the frame, topic or field where known) and the fix.
"""

from __future__ import annotations

from hyperdrive.errors import CampaignError, FileFormatError, InputError

__all__ = [
    "BagError",
    "CampaignError",
    "CubeFileError",
    "DatasetError",
    "FileFormatError",
    "FrameError",
    "InputError",
    "RawFrameError",
]


class RawFrameError(FileFormatError):
    """A raw frame or its ``.raw.xml`` sidecar is missing, malformed or disagrees with the pixel file."""


class DatasetError(FileFormatError):
    """A HYPER DRIVE dataset folder (or one of its files) does not follow the layout."""


class BagError(FileFormatError):
    """A ROS bag cannot be read, or holds messages of an unknown or unusable type."""


class CubeFileError(FileFormatError):
    """An ``.npz`` or ENVI cube file is malformed or lacks required metadata."""


class FrameError(InputError):
    """One recorded frame cannot be calibrated (bad shape, band count, NaN spectrum, ...).

    Batch runs report it in the manifest, skip the frame and carry on.
    """
