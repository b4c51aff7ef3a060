"""Tests of hyperdrive.calibration.dark: per-pixel dark model in exposure and temperature."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.calibration.dark import DOUBLING_RANGE_C, DarkModel, dark_model_from_campaign, fit_dark_model
from hyperdrive.errors import InputError, ModelFileError
from hyperdrive.io.campaign import CampaignWriter, open_campaign
from hyperdrive.sensors.camera import load_camera
from hyperdrive.simulation.campaign import simulate_campaign
from hyperdrive.simulation.sensors import CameraSimulator

SHAPE = (6, 7, 3)
#: noise-free darks: the fit is exact up to float32 storage [relative]
EXACT_RTOL = 1e-4
#: noisy darks (σ = 2 counts, 12 captures): recovered doubling [°C]
DOUBLING_ATOL_C = 0.3
#: noisy darks: per-pixel bias and current, RMS error [counts, counts/ms]
BIAS_RMS_COUNTS = 3.0
CURRENT_RMS_COUNTS_PER_MS = 0.6
#: simulated campaign: prediction error of the fitted model at the campaign's temperatures [counts]
CAMPAIGN_PREDICT_MAE_COUNTS = 3.0


def _truth(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    bias = 500.0 + 10.0 * rng.standard_normal(SHAPE)
    current = 17.0 * np.exp(0.3 * rng.standard_normal(SHAPE))
    return bias, current


def _darks(bias: np.ndarray, current: np.ndarray, t: np.ndarray, temp: np.ndarray, doubling: float) -> np.ndarray:
    k = t * 2.0 ** ((temp - 25.0) / doubling)
    return bias[None] + current[None] * k[:, None, None, None]


def _conditions() -> tuple[np.ndarray, np.ndarray]:
    t = np.tile([1.0, 2.0, 5.0], 4)
    temp = np.repeat([21.0, 26.0, 31.0, 34.0], 3)
    return t, temp


def test_noise_free_darks_recover_the_known_model(rng: np.random.Generator) -> None:
    bias, current = _truth(rng)
    t, temp = _conditions()
    model = fit_dark_model(_darks(bias, current, t, temp, 6.4), t, temp)
    assert model.kind == "temperature"
    assert model.reason == ""
    assert model.doubling_c == pytest.approx(6.4, rel=EXACT_RTOL)
    np.testing.assert_allclose(model.bias_counts, bias, rtol=EXACT_RTOL)
    np.testing.assert_allclose(model.current_counts_per_ms, current, rtol=EXACT_RTOL)
    assert model.bias_counts.dtype == model.current_counts_per_ms.dtype == np.float32
    assert model.shape == SHAPE
    assert model.n_darks == t.size
    assert model.residual_rms_counts < 0.01
    # prediction at an unseen exposure and temperature
    expected = bias + current * 3.0 * 2.0 ** ((28.0 - 25.0) / 6.4)
    np.testing.assert_allclose(model.predict(3.0, 28.0), expected, rtol=EXACT_RTOL)
    assert model.predict(3.0, 28.0).dtype == np.float32


def test_noisy_darks_recover_the_known_model(rng: np.random.Generator) -> None:
    bias, current = _truth(rng)
    t, temp = _conditions()
    darks = np.rint(_darks(bias, current, t, temp, 8.0) + 2.0 * rng.standard_normal((t.size, *SHAPE)))
    model = fit_dark_model(darks.astype(np.uint16), t, temp)
    assert model.doubling_c == pytest.approx(8.0, abs=DOUBLING_ATOL_C)
    assert np.sqrt(np.mean((model.bias_counts - bias) ** 2)) < BIAS_RMS_COUNTS
    assert np.sqrt(np.mean((model.current_counts_per_ms - current) ** 2)) < CURRENT_RMS_COUNTS_PER_MS
    assert 1.0 < model.residual_rms_counts < 3.0  # the noise (σ 2 counts + rounding) is what remains


def test_one_temperature_fits_exposure_only(rng: np.random.Generator) -> None:
    bias, current = _truth(rng)
    t = np.array([1.0, 2.0, 5.0, 1.0])
    temp = np.full(4, 24.0)
    model = fit_dark_model(_darks(bias, current, t, temp, 6.4), t, temp)
    assert model.kind == "exposure"
    assert "one temperature only" in model.reason
    assert not np.isfinite(model.doubling_c)
    # the current is the one at the darks' own temperature, and it holds at every temperature
    np.testing.assert_allclose(model.current_counts_per_ms, current * 2.0 ** ((24.0 - 25.0) / 6.4), rtol=EXACT_RTOL)
    np.testing.assert_allclose(model.bias_counts, bias, rtol=EXACT_RTOL)
    assert model.reference_temperature_c == 24.0
    jitter = temp + np.array([0.0, 0.3, -0.2, 0.1])  # a span below MIN_TEMPERATURE_SPAN_C is one temperature
    assert fit_dark_model(_darks(bias, current, t, jitter, 6.4), t, jitter).kind == "exposure"
    np.testing.assert_array_equal(model.predict(2.0, 40.0), model.predict(2.0, 10.0))
    none = fit_dark_model(_darks(bias, current, t, temp, 6.4), t, None)
    assert none.kind == "exposure"
    assert "no dark temperatures" in none.reason


def test_one_exposure_and_temperature_falls_back_to_the_mean(rng: np.random.Generator) -> None:
    bias, current = _truth(rng)
    darks = _darks(bias, current, np.ones(3), np.full(3, 25.0), 6.4) + rng.standard_normal((3, *SHAPE))
    model = fit_dark_model(darks, 1.0, np.full(3, 25.0))
    assert model.kind == "mean"
    assert "plain mean dark" in model.reason
    np.testing.assert_allclose(model.predict(1.0, 25.0), darks.mean(axis=0), rtol=1e-6)
    np.testing.assert_array_equal(model.predict(1.0, 25.0), model.predict(7.0, 35.0))
    np.testing.assert_array_equal(model.current_counts_per_ms, 0.0)
    resid = np.sqrt(np.mean((darks - darks.mean(axis=0)) ** 2))
    assert model.residual_rms_counts == pytest.approx(resid, rel=1e-6)


def test_save_load_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    bias, current = _truth(rng)
    t, temp = _conditions()
    model = fit_dark_model(_darks(bias, current, t, temp, 6.4), t, temp)
    path = model.save(tmp_path / "dark")
    assert path.suffix == ".npz"
    again = DarkModel.load(path)
    assert again.kind == model.kind
    assert again.reason == model.reason
    assert again.doubling_c == model.doubling_c
    assert again.bias_counts.tobytes() == model.bias_counts.tobytes()
    assert again.current_counts_per_ms.tobytes() == model.current_counts_per_ms.tobytes()
    mean = DarkModel.load(fit_dark_model(np.ones((2, *SHAPE)), 1.0).save(tmp_path / "mean.npz"))
    assert mean.doubling_c == float("inf")
    assert np.isnan(mean.reference_temperature_c)  # no temperatures: none is claimed
    with np.load(path, allow_pickle=False) as data:  # plain arrays
        assert set(data.files) == {"bias_counts", "current_counts_per_ms", "meta"}


def test_load_errors(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="no such dark-model file"):
        DarkModel.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ModelFileError, match="cannot read dark-model file"):
        DarkModel.load(bad)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, cube=np.zeros(3))
    with pytest.raises(ModelFileError, match="missing entries"):
        DarkModel.load(foreign)
    model = fit_dark_model(np.ones((2, *SHAPE)), 1.0)
    path = model.save(tmp_path / "m.npz")
    truncated = tmp_path / "t.npz"
    truncated.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ModelFileError, match="cannot read"):
        DarkModel.load(truncated)
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"][()]))
    np.savez(tmp_path / "v.npz", **{**arrays, "meta": np.array(json.dumps({**meta, "version": 99}))})
    with pytest.raises(ModelFileError, match="version 99"):
        DarkModel.load(tmp_path / "v.npz")
    np.savez(tmp_path / "o.npz", **{**arrays, "meta": np.array(json.dumps({"format": "other"}))})
    with pytest.raises(ModelFileError, match="not hyperdrive dark-model metadata"):
        DarkModel.load(tmp_path / "o.npz")


def test_input_errors(rng: np.random.Generator) -> None:
    darks = np.ones((3, *SHAPE))
    with pytest.raises(InputError, match="stack"):
        fit_dark_model(np.ones(SHAPE), 1.0)
    with pytest.raises(InputError, match="finite"):
        fit_dark_model(np.full((3, *SHAPE), np.nan), 1.0)
    with pytest.raises(InputError, match="integration_time_ms"):
        fit_dark_model(darks, [1.0, 2.0])
    with pytest.raises(InputError, match="integration_time_ms"):
        fit_dark_model(darks, 0.0)
    with pytest.raises(InputError, match="temperature_c"):
        fit_dark_model(darks, 1.0, [20.0, np.nan, 21.0])
    model = fit_dark_model(darks, 1.0)
    with pytest.raises(InputError, match="integration_time_ms"):
        model.predict(-1.0)
    with pytest.raises(InputError, match="temperature_c"):
        model.predict(1.0, float("inf"))
    with pytest.raises(InputError, match="kind"):
        DarkModel(np.ones(SHAPE), np.ones(SHAPE), 6.0, 25.0, "linear", "", 0.0, 1)


def test_doubling_search_bounds_cover_the_detectors() -> None:
    lo, hi = DOUBLING_RANGE_C
    assert lo < 6.4 < 8.4 < hi  # InGaAs and Si (hyperdrive.simulation.camera_physics)


def test_store_without_dark_metadata_falls_back_to_the_mean(tmp_path: Path, rng: np.random.Generator) -> None:
    """An older store: darks at the campaign's own time, no temperature → the plain mean, with its reason."""
    darks = rng.integers(500, 520, (3, *SHAPE)).astype(np.uint16)
    writer = CampaignWriter(
        tmp_path / "old.zarr",
        camera_dark_counts=darks,
        spectrometer_dark_counts=np.zeros((1, 4), np.float32),
        band_wavelength_nm=[1100.0, 1200.0, 1300.0],
        spectrometer_wavelength_nm=[1000.0, 1100.0, 1200.0, 1300.0],
        attrs={"camera": "swir", "spectrometer": "nir", "camera_saturation_count": 8191,
               "spectrometer_saturation_count": 65535},
    )  # fmt: skip
    with writer:
        writer.append(
            camera_counts=np.zeros((1, *SHAPE), np.uint16),
            spectrometer_counts=np.zeros((1, 4), np.float32),
            camera_integration_time_ms=1.0,
            spectrometer_integration_time_ms=50.0,
            time_ns=np.array([0]),
        )
    model = dark_model_from_campaign(open_campaign(tmp_path / "old.zarr"))
    assert model.kind == "mean"
    assert "no temperatures" in model.reason
    np.testing.assert_allclose(model.predict(1.0), darks.mean(axis=0), rtol=1e-6)


@pytest.mark.extra("sim")
def test_simulated_campaign_darks_give_the_unit_dark(tmp_path: Path) -> None:
    """The fitted model predicts the simulator's dark at any temperature; the minimum dark does not."""
    store = simulate_campaign(tmp_path / "c.zarr", camera="swir", preset="tiny", seed=1, show_progress=False)
    campaign = open_campaign(store)
    model = dark_model_from_campaign(campaign)
    assert model.kind == "temperature"
    sim = CameraSimulator(load_camera("swir"), binning=8)
    assert model.doubling_c == pytest.approx(sim.physics.dark_doubling_c, abs=0.5)
    minimum = campaign.load_small("camera_dark_counts").min(axis=0).astype(np.float32)
    for temp in (22.0, 28.0, 34.0):
        truth = sim.expected_dark(1.0, temp)
        assert np.abs(model.predict(1.0, temp) - truth).mean() < CAMPAIGN_PREDICT_MAE_COUNTS
        if temp > 28.0:
            assert np.abs(minimum - truth).mean() > 5 * CAMPAIGN_PREDICT_MAE_COUNTS
