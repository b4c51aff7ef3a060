"""Tests of hyperdrive.calibration.exposure (integration-time suggestions, eq. 10 linearity)."""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive.calibration.exposure import suggest_integration_time, suggest_spectrometer_time
from hyperdrive.errors import InputError

REL = 1e-9


def test_uniform_white_hits_target_by_hand() -> None:
    # signal 0.3 above a dark of 0.05 at 10 ms: 0.05 + 0.3·t/10 = 0.7 → t = 21.666… ms
    white = np.full((3, 4, 2), 0.35)
    s = suggest_integration_time(white, camera="vnir", base_integration_time_ms=10.0, dark=0.05)
    assert s.suggested_ms == pytest.approx(10.0 * 0.65 / 0.3, rel=REL)
    assert s.predicted_percentile_fraction == pytest.approx(0.7, rel=REL)
    assert s.limited_by == "target"
    assert s.scale == pytest.approx(0.65 / 0.3, rel=REL)


def test_simulated_linear_sensor_reaches_target_without_clipping(rng: np.random.Generator) -> None:
    dark = rng.uniform(0.01, 0.03, (20, 30, 5))
    signal = rng.uniform(0.05, 0.2, (20, 30, 5))
    white = dark + signal  # at 5 ms
    s = suggest_integration_time(white, camera="swir", base_integration_time_ms=5.0, dark=dark)
    # independently: render the white at the suggested time with the linear model and measure
    rendered = dark + signal * s.suggested_ms / 5.0
    assert np.percentile(rendered, 99.9) == pytest.approx(
        0.7, abs=0.01
    )  # the percentile pixel shifts as dark does not scale
    assert rendered.max() < 0.95


def test_hot_spot_limits_by_clipping() -> None:
    white = np.full((10, 10, 1), 0.1)
    white[0, 0, 0] = 0.5  # one pixel 5× brighter, far above the 99th percentile
    s = suggest_integration_time(white, camera="vnir", base_integration_time_ms=10.0, percentile=99.0)
    assert s.limited_by == "clipping"
    assert s.predicted_max_fraction == pytest.approx(0.95, rel=REL)
    assert s.suggested_ms == pytest.approx(19.0, rel=REL)


def test_clamped_to_limits() -> None:
    dim = suggest_integration_time(np.full((2, 2, 2), 1e-5), camera="vnir", base_integration_time_ms=1.0)
    assert dim.limited_by == "max"
    assert dim.suggested_ms == 100.0
    bright = suggest_integration_time(
        np.full((2, 2, 2), 0.9), camera="vnir", base_integration_time_ms=0.06, limits_ms=(0.05, 50.0)
    )
    assert bright.limited_by == "min"
    assert bright.suggested_ms == 0.05
    nosignal = suggest_integration_time(np.zeros((2, 2, 2)), camera="vnir", base_integration_time_ms=1.0)
    assert nosignal.limited_by == "max"


def test_spectrometer_peak() -> None:
    counts = np.array([1000.0, 20000.0, 5000.0])
    s = suggest_spectrometer_time(counts, spectrometer="vis-nir", integration_time_ms=0.5, dark_counts=1000.0)
    # peak: dark 1000/65535 + signal 19000/65535 · k = 0.7 → k = (0.7·65535 − 1000) / 19000
    assert s.suggested_ms == pytest.approx(0.5 * (0.7 * 65535 - 1000) / 19000, rel=REL)


def test_errors() -> None:
    w = np.full((2, 2, 2), 0.3)
    with pytest.raises(InputError, match="rows, cols, bands"):
        suggest_integration_time(np.ones(3), camera="vnir", base_integration_time_ms=1.0)
    with pytest.raises(InputError, match="does not broadcast"):
        suggest_integration_time(w, camera="vnir", base_integration_time_ms=1.0, dark=np.ones(5))
    with pytest.raises(InputError, match="target_fraction must lie"):
        suggest_integration_time(w, camera="vnir", base_integration_time_ms=1.0, target_fraction=1.5)
    with pytest.raises(InputError, match="must be below clip_fraction"):
        suggest_integration_time(w, camera="vnir", base_integration_time_ms=1.0, target_fraction=0.9, clip_fraction=0.8)
    with pytest.raises(InputError, match="percentile"):
        suggest_integration_time(w, camera="vnir", base_integration_time_ms=1.0, percentile=0)
    with pytest.raises(InputError, match="current integration time"):
        suggest_integration_time(w, camera="vnir", base_integration_time_ms=-1.0)
    with pytest.raises(InputError, match="limits"):
        suggest_integration_time(w, camera="vnir", base_integration_time_ms=1.0, limits_ms=(5.0, 1.0))
    with pytest.raises(InputError, match="no finite value"):
        suggest_integration_time(np.full((2, 2, 2), np.nan), camera="vnir", base_integration_time_ms=1.0)
    with pytest.raises(InputError, match="1-D spectrum"):
        suggest_spectrometer_time(np.ones((2, 2)), spectrometer="nir", integration_time_ms=1.0)
    with pytest.raises(InputError, match="saturation_count"):
        suggest_spectrometer_time(np.ones(3), spectrometer="nir", integration_time_ms=1.0, saturation_count=0)
