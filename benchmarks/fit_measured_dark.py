"""Fit the simulator's SWIR dark settings to the measured dark frame and print them.

The source of the dark numbers in :data:`hyperdrive.simulation.camera_physics.SWIR_PHYSICS`.
Model of one pixel at 5 ms (the measured frame)::

    x = bias + σ_b·N + i + √(i / e⁻ per count)·N + read·N,   i = 5 ms · current

with ``current`` log-normal for normal pixels, log-normal (brighter) for a hot share, and the
defect pixels that read above the saturation value (7100–7600 counts) placed there. The fit
matches the histogram quantiles p0.01–p99.9, the README's hot / >1000 / >7100 shares, the mean
and the std (common random numbers, Nelder–Mead). The shifted log-normal core is what separates
bias from current: the dark current is ≥ 0 and multiplicative, the bias and noise symmetric.

Usage::

    python benchmarks/fit_measured_dark.py [path/to/swir_dark_5ms_25C.raw]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from hyperdrive.sensors.camera import load_camera
from hyperdrive.simulation.camera_physics import SWIR_PHYSICS
from hyperdrive.simulation.sensors import DEFAULT_FULL_WELL_E

DEFAULT = Path(__file__).resolve().parents[1].parent / "shared/sensors/hyper_drive/measured/swir_dark_5ms_25C.raw"
EXPOSURE_MS, SATURATION_VALUE = 5.0, 7100.0
QUANTILES = np.array([0.01, 0.1, 1, 5, 10, 25, 50, 75, 90, 95, 99, 99.9])


def statistics(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quantiles, shares above 1.5×median / 1000 / 7100 (×1e4, ×1e4, ×1e5), mean, std."""
    med = np.median(x)
    shares = [np.mean(x > 1.5 * med) * 1e4, np.mean(x > 1000) * 1e4, np.mean(x > SATURATION_VALUE) * 1e5]
    return np.concatenate([np.percentile(x, QUANTILES), shares, [x.mean(), x.std()]])


def main(path: Path) -> None:
    measured = np.fromfile(path, dtype=np.float32).astype(np.float64)
    target = statistics(measured)
    n = measured.size
    rng = np.random.default_rng(0)
    z = rng.standard_normal((5, n))
    u, u2 = rng.random(n), rng.random(n)
    epc = DEFAULT_FULL_WELL_E / load_camera("swir").saturation_count
    read = SWIR_PHYSICS.read_noise_counts
    p_defect = float(np.mean(measured > SATURATION_VALUE))

    def model(p: NDArray[np.float64]) -> NDArray[np.float64]:
        bias, sigma_b, median, sigma, log_hot, log_factor, sigma_hot = p
        i = np.where(u < np.exp(log_hot), median * np.exp(log_factor + sigma_hot * z[2]), median * np.exp(sigma * z[1]))
        i = np.where(u > 1 - p_defect, SATURATION_VALUE - bias + 500 * u2, i)
        return np.rint(bias + sigma_b * z[0] + i + np.sqrt(i / epc) * z[3] + read * z[4])

    def loss(p: NDArray[np.float64]) -> float:
        s = statistics(model(p))
        core = (s[:10] - target[:10]) / 3.0
        tail = np.log(s[10:12] / target[10:12]) / 0.03
        shares = np.log(np.maximum(s[12:15], 1e-3) / target[12:15]) / 0.05
        return float(
            np.sum(core**2) + np.sum(tail**2) + np.sum(shares**2) + ((s[15] - target[15]) / 2.0) ** 2
            + (np.log(s[16] / target[16]) / 0.03) ** 2
        )  # fmt: skip

    starts = ([527, 10, 83, 0.32, -4.3, 1.58, 0.95], [527, 10, 83, 0.32, np.log(0.012), 1.4, 0.8])
    fits = [optimize.minimize(loss, s, method="Nelder-Mead", options={"maxiter": 4000}) for s in starts]
    best = min(fits, key=lambda r: r.fun)
    bias, sigma_b, median, sigma, log_hot, log_factor, sigma_hot = best.x
    print(f"measured: mean {target[15]:.1f} counts, statistics {np.round(target, 1)}")
    print(f"fitted:   statistics {np.round(statistics(model(best.x)), 1)} (loss {best.fun:.1f})")
    print(f"bias_counts={bias:.1f} bias_sigma_counts={sigma_b:.1f} (bias share {bias / target[15]:.3f})")
    print(f"dark_current_counts_per_ms={median / EXPOSURE_MS:.2f} dark_current_sigma_log={sigma:.3f}")
    print(f"hot_pixel_fraction={np.exp(log_hot):.4f} hot_pixel_factor={np.exp(log_factor):.2f} "
          f"hot_pixel_sigma_log={sigma_hot:.2f} defect_pixel_fraction={p_defect:.2e}")  # fmt: skip


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT)
