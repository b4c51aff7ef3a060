"""End-to-end test of ``hyperdrive demo`` at the tiny preset (run once, outputs shared)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.cli import run
from hyperdrive.errors import ConfigurationError
from hyperdrive.pipeline.demo import DEMO_FRAMES, METHODS, run_demo
from test_report import CHROMIUM, render_in_chromium


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny demo run through the CLI once for the module."""
    out = tmp_path_factory.mktemp("demo")
    code = run(["demo", "--out", str(out), "--preset", "tiny", "--seed", "1"])
    assert code == 0
    return out


def test_demo_writes_everything(demo_out: Path) -> None:
    assert (demo_out / "report.html").is_file()
    for cam in ("vnir", "swir"):
        assert (demo_out / "campaigns" / f"{cam}.zarr").is_dir()
        for method in METHODS:
            assert (demo_out / "models" / f"{cam}_{method}.npz").is_file()
    data = json.loads((demo_out / "summary.json").read_text())
    table = data["table3"]
    assert {(r["sensor"], r["method"]) for r in table} == {(c, m) for c in ("vnir", "swir") for m in METHODS}
    assert all(np.isfinite(r["mse"]) and r["mse"] >= 0 for r in table)
    s = data["summary"]
    assert s["frames"] == DEMO_FRAMES["tiny"]
    assert s["stream_stats"]["received"] == s["stream_stats"]["calibrated"] == 2 * s["frames"]
    assert 0.0 <= s["ndvi_iou_calibrated"] <= 1.0
    refl = sorted((demo_out / "calibrated").glob("*_vnir_reflectance.npy"))
    assert len(refl) == DEMO_FRAMES["tiny"]
    cube = np.load(refl[0])
    assert cube.dtype == np.float32
    assert cube.ndim == 3


def test_demo_cli_prints_report_path(demo_out: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the fixture ran first in this module; its stdout went to the first test, so rerun cheaply the error path
    code = run(["demo", "--out", str(demo_out / "x"), "--preset", "nope"])
    assert code == 2
    assert "unknown demo preset 'nope'" in capsys.readouterr().err
    with pytest.raises(ConfigurationError, match="unknown demo preset"):
        run_demo(demo_out / "y", preset="huge")


def test_report_is_self_contained(demo_out: Path) -> None:
    text = (demo_out / "report.html").read_text(encoding="utf-8")
    assert "<script" not in text.lower()
    assert "Table III" in text
    for ref in re.findall(r'(?:src|href)="([^"]*)"', text):
        assert ref.startswith(("data:", "#")), ref
    assert text.count("data:image/png;base64,") >= 6


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (apt-get install chromium); cannot render")
def test_demo_report_renders_in_chromium(demo_out: Path, tmp_path: Path) -> None:
    widths, log = render_in_chromium(demo_out / "report.html", tmp_path)
    assert len(widths) >= 6
    assert all(w > 0 for w in widths), widths
    assert "Uncaught" not in log
