"""Tests of hyperdrive.simulation.sensors (camera and spectrometer rendering)."""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive.errors import InputError
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.spectrometer import load_spectrometer
from hyperdrive.simulation.camera_physics import CAMERA_PHYSICS, dark_doubling_c
from hyperdrive.simulation.materials import material_reflectance
from hyperdrive.simulation.sensors import (
    REFERENCE_INTEGRATION_TIME_MS,
    SPECTROMETER_NOON_FILL,
    CameraSimulator,
    SpectrometerSimulator,
    noon_reference_irradiance,
)
from hyperdrive.simulation.sun import WAVELENGTH_NM

# simulated data (solar spectra from pvlib): skipped with the reason without the [sim] extra
pytestmark = pytest.mark.extra("sim")

#: relative agreement of a mean of many noisy frames with the expectation
MEAN_RTOL = 0.01


@pytest.fixture(scope="module")
def swir() -> CameraSimulator:
    return CameraSimulator(load_camera("swir"), binning=8, unit_seed=1)


@pytest.fixture(scope="module")
def vnir() -> CameraSimulator:
    return CameraSimulator(load_camera("vnir"), binning=8, unit_seed=1)


def test_shapes_and_dtypes(vnir: CameraSimulator, swir: CameraSimulator) -> None:
    assert vnir.shape == (215 // 8, 407 // 8, 24)
    assert swir.shape == (168 // 8, 211 // 8, 9)
    for sim in (vnir, swir):
        assert sim.pixel_gain.shape == sim.shape
        assert sim.pixel_gain.dtype == np.float32
        for dark in (sim.dark_bias, sim.dark_current):
            assert dark.shape == sim.shape
            assert dark.dtype == np.float32
            assert np.all(dark > 0)


def test_full_resolution_shape() -> None:
    assert CameraSimulator(load_camera("swir")).shape == (168, 211, 9)


def test_fixed_patterns_depend_only_on_unit(swir: CameraSimulator) -> None:
    again = CameraSimulator(load_camera("swir"), binning=8, unit_seed=1)
    other = CameraSimulator(load_camera("swir"), binning=8, unit_seed=2)
    assert np.array_equal(again.pixel_gain, swir.pixel_gain)
    assert np.array_equal(again.dark_bias, swir.dark_bias)
    assert np.array_equal(again.dark_current, swir.dark_current)
    assert not np.array_equal(other.pixel_gain, swir.pixel_gain)


def test_vignetting_falls_towards_edges(vnir: CameraSimulator) -> None:
    g = vnir.pixel_gain.mean(axis=2)
    r, c = g.shape
    centre = g[r // 2 - 2 : r // 2 + 2, c // 2 - 2 : c // 2 + 2].mean()
    corners = np.mean([g[0, 0], g[0, -1], g[-1, 0], g[-1, -1]])
    assert corners < 0.9 * centre
    assert 0.95 < centre < 1.05
    # per band different (the measured SWIR white differs by band by up to ±0.1)
    ratio = vnir.pixel_gain[0, 0] / vnir.pixel_gain[r // 2, c // 2]
    assert np.ptp(ratio) > 0.05


def test_spectralon_noon_fill(vnir: CameraSimulator, swir: CameraSimulator) -> None:
    """VNIR: brightest band at its anchor fill; SWIR: the 1195 nm band at the paper's 4.5 % (Sec. V-A)."""
    e = noon_reference_irradiance()
    s = vnir.band_signal(e, material_reflectance("spectralon"), REFERENCE_INTEGRATION_TIME_MS["vnir"])
    fill = s / vnir.camera.saturation_count
    assert fill.max() == pytest.approx(CAMERA_PHYSICS["vnir"].anchor_fill, rel=2e-3)  # gain set at a flat 0.99
    s = swir.band_signal(e, material_reflectance("spectralon"), REFERENCE_INTEGRATION_TIME_MS["swir"])
    fill = s / swir.camera.saturation_count
    band = int(np.argmin(np.abs(swir.camera.wavelength_nm - 1195.0)))
    assert fill[band] == pytest.approx(0.045, rel=2e-3)
    # the other bands follow the vendor responses: none is more than a few times brighter
    assert fill.min() > 0.02
    assert fill.max() < 0.06


def test_band_signal_linear_in_time_and_reflectance_and_broadcasts(swir: CameraSimulator) -> None:
    e = noon_reference_irradiance()
    one = swir.band_signal(e, 0.5, 1.0)
    np.testing.assert_allclose(swir.band_signal(e, 0.5, 2.0), 2 * one, rtol=1e-12)
    np.testing.assert_allclose(swir.band_signal(e, 1.0, 1.0), 2 * one, rtol=1e-12)
    rho = np.stack([np.full(WAVELENGTH_NM.size, 0.5)] * 3).reshape(3, 1, -1)
    assert swir.band_signal(e, rho, 1.0).shape == (3, 1, 9)


def test_band_signal_hand_integral(swir: CameraSimulator) -> None:
    # a monochromatic line at a band peak: the integral is E · w_b(λ) directly
    b = 4
    k = int(np.argmax(swir.weights[b]))
    e = np.zeros(WAVELENGTH_NM.size)
    e[k] = 2.0
    s = swir.band_signal(e, 1.0, 3.0)
    assert s[b] == pytest.approx(2.0 * swir.weights[b, k] * swir.gain_counts_per_unit * 3.0)


def test_expose_mean_matches_expected_counts(swir: CameraSimulator, rng: np.random.Generator) -> None:
    s = swir.band_signal(noon_reference_irradiance(), 0.99, 1.0) * 0.5
    expected = swir.expected_counts(np.broadcast_to(s, swir.shape), 1.0, 30.0)
    frames = np.stack([swir.expose(s, 1.0, temperature_c=30.0, rng=rng) for _ in range(64)])
    assert frames.dtype == np.uint16
    mean = frames.mean(axis=0)
    np.testing.assert_allclose(mean.mean(axis=(0, 1)), expected.mean(axis=(0, 1)), rtol=MEAN_RTOL)
    # noise is there and scales like shot noise
    assert frames.std(axis=0).mean() > 1.0


def test_dark_grows_with_temperature_and_time(swir: CameraSimulator) -> None:
    doubling = CAMERA_PHYSICS["swir"].dark_doubling_c
    assert swir.dark_scale(1.0, 25.0) == pytest.approx(1.0)
    assert swir.dark_scale(1.0, 25.0 + doubling) == pytest.approx(2.0)
    assert swir.dark_scale(3.0, 25.0) == pytest.approx(3.0)  # linear in exposure
    d1, d3 = swir.expected_dark(1.0), swir.expected_dark(3.0)
    np.testing.assert_allclose(d3 - d1, 2.0 * swir.dark_current, rtol=1e-5)
    # the bias is stable: an infinitely short exposure tends to it, at any temperature
    np.testing.assert_allclose(swir.expected_dark(1e-9, 40.0), swir.dark_bias, rtol=1e-6)


def test_dark_doubling_follows_the_physics() -> None:
    """InGaAs: diffusion-limited, T³ exp(−Eg/kT), Eg 0.75 eV; Si: depletion generation, T^1.5 exp(−Eg(T)/2kT).

    With Janesick's Varshni gap Eg(T) the silicon law's effective activation energy at 25 °C is
    (Eg − T dEg/dT) / 2 = (1.125 + 0.079) / 2 = 0.60 eV.
    """
    assert CAMERA_PHYSICS["swir"].dark_doubling_c == pytest.approx(dark_doubling_c(0.75, 3.0), abs=0.05)
    assert CAMERA_PHYSICS["vnir"].dark_doubling_c == pytest.approx(dark_doubling_c(0.60, 1.5), abs=0.1)
    # the law itself, by a finite difference
    k = 8.617333262e-5

    def current(t: float) -> float:
        return float((t + 273.15) ** 3 * np.exp(-0.75 / (k * (t + 273.15))))

    d = dark_doubling_c(0.75, 3.0)
    assert current(25.0 + d) / current(25.0) == pytest.approx(2.0, rel=0.02)  # the local rate, at 25 °C
    with pytest.raises(InputError, match="activation_energy_ev"):
        dark_doubling_c(0.0, 3.0)


def test_saturation_clips(swir: CameraSimulator, rng: np.random.Generator) -> None:
    frame = swir.expose(np.full(9, 1e6, dtype=np.float32), 1.0, rng=rng)
    assert np.all(frame == swir.camera.saturation_count)


def test_expose_seeded(swir: CameraSimulator) -> None:
    s = np.full(9, 1000.0, dtype=np.float32)
    a = swir.expose(s, 1.0, rng=np.random.default_rng(5))
    b = swir.expose(s, 1.0, rng=np.random.default_rng(5))
    c = swir.expose(s, 1.0, rng=np.random.default_rng(6))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_low_light_uses_poisson(vnir: CameraSimulator, rng: np.random.Generator) -> None:
    dark = np.stack([vnir.dark_frame(0.5, rng=rng) for _ in range(32)])
    expected = vnir.expected_dark(0.5)
    assert dark.mean() == pytest.approx(expected.mean(), rel=0.02)


def test_bias_carries_no_shot_noise(swir: CameraSimulator, rng: np.random.Generator) -> None:
    """The temporal noise of a short dark is read noise (+ the small dark-current shot noise), not √bias."""
    frames = np.stack([swir.dark_frame(0.05, rng=rng) for _ in range(48)]).astype(np.float64)
    temporal = float(np.median(frames.std(axis=0)))
    shot_of_bias = float(np.sqrt(swir.dark_bias.mean() / swir.electrons_per_count))
    assert temporal < 0.5 * shot_of_bias
    assert temporal == pytest.approx(swir.read_noise_counts, rel=0.25)


@pytest.mark.parametrize(("name", "camera"), [("vis-nir", "vnir"), ("nir", "swir")])
def test_spectrometer(name: str, camera: str, rng: np.random.Generator) -> None:
    spec = load_spectrometer(name)
    sim = SpectrometerSimulator(spec, unit_seed=0)
    e = noon_reference_irradiance()
    t = spec.default_integration_time_ms
    reading = sim.measure(e, t, rng=rng, reflectance=0.99)
    assert reading.shape == (spec.n_pixels,)
    assert reading.dtype == np.float32
    signal = sim.signal(e, t, reflectance=0.99)
    assert signal.max() / spec.saturation_count == pytest.approx(SPECTROMETER_NOON_FILL, rel=1e-9)
    assert np.all(reading <= spec.saturation_count)
    d = sim.dark(t, rng=rng)
    assert np.all(d < reading.max())
    assert d.shape == (spec.n_pixels,)
    # line spread: a monochromatic line lights a few neighbouring pixels only
    line = np.zeros(WAVELENGTH_NM.size)
    k = int(np.argmin(np.abs(WAVELENGTH_NM - spec.wavelength_nm[spec.n_pixels // 2])))
    line[k] = 1.0
    resp = sim.signal(line, t)
    lit = np.flatnonzero(resp > 0.01 * resp.max())
    assert spec.n_pixels // 2 in lit
    assert lit.size <= 10
    big = sim.measure(e * 100, t, rng=rng)
    assert big.max() == spec.saturation_count


def test_spectrometer_reads_more_in_strong_light(rng: np.random.Generator) -> None:
    sim = SpectrometerSimulator(load_spectrometer("nir"))
    e = noon_reference_irradiance()
    assert sim.measure(e, 50.0, rng=rng).sum() > sim.measure(0.3 * e, 50.0, rng=rng).sum()


def test_errors(swir: CameraSimulator, rng: np.random.Generator) -> None:
    e = noon_reference_irradiance()
    with pytest.raises(InputError, match="binning"):
        CameraSimulator(load_camera("swir"), binning=0)
    with pytest.raises(InputError, match="leaves no pixels"):
        CameraSimulator(load_camera("swir"), binning=1000)
    with pytest.raises(InputError, match="NaN"):
        swir.band_signal(np.full(WAVELENGTH_NM.size, np.nan), 1.0, 1.0)
    with pytest.raises(InputError, match="≥ 0"):
        swir.band_signal(-e, 1.0, 1.0)
    with pytest.raises(InputError, match="1401 wavelengths"):
        swir.band_signal(e[:100], 1.0, 1.0)
    with pytest.raises(InputError, match="integration_time_ms"):
        swir.band_signal(e, 1.0, 0.0)
    with pytest.raises(InputError, match="signal must have shape"):
        swir.expose(np.zeros((2, 2)), 1.0, rng=rng)
    with pytest.raises(InputError, match="NaN"):
        swir.expose(np.full(9, np.nan), 1.0, rng=rng)
    with pytest.raises(InputError, match="integration_time_ms"):
        swir.dark_scale(-1.0)
    spec = SpectrometerSimulator(load_spectrometer("nir"))
    with pytest.raises(InputError, match="1401 wavelengths"):
        spec.measure(e[:5], 50.0, rng=rng)
    with pytest.raises(InputError, match="integration_time_ms"):
        spec.dark(0.0, rng=rng)


def test_physics_default_by_name_and_detector_and_override() -> None:
    from dataclasses import replace

    from hyperdrive.simulation.camera_physics import VNIR_PHYSICS

    custom = CameraSimulator(replace(load_camera("vnir"), name="my_vnir"), binning=8)
    assert custom.physics is CAMERA_PHYSICS["vnir"]  # bands below 1000 nm: silicon
    custom = CameraSimulator(replace(load_camera("swir"), name="my_swir"), binning=8)
    assert custom.physics is CAMERA_PHYSICS["swir"]
    forced = CameraSimulator(load_camera("swir"), binning=8, physics=VNIR_PHYSICS)
    assert float(forced.dark_bias.mean()) == pytest.approx(VNIR_PHYSICS.bias_counts, rel=0.01)
    assert forced.read_noise_counts == VNIR_PHYSICS.read_noise_counts
