"""Acceptance (issue 3): a simulated campaign trains all three white models, and the simulation's
ground truth lets evaluation report errors against the noise-free white as well as against the noisy
held-out cubes, through the library and through ``hyperdrive evaluate``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hyperdrive.calibration.evaluate import evaluate_white_model
from hyperdrive.calibration.models import train_white_model
from hyperdrive.cli import run
from hyperdrive.io.campaign import open_campaign
from hyperdrive.simulation.campaign import simulate_campaign

# simulated data (solar spectra from pvlib): skipped with the reason without the [sim] extra
pytestmark = pytest.mark.extra("sim")

METHODS = ("mlr", "mlp", "lowrank")
#: epoch cap of the MLP here (as the demo's tiny preset) [epochs]
MLP_EPOCHS = 15


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    path = tmp_path_factory.mktemp("acc_models") / "vnir.zarr"
    simulate_campaign(path, camera="vnir", preset="tiny", seed=4, show_progress=False)
    models = {}
    for method in METHODS:
        config: dict[str, Any] = {"max_epochs": MLP_EPOCHS} if method == "mlp" else {}
        models[method] = train_white_model(path, method, seed=0, show_progress=False, **config)
    campaign = open_campaign(path)
    results = {m: evaluate_white_model(model, campaign, subset="test") for m, model in models.items()}
    return {"path": path, "models": models, "results": results}


def test_all_three_models_train_and_report_both_errors(trained: dict[str, Any]) -> None:
    for method, res in trained["results"].items():
        assert res.kind == method
        assert res.truth is not None, method
        for errs in (res.noisy, res.truth):
            assert np.isfinite([errs.mse, errs.mae, errs.sam]).all()
            assert errs.mse > 0
        print(f"{method}: test MSE vs noisy {res.noisy.mse:.3e}, vs noise-free {res.truth.mse:.3e}")


@pytest.mark.parametrize("method", ["mlr", "lowrank"])
def test_good_models_are_closer_to_the_noise_free_white(trained: dict[str, Any], method: str) -> None:
    # the held-out cubes carry shot and read noise the model cannot predict: a good model's error against
    # the noise-free white must be the smaller one (the noise variance adds to the noisy-target MSE)
    res = trained["results"][method]
    assert res.truth.mse < res.noisy.mse
    assert res.truth.mae < res.noisy.mae


def test_truth_error_ranks_the_models(trained: dict[str, Any]) -> None:
    # a 15-epoch MLP is far from converged: the noise-free error must show it
    r = trained["results"]
    assert min(r["mlr"].truth.mse, r["lowrank"].truth.mse) < r["mlp"].truth.mse


def test_cli_evaluate_reports_noise_free_error(trained: dict[str, Any], tmp_path: Path) -> None:
    model_path = trained["models"]["mlr"].save(tmp_path / "vnir_mlr.npz")
    out = tmp_path / "eval.json"
    assert run(["evaluate", str(trained["path"]), str(model_path), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["truth"] is not None
    assert doc["truth"]["mse"] == pytest.approx(trained["results"]["mlr"].truth.mse, rel=1e-6)
    assert doc["noisy"]["mse"] == pytest.approx(trained["results"]["mlr"].noisy.mse, rel=1e-6)
