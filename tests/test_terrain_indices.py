"""Tests of hyperdrive.terrain.indices."""

from __future__ import annotations

import numpy as np
import pytest

import hyperdrive
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.sensors.camera import load_camera
from hyperdrive.terrain.indices import INDICES, nearest_band, normalized_difference, spectral_index

WL = np.array([669.6, 700.0, 899.4, 1122.5, 1299.5])


def test_ndvi_by_hand() -> None:
    cube = np.zeros((2, 2, 5), np.float32)
    cube[..., 0] = [[0.1, 0.2], [0.0, 0.3]]  # red
    cube[..., 2] = [[0.5, 0.2], [0.0, np.nan]]  # NIR
    out = hyperdrive.ndvi(cube, WL)
    assert out.dtype == np.float32
    assert out.shape == (2, 2)
    np.testing.assert_allclose(out[0], [(0.5 - 0.1) / 0.6, 0.0], rtol=1e-6)
    assert np.isnan(out[1, 0])  # zero denominator
    assert np.isnan(out[1, 1])  # NaN input


def test_normalized_difference_reports_nearest_bands() -> None:
    pixels = np.array([[1.0, 2, 3, 4, 6], [2.0, 2, 2, 2, 2]])
    res = hyperdrive.normalized_difference(pixels, WL, 1300, 1119)
    assert (res.used_nm_a, res.used_nm_b) == (1299.5, 1122.5)
    np.testing.assert_allclose(res.map, [(6 - 4) / 10, 0.0])
    m, a, b = spectral_index("smc", pixels, WL)  # unpacks like a tuple
    assert (a, b) == (1299.5, 1122.5)
    np.testing.assert_array_equal(m, res.map)
    assert nearest_band(WL, 905) == 2
    # inf input → NaN, not ±1
    inf = normalized_difference(np.array([[np.inf, 0, 1, 0, 0]]), WL, 669, 899).map
    assert np.isnan(inf[0])


def test_registry_indices_fit_hyperdrive_bands() -> None:
    wl = np.sort(np.r_[load_camera("vnir").wavelength_nm, load_camera("swir").wavelength_nm])
    cube = np.random.default_rng(0).random((3, 4, wl.size)) + 0.1
    for name, idx in INDICES.items():
        res = spectral_index(name, cube, wl)
        assert res.map.shape == (3, 4)
        assert abs(res.used_nm_a - idx.band_a_nm) <= 60
        assert abs(res.used_nm_b - idx.band_b_nm) <= 60
        assert idx.reference
    assert spectral_index("ndvi", cube, wl)[1:] == pytest.approx((899.35, 669.56), abs=0.01)


def test_index_errors() -> None:
    cube = np.ones((2, 2, 5))
    with pytest.raises(InputError, match="one entry per band"):
        normalized_difference(cube, WL[:3], 900, 660)
    with pytest.raises(InputError, match="no band within 60 nm of 1600 nm"):
        normalized_difference(cube, WL, 1600, 660)
    with pytest.raises(InputError, match="same band"):
        normalized_difference(cube, WL, 900, 905)
    with pytest.raises(InputError, match="NaN or inf"):
        normalized_difference(cube, [1, 2, 3, 4, np.nan], 1, 2)
    with pytest.raises(InputError, match="numeric"):
        normalized_difference(np.array(["a", "b"]), [1, 2], 1, 2)
    with pytest.raises(ConfigurationError, match="unknown index"):
        spectral_index("evi", cube, WL)
    with pytest.raises(InputError, match="non-empty"):
        nearest_band([], 900)
