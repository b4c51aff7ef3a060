"""Tests of hyperdrive.io.envi: ENVI round trips through spectral."""

from __future__ import annotations

import numpy as np
import pytest
import spectral.io.envi as spy_envi

from hyperdrive.io.envi import load_cube_envi, save_cube_envi
from hyperdrive.io.errors import CubeFileError
from hyperdrive.io.npzio import CubeRecord


@pytest.mark.parametrize("with_optional", [True, False])
def test_round_trip_keeps_every_field(tmp_path, rng, with_optional):
    cube = rng.uniform(0, 1, (5, 7, 4)).astype(np.float32)
    cube[1, 2, 3] = np.nan
    rec = CubeRecord(
        cube=cube,
        wavelength_nm=[1122.25, 1141.0, 1300.5, 1657.0],
        fwhm_nm=[12.0, 13.5, 14.0, 15.0] if with_optional else None,
        units="reflectance",
        metadata={"frame": "drive_7", "skew_s": 0.25, "list": [1, {"k": "a, {b}"}]},
        mask=rng.integers(0, 8, cube.shape).astype(np.uint8) if with_optional else None,
    )
    hdr = save_cube_envi(tmp_path / "out" / "cube.hdr", rec)
    assert hdr.is_file()
    assert hdr.with_suffix(".img").stat().st_size == cube.nbytes
    back = load_cube_envi(hdr)
    assert back.equals(rec)


def test_viewer_fields_and_bsq(tmp_path):
    cube = np.arange(2 * 3 * 2, dtype=np.float32).reshape(2, 3, 2)
    hdr = save_cube_envi(tmp_path / "c", CubeRecord(cube, [700.0, 800.0], fwhm_nm=[5.0, 6.0]))
    header = spy_envi.read_envi_header(str(hdr))
    assert header["interleave"] == "bsq"
    assert header["wavelength units"] == "nm"
    assert [float(w) for w in header["wavelength"]] == [700.0, 800.0]
    assert [float(w) for w in header["fwhm"]] == [5.0, 6.0]
    raw = np.fromfile(hdr.with_suffix(".img"), dtype=np.float32)
    np.testing.assert_array_equal(raw, np.moveaxis(cube, 2, 0).ravel())  # band-sequential


def test_errors(tmp_path):
    with pytest.raises(CubeFileError, match=r"x\.hdr: ENVI cube needs both"):
        load_cube_envi(tmp_path / "x.hdr")
    hdr = save_cube_envi(tmp_path / "c", CubeRecord(np.zeros((1, 1, 1)), [700.0]))
    hdr.write_text(hdr.read_text().replace("wavelength = ", "wl = "))
    with pytest.raises(CubeFileError, match="no 'wavelength' field"):
        load_cube_envi(hdr)
    hdr.write_text("not an envi header\n")
    with pytest.raises(CubeFileError, match=r"c\.hdr: cannot read ENVI cube"):
        load_cube_envi(hdr)
