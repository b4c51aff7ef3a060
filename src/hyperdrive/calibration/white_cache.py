"""The white reference of one camera, predicted anew only when the spectrum moves (paper eqs. 8, 11).

The paper notes that "the solar spectrum does not change on a per-minute basis": a white reference
``f(S)`` predicted from one spectrum serves the frames that follow while the spectrum stays close.
:class:`WhiteCache` is that reuse, for ``hyperdrive calibrate`` (batch), the streaming
:class:`~hyperdrive.pipeline.streaming.Calibrator` and the Dask calibration alike.

``spectrum_tolerance`` has one meaning everywhere: the white is predicted anew when the model's
spectrum features ``x`` (:meth:`~hyperdrive.calibration.preprocessing.Preprocessing.features`: dark
removed, normalised, scaled to the base integration time; ``counts / t`` for a model without them)
moved by more than the tolerance in relative L2 norm since the last prediction,

    ‖x − x_prev‖₂ > tolerance · max(‖x_prev‖₂, 1e-12),

so 0 predicts for every new spectrum (an identical one still reuses the white). Features, not raw
counts, are compared so that a change of spectrometer integration time or temperature alone is
judged by what it does to the model's input.

The cache takes the spectrum as an array: a caller may transform it first (e.g. a tile attitude
correction) and look the white up with the result. For the frames it serves, :meth:`WhiteCache.reflectance`
applies eq. 11 through a :class:`~hyperdrive.calibration.reflectance.ReflectanceOperator` prepared for
the current white (its per-pixel gain is computed once per white and integration time).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.calibration.gain import check_dark_scaling
from hyperdrive.calibration.reflectance import ReflectanceOperator
from hyperdrive.errors import InputError

__all__ = ["WhiteCache", "check_spectrum_tolerance", "spectrum_moved"]

#: feature norms below this count as zero when the tolerance is scaled [feature units]
_NORM_FLOOR = 1e-12
#: modelled frame darks kept per camera (exposure, temperature) before the cache is cleared [darks]
_MAX_FRAME_DARKS = 16


def check_spectrum_tolerance(tolerance: float) -> float:
    """``tolerance`` as a float if it is finite and ≥ 0; InputError otherwise."""
    try:
        t = float(tolerance)
    except (TypeError, ValueError):
        raise InputError(f"spectrum_tolerance must be a number ≥ 0, got {tolerance!r}") from None
    if not (np.isfinite(t) and t >= 0):
        raise InputError(f"spectrum_tolerance must be finite and ≥ 0, got {tolerance}")
    return t


def spectrum_moved(features: NDArray[Any], previous: NDArray[Any] | None, tolerance: float) -> bool:
    """True when ``features`` moved more than ``tolerance`` (relative L2) from ``previous``, or there is none.

    Parameters
    ----------
    features, previous : (n_bands,) ndarray
        Spectrum features now and at the last prediction [feature units].
    tolerance : float
        Relative L2 change that is still "the same spectrum" [unitless].

    Examples
    --------
    >>> spectrum_moved(np.array([1.0, 1.0]), np.array([1.0, 1.001]), 0.01)
    False
    """
    if previous is None or previous.shape != features.shape:
        return True
    ref = float(np.linalg.norm(previous))
    return float(np.linalg.norm(features - previous)) > tolerance * max(ref, _NORM_FLOOR)


class WhiteCache:
    """The white reference of one camera's model, reused while the spectrum features stay within a tolerance.

    Parameters
    ----------
    model : WhiteModel or duck-typed
        ``model.predict(counts, t_ms[, temperature_c])`` and ``model.preprocessing`` with
        ``camera_saturation_count`` [counts], ``camera_base_integration_time_ms`` [ms],
        ``camera_dark_norm`` (eq. 6) and optionally ``features``, ``spectrometer_dark``,
        ``camera_dark`` (a camera dark model) and ``white_reflectance``.
    tolerance : float
        ``spectrum_tolerance`` (module docstring) [unitless].
    camera : str
        Camera name, for messages.
    dark_scaling : {"paper", "fixed"}
        How the dark term follows integration time in :meth:`reflectance`
        (:data:`hyperdrive.calibration.gain.DARK_SCALINGS`).

    Attributes
    ----------
    white : (rows, cols, bands) ndarray of float32 or None
        The current white reference [normalized counts incl. dark, at the base time].
    predicted : int
        Whites predicted so far.

    Examples
    --------
    >>> cache = WhiteCache(model, tolerance=0.01, camera="vnir")  # doctest: +SKIP
    >>> if cache.update(spectrum, 5.0):  # doctest: +SKIP
    ...     print("new white")
    >>> rho = cache.reflectance(cube, 12.0)  # doctest: +SKIP
    """

    def __init__(self, model: Any, *, tolerance: float = 0.0, camera: str = "camera", dark_scaling: str = "paper"):
        self.model = model
        self.tolerance = check_spectrum_tolerance(tolerance)
        self.camera = camera
        self.dark_scaling = check_dark_scaling(dark_scaling)
        pp = model.preprocessing
        self.saturation_count = float(pp.camera_saturation_count)
        self.base_integration_time_ms = float(pp.camera_base_integration_time_ms)
        #: normalized camera dark (eq. 6) [unitless]
        self.dark_norm = np.asarray(pp.camera_dark_norm, dtype=np.float32)
        # with a camera dark model the frame's own dark is subtracted and W − d_ref is the signal (k = 1)
        self._modelled = getattr(pp, "camera_dark", None) is not None
        self.features: NDArray[np.float64] | None = None
        self.white: NDArray[np.float32] | None = None
        self.predicted = 0
        # the operator prepared for ``_operator_white`` (kept across whites: it holds the dark and its bounds)
        self._operator: ReflectanceOperator | None = None
        self._operator_white: NDArray[np.float32] | None = None
        self._frame_dark: dict[tuple[float, float | None], tuple[NDArray[np.float32], NDArray[np.float64]]] = {}

    def _uses_temperature(self, temperature_c: float | None) -> bool:
        return temperature_c is not None and getattr(self.model.preprocessing, "spectrometer_dark", None) is not None

    def spectrum_features(
        self, counts: NDArray[Any], integration_time_ms: float, temperature_c: float | None = None
    ) -> NDArray[np.float64]:
        """The model's features of one spectrum, the quantity ``tolerance`` applies to (1-D float64)."""
        feats = getattr(self.model.preprocessing, "features", None)
        if feats is None:
            return np.asarray(counts, dtype=np.float64) / integration_time_ms
        if self._uses_temperature(temperature_c):
            return np.asarray(feats(counts, integration_time_ms, temperature_c), dtype=np.float64).ravel()
        return np.asarray(feats(counts, integration_time_ms), dtype=np.float64).ravel()

    def update(self, spectrum: NDArray[Any], integration_time_ms: float, *, temperature_c: float | None = None) -> bool:
        """Predict a new white if the spectrum moved more than the tolerance; True if it did.

        Parameters
        ----------
        spectrum : (n_pixels,) ndarray
            Spectrometer counts of the white tile, as the caller wants them looked up [counts].
        integration_time_ms : float
            Its integration time [ms].
        temperature_c : float, optional
            Spectrometer temperature [°C], used with a model's spectrometer dark model.

        Raises
        ------
        InputError
            The model's own errors (bad spectrum), or a white of another shape than the camera's dark.
        """
        f = self.spectrum_features(spectrum, integration_time_ms, temperature_c)
        if not spectrum_moved(f, self.features, self.tolerance):
            return False
        if self._uses_temperature(temperature_c):
            white = self.model.predict(spectrum, integration_time_ms, temperature_c)
        else:
            white = self.model.predict(spectrum, integration_time_ms)
        white = np.asarray(white, dtype=np.float32)
        if white.ndim != 3 or (self.dark_norm.ndim == 3 and white.shape != self.dark_norm.shape):
            raise InputError(
                f"{self.camera}: white model returned shape {white.shape}, expected the camera cube {self.dark_norm.shape}"
            )
        self.features, self.white = f, white
        self.predicted += 1
        return True

    def lookup(
        self, spectrum: NDArray[Any], integration_time_ms: float, *, temperature_c: float | None = None
    ) -> tuple[NDArray[np.float32], bool]:
        """``(white, reused)`` for one spectrum: :meth:`update`, then the current white and whether it was kept."""
        reused = not self.update(spectrum, integration_time_ms, temperature_c=temperature_c)
        assert self.white is not None  # update() always leaves a white
        return self.white, reused

    def _current_operator(self) -> ReflectanceOperator:
        white = self.white
        if white is None:
            raise InputError(f"{self.camera}: no white reference yet; pair the frame with a spectrum first")
        op = self._operator
        if op is not None and self._operator_white is white:
            return op
        if op is not None and op.shape == white.shape:
            op = op.with_white(white)  # the dark and its bounds are kept
        else:
            dark = np.broadcast_to(self.dark_norm.astype(np.float64) * self.saturation_count, white.shape)
            op = ReflectanceOperator(
                np.ascontiguousarray(dark),
                white,
                saturation_count=self.saturation_count,
                base_integration_time_ms=self.base_integration_time_ms,
                dark_scaling="fixed" if self._modelled else self.dark_scaling,
                white_reflectance=getattr(self.model.preprocessing, "white_reflectance", None),
            )
        self._operator, self._operator_white = op, white
        return op

    def _dark_of_frame(self, integration_time_ms: float, temperature_c: float | None) -> tuple[NDArray[Any], ...]:
        """The modelled dark of a frame (float32, float64) [counts], kept per exposure and temperature."""
        key = (float(integration_time_ms), None if temperature_c is None else round(float(temperature_c), 2))
        if key not in self._frame_dark:
            if len(self._frame_dark) > _MAX_FRAME_DARKS:
                self._frame_dark.clear()
            pp = self.model.preprocessing
            d32 = np.ascontiguousarray(pp.camera_dark_at(integration_time_ms, temperature_c), dtype=np.float32)
            self._frame_dark[key] = (d32, d32.astype(np.float64))
        return self._frame_dark[key]

    def reflectance(
        self,
        raw: NDArray[Any],
        integration_time_ms: float,
        *,
        temperature_c: float | None = None,
        out: NDArray[np.float32] | None = None,
    ) -> NDArray[np.float32]:
        """Eq. 11 with the current white: ``((I_raw − I_dark)/D · t_s) / (W − k·I_dark/D)``, NaN where invalid.

        ``k = t_s`` for ``dark_scaling="paper"``, 1 for ``"fixed"``. With a camera dark model the
        frame's own dark at its exposure and temperature is subtracted and ``W − d_ref`` is the
        white signal (k = 1).

        Parameters
        ----------
        raw : (rows, cols, bands) ndarray
            Raw counts [counts].
        integration_time_ms : float
            Integration time of ``raw`` [ms].
        temperature_c : float, optional
            Camera sensor temperature [°C] (used with a camera dark model).
        out : (rows, cols, bands) float32 ndarray, optional
            Buffer to write into.

        Returns
        -------
        (rows, cols, bands) ndarray of float32 [unitless]
        """
        op = self._current_operator()
        dark = None
        if self._modelled:
            d32, d64 = self._dark_of_frame(integration_time_ms, temperature_c)
            dark = d64 if np.asarray(raw).dtype == np.float64 else d32
        return op(raw, integration_time_ms=integration_time_ms, out=out, dark_counts=dark)
