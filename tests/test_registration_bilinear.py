"""The fused bilinear warp (registration/bilinear.py, numba) against its NumPy twin and the OpenCV engine."""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive import _kernels
from hyperdrive.registration import Registrar, bilinear
from hyperdrive.registration.bilinear import FusedEngine, bilinear_table, uses_fused, warp_reference
from hyperdrive.registration.tiles import TileEngine

H_V = np.array([[3.0, 0.05, 4.0], [-0.02, 3.1, 2.0], [1e-5, 0.0, 1.0]])
H_S = np.array([[4.0, 0.0, 1.0], [0.02, 4.0, 0.0], [0.0, 1e-5, 1.0]])
RGB = (100, 130)

needs_numba = pytest.mark.skipif(not _kernels.numba_enabled(), reason="numba is not installed (or HYPERDRIVE_NUMBA=0)")


def _kw(n_v: int, n_s: int) -> dict:
    return {"vnir_wavelength_nm": np.arange(n_v) * 10.0 + 700, "swir_wavelength_nm": np.arange(n_s) * 10.0 + 1200}


def _cubes(rng: np.random.Generator, n_v: int, n_s: int, *, nan: bool) -> tuple[np.ndarray, np.ndarray]:
    v = rng.random((30, 40, n_v), dtype=np.float32)
    s = rng.random((25, 30, n_s), dtype=np.float32)
    if nan:
        v[4, 5, n_v - 1] = np.nan  # an isolated NaN: interpolated around where its weight is < 0.5
        v[10:13, 20:23, 0] = np.nan
        s[3, 4, :] = np.nan
        s[-1, :, n_s // 2] = np.nan  # at the edge of the support
    return v, s


def _opencv(v: np.ndarray, s: np.ndarray, **kw: object) -> np.ndarray:
    saved = dict(_kernels._COMPILED)
    try:
        _kernels._COMPILED["warp_bilinear_rows"] = None
        reg = Registrar(v.shape, s.shape, RGB, (H_V, H_S), **kw)  # type: ignore[arg-type]
        assert isinstance(reg._engine, TileEngine)
        return reg(v, s).cube
    finally:
        _kernels._COMPILED.clear()
        _kernels._COMPILED.update(saved)


@needs_numba
# padded band counts 4, 8, 12, 16, 20 and 24: the kernel's specialised group loops and its generic one
@pytest.mark.parametrize(("n_v", "n_s"), [(1, 1), (2, 3), (4, 5), (7, 2), (24, 9), (9, 16), (17, 20)])
@pytest.mark.parametrize("nan", [False, True])
# whole rows per block, and blocks of 13 columns: several per row, with a tail of 5 after the 8×8 transposes
@pytest.mark.parametrize("block", [2048, 13])
def test_kernel_is_the_numpy_twin_bit_for_bit(
    n_v: int, n_s: int, nan: bool, block: int, rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(bilinear, "FUSED_MIN_BANDS", 1)  # the kernel for every band count
    monkeypatch.setattr(bilinear, "_BLOCK_COLS", block)
    v, s = _cubes(rng, n_v, n_s, nan=nan)
    reg = Registrar(v.shape, s.shape, RGB, (H_V, H_S), threads=1, **_kw(n_v, n_s))
    assert isinstance(reg._engine, FusedEngine)
    got = np.moveaxis(reg(v, s).cube, 2, 0)
    want = np.full_like(got, -1.0)
    for cube, table, dest in zip((v, s), reg._engine.tables, reg._engine.dest, strict=True):
        warp_reference(cube, table, [int(d) for d in dest], want, check_nan=nan)
    np.testing.assert_array_equal(got, want)
    assert np.isnan(got).any() == nan


@needs_numba
@pytest.mark.parametrize("layout", ["bsq", "bip"])
@pytest.mark.parametrize("threads", [1, 2])
def test_fused_engine_matches_the_opencv_engine(layout: str, threads: int, rng: np.random.Generator) -> None:
    v, s = _cubes(rng, 7, 5, nan=True)
    kw = {"layout": layout, "threads": threads, **_kw(7, 5)}
    reg = Registrar(v.shape, s.shape, RGB, (H_V, H_S), **kw)
    assert isinstance(reg._engine, FusedEngine)
    got = reg(v, s).cube
    want = _opencv(v, s, **kw)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    # the same float32 coordinates; OpenCV orders the interpolation arithmetic differently
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)
    if layout == "bip":
        assert got.flags.c_contiguous
    else:
        again = reg(v, s, out=got)
        assert np.shares_memory(again.cube, got)


@needs_numba
def test_non_contiguous_and_integer_cubes(rng: np.random.Generator) -> None:
    v, s = _cubes(rng, 6, 2, nan=False)
    reg = Registrar(v.shape, s.shape, RGB, (H_V, H_S), **_kw(6, 2))
    want = reg(v, s).cube.copy()
    np.testing.assert_array_equal(reg(np.asfortranarray(v), s[:, :, :]).cube, want)
    counts = (v * 1000).astype(np.uint16)
    np.testing.assert_array_equal(reg(counts, s).cube, reg(counts.astype(np.float32), s).cube)


def test_few_bands_stay_with_opencv() -> None:
    import cv2

    assert not uses_fused(cv2.INTER_LINEAR, "float-maps", (1, 24))
    assert not uses_fused(cv2.INTER_CUBIC, "float-maps", (24, 9))
    assert not uses_fused(cv2.INTER_LINEAR, "perspective", (24, 9))
    reg = Registrar((30, 40), (25, 30), RGB, (H_V, H_S), vnir_wavelength_nm=[700.0], swir_wavelength_nm=[1200.0])
    assert isinstance(reg._engine, TileEngine)


def test_tables_are_cached_and_clamped() -> None:
    h = np.array([[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]])
    a = bilinear_table(h, (5, 6), (10, 12))
    assert bilinear_table(h.copy(), (5, 6), (10, 12)) is a
    assert bilinear_table(h, (5, 6), (10, 11)) is not a
    assert a.idx.min() >= 0
    assert a.idx.max() <= (5 - 2) * 6 + (6 - 2)  # the 2×2 support stays inside the source
    assert a.ax.min() >= 0.0
    assert a.ax.max() <= 1.0
    assert not a.idx.flags.writeable
