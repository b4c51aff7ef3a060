"""TrainingData, MLR (vs scikit-learn), low-rank, registry and train_white_model."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from sklearn.linear_model import LinearRegression

from conftest import SKLEARN_ATOL, SKLEARN_RTOL
from hyperdrive.calibration.augment import AugmentConfig
from hyperdrive.calibration.models import WHITE_MODELS, Preprocessing, train_white_model
from hyperdrive.calibration.models.lowrank import LowRankWhiteModel
from hyperdrive.calibration.models.mlr import MLRWhiteModel, mlr_sufficient_statistics, solve_mlr
from hyperdrive.calibration.models.registry import UnknownModelError
from hyperdrive.calibration.training import TrainingData
from hyperdrive.errors import ConfigurationError, InputError
from test_calibration_support import D_I, make_campaign


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory):
    return make_campaign(tmp_path_factory.mktemp("models") / "c.zarr", n_samples=60, vary_times=True)


@pytest.fixture(scope="module")
def pre(campaign) -> Preprocessing:
    return Preprocessing.from_campaign(campaign)


def _stack(data: TrainingData, subset: str, **kw) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = zip(*data.sample_blocks(subset, **kw), strict=True)
    return np.concatenate(xs), np.concatenate(ys)


def test_training_targets_are_normalized_and_time_scaled(campaign, pre) -> None:
    data = TrainingData(campaign, pre, split="none", augment=False)
    x, y = _stack(data, "train", block=7)
    counts = np.asarray(campaign.dataset["camera_counts"].values, dtype=np.float64)
    t = campaign.load_small("camera_integration_time_ms")
    expected = counts / D_I * (pre.camera_base_integration_time_ms / t)[:, None, None, None]
    np.testing.assert_allclose(y, expected, rtol=1e-6)
    np.testing.assert_array_equal(x, data.features("train"))


@pytest.mark.parametrize("block_rows", [64, 5])  # one block per tile, and tiles built 5 rows at a time
def test_training_augmentation_and_tiles_agree(campaign, pre, block_rows: int, monkeypatch) -> None:
    monkeypatch.setattr("hyperdrive.calibration.training.TILE_BLOCK_ROWS", block_rows)
    data = TrainingData(campaign, pre, split="random", augment=True, seed=5)
    assert data.n_samples("train") == 3 * data.indices("train").size
    x, y = _stack(data, "train", block=9)
    np.testing.assert_array_equal(x, data.features("train"))
    plain = TrainingData(campaign, pre, split="random", augment=False, seed=5)
    _, y0 = _stack(plain, "train")
    factor = data._plan.output_factor[:, None, None, :]
    np.testing.assert_allclose(y, np.maximum(np.repeat(y0, 3, axis=0) * factor, 0), rtol=1e-6)
    assembled = np.zeros_like(y)
    for rs, cs, xt, yt in data.pixel_tiles("train", 5, 7):
        np.testing.assert_array_equal(xt, x)
        assembled[:, rs, cs] = yt
    np.testing.assert_array_equal(assembled, y)
    xv, _ = _stack(data, "val")
    assert xv.shape[0] == data.indices("val").size  # validation is never augmented


def test_training_data_errors(campaign, pre) -> None:
    data = TrainingData(campaign, pre, split="random")
    with pytest.raises(InputError, match="unknown subset"):
        data.features("holdout")
    with pytest.raises(InputError, match="block"):
        next(data.sample_blocks("train", 0))
    with pytest.raises(InputError, match="tile size"):
        next(data.pixel_tiles("train", 0, 4))


def test_mlr_equals_sklearn_per_pixel(campaign) -> None:
    model = train_white_model(campaign, "mlr", split="none", augment=False, show_progress=False)
    data = TrainingData(campaign, model.preprocessing, split="none", augment=False)
    x, y = _stack(data, "train")
    flat = y.reshape(len(y), -1)
    reference = np.column_stack([LinearRegression().fit(x, flat[:, j]).predict(x) for j in range(flat.shape[1])])
    pred = model.predict_features(x).reshape(len(y), -1)
    np.testing.assert_allclose(pred, reference, rtol=SKLEARN_RTOL, atol=SKLEARN_ATOL)
    assert model.size_bytes_per_pixel() == (6 + 1) * 6 * 4


def test_mlr_tilewise_fit_is_bit_identical(campaign, pre) -> None:
    data = TrainingData(campaign, pre, split="random", augment=True, seed=1)
    stats = mlr_sufficient_statistics(data, block=8)
    whole, _ = solve_mlr(stats.xtx, stats.xty)
    tiles = []
    for rs, cs in [(slice(0, 5), slice(0, 9)), (slice(0, 5), slice(9, 16)), (slice(5, 12), slice(0, 16))]:
        part = mlr_sufficient_statistics(data, rows=rs, cols=cs, block=8)
        np.testing.assert_array_equal(part.xtx, stats.xtx)
        w, _ = solve_mlr(part.xtx, part.xty)
        np.testing.assert_array_equal(w, whole[:, rs, cs])
        tiles.append((rs, cs, w))
    assembled = MLRWhiteModel.from_tiles(pre, tiles)
    fitted = MLRWhiteModel.fit(data, config={"block": 8}, show_progress=False)
    np.testing.assert_array_equal(assembled.weights, fitted.weights)
    with pytest.raises(InputError, match="exactly once"):
        MLRWhiteModel.from_tiles(pre, tiles[:2])
    with pytest.raises(InputError, match="contiguous"):
        mlr_sufficient_statistics(data, rows=slice(0, 6, 2))


def test_solve_mlr_rank_deficient_and_errors(rng: np.random.Generator) -> None:
    x = rng.normal(size=(30, 2))
    x = np.column_stack([x, x[:, 0] + x[:, 1], np.zeros(30)])  # collinear and constant features
    y = 1.0 + x[:, :1] @ [[2.0]] - 0.5 * x[:, 1:2]
    xa = np.column_stack([np.ones(30), x])
    w, deficient = solve_mlr(xa.T @ xa, xa.T @ y)
    assert deficient
    assert np.all(np.isfinite(w))
    assert w[4, 0] == 0.0
    np.testing.assert_allclose(xa @ w, y, rtol=1e-5, atol=1e-5)
    with pytest.raises(InputError, match="no samples"):
        solve_mlr(np.zeros((2, 2)), np.zeros((2, 1)))
    with pytest.raises(InputError, match=r"\(p\+1, p\+1\)"):
        solve_mlr(np.zeros((2, 3)), np.zeros((2, 1)))


def test_lowrank_beats_augmented_mlr_and_is_smaller(campaign) -> None:
    low = train_white_model(campaign, "lowrank", show_progress=False, seed=2)
    # the paper's MLR: independent input/output scales and band zeroing
    mlr = train_white_model(campaign, "mlr", show_progress=False, seed=2, augment=AugmentConfig(mode="paper"))
    data = TrainingData(campaign, low.preprocessing, split="random", seed=2, augment=False)
    x, y = _stack(data, "test")
    mse_low = np.mean((low.predict_features(x) - y) ** 2)
    mse_mlr = np.mean((mlr.predict_features(x) - y) ** 2)
    assert isinstance(low, LowRankWhiteModel)
    assert 1 <= low.rank <= 16
    assert mse_low <= mse_mlr
    assert low.size_bytes_per_pixel() < mlr.size_bytes_per_pixel()
    # exact low-rank data (noise-free linear map of a 2-D latent): recovered with rank ≤ 3
    mean_curve = low.metrics["val_mse_by_rank"]
    assert mean_curve[low.rank] <= mean_curve[0]


def test_lowrank_recovers_exact_subspace(tmp_path: Path) -> None:
    c = make_campaign(tmp_path / "c.zarr", n_samples=40, noise=0.0, bands=4, rows=6, cols=8)
    model = train_white_model(c, "lowrank", split="none", augment=False, show_progress=False)
    data = TrainingData(c, model.preprocessing, split="none", augment=False)
    x, y = _stack(data, "train")
    assert model.rank <= 4
    np.testing.assert_allclose(model.predict_features(x), y, atol=2e-3)  # quantization of counts / 4095


def test_predict_validates_and_matches_features(campaign) -> None:
    model = train_white_model(campaign, "mlr", show_progress=False)
    spec = campaign.load_small("spectrometer_counts")[0]
    t = float(campaign.load_small("spectrometer_integration_time_ms")[0])
    white = model.predict(spec, t)
    assert white.shape == model.cube_shape
    assert white.dtype == np.float32
    np.testing.assert_array_equal(white, model.predict_features(model.preprocessing.features(spec[None], [t]))[0])
    with pytest.raises(InputError, match="shape"):
        model.predict(spec[:-1], t)
    with pytest.raises(InputError, match="NaN"):
        model.predict(np.where(np.arange(spec.size) == 0, np.nan, spec), t)
    with pytest.raises(InputError, match="negative"):
        model.predict(-spec, t)
    with pytest.raises(InputError, match="> 0 ms"):
        model.predict(spec, 0.0)
    for tiny in (1e-40, 1e-45, 5e-324):  # t_base / t beyond float32: the white would be inf/NaN
        with pytest.raises(InputError, match="too small"):
            model.predict(spec, tiny)
    with pytest.raises(InputError, match="a number"):
        model.predict(spec, None)  # type: ignore[arg-type]
    # a white beyond float32 (features × coefficients overflow) is refused, not returned as inf
    model.predict_features = lambda x: np.full((len(x), *model.cube_shape), np.inf, np.float32)  # type: ignore[method-assign]
    with pytest.raises(InputError, match=r"white reference .* is not finite"):
        model.predict(spec, t)


def test_model_reflectance_shorthand_uses_model_references(campaign) -> None:
    from hyperdrive.calibration.reflectance import reflectance

    model = train_white_model(campaign, "mlr", show_progress=False)
    pp = model.preprocessing
    spec = campaign.load_small("spectrometer_counts")[0]
    white = model.predict(spec, float(campaign.load_small("spectrometer_integration_time_ms")[0]))
    base = float(pp.camera_base_integration_time_ms)
    dark = pp.camera_dark_norm * np.float32(pp.camera_saturation_count)
    # a cube that is the white itself at the base time has the white target's certified reflectance
    raw_white = white * np.float32(pp.camera_saturation_count)
    assert pp.white_reflectance is not None
    np.testing.assert_allclose(model.reflectance(raw_white, white), 0.99, atol=1e-4)
    np.testing.assert_allclose(pp.white_reflectance, 0.99)
    raw = np.asarray(campaign.dataset["camera_counts"][1].values, dtype=np.float32)
    for option in ("paper", "fixed"):
        got, mask = model.reflectance(raw, white, integration_time_ms=2 * base, dark_scaling=option, return_mask=True)
        want = reflectance(
            raw,
            dark,
            white,
            saturation_count=pp.camera_saturation_count,
            integration_time_ms=2 * base,
            base_integration_time_ms=base,
            dark_scaling=option,
            white_reflectance=pp.white_reflectance,
        )
        np.testing.assert_array_equal(got, want)
        assert mask.shape == raw.shape
    with pytest.raises(InputError, match="white must have"):
        model.reflectance(raw, white[:-1])


def test_train_records_split_and_is_seeded(campaign) -> None:
    a = train_white_model(campaign, "mlr", seed=4, show_progress=False)
    b = train_white_model(campaign, "mlr", seed=4, show_progress=False)
    np.testing.assert_array_equal(a.weights, b.weights)
    assert a.config["split"]["kind"] == "random"
    assert a.config["split"]["seed"] == 4
    assert len(a.config["split"]["test"]) == 6
    assert a.config["augment"]["enabled"] is True
    assert a.config["n_campaign_samples"] == 60


def test_registry_and_train_errors(campaign) -> None:
    assert {"mlr", "lowrank", "mlp"} <= set(WHITE_MODELS)
    assert WHITE_MODELS["mlr"] is MLRWhiteModel
    with pytest.raises(UnknownModelError, match="unknown white model 'svm'"):
        WHITE_MODELS["svm"]
    assert WHITE_MODELS.get("svm") is None
    with pytest.raises(ConfigurationError, match="unknown device"):
        train_white_model(campaign, "mlr", device="tpu")
    with pytest.raises(ConfigurationError, match="unknown white model"):
        train_white_model(campaign, "svm")
    # a misspelt option is refused before any work, naming what the method accepts
    with pytest.raises(ConfigurationError, match=r"unknown mlp option\(s\) max_epoch; mlp accepts: .*max_epochs"):
        train_white_model(campaign, "mlp", max_epoch=3)
    with pytest.raises(ConfigurationError, match=r"unknown mlr option\(s\) max_rank; mlr accepts: block"):
        train_white_model(campaign, "mlr", max_rank=4)
    assert "max_rank" in WHITE_MODELS["lowrank"].options
    assert "seed" not in WHITE_MODELS["mlp"].options  # seed and device are train_white_model's own parameters


def test_importing_mlr_does_not_import_torch() -> None:
    code = (
        "import sys; from hyperdrive.calibration.models import WHITE_MODELS, train_white_model; "
        "WHITE_MODELS['mlr']; WHITE_MODELS['lowrank']; print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_mlr_statistics_are_the_same_whatever_rows_of_coefficients_are_formed_at_a_time(
    campaign, pre, monkeypatch
) -> None:
    data = TrainingData(campaign, pre, split="random", augment=True, seed=3)
    whole = mlr_sufficient_statistics(data, "train")  # every coefficient row in one block
    monkeypatch.setattr("hyperdrive.calibration.models.mlr._COEF_BLOCK_ROWS", 5)
    blocked = mlr_sufficient_statistics(data, "train", block=4)
    np.testing.assert_array_equal(blocked.xtx, whole.xtx)
    np.testing.assert_array_equal(blocked.xty, whole.xty)
