"""Tests of hyperdrive.simulation.testbed: boxes, moisture truth, probes, masks, determinism."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.cli import run
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.simulation.scenes import MATERIAL_IDS
from hyperdrive.simulation.testbed import BOX_MOISTURE_PCT, N_PROBE_READINGS, probe_readings, simulate_testbed

#: probe means must land this close to the box truth [%] (σ ≤ 2.9 %, 10 readings)
PROBE_MEAN_TOL_PCT = 2.5
GRID_SHAPES = {"vnir": (26, 50), "swir": (21, 26), "rgb": (256, 308)}


@pytest.fixture(scope="module")
def bed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_testbed(tmp_path_factory.mktemp("testbed") / "a", preset="tiny", seed=0, show_progress=False)


def test_box_truth_follows_the_paper() -> None:
    assert BOX_MOISTURE_PCT[0] == pytest.approx(48.1)  # box 1: wet
    assert BOX_MOISTURE_PCT[8] == 0.0  # box 9: dry
    assert all(a > b for a, b in itertools.pairwise(BOX_MOISTURE_PCT))


@pytest.mark.extra("sim")
def test_layout_masks_and_truth(bed: Path) -> None:
    manifest = json.loads((bed / "drive.json").read_text())
    assert manifest["kind"] == "testbed"
    assert manifest["frames"] == ["sim_testbed_0000", "sim_testbed_0001", "sim_testbed_0002"]
    masks = []
    for name in manifest["frames"]:
        assert (bed / "VNIR_RAW" / f"{name}.npy").is_file()
        for grid, shape in GRID_SHAPES.items():
            mask = np.load(bed / "TESTBED" / f"{name}_box_mask_{grid}.npy")
            assert (mask.shape, mask.dtype) == (shape, np.int8)
            assert set(np.unique(mask)) == set(range(10))
        vnir_mask = np.load(bed / "TESTBED" / f"{name}_box_mask_vnir.npy")
        masks.append(vnir_mask)
        labels = np.load(bed / "TRUTH" / f"{name}_vnir_labels.npy")
        moisture = np.load(bed / "TRUTH" / f"{name}_vnir_moisture.npy")
        means = []
        for k in range(1, 10):
            inside = vnir_mask == k
            assert (labels[inside] == MATERIAL_IDS["sand"]).mean() > 0.9
            means.append(float(np.nanmean(moisture[inside])))
        assert np.all(np.diff(means) < 0)  # box 1 wettest … box 9 dry
        np.testing.assert_allclose(means, BOX_MOISTURE_PCT, atol=1.0)
        assert (labels == MATERIAL_IDS["spectralon"]).any()
    assert not np.array_equal(masks[0], masks[1])  # the robot stopped at slightly different poses


@pytest.mark.extra("sim")
def test_wet_sand_darker_in_swir(bed: Path) -> None:
    mask = np.load(bed / "TESTBED" / "sim_testbed_0000_box_mask_swir.npy")
    refl = np.load(bed / "TRUTH" / "sim_testbed_0000_swir_reflectance.npy")
    wet, dry = refl[mask == 1].mean(axis=0), refl[mask == 9].mean(axis=0)
    assert np.all(wet < dry)


@pytest.mark.extra("sim")
def test_probe_readings(bed: Path) -> None:
    boxes = json.loads((bed / "TESTBED" / "boxes.json").read_text())["boxes"]
    assert [b["id"] for b in boxes] == list(range(1, 10))
    for box, truth in zip(boxes, BOX_MOISTURE_PCT, strict=True):
        readings = np.asarray(box["probe_readings_pct"])
        assert readings.shape == (N_PROBE_READINGS,)
        assert box["moisture_pct"] == truth
        assert np.all(readings >= 0)
        assert abs(readings.mean() - truth) < PROBE_MEAN_TOL_PCT
    assert np.ptp(boxes[0]["probe_readings_pct"]) > 0  # noisy, not copies of the truth


def test_probe_readings_are_seeded() -> None:
    a = probe_readings(np.random.default_rng(4))
    np.testing.assert_array_equal(a, probe_readings(np.random.default_rng(4)))
    assert not np.array_equal(a, probe_readings(np.random.default_rng(5)))
    assert a.shape == (9, N_PROBE_READINGS)


@pytest.mark.extra("sim")
def test_deterministic(bed: Path, tmp_path: Path) -> None:
    again = simulate_testbed(tmp_path / "b", preset="tiny", seed=0, captures=1, show_progress=False)
    for rel in ("TESTBED/boxes.json", "SWIR_RAW/sim_testbed_0000.npy", "TESTBED/sim_testbed_0000_box_mask_rgb.npy"):
        assert (again / rel).read_bytes() == (bed / rel).read_bytes()


def test_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="captures must be a positive integer"):
        simulate_testbed(tmp_path / "a", preset="tiny", captures=0)
    with pytest.raises(ConfigurationError, match="unknown day 'snow'"):
        simulate_testbed(tmp_path / "a", preset="tiny", day="snow")
    with pytest.raises(ConfigurationError, match="unknown preset"):
        simulate_testbed(tmp_path / "a", preset="big")


@pytest.mark.extra("sim")
def test_cli_testbed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = run(["simulate", "testbed", str(tmp_path / "t"), "--preset", "tiny", "--captures", "1"])
    assert code == 0
    assert "wrote 1 testbed captures of 9 boxes" in capsys.readouterr().out
    assert run(["simulate", "testbed", str(tmp_path / "u"), "--preset", "nope"]) == 2
    assert "Invalid value for '--preset': 'nope'" in capsys.readouterr().err
