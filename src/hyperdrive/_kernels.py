"""Fused single-pass per-frame kernels (numba), each with a pure-NumPy twin that gives the same bits.

numba is optional for these kernels: :func:`kernel` returns the compiled function when numba can
be imported (and ``HYPERDRIVE_NUMBA=0`` is not set), else None, and every caller then runs its
NumPy path, which computes the same float32 operations in the same order (so results are
bit-identical; the tests compare both). Kernels are compiled on first use (and cached on disk by
numba), never at import.

The kernels take 1-D (flattened, C-contiguous) arrays and work element by element in float32
exactly as the NumPy code does: no ``fastmath``, so no reassociation and no fused multiply-add.

Two kernels emit SIMD instructions themselves (``numba.extending.intrinsic``), because numba's
vectorisers leave short per-pixel band loops scalar: the bilinear registration warp
(:mod:`hyperdrive.registration._simd`) and the demosaic of runs of mosaic columns
(:mod:`hyperdrive.sensors._mosaic_simd`). They live in their own modules, named here as
``"module:function"`` and imported on first use only when numba is enabled; their lanes perform
the same IEEE operations as the scalar code, so the same-bits guarantee holds for them too.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["kernel", "numba_enabled"]

_LOCK = threading.Lock()
_COMPILED: dict[str, Callable[..., Any] | None] = {}
_NUMBA: Any = None  # the module, False when absent or disabled, None before the first look


def numba_enabled() -> bool:
    """True when numba can be imported and ``HYPERDRIVE_NUMBA`` is not ``"0"``."""
    global _NUMBA
    if _NUMBA is None:
        if os.environ.get("HYPERDRIVE_NUMBA", "1") == "0":
            _NUMBA = False
        else:
            try:
                import numba
            except ImportError:
                _NUMBA = False
            else:
                _NUMBA = numba
    return _NUMBA is not False


def kernel(name: str) -> Callable[..., Any] | None:
    """The compiled kernel ``name`` (see ``_SOURCES``), or None without numba."""
    if name in _COMPILED:
        return _COMPILED[name]
    with _LOCK:
        if name not in _COMPILED:
            fn = None
            if numba_enabled():
                src = _SOURCES[name]
                if isinstance(src, str):
                    import importlib

                    module, attr = src.split(":")
                    fn = getattr(importlib.import_module(module), attr)
                else:
                    fn = _NUMBA.njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)(src)
            _COMPILED[name] = fn
    return _COMPILED[name]


# ----------------------------------------------------------------------------------------------
# reflectance (eq. 11 in gain form, hyperdrive.calibration.gain)


def _apply_gain(raw: Any, dark: Any, gain: Any, sat: Any, out: Any) -> None:  # pragma: no cover - compiled
    """``out = (float32(raw) − dark) · gain``; NaN where ``float32(raw) ≥ sat`` or the result is not finite."""
    nan = np.float32(np.nan)
    inf = np.float32(np.inf)
    for i in range(raw.size):
        f = np.float32(raw[i])
        v = (f - dark[i]) * gain[i]
        out[i] = v if (f < sat) & (np.abs(v) < inf) else nan


def _reflectance_once(
    raw: Any, dark: Any, white: Any, rho: Any, a: Any, negk: Any, eps: Any, sat: Any, out: Any
) -> None:  # pragma: no cover - compiled
    """The gain ``a / (dark·negk + white)`` (NaN unless eps < den < inf, times ``rho[band]``) fused with the apply."""
    nan = np.float32(np.nan)
    inf = np.float32(np.inf)
    nb = rho.size
    npix = raw.size // nb
    for p in range(npix):
        base = p * nb
        for b in range(nb):
            i = base + b
            dk = dark[i]
            den = dk * negk
            den = den + white[i]
            g = a / den
            g = g if (den > eps) & (den < inf) else nan
            g = g * rho[b]
            f = np.float32(raw[i])
            v = (f - dk) * g
            out[i] = v if (f < sat) & (np.abs(v) < inf) else nan


def _reflectance_once_flat(
    raw: Any, dark: Any, white: Any, a: Any, negk: Any, eps: Any, sat: Any, out: Any
) -> None:  # pragma: no cover - compiled
    """:func:`_reflectance_once` without a white reflectance (ρ = 1 skips the multiplication)."""
    nan = np.float32(np.nan)
    inf = np.float32(np.inf)
    for i in range(raw.size):
        dk = dark[i]
        den = dk * negk
        den = den + white[i]
        g = a / den
        g = g if (den > eps) & (den < inf) else nan
        f = np.float32(raw[i])
        v = (f - dk) * g
        out[i] = v if (f < sat) & (np.abs(v) < inf) else nan


# ----------------------------------------------------------------------------------------------
# demosaic (hyperdrive.sensors.mosaic)


def _gather_cells(
    frame: Any, first: int, row_step: int, col_step: int, offsets: Any, rows: int, cols: int, out: Any
) -> None:  # pragma: no cover - compiled
    """``out[(i·cols + j)·nb + b] = float32(frame[first + i·row_step + j·col_step + offsets[b]])`` (flat arrays).

    The indices are unsigned, so numba emits no negative-index wraparound per value (half the time).
    """
    nb = offsets.size
    o = np.uint64(0)
    one = np.uint64(1)
    for i in range(rows):
        row = np.uint64(first + i * row_step)
        for j in range(cols):
            base = row + np.uint64(j * col_step)
            for b in range(nb):
                out[o] = np.float32(frame[base + np.uint64(offsets[b])])
                o += one


def _gather_cells_bits(
    bits: Any, first: int, row_step: int, col_step: int, offsets: Any, rows: int, cols: int, out: Any, exponent: Any
) -> int:  # pragma: no cover - compiled
    """:func:`_gather_cells` of a float frame's bits into the bits of a float cube of the same width.

    Returns how many copied values are not finite (all ``exponent`` bits set: inf or NaN), so the
    finite check of the gathered values costs no second pass over the frame: each cube row is
    counted by a vectorised pass over its copy while that is still in L1.
    """
    nb = offsets.size
    width = cols * nb
    n = 0
    for i in range(rows):
        row = np.uint64(first + i * row_step)
        o = np.uint64(i * width)
        for j in range(cols):
            base = row + np.uint64(j * col_step)
            for b in range(nb):
                out[o] = bits[base + np.uint64(offsets[b])]
                o += np.uint64(1)
        done = out[i * width : (i + 1) * width]
        for k in range(width):
            n += (done[k] & exponent) == exponent
    return n


def _count_nonfinite_at(bits: Any, index: Any, exponent: Any) -> int:  # pragma: no cover - compiled
    """How many ``bits[index[k]]`` have all ``exponent`` bits set (float bits of inf or NaN)."""
    n = 0
    for k in range(index.size):
        n += (bits[np.uint64(index[k])] & exponent) == exponent
    return n


def _max_magnitude_bits(bits: Any, magnitude_mask: Any) -> Any:  # pragma: no cover - compiled
    """Largest ``bits & magnitude_mask`` of an unsigned-integer view of floats (an integer max: vectorised).

    A float is finite exactly when its magnitude bits are below those of +inf, so one comparison of
    this maximum tells whether a whole array is finite.
    """
    m = bits.dtype.type(0)
    for i in range(bits.size):
        m = max(m, bits[i] & magnitude_mask)
    return m


# ----------------------------------------------------------------------------------------------
# registration source groups (hyperdrive.registration.tiles)


def _split_bands(
    src: Any, nb: int, slot_band: Any, slot_off: Any, slot_ch: Any, out: Any
) -> None:  # pragma: no cover - compiled
    """``out[slot_off[k] + p·slot_ch[k]] = src[p·nb + slot_band[k]]`` for every pixel p and slot k (one pass over src).

    Deinterleaves a band-interleaved cube into band groups stored one after another, each
    band-interleaved itself (a copy: the values are unchanged).
    """
    npix = src.size // nb
    ns = slot_band.size
    for p in range(npix):
        base = p * nb
        for k in range(ns):
            out[slot_off[k] + p * slot_ch[k]] = src[base + slot_band[k]]


# ----------------------------------------------------------------------------------------------
# finite checks (hyperdrive.registration.warp)


def _nonfinite_kinds(bits: Any, magnitude_mask: Any, inf_bits: Any) -> int:  # pragma: no cover - compiled
    """1 if an unsigned view of floats holds +-inf, plus 2 if it holds NaN (one pass, vectorised)."""
    m = bits.dtype.type(0)
    has_inf = False
    for i in range(bits.size):
        v = bits[i] & magnitude_mask
        m = max(m, v)
        has_inf |= v == inf_bits
    return (1 if has_inf else 0) + (2 if m > inf_bits else 0)


#: kernel name → Python source (compiled with numba on first use), or "module:attribute" of a
#: function that module compiles itself (imported on first use, only when numba is enabled)
# ----------------------------------------------------------------------------------------------
# normalized-difference index (hyperdrive.terrain.indices)


def _normalized_difference(a: Any, b: Any, out: Any) -> None:  # pragma: no cover - compiled
    """``out = (a − b) / (a + b)`` in float32 over 2-D planes (any strides); NaN where that is ±inf."""
    nan = np.float32(np.nan)
    inf = np.float32(np.inf)
    rows, cols = out.shape
    for i in range(rows):
        for j in range(cols):
            x = np.float32(a[i, j])
            y = np.float32(b[i, j])
            v = (x - y) / (x + y)
            out[i, j] = nan if np.abs(v) == inf else v


# ----------------------------------------------------------------------------------------------
# Otsu split of an index map (hyperdrive.terrain.segmentation)


def _index_range(v: Any, lo_bound: Any, hi_bound: Any) -> Any:  # pragma: no cover - compiled
    """``(min, max, count)`` of the float32 values with ``lo_bound ≤ v ≤ hi_bound`` (NaN never counts); one pass.

    The minimum and maximum are taken over integer keys of the float bits (sign-magnitude turned
    into two's complement: the keys order as the floats do, ``-0.0`` just below ``+0.0``), with
    selects instead of branches: integer reductions vectorise, float ones do not without fast-math,
    which would also drop the NaN test (5× faster than the float reduction on a 1012×1666 map).
    """
    bits = v.view(np.int32)
    big = np.int32(2147483647)
    small = np.int32(-2147483648)
    kmin = big
    kmax = small
    n = 0
    for i in range(np.uint64(v.size)):
        x = v[i]
        inside = (x >= lo_bound) & (x <= hi_bound)
        b = bits[i]
        key = b ^ ((b >> np.int32(31)) & big)
        kmin = min(kmin, key if inside else big)
        kmax = max(kmax, key if inside else small)
        n += inside
    keys = np.empty(2, dtype=np.int32)
    keys[0] = kmin ^ ((kmin >> np.int32(31)) & big)  # the same map back to the float's bits
    keys[1] = kmax ^ ((kmax >> np.int32(31)) & big)
    lo_hi = keys.view(np.float32)
    if n == 0:
        return np.float32(np.inf), np.float32(-np.inf), n
    return lo_hi[0], lo_hi[1], n


def _index_histogram(
    v: Any, lo_bound: Any, hi_bound: Any, lo: Any, scale: Any, lower: Any, upper: Any, counts: Any
) -> None:  # pragma: no cover - compiled
    """NumPy's histogram of the values in ``[lo_bound, hi_bound]`` into ``counts`` (float32 edges).

    Each bin is guessed from ``(v − lo)·scale`` (float32, within one bin) and corrected against
    the edges (bin k is ``[lower[k], upper[k])``) in NumPy's order: down if below its lower edge,
    then up if at or above the upper edge of that bin. Four partial histograms take every fourth
    value, so runs of equal bins do not chain their increments through memory.
    """
    nbins = counts.size
    top = np.float32(nbins - 1)
    part = np.zeros((4, nbins), dtype=np.int64)
    for i in range(np.uint64(v.size)):
        x = v[i]
        if (x >= lo_bound) & (x <= hi_bound):
            t = min((x - lo) * scale, top)
            k = np.uint64(np.int64(t))  # float → int64 is one instruction, float → uint64 is not
            if x < lower[k]:
                k -= np.uint64(1)
            if x >= upper[k]:
                k += np.uint64(1)
            part[i & np.uint64(3), k] += 1
    for b in range(nbins):
        counts[b] += part[0, b] + part[1, b] + part[2, b] + part[3, b]


_SOURCES: dict[str, Callable[..., Any] | str] = {
    "apply_gain": _apply_gain,
    "reflectance_once": _reflectance_once,
    "reflectance_once_flat": _reflectance_once_flat,
    "gather_cells": _gather_cells,
    "gather_cells_bits": _gather_cells_bits,
    "count_nonfinite_at": _count_nonfinite_at,
    "max_magnitude_bits": _max_magnitude_bits,
    "split_bands": _split_bands,
    # explicit SIMD (numba intrinsics), so a module that imports numba: compiled on first use like the rest
    "warp_bilinear_rows": "hyperdrive.registration._simd:warp_bilinear_rows",
    "gather_runs": "hyperdrive.sensors._mosaic_simd:gather_runs",
    "nonfinite_kinds": _nonfinite_kinds,
    "normalized_difference": _normalized_difference,
    "index_range": _index_range,
    "index_histogram": _index_histogram,
}
