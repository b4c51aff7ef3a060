"""White-reference models f(S, r, c): training, loading and the registry.

The registry (:data:`WHITE_MODELS`, :data:`DEVICES`, :func:`load_white_model`) is
:mod:`~hyperdrive.calibration.models.registry`; training is :mod:`~hyperdrive.calibration.models.train`.

>>> model = train_white_model("campaign.zarr", "mlr", split="random", seed=0)  # doctest: +SKIP
>>> model.save("vnir_mlr.npz")  # doctest: +SKIP
>>> white = load_white_model("vnir_mlr.npz").predict(spectrum_counts, 0.5)  # doctest: +SKIP
"""

from __future__ import annotations

from hyperdrive.calibration.models.base import Preprocessing, WhiteModel
from hyperdrive.calibration.models.registry import DEVICES, WHITE_MODELS, load_white_model, upgrade_white_model
from hyperdrive.calibration.models.train import train_white_model

__all__ = [
    "DEVICES",
    "WHITE_MODELS",
    "Preprocessing",
    "WhiteModel",
    "load_white_model",
    "train_white_model",
    "upgrade_white_model",
]
