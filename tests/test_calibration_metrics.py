"""Metrics (Table III), evaluation against noisy and noise-free targets, and the train/evaluate CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.calibration.evaluate import evaluate_white_model
from hyperdrive.calibration.metrics import ErrorAccumulator, radial_profile, spectral_angle
from hyperdrive.calibration.models import load_white_model, train_white_model
from hyperdrive.cli import EXIT_USER_ERROR, run
from hyperdrive.errors import InputError
from test_calibration_support import make_campaign


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory):
    return make_campaign(tmp_path_factory.mktemp("metrics") / "c.zarr", n_samples=40)


def test_spectral_angle_reference_values() -> None:
    assert spectral_angle([1.0, 0.0], [0.0, 3.0]) == pytest.approx(np.pi / 2)
    assert spectral_angle([1.0, 1.0], [2.0, 2.0]) == pytest.approx(0.0, abs=1e-7)
    assert spectral_angle([1.0, 0.0], [-1.0, 0.0]) == pytest.approx(np.pi)
    assert np.isnan(spectral_angle([0.0, 0.0], [1.0, 2.0]))
    assert spectral_angle(np.ones((4, 5, 3)), np.ones((4, 5, 3))).shape == (4, 5)


def test_accumulator_matches_direct_computation(rng: np.random.Generator) -> None:
    pred = rng.uniform(0.1, 1.0, (7, 3, 4, 5))
    true = rng.uniform(0.1, 1.0, (7, 3, 4, 5))
    true[2, 1, 1] = 0.0  # zero-norm spectrum: excluded from SAM
    acc = ErrorAccumulator((3, 4, 5))
    acc.update(pred[:3], true[:3])
    acc.update(pred[3:], true[3:])
    maps = acc.result()
    np.testing.assert_allclose(maps.mse, np.mean((pred - true) ** 2, axis=(0, 3)))
    np.testing.assert_allclose(maps.mae, np.mean(np.abs(pred - true), axis=(0, 3)))
    with np.errstate(invalid="ignore"):
        cos = np.sum(pred * true, -1) / np.linalg.norm(pred, axis=-1) / np.linalg.norm(true, axis=-1)
    angles = np.arccos(np.clip(cos, -1, 1))
    np.testing.assert_allclose(maps.sam[0, 0], angles[:, 0, 0].mean())
    np.testing.assert_allclose(maps.sam[1, 1], np.delete(angles[:, 1, 1], 2).mean())
    s = maps.summary()
    assert s.mse == pytest.approx(maps.mse.mean())
    assert s.sam_std == pytest.approx(maps.sam.std())
    with pytest.raises(InputError, match="must both be"):
        acc.update(pred[:, :2], true[:, :2])
    with pytest.raises(InputError, match="no samples"):
        ErrorAccumulator((3, 4, 5)).result()


def test_radial_profile() -> None:
    rows, cols = 21, 31
    r, c = np.mgrid[0:rows, 0:cols]
    dist = np.hypot(r - 10, c - 15) / np.hypot(10, 15)
    edges, mean = radial_profile(dist, n_bins=5)
    assert edges.tolist() == pytest.approx([0, 0.2, 0.4, 0.6, 0.8, 1.0])
    assert np.all(np.diff(mean) > 0)
    assert np.all((mean > edges[:-1]) & (mean < edges[1:]))
    with pytest.raises(InputError, match="n_bins"):
        radial_profile(dist, n_bins=0)
    with pytest.raises(InputError, match="rows, cols"):
        radial_profile(np.zeros(3))


def test_evaluate_with_truth_and_split_recovery(campaign) -> None:
    model = train_white_model(campaign, "mlr", show_progress=False, augment=False)
    result = evaluate_white_model(model, campaign)
    assert result.n_samples == len(model.config["split"]["test"]) == 4
    assert result.truth is not None
    assert result.truth.mse < result.noisy.mse  # noise-free targets: only model error remains
    assert result.size_bytes_per_pixel == model.size_bytes_per_pixel()
    assert result.inference_seconds > 0
    d = result.to_dict()
    json.dumps(d, allow_nan=False)
    assert len(d["radial_mse"]) == 10
    assert result.maps.mse.shape == (12, 16)
    assert evaluate_white_model(model, campaign, subset="all").n_samples == 40
    with pytest.raises(InputError, match="unknown subset"):
        evaluate_white_model(model, campaign, subset="holdout")
    model.config.pop("split")
    with pytest.raises(InputError, match="records no training split"):
        evaluate_white_model(model, campaign)


def test_evaluate_rejects_other_campaign(campaign, tmp_path: Path) -> None:
    model = train_white_model(campaign, "mlr", show_progress=False)
    other = make_campaign(tmp_path / "o.zarr", n_samples=20, seed=1, truth=False)
    with pytest.raises(InputError, match="trained on a campaign of 40 samples"):
        evaluate_white_model(model, other)
    result = evaluate_white_model(model, other, subset="all")
    assert result.truth is None


def test_cli_train_and_evaluate(campaign, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.npz"
    code = run(["train", str(campaign.path), "--method", "lowrank", "--out", str(out), "--seed", "3"])
    captured = capsys.readouterr().out
    assert code == 0
    assert "trained lowrank" in captured
    assert load_white_model(out).config["seed"] == 3
    js = tmp_path / "r.json"
    assert run(["evaluate", str(campaign.path), str(out), "--json", str(js)]) == 0
    table = capsys.readouterr().out
    for head in ("MSE", "σ(MSE)", "MAE", "SAM", "size/pixel", "inference", "noise-free"):
        assert head in table
    numbers = json.loads(js.read_text())
    assert numbers["kind"] == "lowrank"
    assert numbers["noisy"]["mse"] > 0


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--method", "svm"], "Invalid value for '--method': 'svm'"),
        (["--split", "weekly"], "Invalid value for '--split': 'weekly'"),
        (["--device", "tpu"], "Invalid value for '--device': 'tpu'"),
    ],
)
def test_cli_train_errors(campaign, tmp_path: Path, capsys: pytest.CaptureFixture[str], args, match) -> None:
    code = run(["train", str(campaign.path), "--out", str(tmp_path / "x.npz"), *args])
    err = capsys.readouterr().err
    assert code == EXIT_USER_ERROR
    assert match in err
    assert len(err.strip().splitlines()) == 1


def test_cli_evaluate_bad_model(campaign, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "junk.npz").write_text("junk")
    assert run(["evaluate", str(campaign.path), str(tmp_path / "junk.npz")]) == EXIT_USER_ERROR
    assert "not an npz archive" in capsys.readouterr().err
