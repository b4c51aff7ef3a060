"""Tests of hyperdrive.io.rosbag / messages: ROS 1 and ROS 2 (sqlite3, MCAP) round trips."""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive.errors import ConfigurationError
from hyperdrive.io.errors import BagError
from hyperdrive.io.messages import MULTIPLE_DATACUBES, cube_message, spectrum_message, typestore
from hyperdrive.io.rosbag import BAG_FORMATS, BagReader, BagWriter, write_cube_bag
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.spectrometer import load_spectrometer

T0 = 1_675_897_710_763_760_123


def _bag_path(tmp_path, fmt):
    return tmp_path / ("drive.bag" if fmt == "ros1" else "drive")


def _write_drive(path, fmt, rng, *, n=3):
    flavour = BAG_FORMATS[fmt][0]
    vnir, swir = load_camera("vnir"), load_camera("swir")
    visnir, nir = load_spectrometer("vis-nir"), load_spectrometer("nir")
    cubes, spectra = [], []
    with BagWriter(path, format=fmt) as w:
        for i in range(n):
            t = T0 + i * 100_000_000
            cv = rng.uniform(0, 1023, (5, 7, 24)).astype(np.float32)
            cs = rng.uniform(0, 8191, (4, 3, 9)).astype(np.float32)
            w.write(
                "/ximea/cube_data",
                cube_message(cv, timestamp_ns=t, wavelength_nm=vnir.wavelength_nm, flavour=flavour),
                t,
            )
            w.write(
                "/imec/cube_data",
                cube_message(cs, timestamp_ns=t + 7, wavelength_nm=swir.wavelength_nm, flavour=flavour),
                t + 7,
            )
            s = rng.uniform(0, 60000, 256).astype(np.float32)
            w.write(
                "/ibsen_vnir/spectral_data",
                spectrum_message(
                    s, timestamp_ns=t + 3, wavelength_nm=visnir.wavelength_nm, integration_time_ms=0.5, flavour=flavour
                ),
                t + 3,
            )
            s2 = rng.uniform(0, 60000, 128).astype(np.float32)
            w.write(
                "/ibsen_nir/spectral_data",
                spectrum_message(
                    s2, timestamp_ns=t + 4, wavelength_nm=nir.wavelength_nm, integration_time_ms=50.0, flavour=flavour
                ),
                t + 4,
            )
            cubes += [(t, "vnir", cv), (t + 7, "swir", cs)]
            spectra += [(t + 3, "vis-nir", s, 0.5), (t + 4, "nir", s2, 50.0)]
    return cubes, spectra


@pytest.mark.parametrize("fmt", sorted(BAG_FORMATS))
def test_round_trip_identical(tmp_path, rng, fmt):
    path = _bag_path(tmp_path, fmt)
    cubes, spectra = _write_drive(path, fmt, rng)
    with BagReader(path) as bag:
        got_spectra = bag.spectra()
        got_cubes = list(bag.cubes())
        assert bag.count_cubes() == len(cubes)
    assert [(s.timestamp_ns, s.kind) for s in got_spectra] == [(t, k) for t, k, _, _ in spectra]
    for got, (_, _, counts, t_ms) in zip(got_spectra, spectra, strict=True):
        np.testing.assert_array_equal(got.counts, counts)
        assert got.integration_time_ms == t_ms
    assert [(c.timestamp_ns, c.camera) for c in got_cubes] == [(t, k) for t, k, _ in cubes]
    for got, (_, _, cube) in zip(got_cubes, cubes, strict=True):
        assert got.cube.dtype == np.float32
        np.testing.assert_array_equal(got.cube, cube)  # width holds rows
    assert [c.index for c in got_cubes] == list(range(len(cubes)))


def test_multiple_datacubes_and_write_back(tmp_path, rng):
    store = typestore("ros2")
    vnir = load_camera("vnir")
    cv = rng.uniform(0, 1, (3, 4, 24)).astype(np.float32)
    cs = rng.uniform(0, 1, (2, 2, 9)).astype(np.float32)
    image = store.types["sensor_msgs/msg/Image"](
        header=cube_message(cv, timestamp_ns=T0, wavelength_nm=vnir.wavelength_nm).header,
        height=1,
        width=1,
        encoding="mono8",
        is_bigendian=0,
        step=1,
        data=np.zeros(1, np.uint8),
    )
    multi = store.types[MULTIPLE_DATACUBES](
        cubes=[
            cube_message(cv, timestamp_ns=T0, wavelength_nm=[]),
            cube_message(cs, timestamp_ns=T0 + 1, wavelength_nm=[]),
        ],
        im=image,
    )
    path = tmp_path / "multi"
    with BagWriter(path, format="ros2-mcap") as w:
        w.write("/hyper_drive/cubes", multi, T0)
    with BagReader(path) as bag:
        got = list(bag.cubes())
        assert bag.count_cubes() == 2
    assert [g.camera for g in got] == ["vnir", "swir"]  # by band count, no wavelengths in the message
    np.testing.assert_array_equal(got[1].cube, cs)
    out = write_cube_bag(tmp_path / "refl.bag", [("/ximea/reflectance", T0, cv, vnir.wavelength_nm, vnir.fwhm_nm)])
    with BagReader(out) as bag:
        (back,) = list(bag.cubes())
    np.testing.assert_array_equal(back.cube, cv)
    assert back.timestamp_ns == T0
    np.testing.assert_allclose(back.wavelength_nm, vnir.wavelength_nm.astype(np.float32))


def test_unknown_message_type_on_device_topic(tmp_path):
    store = typestore("ros1")
    path = tmp_path / "bad.bag"
    with BagWriter(path, format="ros1") as w:
        w.write("/ximea/cube_data", store.types["std_msgs/msg/String"](data="hello"), T0)
    with pytest.raises(
        BagError, match=r"bad\.bag: topic /ximea/cube_data carries unknown message type std_msgs/msg/String"
    ):
        BagReader(path).open()


def test_bag_without_device_messages(tmp_path):
    store = typestore("ros2")
    path = tmp_path / "other"
    with BagWriter(path, format="ros2-sqlite3") as w:
        w.write("/chatter", store.types["std_msgs/msg/String"](data="x"), T0)
    with pytest.raises(BagError, match=r"other: bag holds no .*types found: \['std_msgs/msg/String'\]"):
        BagReader(path).open()


def test_reader_errors(tmp_path):
    with pytest.raises(BagError, match=r"missing\.bag: no such bag"):
        BagReader(tmp_path / "missing.bag").open()
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(BagError, match=r"junk\.bag: cannot open bag"):
        BagReader(junk).open()
    with pytest.raises(ConfigurationError, match="unknown bag format"):
        BagWriter(tmp_path / "x", format="ros3")
    (tmp_path / "exists.bag").write_bytes(b"")
    with pytest.raises(BagError, match="already exists"):
        BagWriter(tmp_path / "exists.bag")


def _combined_bag(tmp_path, integration_time_ms):
    path = tmp_path / f"combined_{integration_time_ms:g}.bag"
    with BagWriter(path, format="ros1") as w:
        for cam, topic in (("vnir", "/ximea/cube_data"), ("swir", "/imec/cube_data")):
            shape = load_camera(cam).cube_shape()
            cube = np.ones((4, 5, shape[2]), np.float32)
            w.write(topic, cube_message(cube, timestamp_ns=T0, wavelength_nm=[], flavour="ros1"), T0)
        counts = np.r_[np.full(256, 2.0e4), np.full(128, 3.0e4)]
        msg = spectrum_message(
            counts, timestamp_ns=T0 + 5, wavelength_nm=[], integration_time_ms=integration_time_ms, flavour="ros1"
        )
        w.write("/combined_spectra", msg, T0 + 5)
    return path


def test_combined_spectra_times(tmp_path):
    """A combined message feeds both spectrometers; its one integrationTime is read only when it is 0."""
    from hyperdrive.io.rosbag import bag_camera_items

    with BagReader(_combined_bag(tmp_path, 0.0)) as bag:
        items = {item.camera: item for item in bag_camera_items(bag)}
    assert set(items) == {"vnir", "swir"}
    assert items["vnir"].load_spectrum().tolist() == [2.0e4] * 256
    assert items["swir"].load_spectrum().tolist() == [3.0e4] * 128
    # not recorded: calibration falls back on each white model's base time (and says so in the manifest)
    assert items["vnir"].spectrometer_integration_time_ms is None
    assert items["swir"].spectrometer_integration_time_ms is None
    with BagReader(_combined_bag(tmp_path, 50.0)) as bag, pytest.raises(BagError, match=r"one integrationTime \(50"):
        list(bag_camera_items(bag))


@pytest.mark.parametrize("fmt", ["ros1", "ros2-sqlite3"])
def test_imu_attitude_paired_with_each_spectrum(tmp_path, fmt, rng):
    """``sensor_msgs/Imu`` orientations (REP 103) reach each camera item as (pitch, roll, heading) [deg]."""
    from hyperdrive.io.messages import imu_message
    from hyperdrive.io.rosbag import bag_camera_items

    path = _bag_path(tmp_path, fmt)
    _write_drive(path, fmt, rng)
    flavour = BAG_FORMATS[fmt][0]
    extra = tmp_path / ("with_imu.bag" if fmt == "ros1" else "with_imu")
    with BagReader(path) as src, BagWriter(extra, format=fmt) as w:
        for conn, t, raw in src.reader.messages():
            w.write_serialized(conn.topic, conn.msgtype, raw, t)
        for i in range(30):  # 100 Hz IMU around the 3 captures, pitching 0.1° per sample
            t = T0 - 20_000_000 + i * 10_000_000
            w.write("/imu/data", imu_message(0.1 * i, -1.0, 250.0, timestamp_ns=t, flavour=flavour), t)
        w.write("/imu/data", _zero_orientation(flavour, T0 + 3), T0 + 3)  # "no orientation": skipped
    with BagReader(extra) as bag:
        times, _rows = bag.attitudes()
        assert times.size == 30
        assert np.all(np.diff(times) > 0)
        items = [i for i in bag_camera_items(bag) if i.camera == "vnir"]
    assert len(items) == 3
    for n, item in enumerate(items):
        # the VIS-NIR reading of capture n is at T0 + n·100 ms + 3 ns: the IMU sample 2 + 10 n
        assert item.attitude_deg == pytest.approx((0.1 * (2 + 10 * n), -1.0, 250.0), abs=1e-6)
    with BagReader(path) as bag:  # no IMU: no attitude
        assert all(i.attitude_deg is None for i in bag_camera_items(bag))


def _zero_orientation(flavour, t):
    from hyperdrive.io.messages import imu_message

    msg = imu_message(0.0, 0.0, 0.0, timestamp_ns=t, flavour=flavour)
    store = typestore(flavour)
    msg.orientation = store.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=0.0)
    return msg


def test_several_imu_topics_need_a_choice(tmp_path, rng):
    from hyperdrive.io.messages import imu_message

    path = tmp_path / "two.bag"
    _write_drive(path, "ros1", rng, n=1)
    out = tmp_path / "two_imu.bag"
    with BagReader(path) as src, BagWriter(out, format="ros1") as w:
        for conn, t, raw in src.reader.messages():
            w.write_serialized(conn.topic, conn.msgtype, raw, t)
        w.write("/imu/a", imu_message(1.0, 0.0, 0.0, timestamp_ns=T0, flavour="ros1"), T0)
        w.write("/imu/b", imu_message(2.0, 0.0, 0.0, timestamp_ns=T0, flavour="ros1"), T0)
    with BagReader(out) as bag:
        with pytest.raises(BagError, match="several IMU topics"):
            bag.attitudes()
        assert bag.attitudes("/imu/b")[1][0, 0] == pytest.approx(2.0)
        with pytest.raises(BagError, match="no sensor_msgs/msg/Imu"):
            bag.attitudes("/imu/c")
