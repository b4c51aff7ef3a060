"""Tests of hyperdrive.report: figures, HTML assembly, and real rendering in headless Chromium."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import skip_without

skip_without("report")

from hyperdrive.errors import InputError  # noqa: E402
from hyperdrive.report import Figure, Section, Table, render_report, write_report  # noqa: E402
from hyperdrive.report import figures as F  # noqa: E402

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _sections(rng: np.random.Generator) -> list[Section]:
    wl = np.linspace(670, 950, 8)
    maps = {"mlr": rng.random((6, 8)), "mlp": rng.random((6, 8))}
    r = np.linspace(0, 1, 5)
    ndvi = rng.uniform(-1, 1, (6, 8))
    box_mean = rng.uniform(0.1, 0.5, (3, 8))
    idx = rng.normal(size=20)
    figs = [
        Figure(F.error_maps_figure(maps), "error maps"),
        Figure(F.radial_profile_figure({"mlr": (r, 1e-4 * (1 + r))}), "radial"),
        Figure(F.white_spectra_figure(wl, box_mean[0], {"mlr": box_mean[1]}), "white"),
        Figure(
            F.accuracy_figure({"vnir": {"mlr": {"mean": 0.03}, "static": {"mean": 0.3}, "oracle": {"mean": 0.01}}}),
            "accuracy",
        ),
        Figure(F.band_error_figure(wl, {"mlr": np.full(8, 0.02), "oracle": np.full(8, 0.01)}), "bands"),
        Figure(
            F.ndvi_figure(rng.random((6, 8, 3)), ndvi, ndvi, ndvi > 0, ndvi > 0.1, ndvi > 0, iou_raw=0.5, iou_cal=1.0)
        ),
        Figure(
            F.moisture_figure(
                wl,
                box_mean,
                0.01 * box_mean,
                [0.0, 10.0, 48.1],
                pair_nm=(900.0, 700.0),
                pair_scores=rng.random((8, 8)),
                index_values=idx,
                moisture_values=3 * idx + 1,
                slope=3.0,
                intercept=1.0,
                r2=0.99,
            ),
            "moisture <fit> & more",
        ),
    ]
    table = Table(["method", "MSE", "SAM"], [["mlr", 1.23e-5, 0.0123], ["mlp", float("nan"), 0.5]], caption="Table III")
    return [
        Section("Models", paragraphs=["a < b"], tables=[table], figures=figs[:3], notes=["heads up"]),
        Section("Terrain", figures=figs[3:]),
    ]


def test_figures_are_png_and_deterministic(rng: np.random.Generator) -> None:
    a = F.error_maps_figure({"x": np.arange(12.0).reshape(3, 4)})
    b = F.error_maps_figure({"x": np.arange(12.0).reshape(3, 4)})
    assert a.startswith(b"\x89PNG")
    assert a == b


def test_render_escapes_and_embeds(rng: np.random.Generator, tmp_path: Path) -> None:
    sections = _sections(rng)
    text = render_report("Report <demo>", sections, summary=[("frames", "12")])
    assert "<script" not in text.lower()
    assert "Report &lt;demo&gt;" in text
    assert "a &lt; b" in text
    assert "moisture &lt;fit&gt; &amp; more" in text
    assert text.count('src="data:image/png;base64,') == 7
    # nothing external: every src/href is a data URI or an in-page anchor
    for ref in re.findall(r'(?:src|href)="([^"]*)"', text):
        assert ref.startswith(("data:", "#")), ref
    assert "1.230e-05" in text
    assert "–" in text
    out = write_report(tmp_path / "r" / "report.html", "t", sections)
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert list(out.parent.iterdir()) == [out]  # atomic write leaves no temporary file


def test_errors() -> None:
    with pytest.raises(InputError, match="not PNG data"):
        render_report("t", [Section("s", figures=[Figure(b"GIF89a", "bad")])])
    with pytest.raises(InputError, match="a row has 1 cells for 2 columns"):
        render_report("t", [Section("s", tables=[Table(["a", "b"], [[1]])])])


def render_in_chromium(report: Path, tmp_path: Path) -> tuple[list[int], str]:
    """Load a copy of ``report`` with a probe script; return each image's naturalWidth and the log.

    The copy drops the report's Content-Security-Policy (which forbids scripts) so the probe can run.
    """
    text = report.read_text(encoding="utf-8")
    text = re.sub(r'<meta http-equiv="Content-Security-Policy"[^>]*>', "", text)
    probe = (
        "<script>window.addEventListener('load', function () {"
        "var w = Array.from(document.images).map(function (i) { return i.complete ? i.naturalWidth : -1; });"
        "document.title = 'PROBE:' + w.join(',') + ':END'; });</script>"
    )
    copy = tmp_path / "probe.html"
    copy.write_text(text.replace("</body>", probe + "</body>"), encoding="utf-8")
    cmd = [
        CHROMIUM or "chromium",
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--disable-dev-shm-usage",
        f"--user-data-dir={tmp_path / 'profile'}",
        "--enable-logging=stderr",
        "--v=0",
        "--virtual-time-budget=5000",
        "--dump-dom",
        copy.as_uri(),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    m = re.search(r"PROBE:([-0-9,]*):END", proc.stdout)
    assert m, f"the probe did not run; chromium rc={proc.returncode}, stderr tail: {proc.stderr[-2000:]}"
    widths = [int(v) for v in m.group(1).split(",") if v]
    return widths, proc.stderr


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (apt-get install chromium); cannot render")
def test_report_renders_in_chromium(rng: np.random.Generator, tmp_path: Path) -> None:
    report = write_report(tmp_path / "report.html", "Report", _sections(rng))
    widths, log = render_in_chromium(report, tmp_path)
    assert len(widths) == 7
    assert all(w > 0 for w in widths), widths
    assert "Uncaught" not in log
    assert "SyntaxError" not in log
