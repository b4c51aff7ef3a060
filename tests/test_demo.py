"""End-to-end test of ``hyperdrive demo`` at the tiny preset (run once, outputs shared)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import skip_without

skip_without("demo")

from hyperdrive.cli import run  # noqa: E402
from hyperdrive.demo.run import DEMO_FRAMES, METHODS, STAGES, run_demo  # noqa: E402
from hyperdrive.errors import ConfigurationError  # noqa: E402
from hyperdrive.evaluation import BASELINES, target_masks  # noqa: E402
from hyperdrive.io.npzio import load_cube_npz  # noqa: E402
from test_report import CHROMIUM, render_in_chromium  # noqa: E402


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """The tiny demo run through the CLI once for the module; (output folder, captured stdout)."""
    out = tmp_path_factory.mktemp("demo")
    capture = pytest.MonkeyPatch()
    import io
    import sys

    buf = io.StringIO()
    capture.setattr(sys, "stdout", buf)
    try:
        code = run(["demo", "--out", str(out), "--preset", "tiny", "--seed", "1"])
    finally:
        capture.undo()
    assert code == 0
    return out, buf.getvalue()


def test_demo_writes_everything(demo_run: tuple[Path, str]) -> None:
    out, _ = demo_run
    assert (out / "report.html").is_file()
    for cam in ("vnir", "swir"):
        assert (out / "campaigns" / f"{cam}.zarr").is_dir()
        for method in METHODS:
            assert (out / "models" / f"{cam}_{method}.npz").is_file()
    assert (out / "models" / "moisture.json").is_file()
    data = json.loads((out / "summary.json").read_text())
    table = data["table3"]
    # every method and sensor, against both the noisy held-out cubes and the noise-free white
    assert {(r["sensor"], r["method"], r["against"]) for r in table} == {
        (c, m, a) for c in ("vnir", "swir") for m in METHODS for a in ("noisy held-out cubes", "noise-free white")
    }
    assert all(np.isfinite(r["mse"]) and r["mse"] >= 0 for r in table)
    s = data["summary"]
    assert set(s["best_model"]) == {"vnir", "swir"}
    for cam, method in s["best_model"].items():  # the best model has the lowest MSE on the validation day
        rows = [r for r in s["selection"] if r["sensor"] == cam]
        assert min(rows, key=lambda r: r["val_day_mse"])["method"] == method
    # the drives happen on days no model trained on
    assert s["held_out_days"]
    assert not set(s["held_out_days"]) & set(s["training_days"])
    n = DEMO_FRAMES["tiny"]
    for day in s["held_out_days"]:
        assert s[f"calibrate_drive_{day}"] == {"done": 2 * n, "failed": 0, "dropped": 0}
    acc = s["held_out_accuracy"]
    for cam in ("vnir", "swir"):
        assert set(acc[cam]) == set(METHODS) | set(BASELINES)
        assert set(acc[cam]["static"]["per_day_pct"]) == set(s["held_out_days"])
        # the oracle floor is the lowest error of all
        assert acc[cam]["oracle"]["mean_abs_band_error_pct"] == min(
            v["mean_abs_band_error_pct"] for v in acc[cam].values()
        )
    assert s["calibrate_testbed"]["done"] == 6
    assert len(data["vegetation"]) == n
    assert 0.0 <= s["ndvi_iou_calibrated"] <= 1.0
    assert 0.0 <= s["ndvi_iou_raw"] <= 1.0
    assert np.isfinite(s["moisture_r2"])
    assert {r["method"] for r in data["targets"]} == set(METHODS) | set(BASELINES)
    assert {r["day"] for r in data["targets"]} == set(s["held_out_days"])
    refl = sorted((out / "calibrated" / "drive" / s["held_out_days"][0] / "VNIR_REFLECTANCE").glob("*.npz"))
    assert len(refl) == n
    cube = load_cube_npz(refl[0]).cube
    assert cube.dtype == np.float32
    assert cube.ndim == 3
    registered = load_cube_npz(out / "registered" / "sim_drive_0000.npz")
    assert list(registered.cube.shape) == s["registered_shape"]
    assert registered.cube.shape[2] == 33
    assert set(s["stage_seconds"]) == set(STAGES) - {"report"}


def test_demo_cli_prints_summary_and_report_path(demo_run: tuple[Path, str]) -> None:
    out, stdout = demo_run
    assert "reflectance error on days the models never saw" in stdout
    assert "vegetation mask overlap" in stdout
    assert "soil moisture fit" in stdout
    assert stdout.strip().splitlines()[-1] == f"report: {(out / 'report.html').resolve()}"


def test_demo_rejects_unknown_preset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["demo", "--out", str(tmp_path / "x"), "--preset", "nope"]) == 2
    assert "Invalid value for '--preset': 'nope' is not one of demo, paper, tiny" in capsys.readouterr().err
    with pytest.raises(ConfigurationError, match="unknown demo preset"):
        run_demo(tmp_path / "y", preset="huge")
    with pytest.raises(ConfigurationError, match="unknown device 'tpu'"):
        run_demo(tmp_path / "y", preset="tiny", device="tpu")


def test_demo_cuda_without_cuda_is_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, torch
) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert run(["demo", "--out", str(tmp_path / "x"), "--preset", "tiny", "--device", "cuda"]) == 2
    err = capsys.readouterr().err
    assert "no CUDA device" in err
    assert "Traceback" not in err
    assert not (tmp_path / "x").exists()  # refused before anything is written


def test_target_masks_drop_edges_and_shadow() -> None:
    labels = np.zeros((7, 7), np.int16)
    labels[1:6, 1:6] = 1  # a 5×5 Spectralon tile
    shadow = np.zeros((7, 7), bool)
    masks = target_masks(
        labels, shadow, {"spectralon": 1, "checker_grey_1": 2, "checker_grey_3": 3, "checker_grey_6": 4}
    )
    assert set(masks) == {"spectralon"}
    assert masks["spectralon"].sum() == 9  # the 3×3 interior: mixed edge pixels are left out
    shadow[3, 3] = True
    masks = target_masks(
        labels, shadow, {"spectralon": 1, "checker_grey_1": 2, "checker_grey_3": 3, "checker_grey_6": 4}
    )
    assert not masks["spectralon"][2:5, 2:5].all()


def test_report_is_self_contained(demo_run: tuple[Path, str]) -> None:
    text = (demo_run[0] / "report.html").read_text(encoding="utf-8")
    assert "<script" not in text.lower()
    for title in ("Table III", "Fig. 7", "Fig. 8", "Fig. 9", "radial"):
        assert title in text
    for ref in re.findall(r'(?:src|href)="([^"]*)"', text):
        assert ref.startswith(("data:", "#")), ref
    assert text.count("data:image/png;base64,") >= 8


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (apt-get install chromium); cannot render")
def test_demo_report_renders_in_chromium(demo_run: tuple[Path, str], tmp_path: Path) -> None:
    widths, log = render_in_chromium(demo_run[0] / "report.html", tmp_path)
    assert len(widths) >= 8
    assert all(w > 0 for w in widths), widths
    assert "Uncaught" not in log
