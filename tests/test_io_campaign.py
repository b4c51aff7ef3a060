"""Campaign store: schema, writer round trip, validation messages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from hyperdrive.errors import CampaignError, InputError
from hyperdrive.io.campaign import (
    REQUIRED_VARIABLES,
    CampaignWriter,
    expected_white_counts,
    open_campaign,
)

ROWS, COLS, BANDS, PIXELS = 6, 7, 3, 10
T0 = 1_700_000_000 * 10**9
ATTRS = {
    "camera": "vnir",
    "spectrometer": "vis-nir",
    "camera_saturation_count": 1023,
    "spectrometer_saturation_count": 65535,
}


def _write(
    path: Path, rng: np.random.Generator, *, blocks: int = 3, per_block: int = 4, truth: bool = True
) -> dict[str, np.ndarray]:
    cam_dark = rng.integers(0, 20, (2, ROWS, COLS, BANDS)).astype(np.uint16)
    spec_dark = rng.random((3, PIXELS)).astype(np.float32)
    static = {"truth_pixel_gain": rng.random((ROWS, COLS, BANDS)), "truth_dark_offset": rng.random((ROWS, COLS, BANDS))}
    written: dict[str, list[np.ndarray]] = {
        "camera_counts": [],
        "spectrometer_counts": [],
        "time_ns": [],
        "signal": [],
        "scale": [],
    }
    writer = CampaignWriter(
        path,
        camera_dark_counts=cam_dark,
        spectrometer_dark_counts=spec_dark,
        band_wavelength_nm=[700.0, 800.0, 900.0],
        spectrometer_wavelength_nm=np.linspace(500, 1100, PIXELS),
        attrs=ATTRS,
        static_truth=static if truth else None,
        sample_chunk=4,
    )
    with writer:
        for b in range(blocks):
            cam = rng.integers(0, 1023, (per_block, ROWS, COLS, BANDS)).astype(np.uint16)
            spec = rng.random((per_block, PIXELS)).astype(np.float32) * 60000
            t = T0 + (b * per_block + np.arange(per_block)) * 300 * 10**9
            sig, scale = rng.random((per_block, BANDS)), rng.random(per_block)
            writer.append(
                camera_counts=cam,
                spectrometer_counts=spec,
                camera_integration_time_ms=0.5,
                spectrometer_integration_time_ms=np.full(per_block, 0.5),
                time_ns=t,
                truth={"truth_band_signal": sig, "truth_dark_scale": scale} if truth else None,
            )
            for k, v in zip(
                ("camera_counts", "spectrometer_counts", "time_ns", "signal", "scale"),
                (cam, spec, t, sig, scale),
                strict=True,
            ):
                written[k].append(v)
    out = {k: np.concatenate(v) for k, v in written.items()}
    out.update(cam_dark=cam_dark, spec_dark=spec_dark, **static)
    return out


def test_round_trip_keeps_every_value(tmp_path: Path, rng: np.random.Generator) -> None:
    ref = _write(tmp_path / "c.zarr", rng)
    c = open_campaign(tmp_path / "c.zarr")
    assert c.n_samples == 12
    assert c.cube_shape == (ROWS, COLS, BANDS)
    assert (c.camera, c.spectrometer) == ("vnir", "vis-nir")
    assert c.camera_saturation_count == 1023
    np.testing.assert_array_equal(c.time_ns, ref["time_ns"])
    np.testing.assert_array_equal(c.load_small("spectrometer_counts"), ref["spectrometer_counts"])
    np.testing.assert_array_equal(c.load_small("camera_dark_counts"), ref["cam_dark"])
    blocks = [b for _, b in c.sample_blocks(5)]
    assert [b.shape[0] for b in blocks] == [5, 5, 2]
    np.testing.assert_array_equal(np.concatenate(blocks), ref["camera_counts"])
    tiles = list(c.pixel_tiles(4, 5))
    assert len(tiles) == 4
    for rs, cs, tile in tiles:
        np.testing.assert_array_equal(tile, ref["camera_counts"][:, rs, cs])
    assert c.dataset["camera_counts"].dtype == np.uint16


def test_expected_white_counts_formula(tmp_path: Path, rng: np.random.Generator) -> None:
    ref = _write(tmp_path / "c.zarr", rng)
    c = open_campaign(tmp_path / "c.zarr")
    assert c.has_truth
    got = expected_white_counts(c, [1, 5], rows=slice(1, 3), cols=slice(0, 2))
    for i, s in enumerate([1, 5]):
        want = (
            ref["truth_pixel_gain"][1:3, 0:2] * ref["signal"][s] + ref["truth_dark_offset"][1:3, 0:2] * ref["scale"][s]
        )
        np.testing.assert_allclose(got[i], want, rtol=1e-6)


def test_no_truth_raises(tmp_path: Path, rng: np.random.Generator) -> None:
    _write(tmp_path / "c.zarr", rng, truth=False)
    c = open_campaign(tmp_path / "c.zarr")
    assert not c.has_truth
    with pytest.raises(CampaignError, match="no simulation ground truth"):
        expected_white_counts(c, slice(0, 1))


def test_validation_lists_problems(tmp_path: Path, rng: np.random.Generator) -> None:
    _write(tmp_path / "c.zarr", rng)
    ds = xr.open_zarr(tmp_path / "c.zarr", consolidated=False).load()
    broken = ds.drop_vars("spectrometer_counts")
    broken.attrs.pop("camera")
    broken.to_zarr(tmp_path / "bad.zarr", consolidated=False)
    with pytest.raises(CampaignError, match=r"missing variable 'spectrometer_counts'.*missing attribute 'camera'"):
        open_campaign(tmp_path / "bad.zarr")
    bad_t = ds.copy()
    bad_t["camera_integration_time_ms"] = bad_t["camera_integration_time_ms"] * 0
    bad_t.to_zarr(tmp_path / "bad_t.zarr", consolidated=False)
    with pytest.raises(CampaignError, match=r"camera_integration_time_ms.*> 0 ms"):
        open_campaign(tmp_path / "bad_t.zarr")


def test_missing_and_foreign_stores(tmp_path: Path) -> None:
    with pytest.raises(CampaignError, match="no such campaign store"):
        open_campaign(tmp_path / "absent.zarr")
    (tmp_path / "junk.zarr").mkdir()
    (tmp_path / "junk.zarr" / "zarr.json").write_text("{not json")
    with pytest.raises(CampaignError, match="cannot open as zarr"):
        open_campaign(tmp_path / "junk.zarr")


def test_writer_rejects_bad_input(tmp_path: Path, rng: np.random.Generator) -> None:
    _write(tmp_path / "c.zarr", rng)
    with pytest.raises(CampaignError, match="already exists"):
        _write(tmp_path / "c.zarr", rng)
    w = CampaignWriter(
        tmp_path / "d.zarr",
        camera_dark_counts=np.zeros((1, ROWS, COLS, BANDS)),
        spectrometer_dark_counts=np.zeros((1, PIXELS)),
        band_wavelength_nm=[1.0, 2.0, 3.0],
        spectrometer_wavelength_nm=np.arange(PIXELS, dtype=float),
        attrs=ATTRS,
    )
    with pytest.raises(InputError, match="camera_counts must be"):
        w.append(
            camera_counts=np.zeros((2, ROWS, COLS + 1, BANDS)),
            spectrometer_counts=np.zeros((2, PIXELS)),
            camera_integration_time_ms=1.0,
            spectrometer_integration_time_ms=1.0,
            time_ns=[0, 1],
        )
    with pytest.raises(CampaignError, match="no samples were appended"):
        w.close()


def test_schema_names_are_the_documented_ones() -> None:
    assert REQUIRED_VARIABLES["camera_counts"] == ("sample", "row", "col", "band")
    assert REQUIRED_VARIABLES["camera_dark_counts"] == ("camera_dark_sample", "row", "col", "band")
    assert REQUIRED_VARIABLES["spectrometer_dark_counts"] == ("spectrometer_dark_sample", "spectral_pixel")


def _dark_store(path: Path, rng: np.random.Generator, **kwargs: object) -> Path:
    writer = CampaignWriter(
        path,
        camera_dark_counts=rng.integers(0, 20, (2, ROWS, COLS, BANDS)).astype(np.uint16),
        spectrometer_dark_counts=rng.random((3, PIXELS)).astype(np.float32),
        band_wavelength_nm=[700.0, 800.0, 900.0],
        spectrometer_wavelength_nm=np.linspace(500, 1100, PIXELS),
        attrs=ATTRS,
        **kwargs,  # type: ignore[arg-type]
    )
    with writer:
        writer.append(
            camera_counts=np.zeros((2, ROWS, COLS, BANDS), np.uint16),
            spectrometer_counts=np.zeros((2, PIXELS), np.float32),
            camera_integration_time_ms=0.5,
            spectrometer_integration_time_ms=0.5,
            time_ns=T0 + np.arange(2),
        )
    return path


def test_dark_metadata_round_trip_and_defaults(tmp_path: Path, rng: np.random.Generator) -> None:
    meta = {
        "camera_dark_integration_time_ms": np.array([0.5, 2.5]),
        "camera_dark_temperature_c": np.array([21.5, 30.25]),
        "spectrometer_dark_temperature_c": np.array([21.5, 30.25, 31.0]),
    }
    c = open_campaign(_dark_store(tmp_path / "m.zarr", rng, dark_metadata=meta))
    np.testing.assert_array_equal(c.camera_dark_integration_time_ms, [0.5, 2.5])
    np.testing.assert_array_equal(c.camera_dark_temperature_c, [21.5, 30.25])
    np.testing.assert_array_equal(c.load_small("spectrometer_dark_temperature_c"), [21.5, 30.25, 31.0])
    plain = open_campaign(_dark_store(tmp_path / "p.zarr", rng))  # an older store: the sample time, no temperature
    np.testing.assert_array_equal(plain.camera_dark_integration_time_ms, [0.5, 0.5])
    assert plain.camera_dark_temperature_c is None


def test_dark_metadata_errors(tmp_path: Path, rng: np.random.Generator) -> None:
    with pytest.raises(InputError, match="one value per dark capture"):
        _dark_store(tmp_path / "a.zarr", rng, dark_metadata={"camera_dark_temperature_c": [20.0]})
    with pytest.raises(InputError, match="unknown dark metadata"):
        _dark_store(tmp_path / "b.zarr", rng, dark_metadata={"camera_dark_colour": [1.0, 2.0]})
    with pytest.raises(CampaignError, match="camera_dark_integration_time_ms"):
        _dark_store(tmp_path / "c.zarr", rng, dark_metadata={"camera_dark_integration_time_ms": [1.0, -1.0]})
    with pytest.raises(CampaignError, match="camera_dark_temperature_c"):
        _dark_store(tmp_path / "d.zarr", rng, dark_metadata={"camera_dark_temperature_c": [1.0, np.nan]})


def test_expected_white_adds_the_dark_current_term(tmp_path: Path, rng: np.random.Generator) -> None:
    gain, bias, current = (rng.random((ROWS, COLS, BANDS)) for _ in range(3))
    path = tmp_path / "w.zarr"
    writer = CampaignWriter(
        path,
        camera_dark_counts=np.zeros((1, ROWS, COLS, BANDS), np.uint16),
        spectrometer_dark_counts=np.zeros((1, PIXELS), np.float32),
        band_wavelength_nm=[700.0, 800.0, 900.0],
        spectrometer_wavelength_nm=np.linspace(500, 1100, PIXELS),
        attrs=ATTRS,
        static_truth={"truth_pixel_gain": gain, "truth_dark_offset": bias, "truth_dark_current": current},
    )
    signal, k = rng.random((2, BANDS)), np.array([1.0, 2.5])
    with writer:
        writer.append(
            camera_counts=np.zeros((2, ROWS, COLS, BANDS), np.uint16),
            spectrometer_counts=np.zeros((2, PIXELS), np.float32),
            camera_integration_time_ms=1.0,
            spectrometer_integration_time_ms=1.0,
            time_ns=T0 + np.arange(2),
            truth={"truth_band_signal": signal, "truth_dark_scale": np.ones(2), "truth_dark_current_scale": k},
        )
    c = open_campaign(path)
    assert c.dataset["truth_dark_current"].dims == ("row", "col", "band")
    expected = gain[None] * signal[:, None, None, :] + bias[None] + current[None] * k[:, None, None, None]
    np.testing.assert_allclose(expected_white_counts(c, slice(None)), expected, rtol=1e-5)
