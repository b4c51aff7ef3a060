"""Reflectance from raw counts, dark captures and a white reference (paper eqs. 1, 13, 19).

With ``t_s = t_base / t_new`` (eq. 12) and the normalized white reference W of a model
(normalized counts including dark at ``t_base``, eq. 11), eq. 19 reads

    R = (I/D · t_s − I_dark/D · t_s) / (W − I_dark/D · t_s)

where ``I_dark`` is the per-pixel-and-band minimum over dark captures. R is *not* clipped: noise
makes values slightly below 0 or above 1, and clipping would bias averages.

Invalid pixels come back NaN (never ±inf) and, with ``return_mask=True``, a uint8 bit mask says why:
:data:`INVALID_SATURATED` (raw count ≥ saturation), :data:`INVALID_DENOMINATOR` (denominator
≤ :data:`DENOMINATOR_EPS`, or a ratio beyond float32's range) and :data:`INVALID_INPUT` (NaN/inf
in counts, dark or white): every NaN of the result has at least one bit set. Scalars
(``saturation_count``, integration times) must be finite numbers > 0, else :class:`InputError`.

``saturation_count`` is D of the white model (its counts are normalized by it, so it must be the
model's); ``saturated_at`` is where the frame at hand saturates, when its own sidecar says so (the
raw frame's ``saturation_value``): flagging follows the frame, the normalization the model.
"""

from __future__ import annotations

from typing import Any, Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.calibration.gain import (
    DARK_SCALINGS,
    DENOMINATOR_EPS,
    INVALID_DENOMINATOR,
    INVALID_INPUT,
    INVALID_SATURATED,
    _abs_max,
    _dark,
    _finish,
    _numeric,
    _positive,
    apply_reflectance_gain,
    check_dark_scaling,
    dark_denominator_scale,
    reflectance_gain,
)
from hyperdrive.errors import InputError

__all__ = [
    "DARK_SCALINGS",
    "DENOMINATOR_EPS",
    "INVALID_DENOMINATOR",
    "INVALID_INPUT",
    "INVALID_SATURATED",
    "ReflectanceOperator",
    "apply_reflectance_gain",
    "dark_denominator_scale",
    "minmax_reflectance",
    "reflectance",
    "reflectance_gain",
]


class ReflectanceOperator:
    """Eq. 19 prepared for one dark and one white reference: each frame then costs two float32 passes.

    What depends only on the references (the dark minimum and ``(t_s/D) / (W − dark/D·t_s)`` with
    its invalid-denominator mask) is computed once, and again only when the integration time changes
    (the last one is cached). Results equal :func:`reflectance` with the same arguments.

    Parameters
    ----------
    camera_dark_counts : (rows, cols, bands) or (n, rows, cols, bands) array_like
        Dark capture(s) [counts]; a stack is reduced to its per-pixel minimum.
    white : (rows, cols, bands) array_like
        White reference [normalized counts incl. dark, at t_base].
    saturation_count : float
        D_I of the white model [counts].
    base_integration_time_ms : float
        Base integration time of the white model [ms].
    saturated_at : float, optional
        Raw count from which a value is flagged ``INVALID_SATURATED`` [counts]: the frame's own
        saturation when it differs from the model's D_I; None: ``saturation_count``.
    dark_scaling : {"paper", "fixed"}
        How the dark term follows integration time (:data:`DARK_SCALINGS`).
    white_reflectance : float or (bands,) array_like, optional
        Certified reflectance of the white target behind ``white`` [unitless]; R is multiplied by it.

    Examples
    --------
    >>> op = ReflectanceOperator(np.zeros((1, 1, 2)), np.full((1, 1, 2), 1.0), saturation_count=4096,
    ...                          base_integration_time_ms=1.0)
    >>> op(np.full((1, 1, 2), 2048, np.uint16), integration_time_ms=1.0).ravel().tolist()
    [0.5, 0.5]
    """

    def __init__(
        self,
        camera_dark_counts: ArrayLike,
        white: ArrayLike,
        *,
        saturation_count: float,
        base_integration_time_ms: float,
        dark_scaling: str = "paper",
        white_reflectance: ArrayLike | None = None,
        saturated_at: float | None = None,
    ) -> None:
        check_dark_scaling(dark_scaling)
        self.dark_scaling = dark_scaling
        self.white_reflectance = _white_reflectance(white_reflectance, int(np.shape(white)[-1]))
        w = _numeric(np.asarray(white), "white")
        if w.ndim != 3:
            raise InputError(f"white must be a (rows, cols, bands) cube, got shape {w.shape}")
        self.shape: tuple[int, int, int] = (int(w.shape[0]), int(w.shape[1]), int(w.shape[2]))
        self._dark = _dark(camera_dark_counts, self.shape)
        self._dark64: NDArray[np.float64] | None = None
        with np.errstate(over="ignore", invalid="ignore"):
            self._dark32 = self._dark.astype(np.float32, copy=False)
        self._white = w
        self.saturation_count = _positive(saturation_count, "saturation_count")
        self.saturated_at = self.saturation_count if saturated_at is None else _positive(saturated_at, "saturated_at")
        self.base_integration_time_ms = _positive(base_integration_time_ms, "base_integration_time_ms")
        self._t_ms: float | None = None
        self._gain: NDArray[np.float32] | None = None
        self._mask: NDArray[np.uint8] | None = None
        # max |g| and max |dark| decide whether integer input can overflow float32; computed when first needed
        self._gain_bound: float | None = None
        self._dark_bound: float | None = None

    def gain(self, integration_time_ms: float, *, with_mask: bool = False) -> tuple[NDArray[np.float32], Any]:
        """``(g, mask)`` of :func:`reflectance_gain` at ``integration_time_ms`` [ms]; mask None unless ``with_mask``."""
        t = _positive(integration_time_ms, "integration_time_ms")
        if self._t_ms != t or self._gain is None or (with_mask and self._mask is None):
            ts = self.base_integration_time_ms / t
            self._gain, self._mask = reflectance_gain(
                self._dark,
                self._white,
                saturation_count=self.saturation_count,
                scale=ts,
                denominator_dark_scale=dark_denominator_scale(self.dark_scaling, ts),
                return_mask=with_mask,
                white_reflectance=self.white_reflectance,
            )
            self._t_ms = t
            self._gain_bound = None
        return self._gain, self._mask

    def __call__(
        self,
        camera_counts: ArrayLike,
        *,
        integration_time_ms: float,
        out: NDArray[np.float32] | None = None,
        return_mask: bool = False,
    ) -> Any:
        """Reflectance of one raw cube (eq. 19).

        Parameters
        ----------
        camera_counts : (rows, cols, bands) array_like
            Raw cube [counts]; uint16 or float32 take the fastest path.
        integration_time_ms : float
            Integration time of ``camera_counts`` [ms].
        out : (rows, cols, bands) ndarray of float32, optional
            Buffer to write into (saves an allocation per frame).
        return_mask : bool
            Also return the uint8 reason mask.

        Returns
        -------
        (rows, cols, bands) ndarray of float32 [unitless], and the uint8 mask with ``return_mask``
        """
        raw = _numeric(np.asarray(camera_counts), "camera_counts")
        if raw.ndim != 3:
            raise InputError(f"camera_counts must be a (rows, cols, bands) cube, got shape {raw.shape}")
        if raw.shape != self.shape:
            raise InputError(f"white must have the cube's shape {raw.shape}, got {self.shape}")
        if out is not None and (out.shape != self.shape or out.dtype != np.float32 or not out.flags.c_contiguous):
            raise InputError(f"out must be a C-contiguous float32 array of shape {self.shape}")
        g, static = self.gain(integration_time_ms, with_mask=return_mask)
        dark: NDArray[np.floating[Any]] = self._dark32
        if raw.dtype == np.float64:
            if self._dark64 is None:
                self._dark64 = self._dark.astype(np.float64, copy=False)
            dark = self._dark64
        if raw.dtype.kind != "f" and (self._gain_bound is None or self._dark_bound is None):
            self._gain_bound, self._dark_bound = _abs_max(g), _abs_max(self._dark32)
        res, mask = apply_reflectance_gain(
            raw,
            dark,
            g,
            saturation_count=self.saturated_at,
            out=out,
            static_mask=static,
            return_mask=return_mask,
            gain_bound=self._gain_bound,
            dark_bound=self._dark_bound,
        )
        return (res, mask) if return_mask else res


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
    dark_scaling: str = ...,
    white_reflectance: ArrayLike | None = ...,
    saturated_at: float | None = ...,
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
    dark_scaling: str = ...,
    white_reflectance: ArrayLike | None = ...,
    saturated_at: float | None = ...,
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
    dark_scaling: str = "paper",
    white_reflectance: ArrayLike | None = None,
    saturated_at: float | None = None,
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
        Camera saturation count D_I of the white model [counts].
    integration_time_ms : float
        Integration time of ``camera_counts`` [ms].
    base_integration_time_ms : float
        Base integration time of the white model [ms].
    return_mask : bool
        Also return the uint8 invalid-pixel bit mask.
    dark_scaling : {"paper", "fixed"}
        ``"paper"`` (default): eq. 19 as printed, dark × t_s in numerator and denominator;
        ``"fixed"``: the dark is a bias independent of integration time (:data:`DARK_SCALINGS`).
    white_reflectance : float or (bands,) array_like, optional
        Certified reflectance ρ of the white target the model learned [unitless]; R is multiplied by
        it (``model.preprocessing.white_reflectance``). None: 1, eq. 19 as printed.
    saturated_at : float, optional
        Raw count from which values are flagged saturated [counts]: the frame's own
        ``saturation_value`` (its sidecar) when it differs from the model's; None: ``saturation_count``.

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
    raw = _numeric(np.asarray(camera_counts), "camera_counts")
    if raw.ndim != 3:
        raise InputError(f"camera_counts must be a (rows, cols, bands) cube, got shape {raw.shape}")
    w = np.asarray(white)
    if w.shape != raw.shape:
        raise InputError(f"white must have the cube's shape {raw.shape}, got {w.shape}")
    op = ReflectanceOperator(
        camera_dark_counts,
        w,
        saturation_count=saturation_count,
        base_integration_time_ms=base_integration_time_ms,
        dark_scaling=dark_scaling,
        white_reflectance=white_reflectance,
        saturated_at=saturated_at,
    )
    return op(raw, integration_time_ms=integration_time_ms, return_mask=return_mask)


def _white_reflectance(value: ArrayLike | None, bands: int) -> NDArray[np.float64] | None:
    if value is None:
        return None
    rho = np.asarray(value, dtype=np.float64)
    if rho.ndim > 1 or (rho.ndim == 1 and rho.shape != (bands,)):
        raise InputError(f"white_reflectance must be a scalar or ({bands},) per band, got shape {rho.shape}")
    if not np.all(np.isfinite(rho) & (rho > 0) & (rho <= 1.5)):
        raise InputError(f"white_reflectance must be finite values in (0, 1.5], got {rho}")
    return np.broadcast_to(rho, (bands,)).copy()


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
