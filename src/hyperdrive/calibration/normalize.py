"""Normalization, dark references and integration-time scaling (paper eqs. 3, 6–7, 10).

* eq. 3: ``S_norm = S_raw / D_S`` and ``I_norm = I_raw / D_I`` with the saturation counts D.
* eqs. 6–7: ``S_norm,z = max(0, S_norm − min(S_dark) / D_S)`` (likewise for the camera), where the
  dark reference is the per-wavelength minimum over dark captures (per pixel and band for a camera).
* eq. 10: ``t_scale = t_base / t_new``: counts grow linearly with integration time.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import InputError

__all__ = ["dark_reference", "integration_time_scale", "normalize_counts", "subtract_dark"]


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise InputError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def normalize_counts(counts: ArrayLike, saturation_count: float) -> NDArray[np.float32]:
    """Scale raw counts to [0, 1] by the saturation count (paper eq. 3).

    Parameters
    ----------
    counts : array_like, any shape
        Raw digital counts [counts].
    saturation_count : float
        Count at saturation D [counts].

    Returns
    -------
    ndarray of float32, same shape
        ``counts / saturation_count`` [unitless].
    """
    d = _positive(saturation_count, "saturation_count")
    return (np.asarray(counts, dtype=np.float32) / np.float32(d)).astype(np.float32, copy=False)


def dark_reference(dark_counts: ArrayLike, *, axis: int = 0) -> NDArray[np.float32]:
    """Per-wavelength (per pixel and band for a camera) minimum over dark captures (paper eqs. 6–7).

    Parameters
    ----------
    dark_counts : (n_dark, ...) array_like
        Stack of dark captures [counts]; ``axis`` runs over the captures.
    axis : int
        Axis of the captures.

    Returns
    -------
    ndarray of float32
        The minimum over ``axis`` [counts]; the minimum is a lower bound of the dark level, so
        subtracting it never removes signal.
    """
    arr = np.asarray(dark_counts, dtype=np.float32)
    if arr.ndim == 0 or arr.shape[axis] == 0:
        raise InputError(f"dark_counts needs at least one capture along axis {axis}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError("dark_counts contains NaN or inf; pass raw dark captures [counts]")
    return np.min(arr, axis=axis)


def subtract_dark(normalized: ArrayLike, dark_normalized: ArrayLike) -> NDArray[np.float32]:
    """Dark subtraction clamped at zero (paper eqs. 6–7): ``max(0, x − dark)``.

    Parameters
    ----------
    normalized : array_like
        Normalized signal (eq. 3) [unitless].
    dark_normalized : array_like, broadcastable to ``normalized``
        Normalized dark reference ``min(dark) / D`` [unitless].

    Returns
    -------
    ndarray of float32
    """
    x = np.asarray(normalized, dtype=np.float32)
    d = np.asarray(dark_normalized, dtype=np.float32)
    return np.maximum(x - d, np.float32(0.0))


def integration_time_scale(base_ms: ArrayLike, new_ms: ArrayLike) -> NDArray[np.float64]:
    """Integration-time scale factor ``t_base / t_new`` (paper eq. 10).

    Parameters
    ----------
    base_ms : array_like
        Base integration time the model was trained at [ms].
    new_ms : array_like
        Integration time of the current capture [ms].

    Returns
    -------
    ndarray of float64 (broadcast shape)
    """
    base = np.asarray(base_ms, dtype=np.float64)
    new = np.asarray(new_ms, dtype=np.float64)
    for arr, name in ((base, "base_ms"), (new, "new_ms")):
        if not np.all(np.isfinite(arr) & (arr > 0)):
            raise InputError(f"{name} must be finite and > 0 ms, got {arr!r}")
    return base / new
