"""White-reference model interface and the preprocessing stored with every model.

A white-reference model is the paper's mapping f(S_norm,z, r, c) (eqs. 11, 19): from one
spectrometer reading it predicts the camera's white-reference cube. Every model holds a
:class:`Preprocessing` — the constants that turn a raw spectrum into model features (eqs. 6–10, 12)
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
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.calibration.normalize import dark_reference
from hyperdrive.calibration.wavelengths import nearest_indices
from hyperdrive.errors import InputError

if TYPE_CHECKING:
    from hyperdrive.calibration.training import TrainingData
    from hyperdrive.io.campaign import Campaign

__all__ = ["Preprocessing", "WhiteModel"]

#: dark captures read at once when computing the dark reference
_DARK_BLOCK = 16


@dataclass(frozen=True, eq=False)
class Preprocessing:
    """Constants that turn a raw spectrum into features, stored inside every model file.

    Attributes
    ----------
    camera, spectrometer : str
        Device names.
    band_wavelength_nm : (n_bands,) ndarray
        Camera band centres [nm].
    spectrometer_wavelength_nm : (n_pixels,) ndarray
        Spectrometer pixel centres [nm].
    mapping_index : (n_bands,) ndarray of int64
        Spectrometer pixel nearest to each camera band (eqs. 6–7).
    camera_saturation_count, spectrometer_saturation_count : float
        D_I and D_S [counts] (eq. 8).
    camera_base_integration_time_ms, spectrometer_base_integration_time_ms : float
        t_base of each device [ms] (eq. 12).
    camera_dark_norm : (rows, cols, bands) ndarray of float32
        ``min over camera darks / D_I`` [unitless] (eq. 10).
    spectrometer_dark_norm : (n_pixels,) ndarray of float32
        ``min over spectrometer darks / D_S`` [unitless] (eq. 9).
    """

    camera: str
    spectrometer: str
    band_wavelength_nm: NDArray[np.float64]
    spectrometer_wavelength_nm: NDArray[np.float64]
    mapping_index: NDArray[np.int64]
    camera_saturation_count: float
    spectrometer_saturation_count: float
    camera_base_integration_time_ms: float
    spectrometer_base_integration_time_ms: float
    camera_dark_norm: NDArray[np.float32]
    spectrometer_dark_norm: NDArray[np.float32]

    def __post_init__(self) -> None:
        nb, npx = self.band_wavelength_nm.shape[0], self.spectrometer_wavelength_nm.shape[0]
        problems = []
        if self.mapping_index.shape != (nb,) or np.any(self.mapping_index < 0) or np.any(self.mapping_index >= npx):
            problems.append(f"mapping_index must be ({nb},) ints in [0, {npx})")
        if self.camera_dark_norm.ndim != 3 or self.camera_dark_norm.shape[2] != nb:
            problems.append(f"camera_dark_norm must be (rows, cols, {nb}), got {self.camera_dark_norm.shape}")
        if self.spectrometer_dark_norm.shape != (npx,):
            problems.append(f"spectrometer_dark_norm must be ({npx},), got {self.spectrometer_dark_norm.shape}")
        for name in (
            "camera_saturation_count",
            "spectrometer_saturation_count",
            "camera_base_integration_time_ms",
            "spectrometer_base_integration_time_ms",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                problems.append(f"{name} must be finite and > 0, got {v}")
        if problems:
            raise InputError("invalid preprocessing: " + "; ".join(problems))

    @property
    def n_bands(self) -> int:
        """Number of camera bands (= number of features)."""
        return int(self.band_wavelength_nm.shape[0])

    @property
    def n_pixels(self) -> int:
        """Number of spectrometer pixels."""
        return int(self.spectrometer_wavelength_nm.shape[0])

    @property
    def cube_shape(self) -> tuple[int, int, int]:
        """(rows, cols, bands) of the white reference."""
        r, c, b = self.camera_dark_norm.shape
        return int(r), int(c), int(b)

    @property
    def camera_dark_counts(self) -> NDArray[np.float32]:
        """The camera dark reference in raw counts, ``camera_dark_norm · D_I`` (rows, cols, bands) float32 [counts]."""
        return np.asarray(self.camera_dark_norm, np.float32) * np.float32(self.camera_saturation_count)

    def features(
        self, spectrometer_counts: ArrayLike, spectrometer_integration_time_ms: ArrayLike
    ) -> NDArray[np.float32]:
        """Model features from raw spectra (eqs. 8–9, 12, 19).

        ``max(0, S/D_S − S_dark/D_S) · (t_base,S / t_S)`` sampled at ``mapping_index``.

        Parameters
        ----------
        spectrometer_counts : (..., n_pixels) array_like
            Raw spectra [counts].
        spectrometer_integration_time_ms : (...) array_like
            Their integration times [ms], broadcast against the leading dims.

        Returns
        -------
        (..., n_bands) ndarray of float32
        """
        s = np.asarray(spectrometer_counts, dtype=np.float32)[..., self.mapping_index]
        t = np.asarray(spectrometer_integration_time_ms, dtype=np.float32)
        d_s = np.float32(self.spectrometer_saturation_count)
        dark = self.spectrometer_dark_norm[self.mapping_index]
        z = np.maximum(s / d_s - dark, np.float32(0.0))
        scale = np.float32(self.spectrometer_base_integration_time_ms) / t
        return (z * scale[..., None]).astype(np.float32, copy=False)

    @classmethod
    def from_campaign(cls, campaign: Campaign) -> Preprocessing:
        """Derive the constants from a campaign (darks streamed; base times = median integration times)."""
        mapping = nearest_indices(campaign.spectrometer_wavelength_nm, campaign.band_wavelength_nm)
        cam_min: NDArray[np.float32] | None = None
        for darks in campaign.dark_blocks(_DARK_BLOCK):
            block = dark_reference(darks)
            cam_min = block if cam_min is None else np.minimum(cam_min, block)
        assert cam_min is not None
        spec_min = dark_reference(campaign.load_small("spectrometer_dark_counts"))
        d_i, d_s = campaign.camera_saturation_count, campaign.spectrometer_saturation_count
        return cls(
            camera=campaign.camera,
            spectrometer=campaign.spectrometer,
            band_wavelength_nm=campaign.band_wavelength_nm,
            spectrometer_wavelength_nm=campaign.spectrometer_wavelength_nm,
            mapping_index=mapping,
            camera_saturation_count=d_i,
            spectrometer_saturation_count=d_s,
            camera_base_integration_time_ms=float(
                np.median(campaign.load_small("camera_integration_time_ms").astype(np.float64))
            ),
            spectrometer_base_integration_time_ms=float(
                np.median(campaign.load_small("spectrometer_integration_time_ms").astype(np.float64))
            ),
            camera_dark_norm=(cam_min / np.float32(d_i)).astype(np.float32),
            spectrometer_dark_norm=(spec_min / np.float32(d_s)).astype(np.float32),
        )

    # -- storage (used by fileformat) ---------------------------------------------------------------
    def to_metadata(self) -> dict[str, Any]:
        """JSON-able scalars and small vectors (the dark references go to :meth:`to_arrays`)."""
        return {
            "camera": self.camera,
            "spectrometer": self.spectrometer,
            "band_wavelength_nm": [float(v) for v in self.band_wavelength_nm],
            "spectrometer_wavelength_nm": [float(v) for v in self.spectrometer_wavelength_nm],
            "mapping_index": [int(v) for v in self.mapping_index],
            "camera_saturation_count": self.camera_saturation_count,
            "spectrometer_saturation_count": self.spectrometer_saturation_count,
            "camera_base_integration_time_ms": self.camera_base_integration_time_ms,
            "spectrometer_base_integration_time_ms": self.spectrometer_base_integration_time_ms,
        }

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """The dark references."""
        return {"camera_dark_norm": self.camera_dark_norm, "spectrometer_dark_norm": self.spectrometer_dark_norm}

    @classmethod
    def from_metadata(cls, meta: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> Preprocessing:
        """Inverse of :meth:`to_metadata` + :meth:`to_arrays` (raises KeyError/TypeError/ValueError)."""
        return cls(
            camera=str(meta["camera"]),
            spectrometer=str(meta["spectrometer"]),
            band_wavelength_nm=np.asarray(meta["band_wavelength_nm"], dtype=np.float64),
            spectrometer_wavelength_nm=np.asarray(meta["spectrometer_wavelength_nm"], dtype=np.float64),
            mapping_index=np.asarray(meta["mapping_index"], dtype=np.int64),
            camera_saturation_count=float(meta["camera_saturation_count"]),
            spectrometer_saturation_count=float(meta["spectrometer_saturation_count"]),
            camera_base_integration_time_ms=float(meta["camera_base_integration_time_ms"]),
            spectrometer_base_integration_time_ms=float(meta["spectrometer_base_integration_time_ms"]),
            camera_dark_norm=np.asarray(arrays["camera_dark_norm"], dtype=np.float32),
            spectrometer_dark_norm=np.asarray(arrays["spectrometer_dark_norm"], dtype=np.float32),
        )


class WhiteModel(ABC):
    """A white-reference model f(S, r, c) (paper eqs. 11, 19).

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

    def predict(self, spectrometer_counts: ArrayLike, spectrometer_integration_time_ms: float) -> NDArray[np.float32]:
        """White reference cube for one raw spectrum (the term f(·) of eqs. 13/19).

        Parameters
        ----------
        spectrometer_counts : (n_pixels,) array_like
            Raw spectrum of the on-board spectrometer [counts].
        spectrometer_integration_time_ms : float
            Its integration time [ms].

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
            x = self.preprocessing.features(s[None, :], np.asarray([t]))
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
    ) -> Any:
        """Eq. 19 for one raw cube of this model's camera, with the model's dark, saturation and base time.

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

        Returns
        -------
        (rows, cols, bands) ndarray of float32 [reflectance, unitless], NaN where invalid
            (and the mask with ``return_mask=True``).
        """
        from hyperdrive.calibration.reflectance import reflectance

        pp = self.preprocessing
        base = float(pp.camera_base_integration_time_ms)
        return reflectance(
            camera_counts,
            pp.camera_dark_counts,
            white,
            saturation_count=float(pp.camera_saturation_count),
            integration_time_ms=base if integration_time_ms is None else float(integration_time_ms),
            base_integration_time_ms=base,
            return_mask=bool(return_mask),  # type: ignore[call-overload]
            dark_scaling=dark_scaling,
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
        from hyperdrive.calibration.models.fileformat import save_white_model

        return save_white_model(self, path)

    def __repr__(self) -> str:
        rows, cols, bands = self.cube_shape
        return f"<{type(self).__name__} kind={self.kind!r} {self.preprocessing.camera}/{self.preprocessing.spectrometer} {rows}×{cols}×{bands}>"
