"""Tests of hyperdrive.simulation.campaign, presets and the ``simulate campaign`` command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hyperdrive.cli import run
from hyperdrive.errors import CampaignError, ConfigurationError
from hyperdrive.io.campaign import expected_white_counts, open_campaign
from hyperdrive.sensors.camera import load_camera
from hyperdrive.simulation.camera_physics import CAMERA_PHYSICS
from hyperdrive.simulation.campaign import (
    DARK_EXPOSURE_FACTORS,
    DARK_SESSIONS_PER_DAY,
    SIMULATOR_VERSION,
    simulate_campaign,
)
from hyperdrive.simulation.presets import PRESETS, get_preset
from hyperdrive.simulation.sensors import CameraSimulator

# simulated data (solar spectra from pvlib): skipped with the reason without the [sim] extra
pytestmark = pytest.mark.extra("sim")

#: mean of many exposures vs expected_white_counts [relative]
MEAN_RTOL = 0.01
#: acceptance: share of saturated campaign pixels
MAX_SATURATED = 0.001


@pytest.fixture(scope="module")
def swir_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_campaign(
        tmp_path_factory.mktemp("c") / "swir.zarr", camera="swir", preset="tiny", seed=3, show_progress=False
    )


@pytest.fixture(scope="module")
def vnir_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_campaign(
        tmp_path_factory.mktemp("c") / "vnir.zarr", camera="vnir", preset="tiny", seed=3, show_progress=False
    )


def _variables(path: Path) -> dict[str, bytes]:
    ds = open_campaign(path).dataset
    return {name: np.ascontiguousarray(ds[name].values).tobytes() for name in ds.variables}


def test_presets() -> None:
    assert PRESETS["tiny"].binning == 8
    assert PRESETS["demo"].binning == 4
    assert 150 <= PRESETS["demo"].n_samples <= 200
    assert PRESETS["paper"].binning == 1
    assert PRESETS["paper"].n_samples == 2500
    assert all(len(p.days) == 3 for p in PRESETS.values())
    with pytest.raises(ConfigurationError, match="unknown preset"):
        get_preset("huge")


def test_store_schema_and_attrs(vnir_store: Path) -> None:
    c = open_campaign(vnir_store)
    assert c.n_samples == PRESETS["tiny"].n_samples
    assert c.cube_shape == (215 // 8, 407 // 8, 24)
    assert c.has_truth
    assert c.camera == "vnir"
    assert c.spectrometer == "vis-nir"
    attrs = c.dataset.attrs
    assert attrs["preset"] == "tiny"
    assert attrs["seed"] == 3
    assert attrs["unit_seed"] == 0
    assert attrs["binning"] == 8
    assert attrs["site"] == "Boston"
    assert attrs["simulator_version"] == SIMULATOR_VERSION
    np.testing.assert_array_equal(c.load_small("camera_integration_time_ms"), 0.5)
    np.testing.assert_array_equal(c.load_small("spectrometer_integration_time_ms"), 0.5)
    assert c.dataset.sizes["camera_dark_sample"] >= 3
    assert c.load_small("spectrometer_counts").shape == (c.n_samples, 256)


def test_swir_table_i_times(swir_store: Path) -> None:
    c = open_campaign(swir_store)
    np.testing.assert_array_equal(c.load_small("camera_integration_time_ms"), 1.0)
    np.testing.assert_array_equal(c.load_small("spectrometer_integration_time_ms"), 50.0)
    assert c.cube_shape == (168 // 8, 211 // 8, 9)


def test_samples_span_three_days_morning_to_evening(vnir_store: Path) -> None:
    t = open_campaign(vnir_store).time_ns
    assert np.all(np.diff(t) > 0)
    local_h = ((t // 1_000_000_000 - 4 * 3600) % 86400) / 3600.0
    assert local_h.min() <= 6.5
    assert local_h.max() >= 17.5
    assert len(np.unique((t // 1_000_000_000 - 4 * 3600) // 86400)) == 3


@pytest.mark.parametrize("name", ["vnir", "swir"])
def test_few_saturated_pixels_and_dynamic_range(name: str, vnir_store: Path, swir_store: Path) -> None:
    c = open_campaign(vnir_store if name == "vnir" else swir_store)
    counts = c.load_small("camera_counts")
    assert np.mean(counts >= c.camera_saturation_count) < MAX_SATURATED
    # dark-subtracted level of the anchor band (SWIR: 1195 nm, the paper's 4.5 % at noon; VNIR: the brightest)
    sim = CameraSimulator(load_camera(name), binning=8)
    band = sim.anchor_band
    dark = c.load_small("camera_dark_counts")[..., band].astype(np.float64).mean()
    level = (counts[..., band].reshape(c.n_samples, -1).mean(axis=1) - dark) / c.camera_saturation_count
    anchor = CAMERA_PHYSICS[name].anchor_fill
    assert level.max() > 0.6 * anchor  # full sun reached (vignetting and the target's tilt take the rest)
    assert level.max() < 1.1 * anchor  # and no brighter than the anchor says
    assert level.min() < 0.5 * level.max()  # low light too


def test_truth_reconstructs_mean_of_noisy_frames(swir_store: Path) -> None:
    c = open_campaign(swir_store)
    sample = 30
    expected = expected_white_counts(c, [sample])[0]
    sim = CameraSimulator(load_camera("swir"), binning=8, unit_seed=0)
    np.testing.assert_array_equal(sim.pixel_gain, c.load_small("truth_pixel_gain"))
    signal = c.load_small("truth_band_signal")[sample]
    temp = float(c.load_small("truth_camera_temperature_c")[sample])
    k = float(c.load_small("truth_dark_current_scale")[sample])
    assert float(sim.dark_scale(1.0, temp)) == pytest.approx(k, rel=1e-6)
    np.testing.assert_array_equal(c.load_small("truth_dark_scale"), 1.0)  # the bias is stable
    np.testing.assert_array_equal(sim.dark_bias, c.load_small("truth_dark_offset"))
    np.testing.assert_array_equal(sim.dark_current, c.load_small("truth_dark_current"))
    rng = np.random.default_rng(0)
    mean = np.mean([sim.expose(signal, 1.0, temperature_c=temp, rng=rng) for _ in range(200)], axis=0)
    np.testing.assert_allclose(mean, expected, rtol=MEAN_RTOL, atol=2.0)
    # the stored noisy frame scatters around the same expectation
    frame = c.load_small("camera_counts")[sample].astype(np.float64)
    assert abs((frame - expected).mean()) < 0.01 * expected.mean()


def test_darks_cover_several_temperatures_and_exposures(swir_store: Path) -> None:
    c = open_campaign(swir_store)
    p = PRESETS["tiny"]
    per_session = p.n_dark + len(DARK_EXPOSURE_FACTORS) - 1
    n = len(p.days) * DARK_SESSIONS_PER_DAY * per_session
    assert c.dataset.sizes["camera_dark_sample"] == n
    t = c.camera_dark_integration_time_ms
    temp = c.camera_dark_temperature_c
    assert temp is not None
    assert t.shape == temp.shape == (n,)
    np.testing.assert_allclose(np.unique(t), sorted(1.0 * f for f in DARK_EXPOSURE_FACTORS))
    assert np.ptp(temp) > 5.0  # cool mornings and warm middays
    spec_temp = c.load_small("spectrometer_dark_temperature_c")
    assert spec_temp.shape == (c.dataset.sizes["spectrometer_dark_sample"],)
    np.testing.assert_array_equal(c.load_small("spectrometer_dark_integration_time_ms"), 50.0)
    # longer and warmer darks read more: the dark current is in them
    darks = c.load_small("camera_dark_counts").reshape(n, -1).mean(axis=1)
    long_, short = t == t.max(), t == t.min()
    assert darks[long_].mean() > darks[short].mean() + 50.0
    warm = short & (temp > np.median(temp[short]))
    assert darks[warm].mean() > darks[short & ~warm].mean()
    # the stored conditions are the ones the frames were taken at
    sim = CameraSimulator(load_camera("swir"), binning=8)
    expected = np.array([sim.expected_dark(ti, te).mean() for ti, te in zip(t, temp, strict=True)])
    np.testing.assert_allclose(darks, expected, rtol=0.01)


def test_mapping_spectrometer_to_camera_is_not_a_constant_scale(vnir_store: Path) -> None:
    c = open_campaign(vnir_store)
    spec = c.load_small("spectrometer_counts") - c.load_small("spectrometer_dark_counts").min(axis=0)
    wl_s = c.spectrometer_wavelength_nm
    truth = c.load_small("truth_band_signal")
    bright = truth.sum(axis=1) > 0.2 * truth.sum(axis=1).max()
    nearest = [int(np.argmin(np.abs(wl_s - w))) for w in c.band_wavelength_nm]
    ratio = truth[bright] / spec[bright][:, nearest]
    cv = ratio.std(axis=0) / ratio.mean(axis=0)
    # the two targets see nearly the same sky (flat, 97.9 % vs 98.5 % sky view), so most bands follow
    # their nearest spectrometer pixel; bands with out-of-band lobes (the water bands) do not
    assert np.median(cv) < 0.05
    assert cv.max() > 0.08


def test_same_seed_identical_different_seed_differs(tmp_path: Path, swir_store: Path) -> None:
    again = simulate_campaign(tmp_path / "a.zarr", camera="swir", preset="tiny", seed=3, show_progress=False)
    other = simulate_campaign(tmp_path / "b.zarr", camera="swir", preset="tiny", seed=4, show_progress=False)
    ref, same, diff = _variables(swir_store), _variables(again), _variables(other)
    assert ref.keys() == same.keys()
    for name in ref:
        assert ref[name] == same[name], name
    assert ref["camera_counts"] != diff["camera_counts"]
    assert ref["time"] != diff["time"]
    # the unit's fixed patterns depend on unit_seed only
    assert ref["truth_pixel_gain"] == diff["truth_pixel_gain"]


def test_unit_seed_changes_fixed_pattern(tmp_path: Path, swir_store: Path) -> None:
    other = simulate_campaign(
        tmp_path / "u.zarr", camera="swir", preset="tiny", seed=3, unit_seed=9, show_progress=False
    )
    assert _variables(other)["truth_pixel_gain"] != _variables(swir_store)["truth_pixel_gain"]


def test_overwrite_rules(tmp_path: Path) -> None:
    out = tmp_path / "x.zarr"
    out.mkdir()
    with pytest.raises(CampaignError, match="already exists"):
        simulate_campaign(out, camera="swir", preset="tiny", show_progress=False)
    simulate_campaign(out, camera="swir", preset="tiny", overwrite=True, show_progress=False)
    assert open_campaign(out).n_samples == 60
    assert not list(tmp_path.glob("*.hdtmp*"))


def test_bad_options(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="unknown camera"):
        simulate_campaign(tmp_path / "a.zarr", camera="rgb", show_progress=False)
    with pytest.raises(ConfigurationError, match="unknown preset"):
        simulate_campaign(tmp_path / "a.zarr", preset="huge", show_progress=False)
    assert not (tmp_path / "a.zarr").exists()


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli.zarr"
    argv = ["simulate", "campaign", str(out), "--camera", "swir", "--preset", "tiny", "--seed", "2", "--unit-seed", "1"]
    assert run(argv) == 0
    line = capsys.readouterr().out.strip()
    assert "60 samples" in line
    assert "21×26×9" in line
    assert open_campaign(out).dataset.attrs["unit_seed"] == 1
    assert run(argv) == 2
    assert "already exists" in capsys.readouterr().err
    assert run([*argv, "--overwrite"]) == 0
    assert run(["simulate", "campaign", str(tmp_path / "y.zarr"), "--preset", "huge"]) == 2
    assert "Invalid value for '--preset': 'huge'" in capsys.readouterr().err
