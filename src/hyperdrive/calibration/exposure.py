"""Suggest the next integration time of a camera from its predicted white reference.

The paper's future work ("optimal model performance requires sufficient signal, suggesting future
work on dynamically adjusting integration times", Section V): once the white reference for the
current sunlight is known, the integration time that puts the white target at a chosen fraction
of saturation follows from the linear-in-time assumption behind the paper's scale factor
``t_scale = t_base / t_new`` (eq. 10): the dark-subtracted signal grows linearly with integration
time, the dark level does not (to first order). For a white cube ``W`` in normalized counts
(eq. 3) at the base time ``t_base`` with dark level ``d`` (normalized), the white at time ``t`` is

``W(t) = d + (W - d) · t / t_base``

so the time that puts the ``percentile``-th pixel value at ``target_fraction`` is
``t = t_base · (target_fraction − d_p) / (W − d)_p``. That time is then lowered, if needed, so the
*brightest* white pixel stays below ``clip_fraction`` (no clipping), and clamped to the camera's
limits. Bright scene surfaces above the white's reflectance (specular glints) can still clip; the
white target bounds what a Lambertian surface of reflectance ≤ 1 can reach.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import InputError

__all__ = ["INTEGRATION_LIMITS_MS", "ExposureSuggestion", "suggest_integration_time", "suggest_spectrometer_time"]

#: Integration-time limits per device [ms] (min, max). The maximum is the frame period of the
#: 10 Hz capture loop (a longer exposure would drop the camera rate), not the sensor's own limit.
INTEGRATION_LIMITS_MS: dict[str, tuple[float, float]] = {
    "vnir": (0.05, 100.0),
    "swir": (0.05, 100.0),
    "vis-nir": (0.01, 100.0),
    "nir": (0.01, 100.0),
}


@dataclass(frozen=True)
class ExposureSuggestion:
    """Suggested integration time for one device.

    Attributes
    ----------
    device : str
        Camera or spectrometer name.
    current_ms : float
        Integration time the white reference refers to [ms].
    suggested_ms : float
        Suggested next integration time [ms].
    predicted_percentile_fraction : float
        Predicted white at the chosen percentile with ``suggested_ms``, as a fraction of saturation [0–1].
    predicted_max_fraction : float
        Predicted brightest white pixel with ``suggested_ms`` [fraction of saturation].
    limited_by : str
        ``"target"``, ``"clipping"``, ``"min"`` or ``"max"``: which constraint set the time.
    """

    device: str
    current_ms: float
    suggested_ms: float
    predicted_percentile_fraction: float
    predicted_max_fraction: float
    limited_by: str

    @property
    def scale(self) -> float:
        """Ratio suggested / current [unitless]."""
        return self.suggested_ms / self.current_ms


def _check_fraction(name: str, value: float) -> None:
    if not (np.isfinite(value) and 0.0 < value < 1.0):
        raise InputError(f"{name} must lie in (0, 1), got {value}")


def _suggest(
    device: str,
    signal: NDArray[np.float64],
    dark: NDArray[np.float64],
    current_ms: float,
    *,
    target_fraction: float,
    percentile: float,
    clip_fraction: float,
    limits_ms: tuple[float, float] | None,
) -> ExposureSuggestion:
    _check_fraction("target_fraction", target_fraction)
    _check_fraction("clip_fraction", clip_fraction)
    if target_fraction >= clip_fraction:
        raise InputError(f"target_fraction ({target_fraction}) must be below clip_fraction ({clip_fraction})")
    if not (0.0 < percentile <= 100.0):
        raise InputError(f"percentile must lie in (0, 100], got {percentile}")
    if not (np.isfinite(current_ms) and current_ms > 0):
        raise InputError(f"current integration time must be finite and > 0 ms, got {current_ms}")
    lo, hi = limits_ms if limits_ms is not None else INTEGRATION_LIMITS_MS.get(device, (1e-3, 1e4))
    if not (0 < lo <= hi):
        raise InputError(f"integration-time limits must satisfy 0 < min ≤ max, got ({lo}, {hi}) ms")
    finite = np.isfinite(signal) & np.isfinite(dark)
    if not finite.any():
        raise InputError(f"{device}: the white reference holds no finite value; cannot suggest an exposure")
    sig = np.maximum(signal[finite], 0.0)
    drk = dark[finite]
    total = sig + drk
    # the pixel at the percentile of the white (not the percentile of signal and dark separately)
    order_value = np.percentile(total, percentile)
    p_idx = int(np.argmin(np.abs(total - order_value)))
    m_idx = int(np.argmax(total))
    sig_p, drk_p, sig_m, drk_m = float(sig[p_idx]), float(drk[p_idx]), float(sig[m_idx]), float(drk[m_idx])
    if sig_p <= 0 or sig_m <= 0:
        t, why = hi, "max"  # no signal at all: open up as far as allowed
    else:
        t, why = current_ms * (target_fraction - drk_p) / sig_p, "target"
        t_clip = current_ms * (clip_fraction - drk_m) / sig_m
        if t_clip < t:
            t, why = t_clip, "clipping"
    if t > hi:
        t, why = hi, "max"
    if t < lo:
        t, why = lo, "min"
    k = t / current_ms
    return ExposureSuggestion(
        device=device,
        current_ms=float(current_ms),
        suggested_ms=float(t),
        predicted_percentile_fraction=float(drk_p + sig_p * k),
        predicted_max_fraction=float(drk_m + sig_m * k),
        limited_by=why,
    )


def suggest_integration_time(
    white: ArrayLike,
    *,
    camera: str,
    base_integration_time_ms: float,
    dark: ArrayLike | float = 0.0,
    target_fraction: float = 0.7,
    percentile: float = 99.9,
    clip_fraction: float = 0.95,
    limits_ms: tuple[float, float] | None = None,
) -> ExposureSuggestion:
    """Integration time that puts the predicted white reference near a fraction of saturation.

    Parameters
    ----------
    white : (rows, cols, bands) array
        Predicted white reference in normalized counts (eq. 3: 0–1 of saturation) including dark,
        at ``base_integration_time_ms`` — what ``WhiteModel.predict`` returns (I_white = f(·) of eq. 8).
    camera : str
        Camera name (selects :data:`INTEGRATION_LIMITS_MS` unless ``limits_ms`` is given).
    base_integration_time_ms : float
        Integration time the white refers to [ms].
    dark : (rows, cols, bands) array or float
        Normalized dark level (eq. 7's ``min(I_dark)/D_I``) [0–1], broadcast against ``white``.
    target_fraction : float
        Wanted white level at ``percentile`` [fraction of saturation].
    percentile : float
        Percentile of the white's pixels placed at ``target_fraction`` [%].
    clip_fraction : float
        The brightest white pixel is kept below this [fraction of saturation].
    limits_ms : (float, float), optional
        (min, max) integration time [ms].

    Returns
    -------
    ExposureSuggestion

    Notes
    -----
    Assumes counts linear in integration time (eq. 10) and a dark level independent of it.

    Examples
    --------
    >>> import numpy as np
    >>> s = suggest_integration_time(np.full((2, 2, 3), 0.35), camera="vnir", base_integration_time_ms=10.0)
    >>> round(s.suggested_ms, 6)
    20.0
    """
    w = np.asarray(white, dtype=np.float64)
    if w.ndim != 3:
        raise InputError(f"white must be a (rows, cols, bands) cube, got shape {w.shape}")
    try:
        d = np.broadcast_to(np.asarray(dark, dtype=np.float64), w.shape)
    except ValueError:
        raise InputError(f"dark of shape {np.shape(dark)} does not broadcast to the white {w.shape}") from None
    return _suggest(
        camera,
        (w - d).ravel(),
        d.ravel(),
        float(base_integration_time_ms),
        target_fraction=target_fraction,
        percentile=percentile,
        clip_fraction=clip_fraction,
        limits_ms=limits_ms,
    )


def suggest_spectrometer_time(
    counts: ArrayLike,
    *,
    spectrometer: str,
    integration_time_ms: float,
    saturation_count: float = 65535.0,
    dark_counts: ArrayLike | float = 0.0,
    target_fraction: float = 0.7,
    clip_fraction: float = 0.95,
    limits_ms: tuple[float, float] | None = None,
) -> ExposureSuggestion:
    """Integration time that puts the spectrometer's peak near a fraction of saturation.

    Parameters
    ----------
    counts : (n_pixels,) array
        Raw spectrum of the white tile [counts].
    spectrometer : str
        Spectrometer name (``"vis-nir"`` or ``"nir"`` for built-in limits).
    integration_time_ms : float
        Integration time of ``counts`` [ms].
    saturation_count : float
        Saturation count D_S [counts].
    dark_counts : (n_pixels,) array or float
        Dark counts [counts].
    target_fraction, clip_fraction : float
        Wanted peak level, and the ceiling no pixel may pass [fraction of saturation].
    limits_ms : (float, float), optional
        (min, max) integration time [ms].

    Returns
    -------
    ExposureSuggestion
        With the 100th percentile (the peak) as the target pixel.
    """
    c = np.asarray(counts, dtype=np.float64)
    if c.ndim != 1:
        raise InputError(f"counts must be a 1-D spectrum, got shape {c.shape}")
    if not (np.isfinite(saturation_count) and saturation_count > 0):
        raise InputError(f"saturation_count must be > 0, got {saturation_count}")
    d = np.broadcast_to(np.asarray(dark_counts, dtype=np.float64), c.shape) / saturation_count
    return _suggest(
        spectrometer,
        c / saturation_count - d,
        d,
        float(integration_time_ms),
        target_fraction=target_fraction,
        percentile=100.0,
        clip_fraction=clip_fraction,
        limits_ms=limits_ms,
    )
