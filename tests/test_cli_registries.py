"""The CLI's name lists are their registries': ``--help`` lists them, and a model registered in
``WHITE_MODELS`` (one class, one registry line) is a ``train --method`` choice that trains, saves and loads."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Self

import numpy as np
import pytest

from hyperdrive.calibration.models import WHITE_MODELS, load_white_model
from hyperdrive.calibration.models.base import Preprocessing, WhiteModel
from hyperdrive.calibration.models.registry import DEVICES
from hyperdrive.calibration.split import SPLITS
from hyperdrive.cli import EXIT_USER_ERROR, run
from hyperdrive.demo.run import MLP_MAX_EPOCHS
from hyperdrive.io.cubefile import CUBE_FORMATS, CUBE_SUFFIXES
from hyperdrive.registration.warp import INTERPOLATIONS
from hyperdrive.terrain.segmentation import THRESHOLD_METHODS
from test_calibration_support import make_campaign


class MeanWhiteModel(WhiteModel):
    """A toy white model: the mean training white, whatever the spectrum (what a new model file holds)."""

    kind = "toy-mean"

    def __init__(self, preprocessing: Preprocessing, mean: Any, *, config: Any = None, metrics: Any = None) -> None:
        super().__init__(preprocessing, config=config, metrics=metrics)
        self.mean = np.asarray(mean, dtype=np.float32).reshape(preprocessing.cube_shape)

    def predict_features(self, x: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.mean, (x.shape[0], *self.cube_shape)).copy()

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"mean": self.mean}

    @classmethod
    def from_arrays(cls, preprocessing: Preprocessing, arrays: dict[str, np.ndarray], config: dict[str, Any]) -> Self:
        return cls(preprocessing, arrays["mean"], config=config)

    @classmethod
    def fit(cls, data: Any, *, config: dict[str, Any], show_progress: bool = True) -> Self:
        total = np.zeros(data.preprocessing.cube_shape)
        for _, y in data.sample_blocks("train", 8, augmented=False):
            total += y.sum(axis=0)
        n = data.n_samples("train", augmented=False)
        return cls(data.preprocessing, total / n, config=dict(config), metrics={"n_train_rows": n})


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory):
    return make_campaign(tmp_path_factory.mktemp("registries") / "c.zarr", n_samples=24)


@pytest.fixture
def toy_registered(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(WHITE_MODELS, MeanWhiteModel.kind, MeanWhiteModel)  # the one registry line


def _help(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert run([*argv, "--help"]) == 0
    text = re.sub(r"[│╭╮╰╯─]", " ", capsys.readouterr().out)
    return re.sub(r"\s+", " ", text)


@pytest.mark.parametrize(
    ("command", "option", "names"),
    [
        (["train"], "--method", lambda: list(WHITE_MODELS)),
        (["train"], "--split", lambda: list(SPLITS)),
        (["train"], "--device", lambda: list(DEVICES)),
        (["heldout"], "--device", lambda: list(DEVICES)),
        (["calibrate"], "--format", lambda: list(CUBE_FORMATS)),
        (["register"], "--format", lambda: list(CUBE_FORMATS)),
        (["demosaic"], "--out", lambda: list(CUBE_SUFFIXES)),
        (["ndvi"], "CUBE", lambda: list(CUBE_SUFFIXES)),
        (["moisture", "predict"], "CUBE", lambda: list(CUBE_SUFFIXES)),
        (["register"], "--interpolation", lambda: list(INTERPOLATIONS)),
        (["ndvi"], "--method", lambda: list(THRESHOLD_METHODS)),
        (["demo"], "--preset", lambda: list(MLP_MAX_EPOCHS)),
        (["demo"], "--device", lambda: list(DEVICES)),
    ],
)
def test_help_lists_the_registry(command, option, names, capsys: pytest.CaptureFixture[str]) -> None:
    text = _help(command, capsys)
    assert option.lower() in text.lower()
    assert " | ".join(names()) in text


def test_help_shows_a_model_registered_after_an_earlier_help(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    assert MeanWhiteModel.kind not in _help(["train"], capsys)
    monkeypatch.setitem(WHITE_MODELS, MeanWhiteModel.kind, MeanWhiteModel)
    assert " | ".join(WHITE_MODELS) in _help(["train"], capsys)
    assert MeanWhiteModel.kind in _help(["train"], capsys)


def test_an_unregistered_method_is_refused_with_the_registry_names(
    campaign, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = run(["train", str(campaign.path), "--method", MeanWhiteModel.kind, "--out", str(tmp_path / "m.npz")])
    err = capsys.readouterr().err
    assert code == EXIT_USER_ERROR
    assert err.count("\n") == 1
    assert f"'{MeanWhiteModel.kind}' is not one of {', '.join(sorted(WHITE_MODELS))}" in err
    assert not (tmp_path / "m.npz").exists()


@pytest.mark.usefixtures("toy_registered")
def test_a_registered_model_trains_saves_and_loads_through_the_cli(
    campaign, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "toy.npz"
    code = run(["train", str(campaign.path), "--method", MeanWhiteModel.kind, "--out", str(out), "--no-augment"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    model = load_white_model(out)
    assert type(model) is MeanWhiteModel
    assert model.config["method"] == MeanWhiteModel.kind
    # the mean of the training whites, not a placeholder: each pixel differs, and the prediction is it
    assert np.ptp(model.mean) > 0
    spectrum = np.full(model.preprocessing.n_pixels, 100.0)
    np.testing.assert_array_equal(
        model.predict(spectrum, model.preprocessing.spectrometer_base_integration_time_ms), model.mean
    )
    assert run(["evaluate", str(campaign.path), str(out)]) == 0
    assert "MSE" in capsys.readouterr().out


def _command_paths() -> list[list[str]]:
    import typer

    from hyperdrive.cli import _register_commands, app

    _register_commands()

    def walk(cmd: Any, path: list[str]) -> list[list[str]]:
        if hasattr(cmd, "commands"):  # a group (typer may vendor click: matched by shape)
            return [p for name, sub in sorted(cmd.commands.items()) for p in walk(sub, [*path, name])]
        return [path]

    return walk(typer.main.get_command(app), [])


@pytest.mark.parametrize("path", _command_paths(), ids=" ".join)
def test_no_help_shows_a_placeholder(path: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    text = _help(path, capsys)
    assert not re.search(r"\{[A-Z_]+\}", text), text
