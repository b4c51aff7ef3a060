"""Tests of hyperdrive.terrain.segmentation."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.filters import threshold_multiotsu, threshold_otsu

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.terrain.segmentation import (
    iou,
    multi_otsu_thresholds,
    otsu_split,
    otsu_threshold,
    vegetation_iou,
    vegetation_mask,
)

WL = np.array([669.6, 780.0, 899.4])


def test_otsu_matches_skimage(rng: np.random.Generator) -> None:
    for trial in range(5):
        values = np.r_[rng.normal(0.1, 0.05, 3000 + trial * 100), rng.normal(0.7, 0.1, 2000)].astype(np.float32)
        ref = threshold_otsu(values.astype(np.float64))
        width = (values.max() - values.min()) / 256
        assert abs(otsu_threshold(values) - ref) <= width
    with_nan = values.copy()
    with_nan[::7] = np.nan
    ref = threshold_otsu(with_nan[np.isfinite(with_nan)].astype(np.float64))
    assert abs(otsu_threshold(with_nan.reshape(-1, 50)) - ref) <= width


def test_otsu_with_many_ties_equals_skimage_exactly(rng: np.random.Generator) -> None:
    """Quantised values (many exact ties, many on bin edges): same threshold and mask as scikit-image."""
    for trial in range(60):
        steps = int(rng.integers(2, 300))
        levels = np.unique(np.round(rng.uniform(-1, 1, int(rng.integers(3, 40))) * steps) / steps)
        values = rng.choice(levels, size=(40, 55)).astype(np.float32)
        if trial % 2:
            values[rng.random(values.shape) < 0.1] = np.nan
        finite = values[np.isfinite(values)]
        if np.unique(finite).size < 2:
            continue
        ref = threshold_otsu(finite)
        threshold, mask = otsu_split(values)
        assert threshold == float(ref)
        np.testing.assert_array_equal(mask, np.isfinite(values) & (values > ref))
        assert otsu_threshold(values) == threshold
        for nbins in (7, 300):
            assert otsu_split(values, nbins=nbins)[0] == float(threshold_otsu(finite, nbins=nbins))


def test_otsu_degenerate_and_errors() -> None:
    assert otsu_threshold(np.full(10, 0.3)) == pytest.approx(0.3)
    assert otsu_threshold([0.0, 1.0]) == pytest.approx(threshold_otsu(np.array([0.0, 1.0])), abs=1 / 256)
    with pytest.raises(InputError, match="no finite values"):
        otsu_threshold(np.full(4, np.nan))
    with pytest.raises(InputError, match="inf"):
        otsu_threshold([0.0, np.inf, 1.0])
    with pytest.raises(InputError, match="nbins"):
        otsu_threshold([0.0, 1.0], nbins=1)


def test_multi_otsu(rng: np.random.Generator) -> None:
    v = np.r_[rng.normal(0, 0.05, 500), rng.normal(0.5, 0.05, 500), rng.normal(1, 0.05, 500)]
    v[:5] = np.nan
    t = multi_otsu_thresholds(v, classes=3)
    np.testing.assert_allclose(t, threshold_multiotsu(v[np.isfinite(v)], classes=3))
    with pytest.raises(InputError, match="classes"):
        multi_otsu_thresholds(v, classes=1)


def _scene(rng: np.random.Generator, gain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    truth = np.zeros((40, 50), bool)
    truth[5:25, 10:40] = True
    refl = np.empty((40, 50, 3))
    refl[..., 0] = np.where(truth, 0.05, 0.25)  # red: vegetation dark
    refl[..., 1] = 0.3
    refl[..., 2] = np.where(truth, 0.5, 0.3)  # NIR: vegetation bright
    refl *= 1 + 0.05 * rng.standard_normal(refl.shape)
    return refl * gain, truth


def test_vegetation_mask_on_calibrated_and_uncalibrated(rng: np.random.Generator) -> None:
    refl, truth = _scene(rng, np.ones(3))
    score, seg = vegetation_iou(refl, WL, truth)
    assert score > 0.95
    assert seg.threshold == seg.thresholds[-1]
    # counts with a strongly wavelength-dependent gain: NDVI is biased but Otsu still splits two classes
    counts, _ = _scene(rng, np.array([3000.0, 2000.0, 600.0]))
    score_raw, seg_raw = vegetation_iou(counts, WL, truth)
    assert seg_raw.ndvi.mean() < seg.ndvi.mean()
    assert 0 <= score_raw <= 1
    multi = vegetation_mask(refl, WL, method="multi-otsu", classes=2)
    assert iou(multi.mask, truth) > 0.95
    refl[0, 0] = np.nan
    assert not vegetation_mask(refl, WL).mask[0, 0]
    with pytest.raises(ConfigurationError, match="unknown threshold method"):
        vegetation_mask(refl, WL, method="kmeans")


def test_iou() -> None:
    a = np.array([[1, 1, 0, 0]], bool)
    b = np.array([[0, 1, 1, 0]], bool)
    assert iou(a, b) == pytest.approx(1 / 3)
    assert iou(a, b, valid=np.array([[0, 1, 1, 1]], bool)) == pytest.approx(1 / 2)
    assert iou(np.zeros(3, bool), np.zeros(3, bool)) == 1.0
    with pytest.raises(InputError, match="same shape"):
        iou(a, b.ravel())
    with pytest.raises(InputError, match="valid must have shape"):
        iou(a, b, valid=np.ones(2, bool))


def test_index_outliers_do_not_decide_the_threshold() -> None:
    """Noise on near-zero reflectance gives NDVI far outside [-1, 1]; Otsu ignores it, the mask keeps it."""
    from hyperdrive.pipeline.streaming.maps import TerrainMaps
    from hyperdrive.terrain.segmentation import split_above, vegetation_mask

    rng = np.random.default_rng(4)
    wl = np.array([661.0, 901.0])
    red = np.where(rng.random((60, 80)) < 0.5, 0.05, 0.25).astype(np.float32)  # half vegetation
    nir = np.where(red < 0.1, 0.45, 0.3).astype(np.float32)
    cube = np.stack([red, nir], axis=-1) + rng.normal(0, 0.005, (60, 80, 2)).astype(np.float32)
    clean = vegetation_mask(cube, wl)
    noisy = cube.copy()
    noisy[:3, :, 0] = -0.011  # dark, negative red: NDVI ≈ 1.05 … 1.1
    noisy[3:5, :, :] = [[-0.0101, 0.0099]]  # NDVI ≈ -100 (nir + red ≈ 0)
    noisy[5, :, :] = [[0.0099, -0.0101]]  # NDVI ≈ 100
    got = vegetation_mask(noisy, wl)
    assert 0.1 < got.threshold < 0.6
    assert got.threshold == pytest.approx(clean.threshold, abs=0.02)
    assert got.mask[:3].all()  # NDVI > 1: above the threshold
    assert not got.mask[3:5].any()
    assert got.mask[5].all()
    np.testing.assert_array_equal(got.mask[6:], clean.mask[6:])
    t, mask = split_above(got.ndvi)
    assert t == pytest.approx(got.threshold)
    np.testing.assert_array_equal(mask, got.mask)
    maps = TerrainMaps(("ndvi",)).on_cube(noisy, wl, prefix="")
    np.testing.assert_array_equal(maps["vegetation"], got.mask)
