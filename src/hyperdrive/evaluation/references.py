"""White references to score side by side: the models and the simple baselines a user would pick instead.

Every calibrator maps one frame (:class:`FrameData`) to a reflectance cube (rows, cols, bands) float32
[unitless]. The baselines (:data:`BASELINES`):

``static``
    Eq. 1 with one fixed white capture of the campaign (the training capture nearest noon), scaled by
    integration time (eq. 10): what a user without a spectrometer does.
``ratio``
    The static white scaled per band by the ratio of the spectrometer's nearest pixel (eqs. 4–5) now
    and at the capture: the simplest use of the on-board spectrometer.
``ratio-weighted``
    As ``ratio`` with features weighted by each camera band's XML response
    (:func:`~hyperdrive.calibration.wavelengths.response_weights`).
``oracle``
    The simulator's true white (a flat 100 % white under the frame's light) and true dark: the floor
    that noise, mixed pixels and the truth definition leave (simulated recordings only).

The white target's certified reflectance (``preprocessing.white_reflectance``) multiplies every
result except the oracle's, whose white is a perfect reflector; where the campaign's panel saw less
than the whole sky, the static capture carries the same whole-sky factor the models' training targets
get (:mod:`~hyperdrive.calibration.panel`). The baselines use the same darks as
the models (the campaign's dark model at each cube's exposure and temperature, where it has one), so
they differ from the models in the white reference alone.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.calibration.attitude import Attitude, level_for_model
from hyperdrive.calibration.panel import campaign_panel_factors, resolve_panel_sky_view
from hyperdrive.calibration.preprocessing import Preprocessing
from hyperdrive.calibration.reflectance import minmax_reflectance
from hyperdrive.errors import InputError

__all__ = ["BASELINES", "CampaignCapture", "FrameData", "baseline_calibrators", "model_calibrator", "noon_capture"]

#: baseline names, in report order
BASELINES = ("static", "ratio", "ratio-weighted", "oracle")

Calibrator = Callable[["FrameData"], NDArray[np.float32]]


@dataclass(frozen=True)
class FrameData:
    """What a calibrator needs of one camera frame.

    Attributes
    ----------
    name, camera : str
    counts : (rows, cols, bands) ndarray of float32
        Raw cube [counts].
    integration_time_ms : float
        Camera exposure [ms].
    spectrum : (n_pixels,) ndarray of float64
        Raw spectrum of the paired spectrometer [counts].
    spectrometer_integration_time_ms : float [ms]
    oracle_white, oracle_dark : (rows, cols, bands) ndarray of float32 or None
        True white signal (no dark) and true dark of the frame [counts] (simulated frames only).
    temperature_c : float or None
        Sensor temperature of the frame and its spectrum [°C], where recorded.
    attitude : Attitude or None
        The robot's pitch, roll and heading at the spectrum's time (IMU), where recorded.
    time_ns : int or None
        Time of the spectrum [ns since the epoch, UTC], where recorded.
    """

    name: str
    camera: str
    counts: NDArray[np.float32]
    integration_time_ms: float
    spectrum: NDArray[np.float64]
    spectrometer_integration_time_ms: float
    oracle_white: NDArray[np.float32] | None = None
    oracle_dark: NDArray[np.float32] | None = None
    temperature_c: float | None = None
    attitude: Attitude | None = None
    time_ns: int | None = None


@dataclass(frozen=True)
class CampaignCapture:
    """One white capture of a campaign with its spectrum (the static white of eq. 1).

    Attributes
    ----------
    sample : int
        Campaign sample index.
    counts : (rows, cols, bands) ndarray of float64 [counts]
    integration_time_ms : float [ms]
    spectrum : (n_pixels,) ndarray of float64 [counts]
    spectrometer_integration_time_ms : float [ms]
    temperature_c : float or None
        Recorded sensor temperature of the capture [°C].
    whole_sky_factor : float
        Factor bringing the capture's signal above dark to a white under the whole sky
        (:mod:`~hyperdrive.calibration.panel`) [unitless]; 1 for no correction.
    """

    sample: int
    counts: NDArray[np.float64]
    integration_time_ms: float
    spectrum: NDArray[np.float64]
    spectrometer_integration_time_ms: float
    temperature_c: float | None = None
    whole_sky_factor: float = 1.0


def noon_capture(
    campaign: Any,
    candidates: NDArray[np.int64],
    *,
    utc_offset_h: float = -4.0,
    panel_sky_view: float | str | None = "auto",
) -> CampaignCapture:
    """The capture among ``candidates`` (campaign sample indices) closest to local noon.

    ``utc_offset_h`` is the site's clock offset [h] (Boston summer time −4). ``panel_sky_view`` as in
    :func:`~hyperdrive.calibration.models.train_white_model`: where the campaign's panel saw less than
    the whole sky, the capture carries its whole-sky factor (:mod:`~hyperdrive.calibration.panel`, the
    tile's clear-sky scale fitted on ``candidates``), so the baselines get the same correction as the
    models.
    """
    idx = np.asarray(candidates, dtype=np.int64)
    if idx.size == 0:
        raise InputError("no campaign samples to take a static white from; train on at least one day")
    t = campaign.time_ns[idx]
    hours = ((t // 10**9 + round(utc_offset_h * 3600)) % 86400) / 3600.0
    k = int(idx[int(np.argmin(np.abs(hours - 12.0)))])
    from hyperdrive.calibration.preprocessing import campaign_sample_temperatures

    temps = campaign_sample_temperatures(campaign)
    factor = 1.0
    sky_view = resolve_panel_sky_view(campaign, panel_sky_view)
    if sky_view is not None:
        pre = Preprocessing.from_campaign(campaign)
        factor = float(campaign_panel_factors(campaign, pre, sky_view, fit_samples=idx)[k])
    return CampaignCapture(
        k,
        np.asarray(campaign.dataset["camera_counts"].isel(sample=k).values, dtype=np.float64),
        float(campaign.load_small("camera_integration_time_ms")[k]),
        np.asarray(campaign.load_small("spectrometer_counts")[k], dtype=np.float64),
        float(campaign.load_small("spectrometer_integration_time_ms")[k]),
        None if temps is None else float(temps[k]),
        factor,
    )


def model_calibrator(model: Any, *, use_attitude: bool = True) -> Calibrator:
    """A white model's production path: ``predict`` the white, then ``model.reflectance`` (eq. (11)).

    The frame's spectrum is first brought to a level tile (under the whole sky, for models whose
    correction says so) by the model's own tile correction
    (:func:`~hyperdrive.calibration.attitude.level_for_model`), as ``calibrate`` does; with
    ``use_attitude=False`` the frame's recorded attitude is ignored (the tile taken as level: what a
    robot without an IMU gets).
    """

    def calibrate(frame: FrameData) -> NDArray[np.float32]:
        spectrum = level_for_model(
            model,
            frame.spectrum,
            frame.spectrometer_integration_time_ms,
            frame.attitude if use_attitude else None,
            frame.temperature_c,
            time_ns=frame.time_ns,
        )
        white = model.predict(spectrum, frame.spectrometer_integration_time_ms, frame.temperature_c)
        return np.asarray(
            model.reflectance(
                frame.counts, white, integration_time_ms=frame.integration_time_ms, temperature_c=frame.temperature_c
            )
        )

    return calibrate


def _scaled(
    pre: Preprocessing, capture: CampaignCapture, frame: FrameData, band_factor: NDArray[np.float64] | float
) -> NDArray[np.float32]:
    """``ρ · (I − D) / ((W − D_W) · t_I / t_W · band_factor)``: each cube minus its own dark (the preprocessing's
    dark model at the cube's exposure and temperature, or the paper's minimum dark)."""
    dark = pre.camera_dark_at(frame.integration_time_ms, frame.temperature_c).astype(np.float64)
    dark_w = pre.camera_dark_at(capture.integration_time_ms, capture.temperature_c).astype(np.float64)
    scale = (
        frame.integration_time_ms
        / capture.integration_time_ms
        * capture.whole_sky_factor
        * np.asarray(band_factor, dtype=np.float64)
    )
    return np.asarray(
        minmax_reflectance(
            frame.counts,
            dark,
            capture.counts,
            white_dark=dark_w,
            white_scale=scale,
            white_reflectance=pre.white_reflectance_or_one,
            saturation_count=pre.camera_saturation_count,
        )
    )


def _ratio(pre: Preprocessing, capture: CampaignCapture) -> Calibrator:
    def temp(value: float | None) -> NDArray[np.float64] | None:
        return None if value is None else np.asarray([value])

    ref = pre.features(
        capture.spectrum[None, :], np.asarray([capture.spectrometer_integration_time_ms]), temp(capture.temperature_c)
    )[0]
    ref = np.maximum(ref.astype(np.float64), 1e-12)

    def calibrate(frame: FrameData) -> NDArray[np.float32]:
        now = pre.features(
            frame.spectrum[None, :], np.asarray([frame.spectrometer_integration_time_ms]), temp(frame.temperature_c)
        )[0]
        return _scaled(pre, capture, frame, now.astype(np.float64) / ref)

    return calibrate


def _oracle(frame: FrameData) -> NDArray[np.float32]:
    if frame.oracle_white is None or frame.oracle_dark is None:
        raise InputError(
            f"frame {frame.name}: no oracle white/dark (TRUTH/*_white.npy); only simulated drives have one"
        )
    # eq. 1 with the true white signal (already without dark) as the reference
    return np.asarray(minmax_reflectance(frame.counts, frame.oracle_dark, frame.oracle_white, white_dark=0.0))


def baseline_calibrators(
    pre: Preprocessing, capture: CampaignCapture, weighted: Preprocessing, *, oracle: bool = True
) -> dict[str, Calibrator]:
    """The baselines of :data:`BASELINES` for one camera.

    Parameters
    ----------
    pre : Preprocessing
        Nearest-pixel preprocessing of the campaign (dark, saturation, certified reflectance).
    capture : CampaignCapture
        The static white capture (:func:`noon_capture`).
    weighted : Preprocessing
        The same campaign's response-weighted preprocessing (``features="response"``).
    oracle : bool
        Include the oracle (needs frames with ``oracle_white``).
    """
    nearest = pre if pre.feature_weights is None else dataclasses.replace(pre, feature_weights=None)
    out: dict[str, Calibrator] = {
        "static": lambda frame: _scaled(pre, capture, frame, 1.0),
        "ratio": _ratio(nearest, capture),
        "ratio-weighted": _ratio(weighted, capture),
    }
    if oracle:
        out["oracle"] = _oracle
    return out
