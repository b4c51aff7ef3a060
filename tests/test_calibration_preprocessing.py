"""wavelengths (eqs. 4–5), normalize (eqs. 3, 6–7, 10), split, augment, Preprocessing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import FLOAT32_ATOL
from hyperdrive.calibration.augment import AugmentConfig, plan_augmentation
from hyperdrive.calibration.models.base import Preprocessing
from hyperdrive.calibration.normalize import (
    dark_reference,
    integration_time_scale,
    normalize_counts,
    subtract_dark,
)
from hyperdrive.calibration.split import SplitIndices, split_samples
from hyperdrive.calibration.wavelengths import nearest_indices
from hyperdrive.errors import ConfigurationError, InputError
from test_calibration_support import D_S, DAY_NS, make_campaign


def test_nearest_indices_hand_computed() -> None:
    src = [500.0, 510.0, 520.0, 530.0]
    assert nearest_indices(src, [500.0, 504.9, 515.0, 526.0, 530.0]).tolist() == [0, 0, 1, 3, 3]
    assert nearest_indices(src, [505.0]).dtype == np.int64


@pytest.mark.parametrize(
    ("src", "tgt", "match"),
    [
        ([510.0, 520.0], [505.0, 515.0], "do not span"),
        ([500.0, 520.0], [505.0, 525.0], "do not span"),
        ([], [505.0], "non-empty"),
        ([500.0, np.nan], [505.0], "NaN"),
        ([[500.0, 510.0]], [505.0], "1-D"),
    ],
)
def test_nearest_indices_errors(src: list, tgt: list, match: str) -> None:
    with pytest.raises(InputError, match=match):
        nearest_indices(src, tgt)


def test_normalize_dark_and_scale() -> None:
    assert normalize_counts([0, 2048, 4096], 4096).tolist() == [0.0, 0.5, 1.0]
    dark = dark_reference([[3, 5], [4, 1], [6, 2]])
    assert dark.tolist() == [3.0, 1.0]
    assert subtract_dark([0.1, 0.5], [0.2, 0.25]).tolist() == pytest.approx([0.0, 0.25])
    assert integration_time_scale(0.5, [1.0, 0.25]).tolist() == [0.5, 2.0]


def test_normalize_errors() -> None:
    with pytest.raises(InputError, match="saturation_count"):
        normalize_counts([1], 0)
    with pytest.raises(InputError, match="at least one capture"):
        dark_reference(np.zeros((0, 3)))
    with pytest.raises(InputError, match="NaN"):
        dark_reference([[np.nan]])
    with pytest.raises(InputError, match="new_ms"):
        integration_time_scale(1.0, 0.0)


def test_split_random_sizes_disjoint_and_seeded() -> None:
    s = split_samples(np.arange(50), kind="random", seed=3)
    assert (s.train.size, s.val.size, s.test.size) == (40, 5, 5)
    assert np.array_equal(np.sort(np.concatenate([s.train, s.val, s.test])), np.arange(50))
    again = split_samples(np.arange(50), kind="random", seed=3)
    assert np.array_equal(again.test, s.test)
    assert not np.array_equal(split_samples(np.arange(50), kind="random", seed=4).test, s.test)
    assert SplitIndices.from_dict(s.to_dict()).test.tolist() == s.test.tolist()


def test_split_by_day_holds_out_whole_days() -> None:
    t = np.repeat(np.arange(3), 10) * DAY_NS + np.tile(np.arange(10), 3) * 10**9
    s = split_samples(t, kind="by-day", seed=0)
    day = t // DAY_NS
    for subset in (s.train, s.val, s.test):
        assert subset.size == 10
        assert np.unique(day[subset]).size == 1
    assert np.unique(day[np.concatenate([s.train, s.val, s.test])]).size == 3
    ten = split_samples(np.repeat(np.arange(10), 4) * DAY_NS, kind="by-day", seed=1)
    assert (ten.train.size, ten.val.size, ten.test.size) == (32, 4, 4)


def test_split_none_and_errors() -> None:
    s = split_samples(np.arange(5), kind="none")
    assert s.train.tolist() == s.test.tolist() == list(range(5))
    with pytest.raises(ConfigurationError, match="at least 3 UTC days"):
        split_samples(np.arange(5), kind="by-day")
    with pytest.raises(ConfigurationError, match="unknown split"):
        split_samples(np.arange(5), kind="weekly")
    with pytest.raises(InputError, match="non-empty"):
        split_samples(np.zeros(0), kind="random")
    with pytest.raises(InputError, match="unknown subset"):
        s.subset("holdout")
    with pytest.raises(InputError, match="malformed"):
        SplitIndices.from_dict({"kind": "random"})


def test_augmentation_plan_statistics() -> None:
    plan = plan_augmentation(2000, 8, config=AugmentConfig(mode="paper"), seed=7)
    assert plan.source.tolist()[:6] == [0, 0, 0, 1, 1, 1]
    assert plan.input_factor.shape == (6000, 8)
    zero_in, zero_out = plan.input_factor == 0, plan.output_factor == 0
    assert np.array_equal(zero_in, zero_out)  # same band indices zeroed in input and output
    assert abs(zero_in.mean() - 0.1) < 0.01
    scale_in = plan.input_factor.max(axis=1)
    assert scale_in.min() >= 0.9
    assert scale_in.max() <= 1.1
    # input and output scales are independent draws
    assert abs(np.corrcoef(plan.input_factor.max(axis=1), plan.output_factor.max(axis=1))[0, 1]) < 0.1
    again = plan_augmentation(2000, 8, config=AugmentConfig(mode="paper"), seed=7)
    assert np.array_equal(again.output_factor, plan.output_factor)
    off = plan_augmentation(5, 3, config=AugmentConfig(enabled=False), seed=0)
    assert off.replicas == 1
    assert np.all(off.input_factor == 1)


def test_common_augmentation_scales_input_and_output_alike() -> None:
    plan = plan_augmentation(500, 6, config=AugmentConfig(), seed=3)
    assert plan.input_factor.shape == (1500, 6)
    np.testing.assert_array_equal(plan.input_factor, plan.output_factor)
    assert np.all(plan.input_factor > 0)  # no band zeroed
    # one factor per replica, shared by all bands, within ±10 %
    np.testing.assert_array_equal(plan.input_factor, plan.input_factor[:, :1].repeat(6, axis=1))
    assert plan.input_factor.min() >= 0.9
    assert plan.input_factor.max() <= 1.1
    assert plan.input_factor.std() > 0.03


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"replicas": 0}, "replicas"),
        ({"scale": 1.5}, "scale"),
        ({"zero_probability": -0.1}, "zero_probability"),
        ({"mode": "wild"}, "mode"),
    ],
)
def test_augment_config_errors(kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        AugmentConfig(**kwargs)


def test_preprocessing_from_campaign_and_features(tmp_path: Path) -> None:
    c = make_campaign(tmp_path / "c.zarr", n_samples=16, vary_times=True)
    pre = Preprocessing.from_campaign(c)
    spec_dark = c.load_small("spectrometer_dark_counts")
    cam_dark = c.load_small("camera_dark_counts")
    np.testing.assert_allclose(pre.spectrometer_dark_norm, spec_dark.min(axis=0) / D_S, rtol=1e-6)
    np.testing.assert_allclose(pre.camera_dark_norm, cam_dark.min(axis=0) / 4095.0, rtol=1e-6)
    assert pre.mapping_index.tolist() == nearest_indices(c.spectrometer_wavelength_nm, c.band_wavelength_nm).tolist()
    t = c.load_small("spectrometer_integration_time_ms")
    assert pre.spectrometer_base_integration_time_ms == float(np.median(t))
    spec = c.load_small("spectrometer_counts")
    x = pre.features(spec, t)
    # independent per-element computation of eqs. 3, 6, 10
    i, b = 3, 2
    a = pre.mapping_index[b]
    expected = (
        max(0.0, spec[i, a] / D_S - spec_dark[:, a].min() / D_S) * pre.spectrometer_base_integration_time_ms / t[i]
    )
    assert x.shape == (16, 6)
    assert x.dtype == np.float32
    assert x[i, b] == pytest.approx(expected, abs=FLOAT32_ATOL)
    assert np.all(pre.features(np.zeros_like(spec), t) == 0)  # clamped at zero


def test_preprocessing_validation(tmp_path: Path) -> None:
    c = make_campaign(tmp_path / "c.zarr", n_samples=4)
    pre = Preprocessing.from_campaign(c)
    meta = pre.to_metadata()
    back = Preprocessing.from_metadata(meta, pre.to_arrays())
    assert np.array_equal(back.camera_dark_norm, pre.camera_dark_norm)
    meta["mapping_index"] = [999] * pre.n_bands
    with pytest.raises(InputError, match="mapping_index"):
        Preprocessing.from_metadata(meta, pre.to_arrays())
    meta = pre.to_metadata()
    meta["camera_saturation_count"] = 0
    with pytest.raises(InputError, match="camera_saturation_count"):
        Preprocessing.from_metadata(meta, pre.to_arrays())
