"""Tests of hyperdrive.sensors.mosaic: decimation, correction, median, masks, inverse."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.mosaic import demosaic, mosaic, mosaic_grid_cube

CAMERAS = ["vnir", "swir"]
PUBLISHED = {"vnir": (215, 407, 24), "swir": (168, 211, 9)}


def _coded_frame(cam):
    """Raw frame whose value encodes (cell row, cell col, mosaic position), built from the XML numbers."""
    r = np.arange(cam.sensor_rows)[:, None] - cam.filter_offset_row
    c = np.arange(cam.sensor_cols)[None, :] - cam.filter_offset_col
    grid_rows, grid_cols = cam.filter_rows // cam.pattern_rows, cam.filter_cols // cam.pattern_cols
    cell_r, cell_c = r // cam.pattern_rows, c // cam.pattern_cols
    pos = (r % cam.pattern_rows) * cam.pattern_cols + c % cam.pattern_cols
    value = (cell_r * grid_cols + cell_c) * cam.n_mosaic + pos
    inside = (r >= 0) & (c >= 0) & (cell_r < grid_rows) & (cell_c < grid_cols)
    return np.where(inside, value, -1).astype(np.float32), grid_cols


@pytest.mark.parametrize("name", CAMERAS)
def test_demosaic_known_positions(name):
    cam = load_camera(name)
    frame, grid_cols = _coded_frame(cam)
    cube = demosaic(frame, cam)
    assert cube.shape == PUBLISHED[name]
    assert cube.dtype == np.float32
    rows, cols, _ = cube.shape
    for i, j in [(0, 0), (rows - 1, cols - 1), (7, 13), (rows // 2, cols // 3)]:
        cell = (i + 1) * grid_cols + (j + 1)
        expected = cell * cam.n_mosaic + np.array([b.index for b in cam.selected_bands])
        np.testing.assert_array_equal(cube[i, j], expected)
    # bands ascend in wavelength
    assert np.all(np.diff(cam.wavelength_nm) > 0)


@pytest.mark.parametrize("name", CAMERAS)
def test_demosaic_matches_loop_reference_uint16(name, rng):
    cam = load_camera(name)
    frame = rng.integers(0, cam.saturation_count + 1, (cam.sensor_rows, cam.sensor_cols)).astype(np.uint16)
    cube = demosaic(frame, cam, border=2)
    pr, pc = cam.pattern_rows, cam.pattern_cols
    grid_rows, grid_cols = cam.mosaic_grid_shape
    for b, band in enumerate(cam.selected_bands):
        plane = frame[cam.filter_offset_row + band.mosaic_row :: pr, cam.filter_offset_col + band.mosaic_col :: pc]
        np.testing.assert_array_equal(cube[..., b], plane[:grid_rows, :grid_cols][2:-2, 2:-2])


@pytest.mark.parametrize("name", CAMERAS)
def test_correction_uses_all_positions(name, rng):
    cam = load_camera(name)
    full = rng.uniform(0, 500, (*cam.mosaic_grid_shape, cam.n_mosaic))
    frame = mosaic(full, cam)
    matrix = cam.correction_matrices["hsi_reflectance"].matrix
    cube = demosaic(frame, cam, correction="hsi_reflectance")
    expected = np.einsum("rck,vk->rcv", full.astype(np.float32)[1:-1, 1:-1], matrix)
    np.testing.assert_allclose(cube, expected, rtol=1e-4, atol=1e-2)


@pytest.mark.parametrize("name", CAMERAS)
def test_mosaic_inverse_round_trip(name, rng):
    cam = load_camera(name)
    full = rng.integers(0, 1000, (*cam.mosaic_grid_shape, cam.n_mosaic))
    frame = mosaic(full, cam, dtype=np.uint16)
    assert frame.shape == (cam.sensor_rows, cam.sensor_cols)
    assert frame.dtype == np.uint16
    np.testing.assert_array_equal(demosaic(frame, cam, border=0), full[..., cam.band_indices])
    np.testing.assert_array_equal(mosaic_grid_cube(frame, cam), full)


def test_mosaic_background_fills_pixels_outside_the_cells(rng):
    cam = load_camera("swir")  # whole cells cover rows 1…510, cols 1…639 of the 512×640 sensor
    full = rng.integers(100, 1000, (*cam.mosaic_grid_shape, cam.n_mosaic)).astype(np.float32)
    background = np.full((cam.sensor_rows, cam.sensor_cols), 7.0)
    frame = mosaic(full, cam, background=background)
    assert np.all(frame[0] == 7.0)
    assert np.all(frame[511] == 7.0)
    assert np.all(frame[:, 0] == 7.0)
    assert frame[1:511, 1:640].min() >= 100
    np.testing.assert_array_equal(mosaic_grid_cube(frame, cam), full)
    with pytest.raises(InputError, match="background has shape"):
        mosaic(full, cam, background=np.zeros((3, 3)))
    background[0, 0] = np.inf
    with pytest.raises(InputError, match="background holds NaN"):
        mosaic(full, cam, background=background)


def test_saturation_mask_propagates():
    cam = load_camera("swir")
    full = np.full((*cam.mosaic_grid_shape, cam.n_mosaic), 100.0)
    full[10, 20, 4] = 7100.0  # position 4 = band index 4
    frame = mosaic(full, cam)
    cube, mask = demosaic(frame, cam, saturation_value=7100, return_mask=True)
    assert mask.shape == cube.shape
    assert mask.dtype == np.bool_
    band = int(np.flatnonzero(cam.band_indices == 4)[0])
    assert mask.sum() == 1
    assert mask[9, 19, band]
    _, mask_corr = demosaic(frame, cam, saturation_value=7100, correction="hsi_irradiance", return_mask=True)
    used = cam.correction_matrices["hsi_irradiance"].matrix[:, 4] != 0
    np.testing.assert_array_equal(mask_corr[9, 19], used)
    _, mask_med = demosaic(frame, cam, saturation_value=7100, median=True, return_mask=True)
    assert mask_med[8:11, 18:21, band].all()
    assert mask_med.sum() == 9
    # default threshold = 2**13 - 1: nothing saturated
    assert not demosaic(frame, cam, return_mask=True)[1].any()


def test_median_matches_scipy(rng):
    cam = load_camera("swir")
    frame = rng.uniform(0, 1000, (cam.sensor_rows, cam.sensor_cols)).astype(np.float32)
    plain = demosaic(frame, cam, border=0)
    expected = ndimage.median_filter(plain, size=(3, 3, 1), mode="nearest")[1:-1, 1:-1]
    np.testing.assert_array_equal(demosaic(frame, cam, median=True), expected)


def test_errors():
    cam = load_camera("vnir")
    with pytest.raises(InputError, match=r"shape \(10, 10\).*\(1088, 2048\)"):
        demosaic(np.zeros((10, 10)), cam)
    bad = np.zeros((1088, 2048), np.float32)
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="NaN or inf"):
        demosaic(bad, cam)
    with pytest.raises(InputError, match="border"):
        demosaic(np.zeros((1088, 2048)), cam, border=-1)
    with pytest.raises(ConfigurationError, match="no correction 'hsi_bogus'"):
        demosaic(np.zeros((1088, 2048)), cam, correction="hsi_bogus")
    with pytest.raises(InputError, match="not numeric"):
        demosaic(np.zeros((1088, 2048), dtype=bool), cam)
    with pytest.raises(InputError, match="per-position cube has shape"):
        mosaic(np.zeros((3, 3, 25)), cam)


def test_cli_demosaic(tmp_path, capsys):
    from hyperdrive.cli import run
    from hyperdrive.io.envi import load_cube_envi
    from hyperdrive.io.npzio import load_cube_npz
    from hyperdrive.io.rawframe import header_for, write_raw_frame

    cam = load_camera("swir")
    frame, _ = _coded_frame(cam)
    frame = np.maximum(frame, 0)
    raw, _ = write_raw_frame(
        tmp_path / "f", frame, header_for(frame, integration_time_ms=2.0, timestamp_ns=5, saturation_value=7100)
    )
    assert run(["demosaic", str(raw), "--camera", "swir", "--out", str(tmp_path / "c.npz")]) == 0
    assert "168×211×9 cube" in capsys.readouterr().out
    rec = load_cube_npz(tmp_path / "c.npz")
    np.testing.assert_array_equal(rec.cube, demosaic(frame, cam))
    assert rec.metadata["timestamp_ns"] == 5
    assert (
        run(
            [
                "demosaic",
                str(raw),
                "--camera",
                "swir",
                "--out",
                str(tmp_path / "c.hdr"),
                "--correction",
                "hsi_irradiance",
            ]
        )
        == 0
    )
    assert load_cube_envi(tmp_path / "c.hdr").metadata["correction"] == "hsi_irradiance"
    assert run(["demosaic", str(raw), "--camera", "swir", "--out", str(tmp_path / "c.tif")]) == 2
    assert "unsupported cube file suffix '.tif'; use one of" in capsys.readouterr().err
    raw.write_bytes(raw.read_bytes()[:10])
    assert run(["demosaic", str(raw), "--camera", "swir", "--out", str(tmp_path / "d.npz")]) == 2
    assert "truncated" in capsys.readouterr().err
