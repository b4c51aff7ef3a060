"""Tests of the terrain/registration CLI: register, ndvi, moisture fit / predict."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.cli import run
from hyperdrive.io.npzio import CubeRecord, load_cube_npz, save_cube_npz
from hyperdrive.sensors.camera import load_camera

B = 8  # binning: small and fast
VNIR_SHAPE = (215 // B, 407 // B, 24)
SWIR_SHAPE = (168 // B, 211 // B, 9)


def _cubes(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return rng.random(VNIR_SHAPE).astype(np.float32) + 0.1, rng.random(SWIR_SHAPE).astype(np.float32) + 0.1


def test_register_single_frame_and_ndvi(
    tmp_path: Path, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    v, s = _cubes(rng)
    np.save(tmp_path / "v.npy", v)
    np.save(tmp_path / "s.npy", s)
    np.save(tmp_path / "rgb.npy", np.zeros((2052 // B, 2464 // B, 3), np.uint8))
    out = tmp_path / "reg.npz"
    code = run(["register", str(tmp_path / "v.npy"), str(tmp_path / "s.npy"), "--rgb", str(tmp_path / "rgb.npy"),
                "--binning", str(B), "--out", str(out)])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    rec = load_cube_npz(out)
    assert rec.cube.shape[2] == 33
    assert np.all(np.diff(rec.wavelength_nm) > 0)
    assert (tmp_path / "reg_rgb.png").is_file()
    assert "registered" in capsys.readouterr().out
    code = run(["ndvi", str(out), "--out", str(tmp_path / "ndvi")])
    assert code == 0, capsys.readouterr().err
    with np.load(tmp_path / "ndvi" / "reg_ndvi.npz") as z:
        assert z["ndvi"].shape == rec.cube.shape[:2]
        assert z["vegetation"].dtype == bool
    assert (tmp_path / "ndvi" / "reg_ndvi.png").is_file()
    assert (tmp_path / "ndvi" / "reg_vegetation.png").is_file()


def test_register_run_folder(tmp_path: Path, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]) -> None:
    wl_v, wl_s = load_camera("vnir").wavelength_nm, load_camera("swir").wavelength_nm
    for k in range(2):
        v, s = _cubes(rng)
        save_cube_npz(tmp_path / "run" / "VNIR_REFLECTANCE" / f"f{k}.npz", CubeRecord(v, wl_v))
        save_cube_npz(tmp_path / "run" / "SWIR_REFLECTANCE" / f"f{k}.npz", CubeRecord(s, wl_s))
    (tmp_path / "run" / "SWIR_REFLECTANCE" / "f0.npz").rename(tmp_path / "run" / "SWIR_REFLECTANCE" / "f9.npz")
    code = run(["register", str(tmp_path / "run"), "--binning", str(B), "--out", str(tmp_path / "out")])
    assert code == 0, capsys.readouterr().err
    manifest = json.loads((tmp_path / "out" / "registration.json").read_text())
    assert list(manifest["frames"]) == ["f1"]
    assert manifest["skipped"] == ["f0", "f9"]
    assert load_cube_npz(tmp_path / "out" / "REGISTERED" / "f1.npz").cube.shape[2] == 33


def test_moisture_fit_and_predict(tmp_path: Path, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]) -> None:
    wl = np.array([670.0, 900.0, 1122.0, 1300.0, 1466.0])
    loss = np.array([0.002, 0.003, 0.004, 0.008, 0.012])
    moist = {1: 45.0, 2: 20.0, 3: 0.0}
    mask = np.repeat(np.arange(1, 4), 20 * 30).reshape(60, 30)
    m_pct = np.vectorize(moist.get)(mask).astype(float)
    cube = 0.4 * (1 - loss * m_pct[..., None]) * (1 + 0.002 * rng.standard_normal((60, 30, 5)))
    save_cube_npz(tmp_path / "bed.npz", CubeRecord(cube.astype(np.float32), wl))
    np.save(tmp_path / "mask.npy", mask)
    (tmp_path / "boxes.json").write_text(
        json.dumps({"boxes": [{"id": k, "moisture_pct": v} for k, v in moist.items()]})
    )
    model = tmp_path / "model.json"
    code = run(["moisture", "fit", str(tmp_path / "bed.npz"), "--mask", str(tmp_path / "mask.npy"),
                "--boxes", str(tmp_path / "boxes.json"), "--out", str(model)])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert "R²" in capsys.readouterr().out
    doc = json.loads(model.read_text())
    assert doc["models"]["sand"]["r2"] > 0.95
    code = run(
        ["moisture", "predict", str(tmp_path / "bed.npz"), "--model", str(model), "--out", str(tmp_path / "pred")]
    )
    assert code == 0, capsys.readouterr().err
    with np.load(tmp_path / "pred" / "bed_moisture.npz") as z:
        pred = z["moisture_pct"]
        np.testing.assert_allclose([pred[mask == k].mean() for k in (1, 2, 3)], [45, 20, 0], atol=3)
        assert (z["moisture_class"][mask == 3] == 0).mean() > 0.9
    assert (tmp_path / "pred" / "bed_moisture.png").is_file()


def test_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["register", str(tmp_path / "a.npy"), str(tmp_path / "b.npy"), "--out", str(tmp_path / "o")]) == 2
    assert "no such cube file" in capsys.readouterr().err
    assert run(["register", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "not a calibrated run" in capsys.readouterr().err
    assert run(["register", str(tmp_path), "--out", str(tmp_path / "o"), "--format", "tiff"]) == 2
    assert "Invalid value for '--format': 'tiff'" in capsys.readouterr().err
    np.save(tmp_path / "flat.npy", np.zeros((4, 4)))
    assert run(["ndvi", str(tmp_path / "flat.npy"), "--out", str(tmp_path / "o")]) == 2
    assert "expected a (rows, cols, bands)" in capsys.readouterr().err
    assert run(["moisture", "predict", str(tmp_path / "flat.npy"), "--model", str(tmp_path / "m.json"),
                "--out", str(tmp_path / "o")]) == 2  # fmt: skip
    assert "no such moisture-model file" in capsys.readouterr().err
