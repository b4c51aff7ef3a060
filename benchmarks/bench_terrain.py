"""Benchmark: registration of one full-size frame, and NDVI + Otsu + soil index on the registered cube.

Targets on 2 cores: registration ≤ 100 ms per frame (the 10 Hz camera rate); indices + Otsu ≤ 10 ms
(paper: 30 ms on a CPU for the indices). Baselines run in the same process:

* registration: per-band ``cv2.warpPerspective`` of all 33 bands into the full RGB frame, then the
  common-area crop (what a straightforward script does per frame); the memory floor is a plain
  ``np.copyto`` of a cube of the output's size (222 MB at full scale), and the Registrar's
  warp methods, thread counts and ``output_scale=0.5`` are timed side by side;
* indices: plain NumPy on a C-contiguous (band-interleaved) cube and ``skimage.filters.threshold_otsu``.

Usage: ``python benchmarks/bench_terrain.py [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import cv2
import numpy as np
from skimage.filters import threshold_otsu

from hyperdrive.registration import Registrar
from hyperdrive.registration.homography import load_homographies
from hyperdrive.terrain import normalized_difference, otsu_threshold
from hyperdrive.terrain.indices import ndvi

RGB_SHAPE = (2052, 2464)


def best_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--threads", type=int, default=2, help="OpenCV's own threads (the target machine has 2 cores)")
    args = ap.parse_args()
    repeats = 3 if args.quick else 10
    cv2.setNumThreads(args.threads)
    rng = np.random.default_rng(0)
    vnir = rng.random((215, 407, 24), dtype=np.float32)
    swir = rng.random((168, 211, 9), dtype=np.float32)
    h_v, h_s = load_homographies()

    t0 = time.perf_counter()
    reg = Registrar(vnir.shape, swir.shape, RGB_SHAPE)
    setup_ms = 1e3 * (time.perf_counter() - t0)
    r0, r1, c0, c1 = reg.box

    def baseline_register() -> np.ndarray:
        size = (RGB_SHAPE[1], RGB_SHAPE[0])
        bands = [cv2.warpPerspective(np.ascontiguousarray(vnir[..., k]), h_v, size) for k in range(24)]
        bands += [cv2.warpPerspective(np.ascontiguousarray(swir[..., k]), h_s, size) for k in range(9)]
        return np.stack(bands, axis=2)[r0:r1, c0:c1]

    def floor(shape: tuple[int, int, int]) -> float:
        dst = np.empty((shape[2], shape[0], shape[1]), np.float32)
        src = np.ones_like(dst)
        return best_ms(lambda: np.copyto(dst, src), repeats)

    print(f"load average {os.getloadavg()[0]:.1f} (2-core machine shared with other jobs)")
    print(f"registered cube {reg.output_shape}, box {reg.box}; Registrar set-up (once) {setup_ms:.0f} ms")
    t_floor = floor(reg.output_shape)
    buffer = reg(vnir, swir).cube
    t_reg = best_ms(lambda: reg(vnir, swir, out=buffer), repeats)
    t_alloc = best_ms(lambda: reg(vnir, swir), repeats)
    print(f"  memory floor (np.copyto of {reg.output_shape} float32): {t_floor:.1f} ms")
    print(f"  Registrar default ({reg.method}, {reg._engine.threads} threads, output reused): {t_reg:.1f} ms "
          f"= {t_reg / t_floor:.1f}× the floor; new output cube each call {t_alloc:.1f} ms")  # fmt: skip
    for method in ("perspective", "float-maps", "fixed-maps"):
        for threads in (1, 2):
            r = Registrar(vnir.shape, swir.shape, RGB_SHAPE, method=method, threads=threads)
            b = r(vnir, swir).cube
            t = best_ms(lambda r=r, b=b: r(vnir, swir, out=b), repeats)
            print(f"    method {method:11s} threads {threads}: {t:6.1f} ms")
    reg_bip = Registrar(vnir.shape, swir.shape, RGB_SHAPE, layout="bip")
    print(f"    layout bip (new C-contiguous cube each call): {best_ms(lambda: reg_bip(vnir, swir), repeats):.1f} ms")
    half = Registrar(vnir.shape, swir.shape, RGB_SHAPE, output_scale=0.5)
    hb = half(vnir, swir).cube
    t_half = best_ms(lambda: half(vnir, swir, out=hb), repeats)
    t_half_floor = floor(half.output_shape)
    print(f"  output_scale=0.5 → {half.output_shape}: {t_half:.1f} ms (floor {t_half_floor:.1f} ms, "
          f"{t_half / t_half_floor:.1f}×)")  # fmt: skip
    t_base = best_ms(baseline_register, max(1, repeats // 3))
    print(f"  baseline per-band warpPerspective into the full frame + crop: {t_base:.1f} ms "
          f"→ Registrar {t_base / t_reg:.0f}× faster (target ≤ 100 ms)")  # fmt: skip

    # a terrain-only loop needs 4 bands (NDVI 669/899 nm, SMC 1299/1122 nm): register just those
    wl_v, wl_s = reg.wavelength_nm[:24], reg.wavelength_nm[24:]
    iv = [int(np.argmin(np.abs(wl_v - x))) for x in (661, 901)]
    js = [int(np.argmin(np.abs(wl_s - x))) for x in (1119, 1300)]
    reg4 = Registrar(
        vnir.shape[:2], swir.shape[:2], RGB_SHAPE, vnir_wavelength_nm=wl_v[iv], swir_wavelength_nm=wl_s[js]
    )
    v4, s4 = vnir[..., iv], swir[..., js]
    buf4 = reg4(v4, s4).cube
    t_reg4 = best_ms(lambda: reg4(v4, s4, out=buf4), repeats)
    print(f"registration of only the 4 index bands: {t_reg4:.1f} ms per frame")

    cube = reg(vnir, swir).cube  # band planes
    cube_bip = np.ascontiguousarray(cube)
    wl = reg.wavelength_nm

    def ours(c: np.ndarray) -> Callable[[], object]:
        def go() -> object:
            nd = ndvi(c, wl)
            t = otsu_threshold(nd)
            smc = normalized_difference(c, wl, 1300.0, 1119.0).map
            return nd > t, smc

        return go

    def baseline() -> object:
        i, j = int(np.argmin(np.abs(wl - 901))), int(np.argmin(np.abs(wl - 661)))
        a, b = cube_bip[..., i], cube_bip[..., j]
        nd = (a - b) / (a + b)
        t = threshold_otsu(nd[np.isfinite(nd)])
        k, m = int(np.argmin(np.abs(wl - 1300))), int(np.argmin(np.abs(wl - 1119)))
        smc = (cube_bip[..., k] - cube_bip[..., m]) / (cube_bip[..., k] + cube_bip[..., m])
        return nd > t, smc

    t_ours = best_ms(ours(cube), repeats)
    t_ours_bip = best_ms(ours(cube_bip), repeats)
    t_np = best_ms(baseline, repeats)
    nd_only = best_ms(lambda: ndvi(cube, wl), repeats)
    otsu_only = best_ms(lambda: otsu_threshold(ndvi(cube, wl)), repeats) - nd_only
    print(f"NDVI + Otsu + SMC on {cube.shape}: hyperdrive (bsq cube) {t_ours:.1f} ms, (bip cube) {t_ours_bip:.1f} ms; "
          f"NumPy + skimage baseline (bip) {t_np:.1f} ms → {t_np / t_ours:.1f}× (target ≤ 10 ms, paper 30 ms)")  # fmt: skip
    print(f"  of which NDVI {nd_only:.1f} ms, Otsu ≈ {otsu_only:.1f} ms")


if __name__ == "__main__":
    main()
