"""The physical white model (gain × response-weighted irradiance + shape residual) and response features."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tests.test_calibration_support import D_I, make_campaign

from hyperdrive.calibration.models import WHITE_MODELS, load_white_model, train_white_model
from hyperdrive.calibration.models.physical import PhysicalWhiteModel
from hyperdrive.calibration.preprocessing import FEATURE_KINDS
from hyperdrive.calibration.split import leave_day_out, sample_days
from hyperdrive.calibration.wavelengths import certified_reflectance, response_weights
from hyperdrive.errors import InputError
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.spectrometer import load_spectrometer

#: gain recovered from a noisy synthetic campaign (2 counts of noise on ~1000-count whites)
GAIN_RTOL = 0.02


def test_physical_is_registered_and_uses_response_features_by_default() -> None:
    assert "physical" in WHITE_MODELS
    assert WHITE_MODELS["physical"].default_features == "response"
    assert FEATURE_KINDS == ("nearest", "response")


def test_gain_recovered_from_a_linear_campaign(tmp_path: Path) -> None:
    c = make_campaign(tmp_path / "c.zarr", mix_noise=0.0, n_samples=60)
    model = train_white_model(c, "physical", features="nearest", n_shape=0, split="none", show_progress=False)
    assert isinstance(model, PhysicalWhiteModel)
    truth = c.load_small("truth_pixel_gain")
    # white = gain · 0.5 · D_I · x + dark  →  (W − d) = 0.5 · gain · x in normalized counts
    np.testing.assert_allclose(model.gain, 0.5 * truth, rtol=GAIN_RTOL)
    assert model.beta.shape[0] == 0


def test_shape_residual_only_kept_when_it_helps_validation(tmp_path: Path) -> None:
    c = make_campaign(tmp_path / "c.zarr", mix_noise=0.0, n_samples=60)
    model = train_white_model(c, "physical", features="nearest", split="by-day", show_progress=False)
    assert model.metrics["n_shape"] == 3
    if model.metrics["ridge_alpha"] is None:  # the residual did not help: exactly the gain model
        assert np.all(model.beta == 0)
    else:
        assert min(model.metrics["val_rel_mse_by_alpha"]) < 1.0
    # a campaign with a cross-band mix is not a pure gain: shape features carry the residual
    mixed = make_campaign(tmp_path / "m.zarr", mix_noise=0.3, n_samples=60)
    m2 = train_white_model(mixed, "physical", features="nearest", split="random", show_progress=False)
    assert m2.metrics["ridge_alpha"] is not None
    assert min(m2.metrics["val_rel_mse_by_alpha"]) < 0.9


def test_save_load_round_trip(tmp_path: Path) -> None:
    c = make_campaign(tmp_path / "c.zarr", n_samples=40)
    model = train_white_model(c, "physical", features="nearest", show_progress=False)
    again = load_white_model(model.save(tmp_path / "p.npz"))
    x = model.preprocessing.features(
        c.load_small("spectrometer_counts")[:3], c.load_small("spectrometer_integration_time_ms")[:3]
    )
    np.testing.assert_array_equal(again.predict_features(x), model.predict_features(x))
    np.testing.assert_allclose(again.preprocessing.white_reflectance, 0.99)


def test_response_weights_cover_out_of_band_lobes() -> None:
    cam, spec = load_camera("swir"), load_spectrometer("nir")
    w = response_weights(cam, spec.wavelength_nm, spectrometer_qe=spec.quantum_efficiency(spec.wavelength_nm))
    assert w.shape == (9, 128)
    assert np.all(w >= 0)
    far = np.abs(spec.wavelength_nm[None, :] - cam.wavelength_nm[:, None]) > 30.0
    assert ((w * far).sum(axis=1) / w.sum(axis=1)).max() > 0.3  # most of some bands' signal is far away
    # constant irradiance → feature equals the nearest pixel's reading
    qe = spec.quantum_efficiency(spec.wavelength_nm)
    flat = qe * spec.wavelength_nm
    nearest = np.argmin(np.abs(spec.wavelength_nm[None, :] - cam.wavelength_nm[:, None]), axis=1)
    np.testing.assert_allclose(w @ flat, flat[nearest], rtol=1e-5)
    with pytest.raises(InputError, match="spectrometer_qe"):
        response_weights(cam, spec.wavelength_nm, spectrometer_qe=np.ones(3))


def test_certified_reflectance_file(tmp_path: Path) -> None:
    f = tmp_path / "cert.csv"
    f.write_text("wavelength_nm,reflectance\n400,99.0\n1000,98.0\n1800,96.0\n")
    rho = certified_reflectance(f, [700.0, 1400.0])
    np.testing.assert_allclose(rho, [0.985, 0.97])
    with pytest.raises(InputError, match="covers"):
        certified_reflectance(f, [2000.0])
    f.write_text("wavelength_nm,reflectance\n400,x\n")
    with pytest.raises(InputError, match="certificate"):
        certified_reflectance(f, [700.0])


def test_reflectance_applies_certified_white(tmp_path: Path) -> None:
    c = make_campaign(tmp_path / "c.zarr", n_samples=40)
    m99 = train_white_model(c, "mlr", show_progress=False)
    m1 = train_white_model(c, "mlr", show_progress=False, white_reflectance=None)
    spec = c.load_small("spectrometer_counts")[0]
    raw = c.load_small("camera_counts")[5].astype(np.float32)
    w = m99.predict(spec, 0.5)
    r99, r1 = m99.reflectance(raw, w), m1.reflectance(raw, m1.predict(spec, 0.5))
    np.testing.assert_allclose(r99, 0.99 * r1, rtol=1e-5)
    assert D_I > 0


def test_leave_day_out_split() -> None:
    t = np.arange(5)[:, None] * 86_400 * 10**9 + np.arange(4)[None, :] * 3600 * 10**9 + 10**18
    t = t.ravel()
    days = np.unique(sample_days(t))
    s = leave_day_out(t, int(days[2]), seed=1)
    assert s.kind == "leave-day-out"
    assert set(sample_days(t[s.test])) == {days[2]}
    assert len(set(sample_days(t[s.val]))) == 1
    assert not set(s.train) & (set(s.val) | set(s.test))
    assert s.train.size + s.val.size + s.test.size == t.size
    with pytest.raises(InputError, match="hold no sample"):
        leave_day_out(t, 1)
    both = leave_day_out(t, [int(days[0]), int(days[4])], seed=0)
    assert set(sample_days(t[both.test])) == {days[0], days[4]}


@pytest.fixture(scope="module")
def sim_swir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hyperdrive.simulation.campaign import simulate_campaign

    return simulate_campaign(
        tmp_path_factory.mktemp("dk") / "s.zarr", camera="swir", preset="tiny", show_progress=False
    )


@pytest.mark.extra("sim")
def test_dark_models_follow_exposure_and_temperature(sim_swir: Path) -> None:
    from hyperdrive.io.campaign import open_campaign
    from hyperdrive.sensors.camera import load_camera
    from hyperdrive.simulation.sensors import CameraSimulator

    c = open_campaign(sim_swir)
    model = train_white_model(c, "physical", show_progress=False)
    pp = model.preprocessing
    assert pp.camera_dark is not None
    assert pp.camera_dark.kind == "temperature"
    assert pp.spectrometer_dark is not None
    assert pp.spectrometer_dark.kind == "temperature"
    assert pp.reference_temperature_c is not None
    spec = c.load_small("spectrometer_counts")[10]
    warm, cool = pp.features(spec[None], [50.0], [38.0]), pp.features(spec[None], [50.0], [18.0])
    assert np.all(warm <= cool)  # a warmer spectrometer's larger dark is subtracted
    assert np.any(warm < cool)
    # a capped frame at any exposure and temperature calibrates to ~0: the frame's own dark is removed
    sim = CameraSimulator(load_camera("swir"), binning=8, unit_seed=0)
    for t_ms, temp in ((1.0, 24.0), (4.0, 33.0)):
        dark = sim.expected_dark(t_ms, temp)
        r = model.reflectance(dark, model.predict(spec, 50.0, temp), integration_time_ms=t_ms, temperature_c=temp)
        assert abs(float(np.nanmedian(r))) < 0.01
    # the paper's minimum dark instead
    paper = train_white_model(c, "physical", dark="min", show_progress=False)
    assert paper.preprocessing.camera_dark is None
    assert paper.preprocessing.spectrometer_dark is None
    again = load_white_model(model.save(sim_swir.parent / "m.npz"))
    np.testing.assert_array_equal(again.predict(spec, 50.0, 30.0), model.predict(spec, 50.0, 30.0))
    with pytest.raises(InputError, match="unknown dark"):
        train_white_model(c, "physical", dark="guess", show_progress=False)


@pytest.mark.extra("sim")
def test_cli_train_options(sim_swir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from hyperdrive.cli import run

    out = tmp_path / "p.npz"
    args = ["train", str(sim_swir), "--method", "physical", "--out", str(out), "--dark", "min"]
    assert run([*args, "--white-reflectance", "0.98", "--augment-mode", "paper"]) == 0
    m = load_white_model(out)
    np.testing.assert_allclose(m.preprocessing.white_reflectance, 0.98)
    assert m.preprocessing.camera_dark is None
    assert m.preprocessing.feature_kind == "response"
    assert run([*args, "--white-reflectance", "none", "--features", "nearest"]) == 0
    assert load_white_model(out).preprocessing.white_reflectance is None
    assert run([*args, "--white-reflectance", "abc"]) == 2
    assert run([*args, "--features", "best"]) == 2
    assert run([*args, "--augment-mode", "wild"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.count("hyperdrive: error:") == 3


@pytest.mark.extra("sim", "dask")
def test_streaming_and_dask_use_the_frame_dark(sim_swir: Path, tmp_path: Path) -> None:
    from hyperdrive.calibration.attitude import level_for_model
    from hyperdrive.calibration.white_cache import WhiteCache
    from hyperdrive.io.campaign import open_campaign
    from hyperdrive.pipeline.streaming.calibrator import Calibrator

    c = open_campaign(sim_swir)
    model = train_white_model(c, "physical", show_progress=False)
    spec = np.asarray(c.load_small("spectrometer_counts")[12], dtype=np.float64)
    raw = np.asarray(c.load_small("camera_counts")[30], dtype=np.float32)
    for t_ms, temp in ((1.0, 24.0), (4.0, 33.0)):
        # streaming brings the reading (level, at 0 ns) to the whole sky with the model's tile correction
        level = level_for_model(model, spec, 50.0, None, temp, time_ns=0)
        want = model.reflectance(raw, model.predict(level, 50.0, temp), integration_time_ms=t_ms, temperature_c=temp)
        cal = Calibrator(swir_model=model, indices=())
        cal.push_spectrum("nir", spec, 0, 50.0, temperature_c=temp)
        cal.push_frame("swir", raw, 0, t_ms, temperature_c=temp)
        (res,) = cal.flush()
        np.testing.assert_allclose(res.reflectance["swir"], want, rtol=1e-5, atol=1e-6)
        whites = WhiteCache(model, camera="swir")  # the per-chunk path of calibrate-distributed
        whites.update(level, 50.0, temperature_c=temp)
        np.testing.assert_allclose(whites.reflectance(raw, t_ms, temperature_c=temp), want, rtol=1e-5, atol=1e-6)
    with pytest.raises(InputError, match="temperature_c"):
        Calibrator(swir_model=model, indices=()).push_frame("swir", raw, 0, 1.0, temperature_c=float("nan"))
