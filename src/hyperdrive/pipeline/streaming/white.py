"""The cached white reference of one streamed camera and the per-frame reflectance it gives (eq. 11).

The white is predicted afresh only when the spectrum features move by more than a tolerance; for
each white and integration time the per-pixel gain ``g = (t_s/D) / (W − k·I_dark/D)`` is computed
once (float64, then float32), so a frame costs ``(I_raw − I_dark) · g`` — two float32 passes in
cache-sized chunks (:func:`hyperdrive.calibration.reflectance.apply_reflectance_gain`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.calibration.gain import (
    _abs_max,
    apply_reflectance_gain,
    check_dark_scaling,
    dark_denominator_scale,
    reflectance_gain,
)
from hyperdrive.errors import InputError
from hyperdrive.pipeline.streaming.records import WhiteModelLike

__all__ = ["WhiteState"]


class WhiteState:
    """Cached white reference of one camera and the factors of eq. 11 derived from it.

    Parameters
    ----------
    model : WhiteModelLike
        White model; ``model.preprocessing`` gives ``camera_saturation_count`` [counts],
        ``camera_base_integration_time_ms`` [ms] and ``camera_dark_norm`` (normalized dark, eq. 6).
    camera : str
        Camera name (for messages).
    dark_scaling : {"paper", "fixed"}
        How the dark term follows integration time (``calibration.reflectance.DARK_SCALINGS``).
    """

    def __init__(self, model: WhiteModelLike, camera: str, *, dark_scaling: str = "paper") -> None:
        check_dark_scaling(dark_scaling)
        self.dark_scaling = dark_scaling
        self.model = model
        self.camera = camera
        pp = model.preprocessing
        self.saturation = float(pp.camera_saturation_count)
        self.base_ms = float(pp.camera_base_integration_time_ms)
        self.dark = np.asarray(pp.camera_dark_norm, dtype=np.float32)
        self._dark_bound = _abs_max(self.dark) * self.saturation
        self.features: NDArray[np.float64] | None = None
        self.white: NDArray[np.float32] | None = None
        self._dark_counts64: NDArray[np.float64] | None = None
        self._dark_counts32: NDArray[np.float32] | None = None
        self._gain: tuple[float, NDArray[np.float32], float] | None = None
        # with a camera dark model the frame's own dark is subtracted and W − d_ref is the signal (k = 1)
        self._modelled = getattr(pp, "camera_dark", None) is not None
        self._frame_dark: dict[tuple[float, float | None], tuple[NDArray[np.float32], NDArray[np.float64], float]] = {}

    def spectrum_features(
        self, counts: NDArray[np.float64], t_ms: float, temperature_c: float | None = None
    ) -> NDArray[np.float64]:
        """The model's spectrum features (the quantity compared against ``tolerance``)."""
        pp = self.model.preprocessing
        feats = getattr(pp, "features", None)
        if feats is None:
            return counts / t_ms
        if temperature_c is not None and getattr(pp, "spectrometer_dark", None) is not None:
            return np.asarray(feats(counts, t_ms, temperature_c), dtype=np.float64).ravel()
        return np.asarray(feats(counts, t_ms), dtype=np.float64).ravel()

    def update(
        self, counts: NDArray[np.float64], t_ms: float, tolerance: float, *, temperature_c: float | None = None
    ) -> bool:
        """Predict a new white when the spectrum features moved more than ``tolerance``; True if so.

        ``temperature_c`` is the spectrometer's [°C] (used with a model's spectrometer dark model).
        """
        f = self.spectrum_features(counts, t_ms, temperature_c)
        if self.features is not None:
            ref = float(np.linalg.norm(self.features))
            if float(np.linalg.norm(f - self.features)) <= tolerance * max(ref, 1e-12):
                return False
        from_features = getattr(self.model, "predict_features", None)
        if callable(from_features) and hasattr(self.model.preprocessing, "features"):
            # features are already computed: skip predict()'s second pass over the spectrum
            white = np.asarray(from_features(f.astype(np.float32)[None, :])[0], dtype=np.float32)
        else:
            white = np.asarray(self.model.predict(counts, t_ms), dtype=np.float32)
        if white.ndim != 3 or (self.dark.ndim == 3 and white.shape != self.dark.shape):
            raise InputError(
                f"{self.camera}: white model returned shape {white.shape}, expected the camera cube {self.dark.shape}"
            )
        if self._dark_counts64 is None or self._dark_counts64.shape != white.shape:
            d64 = np.broadcast_to(self.dark.astype(np.float64) * self.saturation, white.shape)
            self._dark_counts64 = np.ascontiguousarray(d64)
            self._dark_counts32 = self._dark_counts64.astype(np.float32)
        self.features, self.white, self._gain = f, white, None
        return True

    def gain(self, t_ms: float) -> NDArray[np.float32]:
        """``(t_base/t_ms / D) / (W − dark)`` for the current white, NaN where ``W − dark ≤ 1e-6`` [1/counts]."""
        if self.white is None or self._dark_counts64 is None:
            raise InputError(f"{self.camera}: no white reference yet; pair the frame with a spectrum first")
        if self._gain is None or self._gain[0] != t_ms:
            g, _ = reflectance_gain(
                self._dark_counts64,
                self.white,
                saturation_count=self.saturation,
                scale=self.base_ms / t_ms,
                denominator_dark_scale=1.0
                if self._modelled
                else dark_denominator_scale(self.dark_scaling, self.base_ms / t_ms),
                return_mask=False,
                white_reflectance=getattr(self.model.preprocessing, "white_reflectance", None),
            )
            self._gain = (t_ms, g, _abs_max(g))
        return self._gain[1]

    def _dark_of_frame(self, t_ms: float, temperature_c: float | None) -> tuple[NDArray[Any], NDArray[Any], float]:
        """The modelled dark of a frame (float32, float64, max |dark|), cached per exposure and temperature."""
        key = (float(t_ms), None if temperature_c is None else round(float(temperature_c), 2))
        if key not in self._frame_dark:
            if len(self._frame_dark) > 16:
                self._frame_dark.clear()
            d32 = np.ascontiguousarray(self.model.preprocessing.camera_dark_at(t_ms, temperature_c), dtype=np.float32)
            self._frame_dark[key] = (d32, d32.astype(np.float64), _abs_max(d32))
        return self._frame_dark[key]

    def reflectance(
        self,
        raw: NDArray[Any],
        t_ms: float,
        *,
        out: NDArray[np.float32] | None = None,
        temperature_c: float | None = None,
    ) -> NDArray[np.float32]:
        """Eq. 11: ((I_raw/D_I − I_dark/D_I)·t_base/t_new) / (f(S) − k·I_dark/D_I), NaN where saturated/invalid.

        k = t_base/t_new for ``dark_scaling="paper"``, 1 for ``"fixed"``.

        Parameters
        ----------
        raw : (rows, cols, bands) ndarray
            Raw counts [counts].
        t_ms : float
            Integration time of ``raw`` [ms].
        out : (rows, cols, bands) float32 ndarray, optional
            Buffer to write into.
        temperature_c : float, optional
            Camera sensor temperature [°C]. With a camera dark model the frame's own dark at its exposure
            and temperature is subtracted and ``W − d_ref`` is the white signal (k = 1).

        Returns
        -------
        (rows, cols, bands) ndarray of float32 [unitless]
        """
        g = self.gain(t_ms)
        assert self._gain is not None
        assert self._dark_counts32 is not None
        assert self._dark_counts64 is not None
        a = np.asarray(raw)
        dark = self._dark_counts64 if a.dtype == np.float64 else self._dark_counts32
        dark_bound = self._dark_bound
        if self._modelled:
            d32, d64, dark_bound = self._dark_of_frame(t_ms, temperature_c)
            dark = d64 if a.dtype == np.float64 else d32
        res, _ = apply_reflectance_gain(
            a,
            dark,
            g,
            saturation_count=self.saturation,
            out=out,
            gain_bound=self._gain[2],
            dark_bound=dark_bound,
        )
        return res
