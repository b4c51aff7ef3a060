"""Procedural ground scenes for simulated field drives, and the camera geometry that samples them.

A scene is a set of material regions on the ground, defined as functions of continuous *native*
RGB pixel coordinates (x = col, y = row of the 2464×2052 Alvium image, pixel centres at integers).
Because a scene can be evaluated anywhere — also outside the RGB frame, where part of the VNIR
footprint lies — every camera samples the same ground: the RGB image at its pixel centres, the
VNIR and SWIR cubes through the shipped cube → RGB homographies, so that registration with the
real homographies recovers aligned data.

Binning
-------
A simulation preset with binning *b* shrinks every image by *b* (RGB included). A binned pixel
``i`` covers native pixels ``b·i … b·i + b − 1``, so its centre sits at native coordinate
``b·i + (b − 1)/2``. With ``S_b = [[b, 0, (b−1)/2], [0, b, (b−1)/2], [0, 0, 1]]`` the homography
between binned grids is ``H_b = S_b⁻¹ · H · S_b``
(:func:`hyperdrive.registration.homography.scale_homography` with ``cube_binning = rgb_scale = b``).
The homographies, their loading and point mapping are :mod:`hyperdrive.registration.homography`'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from hyperdrive.errors import InputError
from hyperdrive.registration.homography import RGB_NATIVE_SHAPE, load_homography, transform_xy
from hyperdrive.simulation.shapes import Ellipse, NoiseField, RotatedRect

__all__ = [
    "MATERIAL_IDS",
    "MATERIAL_NAMES",
    "MAX_MOISTURE_PCT",
    "MOIST_MATERIALS",
    "PALETTE",
    "DriveScene",
    "Ellipse",
    "NoiseField",
    "RotatedRect",
    "Scene",
    "SceneSample",
    "common_area",
    "finish_sample",
    "make_drive_scene",
]

#: Material names in label-id order (id = position + 1; 0 is never used in a scene).
MATERIAL_NAMES: tuple[str, ...] = (
    "spectralon",
    "checker_grey_1",
    "checker_grey_2",
    "checker_grey_3",
    "checker_grey_4",
    "checker_grey_5",
    "checker_grey_6",
    "vegetation_healthy",
    "vegetation_stressed",
    "vegetation_dry",
    "soil",
    "sand",
    "asphalt",
    "concrete",
    "water",
)
#: Material name → label id (int16 label maps).
MATERIAL_IDS: dict[str, int] = {name: i + 1 for i, name in enumerate(MATERIAL_NAMES)}
#: Materials whose reflectance depends on moisture.
MOIST_MATERIALS: tuple[str, ...] = ("soil", "sand")
#: Wettest soil moisture of the paper's testbed [%].
MAX_MOISTURE_PCT = 48.1
#: Colour (R, G, B) of each material in the ``SEGMENTATIONS_RAW`` images; far apart so JPEG keeps them apart.
PALETTE: dict[str, tuple[int, int, int]] = {
    "spectralon": (255, 255, 255),
    "checker_grey_1": (255, 0, 255),
    "checker_grey_2": (200, 0, 100),
    "checker_grey_3": (128, 0, 255),
    "checker_grey_4": (0, 0, 128),
    "checker_grey_5": (128, 128, 255),
    "checker_grey_6": (64, 0, 64),
    "vegetation_healthy": (0, 200, 0),
    "vegetation_stressed": (160, 220, 0),
    "vegetation_dry": (200, 160, 0),
    "soil": (128, 64, 0),
    "sand": (255, 220, 128),
    "asphalt": (64, 64, 64),
    "concrete": (160, 160, 160),
    "water": (0, 128, 255),
}
#: Native cube size (rows, cols) of each camera (HYPER DRIVE dataset, one mosaic cell less at each border).
_NATIVE_CUBE_SHAPE: dict[str, tuple[int, int]] = {"vnir": (215, 407), "swir": (168, 211)}

_Array = NDArray[np.float64]
#: Vegetation where the combined field exceeds this (≈ 50 % cover on average) [field units]
_UNDERGROWTH_THRESHOLD = 0.0
#: Number of shadow blobs per scene (inclusive range) and the share of sky their occluders hide.
_N_SHADOWS = (2, 5)
_OCCLUDED_SKY = (0.25, 0.85)
#: Shadows keep this far from a target [native px]: a coarse (tiny: ≈ 60 px) edge pixel never mixes target and shade
_SHADOW_MARGIN_PX = 120.0


def common_area(margin: float = 40.0) -> tuple[float, float, float, float]:
    """Axis-aligned box inside the RGB frame that both cube footprints cover.

    Returns ``(x0, y0, x1, y1)`` in native RGB pixels, shrunk by ``margin`` [pixels]: scene
    targets placed inside it appear in all three images.
    """
    x0, y0, x1, y1 = 0.0, 0.0, float(RGB_NATIVE_SHAPE[1] - 1), float(RGB_NATIVE_SHAPE[0] - 1)
    for camera, (rows, cols) in _NATIVE_CUBE_SHAPE.items():
        cx = np.array([0.0, cols - 1, 0.0, cols - 1])
        cy = np.array([0.0, 0.0, rows - 1, rows - 1])
        px, py = transform_xy(load_homography(camera), cx, cy)
        x0, x1 = max(x0, px[0], px[2]), min(x1, px[1], px[3])
        y0, y1 = max(y0, py[0], py[1]), min(y1, py[2], py[3])
    return x0 + margin, y0 + margin, x1 - margin, y1 - margin


class SceneSample(NamedTuple):
    """What the ground looks like at a set of points (all arrays share the points' shape).

    Attributes
    ----------
    label : int16 ndarray
        Material id (:data:`MATERIAL_IDS`).
    moisture_pct : float32 ndarray
        Volumetric moisture of soil and sand [%]; NaN for other materials.
    tilt_deg : float32 ndarray
        Angle between the surface normal and the vertical [degrees].
    aspect_deg : float32 ndarray
        Direction the surface faces, clockwise from image up [degrees].
    shadow : bool ndarray
        True where the direct beam is blocked (diffuse light only).
    sky_view : float32 ndarray
        Fraction of the sky hemisphere seen [0–1].
    """

    label: NDArray[np.int16]
    moisture_pct: NDArray[np.float32]
    tilt_deg: NDArray[np.float32]
    aspect_deg: NDArray[np.float32]
    shadow: NDArray[np.bool_]
    sky_view: NDArray[np.float32]


class Scene(Protocol):
    """Anything that can say what the ground is at native RGB pixel coordinates."""

    @property
    def heading_deg(self) -> float:
        """Azimuth of image up [degrees clockwise from north]; sets where the sun appears."""
        ...

    def sample(self, x: _Array, y: _Array) -> SceneSample:
        """Evaluate the scene at points (x, y) = (col, row) [native RGB pixels]."""
        ...


def finish_sample(
    label: NDArray[np.int16],
    moisture: NDArray[np.floating[Any]],
    tilt: NDArray[np.floating[Any]],
    aspect: NDArray[np.floating[Any]],
    shadow: NDArray[np.bool_],
    occluded_sky: float | NDArray[np.floating[Any]] = 0.25,
) -> SceneSample:
    """Assemble a :class:`SceneSample`: NaN moisture off soil/sand, sky view from tilt and shadow.

    ``sky_view = (1 + cos tilt)/2 · (1 − occluded_sky if shadowed)``: the occluder that casts a
    shadow also hides part of the sky. ``occluded_sky`` [0–1) is a scalar or one value per point
    (a dense canopy hides most of the sky, a single post very little).
    """
    moist = np.isin(label, [MATERIAL_IDS[m] for m in MOIST_MATERIALS])
    sky_view = 0.5 * (1.0 + np.cos(np.deg2rad(tilt))) * np.where(shadow, 1.0 - occluded_sky, 1.0)
    return SceneSample(
        label=label.astype(np.int16),
        moisture_pct=np.where(moist, np.clip(moisture, 0.0, MAX_MOISTURE_PCT), np.nan).astype(np.float32),
        tilt_deg=tilt.astype(np.float32),
        aspect_deg=np.mod(aspect, 360.0).astype(np.float32),
        shadow=shadow,
        sky_view=sky_view.astype(np.float32),
    )


@dataclass(frozen=True)
class DriveScene:
    """One field-drive frame: terrain (vegetation, soil, sand), a road, a puddle, shadows and targets.

    Terrain classes come from smooth :class:`NoiseField` thresholds; road, water and the two
    calibration targets (Spectralon tile, colour-checker grey row of six patches, ``checker_grey_1``
    = white end) are drawn on top in that order. Targets lie flat-ish with one common tilt; shadows
    never touch them.

    Vegetation is the sum of a large-scale field and, when ``undergrowth`` is set, a medium-scale
    one (patches of undergrowth, so that most frames hold both vegetation and bare ground). Each
    shadow blob ``k`` hides ``shadow_occluded_sky[k]`` of the sky where it falls (default 0.25):
    a dense canopy (≈ 0.8) leaves the shaded ground in deep, diffuse-only low light.
    """

    heading_deg: float
    vegetation: NoiseField
    vegetation_kind: NoiseField
    sand: NoiseField
    moisture: NoiseField
    slope_x: NoiseField
    slope_y: NoiseField
    moisture_mean_pct: float
    slope_std: float
    spectralon: RotatedRect
    checker: RotatedRect
    target_tilt_deg: float
    target_aspect_deg: float
    road: RotatedRect | None = None
    road_material: str = "asphalt"
    water: Ellipse | None = None
    shadows: tuple[Ellipse, ...] = ()
    undergrowth: NoiseField | None = None
    shadow_occluded_sky: tuple[float, ...] = ()

    def sample(self, x: _Array, y: _Array) -> SceneSample:
        """Evaluate the scene at points (x, y) = (col, row) [native RGB pixels]; see :class:`SceneSample`."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        x32, y32 = x.astype(np.float32), y.astype(np.float32)
        if self.undergrowth is None:
            veg = self.vegetation(x32, y32) > 0.2
        else:  # 0.6² + 0.8² = 1: the sum keeps unit variance
            veg = 0.6 * self.vegetation(x32, y32) + 0.8 * self.undergrowth(x32, y32) > _UNDERGROWTH_THRESHOLD
        kind = self.vegetation_kind(x32, y32)
        veg_name = np.where(kind > 0.4, 1, np.where(kind > -0.6, 2, 3))  # healthy, stressed, dry
        label = np.where(self.sand(x32, y32) > 0.3, MATERIAL_IDS["sand"], MATERIAL_IDS["soil"])
        label = np.where(veg, MATERIAL_IDS["vegetation_healthy"] - 1 + veg_name, label)
        moisture = self.moisture_mean_pct + 0.35 * self.moisture_mean_pct * self.moisture(x32, y32)
        sx, sy = self.slope_std * self.slope_x(x32, y32), self.slope_std * self.slope_y(x32, y32)
        tilt = np.rad2deg(np.arctan(np.hypot(sx, sy)))
        aspect = np.rad2deg(np.arctan2(sx, -sy))
        flat = np.zeros_like(x, dtype=bool)
        if self.water is not None:
            wet = self.water.contains(x, y)
            near = Ellipse(self.water.cx, self.water.cy, self.water.rx * 1.6, self.water.ry * 1.6, self.water.angle_deg)
            moisture = np.where(near.contains(x, y), np.maximum(moisture, 0.8 * MAX_MOISTURE_PCT), moisture)
        if self.road is not None:
            on_road = self.road.contains(x, y)
            label = np.where(on_road, MATERIAL_IDS[self.road_material], label)
            flat |= on_road
        if self.water is not None:
            label = np.where(wet, MATERIAL_IDS["water"], label)
            flat |= wet
        tilt = np.where(flat, 0.0, tilt)
        in_checker = self.checker.contains(x, y)
        u, _ = self.checker.local(x, y)
        patch = np.clip(np.floor((u + 1.0) * 3.0), 0, 5).astype(np.int16)
        label = np.where(in_checker, MATERIAL_IDS["checker_grey_1"] + patch, label)
        on_tile = self.spectralon.contains(x, y)
        label = np.where(on_tile, MATERIAL_IDS["spectralon"], label)
        target = in_checker | on_tile
        tilt = np.where(target, self.target_tilt_deg, tilt)
        aspect = np.where(target, self.target_aspect_deg, aspect)
        shadow = np.zeros_like(x, dtype=bool)
        occluded = np.zeros_like(x, dtype=np.float64)
        for k, blob in enumerate(self.shadows):
            inside = blob.contains(x, y)
            shadow |= inside
            hidden = self.shadow_occluded_sky[k] if k < len(self.shadow_occluded_sky) else 0.25
            occluded = np.where(inside, np.maximum(occluded, hidden), occluded)
        return finish_sample(label.astype(np.int16), moisture, tilt, aspect, shadow & ~target, occluded)


def _targets(rng: np.random.Generator, area: tuple[float, float, float, float]) -> tuple[RotatedRect, RotatedRect]:
    """Place the checker grey row (6 × 220 px patches) and the 240 px Spectralon tile inside ``area``."""
    x0, y0, x1, y1 = area
    checker_hw, checker_hh, tile_h = 660.0, 110.0, 120.0
    gap = rng.uniform(30.0, 60.0)
    stack = 2 * checker_hh + gap + 2 * tile_h
    top = rng.uniform(y0 + 10.0, max(y0 + 10.0, y1 - 10.0 - stack))
    cx = rng.uniform(x0 + checker_hw + 15.0, max(x0 + checker_hw + 15.0, x1 - checker_hw - 15.0))
    angle = rng.uniform(-4.0, 4.0)
    tile_first = bool(rng.integers(2))
    checker_cy = top + (2 * tile_h + gap if tile_first else 0.0) + checker_hh
    tile_cy = top + (0.0 if tile_first else 2 * checker_hh + gap) + tile_h
    tile_cx = rng.uniform(x0 + tile_h + 15.0, max(x0 + tile_h + 15.0, x1 - tile_h - 15.0))
    checker = RotatedRect(cx, checker_cy, checker_hw, checker_hh, angle)
    tile = RotatedRect(tile_cx, tile_cy, tile_h, tile_h, angle + rng.uniform(-3.0, 3.0))
    return tile, checker


def _touches(blob: Ellipse, rects: list[RotatedRect]) -> bool:
    """Whether any point of ``blob`` (sampled every ≤ 10 px) lies inside one of ``rects``."""
    reach = max(blob.rx, blob.ry) * (1.0 + blob.wobble)
    n = int(np.ceil(2.0 * reach / 10.0)) + 1
    g = np.linspace(-reach, reach, n)
    x, y = np.meshgrid(blob.cx + g, blob.cy + g)
    inside = blob.contains(x, y)
    return any(bool(np.any(r.contains(x[inside], y[inside]))) for r in rects)


def make_drive_scene(
    rng: np.random.Generator, *, heading_deg: float | None = None, feature_scale: float = 1.0
) -> DriveScene:
    """Draw a random field-drive scene.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of every random choice (same state → same scene).
    heading_deg : float, optional
        Azimuth of image up [degrees clockwise from north]; drawn uniformly when omitted.
    feature_scale : float
        Multiplies the size of terrain features (≥ 1): coarse binnings use larger ones so that
        most of their big pixels stay pure (``simulate_drive`` passes ``max(1, binning / 4)``).

    Returns
    -------
    DriveScene
        Terrain features are large (vegetation wavelengths ≥ 700 native px, times ``feature_scale``)
        so that even the coarse ``tiny`` preset keeps most cube pixels pure; 2–5 shadow blobs hide
        25–85 % of the sky where they fall; the targets lie inside :func:`common_area`.

    Examples
    --------
    >>> scene = make_drive_scene(np.random.default_rng(0))
    >>> s = scene.sample(np.array([scene.spectralon.cx]), np.array([scene.spectralon.cy]))
    >>> MATERIAL_NAMES[int(s.label[0]) - 1]
    'spectralon'
    """
    if not (np.isfinite(feature_scale) and feature_scale >= 1.0):
        raise InputError(f"feature_scale must be finite and ≥ 1, got {feature_scale}")
    area = common_area()
    tile, checker = _targets(rng, area)
    big = (1400.0 * feature_scale, 3200.0 * feature_scale)
    heading = float(rng.uniform(0.0, 360.0)) if heading_deg is None else float(heading_deg)
    road = None
    if rng.random() < 0.7:
        angle = rng.uniform(-60.0, 60.0) + (90.0 if rng.random() < 0.5 else 0.0)
        road = RotatedRect(
            rng.uniform(0.0, RGB_NATIVE_SHAPE[1]),
            rng.uniform(0.0, RGB_NATIVE_SHAPE[0]),
            5000.0,
            rng.uniform(120, 260),
            angle,
        )
    water = None
    if rng.random() < 0.5:
        water = Ellipse(
            rng.uniform(0.0, RGB_NATIVE_SHAPE[1]),
            rng.uniform(0.0, RGB_NATIVE_SHAPE[0]),
            rng.uniform(150.0, 300.0),
            rng.uniform(100.0, 200.0),
            rng.uniform(0.0, 180.0),
            wobble=rng.uniform(0.0, 0.15),
            wobble_phase=rng.uniform(0.0, 2 * np.pi),
        )
    shadows: list[Ellipse] = []
    occluded: list[float] = []
    # shadows fall where the cubes look (around the common area), but never on or next to a target
    keep_out = [
        RotatedRect(t.cx, t.cy, t.half_w + _SHADOW_MARGIN_PX, t.half_h + _SHADOW_MARGIN_PX, t.angle_deg)
        for t in (tile, checker)
    ]
    ax0, ay0, ax1, ay1 = area
    for _ in range(int(rng.integers(_N_SHADOWS[0], _N_SHADOWS[1] + 1))):
        for _attempt in range(20):
            blob = Ellipse(
                rng.uniform(ax0 - 300.0, ax1 + 300.0),
                rng.uniform(ay0 - 300.0, ay1 + 300.0),
                rng.uniform(200.0, 600.0),
                rng.uniform(150.0, 400.0),
                rng.uniform(0.0, 180.0),
                wobble=rng.uniform(0.0, 0.2),
                wobble_phase=rng.uniform(0.0, 2 * np.pi),
            )
            if not _touches(blob, keep_out):
                shadows.append(blob)
                occluded.append(float(rng.uniform(*_OCCLUDED_SKY)))
                break
    return DriveScene(
        heading_deg=heading,
        vegetation=NoiseField.random(rng, wavelength_px=big),
        vegetation_kind=NoiseField.random(rng, wavelength_px=big),
        sand=NoiseField.random(rng, wavelength_px=big),
        moisture=NoiseField.random(rng, wavelength_px=(600.0 * feature_scale, 2000.0 * feature_scale)),
        slope_x=NoiseField.random(rng, wavelength_px=(300.0, 1200.0)),
        slope_y=NoiseField.random(rng, wavelength_px=(300.0, 1200.0)),
        moisture_mean_pct=float(rng.uniform(5.0, 30.0)),
        slope_std=float(rng.uniform(0.03, 0.12)),
        spectralon=tile,
        checker=checker,
        target_tilt_deg=float(rng.uniform(0.0, 6.0)),
        target_aspect_deg=float(rng.uniform(0.0, 360.0)),
        road=road,
        road_material="asphalt" if rng.random() < 0.6 else "concrete",
        water=water,
        shadows=tuple(shadows),
        undergrowth=NoiseField.random(rng, wavelength_px=(700.0 * feature_scale, 1600.0 * feature_scale)),
        shadow_occluded_sky=tuple(occluded),
    )
