"""Tests of hyperdrive.terrain.moisture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hyperdrive.errors import ConfigurationError, InputError, ModelFileError
from hyperdrive.terrain.moisture import (
    MoistureModel,
    SoilMoistureModels,
    band_pair_search,
    fit_class_thresholds,
    fit_moisture_model,
    load_moisture_models,
)

WL = np.array([700.0, 900.0, 1122.0, 1200.0, 1300.0, 1466.0, 1657.0])
BASE = np.array([0.30, 0.35, 0.40, 0.40, 0.42, 0.40, 0.38])
#: fractional reflectance loss per % moisture (water absorption grows with wavelength here)
LOSS = np.array([0.002, 0.003, 0.004, 0.006, 0.008, 0.012, 0.01])


def _box(rng: np.random.Generator, moisture: float, n: int) -> np.ndarray:
    albedo = rng.uniform(0.7, 1.3, size=(n, 1))  # shadows/albedo: the index must not care
    return BASE * (1 - LOSS * moisture) * albedo * (1 + 0.003 * rng.standard_normal((n, WL.size)))


def _brute_force(wet: np.ndarray, dry: np.ndarray, pairing: str) -> np.ndarray:
    b = wet.shape[1]
    out = np.full((b, b), np.nan)
    n = min(len(wet), len(dry))
    levels = (np.arange(n) + 0.5) / n
    for i in range(b):
        for j in range(b):
            if i == j:
                continue
            iw = (wet[:, i] - wet[:, j]) / (wet[:, i] + wet[:, j])
            idry = (dry[:, i] - dry[:, j]) / (dry[:, i] + dry[:, j])
            if pairing == "paired":
                out[i, j] = np.linalg.norm(iw - idry) / np.sqrt(len(iw))
            elif pairing == "quantile":
                out[i, j] = np.linalg.norm(np.quantile(iw, levels) - np.quantile(idry, levels)) / np.sqrt(n)
            else:
                out[i, j] = abs(iw.mean() - idry.mean())
    return out


@pytest.mark.parametrize("pairing", ["quantile", "paired", "mean"])
def test_band_pair_search_matches_brute_force(pairing: str, rng: np.random.Generator) -> None:
    wet = _box(rng, 45.0, 60)
    dry = _box(rng, 0.0, 60 if pairing == "paired" else 45)
    res = band_pair_search(wet, dry, WL, pairing=pairing)
    ref = _brute_force(wet, dry, pairing)
    np.testing.assert_allclose(res.scores, ref, rtol=1e-10, equal_nan=True)
    i, j = np.unravel_index(np.nanargmax(ref), ref.shape)
    assert {res.band_a, res.band_b} == {int(i), int(j)}
    assert res.score == pytest.approx(np.nanmax(ref))
    # oriented so that the index increases with moisture
    nd = lambda p: np.mean((p[:, res.band_a] - p[:, res.band_b]) / (p[:, res.band_a] + p[:, res.band_b]))  # noqa: E731
    assert nd(wet) > nd(dry)
    assert res.band_a_nm == WL[res.band_a]


def test_band_pair_search_errors(rng: np.random.Generator) -> None:
    wet, dry = _box(rng, 40, 5), _box(rng, 0, 6)
    with pytest.raises(InputError, match="equal wet and dry set sizes"):
        band_pair_search(wet, dry, WL, pairing="paired")
    with pytest.raises(ConfigurationError, match="unknown pairing"):
        band_pair_search(wet, dry, WL, pairing="median")
    with pytest.raises(InputError, match="NaN or inf"):
        band_pair_search(wet * np.nan, dry, WL)
    with pytest.raises(InputError, match="expected 7"):
        band_pair_search(wet[:, :3], dry, WL)
    with pytest.raises(InputError, match="at least one pixel"):
        band_pair_search(np.zeros((0, 7)), dry, WL)


def test_regression_and_classes(rng: np.random.Generator, tmp_path: Path) -> None:
    moistures = [0.0, 3.0, 12.0, 18.0, 25.0, 30.0, 38.0, 44.0, 48.1]
    labels = ["dry", "dry", "moist", "moist", "moist", "moist", "saturated", "saturated", "saturated"]
    boxes = [(_box(rng, m, 300), m) for m in moistures]
    model, search = fit_moisture_model(boxes, WL, class_labels=labels)
    assert search is not None
    assert model.r2 > 0.95
    assert model.rmse_pct < 4.0
    assert len(model.residuals_pct) == model.n_samples == 9 * 300
    assert np.mean(model.residuals_pct) == pytest.approx(0.0, abs=1e-6)
    t_dry, t_sat = model.class_thresholds_pct
    assert 3.0 < t_dry < 12.0
    assert 30.0 < t_sat < 38.0
    # held-out boxes
    test = np.concatenate([_box(rng, m, 50) for m in (1.0, 20.0, 46.0)])
    pred = model.predict(test, WL)
    np.testing.assert_allclose(pred.reshape(3, 50).mean(axis=1), [1.0, 20.0, 46.0], atol=4.0)
    classes = model.classify(pred).reshape(3, 50)
    assert (classes == np.array([[0], [1], [2]])).mean() > 0.9
    assert model.classify([np.nan])[0] == -1
    # fixed band pair (the paper's SMC) and per-soil models saved as JSON
    smc, none = fit_moisture_model(boxes, WL, band_pair_nm=(1300, 1119), soil="sand")
    assert none is None
    assert (smc.band_a_nm, smc.band_b_nm) == (1300.0, 1122.0)
    models = SoilMoistureModels({"sand": model, "sand-smc": smc})
    path = tmp_path / "moisture.json"
    models.save(path)
    back = load_moisture_models(path)
    assert back.models["sand"] == model
    assert back["sand-smc"].slope == smc.slope
    cube = test.reshape(3, 50, WL.size)
    labels_map = np.zeros((3, 50), int)
    labels_map[2] = 7
    out = back.predict(cube, WL, labels_map, {0: "sand", 7: "clay"})
    np.testing.assert_allclose(out[:2], pred.reshape(3, 50)[:2], rtol=1e-6)
    assert np.isnan(out[2]).all()
    with pytest.raises(ConfigurationError, match="no moisture model for soil 'clay'"):
        back["clay"]


def test_fit_class_thresholds_by_hand() -> None:
    t = fit_class_thresholds([0, 1, 2, 10, 11, 20, 21], ["dry"] * 3 + ["moist"] * 2 + ["saturated"] * 2)
    assert t == (6.0, 15.5)
    with pytest.raises(InputError, match="unknown class labels"):
        fit_class_thresholds([0, 1], ["dry", "wet"])
    with pytest.raises(InputError, match="both need labelled samples"):
        fit_class_thresholds([0, 1], ["dry", "dry"])
    with pytest.raises(InputError, match="one entry per value"):
        fit_class_thresholds([0, 1], ["dry"])


def test_model_errors(rng: np.random.Generator, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="at least two boxes"):
        fit_moisture_model([(_box(rng, 0, 5), 0.0)], WL)
    with pytest.raises(InputError, match="same moisture"):
        fit_moisture_model([(_box(rng, 0, 5), 1.0), (_box(rng, 0, 5), 1.0)], WL)
    with pytest.raises(InputError, match="one label per box"):
        fit_moisture_model([(_box(rng, 0, 5), 0.0), (_box(rng, 40, 5), 40.0)], WL, class_labels=["dry"])
    plain = MoistureModel(1300.0, 1122.0, 100.0, 0.0, 1.0, 0.0, 2)
    with pytest.raises(ConfigurationError, match="no fitted class thresholds"):
        plain.classify([1.0])
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ModelFileError, match=r"bad\.json: not a JSON"):
        load_moisture_models(bad)
    bad.write_text('{"format": "other"}')
    with pytest.raises(ModelFileError, match="format tag"):
        load_moisture_models(bad)
    bad.write_text('{"format": "hyperdrive-soil-moisture", "version": 99, "models": {}}')
    with pytest.raises(ModelFileError, match="newer"):
        load_moisture_models(bad)
    bad.write_text('{"format": "hyperdrive-soil-moisture", "version": 1, "models": {"a": {"slope": 1}}}')
    with pytest.raises(ModelFileError, match="malformed"):
        load_moisture_models(bad)
    with pytest.raises(ModelFileError, match="no such"):
        load_moisture_models(tmp_path / "missing.json")


def test_linear_quantiles_match_numpy() -> None:
    from hyperdrive.terrain.moisture import _linear_quantiles

    values = np.random.default_rng(3).random((257, 5))
    levels = (np.arange(100) + 0.5) / 100
    np.testing.assert_allclose(
        _linear_quantiles(values, levels), np.quantile(values, levels, axis=0), rtol=0, atol=1e-12
    )
