"""The per-pixel gain form of the reflectance equation (eq. 11) and its invalid-pixel mask.

Eq. 11 is rearranged as ``R = (I_raw − I_dark) · g`` with

    g = (t_s / D) / (W − k · I_dark / D),   t_s = t_base / t_new,

where k is the dark scaling (:data:`DARK_SCALINGS`: t_s for ``"paper"``, 1 for ``"fixed"``). ``g``
depends only on the references and the integration time, so it is computed once
(:func:`reflectance_gain`) and applied to every frame (:func:`apply_reflectance_gain`) in
cache-sized chunks. :mod:`hyperdrive.calibration.reflectance` builds the public API on these.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive._kernels import kernel
from hyperdrive.errors import InputError

__all__ = [
    "DARK_SCALINGS",
    "DENOMINATOR_EPS",
    "INVALID_DENOMINATOR",
    "INVALID_INPUT",
    "INVALID_SATURATED",
    "apply_reflectance_gain",
    "check_dark_scaling",
    "dark_denominator_scale",
    "reflectance_gain",
]

#: raw count at or above the saturation count
INVALID_SATURATED = np.uint8(1)
#: white − dark ≤ DENOMINATOR_EPS (no usable reference signal), or a ratio beyond float32's range
#: (a denominator too small for its numerator)
INVALID_DENOMINATOR = np.uint8(2)
#: NaN or inf in an input
INVALID_INPUT = np.uint8(4)
#: smallest usable denominator [normalized counts for eq. 11, counts for eq. 1]
DENOMINATOR_EPS = 1e-6

#: How the dark level follows integration time: name → factor k applied to the dark term of the
#: denominator as a function of t_s = t_base / t_new. ``"paper"`` is eq. 11 as printed (the dark is
#: scaled by t_s like the frame: exact when the dark was captured at the frame's integration time and
#: grows in proportion to it); ``"fixed"`` treats the dark as a bias that does not depend on
#: integration time (exact for bias-dominated sensors at millisecond exposures), so the
#: denominator subtracts the dark unscaled. Both are identical when t_new = t_base.
DARK_SCALINGS: dict[str, Callable[[float], float]] = {
    "paper": lambda ts: ts,
    "fixed": lambda ts: 1.0,
}


def check_dark_scaling(dark_scaling: str) -> str:
    """``dark_scaling`` itself if it names an entry of :data:`DARK_SCALINGS`; InputError otherwise."""
    if dark_scaling not in DARK_SCALINGS:
        raise InputError(f"dark_scaling must be one of {sorted(DARK_SCALINGS)}, got {dark_scaling!r}")
    return dark_scaling


def dark_denominator_scale(dark_scaling: str, ts: float) -> float:
    """Factor k of the denominator's dark term for ``dark_scaling`` (see :data:`DARK_SCALINGS`)."""
    return DARK_SCALINGS[check_dark_scaling(dark_scaling)](ts)


#: elements per processing chunk: the temporaries of one chunk stay in the CPU cache
_CHUNK_ELEMENTS = 1 << 16


def _dark(dark: ArrayLike, shape: tuple[int, ...]) -> NDArray[Any]:
    d = _numeric(np.asarray(dark), "camera_dark_counts")
    if d.ndim == len(shape) + 1:
        if d.shape[0] == 0:
            raise InputError("camera_dark_counts stack is empty; pass at least one dark capture")
        d = np.min(d, axis=0)  # in the stack's own dtype: no float64 copy of the whole stack
    if d.shape != shape:
        raise InputError(f"camera_dark_counts must be {shape} or (n, {', '.join(map(str, shape))}), got {d.shape}")
    return d


def _positive(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number > 0, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _numeric(a: NDArray[Any], name: str) -> NDArray[Any]:
    if a.dtype.kind not in "biuf":
        raise InputError(f"{name} must hold real numbers, got dtype {a.dtype}")
    return a.astype(np.uint8) if a.dtype == np.bool_ else a


def _chunks(rows: int, row_elements: int) -> list[slice]:
    step = max(1, _CHUNK_ELEMENTS // max(1, row_elements))
    return [slice(r, min(r + step, rows)) for r in range(0, rows, step)]


def _abs_max(a: NDArray[Any]) -> float:
    """Largest |value| ignoring NaN (inf counts), 0 for an empty array."""
    if a.size == 0:
        return 0.0
    return float(np.fmax.reduce(np.abs(a).ravel(), initial=0.0))


def _finish(num: NDArray[np.float64], den: NDArray[np.float64], mask: NDArray[np.uint8]) -> NDArray[np.float32]:
    mask |= np.where(np.isfinite(den) & (den <= DENOMINATOR_EPS), INVALID_DENOMINATOR, np.uint8(0))
    ok = mask == 0
    out = np.full(num.shape, np.nan, dtype=np.float32)
    out[ok] = (num[ok] / den[ok]).astype(np.float32)
    overflow = ~np.isfinite(out) & ok  # float32 overflow of a huge ratio: NaN with its reason
    out[overflow] = np.nan
    mask[overflow] |= INVALID_DENOMINATOR
    return out


#: raw dtypes the fused kernels take (float64 input is subtracted in float64 by the NumPy path)
_FUSED_RAW_DTYPES = frozenset(np.dtype(t) for t in (np.uint8, np.uint16, np.int16, np.float32))


def _fusable(*arrays: NDArray[Any]) -> bool:
    """True when every array is C-contiguous with one shape (the fused kernels read them flat)."""
    shape = arrays[0].shape
    return all(a.shape == shape and a.flags.c_contiguous for a in arrays)


def _fused_apply(
    raw: NDArray[Any], dark: NDArray[Any], gain: NDArray[np.float32], saturation_count: float, out: NDArray[np.float32]
) -> bool:
    """:func:`apply_reflectance_gain` without a mask in one fused pass; False when it does not apply.

    The same float32 operations as the NumPy path: ``(float32(raw) − dark) · g``, NaN where
    ``float32(raw) ≥ float32(D)`` or the product is not finite (the NumPy path skips that test only
    where it has proven the product finite, so the results are the same bits).
    """
    if raw.dtype not in _FUSED_RAW_DTYPES or dark.dtype != np.float32 or gain.dtype != np.float32:
        return False
    if out.dtype != np.float32 or not _fusable(raw, dark, gain, out):
        return False
    fn = kernel("apply_gain")
    if fn is None:
        return False
    fn(raw.reshape(-1), dark.reshape(-1), gain.reshape(-1), np.float32(saturation_count), out.reshape(-1))
    return True


def _gain_is_narrow(dark_dtype: np.dtype[Any], white_dtype: np.dtype[Any], a: float, k: float) -> bool:
    """True when :func:`reflectance_gain` computes in float32 (narrow references, tame factors)."""
    return dark_dtype in _NARROW and white_dtype in _NARROW and 1e-30 < a < 1e30 and abs(k) < 1e30


_NARROW = frozenset(np.dtype(t) for t in (np.float32, np.float16, np.uint8, np.uint16, np.int16))


def reflectance_gain(
    dark_counts: NDArray[Any],
    white: ArrayLike,
    *,
    saturation_count: float,
    scale: float,
    denominator_dark_scale: float,
    return_mask: bool = True,
    white_reflectance: ArrayLike | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.uint8] | None]:
    """Per-pixel factor ``g`` with ``R = (I_raw − I_dark) · g`` (eq. 11 rearranged), and its reason mask.

    ``g = (t_s / D) / (W − I_dark / D · k)`` with ``k = denominator_dark_scale`` (``t_s`` for eq. 11
    as the paper writes it; 1 for a dark level that does not grow with integration time, as the
    streaming calibrator uses). NaN where the denominator is ≤ :data:`DENOMINATOR_EPS` or an input
    is not finite. Float32 references are computed in float32, wider ones in float64.

    Parameters
    ----------
    dark_counts : (rows, cols, bands) ndarray
        Per-pixel dark minimum [counts].
    white : (rows, cols, bands) array_like
        White reference [normalized counts incl. dark, at t_base].
    saturation_count : float
        D_I [counts].
    scale : float
        ``t_s = t_base / t_new`` (eq. 10) [unitless].
    denominator_dark_scale : float
        Factor k of the dark term in the denominator [unitless].
    return_mask : bool
        Also build the reason mask (else None).
    white_reflectance : float or (bands,) array_like, optional
        Certified reflectance ρ of the white target the model learned [unitless]: ``g`` is multiplied
        by it, so that R = ρ · (I − D)/(W − D). None: 1 (the paper's eq. 11).

    Returns
    -------
    gain : (rows, cols, bands) ndarray of float32
        [1 / counts]; NaN where invalid.
    mask : (rows, cols, bands) ndarray of uint8 or None
        ``INVALID_INPUT`` (non-finite dark or white) or ``INVALID_DENOMINATOR``.
    """
    w = np.asarray(white)
    gain = np.empty(w.shape, dtype=np.float32)
    mask = np.zeros(w.shape, dtype=np.uint8) if return_mask else None
    a = scale / saturation_count
    k = denominator_dark_scale / saturation_count
    chunks = _chunks(w.shape[0], int(np.prod(w.shape[1:])))
    n = max((sl.stop - sl.start for sl in chunks), default=0) * int(np.prod(w.shape[1:]))
    # float32 references give a float32 gain computed in float32 (its rounding is that of the inputs');
    # anything wider, or scale factors outside float32's comfortable range, is computed in float64
    wide = not _gain_is_narrow(np.dtype(dark_counts.dtype), w.dtype, a, k)
    ct = np.float64 if wide else np.float32
    den_buf = np.empty(n, dtype=ct)
    d_buf = np.empty(n, dtype=ct)
    w_buf = np.empty(n, dtype=ct)
    ok_buf = np.empty(n, dtype=bool)
    tmp_buf = np.empty(n, dtype=bool)
    a_c, k_c, eps = ct(a), ct(-k), ct(DENOMINATOR_EPS)
    # every operation on one dtype: mixed-dtype ufuncs go through NumPy's slow buffered casting
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        for sl in chunks:
            dk, wc = dark_counts[sl], w[sl]
            den = den_buf[: dk.size].reshape(dk.shape)
            wcc = w_buf[: dk.size].reshape(dk.shape)
            ok = ok_buf[: dk.size].reshape(dk.shape)
            tmp = tmp_buf[: dk.size].reshape(dk.shape)
            dkc = d_buf[: dk.size].reshape(dk.shape)
            np.copyto(wcc, wc, casting="unsafe")
            np.copyto(dkc, dk, casting="unsafe")
            np.multiply(dkc, k_c, out=den)
            den += wcc
            # den > eps is False for NaN and small; den < inf rejects a +inf white (a −inf dark is already out)
            np.greater(den, eps, out=ok)
            np.less(den, ct(np.inf), out=tmp)
            ok &= tmp
            g = gain[sl]
            if wide:
                np.divide(a_c, den, out=den)
                np.copyto(g, den, casting="same_kind")  # beyond float32 → inf; the kernel makes it NaN
            else:
                np.divide(a_c, den, out=g)
            np.logical_not(ok, out=tmp)
            np.copyto(g, np.float32(np.nan), where=tmp)
            if mask is not None:
                finite = np.isfinite(dk) & np.isfinite(wc)
                m = mask[sl]
                m[~finite] = INVALID_INPUT
                m[finite & ~ok] = INVALID_DENOMINATOR
    if white_reflectance is not None:
        gain *= np.asarray(white_reflectance, dtype=np.float64).astype(np.float32)
    return gain, mask


def apply_reflectance_gain(
    camera_counts: NDArray[Any],
    dark_counts: NDArray[Any],
    gain: NDArray[np.float32],
    *,
    saturation_count: float,
    out: NDArray[np.float32] | None = None,
    static_mask: NDArray[np.uint8] | None = None,
    return_mask: bool = False,
    gain_bound: float | None = None,
    dark_bound: float | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.uint8] | None]:
    """``R = (I_raw − I_dark) · g`` in float32, NaN where saturated or not finite: the per-frame kernel.

    Per cache-sized chunk: one subtraction, one multiplication and the saturation test on the raw
    counts; the non-finite test runs only for float input or when ``|I_raw − I_dark| · max|g|``
    could overflow float32. Inputs are trusted (the public entry points validate them).

    Parameters
    ----------
    camera_counts : (rows, cols, bands) ndarray
        Raw cube [counts], any real dtype (float64 input is subtracted in float64).
    dark_counts : (rows, cols, bands) ndarray
        Dark minimum [counts], float32 (or float64 to match float64 input).
    gain : (rows, cols, bands) ndarray of float32
        From :func:`reflectance_gain` [1 / counts].
    saturation_count : float
        D_I [counts]; raw counts ≥ it give NaN.
    out : (rows, cols, bands) ndarray of float32, optional
        Buffer to write into.
    static_mask : (rows, cols, bands) ndarray of uint8, optional
        The mask of :func:`reflectance_gain`, OR-ed into the returned mask.
    return_mask : bool
        Build the reason mask (costs extra passes; off on the fast path).
    gain_bound, dark_bound : float, optional
        Precomputed max |g| and max |dark| (NaN ignored); computed when omitted.

    Returns
    -------
    reflectance : (rows, cols, bands) ndarray of float32 [unitless]
    mask : (rows, cols, bands) ndarray of uint8, or None without ``return_mask``
    """
    raw = camera_counts
    res = np.empty(raw.shape, dtype=np.float32) if out is None else out
    if not return_mask and _fused_apply(raw, dark_counts, gain, saturation_count, res):
        return res, None
    mask = np.zeros(raw.shape, dtype=np.uint8) if return_mask else None
    floating = raw.dtype.kind == "f"
    check_finite = floating
    if not floating:
        gmax = _abs_max(gain) if gain_bound is None else gain_bound
        dmax = _abs_max(dark_counts) if dark_bound is None else dark_bound
        check_finite = not np.isfinite(dmax) or (float(np.iinfo(raw.dtype).max) + dmax) * gmax > 1e37
    # float64 input is subtracted in float64; anything else is converted to float32 first (in cache)
    wide = raw.dtype == np.float64
    sat_value = saturation_count if wide else np.float32(saturation_count)
    chunks = _chunks(raw.shape[0], int(np.prod(raw.shape[1:])))
    n = max((sl.stop - sl.start for sl in chunks), default=0) * int(np.prod(raw.shape[1:]))
    sat_buf = np.empty(n, dtype=bool)
    with np.errstate(invalid="ignore", over="ignore"):
        for sl in chunks:
            o = res[sl]
            rc = raw[sl]
            sat = sat_buf[: o.size].reshape(o.shape)
            if wide:
                np.greater_equal(rc, sat_value, out=sat)
                np.subtract(rc, dark_counts[sl], out=o, casting="same_kind")
            else:
                np.copyto(o, rc, casting="unsafe")
                np.greater_equal(o, sat_value, out=sat)
                o -= dark_counts[sl]
            o *= gain[sl]
            np.copyto(o, np.float32(np.nan), where=sat)
            if check_finite:
                np.copyto(o, np.float32(np.nan), where=~np.isfinite(o))
            if mask is not None:
                m = mask[sl]
                if floating:
                    finite = np.isfinite(rc)
                    m[~finite] |= INVALID_INPUT
                    sat &= finite
                m[sat] |= INVALID_SATURATED
                if static_mask is not None:
                    m |= static_mask[sl]
                # float32 overflow of (I − dark) · g: NaN above, and it needs a reason too
                m[(m == 0) & np.isnan(o)] |= INVALID_DENOMINATOR
    return res, mask
