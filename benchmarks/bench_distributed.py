"""Dask scale-out benchmark: the per-pixel MLR fit in one process vs on a local Dask cluster.

The fits (one process, then a local cluster of ``--workers`` processes and one of as many threads,
``--modes``) run on the same synthetic full-size VNIR campaign (215×407×24, default 2500 samples as
the paper's, written once by ``bench_white_models.paper_scale_campaign``), one after the other in
this process, and the printout gives both wall times, their ratio and whether the weights are
identical (they must be: the distributed fit is a tile-wise split of the same exact statistics).

With ``--calibrate-frames N1 N2 …`` it measures instead where ``calibrate-distributed`` starts to
pay: for each N, a synthetic full-size VNIR store of N frames is calibrated with an MLR model by
:func:`~hyperdrive.pipeline.distributed.run.calibrate_store` (one process, the baseline) and by
:func:`~hyperdrive.pipeline.distributed.run.calibrate_store_distributed` on a fresh local cluster of
``--workers`` processes and on a fresh in-process cluster of as many threads (``--modes``; cluster
start-up included, as a user pays it), and the ratios printed; the crossover is the first N with a
ratio above 1.

Usage: ``python benchmarks/bench_distributed.py [--samples N] [--workers 2] [--campaign PATH]``
``[--calibrate-frames 16 64 256 [--chunk 16] [--modes processes threads]]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from _floors import floors_line
from bench_white_models import paper_scale_campaign
from hyperdrive.calibration.models import train_white_model
from hyperdrive.pipeline.distributed import run as dist_run
from hyperdrive.pipeline.distributed.run import calibrate_store, calibrate_store_distributed, fit_mlr_distributed


def run(path: Path, workers: int, tile: tuple[int, int] | None, modes: list[str]) -> None:
    """The MLR fit in one process, then on a fresh local cluster per mode (start-up included)."""
    import os

    t = time.perf_counter()
    single = train_white_model(path, "mlr", show_progress=False)
    t_single = time.perf_counter() - t
    print(f"{'MLR fit':36} {'wall [s]':>9} {'speed-up':>9}")
    print(f"{'one process (baseline)':36} {t_single:9.1f} {'1.00×':>9}")
    for mode in modes:
        kw = {"workers": workers} if mode == "processes" else {"threads": workers}
        t = time.perf_counter()
        sizes = {} if tile is None else {"tile_rows": tile[0], "tile_cols": tile[1]}
        dist = fit_mlr_distributed(path, **sizes, **kw)
        t_dist = time.perf_counter() - t
        same = bool(np.array_equal(single.weights, dist.weights))
        label = f"Dask LocalCluster, {workers} {mode}"
        print(f"{label:36} {t_dist:9.1f} {t_single / t_dist:8.2f}×  (weights identical: {same})")
    shape = "64 rows × the cube's width (the default)" if tile is None else f"{tile[0]}×{tile[1]} px"
    print(f"tiles {shape}; load average {os.getloadavg()[0]:.1f}")


def crossover(root: Path, frames: list[int], workers: int, chunk: int, modes: list[str]) -> None:
    """calibrate_store (one process) vs calibrate_store_distributed (fresh local cluster) per store size.

    ``modes``: ``processes`` (``workers=N``, a fresh ``LocalCluster`` of N processes) and/or
    ``threads`` (``threads=N``, a fresh in-process ``LocalCluster`` of N threads); each includes its
    cluster's start-up, as a user pays it. The outputs are compared with the baseline's.
    """
    import os
    import shutil

    import xarray as xr

    model_path = root / "mlr.npz"
    head = "".join(f" {m + ' [s]':>14} {'speed-up':>9}" for m in modes)
    print(f"{'frames':>7} {'one process [s]':>16}{head}   (chunk {chunk} frames, {workers} workers/threads)")
    for n in frames:
        store = paper_scale_campaign(root / f"store{n}.zarr", n)
        if not model_path.exists():
            train_white_model(store, "mlr", split="none", augment=False, show_progress=False).save(model_path)
            # warm-up, untimed: this process's first calibration imports xarray's zarr writer,
            # dask.array and the numba kernels' cache, which would otherwise land on the first leg
            calibrate_store(model_path, store, root / "warm.zarr", chunk=chunk)
            shutil.rmtree(root / "warm.zarr", ignore_errors=True)
        dist_run._LOADED_MODEL.clear()  # every leg loads the model, as a fresh command does
        t = time.perf_counter()
        calibrate_store(model_path, store, root / f"one{n}.zarr", chunk=chunk)
        t_one = time.perf_counter() - t
        ref = xr.open_zarr(root / f"one{n}.zarr")["reflectance"].values
        cells, same = [], True
        for mode in modes:
            kw = {"workers": workers} if mode == "processes" else {"threads": workers}
            dist_run._LOADED_MODEL.clear()
            t = time.perf_counter()
            calibrate_store_distributed(model_path, store, root / f"{mode}{n}.zarr", chunk=chunk, **kw)
            t_mode = time.perf_counter() - t
            out = xr.open_zarr(root / f"{mode}{n}.zarr")["reflectance"].values
            same = same and bool(np.array_equal(ref, out, equal_nan=True))
            cells.append(f" {t_mode:14.1f} {t_one / t_mode:8.2f}×")
            shutil.rmtree(root / f"{mode}{n}.zarr", ignore_errors=True)
        print(
            f"{n:7d} {t_one:16.1f}{''.join(cells)}  (load average {os.getloadavg()[0]:.1f}; outputs identical: {same})"
        )
        for name in (f"store{n}.zarr", f"one{n}.zarr"):
            shutil.rmtree(root / name, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2500, help="campaign samples (paper: 2500)")
    parser.add_argument(
        "--workers", type=int, default=2, help="local Dask worker processes (threads with --modes threads)"
    )
    parser.add_argument(
        "--tile",
        type=int,
        nargs=2,
        default=None,
        metavar=("ROWS", "COLS"),
        help="pixel tile (default: 64 rows × the width)",
    )
    parser.add_argument("--campaign", type=Path, help="keep/reuse the synthetic campaign here")
    parser.add_argument("--calibrate-frames", type=int, nargs="+", help="time calibrate-distributed at these sizes")
    parser.add_argument("--chunk", type=int, default=16, help="frames per calibration task")
    parser.add_argument(
        "--modes",
        nargs="+",
        choices=("processes", "threads"),
        default=["processes", "threads"],
        help="local clusters to time against one process",
    )
    parser.add_argument("--dir", type=Path, default=None, help="work folder (default: a temporary one)")
    args = parser.parse_args()
    print(floors_line())
    if args.calibrate_frames:
        with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
            crossover(Path(tmp), args.calibrate_frames, args.workers, args.chunk, args.modes)
        return
    if args.campaign is not None:
        run(paper_scale_campaign(args.campaign, args.samples), args.workers, args.tile, args.modes)
        return
    with tempfile.TemporaryDirectory() as tmp:
        run(paper_scale_campaign(Path(tmp) / "bench.zarr", args.samples), args.workers, args.tile, args.modes)


if __name__ == "__main__":
    main()
