"""Streaming calibrator throughput on a replayed full-size drive, per mode, and a 10 000-frame soak.

A simulated drive (``simulate_drive(..., preset="paper")``: native 215×407×24 VNIR and 168×211×9
SWIR frames, ~15–30 s per frame to simulate) is simulated once — 2 frames — and replayed many times
with new timestamps. Each mode of :class:`~hyperdrive.pipeline.streaming.Calibrator` is fed as
fast as it calibrates (one VNIR + one SWIR frame and both spectra per capture, the light changing
every 5 s so the white is regenerated every 50 captures), and the sustained captures/s is printed
next to a naive baseline run in the same process (eq. 11 written plainly at t = t_base, white predicted every
frame, no registration). Then a soak of many small frames prints tracemalloc peak, RSS at start
and end, and the frame accounting.

    python benchmarks/bench_streaming.py [--quick] [--drive DIR] [--captures N] [--soak N]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _floors import floors_line
from hyperdrive.pipeline.streaming.calibrator import Calibrator
from hyperdrive.registration import Registrar
from hyperdrive.sensors.camera import load_camera

#: issue 14: sustained captures/s with full registration and indices
TARGET_CAPTURES_PER_S = 25.0

MS = 1_000_000


class LinearWhite:
    """A stand-in white model with an MLR-like cost: one (p+1) × (rows·cols·bands) product."""

    def __init__(self, shape: tuple[int, int, int], n_pixels: int, saturation: float, rng: np.random.Generator) -> None:
        self.shape = shape
        n = int(np.prod(shape))
        p = shape[2]
        self.weights = rng.uniform(0.0, 0.05, (p + 1, n)).astype(np.float32)
        self.weights[0] += 0.3
        self.index = np.linspace(0, n_pixels - 1, p).astype(int)
        self.preprocessing = SimpleNamespace(
            camera_saturation_count=saturation,
            camera_base_integration_time_ms=1.0,
            camera_dark_norm=np.full(shape, 0.02, np.float32),
            n_pixels=n_pixels,
            features=lambda c, t: np.asarray(c)[self.index] / 65535.0 * (0.5 / t),
        )

    def predict_features(self, x: np.ndarray) -> np.ndarray:
        xa = np.concatenate([np.ones((x.shape[0], 1), np.float32), x.astype(np.float32)], axis=1)
        return (xa @ self.weights).reshape(x.shape[0], *self.shape)

    def predict(self, counts: np.ndarray, t: float) -> np.ndarray:
        return self.predict_features(self.preprocessing.features(counts, t)[None])[0]


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def load_drive(path: Path | None, frames: int) -> dict[str, Any]:
    """Raw frames, spectra and homographies of a paper-size drive (simulated here when no path)."""
    if path is None:
        from hyperdrive.simulation.drive import simulate_drive

        path = Path(tempfile.mkdtemp(prefix="hd-bench-drive-"))
        t0 = time.perf_counter()
        simulate_drive(path, frames=frames, preset="paper", seed=0, overwrite=True, show_progress=False)
        print(f"simulated {frames} paper-size drive frames in {time.perf_counter() - t0:.0f} s → {path}")
    meta = json.loads((path / "drive.json").read_text())
    names = sorted(p.stem for p in (path / "VNIR_RAW").glob("*.npy"))
    spectra = [np.load(path / "SOLAR_SPECTRA" / f"{n}.npy") for n in names]
    h = meta["homographies"]
    return {
        "vnir": [np.load(path / "VNIR_RAW" / f"{n}.npy") for n in names],
        "swir": [np.load(path / "SWIR_RAW" / f"{n}.npy") for n in names],
        "spec_v": [s[:256] for s in spectra],
        "spec_s": [s[256:] for s in spectra],
        "homographies": (np.asarray(h["vnir_to_rgb"]), np.asarray(h["swir_to_rgb"])),
        "rgb_shape": tuple(meta["rgb_shape"]),
    }


def replay(cal: Calibrator, drive: dict[str, Any], n: int) -> tuple[int, float, float]:
    """Feed ``n`` captures as fast as the calibrator takes them; (results, wall seconds, CPU seconds).

    CPU seconds are this process's, all threads (``time.process_time``): on a machine shared with
    other jobs they leave out the time the others hold the cores.
    """
    k_frames = len(drive["vnir"])
    out = 0
    c0 = time.process_time()
    t0 = time.perf_counter()
    for k in range(n):
        t = k * 100 * MS
        i = k % k_frames
        # the light changes every 5 s (50 captures): one spectrum per window, so the white (and the
        # exposure suggestion) is regenerated once per window and reused in between, as on a drive
        # (the replayed frames' own spectra differ, which would regenerate it every capture)
        j = (k // 50) % k_frames
        drift = 1.0 + 0.02 * (k // 50)
        cal.push_spectrum("vis-nir", drive["spec_v"][j] * drift, t, 0.5)
        cal.push_spectrum("nir", drive["spec_s"][j] * drift, t, 50.0)
        cal.push_frame("vnir", drive["vnir"][i], t, 0.5)
        cal.push_frame("swir", drive["swir"][i], t + 2 * MS, 1.0)
        out += sum(1 for _ in cal.poll())
    out += sum(1 for _ in cal.flush())
    return out, time.perf_counter() - t0, time.process_time() - c0


def throughput(drive: dict[str, Any], n: int, rng: np.random.Generator) -> None:
    vs, ss = load_camera("vnir").cube_shape(), load_camera("swir").cube_shape()
    mv = LinearWhite(vs, 256, 1023.0, rng)
    ms = LinearWhite(ss, len(drive["spec_s"][0]), 8191.0, rng)
    full = Registrar(vs[:2], ss[:2], drive["rgb_shape"], drive["homographies"])
    half = Registrar(vs[:2], ss[:2], drive["rgb_shape"], drive["homographies"], output_scale=0.5)
    print(f"\nfull-size VNIR {vs} + SWIR {ss} → registered {full.output_shape} (0.5 scale: {half.output_shape})")
    print(f"load average before: {os.getloadavg()[0]:.1f} (2-core machine shared with other jobs)")

    def fresh(v: np.ndarray, s: np.ndarray) -> Any:  # no output_shape: a new 222 MB cube every capture
        return full(v, s)

    modes: list[tuple[str, dict[str, Any]]] = [
        ("full cube, new 222 MB cube per capture (before)", {"registrar": fresh}),
        ("full cube, default (safe recycling)", {"registrar": full}),
        ("full cube, default, background worker", {"registrar": full, "background": True}),
        ("full cube, 3 recycled cubes", {"registrar": full, "registered_buffers": 3}),
        ("full cube, 3 recycled cubes, background worker", {"registrar": full, "registered_buffers": 3, "background": True}),
        ("full cube at output_scale=0.5, 3 recycled", {"registrar": half, "registered_buffers": 3}),
        ("maps only (register_cube=False)", {"registrar": full, "register_cube": False}),
        ("maps only, background worker", {"registrar": full, "register_cube": False, "background": True}),
    ]  # fmt: skip
    results: dict[str, float] = {}
    per_cpu_s: dict[str, float] = {}
    for label, kw in modes:
        with Calibrator(mv, ms, max_queue=16, **kw) as cal:
            replay(cal, drive, 4)  # warm-up: first white, buffers, worker thread
            got, dt, cpu = replay(cal, drive, n)
            s = cal.stats
        rate = got / dt
        results[label] = rate
        per_cpu_s[label] = got / cpu
        print(f"  {label:52s} {rate:6.1f} captures/s ({1e3 * dt / max(got, 1):6.1f} ms each; CPU "
              f"{1e3 * cpu / max(got, 1):6.1f} ms each = {got / cpu:5.1f} per CPU-second), "
              f"dropped {s.dropped_queue + s.dropped_no_spectrum}, balanced {s.balanced}")  # fmt: skip

    # baseline: plain NumPy eq. 11 (t = t_base) per frame, white predicted every frame, no registration
    c0, t0 = time.process_time(), time.perf_counter()
    for k in range(n):
        i = k % len(drive["vnir"])
        for m, raw, spec in ((mv, drive["vnir"][i], drive["spec_v"][i]), (ms, drive["swir"][i], drive["spec_s"][i])):
            pp = m.preprocessing
            white = m.predict(spec, 0.5)
            refl = (raw / pp.camera_saturation_count - pp.camera_dark_norm) / (white - pp.camera_dark_norm)
            refl[raw >= pp.camera_saturation_count] = np.nan
    dt0, cpu0 = time.perf_counter() - t0, time.process_time() - c0
    print(f"  {'baseline: naive eq. 11 at t_base, both cameras, no regist.':52s} {n / dt0:6.1f} captures/s "
          f"(CPU {1e3 * cpu0 / n:6.1f} ms each = {n / cpu0:5.1f} per CPU-second)")  # fmt: skip
    best_label = max((k for k in results if k.startswith("full cube,") and "0.5" not in k), key=results.__getitem__)
    best = results[best_label]
    verdict = "met" if best >= TARGET_CAPTURES_PER_S else "NOT met"
    print(f"  best full-registration mode: {best_label!r} {best:.1f} captures/s = {best * dt0 / n:.2f}× the naive "
          f"baseline; target ≥ {TARGET_CAPTURES_PER_S:.0f}/s: {verdict}")  # fmt: skip
    cpu_label = max(per_cpu_s, key=lambda k: per_cpu_s[k] if k.startswith("full cube,") and "0.5" not in k else 0.0)
    cpu_best = per_cpu_s[cpu_label]
    print(f"  on CPU time: {cpu_label!r} {cpu_best:.1f} captures per CPU-second (a quiet 2-core machine runs at "
          f"least this many per second); ≥ {TARGET_CAPTURES_PER_S:.0f}: "
          f"{'met' if cpu_best >= TARGET_CAPTURES_PER_S else 'NOT met'}")  # fmt: skip
    print(f"load average after: {os.getloadavg()[0]:.1f}")


def soak(n_frames: int, rng: np.random.Generator) -> None:
    mv, ms = LinearWhite((8, 12, 24), 256, 1023.0, rng), LinearWhite((6, 8, 9), 128, 8191.0, rng)
    raw_v = rng.integers(100, 900, (8, 12, 24)).astype(np.uint16)
    raw_s = rng.integers(500, 7000, (6, 8, 9)).astype(np.uint16)
    wl = np.r_[load_camera("vnir").wavelength_nm, load_camera("swir").wavelength_nm]

    def toy(v: np.ndarray, s: np.ndarray) -> SimpleNamespace:
        return SimpleNamespace(cube=np.concatenate([v[:6, :8], s], axis=2), wavelength_nm=wl)

    cal = Calibrator(mv, ms, registrar=toy, max_queue=8, max_skew_ns=30 * MS)
    gc.collect()  # the throughput section's cubes must not count against the soak
    rss0 = _rss_mb()
    rss_marks = []
    tracemalloc.start()
    n_out, pushed = 0, 0
    marks = []
    for k in range(n_frames // 2):
        t = k * 100 * MS
        if rng.random() > 0.05:
            cal.push_spectrum("vis-nir", rng.uniform(2e4, 4e4, 256), t + int(rng.integers(-40, 40)) * MS, 0.5)
        if rng.random() > 0.05:
            cal.push_spectrum("nir", rng.uniform(2e4, 4e4, 128), t, 50.0)
        cal.push_frame("vnir", raw_v, t, 10.0)
        cal.push_frame("swir", raw_s, t + MS, 10.0)
        pushed += 2
        if rng.random() > 0.2:
            n_out += sum(1 for _ in cal.poll())
        if k % max(1, n_frames // 40) == 0:
            marks.append(tracemalloc.get_traced_memory()[0])
            rss_marks.append(round(_rss_mb()))
    n_out += sum(1 for _ in cal.flush())
    current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    s = cal.stats
    lost = s.received - (s.calibrated + s.dropped_queue + s.dropped_no_spectrum + s.pending)
    print(f"\nsoak: {pushed} frames pushed, {n_out} captures out, stats {s}")
    print(f"  unaccounted frames: {lost}")
    print(f"  traced memory at 5 % steps [kB]: {[m // 1024 for m in marks]}")
    print(f"  RSS at the same steps [MB]: {rss_marks}")
    print(f"  traced now {current / 1024:.0f} kB, peak {peak / 1024:.0f} kB; RSS {rss0:.0f} MB → {_rss_mb():.0f} MB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer captures and a 1000-frame soak")
    ap.add_argument("--drive", type=Path, default=None, help="an existing paper-preset drive folder to replay")
    ap.add_argument("--captures", type=int, default=None, help="captures per mode")
    ap.add_argument("--soak", type=int, default=None, help="soak frames")
    args = ap.parse_args()
    print(floors_line())
    rng = np.random.default_rng(0)
    drive = load_drive(args.drive, frames=2)
    throughput(drive, args.captures or (20 if args.quick else 100), rng)
    soak(args.soak or (1000 if args.quick else 10_000), rng)


if __name__ == "__main__":
    main()
