"""Tests of hyperdrive.registration.warp: maximal rectangle, valid areas, register/Registrar."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import hyperdrive
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.registration import Registrar, RegistrationError, maximal_rectangle, register
from hyperdrive.registration.homography import load_homographies, scale_homography, transform_points
from hyperdrive.registration.warp import RECTANGLE_METHODS, valid_area

#: the paper's registered cube (Section III-A)
PAPER_SHAPE = (1012, 1666, 33)
#: allowed deviation from the paper's size [px]
SHAPE_TOL_PX = 4
#: allowed shortfall of a 4×4-binned registration against the native crop / 4 [binned px]
BINNED_TOL_PX = 10


def brute_force_area(mask: np.ndarray) -> int:
    rows, cols = mask.shape
    best = 0
    for r0, r1 in itertools.combinations(range(rows + 1), 2):
        for c0, c1 in itertools.combinations(range(cols + 1), 2):
            if (r1 - r0) * (c1 - c0) > best and mask[r0:r1, c0:c1].all():
                best = (r1 - r0) * (c1 - c0)
    return best


@pytest.mark.parametrize("method", sorted(RECTANGLE_METHODS))
def test_maximal_rectangle_matches_brute_force(method: str, rng: np.random.Generator) -> None:
    for trial in range(40):
        shape = tuple(rng.integers(1, 9, size=2))
        mask = rng.random(shape) < (0.55 + 0.4 * (trial % 2))
        r0, r1, c0, c1 = maximal_rectangle(mask, method=method)
        area = (r1 - r0) * (c1 - c0)
        assert area == brute_force_area(mask)
        if area:
            assert mask[r0:r1, c0:c1].all()


def test_maximal_rectangle_edge_cases() -> None:
    assert maximal_rectangle(np.zeros((3, 4), bool)) == (0, 0, 0, 0)
    assert maximal_rectangle(np.ones((3, 4), bool)) == (0, 3, 0, 4)
    m = np.zeros((6, 7), bool)
    m[2:5, 1:6] = True
    m[0, 0] = True
    assert maximal_rectangle(m, method="histogram-stack") == (2, 5, 1, 6)
    with pytest.raises(InputError, match="2-D"):
        maximal_rectangle(np.ones(4, bool))
    with pytest.raises(ConfigurationError, match="unknown maximal-rectangle method"):
        maximal_rectangle(m, method="greedy")


def test_shipped_homographies_give_paper_shape() -> None:
    vnir = np.ones((215, 407, 24), np.float32)
    swir = np.ones((168, 211, 9), np.float32)
    rgb = np.zeros((2052, 2464, 3), np.uint8)
    res = hyperdrive.register(vnir, swir, rgb.shape, rgb=rgb)
    rows, cols, bands = res.cube.shape
    assert bands == PAPER_SHAPE[2]
    assert abs(rows - PAPER_SHAPE[0]) <= SHAPE_TOL_PX
    assert abs(cols - PAPER_SHAPE[1]) <= SHAPE_TOL_PX
    assert res.cube.dtype == np.float32
    assert np.all(res.cube == 1.0)  # the crop lies inside both valid areas
    assert np.all(np.diff(res.wavelength_nm) > 0)
    r0, r1, c0, c1 = res.box
    assert (r1 - r0, c1 - c0) == (rows, cols)
    assert res.rgb is not None
    assert res.rgb.shape == (rows, cols, 3)


def _scene(xy: np.ndarray) -> np.ndarray:
    # smooth function of RGB-frame coordinates
    x, y = xy[..., 0], xy[..., 1]
    return np.sin(x / 37.0) + np.cos(y / 23.0) + 0.001 * x


def _synthetic_pair(h_v: np.ndarray, h_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cubes = []
    for h, (rows, cols), bands in ((h_v, (40, 60), 3), (h_s, (30, 45), 2)):
        yy, xx = np.mgrid[0:rows, 0:cols]
        xy = transform_points(h, np.c_[xx.ravel(), yy.ravel()]).reshape(rows, cols, 2)
        base = _scene(xy)
        cubes.append(np.stack([base * (k + 1) for k in range(bands)], axis=2).astype(np.float32))
    return cubes[0], cubes[1]


def test_register_recovers_known_mapping() -> None:
    h_v = np.array([[4.0, 0.1, 10.0], [-0.05, 4.1, 5.0], [1e-5, 0.0, 1.0]])
    h_s = np.array([[5.2, 0.0, -8.0], [0.0, 5.0, 3.0], [0.0, 1e-5, 1.0]])
    vnir, swir = _synthetic_pair(h_v, h_s)
    wl_v, wl_s = [700.0, 800.0, 900.0], [1200.0, 1300.0]
    res = register(vnir, swir, (200, 260), (h_v, h_s), vnir_wavelength_nm=wl_v, swir_wavelength_nm=wl_s)
    r0, r1, c0, c1 = res.box
    yy, xx = np.mgrid[r0:r1, c0:c1]
    truth = _scene(np.stack([xx, yy], axis=2).astype(float))
    # bilinear interpolation of a smooth scene sampled every ~4–5 RGB px
    assert np.max(np.abs(res.cube[..., 0] - truth)) < 0.03
    assert np.max(np.abs(res.cube[..., 4] - 2 * truth)) < 0.06
    np.testing.assert_array_equal(res.wavelength_nm, [700, 800, 900, 1200, 1300])
    # the crop is inside both valid areas
    assert valid_area(h_v, (40, 60), (200, 260))[r0:r1, c0:c1].all()
    assert valid_area(h_s, (30, 45), (200, 260))[r0:r1, c0:c1].all()


def test_register_sorts_bands_by_wavelength() -> None:
    h = np.eye(3) * [[2], [2], [1]]
    vnir = np.stack([np.full((20, 20), v, np.float32) for v in (1.0, 2.0)], axis=2)
    swir = np.full((20, 20, 1), 3.0, np.float32)
    res = register(vnir, swir, (40, 40), (h, h), vnir_wavelength_nm=[900, 700], swir_wavelength_nm=[800])
    np.testing.assert_array_equal(res.wavelength_nm, [700, 800, 900])
    np.testing.assert_array_equal(res.cube[0, 0], [2.0, 3.0, 1.0])


def test_nan_pixels_stay_nan_without_smearing() -> None:
    h = np.array([[4.0, 0, 0], [0, 4.0, 0], [0, 0, 1]])
    vnir = np.ones((20, 20, 1), np.float32)
    vnir[10, 10, 0] = np.nan
    swir = np.ones((20, 20, 1), np.float32)
    res = register(vnir, swir, (80, 80), (h, h), vnir_wavelength_nm=[700], swir_wavelength_nm=[1200])
    band = res.cube[..., 0]
    nan = np.isnan(band)
    assert nan.any()
    # NaN only where the NaN source pixel holds most of the interpolation weight: about one source pixel (4×4 RGB px)
    assert nan.sum() <= 5 * 5
    np.testing.assert_allclose(band[~nan], 1.0, atol=1e-6)
    assert not np.isnan(res.cube[..., 1]).any()


def test_binned_homography_gives_binned_shape() -> None:
    h_v, h_s = load_homographies()
    b = 4
    res = register(
        np.ones((215 // b, 407 // b, 24)),
        np.ones((168 // b, 211 // b, 9)),
        (2052 // b, 2464 // b),
        (scale_homography(h_v, cube_binning=b, rgb_scale=b), scale_homography(h_s, cube_binning=b, rgb_scale=b)),
    )
    rows, cols, _ = res.cube.shape
    # binning drops the partial bins (up to 3 native rows/cols) and the interpolation margin grows to
    # half a binned pixel, so the binned crop is a little smaller than the native one scaled down
    assert 0 <= PAPER_SHAPE[0] / b - rows <= BINNED_TOL_PX
    assert 0 <= PAPER_SHAPE[1] / b - cols <= BINNED_TOL_PX


def test_registrar_matches_register_and_is_reusable(rng: np.random.Generator) -> None:
    h_v, h_s = load_homographies()
    b = 4
    hs = (scale_homography(h_v, cube_binning=b, rgb_scale=b), scale_homography(h_s, cube_binning=b, rgb_scale=b))
    reg = Registrar((53, 101), (42, 52), (513, 616), hs)
    v = rng.random((53, 101, 24)).astype(np.float32)
    s = rng.random((42, 52, 9)).astype(np.float32)
    out1 = reg(v, s)
    # same maps and weights; OpenCV/NumPy releases may fuse a multiply-add differently (1 ulp)
    np.testing.assert_allclose(out1.cube, register(v, s, (513, 616), hs).cube, rtol=1e-6, atol=1e-7)
    out2 = reg(v * 2, s * 2)
    np.testing.assert_allclose(out2.cube, 2 * out1.cube, rtol=1e-5)
    assert reg.output_shape == out1.cube.shape


def test_register_errors() -> None:
    h = np.eye(3)
    far = np.array([[1.0, 0, 5000.0], [0, 1.0, 0], [0, 0, 1]])
    v = np.ones((10, 10, 1))
    with pytest.raises(RegistrationError, match="do not overlap"):
        register(v, v, (20, 20), (h, far), vnir_wavelength_nm=[700], swir_wavelength_nm=[1200])
    with pytest.raises(InputError, match="must have shape"):
        Registrar((10, 10), (10, 10), (20, 20), (h, h), vnir_wavelength_nm=[700], swir_wavelength_nm=[1200])(
            np.ones((10, 10, 2)), v
        )
    with pytest.raises(InputError, match="contains inf"):
        register(v * np.inf, v, (20, 20), (h, h), vnir_wavelength_nm=[700], swir_wavelength_nm=[1200])
    with pytest.raises(InputError, match="pair"):
        Registrar((10, 10), (10, 10), (20, 20), (h,), vnir_wavelength_nm=[700], swir_wavelength_nm=[1200])  # type: ignore[arg-type]
    with pytest.raises(InputError, match="3×3"):
        register(v, v, (20, 20), (np.eye(2), h), vnir_wavelength_nm=[700], swir_wavelength_nm=[1200])
    with pytest.raises(ConfigurationError, match="unknown interpolation"):
        register(v, v, (20, 20), (h, h), interpolation="lanczos", vnir_wavelength_nm=[700], swir_wavelength_nm=[1200])
    with pytest.raises(InputError, match="positive finite wavelengths"):
        register(v, v, (20, 20), (h, h), vnir_wavelength_nm=[np.nan], swir_wavelength_nm=[1200])
    with pytest.raises(InputError, match="rgb must have shape"):
        register(v, v, (20, 20), (h, h), rgb=np.zeros((5, 5)), vnir_wavelength_nm=[700], swir_wavelength_nm=[1200])
    with pytest.raises(InputError, match="rows, cols"):
        register(np.ones(5), v, (20, 20), (h, h))


def test_layouts_agree(rng: np.random.Generator) -> None:
    h_v = np.array([[3.0, 0.05, 4.0], [0.0, 3.0, 2.0], [0.0, 0.0, 1.0]])
    h_s = np.array([[4.0, 0.0, 1.0], [0.02, 4.0, 0.0], [0.0, 0.0, 1.0]])
    v = rng.random((30, 40, 6)).astype(np.float32)  # > 4 channels: OpenCV's cubic remap needs chunks
    s = rng.random((25, 30, 2)).astype(np.float32)
    s[3, 4, 1] = np.nan
    kw = {"vnir_wavelength_nm": [700, 1250, 900, 710, 720, 730], "swir_wavelength_nm": [1200, 800]}
    # both layouts use the same warp: compare them method by method (fixed_point=True is "fixed-maps")
    for method in ("perspective", "float-maps", "fixed-maps"):
        bsq = Registrar(v.shape, s.shape, (90, 120), (h_v, h_s), method=method, **kw)(v, s)
        bip = Registrar(v.shape, s.shape, (90, 120), (h_v, h_s), layout="bip", method=method, **kw)(v, s)
        assert bip.cube.flags.c_contiguous
        assert bsq.cube[..., 0].flags.c_contiguous
        np.testing.assert_array_equal(bsq.cube, bip.cube)
    legacy = Registrar(v.shape, s.shape, (90, 120), (h_v, h_s), fixed_point=True, **kw)
    assert legacy.method == "fixed-maps"
    np.testing.assert_array_equal(bsq.wavelength_nm, [700, 710, 720, 730, 800, 900, 1200, 1250])
    clean = np.nan_to_num(s, nan=0.5)
    for interpolation in ("cubic", "nearest"):
        a = register(v, clean, (90, 120), (h_v, h_s), interpolation=interpolation, **kw).cube
        b = register(v, clean, (90, 120), (h_v, h_s), interpolation=interpolation, layout="bip", **kw).cube
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, atol=0.05)  # float vs fixed-point maps
    with pytest.raises(ConfigurationError, match="unknown layout"):
        register(v, s, (90, 120), (h_v, h_s), layout="bil", **kw)


def test_out_buffer_and_fixed_point(rng: np.random.Generator) -> None:
    h = np.array([[3.0, 0.0, 1.0], [0.0, 3.0, 2.0], [0.0, 0.0, 1.0]])
    kw = {"vnir_wavelength_nm": [700, 800], "swir_wavelength_nm": [1200]}
    reg = Registrar((20, 30), (20, 30), (60, 90), (h, h), **kw)
    v = rng.random((20, 30, 2)).astype(np.float32)
    s = rng.random((20, 30, 1)).astype(np.float32)
    first = reg(v, s)
    again = reg(v * 3, s * 3, out=first.cube)
    assert np.shares_memory(again.cube, first.cube)  # written in place
    fresh = Registrar((20, 30), (20, 30), (60, 90), (h, h), **kw)(v * 3, s * 3).cube
    np.testing.assert_array_equal(again.cube, fresh)
    # fixed-point maps agree with float maps to the 1/32-px quantisation
    fixed = Registrar((20, 30), (20, 30), (60, 90), (h, h), fixed_point=True, **kw)(v, s).cube
    np.testing.assert_allclose(fixed, reg(v, s).cube, atol=0.05)
    with pytest.raises(InputError, match="out must be"):
        reg(v, s, out=np.zeros((2, 2, 3), np.float32))
    with pytest.raises(ConfigurationError, match="layout='bsq' only"):
        Registrar((20, 30), (20, 30), (60, 90), (h, h), layout="bip", **kw)(v, s, out=first.cube)
