"""Simulated calibration campaigns: the paper's set *P* of synchronized camera/spectrometer samples.

One camera unit images a Spectralon white target while its paired spectrometer (``PAIRINGS``)
reads a second Spectralon tile through a fibre, every few minutes from early morning to early
evening over three days of different weather (paper Sec. III-C, Table I). The two targets do not
see the same light: the camera's target is tilted towards the south and sees part of the sky,
the spectrometer's tile lies flat under its ferrule, which hides more of the sky, so the direct
and diffuse shares differ and the spectrometer → camera mapping is not a single linear scale.

Darks are recorded in :data:`DARK_SESSIONS_PER_DAY` capped sessions a day (before the first sample,
at midday, after the last: the housing cool, warm, cooling), each at the Table I time
(``preset.n_dark`` captures) and at the longer exposures of :data:`DARK_EXPOSURE_FACTORS` (one
each), so that a dark model in exposure and temperature can be fitted
(:mod:`hyperdrive.calibration.dark`); every capture's exposure and temperature is stored
(``camera_dark_integration_time_ms``, ``camera_dark_temperature_c``, and the spectrometer's).

The store follows :mod:`hyperdrive.io.campaign` and carries the ground truth
(``truth_band_signal``, ``truth_pixel_gain``, ``truth_dark_offset`` (the bias), ``truth_dark_scale``
(1: the bias is stable), ``truth_dark_current``, ``truth_dark_current_scale``, plus
``truth_camera_temperature_c`` and ``truth_cloud_optical_depth``) so that
:func:`~hyperdrive.io.campaign.expected_white_counts` reconstructs the noise-free white of every
sample. Samples are generated and appended in blocks: memory does not grow with the sample count.
"""

from __future__ import annotations

import json
import os
import shutil
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive._util import TEMP_MARK, progress, sweep_stale_temps, temp_prefix
from hyperdrive.errors import CampaignError, ConfigurationError
from hyperdrive.io.campaign import CampaignWriter
from hyperdrive.sensors.camera import BUILTIN_CAMERAS, load_camera
from hyperdrive.sensors.geometry import (  # noqa: F401  (re-exported: the simulator's geometry)
    FERRULE_HEIGHT_M,
    FERRULE_OCCLUDER_RADIUS_M,
    TILE_SKY_VIEW,
    occluder_sky_view,
)
from hyperdrive.sensors.spectrometer import PAIRINGS, load_spectrometer
from hyperdrive.simulation import sun
from hyperdrive.simulation.materials import material_reflectance
from hyperdrive.simulation.presets import Preset, get_preset
from hyperdrive.simulation.sensors import REFERENCE_INTEGRATION_TIME_MS, CameraSimulator, SpectrometerSimulator

__all__ = [
    "CAMERA_TARGET",
    "DARK_EXPOSURE_FACTORS",
    "DARK_SESSIONS_PER_DAY",
    "SIMULATOR_VERSION",
    "SPECTROMETER_TILE",
    "TRIGGER_JITTER_MS",
    "Plane",
    "campaign_days",
    "occluder_sky_view",
    "simulate_campaign",
]

#: Version of the simulation physics, recorded in every store (bump when outputs change).
#: 2.0: camera dark = stable bias + dark current fitted to the measured SWIR frame; vignetting and PRNU
#: from the measured SWIR white; SWIR absolute sensitivity from the paper's 4.5 % at 1195 nm; darks at
#: several temperatures and exposures; generated weather days, hardware geometry, trigger jitter.
SIMULATOR_VERSION = "2.0"
#: capped dark sessions a day: before the first sample, at midday and after the last
DARK_SESSIONS_PER_DAY = 3
#: exposures of every dark session, as multiples of the Table I time (1 first) [unitless]
DARK_EXPOSURE_FACTORS: tuple[float, ...] = (1.0, 2.0, 5.0)


@dataclass(frozen=True)
class Plane:
    """Orientation and sky view of a white target.

    Attributes
    ----------
    tilt_deg : float
        Tilt from horizontal [deg].
    azimuth_deg : float
        Facing direction, clockwise from north [deg].
    sky_view : float
        Visible fraction of the (tilted) sky dome [0–1].
    ground_albedo : float
        Albedo of the ground the target sees [0–1].
    """

    tilt_deg: float
    azimuth_deg: float
    sky_view: float
    ground_albedo: float = 0.0


#: distance of the camera head from the campaign panel: a 25 cm panel fills the 25° field of view [m]
CAMERA_TARGET_DISTANCE_M = 0.125 / np.tan(np.radians(12.5))
#: the 250 × 82 mm sensor housing (paper Sec. III-A) seen from the panel: view factor A / (π d²) [0–1]
CAMERA_HOUSING_VIEW = 0.250 * 0.082 / (np.pi * CAMERA_TARGET_DISTANCE_M**2)

#: camera white target of the campaign: laid flat (drive reflectance is relative to a horizontal white,
#: as the recording how-to asks), the sensor head above it hides ≈ 2 % of the sky
CAMERA_TARGET = Plane(tilt_deg=0.0, azimuth_deg=180.0, sky_view=round(1.0 - CAMERA_HOUSING_VIEW, 4), ground_albedo=0.2)
#: spectrometer tile: flat under its fibre ferrule, which hides 1.5 % of the sky (:func:`occluder_sky_view`)
SPECTROMETER_TILE = Plane(tilt_deg=0.0, azimuth_deg=0.0, sky_view=TILE_SKY_VIEW)
#: random trigger offset between a camera frame and its spectrometer reading, ± [ms] (the drive's)
TRIGGER_JITTER_MS = 20.0


def _rng(seed: int, *parts: str | int) -> np.random.Generator:
    words = [int(seed) & 0xFFFFFFFF] + [zlib.crc32(p.encode()) if isinstance(p, str) else int(p) for p in parts]
    return np.random.default_rng(words)


def _sample_hours(preset: Preset, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    base = np.linspace(preset.start_hour, preset.end_hour, n)
    step = (preset.end_hour - preset.start_hour) / max(n - 1, 1)
    jitter = rng.uniform(-0.3, 0.3, size=n) * step
    jitter[[0, -1]] = 0.0
    return np.sort(base + jitter)


def _temperature_c(hours: NDArray[np.float64], warmth: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """Camera housing temperature through the day [°C]: warms with the sun, small random wander."""
    daylight = np.clip(np.sin(np.pi * (hours - 5.0) / 15.0), 0.0, None)
    return np.asarray(22.0 + warmth * daylight + rng.normal(0.0, 0.3, size=hours.shape))


@dataclass(frozen=True)
class _DayPlan:
    time_ns: NDArray[np.int64]
    band_signal: NDArray[np.float64]  # (n, bands)
    spectrometer_counts: NDArray[np.float32]  # (n, pixels)
    temperature_c: NDArray[np.float64]
    cloud: NDArray[np.float64]
    dark_time_ns: NDArray[np.int64]  # (DARK_SESSIONS_PER_DAY,)
    dark_temperature_c: NDArray[np.float64]  # (DARK_SESSIONS_PER_DAY,)


_WARMTH_C = {"clear": 12.0, "hazy": 9.0, "wet": 4.0}


def _warmth_c(key: str, day: sun.Day) -> float:
    """Housing warm-up over the day [°C]: the built-in days' values, else from the cloud cover."""
    if key in _WARMTH_C:
        return _WARMTH_C[key]
    return float(np.clip(12.0 - 1.6 * day.weather.cloud_mean, 3.0, 12.0))


def _plan_day(
    day_key: str,
    day: sun.Day,
    n: int,
    preset: Preset,
    cam: CameraSimulator,
    spec: SpectrometerSimulator,
    *,
    seed: int,
    site: sun.Site,
    camera_time_ms: float,
    spectrometer_time_ms: float,
    target: Plane,
    tile: Plane,
) -> _DayPlan:
    rng = _rng(seed, "campaign-day", day_key)
    hours = _sample_hours(preset, n, rng)
    times = day.time_ns(hours, site=site)
    clouds = sun.CloudProcess.from_weather(day.weather, seed=zlib.crc32(f"{seed}:{day_key}".encode()))
    # each device sees the light at the middle of its own exposure; the spectrometer's trigger is
    # offset by up to ±TRIGGER_JITTER_MS, so a passing cloud edge can fall between the two
    jitter_ns = np.round(rng.uniform(-TRIGGER_JITTER_MS, TRIGGER_JITTER_MS, size=n) * 1e6).astype(np.int64)
    cam_mid = times + np.int64(round(camera_time_ms * 5e5))
    spec_mid = times + jitter_ns + np.int64(round(spectrometer_time_ms * 5e5))
    spectrum = sun.solar_spectrum(cam_mid, site=site, weather=day.weather, cloud=clouds)
    spec_spectrum = sun.solar_spectrum(spec_mid, site=site, weather=day.weather, cloud=clouds)
    white = material_reflectance("spectralon")
    tgt = target
    e_cam = sun.irradiance_on_plane(
        spectrum,
        tilt_deg=tgt.tilt_deg,
        azimuth_deg=tgt.azimuth_deg,
        sky_view=tgt.sky_view,
        ground_albedo=tgt.ground_albedo,
    )
    e_spec = sun.irradiance_on_plane(
        spec_spectrum,
        tilt_deg=tile.tilt_deg,
        azimuth_deg=tile.azimuth_deg,
        sky_view=tile.sky_view,
        ground_albedo=tile.ground_albedo,
    )
    temperature = _temperature_c(hours, _warmth_c(day_key, day), rng)
    band_signal = cam.band_signal(e_cam, white, camera_time_ms)
    spec_rng = _rng(seed, "campaign-spectrometer", day_key)
    readings = np.stack(
        [
            spec.measure(e_spec[i], spectrometer_time_ms, rng=spec_rng, reflectance=white, temperature_c=temperature[i])
            for i in range(n)
        ]
    )
    dark_hours = np.linspace(preset.start_hour - 0.25, preset.end_hour + 0.25, DARK_SESSIONS_PER_DAY)
    return _DayPlan(
        times,
        band_signal,
        readings,
        temperature,
        np.asarray(spectrum.cloud_optical_depth),
        np.asarray(day.time_ns(dark_hours, site=site), dtype=np.int64).reshape(-1),
        _temperature_c(dark_hours, _warmth_c(day_key, day), rng),
    )


def _split(n: int, parts: int) -> list[int]:
    return [n // parts + (1 if i < n % parts else 0) for i in range(parts)]


def simulate_campaign(
    out: str | Path,
    *,
    camera: str = "vnir",
    preset: str = "tiny",
    seed: int = 0,
    unit_seed: int = 0,
    overwrite: bool = False,
    show_progress: bool = True,
    site: sun.Site = sun.BOSTON,
    days: dict[str, sun.Day] | None = None,
    camera_target: Plane = CAMERA_TARGET,
    spectrometer_tile: Plane = SPECTROMETER_TILE,
) -> Path:
    """Write a simulated calibration campaign store.

    Parameters
    ----------
    out : str or Path
        Zarr store to create.
    camera : {"vnir", "swir"}
        Camera; the spectrometer follows ``PAIRINGS`` (``vis-nir`` / ``nir``).
    preset : {"tiny", "demo", "paper"}
        Size (:data:`~hyperdrive.simulation.presets.PRESETS`).
    seed : int
        Seeds sample times, clouds, temperatures and every noise draw: same seed → byte-identical store.
    unit_seed : int
        Identity of the camera and spectrometer units (fixed-pattern maps; share it with drives).
    overwrite : bool
        Replace an existing store.
    show_progress : bool
        Progress bar on stderr.
    site : Site
        Location of the campaign.
    days : dict of str → Day, optional
        The campaign days (key → date and weather); default: the preset's
        (:func:`~hyperdrive.simulation.presets.preset_days`). Their records are stored in the
        ``days_json`` attribute so that drives can be simulated on the same days.
    camera_target : Plane
        Geometry of the white panel the camera images (:data:`CAMERA_TARGET`).
    spectrometer_tile : Plane
        Geometry of the spectrometer's tile (:data:`SPECTROMETER_TILE`); the drive uses the same.

    Returns
    -------
    Path
        The store, valid for :func:`~hyperdrive.io.campaign.open_campaign`.

    Examples
    --------
    >>> simulate_campaign("tiny.zarr", camera="swir", preset="tiny", show_progress=False)  # doctest: +SKIP
    """
    if camera not in BUILTIN_CAMERAS or camera not in PAIRINGS:
        raise ConfigurationError(f"unknown camera {camera!r}; choose one of {sorted(PAIRINGS)}")
    p = get_preset(preset)
    target = Path(out)
    if target.exists() and not overwrite:
        raise CampaignError(f"{target}: already exists; pass overwrite=True (CLI: --overwrite) or choose another path")
    cam_model = load_camera(camera)
    spec_model = load_spectrometer(PAIRINGS[camera])
    cam = CameraSimulator(cam_model, binning=p.binning, unit_seed=unit_seed)
    spec = SpectrometerSimulator(spec_model, unit_seed=unit_seed)
    t_cam = REFERENCE_INTEGRATION_TIME_MS[camera]
    t_spec = spec_model.default_integration_time_ms
    from hyperdrive.simulation.presets import preset_days
    from hyperdrive.simulation.weather import day_to_dict

    the_days = preset_days(p) if days is None else dict(days)
    if not the_days:
        raise ConfigurationError("a campaign needs at least one day")
    plans = [
        _plan_day(
            key,
            the_days[key],
            n,
            p,
            cam,
            spec,
            seed=seed,
            site=site,
            camera_time_ms=t_cam,
            spectrometer_time_ms=t_spec,
            target=camera_target,
            tile=spectrometer_tile,
        )
        for key, n in zip(the_days, _split(p.n_samples, len(the_days)), strict=True)
        if n > 0
    ]
    dark_rng = _rng(seed, "campaign-dark")
    # (time, temperature, exposure) of every camera dark: per session n_dark at t_cam, one per longer exposure
    sessions = [
        (int(d.dark_time_ns[j]), float(d.dark_temperature_c[j])) for d in plans for j in range(d.dark_time_ns.size)
    ]
    exposures = [t_cam] * p.n_dark + [t_cam * f for f in DARK_EXPOSURE_FACTORS[1:]]
    cam_plan = [(time, temp, t) for time, temp in sessions for t in exposures]
    cam_dark = np.stack([cam.dark_frame(t, temperature_c=temp, rng=dark_rng) for _, temp, t in cam_plan])
    spec_plan = [(time, temp) for time, temp in sessions for _ in range(p.n_dark)]
    spec_dark = np.stack([spec.dark(t_spec, rng=dark_rng, temperature_c=temp) for _, temp in spec_plan])
    dark_metadata: dict[str, ArrayLike] = {
        "camera_dark_integration_time_ms": np.array([t for _, _, t in cam_plan]),
        "camera_dark_temperature_c": np.array([temp for _, temp, _ in cam_plan]),
        "spectrometer_dark_integration_time_ms": np.full(len(spec_plan), t_spec),
        "spectrometer_dark_temperature_c": np.array([temp for _, temp in spec_plan]),
    }
    attrs: dict[str, object] = {
        "camera": camera,
        "spectrometer": spec_model.name,
        # D_I: the driver's saturation value (SWIR 7100), not the ADC maximum (8191)
        "camera_saturation_count": int(cam_model.saturation_value),
        "spectrometer_saturation_count": int(spec_model.saturation_count),
        "simulated": True,
        "simulator_version": SIMULATOR_VERSION,
        "preset": p.name,
        "seed": int(seed),
        "unit_seed": int(unit_seed),
        "binning": int(p.binning),
        "days": list(the_days),
        "days_json": json.dumps({k: day_to_dict(d) for k, d in the_days.items()}),
        "site": site.name,
        "site_latitude_deg": site.latitude_deg,
        "site_longitude_deg": site.longitude_deg,
        "site_altitude_m": site.altitude_m,
        "camera_target_tilt_deg": camera_target.tilt_deg,
        "camera_target_azimuth_deg": camera_target.azimuth_deg,
        "camera_target_sky_view": camera_target.sky_view,
        "camera_target_ground_albedo": camera_target.ground_albedo,
        "spectrometer_tile_tilt_deg": spectrometer_tile.tilt_deg,
        "spectrometer_tile_sky_view": spectrometer_tile.sky_view,
        "trigger_jitter_ms": TRIGGER_JITTER_MS,
        "camera_dark_time_ns": [time for time, _, _ in cam_plan],
    }
    target.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_temps(target.parent)  # what a killed run left (its pid is in the name)
    tmp = target.with_name(f"{temp_prefix(target.name)}0{TEMP_MARK}.partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    noise_rng = _rng(seed, "campaign-camera-noise")
    try:
        writer = CampaignWriter(
            tmp,
            camera_dark_counts=cam_dark,
            spectrometer_dark_counts=spec_dark,
            band_wavelength_nm=cam_model.wavelength_nm,
            spectrometer_wavelength_nm=spec_model.wavelength_nm,
            attrs=attrs,
            static_truth={
                "truth_pixel_gain": cam.pixel_gain,
                "truth_dark_offset": cam.dark_bias,
                "truth_dark_current": cam.dark_current,
            },
            sample_chunk=p.block,
            dark_metadata=dark_metadata,
        )
        _stream(writer, plans, cam, p, t_cam, t_spec, noise_rng, show_progress)
        writer.close()
        if target.exists():
            shutil.rmtree(target) if target.is_dir() else target.unlink()
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return target


def _stream(
    writer: CampaignWriter,
    plans: list[_DayPlan],
    cam: CameraSimulator,
    p: Preset,
    t_cam: float,
    t_spec: float,
    rng: np.random.Generator,
    show_progress: bool,
) -> None:
    rows, cols, bands = cam.shape
    frames = np.empty((p.block, rows, cols, bands), dtype=np.uint16)
    buf: dict[str, list[object]] = {k: [] for k in ("spec", "time", "signal", "scale", "temp", "cloud")}

    def flush(n: int) -> None:
        if n == 0:
            return
        writer.append(
            camera_counts=frames[:n],
            spectrometer_counts=np.stack(buf["spec"]),  # type: ignore[arg-type]
            camera_integration_time_ms=np.full(n, t_cam),
            spectrometer_integration_time_ms=np.full(n, t_spec),
            time_ns=np.asarray(buf["time"], dtype=np.int64),
            truth={
                "truth_band_signal": np.stack(buf["signal"]),  # type: ignore[arg-type]
                "truth_dark_scale": np.ones(n),
                "truth_dark_current_scale": np.asarray(buf["scale"], dtype=np.float64),
                "truth_camera_temperature_c": np.asarray(buf["temp"], dtype=np.float64),
                # what the devices report (raw sidecar temperature_c, Spectra temp): the housing temperature
                "camera_temperature_c": np.asarray(buf["temp"], dtype=np.float64),
                "spectrometer_temperature_c": np.asarray(buf["temp"], dtype=np.float64),
                "truth_cloud_optical_depth": np.asarray(buf["cloud"], dtype=np.float64),
            },
        )
        for v in buf.values():
            v.clear()

    items = [(d, i) for d in plans for i in range(d.time_ns.size)]
    k = 0
    for plan, i in progress(
        items, total=len(items), description=f"simulating {cam.camera.name} campaign", enabled=show_progress
    ):
        signal = plan.band_signal[i].astype(np.float32)
        temp = float(plan.temperature_c[i])
        frames[k] = cam.expose(signal, t_cam, temperature_c=temp, rng=rng)
        buf["spec"].append(plan.spectrometer_counts[i])
        buf["time"].append(int(plan.time_ns[i]))
        buf["signal"].append(signal)
        buf["scale"].append(float(cam.dark_scale(t_cam, temp)))
        buf["temp"].append(temp)
        buf["cloud"].append(float(plan.cloud[i]))
        k += 1
        if k == p.block:
            flush(k)
            k = 0
    flush(k)


def campaign_summary(path: str | Path, seconds: float) -> str:
    """One line describing a written store (for the CLI)."""
    from hyperdrive.io.campaign import open_campaign

    c = open_campaign(path)
    rows, cols, bands = c.cube_shape
    return (
        f"wrote {c.path}: {c.n_samples} samples of {rows}×{cols}×{bands} ({c.camera} + {c.spectrometer}) "
        f"in {seconds:.1f} s"
    )


def campaign_days(campaign: object) -> dict[str, sun.Day]:
    """The days of a simulated campaign (opened :class:`~hyperdrive.io.campaign.Campaign` or its path)."""
    from hyperdrive.io.campaign import Campaign, open_campaign
    from hyperdrive.simulation.weather import day_from_dict

    c = campaign if isinstance(campaign, Campaign) else open_campaign(campaign)  # type: ignore[arg-type]
    raw = c.dataset.attrs.get("days_json")
    if raw is None:  # stores of simulator 1.x: built-in days by key
        keys = [str(k) for k in c.dataset.attrs.get("days", [])]
        return {k: sun.DAYS[k] for k in keys if k in sun.DAYS}
    return {k: day_from_dict(v) for k, v in json.loads(str(raw)).items()}
