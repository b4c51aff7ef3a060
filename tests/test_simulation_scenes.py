"""Tests of hyperdrive.simulation.scenes: common area and procedural scenes (homographies: registration's)."""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive.registration.homography import load_homography
from hyperdrive.simulation import scenes
from hyperdrive.simulation.scenes import (
    MATERIAL_IDS,
    MATERIAL_NAMES,
    MAX_MOISTURE_PCT,
    Ellipse,
    NoiseField,
    RotatedRect,
    common_area,
    make_drive_scene,
)

NATIVE_CUBE = {"vnir": (215, 407), "swir": (168, 211)}


def _hand_map(h: np.ndarray, x: float, y: float) -> tuple[float, float]:
    v = h @ np.array([x, y, 1.0])
    return v[0] / v[2], v[1] / v[2]


def test_load_homography_scales_match_resolution() -> None:
    # SWIR pixels are coarser than VNIR pixels on the RGB grid (≈8.2 vs ≈5.0 RGB px per cube px)
    assert load_homography("swir")[0, 0] == pytest.approx(8.18, abs=0.01)
    assert load_homography("vnir")[0, 0] == pytest.approx(5.04, abs=0.01)


def test_common_area_lies_inside_both_cube_footprints() -> None:
    x0, y0, x1, y1 = common_area(margin=0.0)
    assert x1 - x0 > 1500
    assert y1 - y0 > 900
    for camera, (rows, cols) in NATIVE_CUBE.items():
        hinv = np.linalg.inv(load_homography(camera))
        for x, y in [(x0, y0), (x1, y0), (x0, y1), (x1, y1)]:
            cx, cy = _hand_map(hinv, x, y)
            assert -1e-6 <= cx <= cols - 1 + 1e-6
            assert -1e-6 <= cy <= rows - 1 + 1e-6


def test_noise_field_is_smooth_unit_variance() -> None:
    field = NoiseField.random(np.random.default_rng(3), wavelength_px=(100.0, 200.0), n_terms=8)
    y, x = np.mgrid[0:4000:7, 0:4000:7].astype(float)
    values = field(x, y)
    assert values.std() == pytest.approx(1.0, abs=0.2)
    # neighbouring pixels differ by much less than the field's spread
    line = field(np.arange(100.0), np.zeros(100))
    assert np.abs(np.diff(line)).max() < 0.5


def test_shapes_contain() -> None:
    rect = RotatedRect(10.0, 20.0, 5.0, 2.0, angle_deg=90.0)
    x = np.array([10.0, 10.0, 14.0, 11.9])
    y = np.array([24.0, 26.0, 20.0, 20.0])
    np.testing.assert_array_equal(rect.contains(x, y), [True, False, False, True])
    disc = Ellipse(0.0, 0.0, 3.0, 3.0)
    np.testing.assert_array_equal(disc.contains(np.array([2.9, 3.1]), np.zeros(2)), [True, False])


def test_drive_scene_targets_and_truth() -> None:
    scene = make_drive_scene(np.random.default_rng(11))
    tile, checker = scene.spectralon, scene.checker
    s = scene.sample(np.array([tile.cx]), np.array([tile.cy]))
    assert MATERIAL_NAMES[int(s.label[0]) - 1] == "spectralon"
    # the six grey patches run white → black along the checker
    a = np.deg2rad(checker.angle_deg)
    u = (np.arange(6) - 2.5) / 3.0 * checker.half_w
    px, py = checker.cx + np.cos(a) * u, checker.cy + np.sin(a) * u
    got = scene.sample(px, py).label
    np.testing.assert_array_equal(got, [MATERIAL_IDS[f"checker_grey_{k}"] for k in range(1, 7)])
    # targets inside the common area, never shadowed
    x0, y0, x1, y1 = common_area(margin=0.0)
    for t in (tile, checker):
        assert x0 < t.cx - t.half_w
        assert t.cx + t.half_w < x1
        assert y0 < t.cy - t.half_h
        assert t.cy + t.half_h < y1


@pytest.mark.parametrize("seed", range(6))
def test_drive_scene_invariants(seed: int) -> None:
    scene = make_drive_scene(np.random.default_rng(seed))
    y, x = np.mgrid[-100:2200:9, -300:2700:9].astype(float)
    s = scene.sample(x, y)
    moist = np.isin(s.label, [MATERIAL_IDS["soil"], MATERIAL_IDS["sand"]])
    assert np.all(np.isnan(s.moisture_pct[~moist]))
    assert np.all((s.moisture_pct[moist] >= 0) & (s.moisture_pct[moist] <= MAX_MOISTURE_PCT))
    targets = s.label <= MATERIAL_IDS["checker_grey_6"]
    assert targets.sum() > 1000
    assert not s.shadow[targets].any()
    assert np.all((s.sky_view > 0) & (s.sky_view <= 1))
    assert np.all(s.tilt_deg < 30)
    assert s.label.dtype == np.int16
    assert s.moisture_pct.dtype == np.float32
    assert set(np.unique(s.label)) <= set(MATERIAL_IDS.values())


def test_drive_scene_is_deterministic() -> None:
    a = make_drive_scene(np.random.default_rng(5))
    b = make_drive_scene(np.random.default_rng(5))
    c = make_drive_scene(np.random.default_rng(6))
    y, x = np.mgrid[0:2052:16, 0:2464:16].astype(float)
    np.testing.assert_array_equal(a.sample(x, y).label, b.sample(x, y).label)
    assert not np.array_equal(a.sample(x, y).label, c.sample(x, y).label)


def test_palette_covers_materials_with_distinct_colours() -> None:
    assert set(scenes.PALETTE) == set(MATERIAL_NAMES)
    colours = np.array(list(scenes.PALETTE.values()), dtype=float)
    d = np.linalg.norm(colours[:, None] - colours[None], axis=-1) + np.eye(len(colours)) * 1e9
    assert d.min() > 60  # survives JPEG compression
