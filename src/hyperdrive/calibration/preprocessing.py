"""Constants that turn a raw spectrum into white-model features, stored in every model file.

Two feature kinds (:data:`FEATURE_KINDS`):

``"nearest"``
    The paper's (eqs. 4–5): the spectrometer pixel nearest to each camera band centre.
``"response"``
    Ours, beyond the paper: the whole spectrometer spectrum weighted by each camera band's real
    spectral response from the vendor XML, out-of-band lobes included
    (:func:`~hyperdrive.calibration.wavelengths.response_weights`). Nearest pixels miss most of the
    940.9 nm and 1383.3 nm bands' signal, which comes from more than 30 nm away.

Models predict the white target as the camera saw it; reflectance multiplies by the target's
certified reflectance (``white_reflectance``, 0.99 for Spectralon by default), which every
reflectance path takes from the model (:func:`~hyperdrive.calibration.reflectance.reflectance`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.calibration.attitude import TileCorrection
from hyperdrive.calibration.dark import DarkModel, fit_dark_model
from hyperdrive.calibration.normalize import dark_reference
from hyperdrive.calibration.wavelengths import nearest_indices, response_weights
from hyperdrive.errors import InputError

if TYPE_CHECKING:
    from hyperdrive.io.campaign import Campaign

__all__ = ["DARK_MODES", "DEFAULT_WHITE_REFLECTANCE", "FEATURE_KINDS", "Preprocessing"]

#: dark captures read at once when computing the dark reference
_DARK_BLOCK = 16
#: feature kinds accepted by :meth:`Preprocessing.from_campaign`
FEATURE_KINDS = ("nearest", "response")
#: dark modes accepted by :meth:`Preprocessing.from_campaign`
DARK_MODES = ("auto", "model", "min")
#: certified reflectance of a Spectralon white target (Labsphere, 99 %) [unitless]
DEFAULT_WHITE_REFLECTANCE = 0.99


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
        Spectrometer pixel nearest to each camera band (eqs. 4–5).
    camera_saturation_count, spectrometer_saturation_count : float
        D_I and D_S [counts] (eq. 3).
    camera_base_integration_time_ms, spectrometer_base_integration_time_ms : float
        t_base of each device [ms] (eq. 10).
    camera_dark_norm : (rows, cols, bands) ndarray of float32
        ``min over camera darks / D_I`` [unitless] (eq. 7).
    spectrometer_dark_norm : (n_pixels,) ndarray of float32
        ``min over spectrometer darks / D_S`` [unitless] (eq. 6).
    feature_weights : (n_bands, n_pixels) ndarray of float32, optional
        Response weights of ``"response"`` features; None for the paper's nearest pixels.
    white_reflectance : (n_bands,) ndarray of float64, optional
        Certified reflectance of the campaign's white target per band [unitless]; reflectance is
        ``ρ · (I − D) / (W − D)``. None (files of earlier versions, or the paper's eq. 11): 1.
    camera_dark, spectrometer_dark : DarkModel, optional
        Darks in exposure and temperature (:mod:`hyperdrive.calibration.dark`; the spectrometer's as a
        (1, 1, n_pixels) model). With them, features subtract the spectrometer dark at the reading's
        exposure and temperature, training targets the camera dark at the sample's, and reflectance the
        frame's; ``camera_dark_norm`` is then the camera dark at the base time and the reference
        temperature. None: the paper's minimum of the darks (eqs. 6–7).
    reference_temperature_c : float, optional
        Temperature assumed for readings without one (the campaign's median sample temperature) [°C].
    tile_correction : TileCorrection, optional
        How to bring a tilted spectrometer tile's reading to a level tile's
        (:mod:`~hyperdrive.calibration.attitude`), fitted on the training days; None: no correction.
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
    feature_weights: NDArray[np.float32] | None = None
    white_reflectance: NDArray[np.float64] | None = None
    camera_dark: DarkModel | None = None
    spectrometer_dark: DarkModel | None = None
    reference_temperature_c: float | None = None
    tile_correction: TileCorrection | None = None

    def __post_init__(self) -> None:
        nb, npx = self.band_wavelength_nm.shape[0], self.spectrometer_wavelength_nm.shape[0]
        problems = []
        if self.mapping_index.shape != (nb,) or np.any(self.mapping_index < 0) or np.any(self.mapping_index >= npx):
            problems.append(f"mapping_index must be ({nb},) ints in [0, {npx})")
        if self.camera_dark_norm.ndim != 3 or self.camera_dark_norm.shape[2] != nb:
            problems.append(f"camera_dark_norm must be (rows, cols, {nb}), got {self.camera_dark_norm.shape}")
        if self.spectrometer_dark_norm.shape != (npx,):
            problems.append(f"spectrometer_dark_norm must be ({npx},), got {self.spectrometer_dark_norm.shape}")
        w = self.feature_weights
        if w is not None and (w.shape != (nb, npx) or not np.all(np.isfinite(w)) or np.any(w.sum(axis=1) <= 0)):
            problems.append(f"feature_weights must be ({nb}, {npx}) finite weights with positive row sums")
        rho = self.white_reflectance
        if rho is not None and (rho.shape != (nb,) or not np.all((rho > 0) & (rho <= 1.5))):
            problems.append(f"white_reflectance must be ({nb},) values in (0, 1.5]")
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
    def feature_kind(self) -> str:
        """``"nearest"`` or ``"response"``."""
        return "nearest" if self.feature_weights is None else "response"

    @property
    def white_reflectance_or_one(self) -> NDArray[np.float64]:
        """``white_reflectance``, or ones for files of earlier versions (n_bands,) [unitless]."""
        if self.white_reflectance is None:
            return np.ones(self.n_bands)
        return np.asarray(self.white_reflectance, dtype=np.float64)

    def _temperature(self, temperature_c: ArrayLike | None, shape: tuple[int, ...]) -> NDArray[np.float64]:
        ref = 25.0 if self.reference_temperature_c is None else float(self.reference_temperature_c)
        if temperature_c is None:
            return np.full(shape, ref)
        temp = np.asarray(temperature_c, dtype=np.float64)
        return np.where(np.isfinite(temp), temp, ref) * np.ones(shape)

    def spectrometer_dark_counts(
        self, integration_time_ms: ArrayLike, temperature_c: ArrayLike | None = None
    ) -> NDArray[np.float32]:
        """Spectrometer dark of readings at their exposure [ms] and temperature [°C]: (..., n_pixels) [counts]."""
        t = np.asarray(integration_time_ms, dtype=np.float64)
        if self.spectrometer_dark is None:
            return np.broadcast_to(self.spectrometer_dark_norm * np.float32(self.spectrometer_saturation_count),
                                   (*t.shape, self.n_pixels)).astype(np.float32)  # fmt: skip
        k = _current_scale(self.spectrometer_dark, t, self._temperature(temperature_c, t.shape))
        m = self.spectrometer_dark
        return (
            m.bias_counts.reshape(-1) + m.current_counts_per_ms.reshape(-1) * k[..., None].astype(np.float32)
        ).astype(np.float32)

    def camera_dark_at(self, integration_time_ms: float, temperature_c: float | None = None) -> NDArray[np.float32]:
        """Camera dark of a frame at its exposure [ms] and sensor temperature [°C] (rows, cols, bands) [counts].

        Without a dark model: the paper's reference (``camera_dark_counts``), whatever the exposure.
        """
        if self.camera_dark is None:
            return self.camera_dark_counts
        t = float(integration_time_ms)
        k = float(_current_scale(self.camera_dark, np.asarray(t), self._temperature(temperature_c, ())))
        return (self.camera_dark.bias_counts + self.camera_dark.current_counts_per_ms * np.float32(k)).astype(
            np.float32
        )

    def camera_dark_scales(
        self, integration_time_ms: ArrayLike, temperature_c: ArrayLike | None
    ) -> NDArray[np.float64]:
        """Multiplier of the camera dark current for each sample [ms] (zeros without a dark model)."""
        t = np.asarray(integration_time_ms, dtype=np.float64)
        if self.camera_dark is None:
            return np.zeros(t.shape)
        return _current_scale(self.camera_dark, t, self._temperature(temperature_c, t.shape))

    @property
    def camera_dark_counts(self) -> NDArray[np.float32]:
        """The camera dark reference in raw counts, ``camera_dark_norm · D_I`` (rows, cols, bands) float32 [counts]."""
        return np.asarray(self.camera_dark_norm, np.float32) * np.float32(self.camera_saturation_count)

    def features(
        self,
        spectrometer_counts: ArrayLike,
        spectrometer_integration_time_ms: ArrayLike,
        temperature_c: ArrayLike | None = None,
    ) -> NDArray[np.float32]:
        """Model features from raw spectra (eqs. 3–6, 10).

        ``max(0, S/D_S − S_dark/D_S) · (t_base,S / t_S)`` sampled at ``mapping_index`` (``"nearest"``)
        or weighted by ``feature_weights`` (``"response"``).

        Parameters
        ----------
        spectrometer_counts : (..., n_pixels) array_like
            Raw spectra [counts].
        spectrometer_integration_time_ms : (...) array_like
            Their integration times [ms], broadcast against the leading dims.
        temperature_c : (...) array_like, optional
            Spectrometer temperature of each reading [°C] (used with ``spectrometer_dark``; default
            ``reference_temperature_c``).

        Returns
        -------
        (..., n_bands) ndarray of float32
        """
        t = np.asarray(spectrometer_integration_time_ms, dtype=np.float32)
        d_s = np.float32(self.spectrometer_saturation_count)
        scale = np.float32(self.spectrometer_base_integration_time_ms) / t
        counts = np.asarray(spectrometer_counts, dtype=np.float32)
        if self.spectrometer_dark is not None:
            dark_all = self.spectrometer_dark_counts(t, temperature_c) / d_s
        else:
            dark_all = self.spectrometer_dark_norm
        if self.feature_weights is None:
            s = counts[..., self.mapping_index]
            z = np.maximum(s / d_s - dark_all[..., self.mapping_index], np.float32(0.0))
        else:
            z = np.maximum(counts / d_s - dark_all, np.float32(0.0)) @ self.feature_weights.T
        return (z * scale[..., None]).astype(np.float32, copy=False)

    @classmethod
    def from_campaign(
        cls,
        campaign: Campaign,
        *,
        features: str = "nearest",
        white_reflectance: ArrayLike | None = DEFAULT_WHITE_REFLECTANCE,
        dark: str = "auto",
    ) -> Preprocessing:
        """Derive the constants from a campaign (darks streamed; base times = median integration times).

        Parameters
        ----------
        campaign : Campaign
        features : {"nearest", "response"}
            Feature kind (:data:`FEATURE_KINDS`); ``"response"`` needs the camera's vendor model
            (the built-in ``vnir`` / ``swir``, or a ``camera_xml`` attribute of the store).
        white_reflectance : float or (n_bands,) array_like or None
            Certified reflectance of the campaign's white target [unitless] (see
            :func:`~hyperdrive.calibration.wavelengths.certified_reflectance` for a certificate file);
            None keeps the targets as recorded (the paper).
        dark : {"auto", "model", "min"}
            ``"min"``: the paper's minimum of the darks (eqs. 6–7); ``"model"``: darks in exposure and
            temperature (:mod:`hyperdrive.calibration.dark`) for camera and spectrometer; ``"auto"``:
            the model when the campaign's darks span exposures or temperatures, else the minimum.
        """
        if dark not in DARK_MODES:
            raise InputError(f"unknown dark {dark!r}; choose one of {', '.join(DARK_MODES)}")
        if features not in FEATURE_KINDS:
            raise InputError(f"unknown features {features!r}; choose one of {', '.join(FEATURE_KINDS)}")
        mapping = nearest_indices(campaign.spectrometer_wavelength_nm, campaign.band_wavelength_nm)
        cam_min: NDArray[np.float32] | None = None
        for darks in campaign.dark_blocks(_DARK_BLOCK):
            block = dark_reference(darks)
            cam_min = block if cam_min is None else np.minimum(cam_min, block)
        assert cam_min is not None
        spec_min = dark_reference(campaign.load_small("spectrometer_dark_counts"))
        d_i, d_s = campaign.camera_saturation_count, campaign.spectrometer_saturation_count
        cam_dark, spec_dark, ref_temp = _dark_models(campaign, dark)
        base_cam = float(np.median(campaign.load_small("camera_integration_time_ms").astype(np.float64)))
        if cam_dark is not None:
            ref = 25.0 if ref_temp is None else ref_temp
            k = float(_current_scale(cam_dark, np.asarray(base_cam), np.asarray(ref)))
            cam_min = (cam_dark.bias_counts + cam_dark.current_counts_per_ms * np.float32(k)).astype(np.float32)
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
            feature_weights=None if features == "nearest" else _campaign_weights(campaign),
            white_reflectance=_white_reflectance(white_reflectance, campaign.band_wavelength_nm.size),
            camera_dark=cam_dark,
            spectrometer_dark=spec_dark,
            reference_temperature_c=ref_temp,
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
            "features": self.feature_kind,
            "white_reflectance": None if self.white_reflectance is None else [float(v) for v in self.white_reflectance],
            "reference_temperature_c": self.reference_temperature_c,
            "camera_dark": _dark_meta(self.camera_dark),
            "spectrometer_dark": _dark_meta(self.spectrometer_dark),
            "tile_correction": None if self.tile_correction is None else self.tile_correction.to_metadata(),
        }

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """The dark references (and the response weights of ``"response"`` features)."""
        out: dict[str, NDArray[Any]] = {
            "camera_dark_norm": self.camera_dark_norm,
            "spectrometer_dark_norm": self.spectrometer_dark_norm,
        }
        if self.feature_weights is not None:
            out["feature_weights"] = self.feature_weights
        for name, m in (("camera_dark", self.camera_dark), ("spectrometer_dark", self.spectrometer_dark)):
            if m is not None:
                out[f"{name}_bias"] = m.bias_counts
                out[f"{name}_current"] = m.current_counts_per_ms
        return out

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
            feature_weights=None
            if meta.get("features", "nearest") == "nearest"
            else np.asarray(arrays["feature_weights"], dtype=np.float32),
            white_reflectance=None
            if meta.get("white_reflectance") is None
            else np.asarray(meta["white_reflectance"], dtype=np.float64),
            camera_dark=_dark_from(meta.get("camera_dark"), arrays, "camera_dark"),
            spectrometer_dark=_dark_from(meta.get("spectrometer_dark"), arrays, "spectrometer_dark"),
            reference_temperature_c=None
            if meta.get("reference_temperature_c") is None
            else float(meta["reference_temperature_c"]),
            tile_correction=None
            if meta.get("tile_correction") is None
            else TileCorrection.from_metadata(meta["tile_correction"]),
        )


def _white_reflectance(value: ArrayLike | None, n_bands: int) -> NDArray[np.float64] | None:
    if value is None:
        return None
    rho = np.broadcast_to(np.asarray(value, dtype=np.float64), (n_bands,)).copy()
    if not np.all(np.isfinite(rho) & (rho > 0) & (rho <= 1.5)):
        raise InputError(f"white_reflectance must be finite values in (0, 1.5], got {rho}")
    return rho


def _campaign_weights(campaign: Campaign) -> NDArray[np.float32]:
    from hyperdrive.sensors.camera import BUILTIN_CAMERAS, load_camera
    from hyperdrive.sensors.spectrometer import BUILTIN_SPECTROMETERS, load_spectrometer

    if campaign.camera not in BUILTIN_CAMERAS:
        raise InputError(
            f"response features need the vendor model of camera {campaign.camera!r}; use features='nearest' "
            "or a built-in camera (vnir, swir)"
        )
    cam = load_camera(campaign.camera)
    qe = None
    if campaign.spectrometer in BUILTIN_SPECTROMETERS:
        qe = load_spectrometer(campaign.spectrometer).quantum_efficiency(campaign.spectrometer_wavelength_nm)
    w = response_weights(cam, campaign.spectrometer_wavelength_nm, spectrometer_qe=qe)
    if w.shape[0] != campaign.band_wavelength_nm.size:
        raise InputError(f"camera model has {w.shape[0]} bands, the campaign {campaign.band_wavelength_nm.size}")
    return w


def _current_scale(model: DarkModel, t: NDArray[np.float64], temp: NDArray[np.float64]) -> NDArray[np.float64]:
    """Vectorised :meth:`DarkModel.current_scale`: ``t · 2^((T − T_ref)/doubling)`` [ms]."""
    t = np.asarray(t, dtype=np.float64)
    if model.kind != "temperature":
        return t
    return np.asarray(
        t * 2.0 ** ((np.asarray(temp, dtype=np.float64) - model.reference_temperature_c) / model.doubling_c)
    )


def _dark_meta(model: DarkModel | None) -> dict[str, Any] | None:
    return None if model is None else {**model.metadata(), "shape": list(model.shape)}


def _dark_from(meta: dict[str, Any] | None, arrays: dict[str, NDArray[Any]], name: str) -> DarkModel | None:
    if meta is None:
        return None
    shape = tuple(int(v) for v in meta["shape"])
    bias = np.asarray(arrays[f"{name}_bias"], dtype=np.float32).reshape(shape)
    return DarkModel.from_metadata(meta, bias, np.asarray(arrays[f"{name}_current"], dtype=np.float32).reshape(shape))


def _dark_models(campaign: Campaign, mode: str) -> tuple[DarkModel | None, DarkModel | None, float | None]:
    """Camera and spectrometer dark models of a campaign (mode ``auto``/``model``/``min``) and the reference temperature."""
    from hyperdrive.calibration.dark import dark_model_from_campaign

    temps = campaign_sample_temperatures(campaign)
    ref = None if temps is None or not np.any(np.isfinite(temps)) else float(np.nanmedian(temps))
    if mode == "min":
        return None, None, ref
    cam = dark_model_from_campaign(campaign)
    ds = campaign.dataset
    spec_counts = np.asarray(ds["spectrometer_dark_counts"].values, dtype=np.float64)
    n = spec_counts.shape[0]
    t_spec = (
        np.asarray(ds["spectrometer_dark_integration_time_ms"].values, dtype=np.float64)
        if "spectrometer_dark_integration_time_ms" in ds
        else np.full(n, float(np.median(np.asarray(ds["spectrometer_integration_time_ms"].values))))
    )
    temp_spec = (
        np.asarray(ds["spectrometer_dark_temperature_c"].values, dtype=np.float64)
        if "spectrometer_dark_temperature_c" in ds
        else None
    )
    spec = fit_dark_model(spec_counts.reshape(n, 1, 1, -1), t_spec, temp_spec)
    if mode == "auto" and cam.kind == "mean" and spec.kind == "mean":
        return None, None, ref
    return cam, spec, ref


def campaign_sample_temperatures(campaign: Campaign, device: str = "camera") -> NDArray[np.float64] | None:
    """Recorded sensor temperature of every sample [°C] (``<device>_temperature_c``), None when not recorded."""
    name = f"{device}_temperature_c"
    if name not in campaign.dataset:
        return None
    return np.asarray(campaign.dataset[name].values, dtype=np.float64)
