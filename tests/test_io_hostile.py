"""Each defect the reader fuzzing campaign found, rebuilt in code and checked for its exact error.

Cases that used to hang (FIFOs, huge declared sizes) run in a forked child with a time limit
(the fuzz harness's ``run_one``), so a regression fails instead of blocking the suite.
"""

from __future__ import annotations

import json
import os
import re
import sqlite3
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import fuzz_harness
from hyperdrive.errors import CampaignError, HyperdriveError, SensorFileError
from hyperdrive.io.campaign import open_campaign
from hyperdrive.io.dataset import camera_items, open_dataset
from hyperdrive.io.envi import load_cube_envi
from hyperdrive.io.errors import BagError, CubeFileError, DatasetError, FrameError, RawFrameError
from hyperdrive.io.npzio import load_cube_npz
from hyperdrive.io.rawframe import header_for, read_raw_frame, read_raw_header, write_raw_frame
from hyperdrive.sensors.camera import load_camera

fz = fuzz_harness.load()

#: per-case limit for inputs that used to hang [s] (generous: the machine may be busy)
CASE_TIMEOUT_S = 60.0


def _bounded(read: Callable[[Path], None], path: Path, *documented: type[HyperdriveError]) -> fz.Outcome:
    """Run ``read(path)`` in a forked child under the harness's time and memory limits."""
    reader = fz.Reader("case", lambda d, rng: d, read, documented)
    return fz.run_one(reader, path, "case", CASE_TIMEOUT_S)


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


# -- raw frame + sidecar ---------------------------------------------------------------------------
def _edit_attr(xml: Path, name: str, value: str) -> None:
    text = xml.read_text()
    xml.write_text(re.sub(rf'{name}="[^"]*"', f'{name}="{value}"', text, count=1))


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("nr_rows", "1000000000", r"nr_rows=1000000000.0 must be an integer in \[1, 65536\]"),
        ("nr_cols", "1e400", "nr_cols of <data_format>.* is not finite"),
        ("saturation_value", "nan", "saturation_value of <data_format>.* is not finite"),
        ("saturation_value", "9000", r"saturation_value=9000.0 must be > 0 and ≤ max_value=8191.0"),
        ("saturation_value", "-1", "must be > 0"),
        ("max_value", "inf", "not finite"),
        ("no_data_value", "nan", "not finite"),
        ("integration_time_ms", "0", "integration_time_ms=0.0 must be > 0"),
        ("byte_depth", "4.5", "byte_depth=4.5 must be an integer"),
        ("offset_sensor_x", "-3", "offset_sensor_x=-3.0 must be an integer"),
        ("acquisition_time", "2023-02-08T23:07:27.-5Z", "fractional second"),
    ],
)
def test_sidecar_numbers_validated(tmp_path: Path, name: str, value: str, match: str) -> None:
    raw = fz._seed_raw(tmp_path, _rng())
    _edit_attr(raw.with_name("frame.raw.xml"), name, value)
    with pytest.raises(RawFrameError, match=match):
        read_raw_frame(raw)


def test_sidecar_with_unknown_encoding(tmp_path: Path) -> None:
    raw = fz._seed_raw(tmp_path, _rng())
    xml = raw.with_name("frame.raw.xml")
    xml.write_bytes(xml.read_bytes().replace(b'encoding="utf-8"', b'encoding="utf-inf"'))
    with pytest.raises(RawFrameError, match=r"cannot read the sidecar .*unknown encoding"):
        read_raw_frame(raw)


def test_sidecar_properties_validated(tmp_path: Path) -> None:
    frame = np.zeros((2, 3), np.float32)
    header = header_for(frame, integration_time_ms=5.0, timestamp_ns=0, saturation_value=10.0, sensor_bit_depth=13)
    _, xml = write_raw_frame(tmp_path / "f", frame, header)
    xml.write_text(xml.read_text().replace('name="sensor bit depth" value="13"', 'name="sensor bit depth" value="99"'))
    with pytest.raises(RawFrameError, match=r"sensor bit depth=99\.0 must be an integer in"):
        read_raw_header(xml)


def test_real_swir_sidecar_saturation_value_is_exposed(tmp_path: Path) -> None:
    """The SWIR camera saturates at 7100 counts (its sidecar), not 2**13 - 1 = 8191."""
    from importlib import resources

    sidecar = resources.files("hyperdrive.data.hyper_drive").joinpath("blank_imec.raw.xml").read_bytes()
    (tmp_path / "swir.raw.xml").write_bytes(sidecar)
    np.zeros((512, 640), np.float32).tofile(tmp_path / "swir.raw")
    frame = read_raw_frame(tmp_path / "swir.raw")
    assert frame.saturation_value == 7100.0
    assert frame.header.max_value == 8191.0
    assert load_camera("swir").saturation_count == 8191  # the ADC maximum
    assert load_camera("swir").saturation_value == 7100  # what calibration uses (D_I and the saturation flag)
    assert load_camera("vnir").saturation_value == load_camera("vnir").saturation_count == 1023


@pytest.mark.extra("sim")
def test_campaigns_and_models_use_the_sidecar_saturation(tmp_path: Path) -> None:
    from hyperdrive.calibration.models import train_white_model
    from hyperdrive.io.campaign import open_campaign
    from hyperdrive.simulation.campaign import simulate_campaign

    c = open_campaign(simulate_campaign(tmp_path / "s.zarr", camera="swir", preset="tiny", show_progress=False))
    assert c.camera_saturation_count == 7100
    model = train_white_model(c, "physical", show_progress=False)
    assert model.preprocessing.camera_saturation_count == 7100  # recorded in the model file
    raw = np.full(model.cube_shape, 7200.0, np.float32)  # above the saturation value, below the ADC maximum
    refl, mask = model.reflectance(raw, model.predict(c.load_small("spectrometer_counts")[0], 50.0), return_mask=True)
    assert np.all(np.isnan(refl))
    assert np.all(mask != 0)


@pytest.mark.parametrize("kind", ["fifo", "devzero"])
def test_raw_pixel_file_must_be_regular(tmp_path: Path, kind: str) -> None:
    raw = fz._seed_raw(tmp_path, _rng())
    raw.unlink()
    if kind == "fifo":
        os.mkfifo(raw)
    else:
        raw.symlink_to("/dev/zero")
    out = _bounded(read_raw_frame, raw, RawFrameError)  # type: ignore[arg-type]
    assert out.status == "refused", out
    assert "raw pixel file is a FIFO, socket or device, not a regular file" in out.detail


# -- camera XML ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("tag", "value", "match"),
    [
        ("bit_depth", str(2**63), r"<bit_depth> .* expected an integer in \[1, 32\]"),
        ("bit_depth", "nan", "not a finite number"),
        ("height_px", "1e12", r"<height_px> .* expected an integer in \[1, 65536\]"),
        ("overall_gain", "-2", "overall_gain and full_well_capacity_e must be > 0"),
    ],
)
def test_camera_numbers_validated(tmp_path: Path, tag: str, value: str, match: str) -> None:
    path = fz._seed_camera(tmp_path, _rng())
    text = path.read_text()
    assert f"<{tag}>" in text
    path.write_text(re.sub(rf"<{tag}>[^<]*</{tag}>", f"<{tag}>{value}</{tag}>", text, count=1))
    out = _bounded(fz._read_camera, path, SensorFileError)
    assert out.status == "refused", out
    assert re.search(match, out.detail), out.detail


def test_camera_filter_area_inside_sensor(tmp_path: Path) -> None:
    path = fz._seed_camera(tmp_path, _rng())
    text = path.read_text()
    path.write_text(re.sub(r"<offset_x>[^<]*</offset_x>", "<offset_x>60000</offset_x>", text, count=1))
    with pytest.raises(SensorFileError, match=r"filter area .* inside the 512×640 sensor"):
        load_camera(path)


# -- npz -------------------------------------------------------------------------------------------
def test_npz_zip_bomb_refused_before_inflating(tmp_path: Path) -> None:
    path = fz._seed_npz(tmp_path, _rng())
    fz._npz_bomb(path, _rng(1))
    out = _bounded(load_cube_npz, path, CubeFileError)  # type: ignore[arg-type]
    assert out.status == "refused", out
    assert "uncompressed, more than max_bytes" in out.detail
    assert out.peak_bytes < 16 << 20


def test_npz_entry_header_must_match_its_size(tmp_path: Path) -> None:
    import zipfile

    path = fz._seed_npz(tmp_path, _rng())
    with zipfile.ZipFile(path) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    entries["cube.npy"] = entries["cube.npy"].replace(b"(4, 5, 3)", b"(4, 5, 9)")
    with zipfile.ZipFile(path, "w") as z:
        for n, v in entries.items():
            z.writestr(n, v)
    with pytest.raises(CubeFileError, match=r"entry 'cube' declares shape \(4, 5, 9\) .* holds 240 bytes"):
        load_cube_npz(path)


def test_npz_nan_wavelengths_refused(tmp_path: Path) -> None:
    from hyperdrive.io.npzio import save_cube_npz

    rec = fz._record(_rng())
    path = save_cube_npz(tmp_path / "c.npz", rec)
    import zipfile

    with zipfile.ZipFile(path) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    buf = __import__("io").BytesIO()
    np.save(buf, np.array([700.0, np.nan, 900.0]))
    entries["wavelength_nm.npy"] = buf.getvalue()
    with zipfile.ZipFile(path, "w") as z:
        for n, v in entries.items():
            z.writestr(n, v)
    with pytest.raises(CubeFileError, match="'wavelength_nm' holds NaN or inf"):
        load_cube_npz(path)


# -- dataset folder --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("timestamp_ns", "abc", r"METADATA 'timestamp_ns' = 'abc' must be an integer \[ns\]"),
        ("swir_shape", 5, r"METADATA 'swir_shape' = 5 must be \[rows, cols, bands\]"),
        ("swir_shape", [4, 5, 10**9], "three integers in 1–65536"),
        ("swir_integration_time_ms", "fast", r"must be a number > 0 \[ms\]"),
        ("nir_integration_time_ms", -1, r"must be a number > 0 \[ms\]"),
    ],
)
def test_wrong_typed_metadata_is_a_frame_error(tmp_path: Path, key: str, value: object, match: str) -> None:
    root = fz._seed_dataset(tmp_path, _rng())
    meta_path = root / "METADATA" / "bag_1.json"
    meta = json.loads(meta_path.read_text())
    meta[key] = value
    meta_path.write_text(json.dumps(meta))
    items = list(camera_items(open_dataset(root)))
    assert [i.frame for i in items] == ["bag_0", "bag_1"]
    items[0].load_cube()  # the good frame is unaffected
    with pytest.raises(FrameError, match=match):
        items[1].load_cube()


def test_npy_header_declaring_a_huge_cube(tmp_path: Path) -> None:
    root = fz._seed_dataset(tmp_path, _rng())
    path = root / "SWIR_RAW" / "bag_0.npy"
    data = path.read_bytes()
    path.write_bytes(data.replace(b"(180,)", b"(10000000000,)"))
    out = _bounded(lambda p: open_dataset(p)["bag_0"].cube("swir"), root, DatasetError, FrameError)
    assert out.status == "refused", out
    assert "header declares shape (10000000000,)" in out.detail
    assert out.peak_bytes < 16 << 20


def test_fifo_in_dataset_is_reported_and_skipped_by_calibrate(tmp_path: Path) -> None:
    """A FIFO used to block `hyperdrive calibrate` forever; now that frame fails, the rest is calibrated."""
    from test_pipeline_batch import FakeModel, _dataset

    root, _ = _dataset(tmp_path, _rng(), {"vnir": FakeModel("vnir"), "swir": FakeModel("swir")})
    cube = root / "SWIR_RAW" / "bagA_2.npy"
    cube.unlink()
    os.mkfifo(cube)
    meta = root / "METADATA" / "bagA_1.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "timestamp_ns": "abc"}))

    def run(out: Path) -> None:
        from hyperdrive.pipeline.batch.run import calibrate_run

        s = calibrate_run(root, out_dir=out, vnir_model=FakeModel("vnir"), swir_model=FakeModel("swir"))
        manifest = json.loads((out / "manifest.json").read_text())
        failed = {
            (frame, cam): entry["error"]
            for frame, slot in manifest["frames"].items()
            for cam, entry in slot["cameras"].items()
            if entry["status"] == "failed"
        }
        assert (s.done, s.failed) == (5, 3), failed
        assert any("bagA_2.npy: .npy array is a FIFO" in e for e in failed.values()), failed
        assert sum("'timestamp_ns' = 'abc'" in e for e in failed.values()) == 2, failed

    out = _bounded(run, tmp_path / "out")
    assert out.status == "accepted", out


# -- campaign store --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("var", "axis", "size", "match"),
    [
        ("camera_dark_counts", 0, 10**6, "declares 1000000 dark captures"),
        ("spectrometer_dark_counts", 0, 10**9, "entries"),
        ("sample", 0, 10**6, "'time' declares 1000000 entries in 500000 chunks but 2 are stored"),
    ],
)
def test_campaign_declared_sizes_checked(tmp_path: Path, var: str, axis: int, size: int, match: str) -> None:
    store = fz._seed_campaign(tmp_path, _rng())
    for path in sorted(store.glob("*/zarr.json")):  # ``sample``: every per-sample variable at once
        meta = json.loads(path.read_text())
        if path.parent.name == var or meta["dimension_names"][0] == var:
            meta["shape"][axis] = size
            path.write_text(json.dumps(meta))
    out = _bounded(fz._read_campaign, store, CampaignError)
    assert out.status == "refused", out
    assert match in out.detail, out.detail


@pytest.mark.parametrize("var", ["camera_integration_time_ms", "camera_counts", "camera_dark_counts"])
def test_campaign_damaged_chunk_is_a_campaign_error(tmp_path: Path, var: str) -> None:
    store = fz._seed_campaign(tmp_path, _rng())
    chunk = next(p for p in sorted((store / var / "c").rglob("*")) if p.is_file())
    chunk.write_bytes(b"\x28\xb5\x2f\xfd" + b"\x00garbage" * 4)
    with pytest.raises(CampaignError, match=rf"{var}.*cannot read .*the store is damaged"):
        fz._read_campaign(store)


def test_campaign_fifo_refused(tmp_path: Path) -> None:
    store = fz._seed_campaign(tmp_path, _rng())
    (store / "time" / "zarr.json").unlink()
    os.mkfifo(store / "time" / "zarr.json")
    out = _bounded(open_campaign, store, CampaignError)  # type: ignore[arg-type]
    assert out.status == "refused", out
    assert "is a FIFO" in out.detail


# -- bags ------------------------------------------------------------------------------------------
def test_mcap_record_length_checked(tmp_path: Path) -> None:
    bag = fz._seed_bag("ros2-mcap")(tmp_path, _rng())
    mcap = next(bag.glob("*.mcap"))
    raw = bytearray(mcap.read_bytes())
    struct.pack_into("<Q", raw, 9, 2**62)  # the header record's length
    mcap.write_bytes(bytes(raw))
    out = _bounded(fz._read_bag, bag, BagError)
    assert out.status == "refused", out
    assert "record at byte 8: record of 4611686018427387904 bytes runs past the end" in out.detail


def test_ros1_chunk_size_checked(tmp_path: Path) -> None:
    bag = fz._seed_bag("ros1")(tmp_path, _rng())
    raw = bytearray(bag.read_bytes())
    at = raw.find(b"size=") + 5
    struct.pack_into("<I", raw, at, 2**32 - 1)
    bag.write_bytes(bytes(raw))
    with pytest.raises(BagError, match="chunk declares 4294967295 bytes uncompressed"):
        fz._read_bag(bag)


def test_rosbag2_metadata_of_the_wrong_type(tmp_path: Path) -> None:
    bag = fz._seed_bag("ros2-sqlite3")(tmp_path, _rng())
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    assert "message_count: 2" in text
    meta.write_text(text.replace("message_count: 2", "message_count: abc", 1))
    with pytest.raises(BagError, match=r"declares message count 'abc'; the bag metadata is corrupt"):
        fz._read_bag(bag)


def test_sqlite_corruption_is_a_bag_error(tmp_path: Path) -> None:
    bag = fz._seed_bag("ros2-sqlite3")(tmp_path, _rng())
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        page = con.execute("PRAGMA page_size").fetchone()[0]
    raw = bytearray(db.read_bytes())
    for start in range(page, len(raw), page):  # every page after the schema: B-tree headers wrecked
        raw[start : start + 12] = b"\xff" * 12
    db.write_bytes(bytes(raw))
    with pytest.raises(BagError, match="drive"):
        fz._read_bag(bag)


# -- ENVI ------------------------------------------------------------------------------------------
def test_envi_nan_wavelength_refused(tmp_path: Path) -> None:
    hdr = fz._seed_envi(tmp_path, _rng())
    text = hdr.read_text()
    hdr.write_text(re.sub(r"wavelength = \{[^}]*\}", "wavelength = {700.0, nan, 900.0}", text))
    with pytest.raises(CubeFileError, match="'wavelength' holds NaN or inf"):
        load_cube_envi(hdr)


def test_envi_mask_errors_inside_the_error_handling(tmp_path: Path) -> None:
    hdr = fz._seed_envi(tmp_path, _rng())
    mask_hdr = hdr.with_name("cube_mask.hdr")
    mask_hdr.write_text(mask_hdr.read_text().replace("lines = 4", "lines = 4000000"))
    with pytest.raises(CubeFileError, match=r"cube_mask.img: header declares 4000000 lines"):
        load_cube_envi(hdr)
    mask_hdr.write_text("ENVI\nnot a header {")
    with pytest.raises(CubeFileError, match="cannot read ENVI mask header"):
        load_cube_envi(hdr)
