"""Optional dependency groups: a missing extra is one MissingExtraError (CLI: one line, exit 2) naming it.

Absence is simulated by putting ``None`` in ``sys.modules`` for the extra's modules (``import x`` then
raises ImportError) and dropping the hyperdrive modules that import them, so these tests run, and can
fail, whether or not the extras are installed.
"""

from __future__ import annotations

import itertools
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hyperdrive import HyperdriveError
from hyperdrive._extras import DISTRIBUTION, EXTRAS, import_extra, missing_modules, require_extra
from hyperdrive.cli import EXIT_USER_ERROR, run
from hyperdrive.errors import MissingExtraError
from test_calibration_support import make_campaign

PYPROJECT = Path(__file__).parents[1] / "pyproject.toml"


#: modules of the extras that the core's own libraries never import. xarray probes for dask once and
#: caches the answer, so hiding an installed dask afterwards would break xarray, not what a core
#: install sees (there xarray finds no dask and never imports it); distributed stands for [dask]
CORE_INVISIBLE = sorted({m for _, modules in EXTRAS.values() for m in modules} - {"dask"})


def _hide(monkeypatch: pytest.MonkeyPatch, *modules: str) -> None:
    """Make ``modules`` (and their submodules) unimportable, and forget hyperdrive modules importing them."""
    for name in list(sys.modules):
        if name.partition(".")[0] in modules:
            monkeypatch.delitem(sys.modules, name)
    for name in modules:
        monkeypatch.setitem(sys.modules, name, None)
    for name in [m for m in sys.modules if m.startswith("hyperdrive.")]:
        if name.rpartition(".")[2] in {"mlp_kernels", "mlp_cpu", "mlp_core", "mlp_step", "mlp_torch", "figures"}:
            monkeypatch.delitem(sys.modules, name)


def _one_line_naming(err: str, extra: str) -> None:
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("hyperdrive: error: ")
    assert f'pip install "{DISTRIBUTION}[{extra}]"' in lines[0]


@pytest.mark.parametrize("extra", sorted(EXTRAS))
def test_each_extra_missing_is_one_error_that_names_it(monkeypatch: pytest.MonkeyPatch, extra: str) -> None:
    modules = EXTRAS[extra][1]
    _hide(monkeypatch, *modules)
    assert missing_modules(extra) == list(modules)
    with pytest.raises(MissingExtraError) as info:
        require_extra(extra)
    message = str(info.value)
    assert f'pip install "{DISTRIBUTION}[{extra}]"' in message
    assert "\n" not in message
    assert isinstance(info.value, HyperdriveError)
    assert isinstance(info.value, ImportError)  # `except ImportError` around an optional import still works


def test_every_extra_is_declared_in_pyproject_and_the_aggregates_hold_them() -> None:
    declared = tomllib.loads(PYPROJECT.read_text())["project"]["optional-dependencies"]
    assert set(EXTRAS) <= set(declared)
    assert {"all", "test"} <= set(declared)
    (all_spec,) = declared["all"]
    aggregated = set(all_spec.partition("[")[2].rstrip("]").split(","))
    assert aggregated == set(EXTRAS) - {"demo"}  # demo is a subset of the others
    (demo_spec,) = declared["demo"]
    assert set(demo_spec.partition("[")[2].rstrip("]").split(",")) == {"mlp", "sim", "report"}
    core = " ".join(tomllib.loads(PYPROJECT.read_text())["project"]["dependencies"])
    for heavy in ("torch", "numba", "llvmlite", "dask", "distributed", "pvlib", "matplotlib"):
        assert heavy not in core


def test_a_broken_install_says_what_failed(monkeypatch: pytest.MonkeyPatch) -> None:
    """An installed extra that fails to import (a missing shared library, say) keeps the reason."""

    def broken(name: str, *args: object, **kwargs: object) -> object:
        if name == "numba":
            raise ImportError("libLLVM.so: cannot open shared object file", name="llvmlite_binding")
        return real(name, *args, **kwargs)

    import importlib

    real = importlib.import_module
    monkeypatch.setattr(importlib, "import_module", broken)
    with pytest.raises(MissingExtraError, match=r"libLLVM\.so: cannot open shared object file.*\[mlp\]"):
        import_extra("numba", "mlp")


def test_unknown_extra_is_a_programming_error() -> None:
    with pytest.raises(KeyError, match="unknown extra 'cuda'"):
        import_extra("torch", "cuda")


# -- each extra where it is needed, from the library and from the CLI ------------------------------
@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory):
    return make_campaign(tmp_path_factory.mktemp("extras") / "c.zarr", n_samples=20)


def test_mlp_training_without_mlp_extra(
    monkeypatch: pytest.MonkeyPatch, campaign, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _hide(monkeypatch, "numba", "llvmlite")
    code = run(["train", str(campaign.path), "--method", "mlp", "--out", str(tmp_path / "m.npz")])
    assert code == EXIT_USER_ERROR
    _one_line_naming(capsys.readouterr().err, "mlp")
    assert not (tmp_path / "m.npz").exists()


def test_core_models_train_without_any_extra(
    monkeypatch: pytest.MonkeyPatch, campaign, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _hide(monkeypatch, *CORE_INVISIBLE)
    # (the physical model's default response features need a built-in camera; the test camera has none)
    for method, extra_args in (("mlr", []), ("lowrank", []), ("physical", ["--features", "nearest"])):
        out = tmp_path / f"{method}.npz"
        code = run(["train", str(campaign.path), "--method", method, "--out", str(out), *extra_args])
        assert code == 0, capsys.readouterr().err
        assert out.exists()


def test_cuda_training_without_gpu_extra(
    monkeypatch: pytest.MonkeyPatch, campaign, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hyperdrive.calibration.models.mlp import resolve_config

    _hide(monkeypatch, "torch")
    with pytest.raises(MissingExtraError, match=r"\[gpu\]"):
        resolve_config({"device": "cuda"})
    code = run(["train", str(campaign.path), "--method", "mlp", "--device", "cuda", "--out", str(tmp_path / "m.npz")])
    assert code == EXIT_USER_ERROR
    _one_line_naming(capsys.readouterr().err, "gpu")


def test_dask_commands_without_dask_extra(
    monkeypatch: pytest.MonkeyPatch, campaign, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hyperdrive.pipeline.distributed.run import dask_client

    model = tmp_path / "m.npz"
    assert run(["train", str(campaign.path), "--method", "mlr", "--out", str(model)]) == 0
    capsys.readouterr()
    _hide(monkeypatch, "distributed")  # (see CORE_INVISIBLE)
    with pytest.raises(MissingExtraError, match=r"\[dask\]"), dask_client(workers=1):
        pass
    code = run(["calibrate-distributed", str(model), str(campaign.path), "--out", str(tmp_path / "out")])
    assert code == EXIT_USER_ERROR
    _one_line_naming(capsys.readouterr().err, "dask")


def test_simulator_without_sim_extra(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hyperdrive.simulation.sun import DAYS, solar_spectrum

    _hide(monkeypatch, "pvlib")
    with pytest.raises(MissingExtraError, match=r"\[sim\]"):
        solar_spectrum(DAYS["clear"].time_ns(13.0))
    for args in (
        ["simulate", "campaign", str(tmp_path / "c.zarr"), "--preset", "tiny"],
        ["heldout", str(tmp_path / "h")],
    ):
        assert run(args) == EXIT_USER_ERROR
        _one_line_naming(capsys.readouterr().err, "sim")
    assert not (tmp_path / "c.zarr").exists()
    assert not (tmp_path / "h").exists()


def test_figures_without_report_extra(
    monkeypatch: pytest.MonkeyPatch, campaign, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _hide(monkeypatch, "matplotlib")
    with pytest.raises(MissingExtraError, match=r"\[report\]"):
        import hyperdrive.report.figures  # noqa: F401
    png = tmp_path / "coverage.png"
    code = run(["campaign", "info", str(campaign.path), "--plot", str(png)])
    assert code == EXIT_USER_ERROR
    captured = capsys.readouterr()
    _one_line_naming(captured.err, "report")
    assert captured.out == ""  # refused before the summary
    assert not png.exists()


@pytest.mark.parametrize("hidden", ["pvlib", "matplotlib", "numba"])
def test_demo_without_demo_extra(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str], hidden: str
) -> None:
    _hide(monkeypatch, hidden)
    out = tmp_path / "demo"
    code = run(["demo", "--out", str(out), "--preset", "tiny"])
    assert code == EXIT_USER_ERROR
    _one_line_naming(capsys.readouterr().err, "demo")
    assert not out.exists()  # refused before any work


def test_mlp_inference_needs_no_extra(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A saved MLP model is applied with NumPy alone (the core install)."""
    from hyperdrive.calibration.models import load_white_model
    from hyperdrive.calibration.models.mlp import MLPWhiteModel
    from test_calibration_mlp import _preprocessing

    rng = np.random.default_rng(0)
    rows, cols, bands, sizes = 2, 3, 24, (24, 5, 24)
    weights = [rng.standard_normal((rows, cols, o, i)).astype(np.float32) for i, o in itertools.pairwise(sizes)]
    biases = [rng.uniform(0.1, 0.5, (rows, cols, o)).astype(np.float32) for o in sizes[1:]]
    model = MLPWhiteModel(
        _preprocessing(rows, cols, bands), weights, biases, np.zeros(bands, np.float32), np.ones(bands, np.float32)
    )
    path = model.save(tmp_path / "mlp.npz")
    _hide(monkeypatch, *CORE_INVISIBLE)
    loaded = load_white_model(path)
    x = rng.uniform(0.2, 1.0, (3, bands)).astype(np.float32)
    expected = np.maximum(
        np.einsum(
            "rcoi,rcin->nrco",
            weights[1],
            np.maximum(np.einsum("rcoi,ni->rcon", weights[0], x) + biases[0][..., None], 0),
        )
        + biases[1][None],
        0,
    )
    np.testing.assert_allclose(loaded.predict_features(x), expected, rtol=1e-5, atol=1e-5)
