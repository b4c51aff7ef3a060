"""Worker pools made in a parent process keep working in a child forked after they started."""

from __future__ import annotations

import multiprocessing
import os
import sys

import numpy as np
import pytest

from hyperdrive.registration import Registrar
from hyperdrive.terrain import segmentation

pytestmark = pytest.mark.skipif(
    sys.platform == "win32" or "fork" not in multiprocessing.get_all_start_methods(), reason="needs fork"
)

H_V = np.array([[3.0, 0.05, 4.0], [-0.02, 3.1, 2.0], [1e-5, 0.0, 1.0]])
H_S = np.array([[4.0, 0.0, 1.0], [0.02, 4.0, 0.0], [0.0, 1e-5, 1.0]])


def _work() -> tuple[np.ndarray, float | None]:
    rng = np.random.default_rng(0)
    v = rng.random((30, 40, 24), dtype=np.float32)
    s = rng.random((25, 30, 9), dtype=np.float32)
    reg = _REG[0]
    cube = reg(v, s).cube.copy()
    threshold, _ = segmentation.split_above(np.linspace(-0.5, 0.9, 4000, dtype=np.float32).reshape(40, 100))
    return cube, threshold


_REG: list[Registrar] = []


def _child(conn) -> None:  # type: ignore[no-untyped-def]
    cube, threshold = _work()
    conn.send((float(np.nansum(cube)), threshold))
    conn.close()


def test_registration_and_otsu_pools_work_in_a_forked_child(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(segmentation, "_SPLIT_MIN_VALUES", 2)  # every map on the two-thread pool
    _REG[:] = [Registrar((30, 40), (25, 30), (100, 130), (H_V, H_S), threads=2)]
    cube, threshold = _work()  # the parent starts both pools
    ctx = multiprocessing.get_context("fork")
    here, there = ctx.Pipe()
    proc = ctx.Process(target=_child, args=(there,))
    proc.start()
    try:
        assert here.poll(120), "the forked child hung on a pool inherited without its threads"
        got = here.recv()
    finally:
        proc.join(10)
        if proc.is_alive():
            os.kill(proc.pid, 9)
    assert got == (float(np.nansum(cube)), threshold)
