"""Held-out evaluation: target scores, baselines with known answers, leave-one-day-out end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from tests.test_calibration_support import make_campaign

from hyperdrive.calibration.preprocessing import Preprocessing
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.evaluation import BASELINES, FrameData, leave_one_day_out, target_band_errors
from hyperdrive.evaluation.references import CampaignCapture, baseline_calibrators


def test_target_band_errors_known_answer() -> None:
    truth = np.full((4, 4, 3), 0.5, dtype=np.float32)
    refl = truth * np.array([1.0, 1.1, 0.8], dtype=np.float32)
    refl[0, 0] = np.nan  # an invalid pixel is ignored
    mask = np.ones((4, 4), dtype=bool)
    out = target_band_errors(refl, truth, {"spectralon": mask})
    np.testing.assert_allclose(out["spectralon"]["abs_rel_error"], [0.0, 0.1, 0.2], atol=1e-6)
    assert out["spectralon"]["flatness"] > 0.1
    with pytest.raises(InputError, match="shape"):
        target_band_errors(refl[:2], truth, {"spectralon": mask})


def test_baselines_recover_a_scaled_white(tmp_path: Path) -> None:
    c = make_campaign(tmp_path / "c.zarr", mix_noise=0.0, noise=0.0, n_samples=12)
    pre = Preprocessing.from_campaign(c)
    dark = pre.camera_dark_counts.astype(np.float64)
    k = 3
    counts = np.asarray(c.dataset["camera_counts"].isel(sample=k).values, dtype=np.float64)
    spec = np.asarray(c.load_small("spectrometer_counts")[k], dtype=np.float64)
    capture = CampaignCapture(k, counts, 0.5, spec, 0.5)
    # a target of reflectance 0.5 at twice the exposure under the capture's light
    frame_counts = (dark + 0.5 / 0.99 * (counts - dark) * 2.0).astype(np.float32)
    frame = FrameData("f", "test-cam", frame_counts, 1.0, spec, 0.5)
    cal = baseline_calibrators(pre, capture, pre, oracle=False)
    assert set(cal) == {"static", "ratio", "ratio-weighted"}
    for fn in cal.values():
        r = fn(frame)
        ok = np.isfinite(r)
        assert ok.mean() > 0.9
        np.testing.assert_allclose(r[ok], 0.5, rtol=2e-3)
    # the spectrometer ratio follows a light that doubled; the static white does not
    frame2 = FrameData("g", "test-cam", (dark + 2 * 0.5 / 0.99 * (counts - dark)).astype(np.float32), 0.5,
                       dark_free_spec := spec * 2 - pre.spectrometer_dark_norm * pre.spectrometer_saturation_count, 0.5)  # fmt: skip
    assert dark_free_spec.shape == spec.shape
    np.testing.assert_allclose(np.nanmedian(cal["ratio"](frame2)), 0.5, rtol=5e-3)
    np.testing.assert_allclose(np.nanmedian(cal["static"](frame2)), 1.0, rtol=5e-3)
    oracle = baseline_calibrators(pre, capture, pre)["oracle"]
    with pytest.raises(InputError, match="oracle"):
        oracle(frame)


@pytest.mark.extra("sim")  # simulates its campaigns
def test_leave_one_day_out_end_to_end(tmp_path: Path) -> None:
    report = leave_one_day_out(
        tmp_path / "lodo", preset="tiny", methods=("mlr", "physical"), frames=2, held_out=("wet",),
        show_progress=False,
    )  # fmt: skip
    # each model with its tilt correction, and without it (``-no-imu``), beside the baselines
    assert report.methods == ["mlr", "physical", "mlr-no-imu", "physical-no-imu", *BASELINES]
    saved = json.loads((tmp_path / "lodo" / "heldout.json").read_text())
    assert saved["days"]["wet"]["vnir_train_samples"] > 0
    for cam in ("vnir", "swir"):
        s = report.summary[cam]
        assert set(s) == set(report.methods)
        n_bands = len(report.band_wavelength_nm[cam])
        assert all(len(v["per_band_mean"]) == n_bands for v in s.values())
        assert set(s["physical"]["per_day_mean"]) == {"wet"}
        # the truth's own floor is below every method, and the spectrometer beats a fixed white on a new day
        assert s["oracle"]["mean"] < min(v["mean"] for m, v in s.items() if m != "oracle")
        assert s["physical"]["mean"] < s["static"]["mean"]
        # against the oracle on the same pixels: the white reference's own error; the oracle's is 0
        assert s["oracle"]["vs_oracle_mean"] == 0.0
        assert 0.0 < s["physical"]["vs_oracle_mean"] < s["static"]["vs_oracle_mean"]
        assert set(s["physical"]["per_day_vs_oracle"]) == {"wet"}
        wins = s["physical"]["per_day_wins_vs"]["static"]
        assert wins == {"truth": 1, "oracle": 1, "days": 1}
        assert "physical" not in s["physical"]["per_day_wins_vs"]
    assert {r["target"] for r in report.rows} <= {"spectralon", "checker_grey_1", "checker_grey_3"}
    row = next(r for r in report.rows if r["method"] == "physical")
    assert len(row["abs_error_vs_oracle"]) == len(row["abs_rel_error"])
    assert abs(row["mean_rel_error"]) <= row["mean_abs_rel_error"] + 1e-12  # signed mean of the same errors
    with pytest.raises(ConfigurationError, match="held-out day"):
        leave_one_day_out(tmp_path / "x", preset="tiny", methods=("mlr",), held_out=("monday",),
                          campaigns={"vnir": tmp_path / "lodo/campaigns/vnir.zarr",
                                     "swir": tmp_path / "lodo/campaigns/swir.zarr"}, show_progress=False)  # fmt: skip
    with pytest.raises(ConfigurationError, match="unknown white model"):
        leave_one_day_out(tmp_path / "y", methods=("nope",), show_progress=False)


@pytest.mark.extra("sim")  # simulates its campaigns
def test_heldout_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from hyperdrive.cli import run

    out = tmp_path / "cli"
    assert (
        run(["heldout", str(out), "--preset", "tiny", "--frames", "1", "--days", "hazy", "--methods", "physical"]) == 0
    )
    text = capsys.readouterr().out
    assert "held-out days" in text
    assert "ratio-weighted" in text
    assert "vs oracle" in text
    assert json.loads((out / "heldout.json").read_text())["methods"][0] == "physical"
    assert run(["heldout", str(tmp_path / "bad"), "--frames", "0"]) == 2
    assert run(["heldout", str(tmp_path / "bad"), "--preset", "tiny", "--methods", "nope"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.count("hyperdrive: error:") == 2
