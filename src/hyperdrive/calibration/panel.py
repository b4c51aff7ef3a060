"""Bring the campaign's white panel to a white under the whole sky: the sky the sensor head hides.

During a calibration campaign the camera looks down at its white panel from about half a metre
(the panel fills the field of view), so the sensor head hides part of the sky from the panel: for the
paper's 250 × 82 mm housing at 0.56 m the view factor is ``A / (π d²)`` ≈ 2 %, and the panel sees
``V_p`` ≈ 0.98 of the sky. Reflectance on a drive is relative to a level white under the *whole* sky
(what a drive target lying in the open sees), so a model that learns the panel's signal reads every
drive target high by the hidden share of the diffuse light: ≈ 2 % under an overcast sky, ≈ 0.3 % in
clear sun. With ``f`` the direct share of the global horizontal irradiance at a sample, the panel's
signal above dark is brought to the whole sky by

    s = 1 / (f + V_p (1 − f)),

(a level panel; ground reflection neglected). ``f`` is the spectrometer tile's own estimate
(:meth:`~hyperdrive.calibration.attitude.TileCorrection.direct_shares`: the reading's brightness
against a clear sky, split by the Erbs model), so the site must be known. Training multiplies each
sample's target by its ``s`` (:func:`~hyperdrive.calibration.models.train_white_model`,
``panel_sky_view``), so every model, batch, streaming and Dask path predicts the whole-sky white
without any change at run time; the static-white baselines scale their capture by the same factor.

One broadband ``f`` serves every band: the blue bands' diffuse share is higher than the average, so
they keep a residual of about ``(1 − V_p) × 0.1`` (0.2 % for ``V_p`` = 0.98) under a clear sky.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.calibration.attitude import TileCorrection, signal_per_ms
from hyperdrive.errors import ConfigurationError

__all__ = [
    "PANEL_SKY_VIEW_ATTR",
    "campaign_panel_factors",
    "campaign_panel_sky_view",
    "panel_factors",
    "resolve_panel_sky_view",
    "validate_panel_sky_view",
]

#: campaign store attribute holding the white panel's sky view during the campaign [0–1]
PANEL_SKY_VIEW_ATTR = "camera_target_sky_view"
#: smallest panel sky view accepted [0–1]: below it the head hides more sky than a panel survey allows
MIN_PANEL_SKY_VIEW = 0.5


def validate_panel_sky_view(value: Any) -> float:
    """A panel sky view as a float in [:data:`MIN_PANEL_SKY_VIEW`, 1], or a one-line error naming the fix."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (MIN_PANEL_SKY_VIEW <= v <= 1.0):
        raise ConfigurationError(
            f"panel sky view must be a number in [{MIN_PANEL_SKY_VIEW}, 1] (1 − the view factor of the sensor "
            f"head seen from the panel), got {value!r}"
        )
    return v


def campaign_panel_sky_view(campaign: Any) -> float | None:
    """The panel sky view a campaign store records (:data:`PANEL_SKY_VIEW_ATTR`), or None."""
    value = campaign.dataset.attrs.get(PANEL_SKY_VIEW_ATTR)
    return None if value is None else validate_panel_sky_view(value)


def panel_factors(
    tile: TileCorrection,
    pre: Any,
    spectra: ArrayLike,
    integration_time_ms: ArrayLike,
    time_ns: ArrayLike,
    sky_view: float,
    temperature_c: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """``s = 1 / (f + V_p (1 − f))`` per reading [unitless, ≥ 1] (module docstring).

    Parameters
    ----------
    tile : TileCorrection
        The campaign's clear-sky scale and site (:func:`~hyperdrive.calibration.attitude.fit_tile_correction`).
    pre : Preprocessing
        Its spectrometer dark.
    spectra : (n, n_pixels) array
        Raw spectra of the samples [counts].
    integration_time_ms : (n,) array
        Spectrometer exposures [ms].
    time_ns : (n,) array
        Times of the readings [ns since the epoch, UTC].
    sky_view : float
        The panel's sky view ``V_p`` during the campaign [0–1].
    temperature_c : (n,) array, optional
        Spectrometer temperatures [°C].
    """
    v = validate_panel_sky_view(sky_view)
    signal, _ = signal_per_ms(pre, np.atleast_2d(np.asarray(spectra, dtype=np.float64)), integration_time_ms,
                              temperature_c)  # fmt: skip
    return tile.whole_sky_factors(signal, np.atleast_1d(np.asarray(time_ns, dtype=np.int64)), sky_view=v)


def resolve_panel_sky_view(campaign: Any, value: float | str | None = "auto") -> float | None:
    """The panel sky view to correct a campaign for, or None for no correction.

    ``"auto"``: the store's :data:`PANEL_SKY_VIEW_ATTR` where it records one below 1 and its site
    (``site_latitude_deg``); a number: that sky view; None: no correction.
    """
    if value is None:
        return None
    if isinstance(value, str):
        if value != "auto":
            raise ConfigurationError(f"unknown panel_sky_view {value!r}; give a number in (0, 1], 'auto' or None")
        if campaign.dataset.attrs.get("site_latitude_deg") is None:
            return None
        recorded = campaign_panel_sky_view(campaign)
        return None if recorded is None or recorded >= 1.0 else recorded
    return validate_panel_sky_view(value)


def campaign_panel_factors(
    campaign: Any,
    pre: Any,
    sky_view: float,
    *,
    tile: TileCorrection | None = None,
    fit_samples: NDArray[np.int64] | None = None,
) -> NDArray[np.float64]:
    """:func:`panel_factors` of every campaign sample (n_samples,) [unitless]: a level white of sky view
    ``sky_view`` (the panel's, or the tile's own for its readings) brought to the whole sky.

    ``tile`` defaults to :func:`~hyperdrive.calibration.attitude.fit_tile_correction` on ``fit_samples``
    (the training samples; default all), which needs the campaign's site.
    """
    from hyperdrive.calibration.attitude import fit_tile_correction
    from hyperdrive.calibration.preprocessing import campaign_sample_temperatures

    if tile is None:
        if campaign.dataset.attrs.get("site_latitude_deg") is None:
            raise ConfigurationError(
                "the panel sky-view correction needs the campaign's site (site_latitude_deg / site_longitude_deg; "
                "campaign build --site-latitude/--site-longitude) to estimate the direct share of the light"
            )
        tile = fit_tile_correction(campaign, pre, samples=fit_samples)
    return panel_factors(
        tile,
        pre,
        campaign.load_small("spectrometer_counts"),
        campaign.load_small("spectrometer_integration_time_ms"),
        campaign.time_ns,
        sky_view,
        campaign_sample_temperatures(campaign, "spectrometer"),
    )
