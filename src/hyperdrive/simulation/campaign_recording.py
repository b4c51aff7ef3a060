"""What the robot records during a calibration campaign, with known faults (for ``campaign build``).

:func:`simulate_campaign_recording` simulates the campaign of :func:`~hyperdrive.simulation.campaign.
simulate_campaign` (same preset, seed and unit: the *direct* store of the same days) and writes its
samples as recordings, one per day, plus a separate recording of the capped darks::

    OUT/<day>.bag | <day>/          one recording per day (ros1: .bag; ros2, ros2-mcap, dataset, raw: folder)
    OUT/darks.bag | darks/          capped camera and spectrometer darks
    OUT/truth.json                  faulty frames (key, reason, fault), darks, good sample count

Formats: ``ros1`` (``DataCube`` with ``int16[] data``, per-spectrometer ``Spectra``), ``ros2``
(sqlite3, ``float32[] data``, ``/combined_spectra``), ``ros2-mcap`` (``MultipleDataCubes``),
``dataset`` (HYPER DRIVE layout with METADATA) and ``raw`` (vendor raw frames + ``spectra.csv``;
the darks' readings in ``spectra.npy``; each cube pixel covers ``binning``×``binning`` mosaic cells,
so build with the preset's binning).

Faults are *extra* frames 90 s after a regular sample (so the good samples are exactly the
direct store's): a shadow band across the panel, a person walking through the view, a cloud edge
between the two exposures (the spectrometer reads 0.4× the light), a saturated frame, a clock skew
of 3 s, a truncated message or file, and a re-sent (duplicate) frame. Each fault's truth key is
``<recording name>|<topic or file>|<message time>`` (:func:`~hyperdrive.io.campaign_store.sample_key`).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.errors import CampaignError, ConfigurationError
from hyperdrive.io.campaign import open_campaign
from hyperdrive.sensors.spectrometer import PAIRINGS
from hyperdrive.simulation.campaign import simulate_campaign
from hyperdrive.simulation.presets import get_preset

__all__ = ["FAULTS", "RECORDING_FORMATS", "simulate_campaign_recording"]

RECORDING_FORMATS: tuple[str, ...] = ("ros1", "ros2", "ros2-mcap", "dataset", "raw")
#: fault → reason the build must give
FAULTS: dict[str, str] = {
    "shadow": "panel_shape",
    "person": "panel_shape",
    "cloud_edge": "illumination_changed",
    "saturated": "saturated",
    "clock_skew": "skew",
    "truncated": "unreadable",
    "duplicate": "duplicate",
}
#: the fault frames come this long after their regular sample [ns]
FAULT_OFFSET_NS = 90 * 1_000_000_000


@dataclass
class _Frame:
    time_ns: int
    cube: NDArray[np.uint16]
    spectrum: NDArray[np.float32]
    spectrum_time_ns: int
    t_cam: float
    t_spec: float
    temperature_c: float
    fault: str | None = None


def _fault_frames(
    ds: Any, day_idx: NDArray[np.int64], saturation: float, rng: np.random.Generator
) -> dict[int, tuple[str, _Frame]]:
    """Fault frames keyed by the regular sample they follow."""
    cam_dark = np.asarray(ds["camera_dark_counts"].values, np.float32).mean(axis=0)
    spec_dark = np.asarray(ds["spectrometer_dark_counts"].values, np.float32).mean(axis=0)
    # faults go to samples in good light (white signal above the campaign's median), spread over
    # the days: at dawn a frame barely differs from a dark and the checks rightly abstain
    signal_level = np.asarray(ds["truth_band_signal"].values, np.float64).mean(axis=1)
    good_light = signal_level[day_idx] >= np.median(signal_level)
    bright = day_idx[good_light & (day_idx > 0) & (day_idx < day_idx.size - 1)]
    picks = np.unique(bright[np.linspace(0, bright.size - 1, len(FAULTS) * 2).round().astype(int)])
    out: dict[int, tuple[str, _Frame]] = {}
    for k, i in enumerate(picks):
        fault = list(FAULTS)[k % len(FAULTS)]
        i = int(i)
        cube = np.asarray(ds["camera_counts"][i].values, np.float32)
        spec = np.asarray(ds["spectrometer_counts"][i].values, np.float32)
        signal = cube - cam_dark
        rows, cols, _ = cube.shape
        t = int(ds["time"].values[i].astype("datetime64[ns]").astype(np.int64)) + FAULT_OFFSET_NS
        t_spec = t
        if fault == "shadow":
            cube = (
                cam_dark
                + signal
                * np.where((np.arange(rows) >= rows // 3) & (np.arange(rows) < 2 * rows // 3), 0.35, 1.0)[:, None, None]
            )
        elif fault == "person":
            r, c = np.mgrid[:rows, :cols]
            blob = ((r - rows * 0.6) / (rows * 0.35)) ** 2 + ((c - cols * 0.4) / (cols * 0.15)) ** 2 < 1
            cube = cam_dark + signal * np.where(blob, 0.15, 1.0)[:, :, None]
        elif fault == "cloud_edge":
            spec = spec_dark + (spec - spec_dark) * 0.4
        elif fault == "saturated":
            # overexposed: most values above saturation whatever the light of the day
            cube = cam_dark + signal * (1.5 * saturation / max(float(np.median(signal)), 1.0))
        elif fault == "clock_skew":
            t_spec = t + 3_000_000_000
        noisy = np.clip(np.rint(cube + rng.normal(0.0, 1.0, cube.shape)), 0, saturation).astype(np.uint16)
        frame = _Frame(t, noisy, spec.astype(np.float32), t_spec, 0.0, 0.0, 0.0, fault)
        out[i] = (fault, frame)
    return out


def simulate_campaign_recording(
    out: str | Path,
    *,
    camera: str = "vnir",
    format: str = "ros1",
    preset: str = "tiny",
    seed: int = 0,
    unit_seed: int = 0,
    overwrite: bool = False,
) -> Path:
    """Write a simulated campaign recording with injected faults and its truth file.

    Parameters
    ----------
    out : str or Path
        Folder to create.
    camera : {"vnir", "swir"}
    format : {"ros1", "ros2", "ros2-mcap", "dataset", "raw"}
    preset : str
        Campaign size (:data:`~hyperdrive.simulation.presets.PRESETS`).
    seed, unit_seed : int
        As :func:`~hyperdrive.simulation.campaign.simulate_campaign` (same values → same good samples).
    overwrite : bool
        Replace an existing folder.

    Returns
    -------
    Path
        ``out``; ``out/truth.json`` lists the faulty frames and why.
    """
    if format not in RECORDING_FORMATS:
        raise ConfigurationError(f"unknown recording format {format!r}; choose one of {', '.join(RECORDING_FORMATS)}")
    if camera not in PAIRINGS:
        raise ConfigurationError(f"unknown camera {camera!r}; choose one of {sorted(PAIRINGS)}")
    p = get_preset(preset)
    root = Path(out)
    if root.exists():
        if not overwrite:
            raise CampaignError(
                f"{root}: already exists; pass overwrite=True (CLI: --overwrite) or choose another path"
            )
        shutil.rmtree(root)
    root.mkdir(parents=True)
    direct = simulate_campaign(
        root / ".direct.zarr", camera=camera, preset=preset, seed=seed, unit_seed=unit_seed, show_progress=False
    )
    try:
        truth = _write_all(root, open_campaign(direct), camera, format, p.binning, seed)
    finally:
        shutil.rmtree(direct, ignore_errors=True)
    (root / "truth.json").write_text(json.dumps(truth, indent=1), encoding="utf-8")
    return root


def _write_all(root: Path, c: Any, camera: str, format: str, binning: int, seed: int) -> dict[str, Any]:
    from hyperdrive.simulation import campaign_recording_writers as w

    ds = c.dataset
    times = c.time_ns
    t_cam = c.load_small("camera_integration_time_ms")
    t_spec = c.load_small("spectrometer_integration_time_ms")
    temps = c.load_small("truth_camera_temperature_c")
    days = list(ds.attrs["days"])
    gaps = np.concatenate([[0], np.cumsum(np.diff(times) > 4 * 3600 * 10**9)])
    rng = np.random.default_rng([seed, 7001])
    faults = _fault_frames(ds, np.arange(c.n_samples), float(c.camera_saturation_count), rng)
    writer = w.WRITERS[format]
    truth: dict[str, Any] = {
        "camera": camera,
        "format": format,
        "binning": binning,
        "n_good": c.n_samples,
        "max_skew_s": 1.0,
        "faults": [],
        "darks": [],
        "recordings": [],
    }
    for d in range(int(gaps.max()) + 1):
        name = days[d] if d < len(days) else f"day{d}"
        frames: list[_Frame] = []
        for i in np.flatnonzero(gaps == d):
            frame = _Frame(
                int(times[i]),
                np.asarray(ds["camera_counts"][i].values),
                np.asarray(ds["spectrometer_counts"][i].values, np.float32),
                int(times[i]),
                float(t_cam[i]),
                float(t_spec[i]),
                float(temps[i]),
            )
            frames.append(frame)
            if int(i) in faults:
                fault, ff = faults[int(i)]
                ff.t_cam, ff.t_spec, ff.temperature_c = frame.t_cam, frame.t_spec, frame.temperature_c
                if fault == "duplicate":
                    ff.cube = frame.cube.copy()
                frames.append(ff)
        path, keys = writer(root, name, frames, camera=camera, binning=binning)
        truth["recordings"].append(path.name)
        truth["faults"] += [{"key": key, "fault": f, "reason": FAULTS[f]} for key, f in keys]
    dark_frames = []
    dark_t = list(ds.attrs.get("camera_dark_time_ns", []))
    cam_d = np.asarray(ds["camera_dark_counts"].values)
    n_cd, n_sd = int(ds.sizes["camera_dark_sample"]), int(ds.sizes["spectrometer_dark_sample"])
    # the darks keep the direct store's exposure and temperature where it records them
    dark_t_cam = _dark_var(ds, "camera_dark_integration_time_ms", np.full(n_cd, float(t_cam[0])))
    dark_t_spec = _dark_var(ds, "spectrometer_dark_integration_time_ms", np.full(n_sd, float(t_spec[0])))
    dark_temp = _dark_var(ds, "camera_dark_temperature_c", np.full(n_cd, 22.0))
    spec_d = np.asarray(ds["spectrometer_dark_counts"].values, np.float32)
    for k in range(cam_d.shape[0]):
        t = int(dark_t[k]) if k < len(dark_t) else int(times[0]) - 900 * 10**9 + k * 10**9
        t += k * 1_000_000  # several darks of one day keep distinct stamps
        j = min(k, spec_d.shape[0] - 1)
        dark_frames.append(
            _Frame(t, cam_d[k], spec_d[j], t, float(dark_t_cam[k]), float(dark_t_spec[j]), float(dark_temp[k]))
        )
    path, _ = writer(root, "darks", dark_frames, camera=camera, binning=binning)
    truth["darks"] = {"recording": path.name, "n_camera": cam_d.shape[0], "n_spectrometer": spec_d.shape[0]}
    return truth


def _dark_var(ds: Any, name: str, default: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(ds[name].values, np.float64) if name in ds else default
