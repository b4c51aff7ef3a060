"""Reflectance from raw counts, dark captures and a white reference (paper eqs. 1, 13, 19).

With ``t_s = t_base / t_new`` (eq. 12) and the normalized white reference W of a model
(normalized counts including dark at ``t_base``, eq. 11), eq. 19 reads

    R = (I/D · t_s − I_dark/D · t_s) / (W − I_dark/D · t_s)

where ``I_dark`` is the per-pixel-and-band minimum over dark captures. R is *not* clipped: noise
makes values slightly below 0 or above 1, and clipping would bias averages.

Invalid pixels come back NaN (never ±inf) and, with ``return_mask=True``, a uint8 bit mask says why:
:data:`INVALID_SATURATED` (raw count ≥ saturation), :data:`INVALID_DENOMINATOR` (denominator
≤ :data:`DENOMINATOR_EPS`) and :data:`INVALID_INPUT` (NaN/inf in counts, dark or white).
"""

from __future__ import annotations

from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import InputError

__all__ = [
    "DENOMINATOR_EPS",
    "INVALID_DENOMINATOR",
    "INVALID_INPUT",
    "INVALID_SATURATED",
    "minmax_reflectance",
    "reflectance",
]

#: raw count at or above the saturation count
INVALID_SATURATED = np.uint8(1)
#: white − dark ≤ DENOMINATOR_EPS (no usable reference signal)
INVALID_DENOMINATOR = np.uint8(2)
#: NaN or inf in an input
INVALID_INPUT = np.uint8(4)
#: smallest usable denominator [normalized counts for eq. 19, counts for eq. 1]
DENOMINATOR_EPS = 1e-6


def _dark(dark: ArrayLike, shape: tuple[int, ...]) -> NDArray[np.float64]:
    d = np.asarray(dark, dtype=np.float64)
    if d.ndim == len(shape) + 1:
        if d.shape[0] == 0:
            raise InputError("camera_dark_counts stack is empty; pass at least one dark capture")
        d = np.min(d, axis=0)
    if d.shape != shape:
        raise InputError(f"camera_dark_counts must be {shape} or (n, {', '.join(map(str, shape))}), got {d.shape}")
    return d


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _finish(num: NDArray[np.float64], den: NDArray[np.float64], mask: NDArray[np.uint8]) -> NDArray[np.float32]:
    mask |= np.where(np.isfinite(den) & (den <= DENOMINATOR_EPS), INVALID_DENOMINATOR, np.uint8(0))
    ok = mask == 0
    out = np.full(num.shape, np.nan, dtype=np.float32)
    out[ok] = (num[ok] / den[ok]).astype(np.float32)
    out[~np.isfinite(out)] = np.nan  # float32 overflow of a huge ratio
    return out


@overload
def reflectance(
    camera_counts: ArrayLike,
    camera_dark_counts: ArrayLike,
    white: ArrayLike,
    *,
    saturation_count: float,
    integration_time_ms: float,
    base_integration_time_ms: float,
    return_mask: Literal[False] = False,
) -> NDArray[np.float32]: ...
@overload
def reflectance(
    camera_counts: ArrayLike,
    camera_dark_counts: ArrayLike,
    white: ArrayLike,
    *,
    saturation_count: float,
    integration_time_ms: float,
    base_integration_time_ms: float,
    return_mask: Literal[True],
) -> tuple[NDArray[np.float32], NDArray[np.uint8]]: ...
def reflectance(
    camera_counts: ArrayLike,
    camera_dark_counts: ArrayLike,
    white: ArrayLike,
    *,
    saturation_count: float,
    integration_time_ms: float,
    base_integration_time_ms: float,
    return_mask: bool = False,
) -> NDArray[np.float32] | tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """Reflectance cube from a raw cube and a predicted white reference (paper eq. 19).

    Parameters
    ----------
    camera_counts : (rows, cols, bands) array_like
        Raw cube [counts].
    camera_dark_counts : (rows, cols, bands) or (n, rows, cols, bands) array_like
        Dark capture(s) [counts]; a stack is reduced to its per-pixel minimum.
    white : (rows, cols, bands) array_like
        White reference from ``WhiteModel.predict`` [normalized counts incl. dark, at t_base].
    saturation_count : float
        Camera saturation count D_I [counts].
    integration_time_ms : float
        Integration time of ``camera_counts`` [ms].
    base_integration_time_ms : float
        Base integration time of the white model [ms].
    return_mask : bool
        Also return the uint8 invalid-pixel bit mask.

    Returns
    -------
    (rows, cols, bands) ndarray of float32
        Reflectance [unitless]; NaN where invalid.
    mask : (rows, cols, bands) ndarray of uint8, only with ``return_mask``
        OR of ``INVALID_SATURATED``, ``INVALID_DENOMINATOR``, ``INVALID_INPUT``.

    Examples
    --------
    >>> r = reflectance(np.full((1, 1, 2), 2048.0), np.zeros((1, 1, 2)), np.full((1, 1, 2), 1.0),
    ...                 saturation_count=4096, integration_time_ms=1.0, base_integration_time_ms=1.0)
    >>> r.ravel().tolist()
    [0.5, 0.5]
    """
    raw = np.asarray(camera_counts, dtype=np.float64)
    if raw.ndim != 3:
        raise InputError(f"camera_counts must be a (rows, cols, bands) cube, got shape {raw.shape}")
    w = np.asarray(white, dtype=np.float64)
    if w.shape != raw.shape:
        raise InputError(f"white must have the cube's shape {raw.shape}, got {w.shape}")
    dark = _dark(camera_dark_counts, raw.shape)
    d = _positive(saturation_count, "saturation_count")
    ts = _positive(base_integration_time_ms, "base_integration_time_ms") / _positive(
        integration_time_ms, "integration_time_ms"
    )
    bad_input = ~(np.isfinite(raw) & np.isfinite(dark) & np.isfinite(w))
    mask = np.where(bad_input, INVALID_INPUT, np.uint8(0)).astype(np.uint8)
    mask |= np.where(np.isfinite(raw) & (raw >= d), INVALID_SATURATED, np.uint8(0))
    with np.errstate(invalid="ignore", over="ignore"):
        dark_n = dark / d * ts
        num = raw / d * ts - dark_n
        den = w - dark_n
    out = _finish(num, den, mask)
    return (out, mask) if return_mask else out


def minmax_reflectance(
    counts: ArrayLike, dark: ArrayLike, white_counts: ArrayLike, *, return_mask: bool = False
) -> NDArray[np.float32] | tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """Naive min-max reflectance with a fixed white capture (paper eq. 1), the baseline.

    Parameters
    ----------
    counts : (rows, cols, bands) array_like
        Raw cube [counts].
    dark : (rows, cols, bands) or (n, rows, cols, bands) array_like
        Dark capture(s) [counts] (a stack → per-pixel minimum).
    white_counts : (rows, cols, bands) array_like
        Raw cube of a white target taken at the same integration time [counts].
    return_mask : bool
        Also return the uint8 bit mask (``INVALID_DENOMINATOR``, ``INVALID_INPUT``).

    Returns
    -------
    (rows, cols, bands) ndarray of float32
        ``(counts − dark) / (white − dark)``; NaN where the denominator ≤ ``DENOMINATOR_EPS`` counts.
    """
    raw = np.asarray(counts, dtype=np.float64)
    if raw.ndim != 3:
        raise InputError(f"counts must be a (rows, cols, bands) cube, got shape {raw.shape}")
    w = np.asarray(white_counts, dtype=np.float64)
    if w.shape != raw.shape:
        raise InputError(f"white_counts must have the cube's shape {raw.shape}, got {w.shape}")
    dk = _dark(dark, raw.shape)
    bad = ~(np.isfinite(raw) & np.isfinite(dk) & np.isfinite(w))
    mask = np.where(bad, INVALID_INPUT, np.uint8(0)).astype(np.uint8)
    with np.errstate(invalid="ignore", over="ignore"):
        out = _finish(raw - dk, w - dk, mask)
    return (out, mask) if return_mask else out
