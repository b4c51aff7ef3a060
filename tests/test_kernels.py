"""The fused per-frame kernels (hyperdrive._kernels) against straightforward NumPy, bit for bit.

Each kernel runs twice: compiled (numba) and with numba switched off (the NumPy path every caller
falls back to without it). Both must equal a plain NumPy reference written here, including NaN,
inf, saturated counts, invalid denominators and ragged shapes.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from hyperdrive import _kernels
from hyperdrive.calibration.gain import DENOMINATOR_EPS
from hyperdrive.calibration.reflectance import ReflectanceOperator, reflectance
from hyperdrive.errors import InputError
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.mosaic import demosaic, demosaic_reference

D = 4095.0


@pytest.fixture(params=["numba", "numpy"])
def engine(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run a test with the compiled kernels and again with every kernel absent (the NumPy fallback)."""
    if request.param == "numba":
        if not _kernels.numba_enabled():
            pytest.skip("numba is not installed (or HYPERDRIVE_NUMBA=0)")
    else:
        for name in _kernels._SOURCES:
            monkeypatch.setitem(_kernels._COMPILED, name, None)
    return request.param


def plain_reflectance(
    raw: np.ndarray, dark: np.ndarray, white: np.ndarray, *, ts: float, k: float, rho: np.ndarray | None = None
) -> np.ndarray:
    """Eq. 19 in gain form with float32 arithmetic, written plainly: R = (I − dark)·ts/D / (W − k·dark/D)."""
    f32 = np.float32
    dk = dark.astype(f32)
    with np.errstate(all="ignore"):
        den = dk * f32(-k / D) + white.astype(f32)
        g = f32(ts / D) / den
        g[~((den > f32(DENOMINATOR_EPS)) & (den < np.inf))] = np.nan
        if rho is not None:
            g = g * rho.astype(f32)
        if raw.dtype == np.float64:  # float64 counts: the subtraction in float64, then float32
            sat = raw >= D
            r = (raw - dk.astype(np.float64)).astype(f32) * g
        else:
            f = raw.astype(f32)
            sat = f >= f32(D)
            r = (f - dk) * g
    r[sat | ~np.isfinite(r)] = np.nan
    return r


def _scene(rng: np.random.Generator, shape: tuple[int, ...], dtype: type) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    raw = rng.uniform(0, D * 1.05, shape)  # ~5 % saturated
    dark = rng.uniform(0.01 * D, 0.03 * D, shape).astype(np.float32)
    white = rng.uniform(0.3, 0.9, shape).astype(np.float32)
    white.flat[::17] = (dark / D).flat[::17]  # white == dark → invalid denominator
    white.flat[5::31] = np.nan
    white.flat[7::41] = np.inf
    raw.flat[3::13] = dark.flat[3::13]  # raw == dark → exactly 0
    raw.flat[11 % max(raw.size, 1) :: 50] = D  # exactly at saturation
    if np.dtype(dtype).kind == "f":
        raw.flat[1::29] = np.nan
        raw.flat[2::37] = np.inf
    return raw.astype(dtype), dark, white


@pytest.mark.parametrize("dtype", [np.uint16, np.float32, np.uint8, np.int16, np.float64])
@pytest.mark.parametrize("shape", [(37, 23, 5), (1, 1, 1), (3, 0, 4)])
def test_prepared_reflectance_matches_plain_numpy(engine: str, dtype: type, shape: tuple, rng) -> None:  # type: ignore[no-untyped-def]
    raw, dark, white = _scene(rng, shape, dtype)
    if dtype is np.uint8:
        raw = (raw.astype(np.float64) / 20).astype(np.uint8)
    op = ReflectanceOperator(dark, white, saturation_count=D, base_integration_time_ms=2.0)
    out = np.empty(shape, np.float32)
    got = op(raw, integration_time_ms=4.0, out=out)
    assert got is out
    np.testing.assert_array_equal(got, plain_reflectance(raw, dark, white, ts=0.5, k=0.5))
    np.testing.assert_array_equal(op(raw, integration_time_ms=4.0), got)  # a new output too


@pytest.mark.parametrize("dtype", [np.uint16, np.float32])
@pytest.mark.parametrize("rho", [None, "per-band"])
@pytest.mark.parametrize("dark_scaling", ["paper", "fixed"])
def test_one_shot_reflectance_matches_plain_numpy(engine: str, dtype: type, rho, dark_scaling: str, rng) -> None:  # type: ignore[no-untyped-def]
    raw, dark, white = _scene(rng, (19, 11, 6), dtype)
    rho_v = None if rho is None else rng.uniform(0.9, 1.0, 6)
    got = reflectance(
        raw,
        dark,
        white,
        saturation_count=D,
        integration_time_ms=3.0,
        base_integration_time_ms=1.5,
        dark_scaling=dark_scaling,
        white_reflectance=rho_v,
    )
    want = plain_reflectance(raw, dark, white, ts=0.5, k=0.5 if dark_scaling == "paper" else 1.0, rho=rho_v)
    np.testing.assert_array_equal(got, want)
    # the prepared operator gives the same bits as the one-shot function
    op = ReflectanceOperator(
        dark,
        white,
        saturation_count=D,
        base_integration_time_ms=1.5,
        dark_scaling=dark_scaling,
        white_reflectance=rho_v,
    )
    np.testing.assert_array_equal(op(raw, integration_time_ms=3.0), got)


def test_one_shot_with_a_dark_stack_and_mask_still_agree(engine: str, rng: np.random.Generator) -> None:
    raw, dark, white = _scene(rng, (9, 7, 3), np.uint16)
    stack = np.stack([dark, dark + 3, dark + 1]).astype(np.uint16)
    kw = {"saturation_count": D, "integration_time_ms": 1.0, "base_integration_time_ms": 1.0}
    got = reflectance(raw, stack, white, **kw)
    with_mask, mask = reflectance(raw, stack, white, return_mask=True, **kw)
    np.testing.assert_array_equal(got, with_mask)
    assert np.all(mask[np.isnan(got)] != 0)
    np.testing.assert_array_equal(got, plain_reflectance(raw, stack.min(axis=0), white, ts=1.0, k=1.0))


def test_non_contiguous_input_takes_the_numpy_path(engine: str, rng: np.random.Generator) -> None:
    raw, dark, white = _scene(rng, (8, 10, 4), np.float32)
    view = np.asfortranarray(raw)
    op = ReflectanceOperator(dark, white, saturation_count=D, base_integration_time_ms=1.0)
    np.testing.assert_array_equal(op(view, integration_time_ms=1.0), op(raw, integration_time_ms=1.0))


@pytest.mark.parametrize("name", ["vnir", "swir"])
@pytest.mark.parametrize("dtype", [np.uint16, np.float32, np.int32, np.float64])
@pytest.mark.parametrize("border", [0, 1, 3])
def test_demosaic_matches_strided_slices(engine: str, name: str, dtype: type, border: int, rng) -> None:  # type: ignore[no-untyped-def]
    cam = load_camera(name)
    frame = rng.integers(0, 2**16, (cam.sensor_rows, cam.sensor_cols)).astype(dtype)
    if np.dtype(dtype).kind == "f":
        frame += rng.random(frame.shape).astype(dtype)  # fractional counts
    got = demosaic(frame, cam, border=border)
    assert got.dtype == np.float32
    assert got.flags.c_contiguous
    np.testing.assert_array_equal(got, demosaic_reference(frame, cam, border))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("bad", [np.nan, -np.nan, np.inf, -np.inf])
def test_demosaic_refuses_non_finite_frames(engine: str, dtype: type, bad: float) -> None:
    cam = load_camera("swir")
    frame = np.full((cam.sensor_rows, cam.sensor_cols), np.finfo(np.float32).max, dtype)  # huge but finite: accepted
    demosaic(frame, cam)
    frame[-1, -1] = bad  # outside the mosaic cells too: any non-finite count is refused
    with pytest.raises(InputError, match="NaN or inf"):
        demosaic(frame, cam)


@pytest.mark.parametrize("name", ["vnir", "swir"])
@pytest.mark.parametrize("where", ["gathered", "last cell", "border cell", "unselected position", "outside the cells"])
@pytest.mark.parametrize("options", [{}, {"median": True}, {"border": 0}, {"correction": "hsi_reflectance"}])
def test_demosaic_finds_a_non_finite_count_anywhere(engine: str, name: str, where: str, options: dict) -> None:
    cam = load_camera(name)
    frame = np.ones((cam.sensor_rows, cam.sensor_cols), np.float32)
    demosaic(frame, cam, **options)
    r0, c0 = cam.filter_offset_row, cam.filter_offset_col
    unselected = sorted(set(range(cam.n_mosaic)) - {int(k) for k in cam.band_indices})
    if where == "unselected position" and not unselected:
        pytest.skip("every mosaic position of this camera is a selected band")
    u = unselected[0] if unselected else 0
    grid = cam.mosaic_grid_shape
    row, col = {
        "gathered": (r0 + 5 * cam.pattern_rows + 1, c0 + 7 * cam.pattern_cols + 2),
        "last cell": (r0 + (grid[0] - 1) * cam.pattern_rows - 1, c0 + (grid[1] - 1) * cam.pattern_cols - 1),
        "border cell": (r0, c0 + 1),
        "unselected position": (r0 + 3 * cam.pattern_rows + u // cam.pattern_cols,
                                c0 + 4 * cam.pattern_cols + u % cam.pattern_cols),
        "outside the cells": (cam.sensor_rows - 1, cam.sensor_cols - 1),
    }[where]  # fmt: skip
    frame[row, col] = np.nan
    with pytest.raises(InputError, match="NaN or inf"):
        demosaic(frame, cam, **options)


def test_demosaic_of_a_non_contiguous_frame(engine: str, rng: np.random.Generator) -> None:
    cam = load_camera("swir")
    frame = rng.integers(0, 4000, (cam.sensor_rows, cam.sensor_cols)).astype(np.uint16)
    np.testing.assert_array_equal(demosaic(np.asfortranarray(frame), cam), demosaic_reference(frame, cam))


@pytest.mark.parametrize("n_bands", [1, 2, 4, 6, 9, 24])
def test_registration_band_groups_are_plain_copies(engine: str, n_bands: int, rng: np.random.Generator) -> None:
    from hyperdrive.registration.tiles import _group_parts, _groups

    cube = rng.random((13, 17, n_bands), dtype=np.float32)
    cube[2, 3, n_bands - 1] = np.nan
    for c in (cube, np.asfortranarray(cube), cube.astype(np.float64)):
        parts = _group_parts(c)
        assert len(parts) == len(_groups(n_bands))
        for (s, e, ch), part in zip(_groups(n_bands), parts, strict=True):
            idx = list(range(s, e)) + [e - 1] * (ch - (e - s))
            assert part.shape == (13, 17, ch)
            assert part.flags.c_contiguous
            np.testing.assert_array_equal(part, c[..., idx])


def test_registration_is_the_same_bits_with_and_without_the_kernel(engine: str, rng: np.random.Generator) -> None:
    from hyperdrive.registration import Registrar

    h_v = np.array([[3.0, 0.05, 4.0], [-0.02, 3.1, 2.0], [1e-5, 0.0, 1.0]])
    h_s = np.array([[4.0, 0.0, 1.0], [0.02, 4.0, 0.0], [0.0, 1e-5, 1.0]])
    v = rng.random((30, 40, 7), dtype=np.float32)
    s = rng.random((25, 30, 2), dtype=np.float32)
    v[4, 5, 2] = np.nan
    kw = {"vnir_wavelength_nm": np.arange(7) * 10.0 + 700, "swir_wavelength_nm": [1200.0, 1300.0]}
    got = Registrar(v.shape, s.shape, (100, 130), (h_v, h_s), threads=1, **kw)(v, s).cube  # type: ignore[arg-type]
    # the reference: every group copied by NumPy (what the engine does without numba)
    saved = dict(_kernels._COMPILED)
    try:
        _kernels._COMPILED["split_bands"] = None
        want = Registrar(v.shape, s.shape, (100, 130), (h_v, h_s), threads=1, **kw)(v, s).cube  # type: ignore[arg-type]
    finally:
        _kernels._COMPILED.clear()
        _kernels._COMPILED.update(saved)
    np.testing.assert_array_equal(got, want)
    assert np.isnan(got).any()


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint16, np.int32])
@pytest.mark.parametrize("layout", ["bip", "bsq"])
def test_normalized_difference_matches_plain_numpy(engine: str, dtype: type, layout: str, rng) -> None:  # type: ignore[no-untyped-def]
    from hyperdrive.terrain.indices import normalized_difference

    cube = (rng.random((23, 31, 4)) * 3).astype(dtype)
    if np.dtype(dtype).kind == "f":
        cube[1, 2, 0] = np.nan
        cube[3, 4, 1] = np.inf
        cube[5, 6, 0], cube[5, 6, 2] = 1.0, -1.0  # a + b = 0: x / 0
        cube[7, 8, 0], cube[7, 8, 2] = 3e38, 3e38  # float32 overflow in the sum
    cube[9, 10, 0] = cube[9, 10, 2] = 0  # 0 / 0
    if layout == "bsq":
        cube = np.moveaxis(np.ascontiguousarray(np.moveaxis(cube, 2, 0)), 0, 2)
    wl = [660.0, 700.0, 900.0, 1000.0]
    got = normalized_difference(cube, wl, 660.0, 900.0).map
    a, b = cube[..., 0].astype(np.float32), cube[..., 2].astype(np.float32)
    with np.errstate(all="ignore"):
        want = (a - b) / (a + b)
    want[np.isinf(want)] = np.nan
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, want)


def _index_maps(rng: np.random.Generator) -> list[np.ndarray]:
    base = rng.uniform(-0.3, 0.9, (37, 41)).astype(np.float32)
    with_bad = base.copy()
    with_bad.flat[::13] = np.nan
    with_bad.flat[5::29] = 1.5  # outside [-1, 1]: left out of the histogram, above the threshold
    with_bad.flat[7::31] = -np.inf
    with_bad.flat[9::37] = np.inf
    bimodal = np.concatenate([rng.normal(-0.2, 0.05, 700), rng.normal(0.6, 0.1, 817)]).astype(np.float32)
    edges = np.linspace(-1, 1, 257, dtype=np.float32)[rng.integers(0, 257, 500)]  # values on bin edges
    tiny = (0.25 + rng.integers(0, 3, 200) * np.float32(1e-7)).astype(np.float32)  # a range of a few ulps
    return [
        base,
        with_bad,
        bimodal.reshape(37, 41),
        edges,
        tiny,
        np.full((5, 6), 0.3, np.float32),  # one value
        np.full((5, 6), np.nan, np.float32),  # none
        np.array([2.0, np.nan, -3.0], np.float32),  # none in range
        np.array([-1.0, 1.0, 1.0], np.float32),
    ]


@pytest.mark.parametrize("nbins", [256, 7, 300])
# 1 << 19: the default (these maps run in one pass); 2: every map's range and histogram on two threads
@pytest.mark.parametrize("split_min", [1 << 19, 2])
def test_split_above_is_the_same_with_and_without_the_kernels(
    nbins: int, split_min: int, rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    from skimage.filters import threshold_otsu

    from hyperdrive.terrain import segmentation
    from hyperdrive.terrain.segmentation import split_above

    monkeypatch.setattr(segmentation, "_SPLIT_MIN_VALUES", split_min)

    for values in _index_maps(rng):
        got_t, got_m = split_above(values, nbins=nbins)
        saved = dict(_kernels._COMPILED)
        try:
            for name in _kernels._SOURCES:
                _kernels._COMPILED[name] = None
            want_t, want_m = split_above(values, nbins=nbins)
        finally:
            _kernels._COMPILED.clear()
            _kernels._COMPILED.update(saved)
        assert got_t == want_t
        np.testing.assert_array_equal(got_m, want_m)
        kept = values[(values >= -1) & (values <= 1)]
        if np.unique(kept).size > 1:  # scikit-image itself, on the values within [-1, 1]
            try:
                with warnings.catch_warnings():
                    # scikit-image 0.24 (the lowest allowed) divides 0 by 0 for empty end bins of its own
                    # histogram and leaves the warning to the caller; newer releases silence it
                    warnings.simplefilter("ignore", RuntimeWarning)
                    reference = threshold_otsu(kept, nbins=nbins)
            except ValueError:  # NumPy cannot make that many finite bins over a few ulps; hyperdrive can
                continue
            assert got_t == float(np.float32(reference))


@pytest.mark.skipif(not _kernels.numba_enabled(), reason="numba is not installed (or HYPERDRIVE_NUMBA=0)")
def test_index_range_takes_min_and_max_over_the_values_in_bounds(rng: np.random.Generator) -> None:
    fn = _kernels.kernel("index_range")
    assert fn is not None
    v = rng.uniform(-1.3, 1.3, 10_001).astype(np.float32)
    v[::7] = np.nan
    v[3], v[11], v[13] = np.inf, -np.inf, -0.0
    v[17], v[19] = np.float32(-1e-40), np.float32(1e-40)  # subnormals of both signs
    for lo_b, hi_b in ((-1.0, 1.0), (-1e-30, 1e-30), (0.5, 0.5), (2.0, 3.0), (-1.3, -1.2)):
        inside = v[(v >= np.float32(lo_b)) & (v <= np.float32(hi_b))]
        lo, hi, n = fn(v, np.float32(lo_b), np.float32(hi_b))
        assert n == inside.size
        if inside.size:
            assert (lo, hi) == (inside.min(), inside.max())
    ends = np.array([np.nan, -1.0, 1.0, np.nan], np.float32)
    assert fn(ends, np.float32(-1), np.float32(1)) == (-1.0, 1.0, 2)


@pytest.mark.skipif(not _kernels.numba_enabled(), reason="numba is not installed (or HYPERDRIVE_NUMBA=0)")
@pytest.mark.parametrize("halves", [([0.0, 0.5], [-0.0, 0.25]), ([-0.0, -0.5], [0.0, -0.25]), ([0.5, 0.7], [0.7, 0.1])])
def test_the_range_of_two_halves_is_the_range_of_one_pass(halves: tuple, monkeypatch: pytest.MonkeyPatch) -> None:
    from hyperdrive.terrain import segmentation

    fn = _kernels.kernel("index_range")
    flat = np.array(halves[0] + halves[1], np.float32)
    bounds = (np.float32(-1), np.float32(1))
    one = fn(flat, *bounds)
    monkeypatch.setattr(segmentation, "_SPLIT_MIN_VALUES", 2)
    two = segmentation._index_range(fn, flat, bounds)
    assert two == one
    assert [np.signbit(x) for x in two[:2]] == [np.signbit(x) for x in one[:2]]  # -0.0 below +0.0, as one pass
