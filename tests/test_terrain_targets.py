"""Tests of hyperdrive.terrain.targets."""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive.calibration.reflectance import minmax_reflectance
from hyperdrive.errors import InputError
from hyperdrive.terrain.targets import PAPER_CLAIMS, check_targets, flatness, target_stats

WL = np.array([670.0, 750.0, 850.0, 940.0, 1122.0, 1195.0, 1300.0, 1650.0])


def test_flatness_by_hand() -> None:
    chk = flatness([1.0, 1.1, 0.9, 1.0], [1, 2, 3, 4], tolerance=0.05)
    assert chk.max_deviation == pytest.approx(0.1)
    assert chk.worst_nm == 2
    assert not chk.passed
    ok = flatness([1.0, 1.02, 0.5], [1, 2, 100], tolerance=0.05, exclude_nm=[100])
    assert ok.passed
    assert ok.max_deviation == pytest.approx(0.01 / 1.01)
    with pytest.raises(InputError, match="equal length"):
        flatness([1.0], [1, 2], tolerance=0.1)
    with pytest.raises(InputError, match="positive"):
        flatness([0.0, 0.0], [1, 2], tolerance=0.1)


def test_check_targets_and_min_max_baseline(rng: np.random.Generator) -> None:
    rows, cols = 20, 30
    truth = np.full((rows, cols), 0.3)
    spectralon = np.zeros((rows, cols), bool)
    spectralon[2:8, 2:10] = True
    grey = np.zeros((rows, cols), bool)
    grey[10:16, 12:20] = True
    truth[spectralon] = 0.99
    truth[grey] = 0.2
    refl = truth[..., None] * (1 + 0.01 * rng.standard_normal((rows, cols, WL.size)))
    refl[..., 5] *= 0.8  # the 1195 nm absorption band the paper excludes
    rep = check_targets(refl, WL, {"spectralon": spectralon, "grey": grey}, {"spectralon": 0.99, "grey": 0.2})
    s = rep["spectralon"]
    assert s.stats.n_pixels == 48
    assert s.mean_abs_deviation < 0.05
    assert s.flatness["vnir"].passed
    assert s.flatness["swir"].passed  # 1195 nm excluded
    assert s.flatness["vnir"].tolerance == PAPER_CLAIMS["vnir"].tolerance
    # naive eq. 1 with a white reference taken under a different illumination fails the flatness claim
    illum_then = np.linspace(1.0, 2.0, WL.size)
    illum_now = np.linspace(1.5, 1.0, WL.size)
    dark = 50.0
    raw = refl * illum_now * 1000 + dark
    naive = minmax_reflectance(raw, dark, illum_then * 1000 + dark)
    rep_naive = check_targets(naive, WL, {"spectralon": spectralon}, {"spectralon": 0.99})
    assert not rep_naive["spectralon"].flatness["vnir"].passed
    assert rep_naive["spectralon"].mean_abs_deviation > s.mean_abs_deviation
    # eq. 1 by hand, and a non-positive reference → NaN
    np.testing.assert_allclose(minmax_reflectance([[150.0, 10.0]], 50.0, [250.0, 10.0]), [[0.5, np.nan]])


def test_target_errors() -> None:
    cube = np.ones((4, 4, WL.size))
    with pytest.raises(InputError, match="selects no pixels"):
        target_stats(cube, np.zeros((4, 4), bool))
    with pytest.raises(InputError, match="no known reflectance"):
        check_targets(cube, WL, {"x": np.ones((4, 4), bool)}, {})
    with pytest.raises(InputError, match="one wavelength per band"):
        check_targets(cube, WL[:2], {}, {})
    nan = cube.copy()
    nan[..., 0] = np.nan
    with pytest.raises(InputError, match="no finite pixel"):
        target_stats(nan, np.ones((4, 4), bool))
    with pytest.raises(InputError, match="does not broadcast"):
        minmax_reflectance(np.ones((2, 3)), 0.0, np.ones(4))
