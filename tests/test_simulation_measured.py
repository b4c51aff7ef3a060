"""Simulated SWIR frames against the only real sensor data (``shared/sensors/hyper_drive/measured/``).

The statistics are those of the measured README (numpy, no project code), computed the same way on
simulated frames: the raw dark frame at 5 ms and 25 °C, and the fixed pattern (vignetting × PRNU)
of the white — the measured white cube is an accumulation of many frames, so its temporal noise is
negligible and the noise-free ``pixel_gain`` is its simulated counterpart. The README values are the
reference; when the measured files are present beside the clone (``../shared``) they are also
recomputed from them, so the statistic code itself is checked against the measurement.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy import ndimage

from hyperdrive.sensors.camera import load_camera
from hyperdrive.simulation.rawsensor import RawSensor
from hyperdrive.simulation.sensors import CameraSimulator, noon_reference_irradiance

# simulated data (solar spectra from pvlib): skipped with the reason without the [sim] extra
pytestmark = pytest.mark.extra("sim")

MEASURED = Path(__file__).resolve().parents[1].parent / "shared" / "sensors" / "hyper_drive" / "measured"
DARK_FILE = MEASURED / "swir_dark_5ms_25C.raw"
WHITE_FILE = MEASURED / "swir_white_reference.npy"
#: the measured frame: 640×512 float32, 5 ms, 25 °C, sidecar saturation_value
DARK_SHAPE = (512, 640)
DARK_TIME_MS, DARK_TEMPERATURE_C, SATURATION_VALUE = 5.0, 25.0, 7100.0

#: README statistics of the measured dark frame
MEASURED_DARK = {
    "mean_fraction": 0.088,  # of the saturation value
    "rel_std": 0.16,
    "hot_fraction": 0.0083,  # above 1.5 × median
    "above_1000": 0.0065,
    "p999": 1850.0,
    "above_saturation_per_pixel": 10 / (512 * 640),
}
#: tolerances of the simulated dark against them (absolute, same units)
DARK_TOL = {
    "mean_fraction": 0.004,
    "rel_std": 0.02,
    "hot_fraction": 0.0015,
    "above_1000": 0.0012,
    "p999": 200.0,
}
#: defect pixels above the saturation value: the simulated count per frame within this factor of 10
ABOVE_SATURATION_FACTOR = 3.0
#: README: corner/centre per band and local non-uniformity per band of the measured white
MEASURED_CORNER = (0.736, 0.642, 0.799, 0.846, 0.792, 0.715, 0.753, 0.728, 0.645)
MEASURED_NONUNIFORMITY = (0.018, 0.019, 0.014, 0.021, 0.015, 0.028, 0.021, 0.016, 0.016)
#: simulated per-band values may exceed the measured range by this much [unitless]
CORNER_RANGE_TOL = 0.06
NONUNIFORMITY_RANGE_TOL = 0.004
#: band means of the statistics: simulated vs measured [unitless]
CORNER_MEAN_TOL = 0.04
NONUNIFORMITY_MEAN_TOL = 0.004
#: the band-to-band spread of the corner ratio (measured 0.20 peak-to-peak) must be at least this
MIN_CORNER_SPREAD = 0.06
#: paper Sec. V-A: mean SWIR signal 4.5 ± 2 % of full scale at 1195 nm
PAPER_1195_FILL = (0.045, 0.02)
#: agreement of the statistic code with the README values, on the measured files themselves
README_RTOL = 0.01


def dark_statistics(frame: NDArray[np.floating], saturation_value: float) -> dict[str, float]:
    """The README dark statistics of one frame (any shape)."""
    x = np.asarray(frame, dtype=np.float64).ravel()
    med = float(np.median(x))
    return {
        "mean_fraction": float(x.mean() / saturation_value),
        "rel_std": float(x.std() / x.mean()),
        "hot_fraction": float(np.mean(x > 1.5 * med)),
        "above_1000": float(np.mean(x > 1000.0)),
        "p999": float(np.percentile(x, 99.9)),
        "above_saturation_per_pixel": float(np.mean(x > saturation_value)),
    }


def white_statistics(cube: NDArray[np.floating]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per band: mean of the four 10×10 corners over the central 10×10 patch, and the std of each
    pixel over its 9×9 local mean (inner area, 10 pixels in from the edges)."""
    rows, cols, bands = cube.shape
    corner, local = np.empty(bands), np.empty(bands)
    for b in range(bands):
        x = np.asarray(cube[..., b], dtype=np.float64)
        centre = x[rows // 2 - 5 : rows // 2 + 5, cols // 2 - 5 : cols // 2 + 5].mean()
        corners = [x[:10, :10].mean(), x[:10, -10:].mean(), x[-10:, :10].mean(), x[-10:, -10:].mean()]
        corner[b] = np.mean(corners) / centre
        local[b] = (x / ndimage.uniform_filter(x, 9) - 1.0)[10:-10, 10:-10].std()
    return corner, local


@pytest.fixture(scope="module", params=[0, 1])
def swir(request: pytest.FixtureRequest) -> CameraSimulator:
    return CameraSimulator(load_camera("swir"), binning=1, unit_seed=request.param)


@pytest.fixture(scope="module")
def simulated_raw_dark(swir: CameraSimulator) -> NDArray[np.float32]:
    """A full 640×512 raw SWIR frame with the lens capped, 5 ms, 25 °C."""
    raw = RawSensor(swir)
    rng = np.random.default_rng(swir.unit_seed)
    cube = swir.dark_frame(DARK_TIME_MS, temperature_c=DARK_TEMPERATURE_C, rng=rng)
    signal = np.zeros((*swir.camera.mosaic_grid_shape, swir.camera.n_mosaic), dtype=np.float32)
    return raw.frame(signal, cube, DARK_TIME_MS, temperature_c=DARK_TEMPERATURE_C, rng=rng)


def test_simulated_dark_frame_matches_the_measured_statistics(simulated_raw_dark: NDArray[np.float32]) -> None:
    assert simulated_raw_dark.shape == DARK_SHAPE
    sim = dark_statistics(simulated_raw_dark, SATURATION_VALUE)
    for key, tol in DARK_TOL.items():
        assert sim[key] == pytest.approx(MEASURED_DARK[key], abs=tol), key
    ratio = sim["above_saturation_per_pixel"] / MEASURED_DARK["above_saturation_per_pixel"]
    assert 1.0 / ABOVE_SATURATION_FACTOR < ratio < ABOVE_SATURATION_FACTOR


def test_simulated_dark_cube_has_the_same_statistics(swir: CameraSimulator) -> None:
    """The demosaiced cube pixels are sensor pixels: the same distribution as the raw frame."""
    frame = swir.dark_frame(DARK_TIME_MS, temperature_c=DARK_TEMPERATURE_C, rng=np.random.default_rng(7))
    sim = dark_statistics(frame, SATURATION_VALUE)
    for key, tol in DARK_TOL.items():
        assert sim[key] == pytest.approx(MEASURED_DARK[key], abs=tol), key


def test_dark_grows_with_temperature_and_exposure_from_the_measured_level(swir: CameraSimulator) -> None:
    base = float(swir.expected_dark(DARK_TIME_MS, DARK_TEMPERATURE_C).mean())
    assert base / SATURATION_VALUE == pytest.approx(MEASURED_DARK["mean_fraction"], abs=DARK_TOL["mean_fraction"])
    bias = float(swir.dark_bias.mean())
    current = base - bias
    doubling = swir.physics.dark_doubling_c
    assert float(swir.expected_dark(2 * DARK_TIME_MS, DARK_TEMPERATURE_C).mean()) == pytest.approx(bias + 2 * current)
    warm = float(swir.expected_dark(DARK_TIME_MS, DARK_TEMPERATURE_C + doubling).mean())
    assert warm == pytest.approx(bias + 2 * current, rel=1e-5)


def test_simulated_white_matches_the_measured_vignetting_and_nonuniformity(swir: CameraSimulator) -> None:
    corner, local = white_statistics(swir.pixel_gain)
    lo, hi = min(MEASURED_CORNER), max(MEASURED_CORNER)
    assert np.all((corner > lo - CORNER_RANGE_TOL) & (corner < hi + CORNER_RANGE_TOL)), corner
    assert corner.mean() == pytest.approx(np.mean(MEASURED_CORNER), abs=CORNER_MEAN_TOL)
    assert np.ptp(corner) > MIN_CORNER_SPREAD  # band-dependent, as measured
    lo, hi = min(MEASURED_NONUNIFORMITY), max(MEASURED_NONUNIFORMITY)
    assert np.all((local > lo - NONUNIFORMITY_RANGE_TOL) & (local < hi + NONUNIFORMITY_RANGE_TOL)), local
    assert local.mean() == pytest.approx(np.mean(MEASURED_NONUNIFORMITY), abs=NONUNIFORMITY_MEAN_TOL)


def test_swir_1195_nm_signal_is_the_papers(swir: CameraSimulator) -> None:
    """Dark-subtracted Spectralon under full noon sun at the Table I 1 ms, frame mean of the 1195 nm band."""
    rng = np.random.default_rng(3)
    signal = swir.band_signal(noon_reference_irradiance(), 0.99, swir.reference_integration_time_ms)
    frame = swir.expose(signal.astype(np.float32), 1.0, temperature_c=DARK_TEMPERATURE_C, rng=rng)
    band = int(np.argmin(np.abs(swir.camera.wavelength_nm - 1195.0)))
    net = frame[..., band].astype(np.float64) - swir.expected_dark(1.0, DARK_TEMPERATURE_C)[..., band]
    fill = float(net.mean()) / swir.camera.saturation_count
    mean, spread = PAPER_1195_FILL
    assert mean - spread < fill < mean + spread


@pytest.mark.skipif(not DARK_FILE.is_file(), reason=f"measured SWIR dark not found at {DARK_FILE} (../shared)")
def test_statistics_reproduce_the_readme_on_the_measured_dark(simulated_raw_dark: NDArray[np.float32]) -> None:
    measured = np.fromfile(DARK_FILE, dtype=np.float32).reshape(DARK_SHAPE)
    stats = dark_statistics(measured, SATURATION_VALUE)
    for key, value in MEASURED_DARK.items():
        assert stats[key] == pytest.approx(value, rel=README_RTOL), key
    # and the simulated frame against the file directly: the bulk of the histogram, not only the tails
    sim = np.asarray(simulated_raw_dark, dtype=np.float64)
    q = [1.0, 10.0, 50.0, 90.0, 99.0]
    np.testing.assert_allclose(np.percentile(sim, q), np.percentile(measured, q), rtol=0.05)


@pytest.mark.skipif(not WHITE_FILE.is_file(), reason=f"measured SWIR white not found at {WHITE_FILE} (../shared)")
def test_statistics_reproduce_the_readme_on_the_measured_white() -> None:
    white = np.load(WHITE_FILE, allow_pickle=False)
    assert white.shape == (168, 211, 9)  # the dataset's SWIR cube shape: the simulator's at binning 1
    assert CameraSimulator(load_camera("swir")).shape == white.shape
    corner, local = white_statistics(white)
    np.testing.assert_allclose(corner, MEASURED_CORNER, atol=0.0015)
    np.testing.assert_allclose(local, MEASURED_NONUNIFORMITY, atol=0.0015)


def test_vnir_dark_is_bias_dominated_at_table_i() -> None:
    """Silicon at 0.5 ms: the CMV2000's 125 e⁻/s is ~0.006 counts; the dark is the black-level bias."""
    vnir = CameraSimulator(load_camera("vnir"), binning=4)
    dark = vnir.expected_dark(0.5, 25.0)
    assert float(np.median(dark)) == pytest.approx(float(np.median(vnir.dark_bias)), abs=0.01)
    assert float(dark.mean()) < 0.02 * vnir.camera.saturation_count
