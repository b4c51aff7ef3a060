"""Simulated field drives in the published HYPER DRIVE labeled-dataset layout.

Every frame renders one :class:`~hyperdrive.simulation.scenes.DriveScene` through the three cameras:
the RGB image at its pixel centres, the VNIR and SWIR cubes through the shipped cube → RGB
homographies (binned as in :func:`~hyperdrive.simulation.scenes.binned_homography`), each cube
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
    drive.json                        preset, seeds, frame names, homographies (native and binned)

True band reflectance is ``band_signal(GHI, ρ) / band_signal(GHI, 1)``: what a perfect white
reference under the frame's global horizontal light recovers for a flat sunlit pixel.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import atomic_path, progress
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.spectrometer import PAIRINGS, load_spectrometer
from hyperdrive.simulation import sun
from hyperdrive.simulation.materials import material_reflectance
from hyperdrive.simulation.scenes import (
    MATERIAL_IDS,
    MATERIAL_NAMES,
    MAX_MOISTURE_PCT,
    MOIST_MATERIALS,
    PALETTE,
    RGB_NATIVE_SHAPE,
    Scene,
    apply_homography,
    binned_homography,
    load_homography,
    make_drive_scene,
)
from hyperdrive.simulation.sensors import REFERENCE_INTEGRATION_TIME_MS, CameraSimulator, SpectrometerSimulator

__all__ = [
    "BAG_NAME",
    "CAMERAS",
    "SUPERSAMPLE",
    "Frame",
    "Renderer",
    "footprint_points",
    "get_day",
    "instance_labels",
    "prepare_output",
    "preset_binning",
    "save_jpg",
    "save_json",
    "save_npy",
    "segmentation_image",
    "simulate_drive",
    "write_frame",
    "write_manifest",
]

#: Bag name of simulated drives; frames are ``<bag>_<index:04d>``.
BAG_NAME = "sim_drive"
#: Hyperspectral cameras of the rig, in ``SOLAR_SPECTRA`` order of their spectrometers.
CAMERAS: tuple[str, ...] = ("vnir", "swir")
#: Points per axis averaged in each cube pixel footprint.
SUPERSAMPLE = 4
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


def footprint_points(
    grid: str, binning: int, rows: slice, *, supersample: int = SUPERSAMPLE
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Native RGB coordinates of the points averaged in each pixel of a binned grid.

    Parameters
    ----------
    grid : str
        ``"vnir"`` or ``"swir"`` (cube pixels, through the shipped homography) or ``"rgb"``.
    binning : int
        Binning factor of the grid (≥ 1).
    rows : slice
        Rows of the binned grid to cover (``slice(start, stop)``).
    supersample : int
        Points per axis and native-size footprint of ``binning`` pixels.

    Returns
    -------
    x, y : (n_rows, cols, supersample²) ndarray
        (col, row) in native RGB pixels.
    """
    n_cols = RGB_NATIVE_SHAPE[1] // binning if grid == "rgb" else load_camera(grid).cube_shape()[1] // binning
    offsets = (np.arange(supersample) + 0.5) * binning / supersample - 0.5
    r = np.arange(rows.start, rows.stop)
    c = np.arange(n_cols)
    yn = (binning * r[:, None, None, None] + offsets[None, None, :, None]) + 0.0 * c[None, :, None, None]
    xn = binning * c[None, :, None, None] + offsets[None, None, None, :] + 0.0 * r[:, None, None, None]
    xn, yn = np.broadcast_arrays(xn, yn)
    shape = (len(r), n_cols, supersample * supersample)
    xn, yn = xn.reshape(shape), yn.reshape(shape)
    if grid == "rgb":
        return xn.astype(np.float64), yn.astype(np.float64)
    return apply_homography(load_homography(grid), xn, yn)


def _majority(values: NDArray[np.integer[Any]], n_classes: int) -> NDArray[np.int64]:
    """Most frequent value along the last axis (ties → smallest value)."""
    if values.shape[-1] == 1:
        return np.asarray(values[..., 0], dtype=np.int64)
    counts = (values[..., None] == np.arange(n_classes)).sum(axis=-2)
    return np.asarray(np.argmax(counts, axis=-1))


@dataclass
class Frame:
    """One rendered frame, ready to write (see the module docstring for the arrays)."""

    name: str
    cubes: dict[str, NDArray[np.float32]]
    rgb: NDArray[np.uint8]
    labels: dict[str, NDArray[np.int16]]
    reflectance: dict[str, NDArray[np.float32]]
    moisture: dict[str, NDArray[np.float32]]
    shadow: dict[str, NDArray[np.bool_]]
    regions: dict[str, NDArray[np.int8]]
    solar_spectra: NDArray[np.float32]
    metadata: dict[str, Any]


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
    """

    def __init__(self, *, binning: int, unit_seed: int = 0, preset: str = "") -> None:
        self.binning = int(binning)
        self.unit_seed = int(unit_seed)
        self.preset = preset
        self.cameras = {c: CameraSimulator(load_camera(c), binning=self.binning, unit_seed=unit_seed) for c in CAMERAS}
        self.spectrometers = {
            c: SpectrometerSimulator(load_spectrometer(PAIRINGS[c]), unit_seed=unit_seed) for c in CAMERAS
        }
        self.rgb_shape = (RGB_NATIVE_SHAPE[0] // self.binning, RGB_NATIVE_SHAPE[1] // self.binning)
        self.rgb_response = np.stack([_gaussian(*RGB_RESPONSES[k]) for k in "rgb"])

    def homographies(self) -> dict[str, list[list[float]]]:
        """Cube → RGB homographies, native and for this binning (x, y) = (col, row)."""
        out: dict[str, list[list[float]]] = {}
        for c in CAMERAS:
            h = load_homography(c)
            out[f"{c}_to_rgb_native"] = h.tolist()
            out[f"{c}_to_rgb"] = binned_homography(h, self.binning).tolist()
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
            tables[c] = (
                cam.band_signal(spectrum.direct_normal, spectra, t),
                cam.band_signal(spectrum.diffuse_horizontal, spectra, t),
                rho,
            )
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
    ) -> dict[str, NDArray[Any]]:
        _, first, moist_ids, _ = _material_table()
        n_rows = self.rgb_shape[0] if grid == "rgb" else self.cameras[grid].shape[0]
        s = 2 if (grid == "rgb" and self.binning > 1) else (1 if grid == "rgb" else SUPERSAMPLE)
        n_cols = self.rgb_shape[1] if grid == "rgb" else self.cameras[grid].shape[1]
        block = max(1, _ROW_BLOCK_POINTS // (n_cols * s * s))
        z, a = np.radians(float(spectrum.zenith_deg)), float(spectrum.azimuth_deg)
        parts: dict[str, list[NDArray[Any]]] = {}
        for r0 in range(0, n_rows, block):
            x, y = footprint_points(grid, self.binning, slice(r0, min(n_rows, r0 + block)), supersample=s)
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
            label = _majority(smp.label, len(MATERIAL_NAMES) + 1)
            out = {"signal": signal, "label": label.astype(np.int16), "shadow": smp.shadow.mean(axis=2) > 0.5}
            if grid != "rgb":
                out["reflectance"] = tables[2][entry].mean(axis=2).astype(np.float32)
                n_moist = moist.sum(axis=2)
                mean_m = np.where(moist, level * MOISTURE_STEP_PCT, 0.0).sum(axis=2) / np.maximum(n_moist, 1)
                keep = moist_ids[label] & (n_moist > 0)
                out["moisture"] = np.where(keep, mean_m, np.nan).astype(np.float32)
            if region is not None:
                ids = np.asarray(region(x, y))
                out["region"] = _majority(ids, int(ids.max()) + 1).astype(np.int8)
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
    ) -> Frame:
        """Render one frame of ``scene`` at ``time_ns`` [ns since epoch, UTC]."""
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
        grids = {g: self._grid(g, scene, spectrum, tables[g], region) for g in ("vnir", "swir", "rgb")}
        cubes = {
            c: self.cameras[c]
            .expose(grids[c]["signal"], times[c], temperature_c=temperature, rng=rng)
            .astype(np.float32)
            for c in CAMERAS
        }
        rgb_lin = np.clip(grids["rgb"]["signal"], 0.0, 1.0)
        rgb = np.clip(np.rint(255.0 * rgb_lin ** (1 / 2.2) + rng.normal(0.0, 0.7, rgb_lin.shape)), 0, 255).astype(
            np.uint8
        )
        spec_offset_ns = int(rng.integers(-20_000_000, 20_000_001))
        spec_time = int(time_ns) + spec_offset_ns
        spec_sun = sun.solar_spectrum(np.int64(spec_time), site=site, weather=weather, cloud=cloud)
        from hyperdrive.simulation.campaign import SPECTROMETER_TILE as TILE

        # the tile rides on the robot: the same geometry as in the campaign, turned with the heading
        tile = sun.irradiance_on_plane(
            spec_sun,
            tilt_deg=TILE.tilt_deg,
            azimuth_deg=float(np.mod(TILE.azimuth_deg + scene.heading_deg, 360.0)),
            sky_view=TILE.sky_view,
            ground_albedo=TILE.ground_albedo,
        )
        white = material_reflectance("spectralon")
        spec_times = {c: float(self.spectrometers[c].spectrometer.default_integration_time_ms) for c in CAMERAS}
        readings = [
            self.spectrometers[c].measure(tile, spec_times[c], rng=rng, reflectance=white, temperature_c=temperature)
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
            "weather": weather.name,
        }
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
        )


def save_npy(path: Path, array: NDArray[Any]) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, array, allow_pickle=False)


def save_json(path: Path, obj: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n", encoding="utf-8")


def save_jpg(path: Path, rgb: NDArray[np.uint8], quality: int = 95) -> None:
    import cv2

    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality]):
            raise OSError(f"cannot write JPEG {path}")


def segmentation_image(labels: NDArray[np.integer[Any]]) -> NDArray[np.uint8]:
    """Colour-code a material label map with :data:`~hyperdrive.simulation.scenes.PALETTE`.

    Parameters
    ----------
    labels : (rows, cols) int ndarray
        Material ids (0 → black).

    Returns
    -------
    (rows, cols, 3) uint8 ndarray
        R, G, B.
    """
    lut = np.zeros((len(MATERIAL_NAMES) + 1, 3), dtype=np.uint8)
    for name, colour in PALETTE.items():
        lut[MATERIAL_IDS[name]] = colour
    return np.asarray(lut[np.asarray(labels)])


def instance_labels(labels: NDArray[np.integer[Any]], name: str) -> dict[str, Any]:
    """Connected regions of each material (8-connectivity) as the ``INSTANCE_LABELS`` JSON record.

    Each instance has ``id``, ``label_id``, ``material``, ``bbox`` = [row0, col0, row1, col1]
    (inclusive–exclusive, pixels), ``area_px`` and ``centroid`` = [row, col] [pixels].
    """
    from scipy import ndimage

    instances: list[dict[str, Any]] = []
    for material in MATERIAL_NAMES:
        k = MATERIAL_IDS[material]
        comp, n = ndimage.label(labels == k, structure=np.ones((3, 3), dtype=bool))
        if n == 0:
            continue
        slices = ndimage.find_objects(comp)
        areas = np.bincount(comp.ravel(), minlength=n + 1)[1:]
        centroids = ndimage.center_of_mass(np.ones_like(comp), comp, range(1, n + 1))
        for i, (sl, area, cen) in enumerate(zip(slices, areas, centroids, strict=True)):
            instances.append(
                {
                    "id": len(instances) + 1,
                    "label_id": k,
                    "material": material,
                    "component": i + 1,
                    "bbox": [sl[0].start, sl[1].start, sl[0].stop, sl[1].stop],
                    "area_px": int(area),
                    "centroid": [round(float(cen[0]), 2), round(float(cen[1]), 2)],
                }
            )
    return {"image": name, "height": int(labels.shape[0]), "width": int(labels.shape[1]), "instances": instances}


def write_frame(out: Path, frame: Frame) -> None:
    """Write one :class:`Frame` into the dataset folder ``out`` (layout in the module docstring)."""
    n = frame.name
    save_npy(out / "VNIR_RAW" / f"{n}.npy", frame.cubes["vnir"])
    save_npy(out / "SWIR_RAW" / f"{n}.npy", frame.cubes["swir"])
    save_jpg(out / "RGB_RAW" / f"{n}.jpg", frame.rgb)
    save_jpg(out / "SEGMENTATIONS_RAW" / f"{n}_labeled.jpg", segmentation_image(frame.labels["rgb"]))
    save_json(out / "INSTANCE_LABELS" / f"{n}.json", instance_labels(frame.labels["rgb"], n))
    save_npy(out / "SOLAR_SPECTRA" / f"{n}.npy", frame.solar_spectra)
    save_json(out / "METADATA" / f"{n}.json", frame.metadata)
    truth = out / "TRUTH"
    for grid, labels in frame.labels.items():
        save_npy(truth / f"{n}_{grid}_labels.npy", labels)
    for c in CAMERAS:
        save_npy(truth / f"{n}_{c}_reflectance.npy", frame.reflectance[c])
        save_npy(truth / f"{n}_{c}_moisture.npy", frame.moisture[c])
        save_npy(truth / f"{n}_{c}_shadow.npy", frame.shadow[c])


def prepare_output(out: str | Path, *, overwrite: bool) -> Path:
    """Create the dataset folder; refuse a non-empty one unless ``overwrite``."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise InputError(f"{path}: exists and is not a folder; choose a new output folder")
    if path.is_dir() and any(path.iterdir()) and not overwrite:
        raise InputError(
            f"{path}: folder is not empty; choose a new output folder or pass overwrite=True (--overwrite)"
        )
    path.mkdir(parents=True, exist_ok=True)
    save_json(path / "TRUTH" / "materials.json", {str(MATERIAL_IDS[m]): m for m in MATERIAL_NAMES})
    return path


def preset_binning(preset: str) -> int:
    """Binning factor of a simulation preset (``presets.PRESETS[preset].binning``)."""
    from hyperdrive.simulation.presets import get_preset

    return int(get_preset(preset).binning)


def get_day(day: str) -> sun.Day:
    """A built-in day of :data:`~hyperdrive.simulation.sun.DAYS` (weather and date)."""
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
    day: str = "clear",
    frame_interval_s: float = 60.0,
    bag_name: str = BAG_NAME,
    overwrite: bool = False,
    show_progress: bool = True,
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
    day : str
        Weather of a built-in day (:data:`~hyperdrive.simulation.sun.DAYS`).
    frame_interval_s : float
        Time between labeled frames [s] (> 0); the sun moves over the drive.
    bag_name : str
        Frame names are ``<bag_name>_<index:04d>``.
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
    >>> simulate_drive("drive", frames=3, preset="tiny", show_progress=False)  # doctest: +SKIP
    PosixPath('drive')
    """
    if int(frames) != frames or frames < 1:
        raise InputError(f"frames must be a positive integer, got {frames!r}")
    if not (np.isfinite(frame_interval_s) and frame_interval_s > 0):
        raise InputError(f"frame_interval_s must be finite and > 0 s, got {frame_interval_s}")
    if not bag_name or any(ch in bag_name for ch in "/\\ "):
        raise InputError(f"bag_name {bag_name!r} must be non-empty without slashes or spaces")
    the_day = get_day(day)
    binning = preset_binning(preset)
    t0 = int(the_day.time_ns(10.5)) if start_time is None else int(start_time)
    path = prepare_output(out, overwrite=overwrite)
    renderer = Renderer(binning=binning, unit_seed=unit_seed, preset=preset)
    cloud = sun.CloudProcess.from_weather(the_day.weather, seed=seed)
    names = [f"{bag_name}_{i:04d}" for i in range(frames)]
    step_ns = round(frame_interval_s * _NS_PER_S)
    for i in progress(range(frames), total=frames, description="simulating drive", enabled=show_progress):
        scene = make_drive_scene(
            np.random.default_rng(_seed(seed, i, "drive-scene")), feature_scale=max(1.0, binning / 4.0)
        )
        rng = np.random.default_rng(_seed(seed, i, "drive-noise"))
        frame = renderer.render(scene, names[i], t0 + i * step_ns, weather=the_day.weather, cloud=cloud, rng=rng)
        write_frame(path, frame)
    write_manifest(
        path,
        renderer,
        kind="drive",
        bag_name=bag_name,
        seed=seed,
        day=day,
        start_time_ns=t0,
        names=names,
        extra={"frame_interval_s": float(frame_interval_s)},
    )
    return path


def write_manifest(
    out: Path,
    renderer: Renderer,
    *,
    kind: str,
    bag_name: str,
    seed: int,
    day: str,
    start_time_ns: int,
    names: list[str],
    extra: dict[str, Any] | None = None,
) -> None:
    """Write ``drive.json``: preset, seeds, frame names, shapes, palette and the homographies used."""
    save_json(
        out / "drive.json",
        {
            "kind": kind,
            "bag_name": bag_name,
            "preset": renderer.preset,
            "binning": renderer.binning,
            "seed": int(seed),
            "unit_seed": renderer.unit_seed,
            "day": day,
            "start_time_ns": int(start_time_ns),
            "frames": names,
            "homographies": renderer.homographies(),
            "homography_convention": "cube (x, y) = (col, row) -> RGB (x, y); binned: S_b^-1 H S_b, "
            "S_b = [[b, 0, (b-1)/2], [0, b, (b-1)/2], [0, 0, 1]]",
            "rgb_shape": list(renderer.rgb_shape),
            "vnir_shape": list(renderer.cameras["vnir"].shape),
            "swir_shape": list(renderer.cameras["swir"].shape),
            "supersample": SUPERSAMPLE,
            "palette": {m: list(PALETTE[m]) for m in MATERIAL_NAMES},
            **(extra or {}),
        },
    )
