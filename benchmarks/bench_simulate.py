"""Benchmark: time to write simulated calibration campaigns.

Baseline (same process): writing the same number of zero frames of the same shape through
``CampaignWriter`` — the storage floor — so the ratio shows what the physics and noise add.

    python benchmarks/bench_simulate.py            # demo presets (vnir, swir)
    python benchmarks/bench_simulate.py --quick    # tiny presets
    python benchmarks/bench_simulate.py --paper    # also the full-size paper presets (minutes, ~GBs of disk)
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("HYPERDRIVE_NO_PROGRESS", "1")

from hyperdrive.io.campaign import CampaignWriter
from hyperdrive.sensors.camera import load_camera
from hyperdrive.simulation.campaign import simulate_campaign
from hyperdrive.simulation.presets import PRESETS


def _baseline(path: Path, camera: str, preset: str) -> float:
    p = PRESETS[preset]
    rows, cols, bands = load_camera(camera).cube_shape()
    shape = (rows // p.binning, cols // p.binning, bands)
    start = time.perf_counter()
    with CampaignWriter(
        path,
        camera_dark_counts=np.zeros((1, *shape), np.uint16),
        spectrometer_dark_counts=np.zeros((1, 8), np.float32),
        band_wavelength_nm=np.arange(bands, dtype=np.float64) + 1,
        spectrometer_wavelength_nm=np.arange(8, dtype=np.float64) + 1,
        attrs={"camera": camera, "spectrometer": "x", "camera_saturation_count": 1, "spectrometer_saturation_count": 1},
        sample_chunk=p.block,
    ) as w:
        frames = np.zeros((p.block, *shape), np.uint16)
        for s0 in range(0, p.n_samples, p.block):
            n = min(p.block, p.n_samples - s0)
            w.append(
                camera_counts=frames[:n],
                spectrometer_counts=np.zeros((n, 8), np.float32),
                camera_integration_time_ms=np.ones(n),
                spectrometer_integration_time_ms=np.ones(n),
                time_ns=np.arange(s0, s0 + n, dtype=np.int64),
            )
    return time.perf_counter() - start


def _du(path: Path) -> float:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="tiny presets only")
    ap.add_argument("--paper", action="store_true", help="also run the full-size paper presets")
    args = ap.parse_args()
    presets = ["tiny"] if args.quick else ["demo"] + (["paper"] if args.paper else [])
    root = Path(tempfile.mkdtemp(prefix="bench_simulate_"))
    try:
        print(
            f"{'preset':<7} {'camera':<5} {'samples':>7} {'simulate s':>10} {'write-only s':>12} {'ratio':>6} {'MB':>8}"
        )
        for preset in presets:
            for camera in ("vnir", "swir"):
                base = _baseline(root / f"base_{preset}_{camera}.zarr", camera, preset)
                start = time.perf_counter()
                out = simulate_campaign(
                    root / f"{preset}_{camera}.zarr", camera=camera, preset=preset, show_progress=False
                )
                dt = time.perf_counter() - start
                print(
                    f"{preset:<7} {camera:<5} {PRESETS[preset].n_samples:>7} {dt:>10.1f} {base:>12.1f} "
                    f"{dt / base:>6.2f} {_du(out):>8.0f}",
                    flush=True,
                )
                shutil.rmtree(out)
                shutil.rmtree(root / f"base_{preset}_{camera}.zarr")
        peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"peak resident memory of the whole run: {peak_mb:.0f} MB")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
