"""Simulated field drives in the published HYPER DRIVE labeled-dataset layout.

Every frame renders one :class:`~hyperdrive.simulation.scenes.DriveScene` through the three cameras:
the RGB image at its pixel centres, the VNIR and SWIR cubes through the shipped cube → RGB
homographies (binned as in :func:`~hyperdrive.registration.homography.scale_homography`), each cube
pixel averaging ``SUPERSAMPLE²`` points of its footprint so that mixed pixels at label edges look
right. Light on a ground point (sun zenith z, azimuth A; surface tilt β facing γ)::

    E = DNI · max(cos z cos β + sin z sin β cos(A − γ), 0) · (not shadowed) + DHI · sky_view

(:func:`~hyperdrive.simulation.sun.irradiance_on_plane` per point, ground reflection neglected).
Band signals are linear in E and ρ, so they are computed once per material (and moisture level)
for the direct and the diffuse part and combined per point by these two weights.

Output folder (``<name>`` = ``<bag name>_<index:04d>``)::

    VNIR_RAW/<name>.npy               (rows, cols, 24) float32 counts (215×407 at binning 1)
    SWIR_RAW/<name>.npy               (rows, cols, 9) float32 counts (168×211 at binning 1)
    RGB_RAW/<name>.jpg                (2052/b)×(2464/b) 8-bit sRGB-like
    SEGMENTATIONS_RAW/<name>_labeled.jpg   material colours (scenes.PALETTE) on the RGB grid
    INSTANCE_LABELS/<name>.json       connected regions: material, bbox, area, centroid
    SOLAR_SPECTRA/<name>.npy          (384,) float32: VIS-NIR 256 counts then NIR 128 counts
    METADATA/<name>.json              timestamps [ns], integration times [ms], shapes, binning, …
    TRUTH/materials.json              label id → material name
    TRUTH/<name>_{vnir,swir,rgb}_labels.npy        int16 material id (majority of the footprint)
    TRUTH/<name>_{vnir,swir}_reflectance.npy       float32 true band reflectance (footprint mean)
    TRUTH/<name>_{vnir,swir}_moisture.npy          float32 [%], NaN unless soil/sand
    TRUTH/<name>_{vnir,swir}_shadow.npy            bool, majority of the footprint in shadow
    TRUTH/<name>_{vnir,swir}_white.npy             float32 oracle white: a flat 100 % white under the
                                                   frame's global light, pixel gain included, no dark [counts]
    TRUTH/<name>_{vnir,swir}_dark.npy              float32 expected dark of the frame [counts]
    drive.json                        preset, seeds, frame names, homographies (native and binned)
    RAW/<name>_{vnir,swir}.raw(.xml) raw sensor frames + vendor sidecars (``raw=True``, binning 1 only;
                                      :mod:`~hyperdrive.simulation.rawsensor`)

Writers live in :mod:`~hyperdrive.simulation.dataset_writer`.

True band reflectance is ``band_signal(GHI, ρ) / band_signal(GHI, 1)``: what a perfect white
reference under the frame's global horizontal light recovers for a flat sunlit pixel.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import progress
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.registration.homography import RGB_NATIVE_SHAPE, load_homography, scale_homography
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.geometry import tilted_plane
from hyperdrive.sensors.spectrometer import PAIRINGS, load_spectrometer
from hyperdrive.simulation import sun
from hyperdrive.simulation.dataset_writer import CAMERAS, Frame, prepare_output, write_frame, write_manifest
from hyperdrive.simulation.footprints import SUPERSAMPLE, footprint_points, majority
from hyperdrive.simulation.materials import material_reflectance
from hyperdrive.simulation.rawsensor import RawSensor, raw_frames
from hyperdrive.simulation.scenes import (
    MATERIAL_IDS,
    MATERIAL_NAMES,
    MAX_MOISTURE_PCT,
    MOIST_MATERIALS,
    Scene,
    make_drive_scene,
)
from hyperdrive.simulation.sensors import REFERENCE_INTEGRATION_TIME_MS, CameraSimulator, SpectrometerSimulator
from hyperdrive.simulation.weather import day_to_dict

__all__ = [
    "BAG_NAME",
    "CAMERAS",
    "SUPERSAMPLE",
    "Frame",
    "Renderer",
    "footprint_points",
    "get_day",
    "preset_binning",
    "simulate_drive",
]

#: Bag name of simulated drives; frames are ``<bag>_<index:04d>``.
BAG_NAME = "sim_drive"
#: Moisture quantisation of the rendered soil/sand [%].
MOISTURE_STEP_PCT = MAX_MOISTURE_PCT / 96
#: Auto-exposure: Spectralon's brightest band under flat global light aims at this saturation share.
AUTO_EXPOSURE_FILL = 0.6
#: Longest auto-exposure, as a multiple of the Table I time.
AUTO_EXPOSURE_MAX_FACTOR = 4.0
#: RGB channel responses (centre, FWHM) [nm]: a simple Bayer-like camera.
RGB_RESPONSES: dict[str, tuple[float, float]] = {"r": (605.0, 90.0), "g": (540.0, 80.0), "b": (460.0, 80.0)}
#: Share of the white level that a flat sunlit 100 % white reaches in the RGB image.
RGB_EXPOSURE = 0.85
_ROW_BLOCK_POINTS = 400_000
_NS_PER_S = 1_000_000_000


def _seed(*parts: int | str) -> list[int]:
    return [zlib.crc32(p.encode()) if isinstance(p, str) else int(p) & 0xFFFFFFFF for p in parts]


@cache
def _material_table() -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.float64]]:
    """Reflectance of every (material, moisture level) entry.

    Returns ``(spectra (n_entries, n_wl), first_entry (n_ids,), moist (n_ids,), levels_pct)``:
    label id ``k`` renders entry ``first_entry[k]`` (+ moisture level index when ``moist[k]``).
    """
    levels = np.minimum(np.arange(97) * MOISTURE_STEP_PCT, MAX_MOISTURE_PCT)
    spectra: list[NDArray[np.float64]] = []
    first = np.zeros(len(MATERIAL_NAMES) + 1, dtype=np.int64)
    moist = np.zeros(len(MATERIAL_NAMES) + 1, dtype=bool)
    for name in MATERIAL_NAMES:
        k = MATERIAL_IDS[name]
        first[k] = len(spectra)
        if name in MOIST_MATERIALS:
            moist[k] = True
            spectra.extend(material_reflectance(name, sun.WAVELENGTH_NM, moisture_pct=levels))
        else:
            spectra.append(material_reflectance(name, sun.WAVELENGTH_NM))
    return np.stack(spectra), first, moist, levels


def _gaussian(centre: float, fwhm: float) -> NDArray[np.float64]:
    return np.asarray(np.exp(-4.0 * np.log(2.0) * ((sun.WAVELENGTH_NM - centre) / fwhm) ** 2))


class Renderer:
    """The rig of one simulated unit: both cameras, both spectrometers, the RGB camera.

    Parameters
    ----------
    binning : int
        Image decimation (``presets.PRESETS[name].binning``).
    unit_seed : int
        Same value as the campaign → the same physical camera units (fixed patterns).
    preset : str
        Recorded in the metadata.
    raw : bool
        Also render each camera's full raw sensor frame (binning 1 only; see
        :mod:`~hyperdrive.simulation.rawsensor`).
    """

    def __init__(self, *, binning: int, unit_seed: int = 0, preset: str = "", raw: bool = False) -> None:
        self.binning = int(binning)
        self.unit_seed = int(unit_seed)
        self.preset = preset
        self.cameras = {c: CameraSimulator(load_camera(c), binning=self.binning, unit_seed=unit_seed) for c in CAMERAS}
        self.spectrometers = {
            c: SpectrometerSimulator(load_spectrometer(PAIRINGS[c]), unit_seed=unit_seed) for c in CAMERAS
        }
        self.rgb_shape = (RGB_NATIVE_SHAPE[0] // self.binning, RGB_NATIVE_SHAPE[1] // self.binning)
        self.rgb_response = np.stack([_gaussian(*RGB_RESPONSES[k]) for k in "rgb"])
        if raw and self.binning != 1:
            raise InputError(
                f"raw sensor frames need binning 1 (preset 'paper'), got binning {self.binning} (preset {preset!r}): "
                "a binned preset's cube is not decimated from a sensor frame; use preset 'paper' or drop raw (--raw)"
            )
        self.raw_sensors = {c: RawSensor(self.cameras[c]) for c in CAMERAS} if raw else {}

    def homographies(self) -> dict[str, list[list[float]]]:
        """Cube → RGB homographies, native and for this binning (x, y) = (col, row)."""
        out: dict[str, list[list[float]]] = {}
        for c in CAMERAS:
            h = load_homography(c)
            out[f"{c}_to_rgb_native"] = h.tolist()
            out[f"{c}_to_rgb"] = scale_homography(h, cube_binning=self.binning, rgb_scale=self.binning).tolist()
        return out

    def _tables(
        self, spectrum: sun.SolarSpectrum, times: dict[str, float]
    ) -> dict[str, tuple[NDArray[np.float64], ...]]:
        spectra = _material_table()[0]
        ghi = spectrum.global_horizontal
        tables: dict[str, tuple[NDArray[np.float64], ...]] = {}
        for c, cam in self.cameras.items():
            t = times[c]
            white = cam.band_signal(ghi, 1.0, t)
            rho = cam.band_signal(ghi, spectra, t) / np.maximum(white, 1e-12)
            direct = cam.band_signal(spectrum.direct_normal, spectra, t)
            diffuse = cam.band_signal(spectrum.diffuse_horizontal, spectra, t)
            if c in self.raw_sensors:  # raw frames: the positions the cube lacks follow its bands
                raw = self.raw_sensors[c]
                direct = np.concatenate([direct, raw.extra_table(spectrum.direct_normal, spectra, t)], axis=-1)
                diffuse = np.concatenate([diffuse, raw.extra_table(spectrum.diffuse_horizontal, spectra, t)], axis=-1)
            tables[c] = (direct, diffuse, rho)
        white_rgb = self.rgb_response @ ghi
        scale = RGB_EXPOSURE / np.maximum(white_rgb, 1e-12)
        tables["rgb"] = (
            (spectra * spectrum.direct_normal) @ self.rgb_response.T * scale,
            (spectra * spectrum.diffuse_horizontal) @ self.rgb_response.T * scale,
        )
        return tables

    def _grid(
        self,
        grid: str,
        scene: Scene,
        spectrum: sun.SolarSpectrum,
        tables: tuple[NDArray[np.float64], ...],
        region: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.integer[Any]]] | None,
        pad: int = 0,
    ) -> dict[str, NDArray[Any]]:
        _, first, moist_ids, _ = _material_table()
        n_rows = self.rgb_shape[0] if grid == "rgb" else self.cameras[grid].shape[0]
        s = 2 if (grid == "rgb" and self.binning > 1) else (1 if grid == "rgb" else SUPERSAMPLE)
        n_cols = self.rgb_shape[1] if grid == "rgb" else self.cameras[grid].shape[1]
        block = max(1, _ROW_BLOCK_POINTS // ((n_cols + 2 * pad) * s * s))
        z, a = np.radians(float(spectrum.zenith_deg)), float(spectrum.azimuth_deg)
        parts: dict[str, list[NDArray[Any]]] = {}
        for r0 in range(-pad, n_rows + pad, block):
            x, y = footprint_points(
                grid, self.binning, slice(r0, min(n_rows + pad, r0 + block)), supersample=s, pad=pad
            )
            smp = scene.sample(x, y)
            moist = moist_ids[smp.label]
            level = np.rint(np.nan_to_num(smp.moisture_pct) / MOISTURE_STEP_PCT).astype(np.int64)
            entry = first[smp.label] + np.where(moist, level, 0)
            beta = np.radians(smp.tilt_deg.astype(np.float64))
            facing = np.radians(scene.heading_deg + smp.aspect_deg.astype(np.float64))
            cos_inc = np.cos(z) * np.cos(beta) + np.sin(z) * np.sin(beta) * np.cos(np.radians(a) - facing)
            w_dir = np.clip(cos_inc, 0.0, None) * ~smp.shadow
            w_dif = smp.sky_view.astype(np.float64)
            signal = (w_dir[..., None] * tables[0][entry] + w_dif[..., None] * tables[1][entry]).mean(axis=2)
            label = majority(smp.label, len(MATERIAL_NAMES) + 1)
            out = {"signal": signal, "label": label.astype(np.int16), "shadow": smp.shadow.mean(axis=2) > 0.5}
            if grid != "rgb":
                out["reflectance"] = tables[2][entry].mean(axis=2).astype(np.float32)
                n_moist = moist.sum(axis=2)
                mean_m = np.where(moist, level * MOISTURE_STEP_PCT, 0.0).sum(axis=2) / np.maximum(n_moist, 1)
                keep = moist_ids[label] & (n_moist > 0)
                out["moisture"] = np.where(keep, mean_m, np.nan).astype(np.float32)
            if region is not None:
                ids = np.asarray(region(x, y))
                out["region"] = majority(ids, int(ids.max()) + 1).astype(np.int8)
            for k, v in out.items():
                parts.setdefault(k, []).append(v)
        return {k: np.concatenate(v, axis=0) for k, v in parts.items()}

    def exposure_ms(self, spectrum: sun.SolarSpectrum) -> dict[str, float]:
        """Auto-exposure per camera: Table I time, lengthened (≤ 4×) in dim light [ms]."""
        times = {}
        for c, cam in self.cameras.items():
            t_ref = REFERENCE_INTEGRATION_TIME_MS[c]
            peak = float(cam.band_signal(spectrum.global_horizontal, 0.99, t_ref).max())
            factor = AUTO_EXPOSURE_FILL * cam.camera.saturation_count / max(peak, 1e-12)
            times[c] = round(t_ref * float(np.clip(factor, 1.0, AUTO_EXPOSURE_MAX_FACTOR)), 3)
        return times

    def render(
        self,
        scene: Scene,
        name: str,
        time_ns: int,
        *,
        weather: sun.Weather,
        cloud: sun.CloudProcess | None,
        rng: np.random.Generator,
        site: sun.Site = sun.BOSTON,
        raw_rng: np.random.Generator | None = None,
        tile: Any = None,
        attitude_deg: tuple[float, float] = (0.0, 0.0),
        tile_shaded: bool = False,
    ) -> Frame:
        """Render one frame of ``scene`` at ``time_ns`` [ns since epoch, UTC].

        ``tile`` is the spectrometer tile's :class:`~hyperdrive.simulation.campaign.Plane` (default
        the campaign's); ``attitude_deg`` the robot's (pitch, roll) [deg], which tilts the tile;
        ``tile_shaded`` blocks the direct sun on the tile (the mast or a tree), not on the scene.

        ``raw_rng`` draws the noise of the raw-frame pixels the cube lacks (renderers with ``raw``);
        ``rng`` everything else, so a frame's other files do not depend on ``raw``.
        """
        spectrum = sun.solar_spectrum(np.int64(time_ns), site=site, weather=weather, cloud=cloud)
        if float(spectrum.zenith_deg) > 85.0:
            raise InputError(
                f"frame {name}: the sun is {90 - float(spectrum.zenith_deg):.1f}° above the horizon at {time_ns} ns; "
                "choose a start_time and frame interval within daylight"
            )
        hour = ((time_ns // _NS_PER_S + site.utc_offset_h * 3600) % 86400) / 3600.0
        temperature = round(float(np.clip(18.0 + 1.5 * (hour - 6.0), 15.0, 40.0) + rng.normal(0.0, 0.3)), 2)
        times = self.exposure_ms(spectrum)
        tables = self._tables(spectrum, times)
        region = getattr(scene, "region", None)
        pads = {g: int(g in self.raw_sensors) for g in ("vnir", "swir", "rgb")}
        grids = {g: self._grid(g, scene, spectrum, tables[g], region, pads[g]) for g in ("vnir", "swir", "rgb")}
        full_signal: dict[str, NDArray[Any]] = {}
        for c in self.raw_sensors:  # the cube is the interior of the mosaic grid, cube bands only
            full_signal[c] = grids[c]["signal"]
            grids[c] = {k: v[1:-1, 1:-1] for k, v in grids[c].items()}
            grids[c]["signal"] = grids[c]["signal"][..., : self.cameras[c].shape[2]]
        counts = {
            c: self.cameras[c].expose(grids[c]["signal"], times[c], temperature_c=temperature, rng=rng) for c in CAMERAS
        }
        cubes = {c: v.astype(np.float32) for c, v in counts.items()}
        rgb_lin = np.clip(grids["rgb"]["signal"], 0.0, 1.0)
        rgb = np.clip(np.rint(255.0 * rgb_lin ** (1 / 2.2) + rng.normal(0.0, 0.7, rgb_lin.shape)), 0, 255).astype(
            np.uint8
        )
        spec_offset_ns = int(rng.integers(-20_000_000, 20_000_001))
        spec_time = int(time_ns) + spec_offset_ns
        spec_sun = sun.solar_spectrum(np.int64(spec_time), site=site, weather=weather, cloud=cloud)
        from hyperdrive.simulation.campaign import SPECTROMETER_TILE

        plane = SPECTROMETER_TILE if tile is None else tile
        # the tile rides on the robot: the campaign geometry, turned with the heading, tilted by the attitude
        tilt, facing = tilted_plane(plane.tilt_deg, plane.azimuth_deg, scene.heading_deg, *attitude_deg)
        tile_e = sun.irradiance_on_plane(
            spec_sun,
            tilt_deg=tilt,
            azimuth_deg=facing,
            sky_view=plane.sky_view,
            ground_albedo=weather.ground_albedo,
            shadowed=tile_shaded,
        )
        white = material_reflectance("spectralon")
        spec_times = {c: float(self.spectrometers[c].spectrometer.default_integration_time_ms) for c in CAMERAS}
        readings = [
            self.spectrometers[c].measure(tile_e, spec_times[c], rng=rng, reflectance=white, temperature_c=temperature)
            for c in CAMERAS
        ]
        metadata = {
            "timestamp_ns": int(time_ns),
            "spectrometer_timestamp_ns": spec_time,
            "vnir_integration_time_ms": times["vnir"],
            "swir_integration_time_ms": times["swir"],
            "vis_nir_integration_time_ms": spec_times["vnir"],
            "nir_integration_time_ms": spec_times["swir"],
            "binning": self.binning,
            "rgb_shape": list(self.rgb_shape),
            "vnir_shape": list(self.cameras["vnir"].shape),
            "swir_shape": list(self.cameras["swir"].shape),
            "unit_seed": self.unit_seed,
            "preset": self.preset,
            "temperature_c": temperature,
            "sun_zenith_deg": round(float(spectrum.zenith_deg), 4),
            "sun_azimuth_deg": round(float(spectrum.azimuth_deg), 4),
            "cloud_optical_depth": round(float(spectrum.cloud_optical_depth), 6),
            "heading_deg": round(float(scene.heading_deg), 4),
            "pitch_deg": round(float(attitude_deg[0]), 4),
            "roll_deg": round(float(attitude_deg[1]), 4),
            "tile_shaded": bool(tile_shaded),
            "weather": weather.name,
        }
        # the oracle's white and dark: a flat 100 % white under the frame's global light, noise-free
        ghi = spectrum.global_horizontal
        oracle = {
            c: (
                (self.cameras[c].pixel_gain * self.cameras[c].band_signal(ghi, 1.0, times[c])).astype(np.float32),
                self.cameras[c].expected_dark(times[c], temperature).astype(np.float32),
            )
            for c in CAMERAS
        }
        gen = raw_rng if raw_rng is not None else np.random.default_rng(_seed(time_ns, "drive-raw"))
        raw, headers = raw_frames(self.raw_sensors, full_signal, counts, times, time_ns, temperature, gen)
        return Frame(
            name=name,
            cubes=cubes,
            rgb=rgb,
            labels={g: grids[g]["label"] for g in grids},
            reflectance={c: grids[c]["reflectance"] for c in CAMERAS},
            moisture={c: grids[c]["moisture"] for c in CAMERAS},
            shadow={g: grids[g]["shadow"] for g in grids},
            regions={g: grids[g]["region"] for g in grids if "region" in grids[g]},
            solar_spectra=np.concatenate(readings).astype(np.float32),
            metadata=metadata,
            raw=raw,
            raw_headers=headers,
            white={c: v[0] for c, v in oracle.items()},
            dark={c: v[1] for c, v in oracle.items()},
        )


#: share of drive frames with the spectrometer tile shaded: 0, because the ferrules sit on top of the sensor
#: head, above the mast (paper Sec. III-B, Fig. 2), so the robot cannot shade its own tile; raise it for a
#: mount below the mast's top or for driving along tree lines (the scene then stays sunlit)
TILE_SHADE_FRACTION = 0.0
#: standard deviation of the robot's pitch and roll over a drive (off-road UGV on a field) [deg]
DRIVE_ATTITUDE_STD_DEG = 2.0


def preset_binning(preset: str) -> int:
    """Binning factor of a simulation preset (``presets.PRESETS[preset].binning``)."""
    from hyperdrive.simulation.presets import get_preset

    return int(get_preset(preset).binning)


def get_day(day: str | sun.Day) -> sun.Day:
    """A built-in day of :data:`~hyperdrive.simulation.sun.DAYS` (weather and date), or ``day`` itself."""
    if isinstance(day, sun.Day):
        return day
    if day not in sun.DAYS:
        raise ConfigurationError(f"unknown day {day!r}; choose one of {sorted(sun.DAYS)}")
    return sun.DAYS[day]


def simulate_drive(
    out: str | Path,
    *,
    frames: int = 10,
    preset: str = "demo",
    seed: int = 0,
    unit_seed: int = 0,
    start_time: int | None = None,
    day: str | sun.Day = "clear",
    frame_interval_s: float = 60.0,
    bag_name: str = BAG_NAME,
    raw: bool = False,
    overwrite: bool = False,
    show_progress: bool = True,
    spectrometer_tile: Any = None,
    attitude_std_deg: float = DRIVE_ATTITUDE_STD_DEG,
    tile_shade_fraction: float = TILE_SHADE_FRACTION,
) -> Path:
    """Simulate a field drive and write it in the HYPER DRIVE labeled-dataset layout.

    Parameters
    ----------
    out : str or Path
        Output folder (created; must be empty unless ``overwrite``).
    frames : int
        Number of labeled frames (≥ 1).
    preset : str
        ``"tiny"`` (binning 8), ``"demo"`` (4) or ``"paper"`` (1, full 215×407 / 168×211 cubes).
    seed : int
        Scenes, clouds and noise; same seed → byte-identical files.
    unit_seed : int
        Camera and spectrometer units; use the campaign's value to drive the calibrated unit.
    start_time : int, optional
        Timestamp of frame 0 [ns since epoch, UTC]; default 10:30 local on ``day``.
    day : str or Day
        A built-in day (:data:`~hyperdrive.simulation.sun.DAYS`) or any :class:`~hyperdrive.simulation.sun.Day`
        (e.g. a campaign's, :func:`~hyperdrive.simulation.campaign.campaign_days`).
    frame_interval_s : float
        Time between labeled frames [s] (> 0); the sun moves over the drive.
    bag_name : str
        Frame names are ``<bag_name>_<index:04d>``.
    raw : bool
        Also write each camera's raw sensor frame, ``RAW/<name>_vnir.raw`` (2048×1088) and
        ``RAW/<name>_swir.raw`` (640×512) with ``.raw.xml`` sidecars; ``demosaic`` of a raw frame
        equals the frame's cube bit for bit. Binning 1 (``preset="paper"``) only.
    overwrite : bool
        Write into a non-empty folder.
    show_progress : bool
        Progress bar on stderr.
    spectrometer_tile : Plane, optional
        Geometry of the spectrometer tile (default the campaign's ``SPECTROMETER_TILE``).
    attitude_std_deg : float
        Standard deviation of the robot's pitch and roll per frame [deg] (≥ 0); they tilt the tile
        and are recorded in the metadata (``pitch_deg``, ``roll_deg``), as an IMU would.
    tile_shade_fraction : float
        Share of frames whose spectrometer tile is in the shadow of the mast or a tree while the scene
        is sunlit [0–1] (recorded as ``tile_shaded``); default 0 (:data:`TILE_SHADE_FRACTION`).

    Returns
    -------
    Path
        ``out``.

    Examples
    --------
    >>> simulate_drive("drive", frames=3, preset="tiny", show_progress=False)  # doctest: +SKIP
    PosixPath('drive')
    """
    if int(frames) != frames or frames < 1:
        raise InputError(f"frames must be a positive integer, got {frames!r}")
    if not (np.isfinite(frame_interval_s) and frame_interval_s > 0):
        raise InputError(f"frame_interval_s must be finite and > 0 s, got {frame_interval_s}")
    if not bag_name or any(ch in bag_name for ch in "/\\ "):
        raise InputError(f"bag_name {bag_name!r} must be non-empty without slashes or spaces")
    if not (np.isfinite(attitude_std_deg) and attitude_std_deg >= 0):
        raise InputError(f"attitude_std_deg must be finite and ≥ 0 deg, got {attitude_std_deg}")
    if not (0.0 <= tile_shade_fraction <= 1.0):
        raise InputError(f"tile_shade_fraction must lie in [0, 1], got {tile_shade_fraction}")
    the_day = get_day(day)
    day_name = day if isinstance(day, str) else the_day.weather.name
    binning = preset_binning(preset)
    t0 = int(the_day.time_ns(10.5)) if start_time is None else int(start_time)
    renderer = Renderer(binning=binning, unit_seed=unit_seed, preset=preset, raw=raw)
    path = prepare_output(out, overwrite=overwrite)
    cloud = sun.CloudProcess.from_weather(the_day.weather, seed=seed)
    names = [f"{bag_name}_{i:04d}" for i in range(frames)]
    step_ns = round(frame_interval_s * _NS_PER_S)
    for i in progress(range(frames), total=frames, description="simulating drive", enabled=show_progress):
        scene = make_drive_scene(
            np.random.default_rng(_seed(seed, i, "drive-scene")), feature_scale=max(1.0, binning / 4.0)
        )
        rng = np.random.default_rng(_seed(seed, i, "drive-noise"))
        raw_rng = np.random.default_rng(_seed(seed, i, "drive-raw")) if raw else None
        att = np.random.default_rng(_seed(seed, i, "drive-attitude")).normal(0.0, attitude_std_deg, size=2)
        shaded = bool(np.random.default_rng(_seed(seed, i, "drive-tile-shade")).random() < tile_shade_fraction)
        frame = renderer.render(
            scene, names[i], t0 + i * step_ns, weather=the_day.weather, cloud=cloud, rng=rng, raw_rng=raw_rng,
            tile=spectrometer_tile, attitude_deg=(float(att[0]), float(att[1])), tile_shaded=shaded,
        )  # fmt: skip
        write_frame(path, frame)
    write_manifest(
        path,
        renderer,
        kind="drive",
        bag_name=bag_name,
        seed=seed,
        day=day_name,
        start_time_ns=t0,
        names=names,
        extra={
            "frame_interval_s": float(frame_interval_s),
            "raw_frames": bool(raw),
            "day_record": day_to_dict(the_day),
            "attitude_std_deg": float(attitude_std_deg),
            "tile_shade_fraction": float(tile_shade_fraction),
        },
    )
    return path
