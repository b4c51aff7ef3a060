"""Per-frame kernels against what a user would write with NumPy / OpenCV / scikit-image (issue 14).

Every line times hyperdrive and its baseline in the same process, interleaved (best of several
rounds, so a loaded machine slows both alike), checks that both give the same output, and prints
the ratio next to the target. The machine's floors (copy bandwidth, SGEMM) head the output.

* reflectance, native VNIR + SWIR cubes (215×407×24 + 168×211×9, float32 and uint16 counts):
  prepared :class:`~hyperdrive.calibration.reflectance.ReflectanceOperator` (gain cached, output
  reused) against NumPy with a precomputed gain, ``(raw − dark)·g`` then saturated counts set to
  NaN (target ≥ 1.5×, ≤ 2 ms for both cameras); one-shot :func:`reflectance` against NumPy eq. 11,
  ``(raw/D − dark/D) / (white − dark/D)`` with saturated counts NaN (target ≥ 1.2×);
* demosaic of a full VNIR (and SWIR) frame, float32 and uint16, against one strided slice per band
  (target ≥ 1.5×, ≤ 1.5 ms per VNIR frame);
* registration into the paper's 1012×1666×33 cube against per-band ``cv2.warpPerspective`` into
  the crop box (target ≥ 3×, ≤ 20 ms);
* NDVI + Otsu + SMC on the registered cube against NumPy + ``skimage.filters.threshold_otsu``
  (target: faster).

``HYPERDRIVE_NUMBA=0`` times the NumPy fallback of the fused kernels instead.

    nice -n 10 python benchmarks/bench_kernels.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from skimage.filters import threshold_otsu

from hyperdrive.sensors.mosaic import demosaic_reference

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _floors import floors_line
from hyperdrive._kernels import numba_enabled
from hyperdrive.calibration.reflectance import ReflectanceOperator, reflectance
from hyperdrive.registration import Registrar
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.mosaic import demosaic
from hyperdrive.terrain import normalized_difference, otsu_threshold
from hyperdrive.terrain.indices import ndvi

RGB_SHAPE = (2052, 2464)


def pair_ms(
    ours: Callable[[], object], base: Callable[[], object], repeat: int, rounds: int
) -> tuple[float, float, float, float]:
    """Best per-call wall and CPU milliseconds of ``ours`` and ``base``, timed in alternating rounds.

    Returns ``(ours wall, base wall, ours CPU, base CPU)``. CPU time (``time.process_time``: all
    threads of this process) leaves out the time other jobs of a loaded machine hold the cores, so
    on a shared machine it is the better measure of the work; wall time is what a quiet machine shows.
    """
    ours()
    base()
    wall = [np.inf, np.inf]
    cpu = [np.inf, np.inf]
    for _ in range(rounds):
        for k, fn in enumerate((ours, base)):
            c0, t0 = time.process_time(), time.perf_counter()
            for _ in range(repeat):
                fn()
            wall[k] = min(wall[k], (time.perf_counter() - t0) / repeat)
            cpu[k] = min(cpu[k], (time.process_time() - c0) / repeat)
    return 1e3 * wall[0], 1e3 * wall[1], 1e3 * cpu[0], 1e3 * cpu[1]


def line(label: str, t: tuple[float, float, float, float], target: str) -> None:
    """One result row: wall ms and ratio, CPU ms and ratio, target."""
    a, b, ca, cb = t
    print(f"  {label:52s} {a:8.2f} {b:8.2f} {b / a:6.2f}×  {ca:8.2f} {cb:8.2f} {cb / ca:6.2f}×   {target}")


def verdict(t: tuple[float, float, float, float], ratio: float, ms: float | None = None) -> str:
    """'met' / 'NOT met' for a ratio (and an absolute limit) judged on CPU time and on wall time."""

    def ok(ours: float, base: float) -> bool:
        return base / ours >= ratio and (ms is None or ours <= ms)

    return f"CPU {'met' if ok(t[2], t[3]) else 'NOT met'}, wall {'met' if ok(t[0], t[1]) else 'NOT met'}"


def _same(a: np.ndarray, b: np.ndarray, *, exact: bool) -> None:
    assert np.array_equal(np.isnan(a), np.isnan(b)), "NaN masks differ"
    if exact:
        np.testing.assert_array_equal(a, b)
    else:
        np.testing.assert_allclose(a, b, rtol=2e-5, atol=1e-6)


def bench_reflectance(rng: np.random.Generator, repeat: int, rounds: int) -> None:
    print("reflectance (hyperdrive vs NumPy, native cubes; prepared at t = 2 t_base, one-shot at t = t_base):")
    tot = {"prep": np.zeros(4), "once": np.zeros(4)}
    for dtype in (np.float32, np.uint16):
        for name in ("vnir", "swir"):
            cam = load_camera(name)
            shape = cam.cube_shape()
            d = float(cam.saturation_count)
            raw = rng.uniform(0.02 * d, 1.02 * d, shape).astype(dtype)  # ~2 % saturated
            dark = np.full(shape, 0.02 * d, np.float32) + rng.uniform(0, 2, shape).astype(np.float32)
            white = rng.uniform(0.5, 0.9, shape).astype(np.float32)
            op = ReflectanceOperator(dark, white, saturation_count=d, base_integration_time_ms=1.0)
            out = np.empty(shape, np.float32)
            g = op.gain(2.0)[0].copy()  # the user's precomputed gain (the same numbers)
            out_np = np.empty(shape, np.float32)

            def prepared(op=op, raw=raw, out=out) -> np.ndarray:  # type: ignore[no-untyped-def]
                return op(raw, integration_time_ms=2.0, out=out)

            def numpy_gain(raw=raw, dark=dark, g=g, out_np=out_np, d=d) -> np.ndarray:  # type: ignore[no-untyped-def]
                np.subtract(raw, dark, out=out_np, dtype=np.float32)
                np.multiply(out_np, g, out=out_np)
                out_np[raw >= d] = np.nan
                return out_np

            _same(prepared().copy(), numpy_gain(), exact=True)
            t = pair_ms(prepared, numpy_gain, repeat, rounds)
            line(f"{name} {np.dtype(dtype).name} prepared vs precomputed gain", t, "≥ 1.5×")
            if dtype is np.float32:
                tot["prep"] += t

            def one_shot(raw=raw, dark=dark, white=white, d=d) -> np.ndarray:  # type: ignore[no-untyped-def]
                return reflectance(
                    raw, dark, white, saturation_count=d, integration_time_ms=1.0, base_integration_time_ms=1.0
                )

            def eq11(raw=raw, dark=dark, white=white, d=d) -> np.ndarray:  # type: ignore[no-untyped-def]
                dn = dark / np.float32(d)
                r = (raw / np.float32(d) - dn) / (white - dn)  # eq. 11 (t = t_base)
                r[raw >= d] = np.nan
                return r

            _same(one_shot(), eq11(), exact=False)
            t = pair_ms(one_shot, eq11, repeat, rounds)
            line(f"{name} {np.dtype(dtype).name} one-shot vs NumPy eq. 11", t, "≥ 1.2×")
            if dtype is np.float32:
                tot["once"] += t
    t = tuple(tot["prep"])
    line("VNIR + SWIR float32 prepared (sum)", t, f"≥ 1.5×, ≤ 2 ms: {verdict(t, 1.5, 2.0)}")
    t = tuple(tot["once"])
    line("VNIR + SWIR float32 one-shot (sum)", t, f"≥ 1.2×: {verdict(t, 1.2)}")


def bench_demosaic(rng: np.random.Generator, repeat: int, rounds: int) -> None:
    print("demosaic (hyperdrive vs NumPy strided slices, full sensor frame):")
    for name in ("vnir", "swir"):
        cam = load_camera(name)
        counts = rng.integers(0, cam.saturation_count, (cam.sensor_rows, cam.sensor_cols))
        for dtype in (np.float32, np.uint16):
            frame = counts.astype(dtype)
            _same(demosaic(frame, cam), demosaic_reference(frame, cam), exact=True)
            t = pair_ms(
                lambda f=frame, c=cam: demosaic(f, c), lambda f=frame, c=cam: demosaic_reference(f, c), repeat, rounds
            )
            goal = f"≥ 1.5×, ≤ 1.5 ms: {verdict(t, 1.5, 1.5)}" if name == "vnir" else "≥ 1.5×"
            line(f"{name} {cam.sensor_rows}×{cam.sensor_cols} {np.dtype(dtype).name}", t, goal)


def bench_registration(rng: np.random.Generator, repeat: int, rounds: int) -> np.ndarray:
    print("registration (hyperdrive Registrar vs per-band cv2.warpPerspective into the crop box):")
    vnir = rng.random((215, 407, 24), dtype=np.float32)
    swir = rng.random((168, 211, 9), dtype=np.float32)
    reg = Registrar(vnir.shape, swir.shape, RGB_SHAPE)
    rows, cols, bands = reg.output_shape
    r0, _, c0, _ = reg.box
    shift = np.array([[1.0, 0.0, -c0], [0.0, 1.0, -r0], [0.0, 0.0, 1.0]])
    hv, hs = shift @ reg.h_vnir, shift @ reg.h_swir
    order = np.argsort(np.r_[load_camera("vnir").wavelength_nm, load_camera("swir").wavelength_nm], kind="stable")
    dest = np.empty(bands, np.intp)
    dest[order] = np.arange(bands)
    planes = np.empty((bands, rows, cols), np.float32)

    def per_band() -> np.ndarray:
        for k in range(24):
            cv2.warpPerspective(np.ascontiguousarray(vnir[..., k]), hv, (cols, rows), dst=planes[dest[k]])
        for k in range(9):
            cv2.warpPerspective(np.ascontiguousarray(swir[..., k]), hs, (cols, rows), dst=planes[dest[24 + k]])
        return planes

    buf = reg(vnir, swir).cube
    ref = np.moveaxis(per_band(), 0, 2)
    diff = float(np.max(np.abs(buf - ref)))
    # the same float32-rounded coordinates against warpPerspective's float64 ones: ≤ 3e-5 px × gradient
    assert diff < 3e-5, diff
    t = pair_ms(lambda: reg(vnir, swir, out=buf), per_band, max(1, repeat // 4), rounds)
    line(f"into {reg.output_shape} ({reg.method}, {reg._engine.threads} threads)", t, f"≥ 3×: {verdict(t, 3.0)}")
    print(f"    (≤ 20 ms wall on a quiet machine: {'met' if t[0] <= 20 else 'NOT met'} here at {t[0]:.1f} ms)")
    print(f"    max |Registrar − per-band warp| = {diff:.2e} (reflectance units, inputs in [0, 1))")
    for method in ("perspective",):
        other = Registrar(vnir.shape, swir.shape, RGB_SHAPE, method=method)
        ob = other(vnir, swir).cube
        t = pair_ms(lambda o=other, ob=ob: o(vnir, swir, out=ob), per_band, max(1, repeat // 4), rounds)
        line(f"  method {method!r} (the earlier default)", t, f"max diff {float(np.max(np.abs(ob - buf))):.1e}")
    return buf


def bench_indices(cube: np.ndarray, repeat: int, rounds: int) -> None:
    print("NDVI + Otsu + SMC (hyperdrive on the registered band-plane cube vs NumPy + scikit-image):")
    wl = Registrar((215, 407), (168, 211), RGB_SHAPE).wavelength_nm
    bip = np.ascontiguousarray(cube)

    def ours() -> object:
        nd = ndvi(cube, wl)
        return nd > otsu_threshold(nd), normalized_difference(cube, wl, 1300.0, 1119.0).map

    i, j = int(np.argmin(np.abs(wl - 901))), int(np.argmin(np.abs(wl - 661)))
    k, m = int(np.argmin(np.abs(wl - 1300))), int(np.argmin(np.abs(wl - 1119)))

    def base(c: np.ndarray) -> Callable[[], object]:
        def go() -> object:
            a, b = c[..., i], c[..., j]
            nd = (a - b) / (a + b)
            t = threshold_otsu(nd[np.isfinite(nd)])
            smc = (c[..., k] - c[..., m]) / (c[..., k] + c[..., m])
            return nd > t, smc

        return go

    t = pair_ms(ours, base(bip), repeat, rounds)
    line(f"{cube.shape}, baseline on a C-contiguous cube", t, f"> 1×: {verdict(t, 1.0)}")
    t = pair_ms(ours, base(cube), repeat, rounds)
    line("  baseline on the same band-plane cube", t, "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--only", choices=["reflectance", "demosaic", "registration", "indices"], default=None)
    args = ap.parse_args()
    repeat, rounds = (5, 3) if args.quick else (20, 7)
    print(floors_line())
    print(
        f"numba kernels: {'on' if numba_enabled() else 'off (NumPy fallback)'}; cv2 threads {cv2.getNumThreads()}; "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    print(f"  {'[ms per call]':52s} {'wall: ours':>10s} {'base':>8s} {'ratio':>7s}  {'CPU: ours':>8s} {'base':>8s} "
          f"{'ratio':>7s}   target")  # fmt: skip
    rng = np.random.default_rng(0)
    if args.only in (None, "reflectance"):
        bench_reflectance(rng, repeat, rounds)
    if args.only in (None, "demosaic"):
        bench_demosaic(rng, repeat, rounds)
    if args.only in (None, "registration", "indices"):
        cube = bench_registration(rng, repeat, rounds)
        if args.only in (None, "indices"):
            bench_indices(cube, repeat, rounds)
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
