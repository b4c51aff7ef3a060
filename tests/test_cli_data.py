"""End-to-end error handling of ``hyperdrive demosaic`` and ``hyperdrive calibrate`` on corrupt inputs.

Every user error prints exactly one line ``hyperdrive: error: …`` on stderr naming the file, and
exits with code 2 — never a traceback.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.cli import EXIT_USER_ERROR, run
from hyperdrive.io.rawframe import header_for, write_raw_frame
from hyperdrive.io.rosbag import BagWriter
from hyperdrive.sensors.camera import load_camera


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> str:
    code = run(argv)
    err = capsys.readouterr().err
    assert code == EXIT_USER_ERROR, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("hyperdrive: error: ")
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def raw_frame(tmp_path: Path) -> Path:
    cam = load_camera("swir")
    frame = np.full((cam.sensor_rows, cam.sensor_cols), 100.0, np.float32)
    raw, _ = write_raw_frame(
        tmp_path / "f", frame, header_for(frame, integration_time_ms=1.0, timestamp_ns=1, saturation_value=8191)
    )
    return raw


def test_demosaic_corrupt_inputs(tmp_path: Path, raw_frame: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "c.npz")
    base = ["demosaic", str(raw_frame), "--camera", "swir", "--out", out]
    # longer than its header says
    raw_frame.write_bytes(raw_frame.read_bytes() + b"\0" * 8)
    _one_line_error(capsys, base, str(raw_frame), "longer than its header says")
    # header / size mismatch: the other camera's size
    _one_line_error(capsys, ["demosaic", str(raw_frame), "--camera", "vnir", "--out", out], "longer than")
    raw_frame.write_bytes(raw_frame.read_bytes()[:-8])
    assert run(base) == 0
    capsys.readouterr()
    _one_line_error(capsys, ["demosaic", str(raw_frame), "--camera", "vnir", "--out", out], "(1088, 2048)")
    # a sidecar that is not XML
    sidecar = raw_frame.with_name(raw_frame.name + ".xml")
    text = sidecar.read_text()
    sidecar.write_text(text[: len(text) // 2])
    _one_line_error(capsys, base, str(sidecar), "not well-formed XML")
    sidecar.unlink()
    _one_line_error(capsys, base, "no such raw-frame sidecar")
    # a .npy that is not an array file, and one of the wrong size
    bad = tmp_path / "bad.npy"
    bad.write_bytes(b"not numpy")
    _one_line_error(capsys, ["demosaic", str(bad), "--camera", "swir", "--out", out], str(bad), "cannot read")
    np.save(bad, np.zeros((5, 5), np.float32))
    _one_line_error(capsys, ["demosaic", str(bad), "--camera", "swir", "--out", out], "shape (5, 5)")
    _one_line_error(capsys, ["demosaic", str(bad), "--camera", "bogus", "--out", out], "no such camera")
    np.save(bad, np.zeros((512, 640), np.float32))
    _one_line_error(
        capsys, ["demosaic", str(bad), "--camera", "swir", "--out", out, "--correction", "x"], "no correction 'x'"
    )


@pytest.fixture(scope="module")
def swir_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hyperdrive.calibration.models import train_white_model
    from hyperdrive.simulation.campaign import simulate_campaign

    root = tmp_path_factory.mktemp("model")
    simulate_campaign(root / "swir.zarr", camera="swir", preset="tiny", seed=1, show_progress=False)
    return train_white_model(root / "swir.zarr", "mlr", show_progress=False, seed=0).save(root / "swir.npz")


@pytest.mark.extra("sim")
def test_calibrate_corrupt_inputs(tmp_path: Path, swir_model: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = ["--swir-model", str(swir_model), "--out", str(tmp_path / "out")]
    # a bag that is not a bag
    garbage = tmp_path / "garbage.bag"
    garbage.write_bytes(b"#ROSBAG V2.0\n" + b"\x00\xff" * 64)
    _one_line_error(capsys, ["calibrate", str(garbage), *model], str(garbage), "cannot open bag")
    # a bag with an unknown message type on a camera topic
    odd = tmp_path / "odd.bag"
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with BagWriter(odd, format="ros1") as w:
        w.store = store
        w.write("/imec/data_cube", store.types["std_msgs/msg/String"](data="x"), 5)
    _one_line_error(capsys, ["calibrate", str(odd), *model], str(odd), "unknown message type")
    # a corrupt model file
    bad_model = tmp_path / "bad.npz"
    bad_model.write_bytes(swir_model.read_bytes()[:100])
    _one_line_error(capsys, ["calibrate", str(garbage), "--swir-model", str(bad_model)], str(bad_model))
    # a dataset whose METADATA is not JSON
    root = tmp_path / "ds"
    (root / "SWIR_RAW").mkdir(parents=True)
    (root / "METADATA").mkdir()
    np.save(root / "SWIR_RAW" / "b_0.npy", np.zeros((21, 26, 9), np.float32))
    (root / "METADATA" / "b_0.json").write_text("{not json")
    _one_line_error(capsys, ["calibrate", str(root), *model], "b_0.json", "METADATA")
    # bad options
    _one_line_error(capsys, ["calibrate", str(tmp_path / "nothing"), *model], "not a dataset folder")
    _one_line_error(
        capsys, ["calibrate", str(root), *model, "--bag-out", str(tmp_path / "o.bag"), "--bag-format", "zip"], "zip"
    )


@pytest.mark.extra("sim")
def test_calibrate_bad_frames_are_reported_not_fatal(
    tmp_path: Path, swir_model: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "ds"
    for folder in ("SWIR_RAW", "SOLAR_SPECTRA", "METADATA"):
        (root / folder).mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(3):
        np.save(root / "SWIR_RAW" / f"b_{i}.npy", rng.uniform(500, 3000, (21, 26, 9)).astype(np.float32))
        np.save(root / "SOLAR_SPECTRA" / f"b_{i}.npy", rng.uniform(2e4, 4e4, 384).astype(np.float32))
        (root / "METADATA" / f"b_{i}.json").write_text(json.dumps({"swir_shape": [21, 26, 9]}))
    (root / "SWIR_RAW" / "b_1.npy").write_bytes(b"\x93NUMPY truncated")  # corrupt cube
    spectrum = np.load(root / "SOLAR_SPECTRA" / "b_2.npy")
    spectrum[300] = np.nan
    np.save(root / "SOLAR_SPECTRA" / "b_2.npy", spectrum)  # NaN spectrum
    code = run(["calibrate", str(root), "--swir-model", str(swir_model), "--out", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert code == 0
    assert "Traceback" not in captured.err
    assert "3 camera frames: 1 done" in captured.out
    assert "2 failed" in captured.out
    warnings = captured.err.strip().splitlines()
    assert len(warnings) == 2
    assert "b_1.npy" in warnings[0]
    assert "b_2" in warnings[1]
    assert "NaN" in warnings[1]
