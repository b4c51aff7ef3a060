"""The paper's soil-moisture testbed (Sec. V-B): a 3×3 grid of sand boxes imaged three times.

Box 1 is the wettest (48.1 %) and box 9 is dry (0 %); the paper extracts "wet and dry pixels
from boxes 1 and 9, respectively" for the band-pair search (eq. 16). Moisture
falls linearly from box 1 to box 9; boxes are numbered row-major as seen in the RGB image (box 1
top left). Ten probe readings per box scatter around the box's true moisture (σ = 1 % + 4 % of
the value, clipped at 0, 0.1 % resolution), as the paper's surface probe measured relative humidity
at ten points per cell. Concrete dividers separate the boxes; grass surrounds the bed and a
Spectralon tile lies beside it. Each capture sees the bed from a slightly different pose (the
robot teleoperated up to the edge: rotation ±3°, shift ±25 px, scale ±3 %) a minute or two later.

Output: the drive layout of :mod:`hyperdrive.simulation.drive` (bag ``sim_testbed``) plus
``TESTBED/boxes.json`` (``boxes``: ``id``, ``moisture_pct``, ``probe_readings_pct``; the
grid layout) and ``TESTBED/<name>_box_mask_{vnir,swir,rgb}.npy`` (int8 box id, 0 = outside,
majority of each pixel's footprint).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import progress
from hyperdrive.errors import InputError
from hyperdrive.simulation import sun
from hyperdrive.simulation.dataset_writer import prepare_output, save_json, save_npy, write_frame, write_manifest
from hyperdrive.simulation.drive import Renderer, get_day, preset_binning
from hyperdrive.simulation.scenes import (
    MATERIAL_IDS,
    MAX_MOISTURE_PCT,
    RotatedRect,
    SceneSample,
    common_area,
    finish_sample,
)

__all__ = [
    "BAG_NAME",
    "BOX_MOISTURE_PCT",
    "N_PROBE_READINGS",
    "TestbedScene",
    "probe_readings",
    "simulate_testbed",
]

#: Bag name of simulated testbed captures.
BAG_NAME = "sim_testbed"
#: True moisture of boxes 1…9 [%]: box 1 saturated (48.1 %), box 9 dry.
BOX_MOISTURE_PCT: tuple[float, ...] = tuple(round(MAX_MOISTURE_PCT * (9 - k) / 8, 4) for k in range(1, 10))
#: Probe readings per box (paper: 10 points per cell).
N_PROBE_READINGS = 10
#: Box side, divider width [native RGB pixels].
BOX_PX, DIVIDER_PX = 230.0, 35.0

_Array = NDArray[np.float64]


def _seed(*parts: int | str) -> list[int]:
    return [zlib.crc32(p.encode()) if isinstance(p, str) else int(p) & 0xFFFFFFFF for p in parts]


@dataclass(frozen=True)
class TestbedScene:
    """The testbed seen from one pose.

    Attributes
    ----------
    heading_deg : float
        Azimuth of image up [degrees clockwise from north].
    cx, cy : float
        Centre of the grid in the image [native RGB pixels].
    angle_deg, scale : float
        Rotation [degrees] and scale [unitless] of the bed in the image.
    tile : RotatedRect
        The Spectralon tile beside the bed.
    """

    __test__ = False  # not a pytest class

    heading_deg: float
    cx: float
    cy: float
    angle_deg: float
    scale: float
    tile: RotatedRect

    def _bed(self, x: _Array, y: _Array) -> tuple[_Array, _Array]:
        """Image points → bed coordinates [native px at scale 1], origin at the grid's top-left corner."""
        a = np.deg2rad(self.angle_deg)
        dx, dy = x - self.cx, y - self.cy
        u = (np.cos(a) * dx + np.sin(a) * dy) / self.scale
        v = (-np.sin(a) * dx + np.cos(a) * dy) / self.scale
        half = 1.5 * BOX_PX + 2.0 * DIVIDER_PX
        return u + half, v + half

    def region(self, x: _Array, y: _Array) -> NDArray[np.int8]:
        """Box id 1…9 at the points (x, y) = (col, row) [native RGB px]; 0 outside the boxes."""
        u, v = self._bed(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        pitch = BOX_PX + DIVIDER_PX
        cu, cv = np.floor((u - DIVIDER_PX) / pitch), np.floor((v - DIVIDER_PX) / pitch)
        inside = (u - DIVIDER_PX - cu * pitch < BOX_PX) & (v - DIVIDER_PX - cv * pitch < BOX_PX)
        inside &= (cu >= 0) & (cu < 3) & (cv >= 0) & (cv < 3)
        return np.where(inside, 1 + cu + 3 * cv, 0).astype(np.int8)

    def sample(self, x: _Array, y: _Array) -> SceneSample:
        """Evaluate the testbed at points (x, y) = (col, row) [native RGB pixels]."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        box = self.region(x, y)
        u, v = self._bed(x, y)
        side = 3.0 * BOX_PX + 4.0 * DIVIDER_PX
        on_bed = (u >= 0) & (u < side) & (v >= 0) & (v < side)
        label = np.where(on_bed, MATERIAL_IDS["concrete"], MATERIAL_IDS["vegetation_healthy"])
        label = np.where(box > 0, MATERIAL_IDS["sand"], label)
        label = np.where(self.tile.contains(x, y), MATERIAL_IDS["spectralon"], label)
        moisture = np.asarray((*BOX_MOISTURE_PCT, 0.0), dtype=np.float64)[np.where(box > 0, box - 1, 9)]
        zeros = np.zeros_like(x)
        return finish_sample(label.astype(np.int16), moisture, zeros, zeros, np.zeros_like(x, dtype=bool))


def probe_readings(rng: np.random.Generator, *, n: int = N_PROBE_READINGS) -> NDArray[np.float64]:
    """Simulated probe readings, (9, n) [%]: box truth + noise (σ = 1 % + 4 % of truth), ≥ 0, 0.1 % steps."""
    truth = np.asarray(BOX_MOISTURE_PCT)[:, None]
    noisy = truth + rng.normal(0.0, 1.0, size=(9, n)) * (1.0 + 0.04 * truth)
    return np.asarray(np.round(np.clip(noisy, 0.0, None), 1))


def _pose(rng: np.random.Generator, heading: float) -> TestbedScene:
    x0, y0, x1, y1 = common_area()
    cx = 0.5 * (x0 + x1) - 180.0 + rng.uniform(-25.0, 25.0)
    cy = 0.5 * (y0 + y1) + rng.uniform(-25.0, 25.0)
    angle = rng.uniform(-3.0, 3.0)
    scale = rng.uniform(0.97, 1.03)
    half_bed = scale * (1.5 * BOX_PX + 2.0 * DIVIDER_PX)
    tile = RotatedRect(min(x1 - 125.0, cx + half_bed + 180.0), cy + rng.uniform(-60.0, 60.0), 110.0, 110.0, angle)
    return TestbedScene(heading + rng.uniform(-5.0, 5.0), cx, cy, angle, scale, tile)


def simulate_testbed(
    out: str | Path,
    *,
    preset: str = "demo",
    seed: int = 0,
    unit_seed: int = 0,
    captures: int = 3,
    start_time: int | None = None,
    day: str | sun.Day = "clear",
    overwrite: bool = False,
    show_progress: bool = True,
) -> Path:
    """Simulate the soil-moisture testbed and write it in the drive layout plus ``TESTBED/``.

    Parameters
    ----------
    out : str or Path
        Output folder (created; must be empty unless ``overwrite``).
    preset : str
        ``"tiny"``, ``"demo"`` or ``"paper"`` (binning 8, 4, 1).
    seed : int
        Poses, probe readings, clouds and noise; same seed → byte-identical files.
    unit_seed : int
        Camera and spectrometer units (use the campaign's).
    captures : int
        Images of the bed (paper: 3).
    start_time : int, optional
        First capture [ns since epoch, UTC]; default 11:00 local on ``day``. Captures follow 90 s apart.
    day : str or Day
        A built-in day (:data:`~hyperdrive.simulation.sun.DAYS`) or any :class:`~hyperdrive.simulation.sun.Day`.
    overwrite : bool
        Write into a non-empty folder.
    show_progress : bool
        Progress bar on stderr.

    Returns
    -------
    Path
        ``out``.

    Examples
    --------
    >>> simulate_testbed("testbed", preset="tiny", show_progress=False)  # doctest: +SKIP
    PosixPath('testbed')
    """
    if int(captures) != captures or captures < 1:
        raise InputError(f"captures must be a positive integer, got {captures!r}")
    the_day = get_day(day)
    binning = preset_binning(preset)
    t0 = int(the_day.time_ns(11.0)) if start_time is None else int(start_time)
    path = prepare_output(out, overwrite=overwrite)
    renderer = Renderer(binning=binning, unit_seed=unit_seed, preset=preset)
    cloud = sun.CloudProcess.from_weather(the_day.weather, seed=seed)
    rng = np.random.default_rng(_seed(seed, "testbed"))
    readings = probe_readings(rng)
    heading = float(rng.uniform(0.0, 360.0))
    names = [f"{BAG_NAME}_{i:04d}" for i in range(captures)]
    for i in progress(range(captures), total=captures, description="simulating testbed", enabled=show_progress):
        scene = _pose(np.random.default_rng(_seed(seed, i, "testbed-pose")), heading)
        noise = np.random.default_rng(_seed(seed, i, "testbed-noise"))
        frame = renderer.render(
            scene, names[i], t0 + i * 90_000_000_000, weather=the_day.weather, cloud=cloud, rng=noise
        )
        write_frame(path, frame)
        for grid, mask in frame.regions.items():
            save_npy(path / "TESTBED" / f"{names[i]}_box_mask_{grid}.npy", mask.astype(np.int8))
    boxes = [
        {"id": k + 1, "moisture_pct": BOX_MOISTURE_PCT[k], "probe_readings_pct": readings[k].tolist()} for k in range(9)
    ]
    save_json(
        path / "TESTBED" / "boxes.json",
        {
            "boxes": boxes,
            "layout": "3×3, row-major in the RGB image (box 1 top left)",
            "wet_box": 1,
            "dry_box": 9,
            "material": "sand",
        },
    )
    day_name = day if isinstance(day, str) else the_day.weather.name
    write_manifest(
        path, renderer, kind="testbed", bag_name=BAG_NAME, seed=seed, day=day_name, start_time_ns=t0, names=names
    )
    return path
