"""``train_white_model``: a campaign, a registry name and a split → a trained white-reference model.

>>> model = train_white_model("campaign.zarr", "mlr", split="random", seed=0)  # doctest: +SKIP
>>> model.save("vnir_mlr.npz")  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from hyperdrive.calibration.augment import AugmentConfig
from hyperdrive.calibration.models.base import WhiteModel
from hyperdrive.calibration.models.registry import DEVICES, WHITE_MODELS
from hyperdrive.calibration.panel import resolve_panel_sky_view
from hyperdrive.calibration.preprocessing import DEFAULT_WHITE_REFLECTANCE, Preprocessing
from hyperdrive.calibration.split import SplitIndices
from hyperdrive.calibration.training import TrainingData
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.io.campaign import Campaign, open_campaign

__all__ = ["prepare_training_data", "train_white_model"]


def train_white_model(
    campaign_or_path: Campaign | str | Path,
    method: str,
    *,
    split: str | SplitIndices = "random",
    augment: bool | AugmentConfig = True,
    seed: int = 0,
    device: str = "cpu",
    show_progress: bool = True,
    features: str | None = None,
    white_reflectance: Any = DEFAULT_WHITE_REFLECTANCE,
    dark: str = "auto",
    tilt_correction: str = "auto",
    panel_sky_view: float | str | None = "auto",
    **config: Any,
) -> WhiteModel:
    """Train a white-reference model on a campaign.

    Parameters
    ----------
    campaign_or_path : Campaign, str or Path
        An opened campaign or the path of its zarr store.
    method : str
        Registry name: ``"mlr"``, ``"mlp"`` or ``"lowrank"``.
    split : str or SplitIndices
        ``"random"`` (80/10/10), ``"by-day"`` or ``"none"`` (:mod:`~hyperdrive.calibration.split`), or
        explicit indices (e.g. :func:`~hyperdrive.calibration.split.leave_day_out`).
    augment : bool or AugmentConfig
        Augmentation of the training subset (:mod:`~hyperdrive.calibration.augment`): True → one common
        input/output scale (default mode), ``AugmentConfig(mode="paper")`` → the paper's.
    seed : int
        Seeds split, augmentation and model initialisation (≥ 0); same seed → identical model.
    device : str
        ``"cpu"`` or ``"cuda"`` (used by ``mlp``).
    show_progress : bool
        Progress bars on stderr.
    features : {"nearest", "response"}, optional
        Spectrometer features (:data:`~hyperdrive.calibration.preprocessing.FEATURE_KINDS`); default the
        method's own (``default_features`` of its class: the paper's ``"nearest"`` for mlr, mlp, lowrank).
    white_reflectance : float, (n_bands,) array_like, str/Path of a certificate CSV, or None
        Certified reflectance of the campaign's white target (0.99 Spectralon by default; a path is read
        by :func:`~hyperdrive.calibration.wavelengths.certified_reflectance`); None: 1 (the paper).
    dark : {"auto", "model", "min"}
        Dark handling (:meth:`~hyperdrive.calibration.preprocessing.Preprocessing.from_campaign`): darks in
        exposure and temperature where the campaign's darks allow (``"auto"``), or the paper's minimum.
    tilt_correction : {"auto", "off"}
        ``"auto"``: where the campaign records its site (``site_latitude_deg``, ``site_longitude_deg``),
        fit the spectrometer tile's attitude correction on the training samples
        (:func:`~hyperdrive.calibration.attitude.fit_tile_correction`) and store it in the model, so
        frames that record the robot's pitch, roll and heading are corrected, and every reading, the
        campaign's included, is brought to a tile under the whole sky (``whole_sky``); ``"off"``: never.
    panel_sky_view : float, "auto" or None
        Sky view of the campaign's white panel under the sensor head [0–1]: each training target is
        brought to a white under the whole sky (:mod:`~hyperdrive.calibration.panel`), which needs the
        tile correction's direct-share estimate (the campaign's site). ``"auto"``: the store's
        ``camera_target_sky_view`` where it records one (simulated campaigns; ``campaign build
        --panel-sky-view``) and the site is known; None: no correction (the paper).
    **config
        Method options (e.g. ``block``, ``max_rank``), stored in the model's config.

    Returns
    -------
    WhiteModel
        Its ``config`` records method, options, split (kind, seed and the train/val/test indices,
        so evaluation can recover the held-out samples), augmentation and seed; ``metrics`` holds the
        training numbers, ``train_seconds`` included.
    """
    if device not in DEVICES:
        raise ConfigurationError(f"unknown device {device!r}; choose one of {', '.join(DEVICES)}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"seed={seed!r} must be an integer ≥ 0")
    cls = WHITE_MODELS[method]
    unknown = sorted(set(config) - cls.options)
    if unknown:
        known = ", ".join(sorted(cls.options)) or "none"
        raise ConfigurationError(f"unknown {method} option(s) {', '.join(unknown)}; {method} accepts: {known}")
    campaign = campaign_or_path if isinstance(campaign_or_path, Campaign) else open_campaign(campaign_or_path)
    start = time.perf_counter()
    if isinstance(white_reflectance, str | Path):
        from hyperdrive.calibration.wavelengths import certified_reflectance

        white_reflectance = certified_reflectance(white_reflectance, campaign.band_wavelength_nm)
    preprocessing = Preprocessing.from_campaign(
        campaign, features=features or cls.default_features, white_reflectance=white_reflectance, dark=dark
    )
    data, sky_view = prepare_training_data(
        campaign, preprocessing, split=split, augment=augment, seed=seed,
        tilt_correction=tilt_correction, panel_sky_view=panel_sky_view,
    )  # fmt: skip
    full_config = {
        **config,
        "method": method,
        "device": device,
        "seed": int(seed),
        "campaign": str(campaign.path),
        "n_campaign_samples": campaign.n_samples,
        **data.describe(),
        "panel_sky_view": sky_view,
    }
    model = cls.fit(data, config=full_config, show_progress=show_progress)
    model.config = {**full_config, **model.config}
    model.metrics["train_seconds"] = time.perf_counter() - start
    return model


def prepare_training_data(
    campaign: Campaign,
    preprocessing: Preprocessing,
    *,
    split: str | SplitIndices = "random",
    augment: bool | AugmentConfig = True,
    seed: int = 0,
    tilt_correction: str = "auto",
    panel_sky_view: float | str | None = "auto",
) -> tuple[TrainingData, float | None]:
    """The training data every fit of a campaign sees (single process and Dask alike).

    Fits the tile correction on the training samples (``tilt_correction="auto"`` and a recorded site;
    it is then in ``data.preprocessing``) and brings features and targets to the whole sky
    (:meth:`~hyperdrive.calibration.training.TrainingData.to_whole_sky`). Returns the data and the panel
    sky view corrected for (None: none). Options as for :func:`train_white_model`.
    """
    if tilt_correction not in ("auto", "off"):
        raise ConfigurationError(f"unknown tilt_correction {tilt_correction!r}; choose auto or off")
    data = TrainingData(campaign, preprocessing, split=split, augment=augment, seed=seed)
    if tilt_correction == "auto" and campaign.dataset.attrs.get("site_latitude_deg") is not None:
        from hyperdrive.calibration.attitude import fit_tile_correction

        tile = fit_tile_correction(campaign, preprocessing, samples=data.split.train)
        data.preprocessing = dataclasses.replace(preprocessing, tile_correction=tile)
    sky_view = resolve_panel_sky_view(campaign, panel_sky_view)
    data.to_whole_sky(sky_view)
    return data, sky_view
