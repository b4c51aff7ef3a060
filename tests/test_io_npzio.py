"""Tests of hyperdrive.io.npzio: cube records and .npz round trips."""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive.errors import InputError
from hyperdrive.io.errors import CubeFileError
from hyperdrive.io.npzio import CubeRecord, load_cube_npz, save_cube_npz


def _record(rng, *, with_optional=True):
    cube = rng.uniform(0, 1, (4, 6, 3)).astype(np.float32)
    cube[0, 0, 0] = np.nan
    return CubeRecord(
        cube=cube,
        wavelength_nm=[670.5, 701.25, 949.0],
        fwhm_nm=[10.0, 11.5, 12.0] if with_optional else None,
        units="reflectance",
        metadata={"frame": "bag_3", "timestamp_ns": 1_700_000_000_000_000_001, "nested": {"a": [1, 2.5, "x, {y}"]}},
        mask=rng.integers(0, 8, (4, 6, 3)).astype(np.uint8) if with_optional else None,
    )


@pytest.mark.parametrize("with_optional", [True, False])
@pytest.mark.parametrize("compress", [True, False])
def test_round_trip_keeps_every_field(tmp_path, rng, with_optional, compress):
    rec = _record(rng, with_optional=with_optional)
    path = save_cube_npz(tmp_path / "c", rec, compress=compress)
    assert path.name == "c.npz"
    back = load_cube_npz(path)
    assert back.equals(rec)
    assert back.metadata["timestamp_ns"] == 1_700_000_000_000_000_001
    assert back.cube.dtype == np.float32
    # no pickle anywhere
    with np.load(path, allow_pickle=False) as data:
        assert data["meta"].dtype.kind == "U"


def test_equals_detects_differences(rng):
    rec = _record(rng)
    other = CubeRecord(rec.cube, rec.wavelength_nm, rec.fwhm_nm, rec.units, {**rec.metadata, "frame": "x"}, rec.mask)
    assert not rec.equals(other)


def test_record_validation():
    with pytest.raises(InputError, match=r"\(rows, cols, bands\)"):
        CubeRecord(np.zeros((3, 3)), [1.0])
    with pytest.raises(InputError, match="2 wavelengths for a cube with 3 bands"):
        CubeRecord(np.zeros((1, 1, 3)), [1.0, 2.0])
    with pytest.raises(InputError, match="FWHM"):
        CubeRecord(np.zeros((1, 1, 1)), [1.0], fwhm_nm=[1.0, 2.0])
    with pytest.raises(InputError, match="mask shape"):
        CubeRecord(np.zeros((1, 1, 1)), [1.0], mask=np.zeros((2, 1, 1)))
    with pytest.raises(InputError, match="JSON-serialisable"):
        CubeRecord(np.zeros((1, 1, 1)), [1.0], metadata={"x": object()})


def test_corrupt_files(tmp_path, rng):
    with pytest.raises(CubeFileError, match=r"nope\.npz: no such cube file"):
        load_cube_npz(tmp_path / "nope.npz")
    path = save_cube_npz(tmp_path / "c.npz", _record(rng))
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(CubeFileError, match=r"c\.npz: cannot read cube file"):
        load_cube_npz(path)
    np.savez(tmp_path / "foreign.npz", data=np.zeros(3))
    with pytest.raises(CubeFileError, match=r"foreign\.npz: not a hyperdrive cube file"):
        load_cube_npz(tmp_path / "foreign.npz")


def test_a_member_named_like_an_entry_but_not_an_array_is_missing(tmp_path, rng):
    """Fuzz finding (long run, npz #1860): a member 'cube' (no .npy) raised KeyError instead of CubeFileError."""
    import zipfile

    path = save_cube_npz(tmp_path / "c.npz", _record(rng))
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr("cube" if name == "cube.npy" else name, data)
    with pytest.raises(CubeFileError, match=r"missing entries \['cube'\]"):
        load_cube_npz(path)
