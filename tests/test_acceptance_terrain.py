"""Acceptance (issues 4, 5 and 10) on **calibrated** cubes of a day the models never saw: simulate campaigns →
train models without the held-out day → ``calibrate_run`` a drive on that day and the soil testbed → register →
NDVI + Otsu / moisture regression / reflectance targets beside the baselines. Uncalibrated numbers print beside.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hyperdrive.calibration.models import train_white_model
from hyperdrive.calibration.split import day_number, leave_day_out
from hyperdrive.demo.stages import DemoState, _registrar, held_out_days
from hyperdrive.demo.terrain import stage_moisture, stage_targets, stage_vegetation
from hyperdrive.io.campaign import open_campaign
from hyperdrive.pipeline.batch.run import calibrate_run
from hyperdrive.simulation.campaign import campaign_days, simulate_campaign
from hyperdrive.simulation.drive import simulate_drive
from hyperdrive.simulation.testbed import simulate_testbed

# simulated data (solar spectra from pvlib): skipped with the reason without the [sim] extra
pytestmark = pytest.mark.extra("sim")

#: issue 5: vegetation IoU against truth on calibrated cubes, every scored frame
MIN_VEGETATION_IOU = 0.9
#: testbed regression on calibrated cubes
MIN_TESTBED_R2 = 0.8
MIN_CLASS_ACCURACY = 0.75
#: mean absolute per-band error of the physical model on the held-out day's Spectralon and grey tiles
MAX_VNIR_TARGET_ERROR = 0.05
MAX_SWIR_TARGET_ERROR = 0.15
METHODS = ("mlr", "physical")


@pytest.fixture(scope="module")
def state(tmp_path_factory: pytest.TempPathFactory) -> DemoState:
    """A demo-preset state: campaigns, models trained without the held-out days, a drive on the first
    held-out day (noon and 15:00), the testbed; everything calibrated with the physical model."""
    root = tmp_path_factory.mktemp("acc_terrain")
    st = DemoState(root, "demo", 0, False)
    for k, cam in enumerate(("vnir", "swir")):
        st.campaigns[cam] = simulate_campaign(root / f"{cam}.zarr", camera=cam, preset="demo", seed=k,
                                              show_progress=False)  # fmt: skip
    days = campaign_days(open_campaign(st.campaigns["vnir"]))
    st.held_out = held_out_days(list(days))[:1]
    for cam in ("vnir", "swir"):
        c = open_campaign(st.campaigns[cam])
        st.splits[cam] = leave_day_out(c.time_ns, [day_number(days[d].date) for d in st.held_out])
        for m in METHODS:
            model = train_white_model(c, m, split=st.splits[cam], seed=0, show_progress=False)
            st.models[(cam, m)] = model
            st.model_paths[(cam, m)] = Path(model.save(root / f"{cam}_{m}.npz"))
        st.best[cam] = "physical"
    day = days[st.held_out[0]]
    st.drives[st.held_out[0]] = st.drive = simulate_drive(
        root / "drive", frames=2, preset="demo", seed=0, start_time=int(day.time_ns(12.0)), day=day,
        frame_interval_s=3 * 3600.0, show_progress=False,
    )  # fmt: skip
    st.testbed = simulate_testbed(root / "testbed", preset="demo", seed=0, show_progress=False)
    for name, src in ((f"drive/{st.held_out[0]}", st.drive), ("testbed", st.testbed)):
        run = calibrate_run(
            src, out_dir=root / name / "cal", vnir_model=st.model_paths[("vnir", "physical")],
            swir_model=st.model_paths[("swir", "physical")], show_progress=False,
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


def test_targets_on_the_held_out_day_beat_the_baselines(state: DemoState, monkeypatch: pytest.MonkeyPatch) -> None:
    import hyperdrive.demo.terrain as dt

    monkeypatch.setattr(dt, "METHODS", METHODS)
    stage_targets(state)
    summary = state.figures["target_summary"]
    for cam, per in summary.items():
        for m, v in per.items():
            print(f"{cam} {m}: mean {100 * v['mean']:.2f} %, median {100 * v['median']:.2f} %")
    assert summary["vnir"]["physical"]["mean"] <= MAX_VNIR_TARGET_ERROR
    assert summary["swir"]["physical"]["mean"] <= MAX_SWIR_TARGET_ERROR
    for cam in ("vnir", "swir"):
        s = summary[cam]
        assert s["physical"]["mean"] < s["static"]["mean"] / 5  # ≥ 5× better than a fixed white
        assert s["oracle"]["mean"] <= s["physical"]["mean"]  # nothing beats the truth's own floor


#: issue 10: IoU on calibrated cubes relative to the same NDVI + Otsu on the true reflectance
MIN_IOU_OVER_TRUE = 0.95
#: issue 10: a moisture model fitted on one day's testbed, scored on another day's (per box; per pixel it is
#: 0.39 on the overcast day, where dim SWIR pixels scatter: printed, not asserted)
MIN_CROSS_DAY_R2 = 0.85


def test_vegetation_iou_close_to_true_reflectance(state: DemoState) -> None:
    if "ndvi_rows" not in state.figures:
        stage_vegetation(state)
    rows = [r for r in state.figures["ndvi_rows"] if r["scored"]]
    for r in rows:
        print(
            f"{r['frame']}: IoU calibrated {r['iou_calibrated']:.3f}, true reflectance {r['iou_true_reflectance']:.3f}"
        )
    assert min(r["iou_calibrated"] / r["iou_true_reflectance"] for r in rows) >= MIN_IOU_OVER_TRUE


def test_moisture_model_holds_on_another_days_testbed(state: DemoState) -> None:
    from hyperdrive.demo.terrain import box_pixels
    from hyperdrive.terrain import fit_moisture_model

    day = campaign_days(open_campaign(state.campaigns["vnir"]))[state.held_out[0]]
    other = simulate_testbed(state.out / "testbed2", preset="demo", seed=5, day=day,
                             start_time=int(day.time_ns(14.0)), show_progress=False)  # fmt: skip
    run = calibrate_run(other, out_dir=state.out / "testbed2_cal", vnir_model=state.model_paths[("vnir", "physical")],
                        swir_model=state.model_paths[("swir", "physical")], show_progress=False)  # fmt: skip
    assert run.failed == 0
    state.calibrated["testbed2"] = state.out / "testbed2_cal"
    state.registrars["testbed2"] = _registrar(other)
    fit_data, labels, wl = box_pixels(state, "calibrated")
    model, _ = fit_moisture_model(fit_data, wl, class_labels=labels, seed=0, max_pixels_per_box=1500)
    test_data, _, wl2 = box_pixels(state, "calibrated", "testbed2", other)

    def r2(pred: np.ndarray, truth: np.ndarray) -> float:
        ok = np.isfinite(pred)
        return float(1.0 - np.sum((pred[ok] - truth[ok]) ** 2) / np.sum((truth[ok] - truth[ok].mean()) ** 2))

    # per box (the mean prediction over the box's pixels against its probe mean), and per pixel for the record
    per_box = r2(
        np.array([np.nanmean(model.predict(p, wl2)) for p, _ in test_data]), np.array([m for _, m in test_data])
    )
    per_pixel = r2(np.concatenate([model.predict(p, wl2) for p, _ in test_data]).astype(np.float64),
                   np.concatenate([np.full(len(p), m) for p, m in test_data]))  # fmt: skip
    print(f"moisture model fitted on the clear-day testbed (pixel R² {model.r2:.3f}); on {state.held_out[0]}: "
          f"box R² {per_box:.3f}, pixel R² {per_pixel:.3f}")  # fmt: skip
    assert per_box >= MIN_CROSS_DAY_R2
