"""Reflectance from raw counts, dark captures and a white reference (paper eqs. 1, 9, 11).

With ``t_s = t_base / t_new`` (eq. 10) and the normalized white reference W of a model
(normalized counts including dark at ``t_base``, eq. 8), eq. 11 reads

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

import copy
from typing import Any, Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive._kernels import kernel
from hyperdrive.calibration.gain import (
    _FUSED_RAW_DTYPES,
    DARK_SCALINGS,
    DENOMINATOR_EPS,
    INVALID_DENOMINATOR,
    INVALID_INPUT,
    INVALID_SATURATED,
    _abs_max,
    _dark,
    _finish,
    _fusable,
    _fused_apply,
    _gain_is_narrow,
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
    """Eq. 11 prepared for one dark and one white reference: each frame then costs two float32 passes.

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
        # the last frame dark passed to __call__ (held, so ``is`` identifies it) and its max |dark|
        self._frame_dark_bound: tuple[NDArray[Any], float] | None = None

    def with_white(self, white: ArrayLike) -> ReflectanceOperator:
        """This operator for another white reference of the same shape (a new prediction).

        The dark and its bounds are shared with this operator; the gain is computed anew when first needed.
        """
        w = _numeric(np.asarray(white), "white")
        if w.shape != self.shape:
            raise InputError(f"white must have the operator's shape {self.shape}, got {w.shape}")
        op = copy.copy(self)
        op._white = w
        op._t_ms, op._gain, op._mask, op._gain_bound = None, None, None, None
        return op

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
        dark_counts: NDArray[Any] | None = None,
    ) -> Any:
        """Reflectance of one raw cube (eq. 11).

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
        dark_counts : (rows, cols, bands) ndarray, optional
            The frame's own dark to subtract instead of the reference dark (a camera dark model; the
            gain keeps the reference dark) [counts]: float32, or float64 for float64 counts. Pass the
            same array object for frames of one exposure, so that its bound is computed once.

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
        if dark_counts is not None and dark_counts.shape != self.shape:
            raise InputError(f"dark_counts must have the cube's shape {self.shape}, got {dark_counts.shape}")
        g, static = self.gain(integration_time_ms, with_mask=return_mask)
        if not return_mask:
            res = np.empty(self.shape, dtype=np.float32) if out is None else out
            fused_dark = self._dark32 if dark_counts is None else np.asarray(dark_counts)
            if _fused_apply(raw, fused_dark, g, self.saturation_count, res):
                return res
        dark: NDArray[np.floating[Any]] = self._dark32
        if raw.dtype == np.float64:
            if self._dark64 is None:
                self._dark64 = self._dark.astype(np.float64, copy=False)
            dark = self._dark64
        if raw.dtype.kind != "f":
            if self._gain_bound is None:
                self._gain_bound = _abs_max(g)
            if self._dark_bound is None:
                self._dark_bound = _abs_max(self._dark32)
        dark_bound = self._dark_bound
        if dark_counts is not None:
            dark = dark_counts
            if raw.dtype.kind != "f":
                if self._frame_dark_bound is None or self._frame_dark_bound[0] is not dark_counts:
                    self._frame_dark_bound = (dark_counts, _abs_max(dark_counts))
                dark_bound = self._frame_dark_bound[1]
        res, mask = apply_reflectance_gain(
            raw,
            dark,
            g,
            saturation_count=self.saturated_at,
            out=out,
            static_mask=static,
            return_mask=return_mask,
            gain_bound=self._gain_bound,
            dark_bound=dark_bound,
        )
        return (res, mask) if return_mask else res

    def _once(self, raw: NDArray[Any], integration_time_ms: float) -> NDArray[np.float32] | None:
        """The gain and its application fused in one pass, for a single frame; None when it does not apply.

        Computes what :meth:`gain` and :meth:`__call__` compute, with the same float32 operations
        in the same order (the gain is not stored): the one-shot :func:`reflectance` path.
        """
        t = _positive(integration_time_ms, "integration_time_ms")
        ts = self.base_integration_time_ms / t
        a = ts / self.saturation_count
        k = dark_denominator_scale(self.dark_scaling, ts) / self.saturation_count
        w, dk = self._white, self._dark32
        if raw.dtype not in _FUSED_RAW_DTYPES or w.dtype != np.float32 or dk.dtype != np.float32:
            return None
        if not (_gain_is_narrow(np.dtype(self._dark.dtype), w.dtype, a, k) and _fusable(raw, w, dk)):
            return None
        rho = self.white_reflectance
        fn = kernel("reflectance_once_flat" if rho is None else "reflectance_once")
        if fn is None:
            return None
        res = np.empty(self.shape, dtype=np.float32)
        consts = (np.float32(a), np.float32(-k), np.float32(DENOMINATOR_EPS), np.float32(self.saturation_count))
        flat = (raw.reshape(-1), dk.reshape(-1), w.reshape(-1))
        if rho is None:
            fn(*flat, *consts, res.reshape(-1))
        else:
            fn(*flat, rho.astype(np.float32), *consts, res.reshape(-1))
        return res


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
    """Reflectance cube from a raw cube and a predicted white reference (paper eq. 11).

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
        ``"paper"`` (default): eq. 11 as printed, dark × t_s in numerator and denominator;
        ``"fixed"``: the dark is a bias independent of integration time (:data:`DARK_SCALINGS`).
    white_reflectance : float or (bands,) array_like, optional
        Certified reflectance ρ of the white target the model learned [unitless]; R is multiplied by
        it (``model.preprocessing.white_reflectance``). None: 1, eq. 11 as printed.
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
    if not return_mask:
        res = op._once(raw, integration_time_ms)
        if res is not None:
            return res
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


def _broadcast_dark(dark: ArrayLike, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    """A dark (broadcastable to ``shape``, or a stack of such along a leading axis → its minimum) as float64."""
    d = _numeric(np.asarray(dark), name)
    if d.ndim == len(shape) + 1:
        if d.shape[0] == 0:
            raise InputError(f"{name} stack is empty; pass at least one dark capture")
        d = np.min(d, axis=0)  # in the stack's own dtype: no float64 copy of the whole stack
    return _broadcast(d, shape, name)


def _broadcast(a: ArrayLike, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=np.float64)
    try:
        return np.broadcast_to(arr, shape)
    except ValueError:
        raise InputError(f"{name} of shape {arr.shape} does not broadcast against the cube {shape}") from None


def minmax_reflectance(
    counts: ArrayLike,
    dark: ArrayLike,
    white_counts: ArrayLike,
    *,
    white_dark: ArrayLike | None = None,
    white_scale: ArrayLike = 1.0,
    white_reflectance: ArrayLike | None = None,
    saturation_count: float | None = None,
    return_mask: bool = False,
) -> Any:
    """Naive min–max reflectance with a fixed white capture (paper eq. 1), the baseline.

    ``R = ρ · (I − D) / ((W − D_W) · s)``: eq. 1 as printed is ``ρ = s = 1`` and ``D_W = D``; a white
    taken at another exposure (or under another sky) is rescaled by ``s`` (e.g. ``t_I / t_W``).

    Parameters
    ----------
    counts : (..., bands) array_like
        Raw cube [counts].
    dark : array_like
        Dark of ``counts`` [counts]: broadcastable to the cube, or a stack of such along a leading
        axis (→ its per-pixel minimum).
    white_counts : array_like, broadcastable to the cube
        Raw counts of a white target, e.g. a (bands,) Spectralon reading or a whole cube [counts].
    white_dark : array_like, optional
        Dark of ``white_counts`` [counts] (same forms as ``dark``); default ``dark``.
    white_scale : float or array_like, broadcastable to the cube
        Factor ``s`` on the white signal [unitless].
    white_reflectance : float or (bands,) array_like, optional
        Certified reflectance ρ of the white target [unitless]; default 1.
    saturation_count : float, optional
        Raw counts at or above it are NaN (``INVALID_SATURATED``) [counts].
    return_mask : bool
        Also return the uint8 bit mask (``INVALID_DENOMINATOR``, ``INVALID_INPUT``, ``INVALID_SATURATED``).

    Returns
    -------
    (..., bands) ndarray of float32
        Reflectance [unitless]; NaN where the denominator ≤ :data:`DENOMINATOR_EPS` counts or an
        input is not finite (and the mask with ``return_mask``).

    Examples
    --------
    >>> minmax_reflectance([[150.0, 10.0]], 50.0, [250.0, 10.0]).tolist()
    [[0.5, nan]]
    """
    raw = np.asarray(counts, dtype=np.float64)
    if raw.ndim == 0:
        raise InputError("counts must be a (..., bands) cube, got a scalar")
    dk = _broadcast_dark(dark, raw.shape, "dark")
    dk_w = dk if white_dark is None else _broadcast_dark(white_dark, raw.shape, "white_dark")
    w = _broadcast(white_counts, raw.shape, "white_counts")
    bad = ~(np.isfinite(raw) & np.isfinite(dk) & np.isfinite(dk_w) & np.isfinite(w))
    mask = np.where(bad, INVALID_INPUT, np.uint8(0)).astype(np.uint8)
    if saturation_count is not None:
        mask[raw >= _positive(saturation_count, "saturation_count")] |= INVALID_SATURATED
    with np.errstate(invalid="ignore", over="ignore"):
        num = raw - dk
        rho = _white_reflectance(white_reflectance, raw.shape[-1])
        if rho is not None:
            num = num * rho
        out = _finish(num, (w - dk_w) * np.asarray(white_scale, dtype=np.float64), mask)
    return (out, mask) if return_mask else out
