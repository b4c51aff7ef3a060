"""Streaming calibrator throughput (full-size VNIR+SWIR, registration, indices) and a long soak.

Prints frames/s of the full per-capture path against a plain NumPy baseline run in the same process
(eq. 13 written naively, per frame, white predicted every frame), and a soak of many small frames
with memory (tracemalloc peak and RSS) and the frame accounting.

    python benchmarks/bench_streaming.py [--quick]
"""

from __future__ import annotations

import argparse
import resource
import time
import tracemalloc
from types import SimpleNamespace

import numpy as np

from hyperdrive.pipeline.streaming import Calibrator
from hyperdrive.sensors.camera import load_camera

MS = 1_000_000


class LinearWhite:
    """A stand-in white model with an MLR-like cost: one (p+1) × (rows·cols·bands) product."""

    def __init__(self, shape: tuple[int, int, int], n_pixels: int, rng: np.random.Generator) -> None:
        self.shape = shape
        n = int(np.prod(shape))
        p = shape[2]
        self.weights = rng.uniform(0.0, 0.05, (p + 1, n)).astype(np.float32)
        self.weights[0] += 0.3
        self.index = np.linspace(0, n_pixels - 1, p).astype(int)
        dark = np.full(shape, 0.02, np.float32)
        self.preprocessing = SimpleNamespace(
            camera_saturation_count=1023.0 if shape[2] == 24 else 8191.0,
            camera_base_integration_time_ms=10.0,
            camera_dark_norm=dark,
            n_pixels=n_pixels,
            features=lambda c, t: np.asarray(c)[self.index] / 65535.0 * (0.5 / t),
        )

    def predict_features(self, x: np.ndarray) -> np.ndarray:
        xa = np.concatenate([np.ones((x.shape[0], 1), np.float32), x.astype(np.float32)], axis=1)
        return (xa @ self.weights).reshape(x.shape[0], *self.shape)

    def predict(self, counts: np.ndarray, t: float) -> np.ndarray:
        return self.predict_features(self.preprocessing.features(counts, t)[None])[0]


def _registrar(vnir_shape, swir_shape):
    from hyperdrive.registration.warp import Registrar

    return Registrar(vnir_shape, swir_shape, (2052, 2464))


def throughput(n_frames: int, rng: np.random.Generator) -> None:
    vs, ss = load_camera("vnir").cube_shape(), load_camera("swir").cube_shape()
    mv, ms = LinearWhite(vs, 256, rng), LinearWhite(ss, 128, rng)
    frames_v = rng.integers(100, 900, (4, *vs)).astype(np.uint16)
    frames_s = rng.integers(500, 7000, (4, *ss)).astype(np.uint16)
    spec_v, spec_s = rng.uniform(2e4, 4e4, 256), rng.uniform(2e4, 4e4, 128)
    try:
        registrar = _registrar(vs[:2], ss[:2])
    except ImportError:
        registrar = None
    cal = Calibrator(mv, ms, registrar=registrar, max_queue=16)
    start = time.perf_counter()
    n_out = 0
    for k in range(n_frames):
        t = k * 100 * MS
        drift = 1.0 + 0.02 * (k // 50)  # the light changes every 5 s: white reused in between
        cal.push_spectrum("vis-nir", spec_v * drift, t, 0.5)
        cal.push_spectrum("nir", spec_s * drift, t, 50.0)
        cal.push_frame("vnir", frames_v[k % 4], t, 10.0)
        cal.push_frame("swir", frames_s[k % 4], t + 2 * MS, 10.0)
        n_out += sum(1 for _ in cal.poll())
    n_out += sum(1 for _ in cal.flush())
    dt = time.perf_counter() - start
    s = cal.stats
    print(f"full-size VNIR {vs} + SWIR {ss}, registration={'on' if registrar else 'n/a'}, NDVI+Otsu+SMC")
    print(
        f"  calibrator: {n_out} captures in {dt:.2f} s = {n_out / dt:.1f} captures/s ({1e3 * dt / n_out:.1f} ms each)"
    )
    print(f"  stats: {s}")

    # baseline: plain NumPy eq. 13 per frame, white predicted every frame, no registration
    start = time.perf_counter()
    for k in range(n_frames):
        for m, raw, spec in ((mv, frames_v[k % 4], spec_v), (ms, frames_s[k % 4], spec_s)):
            pp = m.preprocessing
            white = m.predict(spec, 0.5)
            refl = (raw / pp.camera_saturation_count - pp.camera_dark_norm) / (white - pp.camera_dark_norm)
            refl[raw >= pp.camera_saturation_count] = np.nan
        b = refl[..., 0]
        _ = (b - b) / (b + b + 1)
    dt0 = time.perf_counter() - start
    print(f"  baseline (naive eq. 13, both cameras, no registration): {n_frames / dt0:.1f} captures/s")
    print(f"  ratio calibrator/baseline: {(n_out / dt) / (n_frames / dt0):.2f}")


def soak(n_frames: int, rng: np.random.Generator) -> None:
    mv, ms = LinearWhite((8, 12, 24), 256, rng), LinearWhite((6, 8, 9), 128, rng)
    raw_v = rng.integers(100, 900, (8, 12, 24)).astype(np.uint16)
    raw_s = rng.integers(500, 7000, (6, 8, 9)).astype(np.uint16)

    def toy(v, s):
        return SimpleNamespace(
            cube=np.concatenate([v[:6, :8], s], axis=2),
            wavelength_nm=np.r_[load_camera("vnir").wavelength_nm, load_camera("swir").wavelength_nm],
        )

    cal = Calibrator(mv, ms, registrar=toy, max_queue=8, max_skew_ns=30 * MS)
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
        if k % (n_frames // 20) == 0:
            marks.append(tracemalloc.get_traced_memory()[0])
    n_out += sum(1 for _ in cal.flush())
    current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    s = cal.stats
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    lost = s.received - (s.calibrated + s.dropped_queue + s.dropped_no_spectrum + s.pending)
    print(f"soak: {pushed} frames pushed, {n_out} captures out, stats {s}")
    print(f"  unaccounted frames: {lost}")
    print(f"  traced memory at 5 % steps [kB]: {[m // 1024 for m in marks]}")
    print(f"  traced now {current / 1024:.0f} kB, peak {peak / 1024:.0f} kB; max RSS {rss_mb:.0f} MB")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller run")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    throughput(30 if args.quick else 200, rng)
    soak(1000 if args.quick else 10_000, rng)


if __name__ == "__main__":
    main()
