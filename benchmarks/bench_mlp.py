"""Benchmark: the batched per-pixel MLP against the paper's scikit-learn models, in one process.

1. Training speed per pixel: scikit-learn ``MLPRegressor(hidden_layer_sizes=(24, 10, 10),
   activation="relu", solver="adam")`` fitted pixel by pixel (a sample of pixels) against
   :func:`hyperdrive.calibration.models.mlp_train.train_tile` on one tile with both engines (the
   fused CPU "lanes" kernels, the default on the CPU, and the batched torch ops used on a GPU), on
   the same data, the same mini-batch size and the same number of epochs, early stopping off for
   all. (Ours also evaluates the SAM term of the loss, which scikit-learn does not.) Target: ≥ 20×
   faster per pixel.
2. Inference time for one white reference of a full-size VNIR (215×407×24) and SWIR (168×211×9)
   model: :meth:`MLPWhiteModel.predict_features` against scikit-learn predicting pixel by pixel (timed
   on a sample of pixels and scaled to the full image). Target: ≤ 60 ms for VNIR (paper: 5.34 s).

Run ``python benchmarks/bench_mlp.py`` (a few minutes) or ``--quick`` (well under a minute).
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import time
import warnings

import numpy as np
import torch
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPRegressor

from hyperdrive.calibration.models import mlp_numpy, mlp_train
from hyperdrive.calibration.models.base import Preprocessing
from hyperdrive.calibration.models.mlp import MLPWhiteModel
from hyperdrive.calibration.models.mlp_numpy import TorchCompatibleGenerator

SENSORS = {"VNIR": (215, 407, 24), "SWIR": (168, 211, 9)}
HIDDEN = (24, 10, 10)
BATCH = 200


def _data(n_samples: int, n_pixels: int, bands: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Shared inputs (n, bands) and per-pixel targets (pixels, bands, n), a smooth non-linear map."""
    rng = np.random.default_rng(seed)
    level = rng.uniform(0.2, 1.0, n_samples)
    x = level[:, None] * np.linspace(0.5, 1.0, bands)[None] * (1 + 0.02 * rng.standard_normal((n_samples, bands)))
    gamma = rng.uniform(0.5, 2.5, n_pixels)
    gain = rng.uniform(0.5, 1.0, (n_pixels, bands))
    y = gain[:, :, None] * level[None, None, :] ** gamma[:, None, None]
    x = (x - x.mean(axis=0)) / x.std(axis=0)
    return x.astype(np.float32), y.astype(np.float32)


def _training_flop_per_sample(bands: int) -> int:
    """Multiply-adds ×2 of one training sample of one pixel: forward, weight gradients, and input
    gradients of every layer but the first (scikit-learn computes the same products)."""
    sizes = (bands, *HIDDEN, bands)
    macs = [i * o for i, o in itertools.pairwise(sizes)]
    return 2 * (2 * sum(macs) + sum(macs[1:]))


def _sgemm_rate(size: int = 2048) -> float:
    """Measured float32 GEMM rate [GFLOP/s] with torch's default threads: the machine's practical peak."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    start = time.perf_counter()
    for _ in range(5):
        a @ b
    return 5 * 2 * size**3 / (time.perf_counter() - start) / 1e9


def _sklearn_per_pixel(x: np.ndarray, y: np.ndarray, *, epochs: int, pixels: range) -> float:
    """Seconds per pixel for scikit-learn's MLPRegressor, exactly ``epochs`` epochs per pixel."""
    start = time.perf_counter()
    for p in pixels:
        reg = MLPRegressor(
            hidden_layer_sizes=HIDDEN,
            activation="relu",
            solver="adam",
            batch_size=BATCH,
            max_iter=epochs,
            n_iter_no_change=epochs + 1,  # never stop early: exactly `epochs` epochs
            early_stopping=False,
            shuffle=True,
            random_state=p,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            reg.fit(x, y[p].T)
        assert reg.n_iter_ == epochs
    return (time.perf_counter() - start) / len(pixels)


def _hyperdrive_per_pixel(x: np.ndarray, y: np.ndarray, *, epochs: int, engine: str, device: str = "cpu") -> float:
    """Seconds per pixel for :func:`mlp_train.train_tile` on all pixels of ``y``, threads as ``MLPWhiteModel.fit``."""
    threads = torch.get_num_threads()
    on_cpu = device == "cpu"
    torch.set_num_threads(1 if on_cpu else threads)  # CPU: single-threaded ops, one chunk or group share per worker
    start = time.perf_counter()
    fit = mlp_train.train_tile(
        torch.from_numpy(x).to(device),
        torch.from_numpy(y).to(device),
        None,
        None,
        hidden=HIDDEN,
        alpha=0.1,
        lr=1e-3,
        max_epochs=epochs,
        patience=10,
        min_delta=1e-4,
        batch_size=BATCH,
        generator=TorchCompatibleGenerator(0),
        early_stopping=False,
        workers=threads if on_cpu else 1,
        engine=engine,
    )
    if not on_cpu:
        torch.cuda.synchronize()
    elapsed = time.perf_counter() - start
    torch.set_num_threads(threads)
    assert int(fit.epochs.min()) == epochs
    return elapsed / y.shape[0]


def bench_training(*, n_samples: int, epochs: int, tile_pixels: int, sklearn_pixels: int, rounds: int) -> float:
    """Per-pixel training time of scikit-learn and both engines, in interleaved rounds (best of each).

    The machine's speed drifts between runs, so each round times all three back to back; the ratio
    reported is of the per-round bests. The torch engine runs on a quarter of the tile (its time per
    pixel does not depend on the tile size beyond one 32-pixel chunk per thread).
    """
    x, y = _data(n_samples, tile_pixels, 24, seed=0)
    _hyperdrive_per_pixel(x, y[:32], epochs=1, engine="lanes")  # compile or load the kernels
    sk, lanes, torch_engine = [], [], []
    for r in range(rounds):
        sk.append(_sklearn_per_pixel(x, y, epochs=epochs, pixels=range(r * sklearn_pixels, (r + 1) * sklearn_pixels)))
        lanes.append(_hyperdrive_per_pixel(x, y, epochs=epochs, engine="lanes"))
        torch_engine.append(_hyperdrive_per_pixel(x, y[: max(64, tile_pixels // 4)], epochs=epochs, engine="torch"))
    best_sk, best_lanes, best_torch = min(sk), min(lanes), min(torch_engine)
    ratio = best_sk / best_lanes
    flop = _training_flop_per_sample(24) * n_samples * epochs  # per pixel

    def row(name: str, times: list[float], note: str) -> str:
        each = " ".join(f"{t * 1e3:.2f}" for t in times)
        return f"  {name:27s}{min(times) * 1e3:9.3f} ms/pixel  (rounds: {each}; {note})"

    print(
        f"training, {n_samples} samples × {epochs} epochs, batch {BATCH}, {rounds} interleaved rounds:\n"
        + row("scikit-learn MLPRegressor", sk, f"{sklearn_pixels} pixels per round")
        + "\n"
        + row("hyperdrive, lanes engine", lanes, f"{tile_pixels} pixels, the CPU default")
        + "\n"
        + row("hyperdrive, torch engine", torch_engine, f"{max(64, tile_pixels // 4)} pixels, the GPU path")
        + "\n"
        f"  speed-up, lanes            {ratio:9.1f}×   (target ≥ 20×; torch engine {best_sk / best_torch:.1f}×)\n"
        f"  arithmetic rate            scikit-learn {flop / best_sk / 1e9:.1f} GFLOP/s, lanes {flop / best_lanes / 1e9:.1f}, "
        f"torch {flop / best_torch / 1e9:.1f} GFLOP/s; large SGEMM on this machine {_sgemm_rate():.0f} GFLOP/s"
    )
    return ratio


def bench_cuda_training(*, n_samples: int, epochs: int, tile_pixels: int, sklearn_pixels: int, rounds: int) -> float:
    """The torch engine on the GPU (a whole tile per chunk, the data moved there first) against
    scikit-learn and the CPU lanes engine, per pixel, best of interleaved rounds."""
    x, y = _data(n_samples, tile_pixels, 24, seed=0)
    _hyperdrive_per_pixel(x, y[:64], epochs=1, engine="torch", device="cuda")  # CUDA context, kernels
    _hyperdrive_per_pixel(x, y[:32], epochs=1, engine="lanes")
    sk, gpu, lanes = [], [], []
    for r in range(rounds):
        sk.append(_sklearn_per_pixel(x, y, epochs=epochs, pixels=range(r * sklearn_pixels, (r + 1) * sklearn_pixels)))
        gpu.append(_hyperdrive_per_pixel(x, y, epochs=epochs, engine="torch", device="cuda"))
        lanes.append(_hyperdrive_per_pixel(x, y[:2048], epochs=epochs, engine="lanes"))
    print(
        f"training on {torch.cuda.get_device_name()}, {n_samples} samples × {epochs} epochs, batch {BATCH}:\n"
        f"  scikit-learn MLPRegressor  {min(sk) * 1e3:9.3f} ms/pixel  ({sklearn_pixels} pixels per round, CPU)\n"
        f"  torch engine on CUDA       {min(gpu) * 1e3:9.3f} ms/pixel  ({tile_pixels} pixels, one chunk)\n"
        f"  lanes engine on the CPU    {min(lanes) * 1e3:9.3f} ms/pixel  (2048 pixels)\n"
        f"  speed-up, CUDA             {min(sk) / min(gpu):9.1f}×   (lanes on the CPU {min(sk) / min(lanes):.1f}×)"
    )
    return min(sk) / min(gpu)


def _random_model(rows: int, cols: int, bands: int) -> MLPWhiteModel:
    pre = Preprocessing(
        camera="bench",
        spectrometer="bench",
        band_wavelength_nm=np.linspace(500.0, 900.0, bands),
        spectrometer_wavelength_nm=np.linspace(480.0, 920.0, bands),
        mapping_index=np.arange(bands, dtype=np.int64),
        camera_saturation_count=4095.0,
        spectrometer_saturation_count=65535.0,
        camera_base_integration_time_ms=1.0,
        spectrometer_base_integration_time_ms=1.0,
        camera_dark_norm=np.zeros((rows, cols, bands), np.float32),
        spectrometer_dark_norm=np.zeros(bands, np.float32),
    )
    sizes = (bands, *HIDDEN, bands)
    w, b = mlp_numpy.init_params(rows * cols, sizes, generator=TorchCompatibleGenerator(0))
    weights = [t.reshape(rows, cols, *t.shape[1:]) for t in w]
    biases = [t.reshape(rows, cols, -1) for t in b]
    return MLPWhiteModel(pre, weights, biases, np.zeros(bands, np.float32), np.ones(bands, np.float32))


def bench_inference(name: str, *, repeats: int, sklearn_pixels: int) -> float:
    rows, cols, bands = SENSORS[name]
    model = _random_model(rows, cols, bands)
    x = np.random.default_rng(1).uniform(0.1, 1.0, (1, bands)).astype(np.float32)
    model.predict_features(x)  # warm-up (allocator, thread pool)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.predict_features(x)
        times.append(time.perf_counter() - start)
    ours = statistics.median(times)

    xs, ys = _data(64, 1, bands, seed=2)
    regs = []
    for p in range(sklearn_pixels):
        reg = MLPRegressor(hidden_layer_sizes=HIDDEN, activation="relu", solver="adam", max_iter=1, random_state=p)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            regs.append(reg.fit(xs, ys[0].T))
    start = time.perf_counter()
    for reg in regs:
        reg.predict(x)
    sk_full = (time.perf_counter() - start) / sklearn_pixels * rows * cols
    print(
        f"inference, one {name} white reference {rows}×{cols}×{bands} ({rows * cols} pixel models):\n"
        f"  scikit-learn pixel by pixel {sk_full * 1e3:10.1f} ms  (timed on {sklearn_pixels} pixels, scaled)\n"
        f"  hyperdrive predict_features {ours * 1e3:10.1f} ms  (median of {repeats})\n"
        f"  speed-up                    {sk_full / ours:10.1f}×"
    )
    return ours


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sizes (well under a minute)")
    parser.add_argument("--cuda", action="store_true", help="also time training on the GPU (torch engine)")
    parser.add_argument(
        "--tile-pixels",
        type=int,
        default=None,
        help="pixels of the CPU training tile (default 2048, --quick 512; a paper-scale campaign trains "
        "432-pixel tiles, mlp.bounded_tile_pixels)",
    )
    parser.add_argument("--training-only", action="store_true", help="skip the inference benchmark")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} CPUs")
    if args.cuda:
        if not torch.cuda.is_available():
            raise SystemExit("--cuda: torch sees no CUDA device")
        bench_cuda_training(
            n_samples=2000,
            epochs=20,
            tile_pixels=2048 if args.quick else 16384,
            sklearn_pixels=10,
            rounds=1 if args.quick else 3,
        )
    if args.quick:
        bench_training(n_samples=400, epochs=5, tile_pixels=args.tile_pixels or 512, sklearn_pixels=4, rounds=1)
        for name in [] if args.training_only else SENSORS:
            bench_inference(name, repeats=5, sklearn_pixels=200)
    else:
        bench_training(n_samples=2000, epochs=20, tile_pixels=args.tile_pixels or 2048, sklearn_pixels=10, rounds=3)
        for name in [] if args.training_only else SENSORS:
            bench_inference(name, repeats=20, sklearn_pixels=1000)


if __name__ == "__main__":
    main()
