"""This machine's floors, printed beside every benchmark so a result reads as "× of floor" anywhere.

``python benchmarks/_floors.py`` prints them alone.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["copy_bandwidth_gbs", "floors_line", "read_bandwidth_gbs", "sgemm_gflops", "write_bandwidth_gbs"]


def _best(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def copy_bandwidth_gbs(n_bytes: int = 256 * 2**20, repeats: int = 5) -> float:
    """Large array copy, counted as bytes read + bytes written [GB/s]."""
    src = np.ones(n_bytes // 4, dtype=np.float32)
    dst = np.empty_like(src)
    return 2 * n_bytes / _best(lambda: np.copyto(dst, src), repeats) / 1e9


def write_bandwidth_gbs(n_bytes: int = 256 * 2**20, repeats: int = 5) -> float:
    """Large array fill (bytes written) [GB/s]."""
    dst = np.empty(n_bytes // 4, dtype=np.float32)
    return n_bytes / _best(lambda: dst.fill(1.0), repeats) / 1e9


def read_bandwidth_gbs(n_bytes: int = 256 * 2**20, repeats: int = 5) -> float:
    """Large array sum (bytes read) [GB/s]."""
    src = np.ones(n_bytes // 4, dtype=np.float32)
    return n_bytes / _best(lambda: src.sum(), repeats) / 1e9


def sgemm_gflops(size: int = 2048, repeats: int = 3) -> float:
    """Large float32 matrix product [GFLOP/s]."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((size, size), dtype=np.float32)
    b = rng.standard_normal((size, size), dtype=np.float32)
    return 2 * size**3 / _best(lambda: a @ b, repeats) / 1e9


def floors_line() -> str:
    """One line with this machine's floors, for the head of a benchmark's output."""
    return (
        f"floors on this machine: copy {copy_bandwidth_gbs():.0f} GB/s, write {write_bandwidth_gbs():.0f} GB/s, "
        f"read {read_bandwidth_gbs():.0f} GB/s, SGEMM {sgemm_gflops():.0f} GFLOP/s"
    )


if __name__ == "__main__":
    print(floors_line())
