"""Tests of hyperdrive.io.rawframe: vendor sidecar parsing, size checks, round trips."""

from __future__ import annotations

import shutil
from importlib import resources

import numpy as np
import pytest

from hyperdrive.errors import InputError
from hyperdrive.io.errors import RawFrameError
from hyperdrive.io.rawframe import (
    RawFrameHeader,
    header_for,
    raw_paths,
    read_raw_frame,
    read_raw_header,
    write_raw_frame,
)

# 2023-02-08T23:08:30.763760Z, computed by hand: 19396 days · 86400 s + 23:08:30 → 1675897710 s
BLANK_XIMEA_NS = 1_675_897_710_763_760_000


@pytest.fixture
def blank_ximea(tmp_path):
    src = resources.files("hyperdrive.data.hyper_drive").joinpath("blank_ximea.raw.xml")
    dst = tmp_path / "frame.raw.xml"
    dst.write_bytes(src.read_bytes())
    return dst


def test_vendor_sidecar_fields(blank_ximea):
    h = read_raw_header(blank_ximea)
    assert (h.rows, h.cols, h.byte_depth, h.data_type) == (1088, 2048, 4, "float")
    assert h.max_value == 1023
    assert h.saturation_value == 1023
    assert h.integration_time_ms == pytest.approx(10.049)
    assert h.timestamp_ns == BLANK_XIMEA_NS
    assert h.temperature_c == pytest.approx(42.5)
    assert h.sensor_bit_depth == 10
    assert h.properties["analog gain"].startswith("2.79")
    assert h.dtype == np.float32
    assert h.nbytes == 1088 * 2048 * 4


def test_imec_sidecar():
    path = resources.files("hyperdrive.data.hyper_drive").joinpath("blank_imec.raw.xml")
    with resources.as_file(path) as p:
        h = read_raw_header(p)
    assert (h.rows, h.cols, h.saturation_value, h.max_value, h.sensor_bit_depth) == (512, 640, 7100, 8191, 13)


def test_read_pixels_of_vendor_sidecar(blank_ximea, rng):
    pixels = rng.uniform(0, 1023, (1088, 2048)).astype("<f4")
    pixels.tofile(blank_ximea.with_name("frame.raw"))
    frame = read_raw_frame(blank_ximea.with_name("frame.raw"))
    np.testing.assert_array_equal(frame.pixels, pixels)
    assert frame.header.timestamp_ns == BLANK_XIMEA_NS


@pytest.mark.parametrize("dtype", [np.uint16, np.float32])
def test_round_trip(tmp_path, rng, dtype):
    frame = rng.integers(0, 8191, (12, 9)).astype(dtype)
    header = header_for(
        frame,
        integration_time_ms=1.25,
        timestamp_ns=1_700_000_000_123_456_789,
        saturation_value=7100,
        max_value=8191,
        temperature_c=25.5,
        sensor_bit_depth=13,
    )
    raw, xml = write_raw_frame(tmp_path / "a", frame, header)
    assert raw.name == "a.raw"
    assert xml.name == "a.raw.xml"
    back = read_raw_frame(xml)
    assert back.pixels.dtype == dtype
    np.testing.assert_array_equal(back.pixels, frame)
    assert back.header == header


def test_raw_paths():
    assert raw_paths("d/x.raw") == raw_paths("d/x.raw.xml") == raw_paths("d/x")
    assert raw_paths("d/x")[0].name == "x.raw"


def test_truncated_file(tmp_path):
    frame = np.zeros((4, 5), np.float32)
    raw, _ = write_raw_frame(
        tmp_path / "t", frame, header_for(frame, integration_time_ms=1, timestamp_ns=0, saturation_value=1023)
    )
    raw.write_bytes(raw.read_bytes()[:-7])
    with pytest.raises(RawFrameError, match=r"t\.raw: file is 73 bytes .* 80 bytes \(truncated\)"):
        read_raw_frame(raw)


def test_header_size_mismatch(tmp_path):
    frame = np.zeros((4, 5), np.uint16)
    raw, _ = write_raw_frame(
        tmp_path / "m", frame, header_for(frame, integration_time_ms=1, timestamp_ns=0, saturation_value=1023)
    )
    raw.write_bytes(np.zeros((6, 5), np.uint16).tobytes())
    with pytest.raises(RawFrameError, match=r"m\.raw: .*longer than its header says"):
        read_raw_frame(raw)


def test_missing_and_malformed(tmp_path, blank_ximea):
    with pytest.raises(RawFrameError, match=r"nope\.raw\.xml: no such raw-frame sidecar"):
        read_raw_header(tmp_path / "nope.raw")
    with pytest.raises(RawFrameError, match=r"frame\.raw: no such raw pixel file"):
        read_raw_frame(blank_ximea)
    bad = tmp_path / "bad.raw.xml"
    bad.write_text("<array><data_format")
    with pytest.raises(RawFrameError, match=r"bad\.raw\.xml: not well-formed XML"):
        read_raw_header(bad)
    text = blank_ximea.read_text().replace('integration_time_ms="10.048999999999999"', "")
    shutil.copy(blank_ximea, tmp_path / "noexp.raw.xml")
    (tmp_path / "noexp.raw.xml").write_text(text)
    with pytest.raises(RawFrameError, match="no 'integration_time_ms' attribute"):
        read_raw_header(tmp_path / "noexp.raw.xml")
    (tmp_path / "dt.raw.xml").write_text(blank_ximea.read_text().replace('data_type="float"', 'data_type="complex"'))
    with pytest.raises(RawFrameError, match="data_type 'complex'"):
        read_raw_header(tmp_path / "dt.raw.xml")
    (tmp_path / "tm.raw.xml").write_text(blank_ximea.read_text().replace("2023-02-08T23:08:30", "yesterday"))
    with pytest.raises(RawFrameError, match="not an ISO time"):
        read_raw_header(tmp_path / "tm.raw.xml")


def test_nan_pixels(tmp_path):
    frame = np.zeros((3, 3), np.float32)
    raw, _ = write_raw_frame(
        tmp_path / "n", frame, header_for(frame, integration_time_ms=1, timestamp_ns=0, saturation_value=1)
    )
    bad = frame.copy()
    bad[1, 1] = np.nan
    bad.tofile(raw)
    with pytest.raises(RawFrameError, match=r"n\.raw: pixel data holds NaN"):
        read_raw_frame(raw)


def test_writer_validates(tmp_path):
    header = RawFrameHeader(rows=2, cols=2, integration_time_ms=1.0, timestamp_ns=0)
    with pytest.raises(InputError, match="disagrees with header size"):
        write_raw_frame(tmp_path / "w", np.zeros((3, 3)), header)
    with pytest.raises(InputError, match="NaN"):
        write_raw_frame(tmp_path / "w", np.full((2, 2), np.nan), header)
