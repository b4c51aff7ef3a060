"""Per-frame demosaic and reflectance time for full-size frames, against plain NumPy references.

Run: ``python benchmarks/bench_demosaic_calibrate.py [--quick]``. Prints milliseconds per frame and
the ratios to the references measured in the same process (loops over mosaic positions; the
eq. 11 formula written out plainly). Reflectance is timed two ways: the one-shot
``reflectance(...)`` function (validates and prepares the white every call) and the per-frame path
of a prepared :class:`~hyperdrive.calibration.reflectance.ReflectanceOperator` (white reused, output
buffer reused, as a calibration run does while the spectrum is unchanged), for float32 and uint16
cubes. Target: ≥ 100 frames/s for native VNIR + SWIR reflectance.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from hyperdrive.calibration.reflectance import ReflectanceOperator, reflectance
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.mosaic import demosaic, demosaic_reference


def _time(fn: Callable[[], Any], repeat: int) -> float:
    fn()
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - t0) / repeat)
    return best * 1e3


def plain_reflectance(
    raw: np.ndarray, dark: np.ndarray, white: np.ndarray, d: float, t: float, t0: float
) -> np.ndarray:
    """Reference: eq. 11 as written."""
    scale = t0 / t
    return ((raw / d) * scale - (dark / d) * scale) / (white - dark / d)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args()
    repeat = 5 if args.quick else 30
    rng = np.random.default_rng(0)
    total_fast = total_op = total_ref = 0.0
    print(f"{'step':34s} {'hyperdrive ms':>14s} {'reference ms':>13s} {'speed-up':>9s}")
    for name in ("vnir", "swir"):
        cam = load_camera(name)
        frame = rng.integers(0, cam.saturation_count, (cam.sensor_rows, cam.sensor_cols)).astype(np.uint16)
        fast = _time(partial(demosaic, frame, cam), repeat)
        ref = _time(partial(demosaic_reference, frame, cam), repeat)
        assert np.array_equal(demosaic(frame, cam), demosaic_reference(frame, cam))
        print(
            f"demosaic {name} {cam.sensor_rows}×{cam.sensor_cols} uint16       {fast:14.2f} {ref:13.2f} {ref / fast:8.1f}×"
        )
        cube = demosaic(frame, cam)
        dark = np.full(cube.shape, 0.02 * cam.saturation_count, np.float32)
        white = rng.uniform(0.5, 0.9, cube.shape).astype(np.float32)
        d = float(cam.saturation_count)

        lib = partial(
            reflectance, cube, dark, white, saturation_count=d, integration_time_ms=1.0, base_integration_time_ms=1.0
        )
        fast_r = _time(lib, repeat)
        ref_r = _time(partial(plain_reflectance, cube, dark, white, d, 1.0, 1.0), repeat)
        op = ReflectanceOperator(dark, white, saturation_count=d, base_integration_time_ms=1.0)
        out = np.empty(cube.shape, np.float32)
        cube16 = cube.astype(np.uint16)
        op_r = _time(partial(op, cube, integration_time_ms=1.0, out=out), repeat)
        op16_r = _time(partial(op, cube16, integration_time_ms=1.0, out=out), repeat)
        np.testing.assert_allclose(
            op(cube, integration_time_ms=1.0), plain_reflectance(cube, dark, white, d, 1, 1), rtol=1e-5, atol=1e-6
        )
        print(f"reflectance {name} {cube.shape} one-shot  {fast_r:14.2f} {ref_r:13.2f} {ref_r / fast_r:8.1f}×")
        print(f"reflectance {name} prepared, float32     {op_r:14.2f} {ref_r:13.2f} {ref_r / op_r:8.1f}×")
        print(f"reflectance {name} prepared, uint16      {op16_r:14.2f} {ref_r:13.2f} {ref_r / op16_r:8.1f}×")
        total_fast += fast_r
        total_op += op_r
        total_ref += ref_r
        both = fast + op_r
        print(
            f"demosaic + prepared reflectance {name}    {both:14.2f} {ref + ref_r:13.2f} {(ref + ref_r) / both:8.1f}×"
        )
    print(
        f"native VNIR+SWIR reflectance: prepared {1e3 / total_op:.0f} frames/s, one-shot {1e3 / total_fast:.0f} "
        f"frames/s (plain formula: {1e3 / total_ref:.0f} frames/s); load average {os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()
