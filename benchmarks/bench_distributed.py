"""Dask scale-out benchmark: the per-pixel MLR fit in one process vs on a local Dask cluster.

Both fits run on the same synthetic full-size VNIR campaign (215×407×24, default 2500 samples as
the paper's, written once by ``bench_white_models.paper_scale_campaign``), one after the other in
this process, and the printout gives both wall times, their ratio and whether the weights are
identical (they must be: the distributed fit is a tile-wise split of the same exact statistics).

Usage: ``python benchmarks/bench_distributed.py [--samples N] [--workers 2] [--campaign PATH]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_white_models import paper_scale_campaign
from hyperdrive.calibration.models import train_white_model
from hyperdrive.pipeline.distributed.run import fit_mlr_distributed


def run(path: Path, workers: int, tile_rows: int, tile_cols: int) -> None:
    t = time.perf_counter()
    single = train_white_model(path, "mlr", show_progress=False)
    t_single = time.perf_counter() - t
    t = time.perf_counter()
    dist = fit_mlr_distributed(path, workers=workers, tile_rows=tile_rows, tile_cols=tile_cols)
    t_dist = time.perf_counter() - t
    same = bool(np.array_equal(single.weights, dist.weights))
    print(f"{'MLR fit':32} {'wall [s]':>9} {'speed-up':>9}")
    print(f"{'one process (baseline)':32} {t_single:9.1f} {'1.00×':>9}")
    print(f"{f'Dask LocalCluster, {workers} workers':32} {t_dist:9.1f} {t_single / t_dist:8.2f}×")
    print(f"tiles {tile_rows}×{tile_cols} px; weights identical to the single-process fit: {same}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2500, help="campaign samples (paper: 2500)")
    parser.add_argument("--workers", type=int, default=2, help="local Dask worker processes")
    parser.add_argument("--tile", type=int, nargs=2, default=(64, 128), metavar=("ROWS", "COLS"), help="pixel tile")
    parser.add_argument("--campaign", type=Path, help="keep/reuse the synthetic campaign here")
    args = parser.parse_args()
    if args.campaign is not None:
        run(paper_scale_campaign(args.campaign, args.samples), args.workers, *args.tile)
        return
    with tempfile.TemporaryDirectory() as tmp:
        run(paper_scale_campaign(Path(tmp) / "bench.zarr", args.samples), args.workers, *args.tile)


if __name__ == "__main__":
    main()
