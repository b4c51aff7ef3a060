"""Acceptance (issues 4 and 5) on **calibrated** cubes: simulate campaigns → train MLR models →
``calibrate_run`` a simulated drive and the soil testbed → register → NDVI + Otsu / moisture
regression / reflectance targets. Uncalibrated (raw-count) numbers are computed and printed beside.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hyperdrive.calibration.models import train_white_model
from hyperdrive.pipeline.batch import calibrate_run
from hyperdrive.pipeline.demo_stages import DemoState, _registrar
from hyperdrive.pipeline.demo_terrain import stage_moisture, stage_targets, stage_vegetation
from hyperdrive.simulation.campaign import simulate_campaign
from hyperdrive.simulation.drive import get_day, simulate_drive
from hyperdrive.simulation.testbed import simulate_testbed

#: issue 5: vegetation IoU against truth on calibrated cubes, every scored frame
MIN_VEGETATION_IOU = 0.9
#: testbed regression on calibrated cubes (measured R² 0.88–0.93, class accuracy 0.86–0.93)
MIN_TESTBED_R2 = 0.8
MIN_CLASS_ACCURACY = 0.75
#: SWIR checks that fail today (simulator 2.0): the SWIR dark is 84 % stable bias (measured frame) and
#: Spectralon reads ~5 % of full scale at 1 ms (paper Sec. V-A), so drives and the testbed auto-expose at
#: 4 ms, and eq. 19 with the campaign's 1 ms minimum dark scaled by t_s leaves 0.75 × bias in the denominator.
#: Subtracting the modelled dark (hyperdrive.calibration.dark) fixes eight bands; the 1383 nm water band,
#: ~2 % of full scale, stays the paper's "spike" (Sec. V-A).
SWIR_REALISTIC_DARK_XFAIL = (
    "SWIR at the paper's signal level: eq. 19 scales the campaign's 1 ms minimum of a bias-dominated dark by t_s "
    "at 4 ms (needs hyperdrive.calibration.dark wired in), and the 1383 nm water band's white is ~2 % of full "
    "scale, so its white minus dark is a few counts (R 3-4 there even with the modelled dark subtracted)"
)
#: Spectralon: mean relative error of the calibrated per-band mean (measured 0.05–0.08: the campaign's white
#: target is tilted 10° south and sees 90 % of the sky plus ground light, the drive's truth is flat global light)
MAX_SPECTRALON_ERROR = 0.10


@pytest.fixture(scope="module")
def state(tmp_path_factory: pytest.TempPathFactory) -> DemoState:
    """A demo-preset state: campaigns, MLR models, a two-frame drive (noon, afternoon), the testbed."""
    root = tmp_path_factory.mktemp("acc_terrain")
    st = DemoState(root, "demo", 0, False)
    for k, cam in enumerate(("vnir", "swir")):
        st.campaigns[cam] = simulate_campaign(
            root / f"{cam}.zarr", camera=cam, preset="demo", seed=k, show_progress=False
        )
        model = train_white_model(root / f"{cam}.zarr", "mlr", seed=0, show_progress=False)
        st.models[(cam, "mlr")] = model
        st.model_paths[(cam, "mlr")] = Path(model.save(root / f"{cam}_mlr.npz"))
        st.best[cam] = "mlr"
    st.drive = simulate_drive(
        root / "drive", frames=2, preset="demo", seed=0, start_time=int(get_day("clear").time_ns(12.0)),
        frame_interval_s=3 * 3600.0, show_progress=False,
    )  # fmt: skip
    st.testbed = simulate_testbed(root / "testbed", preset="demo", seed=0, show_progress=False)
    for name, src in (("drive", st.drive), ("testbed", st.testbed)):
        run = calibrate_run(
            src, out_dir=root / name / "cal", vnir_model=st.model_paths[("vnir", "mlr")],
            swir_model=st.model_paths[("swir", "mlr")], show_progress=False,
        )  # fmt: skip
        assert (run.failed, run.dropped) == (0, 0)
        st.calibrated[name] = root / name / "cal"
        st.registrars[name] = _registrar(src)
    return st


def test_vegetation_iou_on_calibrated_drive(state: DemoState) -> None:
    stage_vegetation(state)
    rows: list[dict[str, Any]] = state.figures["ndvi_rows"]
    scored = [r for r in rows if r["scored"]]
    assert scored
    for r in rows:
        print(f"{r['frame']}: vegetation {r['vegetation_fraction']:.2f}, IoU calibrated {r['iou_calibrated']:.3f}, "
              f"uncalibrated {r['iou_raw']:.3f}")  # fmt: skip
    assert min(r["iou_calibrated"] for r in scored) >= MIN_VEGETATION_IOU
    assert all(np.isfinite(r["iou_raw"]) for r in scored)  # computed beside, not asserted better


@pytest.mark.xfail(strict=True, reason=SWIR_REALISTIC_DARK_XFAIL)  # measured R² 0.735 (was 0.88–0.93)
def test_moisture_regression_on_calibrated_testbed(state: DemoState) -> None:
    stage_moisture(state)
    res = state.summary["moisture"]
    for kind, r in res.items():
        print(f"testbed {kind}: pair {r['pair_nm'][0]:.0f}/{r['pair_nm'][1]:.0f} nm R² {r['r2']:.3f} "
              f"class accuracy {r['class_accuracy']:.3f}; SMC 1300/1119 R² {r['smc_r2']:.3f}")  # fmt: skip
    assert res["calibrated"]["r2"] >= MIN_TESTBED_R2
    assert res["calibrated"]["class_accuracy"] >= MIN_CLASS_ACCURACY
    saved = json.loads((state.out / "models" / "moisture.json").read_text())
    assert saved["models"]["sand"]["r2"] == pytest.approx(res["calibrated"]["r2"])


def _spectralon_rows(state: DemoState) -> list[dict[str, Any]]:
    if "target_rows" not in state.figures:
        stage_targets(state)
    rows: list[dict[str, Any]] = state.figures["target_rows"]
    return rows


def _check_spectralon(rows: list[dict[str, Any]], cam: str) -> None:
    def pick(method: str) -> list[dict[str, Any]]:
        return [r for r in rows if r["camera"] == cam and r["target"] == "spectralon" and r["method"] == method]

    for r in pick("calibrated") + pick("min-max"):
        print(f"{r['frame']} {r['hour']:.1f} h {r['camera']} {r['method']}: mean {r['mean']:.3f} "
              f"(true {r['known_mean']:.3f}), error {r['mean_rel_error']:.3f}")  # fmt: skip
    cal, naive = pick("calibrated"), pick("min-max")
    assert len(cal) == len(naive) == 2
    assert max(r["mean_rel_error"] for r in cal) <= MAX_SPECTRALON_ERROR
    # three hours after the fixed (noon) white was taken, the spectrometer-driven white is the better one
    assert cal[1]["mean_rel_error"] < naive[1]["mean_rel_error"]


def test_targets_calibrated_vs_fixed_white(state: DemoState) -> None:
    rows = _spectralon_rows(state)
    _check_spectralon(rows, "vnir")
    # the paper's Fig. 7 claim on the calibrated VNIR Spectralon: every band within 5 % of the spectrum mean
    assert all(r["flat_pass"] for r in rows if r["camera"] == "vnir" and r["target"] == "spectralon"
               and r["method"] == "calibrated")  # fmt: skip


@pytest.mark.xfail(strict=True, reason=SWIR_REALISTIC_DARK_XFAIL)
def test_swir_targets_calibrated_vs_fixed_white(state: DemoState) -> None:
    _check_spectralon(_spectralon_rows(state), "swir")
