"""Scaling with the work: time per sample and peak memory at three sizes of each campaign step.

Run: ``python benchmarks/bench_scaling.py [--sizes 60 180 540] [--build-sizes 16 48 144]
[--mlp-sizes 300 900 2500] [--dir DIR]``.

Every step runs once per size in a child process of its own, so that its peak RSS (``wait4``) is
its own, after the inputs were written by another child:

* ``simulate`` — :func:`~hyperdrive.simulation.campaign.simulate_campaign`, the ``demo`` preset's
  VNIR campaign (53×101×24 cubes) with ``N`` samples;
* ``build`` — :func:`~hyperdrive.io.campaign_build.build_campaign` from a ROS 1 bag of ``N``
  full-size VNIR samples (215×407×24, written by ``bench_campaign_build.write_bags``);
* ``mlr`` — ``train_white_model(…, "mlr")`` on the simulated campaign of ``N`` samples (augmented);
* ``mlp`` — ``train_white_model(…, "mlp", max_epochs=2)`` on a synthetic campaign of ``N`` samples
  of 64×64×24 cubes (two 2048-pixel tiles; augmented, so 2.5 training and validation rows per
  sample). 2500 samples is the paper's campaign: training memory is per tile, so the cube size
  does not change it.

For each step it prints the wall and CPU time of the step alone (imports and input writing excluded;
CPU time of all the child's threads, which on a shared machine varies far less than wall time), the
CPU cost per sample, the marginal CPU cost per sample between consecutive sizes and the ratio of the
last marginal cost to the first (linear: ≈ 1; fixed costs make the smallest size's per-sample cost the largest),
the RSS after imports, the peak RSS and the peak anonymous RSS (without the file pages a memory
map makes resident, which the kernel reclaims), and their growth per sample (flat: ≈ 0). The baseline of
each ratio is the same step at the smaller size, in the same run. The machine's floors head the output.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("HYPERDRIVE_NO_PROGRESS", "1")
sys.path.insert(0, str(Path(__file__).parent))

HERE = Path(__file__).resolve()
STEPS = ("simulate", "build", "mlr", "mlp")
MLP_CUBE = (64, 64, 24, 256)


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


class _AnonPeak:
    """Largest anonymous RSS (``RssAnon``: memory the process itself holds, without the file pages
    that ``mmap``/``np.memmap`` reads make resident and the kernel can drop), sampled every 20 ms."""

    def __init__(self) -> None:
        import threading

        self.peak_kib = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.wait(0.02):
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith("RssAnon:"):
                        self.peak_kib = max(self.peak_kib, int(line.split()[1]))
                        break

    def stop(self) -> float:
        self._stop.set()
        self._thread.join()
        return self.peak_kib / 1024


# -- children: one step at one size -------------------------------------------------------------
def _demo_preset(n: int) -> str:
    from hyperdrive.simulation import presets

    name = f"scaling{n}"
    presets.PRESETS[name] = dataclasses.replace(presets.PRESETS["demo"], name=name, n_samples=n)
    return name


def child(step: str, n: int, work: Path) -> dict[str, Any]:
    """Run ``step`` (or its ``prep-`` input writer) at size ``n``; returns its timing."""
    if step == "prep-build":
        from bench_campaign_build import write_bags

        (work / f"bags{n}").mkdir(parents=True, exist_ok=True)
        write_bags(work / f"bags{n}", n)
        return {}
    if step == "prep-mlp":
        from bench_white_models import _write_campaign

        rows, cols, bands, n_px = MLP_CUBE
        _write_campaign(work / f"mlp{n}.zarr", n, rows, cols, bands, n_px)
        return {}
    if step == "simulate":
        from hyperdrive.simulation.campaign import simulate_campaign

        preset = _demo_preset(n)
        anon = _AnonPeak()
        rss0, t0, c0 = _rss_mib(), time.perf_counter(), time.process_time()
        simulate_campaign(work / f"sim{n}.zarr", camera="vnir", preset=preset, show_progress=False)
    elif step == "build":
        from bench_campaign_build import T_CAM_MS
        from hyperdrive.io.campaign_build import build_campaign

        anon = _AnonPeak()
        rss0, t0, c0 = _rss_mib(), time.perf_counter(), time.process_time()
        rep = build_campaign(
            [work / f"bags{n}" / "day.bag"],
            camera="vnir",
            out=work / f"built{n}.zarr",
            dark_sources=[work / f"bags{n}" / "darks.bag"],
            camera_integration_time_ms=T_CAM_MS,
        )
        assert rep.n_samples == n, rep.summary()
    elif step in ("mlr", "mlp"):
        from hyperdrive.calibration.models import train_white_model

        if step == "mlr":
            path, config = work / f"sim{n}.zarr", {}
        else:
            path, config = work / f"mlp{n}.zarr", {"max_epochs": 2}
            import torch

            from hyperdrive.calibration.models.mlp_kernels import kernels

            torch.zeros(1)  # the torch runtime and the compiled kernels are part of the baseline RSS
            kernels()
        from hyperdrive.calibration.models import mlp  # noqa: F401  (import cost out of the timing)

        anon = _AnonPeak()
        rss0, t0, c0 = _rss_mib(), time.perf_counter(), time.process_time()
        model = train_white_model(path, step, show_progress=False, **config)
        if step == "mlp":
            return {
                "seconds": time.perf_counter() - t0,
                "cpu_seconds": time.process_time() - c0,
                "anon_peak_mib": anon.stop(),
                "rss_start_mib": rss0,
                "tile_pixels": model.metrics.get("tile_pixels", 2048),  # older sources: always the option's
                "rows": model.metrics["n_train_rows"],
            }
    else:
        raise SystemExit(f"unknown step {step!r}")
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"seconds": seconds, "cpu_seconds": cpu, "anon_peak_mib": anon.stop(), "rss_start_mib": rss0}


#: hyperdrive sources the children import (``--src``: e.g. an older commit's, for a before/after table)
SRC = HERE.parent.parent / "src"


def run_child(step: str, n: int, work: Path) -> dict[str, Any]:
    """``child`` in a fresh interpreter; adds its peak RSS [MiB] from ``wait4``."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(
        [sys.executable, str(HERE), "--child", step, str(n), str(work)], stdout=subprocess.PIPE, text=True, env=env
    )
    assert proc.stdout is not None
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{step} at {n} samples failed (exit {proc.returncode})")
    result = json.loads(out.strip().splitlines()[-1])
    result["peak_mib"] = usage.ru_maxrss / 1024
    return result


# -- parent -------------------------------------------------------------------------------------
def report(step: str, what: str, sizes: list[int], results: list[dict[str, Any]]) -> None:
    print(f"\n{step}: {what}")
    print(
        f"  {'samples':>7} {'wall [s]':>9} {'CPU [s]':>8} {'CPU per sample [ms]':>20} {'marginal [ms]':>14} "
        f"{'RSS start':>10} {'peak [MiB]':>11} {'anon peak':>10}"
    )
    marginal: list[float] = []
    for i, (n, r) in enumerate(zip(sizes, results, strict=True)):
        m = ""
        if i:
            dt = (r["cpu_seconds"] - results[i - 1]["cpu_seconds"]) / (n - sizes[i - 1])
            marginal.append(dt)
            m = f"{dt * 1e3:14.2f}"
        extra = f"  tile {r['tile_pixels']} px, {r['rows']} training rows" if "tile_pixels" in r else ""
        print(
            f"  {n:7d} {r['seconds']:9.2f} {r['cpu_seconds']:8.2f} {r['cpu_seconds'] / n * 1e3:20.2f} {m:>14} "
            f"{r['rss_start_mib']:10.0f} {r['peak_mib']:11.0f} {r.get('anon_peak_mib', math.nan):10.0f}{extra}"
        )
    first, last = results[0], results[-1]
    grow = (last["peak_mib"] - first["peak_mib"]) / (sizes[-1] - sizes[0])
    grow_anon = (last["anon_peak_mib"] - first["anon_peak_mib"]) / (sizes[-1] - sizes[0])
    per = (last["cpu_seconds"] / sizes[-1]) / (first["cpu_seconds"] / sizes[0])
    print(
        f"  time (CPU): per-sample cost {sizes[-1]} vs {sizes[0]} samples {per:.2f}×, marginal cost last vs first "
        f"{marginal[-1] / marginal[0]:.2f}× (linear ≈ 1); memory: peak {last['peak_mib'] / first['peak_mib']:.2f}× "
        f"over {sizes[-1] / sizes[0]:.0f}× the samples, {grow * 1024:+.0f} KiB per sample, anonymous "
        f"{grow_anon * 1024:+.0f} KiB per sample (flat ≈ 0)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs=3, default=(60, 180, 540), help="samples: simulate and mlr")
    parser.add_argument("--build-sizes", type=int, nargs=3, default=(16, 48, 144), help="samples: campaign build")
    parser.add_argument("--mlp-sizes", type=int, nargs=3, default=(300, 900, 2500), help="samples: mlp fit")
    parser.add_argument("--steps", nargs="+", choices=STEPS, default=list(STEPS))
    parser.add_argument("--dir", type=Path, default=None, help="work folder (default: a temporary one)")
    parser.add_argument("--src", type=Path, default=None, help="hyperdrive src/ to benchmark (default: this one)")
    parser.add_argument("--child", nargs=3, metavar=("STEP", "N", "DIR"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        step, n, work = args.child
        print(json.dumps(child(step, int(n), Path(work))))
        return
    from _floors import floors_line

    global SRC
    if args.src is not None:
        SRC = args.src.resolve()
    print(floors_line())
    print(f"hyperdrive sources: {SRC}")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    work = Path(tempfile.mkdtemp(prefix="bench_scaling_", dir=args.dir))
    try:
        sizes = list(args.sizes)
        if "simulate" in args.steps or "mlr" in args.steps:
            sim = [run_child("simulate", n, work) for n in sizes]
            if "simulate" in args.steps:
                report("simulate", "demo-preset VNIR campaign (53×101×24), simulate_campaign", sizes, sim)
        if "mlr" in args.steps:
            res = [run_child("mlr", n, work) for n in sizes]
            report("mlr", "train_white_model(…, 'mlr') on those campaigns, augmented", sizes, res)
        if "build" in args.steps:
            bsizes = list(args.build_sizes)
            for n in bsizes:
                run_child("prep-build", n, work)
            res = [run_child("build", n, work) for n in bsizes]
            report("build", "build_campaign from a ROS 1 bag of full-size VNIR samples (215×407×24)", bsizes, res)
        if "mlp" in args.steps:
            msizes = list(args.mlp_sizes)
            for n in msizes:
                run_child("prep-mlp", n, work)
            res = [run_child("mlp", n, work) for n in msizes]
            report("mlp", "train_white_model(…, 'mlp', max_epochs=2), 64×64×24 cubes, augmented", msizes, res)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
