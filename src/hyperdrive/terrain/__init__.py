"""hyperdrive.terrain: spectral indices (NDVI …), vegetation segmentation, soil moisture, target checks."""

from __future__ import annotations

from hyperdrive.terrain.indices import INDICES, IndexResult, ndvi, normalized_difference, spectral_index
from hyperdrive.terrain.moisture import (
    BandPairSearch,
    MoistureModel,
    SoilMoistureModels,
    band_pair_search,
    fit_moisture_model,
    load_moisture_models,
)
from hyperdrive.terrain.segmentation import iou, otsu_threshold, vegetation_iou, vegetation_mask
from hyperdrive.terrain.targets import PAPER_CLAIMS, check_targets

__all__ = [
    "INDICES",
    "PAPER_CLAIMS",
    "BandPairSearch",
    "IndexResult",
    "MoistureModel",
    "SoilMoistureModels",
    "band_pair_search",
    "check_targets",
    "fit_moisture_model",
    "iou",
    "load_moisture_models",
    "ndvi",
    "normalized_difference",
    "otsu_threshold",
    "spectral_index",
    "vegetation_iou",
    "vegetation_mask",
]
