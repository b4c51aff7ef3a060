"""Tests of hyperdrive.simulation.rawsensor: raw sensor frames of simulated drives (binning 1)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.cli import run
from hyperdrive.errors import InputError
from hyperdrive.io.rawframe import read_raw_frame
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.mosaic import demosaic, mosaic_grid_cube
from hyperdrive.simulation import sun
from hyperdrive.simulation.dataset_writer import raw_frame_path
from hyperdrive.simulation.drive import Renderer, _seed, simulate_drive
from hyperdrive.simulation.rawsensor import RawSensor, position_weights
from hyperdrive.simulation.scenes import make_drive_scene
from hyperdrive.simulation.sensors import CameraSimulator

# simulated data (solar spectra from pvlib): skipped with the reason without the [sim] extra
pytestmark = pytest.mark.extra("sim")

NAME = "sim_drive_0000"
#: full sensor sizes (rows, cols) of the vendor XMLs
SENSOR = {"vnir": (1088, 2048), "swir": (512, 640)}
CUBE_FOLDER = {"vnir": "VNIR_RAW", "swir": "SWIR_RAW"}
#: border cells see the same scene as their inner neighbours: mean ratio per position within this band
BORDER_RATIO = (0.8, 1.25)


@pytest.fixture(scope="module")
def raw_drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # one full-size (paper preset) frame: the only preset with sensor frames
    out = tmp_path_factory.mktemp("rawdrive") / "d"
    return simulate_drive(out, frames=1, preset="paper", seed=2, raw=True, show_progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("camera", ["vnir", "swir"])
def test_demosaic_of_raw_frame_is_the_written_cube(raw_drive: Path, camera: str) -> None:
    frame = read_raw_frame(raw_frame_path(raw_drive, NAME, camera))
    cam = load_camera(camera)
    assert frame.pixels.shape == SENSOR[camera]
    assert frame.pixels.dtype == np.float32
    cube = np.load(raw_drive / CUBE_FOLDER[camera] / f"{NAME}.npy")
    recovered = demosaic(frame.pixels, cam, saturation_value=frame.header.saturation_value)
    assert recovered.dtype == cube.dtype
    assert recovered.tobytes() == cube.tobytes()  # bit-exact
    meta = json.loads((raw_drive / "METADATA" / f"{NAME}.json").read_text())
    header = frame.header
    assert header.integration_time_ms == meta[f"{camera}_integration_time_ms"]
    assert header.timestamp_ns == meta["timestamp_ns"]
    assert header.temperature_c == meta["temperature_c"]
    assert header.saturation_value == cam.saturation_value  # the driver's value (SWIR 7100), as the real sidecar
    assert header.sensor_bit_depth == cam.bit_depth
    assert json.loads((raw_drive / "drive.json").read_text())["raw_frames"] is True


@pytest.mark.slow
@pytest.mark.parametrize("camera", ["vnir", "swir"])
def test_border_cells_and_unselected_band_hold_plausible_counts(raw_drive: Path, camera: str) -> None:
    cam = load_camera(camera)
    frame = read_raw_frame(raw_frame_path(raw_drive, NAME, camera))
    pixels = frame.pixels
    assert np.all(np.rint(pixels) == pixels)
    assert pixels.min() >= 0
    assert pixels.max() <= cam.saturation_count
    full = mosaic_grid_cube(pixels, cam)
    # the expected mean dark at the frame's exposure and temperature (bias + mean dark current)
    sim = CameraSimulator(cam, binning=1)
    h = frame.header
    dark = float(sim.expected_dark(h.integration_time_ms, h.temperature_c).mean())
    for edge, inner in ((full[0], full[1]), (full[-1], full[-2]), (full[:, 0], full[:, 1]), (full[:, -1], full[:, -2])):
        ratio = edge.mean(axis=0) / inner.mean(axis=0)
        assert np.all((ratio > BORDER_RATIO[0]) & (ratio < BORDER_RATIO[1])), ratio
        assert np.all(edge.mean(axis=0) > dark)  # lit, not zero or dark
    if camera == "vnir":
        band20, band21 = full[1:-1, 1:-1, 20].ravel(), full[1:-1, 1:-1, 21].ravel()  # 659 nm, 670 nm
        assert band20.mean() > 2 * dark
        assert np.corrcoef(band20, band21)[0, 1] > 0.9  # the same scene seen 10 nm apart
    inside = np.zeros(SENSOR[camera], dtype=bool)
    rows, cols = cam.mosaic_grid_shape
    r0, c0 = cam.filter_offset_row, cam.filter_offset_col
    inside[r0 : r0 + rows * cam.pattern_rows, c0 : c0 + cols * cam.pattern_cols] = True
    outside = pixels[~inside]
    assert outside.size > 0
    assert 0.3 * dark < outside.mean() < 2 * dark  # no filter of the pattern: dark counts


def test_raw_renderer_leaves_the_cube_signal_unchanged() -> None:
    plain, raw = Renderer(binning=1), Renderer(binning=1, raw=True)
    day = sun.DAYS["clear"]
    spectrum = sun.solar_spectrum(np.int64(day.time_ns(10.5)), weather=day.weather)
    times = plain.exposure_ms(spectrum)
    scene = make_drive_scene(np.random.default_rng(_seed(0, 0, "drive-scene")))
    a = plain._grid("vnir", scene, spectrum, plain._tables(spectrum, times)["vnir"], None)
    b = raw._grid("vnir", scene, spectrum, raw._tables(spectrum, times)["vnir"], None, pad=1)
    assert b["signal"].shape == (217, 409, 25)
    assert b["signal"][1:-1, 1:-1, :24].tobytes() == a["signal"].tobytes()
    for key in ("label", "shadow", "reflectance", "moisture"):
        np.testing.assert_array_equal(b[key][1:-1, 1:-1], a[key])


def test_fixed_patterns_and_weights_extend_the_unit() -> None:
    sim = CameraSimulator(load_camera("vnir"), binning=1, unit_seed=3)
    raw = RawSensor(sim)
    assert raw.extra == (20,)
    np.testing.assert_allclose(position_weights(sim, raw.selected), sim.weights, rtol=1e-12, atol=0)
    inner = (slice(1, -1), slice(1, -1), list(raw.selected))
    np.testing.assert_array_equal(raw.gain[inner], sim.pixel_gain)
    np.testing.assert_array_equal(raw.bias[inner], sim.dark_bias)
    np.testing.assert_array_equal(raw.current[inner], sim.dark_current)
    assert raw.gain.shape == raw.bias.shape == raw.current.shape == (217, 409, 25)
    assert raw.background_bias.shape == raw.background_current.shape == (1088, 2048)
    # the border continues the vignetting fall-off: corners darker than the centre
    assert raw.gain[0, 0].mean() < raw.gain[108, 204].mean()
    assert 0.5 < raw.gain[1:-1, 1:-1, 20].mean() / raw.gain[1:-1, 1:-1, 21].mean() < 1.5
    again = RawSensor(CameraSimulator(load_camera("vnir"), binning=1, unit_seed=3))
    assert again.gain.tobytes() == raw.gain.tobytes()  # a unit's patterns are fixed
    swir = RawSensor(CameraSimulator(load_camera("swir"), binning=1))
    assert swir.extra == ()
    assert swir.extra_weights.shape == (0, sun.WAVELENGTH_NM.size)


def test_raw_frames_need_binning_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(InputError, match="raw sensor frames need binning 1"):
        simulate_drive(tmp_path / "x", frames=1, preset="tiny", raw=True, show_progress=False)
    assert not (tmp_path / "x").exists()
    with pytest.raises(InputError, match="only at binning 1"):
        RawSensor(CameraSimulator(load_camera("swir"), binning=8))
    code = run(["simulate", "drive", str(tmp_path / "y"), "--frames", "1", "--preset", "demo", "--raw"])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert "binning 1" in err
    assert "Traceback" not in err


def test_frame_rejects_wrong_shapes() -> None:
    raw = RawSensor(CameraSimulator(load_camera("swir"), binning=1))
    with pytest.raises(InputError, match="must be"):
        raw.frame(
            np.zeros((10, 10, 9)),
            np.zeros((168, 211, 9), np.uint16),
            1.0,
            temperature_c=25.0,
            rng=np.random.default_rng(0),
        )
