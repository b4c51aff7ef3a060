"""White-reference model interface and the preprocessing stored with every model.

A white-reference model is the paper's mapping f(S_norm,z, r, c) (eqs. 8, 11): from one
spectrometer reading it predicts the camera's white-reference cube. Every model holds a
:class:`Preprocessing` — the constants that turn a raw spectrum into model features (eqs. 3–7, 10)
— and implements :class:`WhiteModel`. Concrete models live in sibling modules and are listed in
:data:`hyperdrive.calibration.models.registry.WHITE_MODELS`.

Writing a new model (e.g. ``mlp``)::

    class MyModel(WhiteModel):
        kind = "mine"
        def __init__(self, preprocessing, params, *, config=None, metrics=None):
            super().__init__(preprocessing, config=config, metrics=metrics)
            self.params = params
        def predict_features(self, x): ...         # (n, n_bands) → (n, rows, cols, bands) float32
        def to_arrays(self): return {"params": self.params}
        @classmethod
        def from_arrays(cls, preprocessing, arrays, config): return cls(preprocessing, arrays["params"], config=config)
        @classmethod
        def fit(cls, data, *, config, show_progress=True): ...   # data: TrainingData

``from_arrays`` receives ``config`` (the stored training config); the loader sets ``metrics`` afterwards.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.calibration.models.fileformat import save_white_model
from hyperdrive.calibration.preprocessing import Preprocessing
from hyperdrive.errors import InputError

if TYPE_CHECKING:
    from hyperdrive.calibration.training import TrainingData

__all__ = ["Preprocessing", "WhiteModel", "frame_dark_and_white"]


def frame_dark_and_white(
    pp: Preprocessing, white: ArrayLike, integration_time_ms: float, temperature_c: float | None, dark_scaling: str
) -> tuple[NDArray[np.float32], NDArray[np.float32], str]:
    """The dark [counts] and white reference to pass to eq. 11 for one frame, and the dark scaling to use.

    Without a camera dark model: the model's reference dark, the white as predicted, ``dark_scaling``.
    With one: the frame's dark at its exposure [ms] and temperature [°C], and the white shifted so that
    ``W' − dark/D = W − d_ref`` (the white signal the model predicts), with ``"fixed"`` scaling, so that
    ``R = ρ · (I − dark) · t_s / (D · (W − d_ref))``.
    """
    w = np.asarray(white, dtype=np.float32)
    if pp.camera_dark is None:
        return pp.camera_dark_counts, w, dark_scaling
    dark = pp.camera_dark_at(integration_time_ms, temperature_c)
    shifted = w - pp.camera_dark_norm + dark / np.float32(pp.camera_saturation_count)
    return dark, shifted.astype(np.float32), "fixed"


class WhiteModel(ABC):
    """A white-reference model f(S, r, c) (paper eqs. 8, 11).

    Attributes
    ----------
    kind : str
        Registry name (``"mlr"``, ``"mlp"``, ``"lowrank"``).
    preprocessing : Preprocessing
        Feature constants.
    config : dict
        JSON-serialisable training configuration (method options, split, augmentation, seed).
    metrics : dict
        JSON-serialisable numbers filled in by training (e.g. validation errors, fit time).
    """

    kind: ClassVar[str]
    #: names of the method options ``train_white_model(..., **config)`` accepts for this kind
    options: ClassVar[frozenset[str]] = frozenset()
    #: spectrometer features this kind trains on unless asked otherwise ("nearest": the paper's eqs. 4–5)
    default_features: ClassVar[str] = "nearest"

    def __init__(
        self,
        preprocessing: Preprocessing,
        *,
        config: dict[str, Any] | None = None,
        metrics: dict[str, Any] | None = None,
    ) -> None:
        self.preprocessing = preprocessing
        self.config: dict[str, Any] = dict(config or {})
        self.metrics: dict[str, Any] = dict(metrics or {})

    @property
    def cube_shape(self) -> tuple[int, int, int]:
        """(rows, cols, bands) of the predicted white reference."""
        return self.preprocessing.cube_shape

    @abstractmethod
    def predict_features(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """White references from features.

        Parameters
        ----------
        x : (n, n_bands) ndarray of float32
            Features from :meth:`Preprocessing.features`.

        Returns
        -------
        (n, rows, cols, bands) ndarray of float32
            Normalized counts including dark at the base camera integration time.
        """

    def predict(
        self,
        spectrometer_counts: ArrayLike,
        spectrometer_integration_time_ms: float,
        temperature_c: float | None = None,
    ) -> NDArray[np.float32]:
        """White reference cube for one raw spectrum (the term f(·) of eq. 11).

        Parameters
        ----------
        spectrometer_counts : (n_pixels,) array_like
            Raw spectrum of the on-board spectrometer [counts].
        spectrometer_integration_time_ms : float
            Its integration time [ms].
        temperature_c : float, optional
            Spectrometer temperature [°C] (used when the model carries a spectrometer dark model;
            default the campaign's median temperature).

        Returns
        -------
        (rows, cols, bands) ndarray of float32
            White reference in normalized counts *including dark*, at the base camera integration
            time ``preprocessing.camera_base_integration_time_ms`` [unitless].

        Raises
        ------
        InputError
            Wrong length, NaN/inf or negative counts, a non-positive integration time or one whose
            scale factor ``t_base / t`` leaves float32's range (t ≲ 1e-38 ms), or a white reference
            that would not be finite (counts × scale beyond the model's range).
        """
        s = np.asarray(spectrometer_counts)
        if s.shape != (self.preprocessing.n_pixels,):
            raise InputError(
                f"spectrometer_counts must have shape ({self.preprocessing.n_pixels},) for spectrometer "
                f"{self.preprocessing.spectrometer!r}, got {s.shape}"
            )
        s = s.astype(np.float32, copy=False)
        if not np.all(np.isfinite(s)):
            raise InputError("spectrometer_counts contains NaN or inf; pass a raw spectrum [counts]")
        if np.any(s < 0):
            raise InputError("spectrometer_counts has negative values; raw counts are ≥ 0")
        try:
            t = float(spectrometer_integration_time_ms)
        except (TypeError, ValueError):
            raise InputError(
                f"spectrometer_integration_time_ms must be a number [ms], got {spectrometer_integration_time_ms!r}"
            ) from None
        if not (np.isfinite(t) and t > 0):
            raise InputError(f"spectrometer_integration_time_ms must be finite and > 0 ms, got {t}")
        with np.errstate(over="ignore", divide="ignore"):
            scale = np.float32(self.preprocessing.spectrometer_base_integration_time_ms) / np.float32(t)
        if not np.isfinite(scale):
            raise InputError(
                f"spectrometer_integration_time_ms={t} is too small: the time scale t_base / t is beyond float32; "
                "pass the integration time in ms"
            )
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported below, as an InputError
            temp = None if temperature_c is None else np.asarray([float(temperature_c)])
            x = self.preprocessing.features(s[None, :], np.asarray([t]), temp)
            white = self.predict_features(x)[0]
        if not np.all(np.isfinite(white)):
            raise InputError(
                f"the white reference for this spectrum at {t} ms is not finite (features up to {float(np.nanmax(x)):.3g}, "
                "beyond the model's range); check the spectrum's units [counts] and integration time [ms]"
            )
        return white

    def reflectance(
        self,
        camera_counts: ArrayLike,
        white: ArrayLike,
        *,
        integration_time_ms: float | None = None,
        dark_scaling: str = "paper",
        return_mask: bool = False,
        temperature_c: float | None = None,
    ) -> Any:
        """Eq. 11 for one raw cube of this model's camera, with the model's dark, saturation, base time and
        the certified reflectance of its white target.

        Shorthand for :func:`hyperdrive.calibration.reflectance.reflectance` with
        ``camera_dark_counts = camera_dark_norm · D_I``, ``saturation_count = D_I`` and
        ``base_integration_time_ms`` of the model.

        Parameters
        ----------
        camera_counts : (rows, cols, bands) array_like
            Raw (demosaiced) cube [counts].
        white : (rows, cols, bands) array_like
            White reference from :meth:`predict` [normalized counts].
        integration_time_ms : float, optional
            The cube's integration time [ms]; default: the model's base time.
        dark_scaling : {"paper", "fixed"}
            How the dark term follows integration time (:data:`hyperdrive.calibration.gain.DARK_SCALINGS`).
        return_mask : bool
            Also return the uint8 invalid-pixel mask.
        temperature_c : float, optional
            Camera sensor temperature of the cube [°C]. With a camera dark model the frame's own dark
            (exposure and temperature) is subtracted and ``dark_scaling`` does not apply.

        Returns
        -------
        (rows, cols, bands) ndarray of float32 [reflectance, unitless], NaN where invalid
            (and the mask with ``return_mask=True``).
        """
        from hyperdrive.calibration.reflectance import reflectance

        pp = self.preprocessing
        base = float(pp.camera_base_integration_time_ms)
        t = base if integration_time_ms is None else float(integration_time_ms)
        dark, white_ref, dark_scaling = frame_dark_and_white(pp, white, t, temperature_c, dark_scaling)
        return reflectance(
            camera_counts,
            dark,
            white_ref,
            saturation_count=float(pp.camera_saturation_count),
            integration_time_ms=t,
            base_integration_time_ms=base,
            return_mask=bool(return_mask),  # type: ignore[call-overload]
            dark_scaling=dark_scaling,
            white_reflectance=pp.white_reflectance,
        )

    @abstractmethod
    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """Parameters to store (name → array; names are plain identifiers)."""

    @classmethod
    @abstractmethod
    def from_arrays(cls, preprocessing: Preprocessing, arrays: dict[str, NDArray[Any]], config: dict[str, Any]) -> Self:
        """Rebuild a model from :meth:`to_arrays` output (raise KeyError/ValueError on missing/bad arrays)."""

    @classmethod
    @abstractmethod
    def fit(cls, data: TrainingData, *, config: dict[str, Any], show_progress: bool = True) -> Self:
        """Train on ``data`` (a :class:`~hyperdrive.calibration.training.TrainingData`)."""

    def size_bytes_per_pixel(self) -> float:
        """Stored parameter bytes per camera pixel (Table III "model size/pixel") [bytes]."""
        rows, cols, _ = self.cube_shape
        return float(sum(np.asarray(a).nbytes for a in self.to_arrays().values())) / float(rows * cols)

    def save(self, path: str | Path) -> Path:
        """Write the model to one ``.npz`` file (atomic; see :mod:`~hyperdrive.calibration.models.fileformat`)."""
        return save_white_model(self, path)

    def __repr__(self) -> str:
        rows, cols, bands = self.cube_shape
        return f"<{type(self).__name__} kind={self.kind!r} {self.preprocessing.camera}/{self.preprocessing.spectrometer} {rows}×{cols}×{bands}>"
