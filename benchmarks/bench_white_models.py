"""White-reference inference and MLR training benchmarks (paper Table III "Inference", issue targets).

Prints, for full-size VNIR (215×407×24) and SWIR (168×211×9) models:

* white-reference inference time of ``mlr`` and ``lowrank`` (synthetic parameters; inference cost
  does not depend on their values) against the paper's approach — one scikit-learn
  ``LinearRegression`` per pixel predicting pixel by pixel — timed on a sample of pixels and scaled
  to the full image, all in this process;
* MLR training time and peak traced memory on a synthetic VNIR campaign written to a temporary
  zarr store, streamed (default 160 samples; ``--quick`` 32; ``--paper`` 2500 ≈ 10 GB on disk).

Usage: ``python benchmarks/bench_white_models.py [--quick | --paper] [--campaign PATH] [--no-inference]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from hyperdrive.calibration.models import Preprocessing, train_white_model
from hyperdrive.calibration.models.lowrank import LowRankWhiteModel
from hyperdrive.calibration.models.mlr import MLRWhiteModel
from hyperdrive.io.campaign import CampaignWriter, open_campaign

SENSORS = {"VNIR": (215, 407, 24, 256), "SWIR": (168, 211, 9, 128)}


def _preprocessing(rows: int, cols: int, bands: int, n_pixels: int) -> Preprocessing:
    spec_nm = np.linspace(400.0, 1100.0, n_pixels)
    band_nm = np.linspace(450.0, 1050.0, bands)
    return Preprocessing(
        camera="bench",
        spectrometer="bench",
        band_wavelength_nm=band_nm,
        spectrometer_wavelength_nm=spec_nm,
        mapping_index=np.argmin(np.abs(spec_nm[None] - band_nm[:, None]), axis=1),
        camera_saturation_count=4095.0,
        spectrometer_saturation_count=65535.0,
        camera_base_integration_time_ms=0.5,
        spectrometer_base_integration_time_ms=0.5,
        camera_dark_norm=np.full((rows, cols, bands), 0.01, dtype=np.float32),
        spectrometer_dark_norm=np.full(n_pixels, 0.005, dtype=np.float32),
    )


def _median_time(func, repeats: int) -> float:
    func()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        func()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def bench_inference(repeats: int, sample_pixels: int) -> None:
    from sklearn.linear_model import LinearRegression

    rng = np.random.default_rng(0)
    print(f"{'sensor':6} {'method':22} {'per white [ms]':>15} {'vs sklearn':>11} {'size/pixel [B]':>15}")
    for name, (rows, cols, bands, n_px) in SENSORS.items():
        pre = _preprocessing(rows, cols, bands, n_px)
        n_out = rows * cols * bands
        spectrum = rng.uniform(1000, 40000, n_px)
        mlr = MLRWhiteModel(pre, rng.standard_normal((bands + 1, n_out), dtype=np.float32))
        rank = 8
        low = LowRankWhiteModel(
            pre,
            rng.standard_normal((rank + 1, n_out), dtype=np.float32),
            rng.standard_normal((bands, rank), dtype=np.float32),
            np.zeros(rank, dtype=np.float32),
        )
        # the paper's approach: one scikit-learn model per pixel, predicting pixel by pixel
        x = rng.uniform(0, 1, (40, bands))
        models = [LinearRegression().fit(x, rng.uniform(0, 1, (40, bands))) for _ in range(sample_pixels)]
        feat = pre.features(spectrum[None], [0.5])

        def sklearn_all(models: list = models, feat: np.ndarray = feat) -> None:
            for m in models:
                m.predict(feat)

        t_sk = _median_time(sklearn_all, 3) / sample_pixels * rows * cols
        t_mlr = _median_time(lambda m=mlr, s=spectrum: m.predict(s, 0.5), repeats)
        t_low = _median_time(lambda m=low, s=spectrum: m.predict(s, 0.5), repeats)
        print(f"{name:6} {'sklearn per pixel':22} {1e3 * t_sk:15.1f} {'1.0×':>11} {'':>15}")
        print(f"{name:6} {'mlr':22} {1e3 * t_mlr:15.2f} {t_sk / t_mlr:10.0f}× {mlr.size_bytes_per_pixel():15.0f}")
        print(
            f"{name:6} {f'lowrank (rank {rank})':22} {1e3 * t_low:15.2f} {t_sk / t_low:10.0f}× {low.size_bytes_per_pixel():15.0f}"
        )


def _write_campaign(path: Path, n_samples: int, rows: int, cols: int, bands: int, n_px: int) -> None:
    rng = np.random.default_rng(1)
    band_nm = np.linspace(450.0, 1050.0, bands)
    spec_nm = np.linspace(400.0, 1100.0, n_px)
    gain = rng.uniform(0.5, 1.0, (rows, cols, bands)).astype(np.float32)
    dark = rng.uniform(20, 40, (rows, cols, bands)).astype(np.float32)
    writer = CampaignWriter(
        path,
        camera_dark_counts=np.round(dark)[None].astype(np.uint16),
        spectrometer_dark_counts=np.full((1, n_px), 400.0),
        band_wavelength_nm=band_nm,
        spectrometer_wavelength_nm=spec_nm,
        attrs={
            "camera": "bench",
            "spectrometer": "bench",
            "camera_saturation_count": 4095.0,
            "spectrometer_saturation_count": 65535.0,
        },
    )
    mapping = np.argmin(np.abs(spec_nm[None] - band_nm[:, None]), axis=1)
    for start in range(0, n_samples, 16):
        n = min(16, n_samples - start)
        spec = rng.uniform(5000, 50000, (n, 1)) * rng.uniform(0.8, 1.2, (n, n_px)) + 400
        signal = (spec[:, mapping] - 400) / 65535 * 3000
        white = gain[None] * signal[:, None, None, :].astype(np.float32) + dark[None]
        white += rng.standard_normal(white.shape, dtype=np.float32) * 2
        writer.append(
            camera_counts=np.clip(white, 0, 4095).astype(np.uint16),
            spectrometer_counts=spec,
            camera_integration_time_ms=0.5,
            spectrometer_integration_time_ms=0.5,
            time_ns=1_700_000_000 * 10**9 + (start + np.arange(n)) * 300 * 10**9,
        )
    writer.close()


def paper_scale_campaign(path: Path, n_samples: int) -> Path:
    """Write (or reuse, when ``path`` already holds one) a synthetic full-size VNIR campaign."""
    rows, cols, bands, n_px = SENSORS["VNIR"]
    if path.exists():
        campaign = open_campaign(path)
        print(f"\nreusing {path}: {campaign.n_samples} samples × {'×'.join(map(str, campaign.cube_shape))}")
        return path
    t = time.perf_counter()
    _write_campaign(path, n_samples, rows, cols, bands, n_px)
    print(
        f"\nsynthetic VNIR campaign: {n_samples} samples × {rows}×{cols}×{bands} uint16 "
        f"({n_samples * rows * cols * bands * 2 / 1e9:.2f} GB raw) written in {time.perf_counter() - t:.1f} s"
    )
    return path


def bench_training(path: Path) -> None:
    campaign = open_campaign(path)
    n_samples = campaign.n_samples
    for augment in (False, True):
        tracemalloc.start()
        t = time.perf_counter()
        model = train_white_model(campaign, "mlr", augment=augment, show_progress=False)
        elapsed = time.perf_counter() - t
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        rows_fit = model.metrics["n_train_rows"]
        print(
            f"MLR fit (augment={augment!s:5}, {n_samples} samples, {rows_fit} training rows): {elapsed:6.1f} s, "
            f"peak traced memory {peak / 2**30:.2f} GiB; "
            f"scaled to 2500 samples: ≈{elapsed * 2500 / n_samples:.0f} s"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="small run (32 training samples)")
    size.add_argument("--paper", action="store_true", help="paper-scale campaign (2500 samples, ~10 GB disk)")
    parser.add_argument(
        "--campaign", type=Path, help="keep the synthetic campaign here (reused when it exists) instead of a temp dir"
    )
    parser.add_argument("--no-inference", action="store_true", help="training benchmark only")
    args = parser.parse_args()
    n_samples = 32 if args.quick else 2500 if args.paper else 160
    if not args.no_inference:
        bench_inference(repeats=5 if args.quick else 20, sample_pixels=100 if args.quick else 400)
    if args.campaign is not None:
        bench_training(paper_scale_campaign(args.campaign, n_samples))
        return
    with tempfile.TemporaryDirectory() as tmp:
        bench_training(paper_scale_campaign(Path(tmp) / "bench.zarr", n_samples))


if __name__ == "__main__":
    main()
