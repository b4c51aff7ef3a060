"""The spectrometer tile's attitude correction (calibration/attitude.py) against the simulator's light."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from hyperdrive.calibration.attitude import Attitude, TileCorrection, fit_tile_correction, level_spectrum
from hyperdrive.errors import ConfigurationError, HyperdriveError, InputError
from hyperdrive.sensors.geometry import TILE_SKY_VIEW, tilted_plane
from hyperdrive.simulation import sun
from hyperdrive.simulation.campaign import SPECTROMETER_TILE, simulate_campaign

pytest.importorskip("pvlib")

SITE = sun.BOSTON
CLEAR = sun.DAYS["clear"]


def _correction(scale: float) -> TileCorrection:
    return TileCorrection(SITE.latitude_deg, SITE.longitude_deg, SITE.altitude_m, scale)


def test_tile_sky_view_is_the_simulators() -> None:
    assert SPECTROMETER_TILE.sky_view == TILE_SKY_VIEW
    assert 0.98 < TILE_SKY_VIEW < 0.99


@pytest.mark.parametrize(("hour", "pitch", "roll", "heading"), [(9.0, 3.0, -2.0, 40.0), (15.5, -2.5, 3.5, 200.0)])
def test_factor_brings_a_tilted_clear_sky_reading_to_the_level_one(hour, pitch, roll, heading) -> None:
    """On a clear sky, the broadband factor recovers the level tile's irradiance from the tilted one."""
    t = int(CLEAR.time_ns(hour, site=SITE))
    spec = sun.solar_spectrum(np.int64(t), site=SITE, weather=CLEAR.weather)
    tilt, facing = tilted_plane(0.0, 0.0, heading, pitch, roll)
    tilted = sun.irradiance_on_plane(spec, tilt_deg=tilt, azimuth_deg=facing, sky_view=TILE_SKY_VIEW)
    level = sun.irradiance_on_plane(spec, tilt_deg=0.0, azimuth_deg=0.0, sky_view=TILE_SKY_VIEW)
    ghi = float(np.trapezoid(spec.global_horizontal, sun.WAVELENGTH_NM))
    measured = float(np.trapezoid(tilted, sun.WAVELENGTH_NM))
    # a scale that maps this clear reading to the Haurwitz clear-sky irradiance: a sun-lit reading
    corr = _correction(measured / ghi)
    k = corr.factor(measured, Attitude(t, pitch, roll, heading))
    before = abs(measured / float(np.trapezoid(level, sun.WAVELENGTH_NM)) - 1)
    after = abs(k * measured / float(np.trapezoid(level, sun.WAVELENGTH_NM)) - 1)
    assert before > 0.01  # the tilt matters ...
    assert after < 0.3 * before  # ... and the correction removes most of it


def test_no_correction_level_or_sun_hidden() -> None:
    t = int(CLEAR.time_ns(11.0, site=SITE))
    corr = _correction(10.0)
    assert corr.factor(5000.0, Attitude(t, 0.0, 0.0, 123.0)) == pytest.approx(1.0, abs=1e-12)
    # a reading far below the clear sky (thick cloud): direct share ~ 0, factor ~ 1
    f_dim, _, _ = corr.direct_share(10.0 * 80.0, t)
    f_bright, _, _ = corr.direct_share(10.0 * 850.0, t)
    assert f_dim < 0.1 < 0.6 < f_bright
    assert abs(corr.factor(10.0 * 80.0, Attitude(t, 4.0, 0.0, 0.0)) - 1.0) < 0.005
    night = int(CLEAR.time_ns(23.0, site=SITE))
    assert corr.factor(5000.0, Attitude(night, 4.0, 4.0, 0.0)) == 1.0


def test_attitude_and_correction_validate() -> None:
    with pytest.raises(InputError, match="degrees"):
        Attitude(0, 90.0, 0.0, 0.0)
    with pytest.raises(InputError):
        Attitude(0, float("nan"), 0.0, 0.0)
    with pytest.raises(ConfigurationError):
        _correction(0.0)
    with pytest.raises(ConfigurationError, match="malformed"):
        TileCorrection.from_metadata({"latitude_deg": "x"})
    assert Attitude.from_metadata({"pitch_deg": 1.0}, 0) is None
    a = Attitude.from_metadata({"pitch_deg": 1, "roll_deg": -2, "heading_deg": 30}, 7)
    assert a == Attitude(7, 1.0, -2.0, 30.0)
    with pytest.raises(HyperdriveError):
        Attitude.from_metadata({"pitch_deg": "up", "roll_deg": -2, "heading_deg": 30}, 7)


def test_fit_on_a_campaign_stored_in_the_model_and_applied(tmp_path) -> None:
    from hyperdrive.calibration.models import load_white_model, train_white_model
    from hyperdrive.io.campaign import open_campaign

    store = open_campaign(simulate_campaign(tmp_path / "c.zarr", camera="vnir", preset="tiny", show_progress=False))
    model = train_white_model(store, "physical", seed=0, show_progress=False)
    tile = model.preprocessing.tile_correction
    assert tile is not None
    assert tile.clear_sky_scale > 0
    assert (tile.latitude_deg, tile.longitude_deg) == (SITE.latitude_deg, SITE.longitude_deg)
    assert fit_tile_correction(store, model.preprocessing).clear_sky_scale == pytest.approx(tile.clear_sky_scale, 0.2)
    path = model.save(tmp_path / "m")
    again = load_white_model(path)
    assert again.preprocessing.tile_correction == tile
    off = train_white_model(store, "physical", seed=0, show_progress=False, tilt_correction="off")
    assert off.preprocessing.tile_correction is None
    # the brightest reading of the campaign: level → brought to the whole sky only (the ferrule's hidden
    # diffuse share, a fraction of a percent in sun); tilted towards the sun (south) → lowered
    assert tile.whole_sky
    k = int(np.argmax(np.asarray(store.load_small("spectrometer_counts"), np.float64).sum(axis=1)))
    spectrum = np.asarray(store.load_small("spectrometer_counts")[k], np.float64)
    t_ms = float(store.load_small("spectrometer_integration_time_ms")[k])
    t_ns = int(store.time_ns[k])
    dark = np.asarray(model.preprocessing.spectrometer_dark_counts(t_ms), np.float64)
    same = level_spectrum(tile, model.preprocessing, spectrum, t_ms, Attitude(t_ns, 0.0, 0.0, 0.0))
    sky = (same - dark).sum() / (spectrum - dark).sum()
    assert 1.0 < sky < 1.0 + (1.0 - tile.sky_view)
    signal = (spectrum - dark).clip(0).sum() / t_ms
    assert sky == pytest.approx(float(tile.whole_sky_factors([signal], [t_ns])[0]), rel=1e-9)
    ferrule = dataclasses.replace(tile, whole_sky=False)  # earlier model files: a level tile stays as it is
    np.testing.assert_allclose(
        level_spectrum(ferrule, model.preprocessing, spectrum, t_ms, Attitude(t_ns, 0.0, 0.0, 0.0)),
        spectrum,
        rtol=1e-12,
    )
    toward = level_spectrum(tile, model.preprocessing, spectrum, t_ms, Attitude(t_ns, 4.0, 0.0, 0.0))
    ratio = (toward - dark).sum() / (spectrum - dark).sum()
    assert 0.9 < ratio < 0.995 * sky
    meta = json.loads(json.dumps(tile.to_metadata()))
    assert TileCorrection.from_metadata(meta) == tile
    old = {k: v for k, v in meta.items() if k != "whole_sky"}
    assert TileCorrection.from_metadata(old) == ferrule
    with pytest.raises(ConfigurationError, match="whole_sky"):
        TileCorrection.from_metadata({**meta, "whole_sky": "yes"})


def test_calibrate_corrects_frames_that_record_their_attitude(tmp_path) -> None:
    """Batch ``calibrate``: a model with a tile correction changes the reflectance of tilted frames only."""
    from hyperdrive.calibration.models import train_white_model
    from hyperdrive.io.npzio import load_cube_npz
    from hyperdrive.pipeline.batch import calibrate_run
    from hyperdrive.simulation.drive import simulate_drive

    simulate_campaign(tmp_path / "c.zarr", camera="vnir", preset="tiny", seed=1, show_progress=False)
    paths = {}
    for mode in ("auto", "off"):
        m = train_white_model(tmp_path / "c.zarr", "physical", seed=0, show_progress=False, tilt_correction=mode)
        paths[mode] = m.save(tmp_path / f"m_{mode}.npz")
    drives = {
        a: simulate_drive(
            tmp_path / f"d{a}", frames=1, preset="tiny", seed=3, day="clear", attitude_std_deg=a, show_progress=False
        )
        for a in (0.0, 8.0)
    }
    refl = {}
    for a, drive in drives.items():
        for mode, p in paths.items():
            out = tmp_path / f"out_{a}_{mode}"
            calibrate_run(drive, out_dir=out, vnir_model=p, show_progress=False)
            refl[a, mode] = load_cube_npz(out / "VNIR_REFLECTANCE" / "sim_drive_0000.npz").cube
    # level: only the whole-sky normalisation of the tile's reading (≤ the ferrule's 1.5 % of the sky)
    level = np.nanmedian(np.abs(refl[0.0, "auto"] / refl[0.0, "off"] - 1.0))
    assert level < 1.0 - TILE_SKY_VIEW
    # the same scene and light with the robot tilted: the correction brings the result back to the level one
    uncorrected = np.nanmedian(np.abs(refl[8.0, "off"] / refl[0.0, "off"] - 1.0))
    corrected = np.nanmedian(np.abs(refl[8.0, "auto"] / refl[0.0, "auto"] - 1.0))
    assert uncorrected > 0.002
    assert corrected < 0.3 * uncorrected


@pytest.mark.parametrize(("pitch", "roll", "heading"), [(0.0, 0.0, 0.0), (3.0, -2.0, 40.0), (-12.0, 7.5, 271.0)])
def test_quaternion_round_trip_and_ros_conventions(pitch, roll, heading) -> None:
    from hyperdrive.sensors.geometry import attitude_from_quaternion, quaternion_from_attitude

    q = quaternion_from_attitude(pitch, roll, heading)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    p, r, h = attitude_from_quaternion(*q)
    assert (p, r) == (pytest.approx(pitch, abs=1e-9), pytest.approx(roll, abs=1e-9))
    assert (h - heading + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)


def test_quaternion_axes_follow_rep_103() -> None:
    """ROS: identity faces east; +yaw turns left (north); +pitch about y (left) puts the nose down."""
    from hyperdrive.sensors.geometry import attitude_from_quaternion

    s = float(np.sqrt(0.5))
    assert attitude_from_quaternion(0, 0, 0, 1) == pytest.approx((0.0, 0.0, 90.0))  # facing east
    assert attitude_from_quaternion(0, 0, s, s) == pytest.approx((0.0, 0.0, 0.0))  # yaw +90°: north
    nose_down = attitude_from_quaternion(0, np.sin(np.radians(5)), 0, np.cos(np.radians(5)))  # pitch_ros +10°
    assert nose_down == pytest.approx((-10.0, 0.0, 90.0))
    right_down = attitude_from_quaternion(np.sin(np.radians(3)), 0, 0, np.cos(np.radians(3)))  # roll +6°
    assert right_down == pytest.approx((0.0, 6.0, 90.0))
    with pytest.raises(ValueError, match="quaternion"):
        attitude_from_quaternion(0, 0, 0, float("nan"))


def test_streaming_calibrator_levels_spectra_pushed_with_their_attitude(tmp_path) -> None:
    """``push_spectrum(attitude_deg=)`` gives what pushing the levelled spectrum would."""
    from hyperdrive.calibration.attitude import level_for_model
    from hyperdrive.calibration.models import train_white_model
    from hyperdrive.io.campaign import open_campaign
    from hyperdrive.pipeline.streaming import Calibrator

    store = open_campaign(simulate_campaign(tmp_path / "c.zarr", camera="vnir", preset="tiny", show_progress=False))
    model = train_white_model(store, "mlr", seed=0, show_progress=False)
    assert model.preprocessing.tile_correction is not None
    k = int(np.argmax(np.asarray(store.load_small("spectrometer_counts"), np.float64).sum(axis=1)))
    spectrum = np.asarray(store.load_small("spectrometer_counts")[k], np.float64)
    t_ms = float(store.load_small("spectrometer_integration_time_ms")[k])
    t_ns = int(store.time_ns[k])
    frame = np.full(model.predict(spectrum, t_ms).shape, 300.0, np.float32)
    levelled = level_for_model(model, spectrum, t_ms, Attitude(t_ns, 4.0, -1.0, 10.0))
    assert not np.allclose(levelled, spectrum)
    out = []
    for att in ((4.0, -1.0, 10.0), None):
        cal = Calibrator(vnir_model=model, register_cube=False, indices=())
        cal.push_spectrum("vis-nir", spectrum, t_ns, t_ms, attitude_deg=att)
        cal.push_frame("vnir", frame, t_ns, 1.0)
        out.append(next(r.reflectance["vnir"] for r in cal.flush()))
    # a spectrum without attitude is taken as level, and still brought to the whole sky
    for got, attitude in zip(out, (Attitude(t_ns, 4.0, -1.0, 10.0), None), strict=True):
        white = model.predict(level_for_model(model, spectrum, t_ms, attitude, time_ns=t_ns), t_ms)
        expected = np.asarray(model.reflectance(frame, white, integration_time_ms=1.0))
        np.testing.assert_allclose(got, expected, rtol=2e-6, equal_nan=True)
    assert not np.allclose(out[0], out[1], equal_nan=True)
    whole_sky = level_for_model(model, spectrum, t_ms, None, time_ns=t_ns)
    assert not np.allclose(whole_sky, spectrum)
    np.testing.assert_array_equal(level_for_model(model, spectrum, t_ms, None), spectrum)  # no time: as it is
    cal = Calibrator(vnir_model=model, register_cube=False, indices=())
    with pytest.raises(InputError, match="attitude"):
        cal.push_spectrum("vis-nir", spectrum, t_ns, t_ms, attitude_deg=(1.0, "x", 2.0))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="45"):
        cal.push_spectrum("vis-nir", spectrum, t_ns, t_ms, attitude_deg=(80.0, 0.0, 0.0))
