"""Camera XML and spectrometer models."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hyperdrive
from hyperdrive.errors import ConfigurationError, SensorFileError
from hyperdrive.sensors import PAIRINGS, load_camera, load_spectrometer

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "sensors" / "hyper_drive"


def test_vnir_matches_vendor_facts() -> None:
    cam = load_camera("vnir")
    assert (cam.sensor_rows, cam.sensor_cols, cam.bit_depth) == (1088, 2048, 10)
    assert (cam.pattern_rows, cam.pattern_cols) == (5, 5)
    assert (cam.filter_offset_row, cam.filter_offset_col, cam.filter_rows, cam.filter_cols) == (0, 0, 1085, 2045)
    assert cam.n_bands == 24
    assert cam.cube_shape() == (215, 407, 24)
    assert cam.saturation_count == 1023
    assert np.all(np.diff(cam.wavelength_nm) > 0)
    assert 669 < cam.wavelength_nm[0] < 670
    assert 948 < cam.wavelength_nm[-1] < 950
    assert 20 not in cam.band_indices  # the one band the vendor did not select
    assert cam.responses.shape == (24, cam.sample_points_nm.size)
    assert cam.correction_matrices["hsi_reflectance"].matrix.shape == (24, 25)
    assert set(cam.correction_matrices) == {"hsi_reflectance", "hsi_irradiance"}


def test_swir_matches_vendor_facts() -> None:
    cam = load_camera("swir")
    assert (cam.sensor_rows, cam.sensor_cols, cam.bit_depth) == (512, 640, 13)
    assert (cam.filter_offset_row, cam.filter_offset_col) == (1, 1)
    assert cam.cube_shape() == (168, 211, 9)
    assert cam.correction_matrices["hsi_irradiance"].matrix.shape == (9, 9)
    assert cam.wavelength_nm[0] > 1122
    assert cam.wavelength_nm[-1] < 1658


def test_mosaic_positions_follow_band_index() -> None:
    cam = load_camera("vnir")
    for band in cam.bands:
        assert band.mosaic_row * cam.pattern_cols + band.mosaic_col == band.index


def test_packaged_xml_is_the_shared_file() -> None:
    if not SHARED.is_dir():
        pytest.skip(f"shared sensor folder not present at {SHARED}")
    a = load_camera(SHARED / "ximea.xml")
    b = load_camera("vnir")
    np.testing.assert_array_equal(a.wavelength_nm, b.wavelength_nm)
    np.testing.assert_array_equal(a.responses, b.responses)


def _vnir_text() -> str:
    from importlib import resources

    return resources.files("hyperdrive.data.hyper_drive").joinpath("ximea.xml").read_text()


def test_truncated_xml_names_file(tmp_path: Path) -> None:
    p = tmp_path / "cut.xml"
    p.write_text(_vnir_text()[:5000])
    with pytest.raises(SensorFileError, match=r"cut\.xml.*not well-formed"):
        load_camera(p)


def test_missing_element_named(tmp_path: Path) -> None:
    p = tmp_path / "nobits.xml"
    p.write_text(_vnir_text().replace("<bit_depth>10</bit_depth>", ""))
    with pytest.raises(SensorFileError, match=r"nobits\.xml.*<bit_depth>"):
        load_camera(p)


def test_wrong_value_count_named(tmp_path: Path) -> None:
    text = _vnir_text()
    start = text.index('<coefficients nr_elements="25" values="') + len('<coefficients nr_elements="25" values="')
    p = tmp_path / "short.xml"
    p.write_text(text[:start] + "1 2 " + text[text.index('"', start) :])
    with pytest.raises(SensorFileError, match="declares 25 values but holds 2"):
        load_camera(p)


def test_missing_file_and_foreign_root(tmp_path: Path) -> None:
    with pytest.raises(SensorFileError, match="no such camera file"):
        load_camera(tmp_path / "absent.xml")
    p = tmp_path / "other.xml"
    p.write_text("<array/>")
    with pytest.raises(SensorFileError, match="expected <sensor_calibration>"):
        load_camera(p)


def test_spectrometers() -> None:
    vis = load_spectrometer("vis-nir")
    nir = load_spectrometer("nir")
    assert (vis.n_pixels, nir.n_pixels) == (256, 128)
    assert vis.wavelength_nm[0] == 500
    assert vis.wavelength_nm[-1] == 1100
    assert nir.wavelength_nm[0] == 950
    assert nir.wavelength_nm[-1] == 1700
    assert vis.saturation_count == nir.saturation_count == 65535
    assert (vis.default_integration_time_ms, nir.default_integration_time_ms) == (0.5, 50.0)
    assert PAIRINGS == {"vnir": "vis-nir", "swir": "nir"}
    assert vis.quantum_efficiency(750.0) > vis.quantum_efficiency(1090.0)
    assert nir.quantum_efficiency(1300.0) > nir.quantum_efficiency(900.0)
    with pytest.raises(ConfigurationError, match="unknown spectrometer"):
        load_spectrometer("uv")


def test_root_exports_resolve() -> None:
    assert issubclass(hyperdrive.HyperdriveError, Exception)
    assert hyperdrive.load_camera is load_camera
