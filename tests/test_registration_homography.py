"""Tests of hyperdrive.registration.homography."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hyperdrive.errors import FileFormatError, InputError
from hyperdrive.registration.homography import (
    RGB_NATIVE_SHAPE,
    load_homographies,
    load_homography,
    scale_homography,
    transform_points,
    transform_xy,
    validate_homography,
)


def test_shipped_homographies_load_and_map_into_rgb_frame() -> None:
    h_v, h_s = load_homographies()
    assert h_v.shape == h_s.shape == (3, 3)
    assert h_v[2, 2] == h_s[2, 2] == 1.0
    np.testing.assert_array_equal(load_homography("ximea"), h_v)
    # cube centres land inside the 2052×2464 RGB frame
    for h, (rows, cols) in ((h_v, (215, 407)), (h_s, (168, 211))):
        x, y = transform_points(h, [[(cols - 1) / 2, (rows - 1) / 2]])[0]
        assert 0 < x < RGB_NATIVE_SHAPE[1]
        assert 0 < y < RGB_NATIVE_SHAPE[0]


def test_transform_points_by_hand() -> None:
    h = np.array([[2.0, 0, 1], [0, 3.0, 2], [0, 0, 1]])
    np.testing.assert_allclose(transform_points(h, [[1, 1], [0, 0]]), [[3, 5], [1, 2]])
    h2 = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.5, 0, 1]])
    np.testing.assert_allclose(transform_points(h2, [[2, 4]]), [[1, 2]])  # w = 0.5·2 + 1 = 2
    with pytest.raises(InputError, match=r"\(n, 2\)"):
        transform_points(h, [1, 2, 3])


def test_transform_xy_elementwise_any_shape() -> None:
    h = np.array([[2.0, 0, 1], [0, 3.0, 2], [0.5, 0, 1]])
    x, y = np.array([[0.0, 2.0], [4.0, 6.0]]), np.array([[1.0, 1.0], [0.0, 2.0]])
    gx, gy = transform_xy(h, x, y)
    assert gx.shape == gy.shape == (2, 2)
    np.testing.assert_allclose(
        np.stack([gx.ravel(), gy.ravel()], axis=1), transform_points(h, np.c_[x.ravel(), y.ravel()])
    )
    np.testing.assert_allclose(gx, (2 * x + 1) / (0.5 * x + 1))
    hx, _ = transform_xy(np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0]]), np.array([0.0]), np.array([1.0]))
    assert np.isinf(hx[0]) or np.isnan(hx[0])  # a point at infinity, without a warning


@pytest.mark.parametrize("camera", ["vnir", "swir"])
@pytest.mark.parametrize("binning", [1, 2, 4, 8])
def test_scale_homography_maps_binned_centres_of_the_shipped_pair(camera: str, binning: int) -> None:
    """The simulator's binned drives: cube and RGB frame both reduced by b (``cube_binning = rgb_scale = b``)."""
    h = load_homography(camera)
    hb = scale_homography(h, cube_binning=binning, rgb_scale=binning)
    for col, row in [(0, 0), (3, 7), (20, 11)]:
        # binned pixel (row, col) is centred on native pixel b·i + (b − 1)/2; RGB goes back the same way
        v = h @ np.array([binning * col + (binning - 1) / 2, binning * row + (binning - 1) / 2, 1.0])
        expected = ((v[0] / v[2] - (binning - 1) / 2) / binning, (v[1] / v[2] - (binning - 1) / 2) / binning)
        got = transform_xy(hb, np.array(col, float), np.array(row, float))
        np.testing.assert_allclose([float(got[0]), float(got[1])], expected, rtol=0, atol=1e-9)
    assert hb[2, 2] == 1.0


def test_scale_homography_centre_rule() -> None:
    # native: RGB = 5·cube. With binning b = 2 on both sides the binned map must stay the same scale,
    # and binned cube pixel 0 (native centre 0.5) maps to native RGB 2.5 = binned RGB (2.5 − 0.5)/2 = 1
    h = np.diag([5.0, 5.0, 1.0])
    hb = scale_homography(h, cube_binning=2, rgb_scale=2)
    np.testing.assert_allclose(transform_points(hb, [[0, 0], [10, 4]]), [[1, 1], [51, 21]])
    # only the cube binned: binned pixel i ↔ native 2i + 0.5
    hc = scale_homography(h, cube_binning=2)
    np.testing.assert_allclose(transform_points(hc, [[3, 1]]), [[32.5, 12.5]])
    # consistency with mapping native points: binned → native → RGB native → RGB binned
    rng = np.random.default_rng(0)
    hr = np.eye(3) + rng.normal(scale=[[0.1, 0.1, 5], [0.1, 0.1, 5], [1e-5, 1e-5, 0]])
    pts = rng.random((5, 2)) * 50
    native = pts * 3 + 1.0
    rgb_native = transform_points(hr, native)
    expected = (rgb_native - 1.5) / 4
    np.testing.assert_allclose(transform_points(scale_homography(hr, cube_binning=3, rgb_scale=4), pts), expected)


def test_validate_and_file_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="3×3"):
        validate_homography(np.eye(4))
    with pytest.raises(InputError, match="NaN"):
        validate_homography(np.full((3, 3), np.nan))
    with pytest.raises(InputError, match="singular"):
        validate_homography(np.zeros((3, 3)))
    with pytest.raises(InputError, match="positive finite"):
        scale_homography(np.eye(3), cube_binning=0)
    bad = tmp_path / "h.txt"
    bad.write_text("1 2\n3 4\n")
    with pytest.raises(FileFormatError, match=r"h\.txt: expected 3 rows"):
        load_homography(bad)
    bad.write_text("a b c\n")
    with pytest.raises(FileFormatError, match="not a text"):
        load_homography(bad)
    with pytest.raises(FileFormatError, match="no such homography file"):
        load_homography(tmp_path / "missing.txt")
    good = tmp_path / "g.txt"
    np.savetxt(good, 2 * np.eye(3))
    np.testing.assert_array_equal(load_homography(good), np.eye(3))
