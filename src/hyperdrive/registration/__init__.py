"""hyperdrive.registration: lens undistortion, cube→RGB homographies and the fused VIS–SWIR cube.

Homographies act on (x, y) = (col, row) and map native cube pixels into the RGB frame.
"""

from __future__ import annotations

from hyperdrive.registration.errors import RegistrationError
from hyperdrive.registration.estimate import (
    HomographyEstimate,
    estimate_homography_from_checkerboard,
    estimate_homography_from_features,
    estimate_homography_from_points,
)
from hyperdrive.registration.homography import (
    RGB_NATIVE_SHAPE,
    load_homographies,
    load_homography,
    scale_homography,
    transform_points,
    transform_xy,
)
from hyperdrive.registration.undistort import LensIntrinsics, Undistorter, load_intrinsics, undistort
from hyperdrive.registration.warp import Registrar, RegistrationResult, maximal_rectangle, register, valid_area

__all__ = [
    "RGB_NATIVE_SHAPE",
    "HomographyEstimate",
    "LensIntrinsics",
    "Registrar",
    "RegistrationError",
    "RegistrationResult",
    "Undistorter",
    "estimate_homography_from_checkerboard",
    "estimate_homography_from_features",
    "estimate_homography_from_points",
    "load_homographies",
    "load_homography",
    "load_intrinsics",
    "maximal_rectangle",
    "register",
    "scale_homography",
    "transform_points",
    "transform_xy",
    "undistort",
    "valid_area",
]
