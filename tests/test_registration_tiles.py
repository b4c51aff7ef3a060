"""The tiled warp engine (registration/tiles.py) against a plain per-band warp, threads, output_scale."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.registration import Registrar, register
from hyperdrive.registration.homography import scale_homography
from hyperdrive.registration.tiles import CameraWarp, TileEngine, _groups

H_V = np.array([[3.0, 0.05, 4.0], [-0.02, 3.1, 2.0], [1e-5, 0.0, 1.0]])
H_S = np.array([[4.0, 0.0, 1.0], [0.02, 4.0, 0.0], [0.0, 1e-5, 1.0]])
RGB = (100, 130)
#: the tile offset changes the float rounding of the warp coordinates by ~1 ulp [reflectance]
TILE_ATOL = 1e-5


def _cubes(rng: np.random.Generator, n_v: int = 7, n_s: int = 2) -> tuple[np.ndarray, np.ndarray]:
    return rng.random((30, 40, n_v), dtype=np.float32), rng.random((25, 30, n_s), dtype=np.float32)


def _per_band_reference(reg: Registrar, v: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Independent: each band warped alone into the whole RGB frame, stacked, cropped, sorted."""
    size = (RGB[1], RGB[0])
    bands = [cv2.warpPerspective(v[..., k], reg.h_vnir, size, flags=cv2.INTER_LINEAR) for k in range(v.shape[2])]
    bands += [cv2.warpPerspective(s[..., k], reg.h_swir, size, flags=cv2.INTER_LINEAR) for k in range(s.shape[2])]
    r0, r1, c0, c1 = reg.box
    wl = np.concatenate([np.arange(v.shape[2]) * 10.0 + 700, [1200.0, 1300.0][: s.shape[2]]])
    return np.stack(bands, axis=2)[r0:r1, c0:c1][..., np.argsort(wl, kind="stable")]


def _kw(n_v: int = 7) -> dict:
    return {"vnir_wavelength_nm": np.arange(n_v) * 10.0 + 700, "swir_wavelength_nm": [1200.0, 1300.0]}


@pytest.mark.parametrize("tile_rows", [1, 7, 32, 1000])
def test_tiles_match_per_band_warp(tile_rows: int, rng: np.random.Generator) -> None:
    v, s = _cubes(rng)
    reg = Registrar(v.shape, s.shape, RGB, (H_V, H_S), tile_rows=tile_rows, threads=1, **_kw())
    got = reg(v, s).cube
    np.testing.assert_allclose(got, _per_band_reference(reg, v, s), atol=TILE_ATOL, rtol=0)


def test_threads_are_byte_identical_and_out_is_reused(rng: np.random.Generator) -> None:
    v, s = _cubes(rng, n_v=6)
    s[3, 4, 1] = np.nan  # the weighted NaN path too
    kw = {"vnir_wavelength_nm": np.arange(6) * 10.0 + 700, "swir_wavelength_nm": [1200.0, 1300.0]}
    one = Registrar(v.shape, s.shape, RGB, (H_V, H_S), threads=1, tile_rows=8, **kw)
    two = Registrar(v.shape, s.shape, RGB, (H_V, H_S), threads=2, tile_rows=8, **kw)
    a = one(v, s).cube
    b = two(v, s).cube
    np.testing.assert_array_equal(a, b)
    again = two(v, s, out=b)
    assert np.shares_memory(again.cube, b)
    np.testing.assert_array_equal(again.cube, a)
    assert np.isnan(a).any()


@pytest.mark.parametrize("method", ["perspective", "float-maps", "fixed-maps"])
def test_methods_agree(method: str, rng: np.random.Generator) -> None:
    v, s = _cubes(rng)
    ref = Registrar(v.shape, s.shape, RGB, (H_V, H_S), **_kw())(v, s).cube
    got = Registrar(v.shape, s.shape, RGB, (H_V, H_S), method=method, **_kw())(v, s).cube
    # fixed-point maps quantise coordinates to 1/32 px
    np.testing.assert_allclose(got, ref, atol=0.05 if method == "fixed-maps" else TILE_ATOL)


def test_output_scale_registers_into_the_scaled_grid(rng: np.random.Generator) -> None:
    v, s = _cubes(rng)
    rgb = rng.integers(0, 255, (*RGB, 3)).astype(np.uint8)
    half = register(v, s, RGB, (H_V, H_S), rgb=rgb, output_scale=0.5, **_kw())
    assert half.output_scale == 0.5
    # the same as registering into a 2×-binned RGB frame with the scaled homographies
    hs = (scale_homography(H_V, rgb_scale=2), scale_homography(H_S, rgb_scale=2))
    binned = register(v, s, (RGB[0] // 2, RGB[1] // 2), hs, **_kw())
    np.testing.assert_array_equal(half.cube, binned.cube)
    assert half.box == binned.box
    full = register(v, s, RGB, (H_V, H_S), **_kw())
    assert abs(half.cube.shape[0] - full.cube.shape[0] / 2) <= 2
    assert abs(half.cube.shape[1] - full.cube.shape[1] / 2) <= 2
    assert half.rgb is not None
    assert half.rgb.shape == (*half.cube.shape[:2], 3)
    with pytest.raises(InputError, match="output_scale"):
        register(v, s, RGB, (H_V, H_S), output_scale=1.5, **_kw())


def test_groups_and_errors() -> None:
    assert _groups(9) == [(0, 4, 4), (4, 8, 4), (8, 9, 1)]
    assert _groups(6) == [(0, 4, 4), (4, 6, 3)]  # 2 bands go through the 3-channel path
    with pytest.raises(ConfigurationError, match="unknown warp method"):
        CameraWarp(np.eye(3), (4, 4), cv2.INTER_LINEAR, "magic")
    with pytest.raises(ConfigurationError, match="unknown warp method"):
        Registrar((30, 40), (25, 30), RGB, (H_V, H_S), method="magic", **_kw())
    with pytest.raises(InputError, match="threads and tile_rows"):
        Registrar((30, 40), (25, 30), RGB, (H_V, H_S), threads=0, **_kw())


#: float32 remap coordinates (≤ 2.5e-5 px at 407 px) times a gradient of ≤ 1 per px, plus OpenCV rounding
FLOAT_MAP_ATOL = 1e-4


def test_float_map_default_matches_the_earlier_perspective_path_at_full_size(rng: np.random.Generator) -> None:
    """The default changed from "perspective" to "float-maps": same cube within the float32 coordinate rounding."""
    wl_v, wl_s = [661.0, 700.0, 800.0, 901.0], [1119.0, 1300.0]
    v = rng.random((215, 407, 4), dtype=np.float32)
    s = rng.random((168, 211, 2), dtype=np.float32)
    s[50, 60, 1] = np.nan  # the weighted NaN path as well
    kw: dict[str, Any] = {"vnir_wavelength_nm": wl_v, "swir_wavelength_nm": wl_s}
    new = Registrar(v.shape, s.shape, (2052, 2464), **kw)
    assert new.method == "float-maps"
    old = Registrar(v.shape, s.shape, (2052, 2464), method="perspective", **kw)
    assert new.output_shape == old.output_shape == (1012, 1666, 6)
    a, b = new(v, s).cube, old(v, s).cube
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    assert np.isnan(a).any()
    np.testing.assert_allclose(a, b, atol=FLOAT_MAP_ATOL, rtol=0)
    assert np.nanmax(np.abs(a - b)) > 0  # the two paths do differ: the tolerance is needed


@pytest.mark.parametrize(("rows", "tile_rows", "threads"), [(1012, 16, 2), (5, 1, 2), (100, 7, 3), (3, 32, 2)])
def test_thread_chunks_cover_every_tile_once_in_order(rows: int, tile_rows: int, threads: int) -> None:
    eng = TileEngine([], [], (rows, 4, 1), tile_rows=tile_rows, threads=threads)
    assert [r for chunk in eng._chunks for r in chunk] == list(range(0, rows, tile_rows))
    assert len(eng._chunks) <= threads * 4
