"""Geometry of the sensor head on the robot: the spectrometer tile's sky view and its orientation.

One implementation, used by the simulator (to render the tile's light) and by calibration (to correct
the tile's reading for the robot's attitude, :mod:`hyperdrive.calibration.attitude`).

Angles are in degrees; azimuths clockwise from north; the robot frame is (forward, right, up).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import ConfigurationError

__all__ = [
    "FERRULE_HEIGHT_M",
    "FERRULE_OCCLUDER_RADIUS_M",
    "TILE_SKY_VIEW",
    "attitude_from_quaternion",
    "incidence_cosine",
    "occluder_sky_view",
    "quaternion_from_attitude",
    "sun_position",
    "tilted_plane",
]


def occluder_sky_view(radius_m: float, height_m: float) -> float:
    """Sky view of a point under a centred disc occluder: ``1 − r² / (r² + h²)`` [0–1].

    The cosine-weighted (irradiance) share of the hemisphere hidden by a disc of radius ``r`` [m]
    held ``h`` [m] above the point is ``sin² θ`` with ``tan θ = r / h``.
    """
    if not (radius_m >= 0 and height_m > 0 and np.isfinite(radius_m) and np.isfinite(height_m)):
        raise ConfigurationError(f"occluder radius must be ≥ 0 m and height > 0 m, got {radius_m}, {height_m}")
    return float(1.0 - radius_m**2 / (radius_m**2 + height_m**2))


#: fibre ferrule above the spectrometer tile (paper Sec. III-B: "ferrules offset 4 cm above") [m]
FERRULE_HEIGHT_M = 0.04
#: radius of what hides the sky above the tile: an SMA905 connector nut and its holder, ≈ 10 mm across [m]
FERRULE_OCCLUDER_RADIUS_M = 0.005
#: sky view of the spectrometer tile under its ferrule [0–1] (0.9846)
TILE_SKY_VIEW = round(occluder_sky_view(FERRULE_OCCLUDER_RADIUS_M, FERRULE_HEIGHT_M), 4)


def tilted_plane(
    tilt_deg: float, azimuth_deg: float, heading_deg: float, pitch_deg: float, roll_deg: float
) -> tuple[float, float]:
    """Tilt and facing azimuth [deg] of a plane mounted on a robot heading ``heading_deg``, pitched and rolled.

    The plane's normal (tilt β towards ``azimuth_deg`` in the robot frame, 0 = forward) is turned by roll
    (right side down positive) about the forward axis and pitch (nose up positive) about the right axis,
    then by the heading (clockwise from north).
    """
    b, g = np.radians(tilt_deg), np.radians(azimuth_deg)
    n = np.array([np.sin(b) * np.cos(g), np.sin(b) * np.sin(g), np.cos(b)])  # forward, right, up
    p, r = np.radians(pitch_deg), np.radians(roll_deg)
    roll = np.array([[1, 0, 0], [0, np.cos(r), np.sin(r)], [0, -np.sin(r), np.cos(r)]])
    pitch = np.array([[np.cos(p), 0, -np.sin(p)], [0, 1, 0], [np.sin(p), 0, np.cos(p)]])
    f, rt, up = pitch @ roll @ n
    tilt = float(np.degrees(np.arccos(np.clip(up, -1.0, 1.0))))
    facing = float(np.mod(np.degrees(np.arctan2(rt, f)) + heading_deg, 360.0)) if tilt > 1e-9 else 0.0
    return tilt, facing


def incidence_cosine(
    zenith_deg: ArrayLike, azimuth_deg: ArrayLike, tilt_deg: ArrayLike, facing_deg: ArrayLike
) -> NDArray[np.float64]:
    """Cosine of the sun's angle of incidence on a plane tilted ``tilt_deg`` facing ``facing_deg`` [unitless].

    ``cos θᵢ = cos z cos β + sin z sin β cos(a − γ)`` with the sun at zenith ``z`` and azimuth ``a``; not
    clipped (negative: the sun is behind the plane).
    """
    z, a = np.radians(np.asarray(zenith_deg, np.float64)), np.radians(np.asarray(azimuth_deg, np.float64))
    b, g = np.radians(np.asarray(tilt_deg, np.float64)), np.radians(np.asarray(facing_deg, np.float64))
    return np.asarray(np.cos(z) * np.cos(b) + np.sin(z) * np.sin(b) * np.cos(a - g))


def sun_position(
    time_ns: ArrayLike, latitude_deg: float, longitude_deg: float, altitude_m: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Apparent solar zenith and azimuth [deg] at ``time_ns`` [ns since epoch, UTC] (NREL SPA, pvlib).

    Returns arrays of the shape of ``time_ns`` (0-d for a scalar).
    """
    import pandas as pd
    from pvlib.solarposition import get_solarposition

    t = np.asarray(time_ns)
    if not np.issubdtype(t.dtype, np.integer):
        raise ConfigurationError(f"time_ns must be integer nanoseconds since the epoch (UTC), got dtype {t.dtype}")
    if not (abs(latitude_deg) <= 90 and abs(longitude_deg) <= 180 and np.isfinite(altitude_m)):
        raise ConfigurationError(
            f"site must have |latitude| ≤ 90°, |longitude| ≤ 180° and a finite altitude, got "
            f"{latitude_deg}, {longitude_deg}, {altitude_m}"
        )
    index = pd.DatetimeIndex(np.atleast_1d(t).astype(np.int64).astype("datetime64[ns]"), tz="UTC")
    pos = get_solarposition(index, latitude_deg, longitude_deg, altitude=altitude_m, method="nrel_numpy")
    zenith = np.asarray(pos["apparent_zenith"], dtype=np.float64).reshape(t.shape)
    azimuth = np.asarray(pos["azimuth"], dtype=np.float64).reshape(t.shape)
    return zenith, azimuth


def attitude_from_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """Pitch, roll and heading [deg] of an orientation quaternion in ROS's conventions (REP 103).

    The quaternion turns the body frame (x forward, y left, z up) into an east-north-up world frame, as
    ``sensor_msgs/Imu.orientation`` from an INS or a fused estimator with absolute yaw. Returned in
    hyperdrive's conventions: pitch nose up positive, roll right side down positive, heading clockwise
    from north. A quaternion that is not finite or has no length raises ``ValueError``.
    """
    q = np.array([x, y, z, w], dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not (np.isfinite(q).all() and norm > 1e-9):
        raise ValueError(f"orientation quaternion must be finite and non-zero, got {q.tolist()}")
    x, y, z, w = q / norm
    roll = np.degrees(np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)))
    pitch_ros = np.degrees(np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0)))  # nose down positive
    yaw_enu = np.degrees(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))  # from east, CCW
    heading = float(np.mod(90.0 - yaw_enu, 360.0))
    return float(-pitch_ros), float(roll), 0.0 if heading > 360.0 - 1e-9 else heading


def quaternion_from_attitude(
    pitch_deg: float, roll_deg: float, heading_deg: float
) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of the REP 103 orientation of a robot at this attitude [deg]; inverse of
    :func:`attitude_from_quaternion`."""
    r = np.radians(roll_deg) / 2.0
    p = np.radians(-pitch_deg) / 2.0  # ROS pitch is nose down positive
    y = np.radians(90.0 - heading_deg) / 2.0  # ROS yaw is counter-clockwise from east
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return (
        float(sr * cp * cy - cr * sp * sy),
        float(cr * sp * cy + sr * cp * sy),
        float(cr * cp * sy - sr * sp * cy),
        float(cr * cp * cy + sr * sp * sy),
    )
