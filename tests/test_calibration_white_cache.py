"""The one white cache (calibration.white_cache): reuse rule, prediction, reflectance through the operator."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from hyperdrive.calibration.reflectance import reflectance
from hyperdrive.calibration.white_cache import WhiteCache, check_spectrum_tolerance, spectrum_moved
from hyperdrive.errors import InputError

SHAPE = (3, 4, 5)
SAT = 4095.0
BASE_MS = 10.0


class CountingWhite:
    """White = gain · mean(features) + dark; features = spectrum / t. Counts its predictions."""

    def __init__(self, rng: np.random.Generator, *, spectrometer_dark: bool = False) -> None:
        self.gain = rng.uniform(0.5, 0.8, SHAPE).astype(np.float32)
        self.dark = rng.uniform(0.01, 0.02, SHAPE).astype(np.float32)
        self.preprocessing = SimpleNamespace(
            camera_saturation_count=SAT,
            camera_base_integration_time_ms=BASE_MS,
            camera_dark_norm=self.dark,
            features=self._features,
            spectrometer_dark=object() if spectrometer_dark else None,
        )
        self.calls: list[tuple[float, ...]] = []

    @staticmethod
    def _features(counts: np.ndarray, t: float, temperature_c: float | None = None) -> np.ndarray:
        shift = 0.0 if temperature_c is None else temperature_c
        return np.asarray(counts, dtype=np.float32) / np.float32(t) + np.float32(shift)

    def predict(self, counts: np.ndarray, t: float, *temperature: float) -> np.ndarray:
        self.calls.append((t, *temperature))
        level = float(np.mean(self._features(counts, t, *temperature))) / 1000.0
        return (self.gain * level + self.dark).astype(np.float32)


def test_spectrum_moved_is_relative_l2() -> None:
    prev = np.array([3.0, 4.0])  # ‖prev‖ = 5
    assert spectrum_moved(prev, None, 1.0)
    assert not spectrum_moved(prev + np.array([0.0, 0.05]), prev, 0.01)  # 0.05 ≤ 0.01 · 5
    assert spectrum_moved(prev + np.array([0.0, 0.06]), prev, 0.01)
    assert not spectrum_moved(prev.copy(), prev, 0.0)  # an identical spectrum is reused even at 0
    assert spectrum_moved(np.zeros(3), prev, 10.0)  # another length: predict anew


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), "x"])
def test_tolerance_validated(bad: object) -> None:
    with pytest.raises(InputError, match="spectrum_tolerance"):
        check_spectrum_tolerance(bad)  # type: ignore[arg-type]


def test_reuses_within_tolerance_and_counts_predictions(rng: np.random.Generator) -> None:
    model = CountingWhite(rng)
    cache = WhiteCache(model, tolerance=0.01, camera="vnir")
    spec = np.full(16, 500.0)
    white, reused = cache.lookup(spec, 5.0)
    assert not reused
    same, reused = cache.lookup(spec * (1 + 1e-3), 5.0)
    assert reused
    assert same is white
    _, reused = cache.lookup(spec * 1.1, 5.0)
    assert not reused
    assert cache.predicted == len(model.calls) == 2


def test_features_not_counts_are_compared(rng: np.random.Generator) -> None:
    """Doubling counts and integration time leaves the features (counts / t) alone: the white is kept."""
    model = CountingWhite(rng)
    cache = WhiteCache(model, tolerance=0.0)
    spec = rng.uniform(100, 200, 16)
    assert cache.update(spec, 5.0)
    assert not cache.update(spec * 2, 10.0)
    assert cache.update(spec, 10.0)  # same counts, other time: the model input changed


def test_temperature_reaches_model_only_with_a_spectrometer_dark_model(rng: np.random.Generator) -> None:
    plain = CountingWhite(rng)
    WhiteCache(plain).update(np.full(16, 300.0), 5.0, temperature_c=30.0)
    assert plain.calls == [(5.0,)]
    modelled = CountingWhite(rng, spectrometer_dark=True)
    cache = WhiteCache(modelled, tolerance=0.0)
    cache.update(np.full(16, 300.0), 5.0, temperature_c=30.0)
    assert modelled.calls == [(5.0, 30.0)]
    assert cache.update(np.full(16, 300.0), 5.0, temperature_c=31.0)  # the features moved with temperature


def test_a_transformed_spectrum_is_what_is_looked_up(rng: np.random.Generator) -> None:
    """The cache takes the spectrum as given: a caller's correction (e.g. attitude) applies before lookup."""
    model = CountingWhite(rng)
    cache = WhiteCache(model, tolerance=0.0)
    spec = np.full(16, 400.0)
    levelled = spec * 1.25
    white, _ = cache.lookup(levelled, 5.0)
    np.testing.assert_array_equal(white, model.predict(levelled, 5.0))


@pytest.mark.parametrize("dtype", [np.uint16, np.float32, np.float64])
@pytest.mark.parametrize("dark_scaling", ["paper", "fixed"])
def test_reflectance_equals_the_library_function(rng: np.random.Generator, dtype: type, dark_scaling: str) -> None:
    model = CountingWhite(rng)
    cache = WhiteCache(model, dark_scaling=dark_scaling)
    white, _ = cache.lookup(np.full(16, 800.0), 5.0)
    raw = rng.uniform(50, SAT * 1.02, SHAPE).astype(dtype)
    dark_counts = model.dark.astype(np.float64) * SAT
    want = reflectance(
        raw,
        dark_counts,
        white,
        saturation_count=SAT,
        integration_time_ms=12.0,
        base_integration_time_ms=BASE_MS,
        dark_scaling=dark_scaling,
    )
    got = cache.reflectance(raw, 12.0)
    np.testing.assert_array_equal(got, want)
    assert np.isnan(got[raw >= SAT]).all()


def test_reflectance_needs_a_white_and_checks_the_model(rng: np.random.Generator) -> None:
    model = CountingWhite(rng)
    with pytest.raises(InputError, match="no white reference yet"):
        WhiteCache(model, camera="swir").reflectance(np.zeros(SHAPE), 1.0)
    model.gain, model.dark = np.ones((2, 2, 2), np.float32), np.zeros((2, 2, 2), np.float32)  # not the camera's shape
    with pytest.raises(InputError, match="white model returned shape"):
        WhiteCache(model, camera="swir").update(np.full(16, 1.0), 1.0)
