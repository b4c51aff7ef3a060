"""ROS message definitions of the HYPER DRIVE robot, registered into a :mod:`rosbags` typestore.

No ROS install is needed: the ``.msg`` texts below (from the robot's driver packages) are parsed
with :func:`rosbags.typesys.get_types_from_msg`. ``sensor_msgs/Image`` and ``std_msgs/Header``
come with the rosbags stores.

``hyper_drive/DataCube`` layout: the driver fills ``width, height, lam = cube.shape`` and
``data = cube.ravel()`` (C order), so ``width`` holds the cube's **rows**, ``height`` its columns
and ``lam`` its bands. Two driver versions exist: ``float32[] data`` (default) and ``int16[] data``
(raw counts); readers decode with the definition stored in the bag, so both read alike, and
``typestore(flavour, cube_dtype="int16")`` writes the second.

``spectrometer_drivers/Spectra``: ``integrationTime`` is the exposure [ms] of the one
spectrometer that recorded ``data``; 0 means not recorded. On ``/combined_spectra`` (VIS-NIR and
NIR counts concatenated) the single field cannot hold both exposures: it must be 0, see
:mod:`hyperdrive.io.rosbag`.
"""

from __future__ import annotations

from functools import cache
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.io.errors import BagError

__all__ = [
    "DATACUBE",
    "MESSAGE_DEFINITIONS",
    "MULTIPLE_DATACUBES",
    "SPECTRA",
    "cube_from_message",
    "cube_message",
    "imu_message",
    "spectrum_from_message",
    "spectrum_message",
    "stamp_ns",
    "typestore",
]

DATACUBE = "hyper_drive/msg/DataCube"
MULTIPLE_DATACUBES = "hyper_drive/msg/MultipleDataCubes"
SPECTRA = "spectrometer_drivers/msg/Spectra"
IMAGE = "sensor_msgs/msg/Image"
#: the robot's attitude (``orientation`` in an east-north-up frame, REP 103)
IMU = "sensor_msgs/msg/Imu"

#: message type → ``.msg`` text (robot driver packages)
MESSAGE_DEFINITIONS: dict[str, str] = {
    DATACUBE: """\
std_msgs/Header header
float32[] data
int16 width
int16 height
int16 lam
float32[] central_wavelengths
float32[] qe
float32[] fwhm_nm
""",
    MULTIPLE_DATACUBES: """\
hyper_drive/DataCube[] cubes
sensor_msgs/Image im
""",
    SPECTRA: """\
std_msgs/Header header
float32[] data
float32[] wavelengths
float32 integrationTime
int32 lampPower
int32 humidity
int32 temp
int32 fiber
""",
}

#: ``data`` element type of the DataCube definition → its ``.msg`` text
CUBE_DTYPES: dict[str, str] = {
    "float32": MESSAGE_DEFINITIONS[DATACUBE],
    "int16": MESSAGE_DEFINITIONS[DATACUBE].replace("float32[] data", "int16[] data"),
}

#: bag flavour → rosbags store whose standard messages it uses
STORES: dict[str, Stores] = {"ros1": Stores.ROS1_NOETIC, "ros2": Stores.ROS2_HUMBLE}


@cache
def typestore(flavour: Literal["ros1", "ros2"] = "ros2", cube_dtype: str = "float32") -> Typestore:
    """A rosbags typestore with the standard messages and the HYPER DRIVE definitions registered.

    Parameters
    ----------
    flavour : {"ros1", "ros2"}
        Which standard message set (ROS 1 Noetic or ROS 2 Humble).
    cube_dtype : {"float32", "int16"}
        Element type of ``DataCube.data`` (the two driver versions).
    """
    if flavour not in STORES:
        raise ConfigurationError(f"unknown ROS flavour {flavour!r}; choose one of {sorted(STORES)}")
    if cube_dtype not in CUBE_DTYPES:
        raise ConfigurationError(f"unknown DataCube data type {cube_dtype!r}; choose one of {sorted(CUBE_DTYPES)}")
    store = get_typestore(STORES[flavour])
    types: dict[str, Any] = {}
    for name, text in {**MESSAGE_DEFINITIONS, DATACUBE: CUBE_DTYPES[cube_dtype]}.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def stamp_ns(header: Any) -> int:
    """Header stamp → integer nanoseconds since epoch [ns]."""
    stamp = header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def cube_from_message(msg: Any, *, where: str = "") -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """Decode a ``DataCube`` message.

    Returns
    -------
    cube : (rows, cols, bands) float32 ndarray
        ``data`` reshaped to ``(width, height, lam)`` [counts or reflectance].
    wavelength_nm : (bands,) float64 ndarray
        ``central_wavelengths`` [nm] (empty when the driver left it empty).

    Raises
    ------
    BagError
        ``data`` has not ``width·height·lam`` values; ``where`` (file, topic, time) leads the message.
    """
    shape = (int(msg.width), int(msg.height), int(msg.lam))
    data = np.asarray(msg.data, dtype=np.float32)
    if min(shape) <= 0 or data.size != shape[0] * shape[1] * shape[2]:
        raise BagError(
            f"{where}: DataCube holds {data.size} values but width×height×lam = {shape}; the message is corrupt"
        )
    return data.reshape(shape), np.asarray(msg.central_wavelengths, dtype=np.float64)


def spectrum_from_message(msg: Any) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Decode a ``Spectra`` message → (counts [counts], wavelengths [nm], integration time [ms])."""
    return (
        np.asarray(msg.data, dtype=np.float64),
        np.asarray(msg.wavelengths, dtype=np.float64),
        float(msg.integrationTime),
    )


def _header(store: Typestore, timestamp_ns: int, frame_id: str, flavour: str) -> Any:
    sec, nsec = divmod(int(timestamp_ns), 1_000_000_000)
    stamp = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    extra = {"seq": 0} if flavour == "ros1" else {}
    return store.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id, **extra)


def spectrum_message(
    counts: NDArray[np.floating],
    *,
    timestamp_ns: int,
    wavelength_nm: NDArray[np.floating],
    integration_time_ms: float,
    frame_id: str = "",
    flavour: Literal["ros1", "ros2"] = "ros2",
    temperature_c: float = 0.0,
) -> Any:
    """Build a ``Spectra`` message (counts [counts], wavelengths [nm], integration time [ms]).

    ``temperature_c`` goes to the integer ``temp`` field [°C, rounded].
    """
    store = typestore(flavour)
    return store.types[SPECTRA](
        header=_header(store, timestamp_ns, frame_id, flavour),
        data=np.asarray(counts, np.float32).reshape(-1),
        wavelengths=np.asarray(wavelength_nm, np.float32).reshape(-1),
        integrationTime=float(integration_time_ms),
        lampPower=0,
        humidity=0,
        temp=round(float(temperature_c)),
        fiber=0,
    )


def imu_message(
    pitch_deg: float,
    roll_deg: float,
    heading_deg: float,
    *,
    timestamp_ns: int,
    frame_id: str = "base_link",
    flavour: Literal["ros1", "ros2"] = "ros2",
) -> Any:
    """Build a ``sensor_msgs/Imu`` message carrying an attitude [deg] as its REP 103 orientation.

    Pitch nose up, roll right side down, heading clockwise from north (all positive); the angular
    velocity and acceleration are left zero with covariance ``-1`` (not provided).
    """
    from hyperdrive.sensors.geometry import quaternion_from_attitude

    store = typestore(flavour)
    x, y, z, w = quaternion_from_attitude(pitch_deg, roll_deg, heading_deg)
    vec = store.types["geometry_msgs/msg/Vector3"]
    unknown = np.full(9, -1.0, dtype=np.float64)
    return store.types[IMU](
        header=_header(store, timestamp_ns, frame_id, flavour),
        orientation=store.types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
        orientation_covariance=np.zeros(9, dtype=np.float64),
        angular_velocity=vec(x=0.0, y=0.0, z=0.0),
        angular_velocity_covariance=unknown,
        linear_acceleration=vec(x=0.0, y=0.0, z=0.0),
        linear_acceleration_covariance=unknown.copy(),
    )


def cube_message(
    cube: NDArray[np.floating],
    *,
    timestamp_ns: int,
    wavelength_nm: NDArray[np.floating],
    fwhm_nm: NDArray[np.floating] | None = None,
    qe: NDArray[np.floating] | None = None,
    frame_id: str = "",
    flavour: Literal["ros1", "ros2"] = "ros2",
    cube_dtype: str = "float32",
) -> Any:
    """Build a ``DataCube`` message for ``cube`` (rows, cols, bands) stamped ``timestamp_ns`` [ns].

    ``cube_dtype="int16"`` uses the raw-count driver definition (values rounded and clipped).
    """
    arr = np.asarray(cube, dtype=np.float32)
    if arr.ndim != 3:
        raise InputError(f"a DataCube holds a (rows, cols, bands) cube; got shape {arr.shape}")
    if max(arr.shape) > np.iinfo(np.int16).max:
        raise InputError(f"cube shape {arr.shape} does not fit the int16 width/height/lam fields")
    store = typestore(flavour, cube_dtype)
    header = _header(store, timestamp_ns, frame_id, flavour)
    n = arr.shape[2]
    data = np.ascontiguousarray(arr).reshape(-1)
    if cube_dtype == "int16":
        data = np.clip(np.rint(data), -32768, 32767).astype(np.int16)

    def vec(values: NDArray[np.floating] | None) -> NDArray[np.float32]:
        return np.zeros(0, np.float32) if values is None else np.asarray(values, np.float32).reshape(-1)

    return store.types[DATACUBE](
        header=header,
        data=data,
        width=arr.shape[0],
        height=arr.shape[1],
        lam=n,
        central_wavelengths=vec(wavelength_nm),
        qe=vec(qe),
        fwhm_nm=vec(fwhm_nm),
    )
