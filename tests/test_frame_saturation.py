"""A frame whose own sidecar states a saturation other than the white model's is flagged at the frame's.

The model's count D_I normalizes (the white is in counts / D_I of the model, eq. 19), so it stays;
only the flagging threshold follows the frame: the frame's sidecar is the truth for that frame.
"""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive.calibration.reflectance import INVALID_SATURATED, reflectance
from hyperdrive.cli import run
from hyperdrive.errors import InputError
from hyperdrive.io.errors import FrameError
from hyperdrive.io.npzio import CubeRecord, load_cube_npz, save_cube_npz
from hyperdrive.io.rawframe import header_for, write_raw_frame
from hyperdrive.pipeline.batch.run import calibrate_run
from hyperdrive.sensors.camera import load_camera
from test_pipeline_batch import SATURATION, SHAPES, FakeModel, _dataset

FRAME_SATURATION = 7100.0  # the real SWIR camera's sidecar; its bit depth gives 8191


def test_reflectance_flags_at_the_frame_saturation_and_normalizes_with_the_model_count() -> None:
    raw = np.array([[[100.0, 7000.0, 7100.0, 7500.0, 8191.0]]])
    args = {
        "saturation_count": 8191.0,
        "integration_time_ms": 1.0,
        "base_integration_time_ms": 1.0,
        "return_mask": True,
    }
    dark, white = np.zeros_like(raw), np.full_like(raw, 0.9)
    by_model, mask_model = reflectance(raw, dark, white, **args)
    by_frame, mask_frame = reflectance(raw, dark, white, saturated_at=FRAME_SATURATION, **args)
    assert (mask_model.ravel() & INVALID_SATURATED).astype(bool).tolist() == [False, False, False, False, True]
    assert (mask_frame.ravel() & INVALID_SATURATED).astype(bool).tolist() == [False, False, True, True, True]
    np.testing.assert_array_equal(by_frame.ravel()[:2], by_model.ravel()[:2])  # same normalization below it
    assert np.isnan(by_frame.ravel()[2:]).all()
    with pytest.raises(InputError, match="saturated_at"):
        reflectance(raw, dark, white, saturated_at=float("nan"), **args)


def _sidecar(root, name: str, saturation: float) -> None:
    frame = np.zeros((8, 10), np.float32)
    header = header_for(frame, integration_time_ms=1.0, timestamp_ns=1, saturation_value=saturation, max_value=8191)
    (root / "RAW").mkdir(exist_ok=True)
    write_raw_frame(root / "RAW" / f"{name}_swir", frame, header)


def test_dataset_frame_with_its_own_sidecar_is_flagged_at_its_saturation(tmp_path, rng) -> None:
    models = {"vnir": FakeModel("vnir"), "swir": FakeModel("swir")}
    assert SATURATION["swir"] == 8191.0  # the model's count, from the bit depth
    root, _ = _dataset(tmp_path, rng, models, n=2)
    for name in ("bagA_0", "bagA_1"):  # one count between the frame's 7100 and the model's 8191
        path = root / "SWIR_RAW" / f"{name}.npy"
        cube = np.load(path)
        cube[4] = 7500.0
        np.save(path, cube)
    _sidecar(root, "bagA_0", FRAME_SATURATION)  # bagA_1 has none: the model's count applies
    out = tmp_path / "out"
    summary = calibrate_run(root, out_dir=out, vnir_model=models["vnir"], swir_model=models["swir"])
    assert summary.done == 4
    own = load_cube_npz(out / "SWIR_REFLECTANCE" / "bagA_0.npz")
    other = load_cube_npz(out / "SWIR_REFLECTANCE" / "bagA_1.npz")
    assert own.mask is not None
    assert other.mask is not None
    assert own.mask.reshape(-1)[4] & INVALID_SATURATED
    assert np.isnan(own.cube.reshape(-1)[4])
    assert not other.mask.reshape(-1)[4] & INVALID_SATURATED
    assert np.isfinite(other.cube.reshape(-1)[4])
    assert own.metadata["saturation_count"] == FRAME_SATURATION
    assert own.metadata["saturation_source"] == "frame"
    assert other.metadata["saturation_count"] == 8191.0
    assert other.metadata["saturation_source"] == "model"


def test_a_bad_sidecar_fails_that_frame_only(tmp_path, rng) -> None:
    models = {"vnir": FakeModel("vnir"), "swir": FakeModel("swir")}
    root, _ = _dataset(tmp_path, rng, models, n=2)
    (root / "RAW").mkdir()
    (root / "RAW" / "bagA_0_swir.raw.xml").write_text("<not a sidecar")
    summary = calibrate_run(root, out_dir=tmp_path / "out", vnir_model=models["vnir"], swir_model=models["swir"])
    assert summary.failed == 1  # bagA_0's SWIR frame; its VNIR frame and bagA_1 are calibrated
    assert summary.done == 3
    assert any("bagA_0" in w and "bagA_0_swir.raw.xml" in w for w in summary.warnings)


def _cube_and_spectrum(tmp_path, rng, saturation):
    cube = rng.uniform(100, 6000, SHAPES["swir"]).astype(np.float32)
    cube[0, 0, 0] = 7500.0
    meta = {} if saturation is None else {"saturation_value": saturation}
    wl = load_camera("swir").wavelength_nm
    save_cube_npz(tmp_path / "c.npz", CubeRecord(cube, wl, None, units="counts", metadata=meta))
    np.save(tmp_path / "s.npy", rng.uniform(20000, 40000, 128).astype(np.float32))
    return tmp_path / "c.npz", tmp_path / "s.npy"


@pytest.mark.parametrize(("saturation", "flagged"), [(None, False), (FRAME_SATURATION, True), (8191.0, False)])
def test_single_cube_uses_the_saturation_its_record_states(tmp_path, rng, saturation, flagged) -> None:
    cube, spectrum = _cube_and_spectrum(tmp_path, rng, saturation)
    out = tmp_path / "out"
    calibrate_run(None, out_dir=out, swir_model=FakeModel("swir"), cube=cube, spectrum=spectrum)
    (written,) = (out / "SWIR_REFLECTANCE").glob("*.npz")
    got = load_cube_npz(written)
    assert got.mask is not None
    assert bool(got.mask[0, 0, 0] & INVALID_SATURATED) is flagged


@pytest.mark.parametrize("bad", ["abc", "nan", "inf", -5.0, 0.0, True, [7100]])
def test_single_cube_with_a_bad_saturation_is_refused_naming_it(tmp_path, rng, bad) -> None:
    cube, spectrum = _cube_and_spectrum(tmp_path, rng, bad)
    with pytest.raises(FrameError, match="saturation_value"):
        calibrate_run(None, out_dir=tmp_path / "out", swir_model=FakeModel("swir"), cube=cube, spectrum=spectrum)


def test_demosaic_records_the_sidecar_saturation(tmp_path) -> None:
    cam = load_camera("swir")
    frame = np.full((cam.sensor_rows, cam.sensor_cols), 7500.0, np.float32)
    raw, _ = write_raw_frame(
        tmp_path / "f",
        frame,
        header_for(frame, integration_time_ms=1.0, timestamp_ns=1, saturation_value=FRAME_SATURATION, max_value=8191),
    )
    assert run(["demosaic", str(raw), "--camera", "swir", "--out", str(tmp_path / "c.npz")]) == 0
    got = load_cube_npz(tmp_path / "c.npz")
    assert got.metadata["saturation_value"] == FRAME_SATURATION
    assert got.mask is not None
    assert got.mask.all()  # 7500 ≥ the frame's 7100 everywhere
