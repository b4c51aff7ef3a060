"""Errors of :mod:`hyperdrive.registration`."""

from __future__ import annotations

from hyperdrive.errors import HyperdriveError

__all__ = ["RegistrationError"]


class RegistrationError(HyperdriveError):
    """A homography could not be estimated well enough, or the cubes do not overlap in the RGB frame.

    Raised by the ``raise_on_failure=True`` path of the estimators (the default path returns a falsy
    :class:`~hyperdrive.registration.estimate.HomographyEstimate` carrying the reason) and by
    :func:`~hyperdrive.registration.register` when the common area is empty.
    """
