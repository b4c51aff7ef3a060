"""``hyperdrive calibrate`` at recording size: per-frame cost early vs late, manifest share, memory.

Run: ``python benchmarks/bench_calibrate_scaling.py [--frames 10000] [--baseline-frames 2000]``.

Writes a dataset folder of N VNIR frames (small cubes, ``--shape``; every frame a hard link to the
same raw file and spectrum, its own METADATA with its own timestamp) and runs
:func:`~hyperdrive.pipeline.batch.run.calibrate_run` over it, timing every frame (the time between
successive manifest saves, one per frame) and every manifest save. Prints

* the per-frame cost of the first and last 10 % of the frames and their ratio (target ≤ 1.2×);
* the share of the run spent keeping resume state (loading the manifest, journal appends and
  checkpoints; target < 5 %);
* the RSS every 10 % of the run (flat) and the peak;
* a rerun over the finished output (every frame verified and skipped): its time per frame;

for the journal (this code) over ``--frames`` and, side by side in the same process, for the
baseline — the manifest rewritten in full after every frame, as before the journal — and the
journal both over ``--baseline-frames`` (the baseline is quadratic: 10 000 frames would take hours).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from _floors import floors_line
from hyperdrive._util import atomic_path
from hyperdrive.pipeline.batch import manifest as manifest_mod
from hyperdrive.pipeline.batch.run import calibrate_run
from hyperdrive.sensors.camera import load_camera

T0_NS = 1_690_000_000_000_000_000


class ConstantWhite:
    """A stand-in VNIR white model (a fixed white; the spectrum never changes, so it is predicted once)."""

    def __init__(self, shape: tuple[int, int, int]) -> None:
        self.cube_shape = shape
        self.preprocessing = SimpleNamespace(
            camera="vnir",
            spectrometer="vis-nir",
            band_wavelength_nm=load_camera("vnir").wavelength_nm,
            n_pixels=256,
            camera_saturation_count=1023.0,
            camera_base_integration_time_ms=1.0,
            spectrometer_base_integration_time_ms=0.5,
            camera_dark_norm=np.full(shape, 0.01, np.float32),
        )

    def predict(self, counts: np.ndarray, t_ms: float) -> np.ndarray:
        return self.preprocessing.camera_dark_norm + np.linspace(0.5, 0.9, self.cube_shape[2], dtype=np.float32)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"dark": self.preprocessing.camera_dark_norm}


def write_dataset(root: Path, n: int, shape: tuple[int, int, int]) -> Path:
    """A dataset folder of ``n`` VNIR frames sharing one raw cube and one spectrum (hard links)."""
    rng = np.random.default_rng(0)
    for folder in ("VNIR_RAW", "SOLAR_SPECTRA", "METADATA"):
        (root / folder).mkdir(parents=True, exist_ok=True)
    raw, spectrum = root / "raw.npy", root / "spectrum.npy"
    np.save(raw, rng.uniform(100, 900, int(np.prod(shape))).astype(np.float32))
    np.save(spectrum, rng.uniform(20000, 40000, 384).astype(np.float32))
    for i in range(n):
        name = f"bagA_{i}"
        os.link(raw, root / "VNIR_RAW" / f"{name}.npy")
        os.link(spectrum, root / "SOLAR_SPECTRA" / f"{name}.npy")
        meta = {
            "timestamp_ns": T0_NS + i * 10**8,
            "spectrometer_timestamp_ns": T0_NS + i * 10**8 + 1000,
            "vnir_integration_time_ms": 1.0,
            "vis_nir_integration_time_ms": 0.5,
            "vnir_shape": list(shape),
        }
        (root / "METADATA" / f"{name}.json").write_text(json.dumps(meta))
    return root


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _full_rewrite_save(self: Any, summary: Any, *, final: bool = False) -> None:
    """The manifest save before the journal: the whole manifest, atomically, after every frame."""
    self.data["summary"] = {
        "done": summary.done,
        "skipped": summary.skipped,
        "dropped": summary.dropped,
        "failed": summary.failed,
        "whites_predicted": summary.whites_predicted,
    }
    with atomic_path(self.path, suffix=".json") as tmp:
        tmp.write_text(json.dumps(self.data, indent=1, sort_keys=True), encoding="utf-8")


def timed_run(root: Path, out: Path, model: ConstantWhite, *, baseline: bool, n: int) -> dict[str, Any]:
    """One ``calibrate_run``: frame end times, time in manifest load and saves, RSS every 10 %."""
    cls = manifest_mod.Manifest
    save, init = cls.save, cls.__init__
    stamps: list[float] = []
    state = {"save": 0.0, "init": 0.0}
    rss: list[tuple[int, float]] = []
    every = max(n // 10, 1)

    def timed_save(self: Any, summary: Any, *, final: bool = False) -> None:
        t0 = time.perf_counter()
        (_full_rewrite_save if baseline else save)(self, summary, final=final)
        t1 = time.perf_counter()
        state["save"] += t1 - t0
        if not final:
            stamps.append(t1)
            if len(stamps) % every == 0:
                rss.append((len(stamps), _rss_mib()))

    def timed_init(self: Any, *args: Any, **kwargs: Any) -> None:
        t0 = time.perf_counter()
        init(self, *args, **kwargs)
        state["init"] += time.perf_counter() - t0

    cls.save, cls.__init__ = timed_save, timed_init  # type: ignore[method-assign]
    try:
        t0 = time.perf_counter()
        summary = calibrate_run(root, out_dir=out, vnir_model=model, show_progress=False)
        wall = time.perf_counter() - t0
    finally:
        cls.save, cls.__init__ = save, init  # type: ignore[method-assign]
    return {"summary": summary, "stamps": np.array(stamps), "wall": wall, "rss": rss, **state}


def report(name: str, r: dict[str, Any], n: int) -> None:
    stamps = r["stamps"]
    k = max(n // 10, 1)
    per = np.diff(stamps)
    first, last = float(np.mean(per[: k - 1])), float(np.mean(per[-k:]))
    share = (r["save"] + r["init"]) / r["wall"]
    print(
        f"  {name:<28} {n:>6} frames  {r['wall']:7.1f} s  first {k}: {first * 1e3:6.2f} ms/frame  "
        f"last {k}: {last * 1e3:6.2f} ms/frame  ratio {last / first:5.2f}×  resume state {100 * share:5.1f} % "
        f"(load {r['init']:.2f} s, saves {r['save']:.2f} s)"
    )
    print("  " + " " * 28 + " RSS [MiB] every 10 %: " + " ".join(f"{m:.0f}" for _, m in r["rss"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10_000)
    parser.add_argument("--baseline-frames", type=int, default=2_000)
    parser.add_argument("--shape", type=int, nargs=3, default=(16, 16, 24), metavar=("ROWS", "COLS", "BANDS"))
    parser.add_argument("--dir", type=Path, default=None, help="work folder (default: a temporary one)")
    args = parser.parse_args()
    print(floors_line())
    shape = tuple(args.shape)
    model = ConstantWhite(shape)  # type: ignore[arg-type]
    work = Path(tempfile.mkdtemp(prefix="bench_calibrate_", dir=args.dir))
    try:
        t0 = time.perf_counter()
        big = write_dataset(work / "big", args.frames, shape)  # type: ignore[arg-type]
        small = write_dataset(work / "small", args.baseline_frames, shape)  # type: ignore[arg-type]
        print(f"datasets of {args.frames} and {args.baseline_frames} VNIR frames {shape} written in "
              f"{time.perf_counter() - t0:.1f} s")  # fmt: skip
        print("calibrate, per-frame cost of the first and last 10 % of the frames:")
        base = timed_run(small, work / "out_base", model, baseline=True, n=args.baseline_frames)
        report("baseline (full rewrite)", base, args.baseline_frames)
        jour = timed_run(small, work / "out_small", model, baseline=False, n=args.baseline_frames)
        report("journal", jour, args.baseline_frames)
        print(f"  journal vs baseline over {args.baseline_frames} frames: {base['wall'] / jour['wall']:.2f}× faster")
        full = timed_run(big, work / "out_big", model, baseline=False, n=args.frames)
        report("journal", full, args.frames)
        print(f"  peak RSS of the process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
        t0 = time.perf_counter()
        again = calibrate_run(big, out_dir=work / "out_big", vnir_model=model, show_progress=False)
        rerun = time.perf_counter() - t0
        assert again.skipped == args.frames, again
        print(f"  rerun over the finished {args.frames} frames (all verified, skipped): {rerun:.1f} s, "
              f"{rerun / args.frames * 1e3:.2f} ms/frame")  # fmt: skip
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
