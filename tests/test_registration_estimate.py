"""Tests of hyperdrive.registration.estimate: recover known homographies from synthetic scenes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.registration import RegistrationError
from hyperdrive.registration.estimate import (
    estimate_homography_from_checkerboard,
    estimate_homography_from_features,
    estimate_homography_from_points,
    to_uint8,
)
from hyperdrive.registration.homography import transform_points

#: a band pixel → RGB pixel map like the HYPER DRIVE ones (scale ~2.5, slight rotation and perspective)
H_TRUE = np.array([[2.5, 0.08, 30.0], [-0.06, 2.45, 20.0], [2e-5, -1e-5, 1.0]])
BAND_SHAPE = (150, 200)
RGB_SHAPE = (420, 560)
#: recovered maps must agree with the truth to this many RGB pixels over the band image
MAP_TOL_PX = 1.0


def _map_error(h: np.ndarray) -> float:
    yy, xx = np.mgrid[0 : BAND_SHAPE[0] : 10, 0 : BAND_SHAPE[1] : 10]
    pts = np.c_[xx.ravel(), yy.ravel()].astype(float)
    return float(np.max(np.linalg.norm(transform_points(h, pts) - transform_points(H_TRUE, pts), axis=1)))


def _band_view(rgb: np.ndarray) -> np.ndarray:
    # the band camera sees RGB pixel H·p at its pixel p
    return cv2.warpPerspective(
        rgb, H_TRUE, (BAND_SHAPE[1], BAND_SHAPE[0]), flags=cv2.INTER_AREA | cv2.WARP_INVERSE_MAP
    ).astype(np.float32)


def _texture(rng: np.random.Generator) -> np.ndarray:
    noise = rng.random(RGB_SHAPE).astype(np.float32)
    img = cv2.GaussianBlur(noise, (0, 0), 6) + 0.5 * cv2.GaussianBlur(noise, (0, 0), 2)
    for _ in range(60):
        x, y = rng.integers(0, RGB_SHAPE[1]), rng.integers(0, RGB_SHAPE[0])
        cv2.circle(img, (int(x), int(y)), int(rng.integers(5, 25)), float(rng.random()), -1)
    return img


def test_points_recover_homography(rng: np.random.Generator) -> None:
    src = rng.random((30, 2)) * [BAND_SHAPE[1], BAND_SHAPE[0]]
    dst = transform_points(H_TRUE, src) + rng.normal(scale=0.3, size=(30, 2))
    est = estimate_homography_from_points(src, dst)
    assert est
    assert est.homography is not None
    assert _map_error(est.homography) < MAP_TOL_PX
    assert 0.2 < est.rms_error_px < 0.6  # about the injected noise
    assert est.n_inliers == est.n_points == 30


def test_points_with_outliers_need_ransac(rng: np.random.Generator) -> None:
    src = rng.random((40, 2)) * [BAND_SHAPE[1], BAND_SHAPE[0]]
    dst = transform_points(H_TRUE, src)
    dst[:6] += rng.normal(scale=40.0, size=(6, 2))
    plain = estimate_homography_from_points(src, dst, max_rms_px=2.0)
    assert not plain
    assert "RMS reprojection error" in plain.reason
    assert plain.homography is not None  # kept for inspection
    robust = estimate_homography_from_points(src, dst, ransac_threshold_px=2.0)
    assert robust
    assert robust.homography is not None
    assert _map_error(robust.homography) < MAP_TOL_PX
    assert robust.n_inliers == 34
    assert not robust.inliers[:6].any()
    with pytest.raises(RegistrationError, match="refused: RMS reprojection error"):
        estimate_homography_from_points(src, dst, raise_on_failure=True)


def test_points_refusals_and_errors() -> None:
    est = estimate_homography_from_points([[0, 0], [1, 0], [0, 1]], [[0, 0], [1, 0], [0, 1]])
    assert not est
    assert "at least 4" in est.reason
    with pytest.raises(RegistrationError, match="at least 4"):
        estimate_homography_from_points([[0, 0]], [[0, 0]], raise_on_failure=True)
    with pytest.raises(InputError, match="same number"):
        estimate_homography_from_points(np.zeros((4, 2)), np.zeros((5, 2)))
    with pytest.raises(InputError, match="NaN"):
        estimate_homography_from_points(np.full((4, 2), np.nan), np.zeros((4, 2)))
    collinear = np.c_[np.arange(6.0), np.arange(6.0)]
    est = estimate_homography_from_points(collinear, collinear * 2)
    assert not est
    assert est.reason


def test_checkerboard_recovers_homography() -> None:
    rgb = np.full(RGB_SHAPE, 0.8, np.float32)
    square = 32
    x0, y0 = 60, 50
    for i in range(8):
        for j in range(11):
            if (i + j) % 2 == 0:
                rgb[y0 + i * square : y0 + (i + 1) * square, x0 + j * square : x0 + (j + 1) * square] = 0.1
    band = _band_view(rgb)
    est = estimate_homography_from_checkerboard(band, rgb, (10, 7))
    assert est, est.reason
    assert est.homography is not None
    assert est.n_points == 70
    assert _map_error(est.homography) < MAP_TOL_PX
    miss = estimate_homography_from_checkerboard(band, rgb, (5, 13))
    assert not miss
    assert "no 5×13 checkerboard found" in miss.reason
    with pytest.raises(InputError, match="pattern_size"):
        estimate_homography_from_checkerboard(band, rgb, (1, 7))


@pytest.mark.parametrize(("detector", "downscale"), [("sift", 1.0), ("orb", 2.5)])
def test_features_recover_homography(detector: str, downscale: float, rng: np.random.Generator) -> None:
    rgb = _texture(rng)
    band = _band_view(rgb)
    est = estimate_homography_from_features(band, rgb, detector=detector, rgb_downscale=downscale, max_rms_px=3.0)
    assert est, est.reason
    assert est.homography is not None
    assert est.n_inliers >= 15
    assert _map_error(est.homography) < 2 * MAP_TOL_PX


def test_features_refuse_unrelated_images(rng: np.random.Generator) -> None:
    rgb = _texture(rng)
    other = _band_view(_texture(np.random.default_rng(99)))
    est = estimate_homography_from_features(other, rgb, min_inliers=40)
    assert not est
    assert "inliers" in est.reason or "matches" in est.reason
    flat = estimate_homography_from_features(np.ones(BAND_SHAPE), rgb)
    assert not flat
    assert "too few features" in flat.reason
    with pytest.raises(RegistrationError, match="refused"):
        estimate_homography_from_features(np.ones(BAND_SHAPE), rgb, raise_on_failure=True)
    with pytest.raises(ConfigurationError, match="unknown feature detector"):
        estimate_homography_from_features(other, rgb, detector="surf")
    with pytest.raises(InputError, match="rgb_downscale"):
        estimate_homography_from_features(other, rgb, rgb_downscale=0)


def test_to_uint8() -> None:
    img = np.array([[0.0, 1.0], [2.0, np.nan]])
    out = to_uint8(img, percentiles=(0, 100))
    np.testing.assert_array_equal(out, [[0, 127], [255, 0]])
    assert to_uint8(np.zeros((3, 3, 3))).shape == (3, 3)
    with pytest.raises(InputError, match="no finite"):
        to_uint8(np.full((2, 2), np.nan))
    with pytest.raises(InputError, match="rows, cols"):
        to_uint8(np.zeros(3))
