"""Tests of hyperdrive.pipeline.streaming.calibrator (Calibrator) with small synthetic white models."""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import FLOAT32_ATOL
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.pipeline.streaming.calibrator import Calibrator
from hyperdrive.pipeline.streaming.maps import TerrainMaps
from hyperdrive.terrain.indices import normalized_difference
from hyperdrive.terrain.segmentation import otsu_split

MS = 1_000_000  # ns per ms


@dataclass
class FakeWhite:
    """White = gain(r, c, b) · mean(spectrum / t) + dark; features = spectrum / t."""

    gain: np.ndarray
    dark: np.ndarray
    saturation: float
    base_ms: float
    wavelength_nm: np.ndarray

    def __post_init__(self) -> None:
        self.preprocessing = SimpleNamespace(
            camera_saturation_count=self.saturation,
            camera_base_integration_time_ms=self.base_ms,
            camera_dark_norm=self.dark,
            features=lambda counts, t: np.asarray(counts) / t,
            band_wavelength_nm=self.wavelength_nm,
        )
        self.calls = 0

    def predict(self, counts: np.ndarray, t: float) -> np.ndarray:
        self.calls += 1
        level = float(np.mean(counts) / t) / 1000.0
        return (self.gain * level + self.dark).astype(np.float32)


def _model(rng: np.random.Generator, shape: tuple[int, int, int], wl: np.ndarray) -> FakeWhite:
    gain = rng.uniform(0.5, 0.8, shape).astype(np.float32)
    dark = rng.uniform(0.01, 0.02, shape).astype(np.float32)
    return FakeWhite(gain, dark, 1023.0, 10.0, wl)


VNIR_WL = np.linspace(670, 950, 6)
SWIR_WL = np.linspace(1120, 1660, 4)


def _frame(
    model: FakeWhite, refl: np.ndarray, spectrum_level: float, t_ms: float, dark_scaling: str = "paper"
) -> np.ndarray:
    """Raw counts whose exact reflectance is ``refl`` under ``spectrum_level`` (inverse of eq. 11).

    R = (raw/D − d)·t_s / (W − k·d) with t_s = t_base/t and k = t_s ("paper") or 1 ("fixed").
    """
    ts = model.base_ms / t_ms
    k = ts if dark_scaling == "paper" else 1.0
    white = model.gain * (spectrum_level / 1000.0) + model.dark
    norm = model.dark + refl * (white - k * model.dark) / ts
    return (norm * model.saturation).astype(np.float32)


def test_reflectance_recovered_exactly_and_white_reused(rng: np.random.Generator) -> None:
    m = _model(rng, (4, 5, 6), VNIR_WL)
    cal = Calibrator(m, indices=("ndvi",))
    refl = rng.uniform(0.1, 0.9, (4, 5, 6)).astype(np.float32)
    spec = np.full(16, 500.0)
    out = []
    for k in range(5):
        cal.push_spectrum("vis-nir", spec * (1 + 1e-4 * k), k * 100 * MS, 0.5)
        cal.push_frame("vnir", _frame(m, refl, 1000.0, 12.0), k * 100 * MS, 12.0)
        out.extend(cal.poll())
    out.extend(cal.flush())
    assert len(out) == 5
    for r in out:
        np.testing.assert_allclose(r.reflectance["vnir"], refl, atol=1e-4)
        assert r.skew_ns["vnir"] == 0
        assert r.reflectance["vnir"].dtype == np.float32
    # the spectrum changed by 1e-4 relative: well inside the default tolerance → one prediction
    assert [r.white_regenerated["vnir"] for r in out] == [True, False, False, False, False]
    assert m.calls == 1
    assert cal.stats.white_regenerations == 1
    assert "exposure" in out[0].__dataclass_fields__
    assert "vnir" in out[0].exposure
    assert "vnir/ndvi" in out[0].maps
    assert "vnir/vegetation" in out[0].maps


@pytest.mark.parametrize("dark_scaling", ["paper", "fixed"])
def test_dark_scaling_options_each_exact_for_their_dark_model(rng: np.random.Generator, dark_scaling: str) -> None:
    m = _model(rng, (3, 4, 6), VNIR_WL)
    refl = rng.uniform(0.1, 0.9, (3, 4, 6)).astype(np.float32)
    raw = _frame(m, refl, 1000.0, 4.0, dark_scaling)
    results = {}
    for option in ("paper", "fixed"):
        cal = Calibrator(m, dark_scaling=option)
        cal.push_spectrum("vis-nir", np.full(16, 500.0), 0, 0.5)
        cal.push_frame("vnir", raw, 0, 4.0)
        (res,) = cal.flush()
        results[option] = res.reflectance["vnir"]
    np.testing.assert_allclose(results[dark_scaling], refl, atol=1e-4)
    other = "fixed" if dark_scaling == "paper" else "paper"
    assert np.max(np.abs(results[other] - refl)) > 1e-3  # t = base / 2.5: the two equations differ
    # the batch equation with the same option gives the same cube
    from hyperdrive.calibration.reflectance import reflectance

    batch = reflectance(
        raw,
        m.dark * m.saturation,
        m.gain + m.dark,
        saturation_count=m.saturation,
        integration_time_ms=4.0,
        base_integration_time_ms=m.base_ms,
        dark_scaling=dark_scaling,
    )
    np.testing.assert_allclose(batch, results[dark_scaling], atol=1e-5)
    with pytest.raises(InputError, match="dark_scaling"):
        Calibrator(m, dark_scaling="linear")


def test_white_regenerated_when_spectrum_changes(rng: np.random.Generator) -> None:
    m = _model(rng, (3, 3, 6), VNIR_WL)
    cal = Calibrator(m, spectrum_tolerance=0.05, indices=())
    refl = np.full((3, 3, 6), 0.5, np.float32)
    levels = [1000.0, 1010.0, 1200.0, 1200.0]  # +1 % (reuse), +20 % (regenerate), same (reuse)
    out = []
    for k, lv in enumerate(levels):
        cal.push_spectrum("vis-nir", np.full(8, lv / 2), k * MS, 0.5)
        cal.push_frame("vnir", _frame(m, refl, lv, 10.0), k * MS, 10.0)
        out.extend(cal.poll())
    out.extend(cal.flush())
    assert [r.white_regenerated["vnir"] for r in out] == [True, False, True, False]
    # the reused white (1 % off) biases the reflectance by ≈ 1 %; the fresh one is exact
    np.testing.assert_allclose(out[2].reflectance["vnir"], refl, atol=1e-4)
    assert abs(float(np.nanmean(out[1].reflectance["vnir"])) - 0.5 * 1.01) < 0.01


def test_reflectance_saturated_and_invalid_are_nan(rng: np.random.Generator) -> None:
    m = _model(rng, (2, 2, 6), VNIR_WL)
    m.gain[0, 0, 0] = 0.0  # white == dark → invalid denominator
    cal = Calibrator(m, indices=())
    raw = _frame(m, np.full((2, 2, 6), 0.5, np.float32), 1000.0, 10.0)
    raw[1, 1, 2] = 1023.0  # saturated
    cal.push_spectrum("vis-nir", np.full(4, 500.0), 0, 0.5)
    cal.push_frame("vnir", raw, 0, 10.0)
    (r,) = list(cal.flush())
    cube = r.reflectance["vnir"]
    assert np.isnan(cube[0, 0, 0])
    assert np.isnan(cube[1, 1, 2])
    assert np.isfinite(cube).sum() == cube.size - 2
    assert not np.isinf(cube).any()


def test_frames_before_spectra_any_order_and_nearest_spectrum(rng: np.random.Generator) -> None:
    m = _model(rng, (2, 3, 6), VNIR_WL)
    cal = Calibrator(m, indices=(), max_skew_ns=50 * MS)
    refl = np.full((2, 3, 6), 0.4, np.float32)
    cal.push_frame("vnir", _frame(m, refl, 1000.0, 10.0), 100 * MS, 10.0)
    assert list(cal.poll()) == []  # no spectrum yet: the frame waits
    assert cal.stats.pending == 1
    cal.push_spectrum("vis-nir", np.full(4, 500.0), 130 * MS, 0.5)
    cal.push_spectrum("vis-nir", np.full(4, 500.0), 90 * MS, 0.5)  # out of order, nearer
    (r,) = list(cal.poll())
    assert r.spectrum_timestamp_ns["vnir"] == 90 * MS
    assert r.skew_ns["vnir"] == 10 * MS


def test_frame_without_spectrum_within_skew_is_dropped_and_counted(rng: np.random.Generator) -> None:
    m = _model(rng, (2, 2, 6), VNIR_WL)
    cal = Calibrator(m, indices=(), max_skew_ns=10 * MS)
    raw = _frame(m, np.full((2, 2, 6), 0.4, np.float32), 1000.0, 10.0)
    cal.push_spectrum("vis-nir", np.full(4, 500.0), 0, 0.5)
    cal.push_frame("vnir", raw, 500 * MS, 10.0)  # 500 ms after the only spectrum
    cal.push_spectrum("vis-nir", np.full(4, 500.0), 1000 * MS, 0.5)
    assert list(cal.poll()) == []
    s = cal.stats
    assert s.dropped_no_spectrum == 1
    assert s.calibrated == 0
    assert s.balanced


def test_bounded_queue_drops_oldest(rng: np.random.Generator) -> None:
    m = _model(rng, (2, 2, 6), VNIR_WL)
    cal = Calibrator(m, indices=(), max_queue=3)
    raw = _frame(m, np.full((2, 2, 6), 0.4, np.float32), 1000.0, 10.0)
    for k in range(5):  # no spectrum yet: all wait, two oldest dropped
        cal.push_frame("vnir", raw, k * MS, 10.0)
    assert cal.stats.dropped_queue == 2
    assert cal.stats.pending == 3
    cal.push_spectrum("vis-nir", np.full(4, 500.0), 10 * MS, 0.5)
    out = list(cal.flush())
    assert [r.timestamp_ns for r in out] == [2 * MS, 3 * MS, 4 * MS]
    assert cal.stats.balanced
    assert cal.stats.pending == 0


def _toy_registrar(vnir: np.ndarray, swir: np.ndarray) -> SimpleNamespace:
    """Stack the overlapping top-left corners (stands in for the homography warp)."""
    r, c = min(vnir.shape[0], swir.shape[0]), min(vnir.shape[1], swir.shape[1])
    cube = np.concatenate([vnir[:r, :c], swir[:r, :c]], axis=2)
    return SimpleNamespace(cube=cube, wavelength_nm=np.concatenate([VNIR_WL, SWIR_WL]))


def test_vnir_swir_pairs_registered_with_maps(rng: np.random.Generator) -> None:
    mv, ms = _model(rng, (4, 5, 6), VNIR_WL), _model(rng, (3, 4, 4), SWIR_WL)
    cal = Calibrator(mv, ms, registrar=_toy_registrar, max_skew_ns=20 * MS)
    rv = rng.uniform(0.2, 0.8, (4, 5, 6)).astype(np.float32)
    rs = rng.uniform(0.2, 0.8, (3, 4, 4)).astype(np.float32)
    out = []
    for k in range(4):
        t = k * 100 * MS
        cal.push_spectrum("vis-nir", np.full(8, 500.0), t, 0.5)
        cal.push_spectrum("nir", np.full(8, 500.0), t + MS, 50.0)
        cal.push_frame("swir", _frame(ms, rs, 1000.0 / 50 * 50, 5.0), t + 3 * MS, 5.0)
        cal.push_frame("vnir", _frame(mv, rv, 1000.0, 10.0), t, 10.0)
        out.extend(cal.poll())
    out.extend(cal.flush())
    assert len(out) == 4
    for r in out:
        assert r.cameras == ("vnir", "swir")
        assert r.camera_skew_ns == 3 * MS
        assert r.registered is not None
        assert r.registered.shape == (3, 4, 10)
        assert set(r.maps) == {"ndvi", "vegetation", "smc"}
        expected = normalized_difference(r.registered, r.registered_wavelength_nm, 1300.0, 1119.0).map
        np.testing.assert_array_equal(r.maps["smc"], expected)
    s = cal.stats
    assert s.calibrated == 8
    assert s.results == 4
    assert s.balanced


def test_single_frame_emitted_when_partner_missing(rng: np.random.Generator) -> None:
    mv, ms = _model(rng, (4, 5, 6), VNIR_WL), _model(rng, (3, 4, 4), SWIR_WL)
    cal = Calibrator(mv, ms, registrar=_toy_registrar, max_skew_ns=20 * MS)
    cal.push_spectrum("vis-nir", np.full(8, 500.0), 0, 0.5)
    cal.push_spectrum("vis-nir", np.full(8, 500.0), 200 * MS, 0.5)
    cal.push_frame("vnir", _frame(mv, np.full((4, 5, 6), 0.5, np.float32), 1000.0, 10.0), 0, 10.0)
    out = list(cal.flush())
    assert len(out) == 1
    assert out[0].cameras == ("vnir",)
    assert out[0].registered is None


def test_soak_accounting_invariant_and_bounded_memory(rng: np.random.Generator) -> None:
    """300 frames with random gaps, reordering and bursts: every frame accounted for, queue bounded."""
    mv, ms = _model(rng, (4, 4, 6), VNIR_WL), _model(rng, (3, 3, 4), SWIR_WL)
    cal = Calibrator(mv, ms, registrar=_toy_registrar, max_queue=5, max_skew_ns=60 * MS, max_spectra=16)
    rv, rs = np.full((4, 4, 6), 0.5, np.float32), np.full((3, 3, 4), 0.5, np.float32)
    raw_v, raw_s = _frame(mv, rv, 1000.0, 10.0), _frame(ms, rs, 1000.0, 10.0)
    n_results = 0
    pushed = 0
    for k in range(150):
        t = k * 100 * MS
        if rng.random() > 0.1:
            cal.push_spectrum("vis-nir", np.full(8, 500.0 + rng.normal()), t + int(rng.integers(-5, 5)) * MS, 0.5)
        if rng.random() > 0.1:
            cal.push_spectrum("nir", np.full(8, 500.0), t + int(rng.integers(-5, 5)) * MS, 50.0)
        cal.push_frame("vnir", raw_v, t, 10.0)
        cal.push_frame("swir", raw_s, t + 2 * MS, 10.0)
        pushed += 2
        if rng.random() > 0.3:  # sometimes the consumer stalls
            n_results += len(list(cal.poll()))
        s = cal.stats
        assert s.balanced
        assert s.received == pushed
        assert len(cal._queue) <= 5
        assert all(len(b) <= 16 for b in cal._spectra.values())
    n_results += len(list(cal.flush()))
    s = cal.stats
    assert s.pending == 0
    assert s.balanced
    assert s.received == 300 == s.calibrated + s.dropped_queue + s.dropped_no_spectrum
    assert s.results == n_results
    assert s.calibrated > 0


def test_results_generator_feeds_events(rng: np.random.Generator) -> None:
    m = _model(rng, (2, 2, 6), VNIR_WL)
    cal = Calibrator(m, indices=())
    raw = _frame(m, np.full((2, 2, 6), 0.3, np.float32), 1000.0, 10.0)
    events = [("spectrum", ("vis-nir", np.full(4, 500.0), 0, 0.5)), ("frame", ("vnir", raw, 0, 10.0))]
    out = list(cal.results(iter(events)))
    assert len(out) == 1
    np.testing.assert_allclose(out[0].reflectance["vnir"], 0.3, atol=1e-4)


def test_streaming_maps_are_the_terrain_library_reference() -> None:
    """The calibrator's maps are terrain/'s normalized difference (eq. 14) and Otsu split, known values."""
    from skimage.filters import threshold_otsu

    cube = np.zeros((2, 3, 3), np.float32)
    cube[..., 0] = [[0.1, 0.2, 0.3], [0.0, 0.4, 0.05]]  # 661-ish
    cube[..., 2] = [[0.5, 0.2, 0.6], [0.0, 0.1, 0.7]]  # 901-ish
    wl = np.array([660.0, 780.0, 900.0])
    maps = TerrainMaps(["ndvi"]).on_cube(cube, wl, prefix="")
    nd = maps["ndvi"]
    np.testing.assert_allclose(nd[0], [0.4 / 0.6, 0.0, 0.3 / 0.9], atol=FLOAT32_ATOL)
    assert np.isnan(nd[1, 0])
    np.testing.assert_allclose(nd[1, 1:], [-0.3 / 0.5, 0.65 / 0.75], atol=FLOAT32_ATOL)
    np.testing.assert_array_equal(nd, normalized_difference(cube, wl, 901.0, 661.0).map)
    finite = nd[np.isfinite(nd)]
    np.testing.assert_array_equal(maps["vegetation"], np.nan_to_num(nd, nan=-1) > threshold_otsu(finite))
    np.testing.assert_array_equal(maps["vegetation"], otsu_split(nd)[1])
    assert not otsu_split(np.full((2, 2), 0.5, np.float32))[1].any()
    # a cube without bands near both wavelengths gives no map rather than a far-off band
    assert TerrainMaps(["ndvi", "smc"]).on_cube(cube, wl, prefix="").keys() == {"ndvi", "vegetation"}


def test_errors(rng: np.random.Generator) -> None:
    m = _model(rng, (2, 2, 6), VNIR_WL)
    with pytest.raises(ConfigurationError, match="at least one white model"):
        Calibrator()
    with pytest.raises(ConfigurationError, match="unknown terrain indices"):
        Calibrator(m, indices=("nope",))
    with pytest.raises(InputError, match="spectrum_tolerance"):
        Calibrator(m, spectrum_tolerance=-1)
    with pytest.raises(InputError, match="max_queue"):
        Calibrator(m, max_queue=0)
    with pytest.raises(InputError, match="max_skew_ns"):
        Calibrator(m, max_skew_ns=-1)
    cal = Calibrator(m)
    with pytest.raises(ConfigurationError, match="no white model for camera 'swir'"):
        cal.push_frame("swir", np.zeros((2, 2, 6)), 0, 1.0)
    with pytest.raises(InputError, match="has shape"):
        cal.push_frame("vnir", np.zeros((2, 3, 6)), 0, 1.0)
    with pytest.raises(InputError, match="NaN"):
        cal.push_frame("vnir", np.full((2, 2, 6), np.nan), 0, 1.0)
    with pytest.raises(InputError, match="integration time"):
        cal.push_frame("vnir", np.zeros((2, 2, 6)), 0, 0.0)
    with pytest.raises(InputError, match="timestamp must be an integer"):
        cal.push_frame("vnir", np.zeros((2, 2, 6)), 1.5, 1.0)  # type: ignore[arg-type]
    with pytest.raises(ConfigurationError, match="not paired"):
        cal.push_spectrum("nir", np.ones(4), 0, 1.0)
    with pytest.raises(InputError, match="finite 1-D"):
        cal.push_spectrum("vis-nir", np.array([1.0, np.nan]), 0, 1.0)
    with pytest.raises(InputError, match="negative values"):
        cal.push_spectrum("vis-nir", np.array([1.0, -2.0]), 0, 1.0)
    with pytest.raises(InputError, match="integration time must be a number"):
        cal.push_spectrum("vis-nir", np.ones(4), 0, "fast")  # type: ignore[arg-type]
    cal._n_pixels["vis-nir"] = 4
    with pytest.raises(InputError, match="the model expects 4"):
        cal.push_spectrum("vis-nir", np.ones(5), 0, 1.0)
    assert cal.stats.received == 0  # rejected frames are not counted as received


# -- fast modes: maps-only registration, recycled cubes, background worker ------------------------

H_V = np.array([[3.0, 0.05, 4.0], [-0.02, 3.1, 2.0], [0.0, 0.0, 1.0]])
H_S = np.array([[4.0, 0.0, 1.0], [0.02, 4.0, 0.0], [0.0, 0.0, 1.0]])


def _registrar_pair(rng: np.random.Generator):
    from hyperdrive.registration import Registrar

    mv, ms = _model(rng, (30, 40, 6), VNIR_WL), _model(rng, (25, 30, 4), SWIR_WL)
    reg = Registrar((30, 40), (25, 30), (100, 130), (H_V, H_S), vnir_wavelength_nm=VNIR_WL, swir_wavelength_nm=SWIR_WL)
    return mv, ms, reg


def _drive(cal: Calibrator, mv: FakeWhite, ms: FakeWhite, rng: np.random.Generator, n: int, start: int = 0) -> list:
    out = []
    for k in range(start, start + n):
        t = k * 100 * MS
        rv = rng.uniform(0.1, 0.9, mv.gain.shape).astype(np.float32)
        rs = rng.uniform(0.1, 0.9, ms.gain.shape).astype(np.float32)
        cal.push_spectrum("vis-nir", np.full(8, 500.0), t, 0.5)
        cal.push_spectrum("nir", np.full(8, 500.0), t, 50.0)
        cal.push_frame("vnir", _frame(mv, rv, 1000.0, 10.0), t, 10.0)
        cal.push_frame("swir", _frame(ms, rs, 1000.0, 10.0), t + MS, 10.0)
        out.extend(cal.poll())
    out.extend(cal.flush())
    return out


def test_maps_only_mode_registers_native_index_maps(rng: np.random.Generator) -> None:
    from hyperdrive.registration import Registrar

    mv, ms, reg = _registrar_pair(rng)
    full = _drive(Calibrator(mv, ms, registrar=reg), mv, ms, np.random.default_rng(5), 2)
    fast = _drive(Calibrator(mv, ms, registrar=reg, register_cube=False), mv, ms, np.random.default_rng(5), 2)
    assert len(fast) == len(full) == 2
    # independent reference: the native NDVI / SMC maps warped with a one-band-per-camera registrar
    ref_reg = Registrar((30, 40), (25, 30), (100, 130), (H_V, H_S), vnir_wavelength_nm=[1], swir_wavelength_nm=[2])
    for f, r in zip(fast, full, strict=True):
        assert f.registered is None
        assert set(f.maps) == {"ndvi", "vegetation", "smc"}
        nd = normalized_difference(f.reflectance["vnir"], VNIR_WL, 901.0, 661.0).map
        smc = normalized_difference(f.reflectance["swir"], SWIR_WL, 1300.0, 1119.0).map
        want = ref_reg(nd, smc).cube
        np.testing.assert_allclose(f.maps["ndvi"], want[..., 0], atol=1e-6)
        np.testing.assert_allclose(f.maps["smc"], want[..., 1], atol=1e-6)
        np.testing.assert_array_equal(f.maps["vegetation"], otsu_split(f.maps["ndvi"])[1])
        assert f.maps["ndvi"].shape == r.maps["ndvi"].shape == reg.output_shape[:2]
        # the index of interpolated bands differs from the interpolated index only where the scene varies
        assert float(np.nanmean(np.abs(f.maps["ndvi"] - r.maps["ndvi"]))) < 0.2
    with pytest.raises(ConfigurationError, match="register_cube=False needs"):
        _drive(Calibrator(mv, ms, registrar=_toy_registrar_any, register_cube=False), mv, ms, rng, 1)


def _toy_registrar_any(vnir: np.ndarray, swir: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(cube=vnir, wavelength_nm=VNIR_WL)


def test_background_worker_and_recycled_buffers_match_sync(rng: np.random.Generator) -> None:
    mv, ms, reg = _registrar_pair(rng)
    sync = _drive(Calibrator(mv, ms, registrar=reg), mv, ms, np.random.default_rng(9), 5)
    with Calibrator(mv, ms, registrar=reg, background=True, max_queue=3) as cal:
        bg = _drive(cal, mv, ms, np.random.default_rng(9), 5)
        assert cal.stats.balanced
        assert cal.stats.results == 5
    assert [r.timestamp_ns for r in bg] == [r.timestamp_ns for r in sync]
    for a, b in zip(bg, sync, strict=True):
        assert a.registered is not None
        assert b.registered is not None
        np.testing.assert_array_equal(a.registered, b.registered)
        np.testing.assert_array_equal(a.maps["ndvi"], b.maps["ndvi"])
    # recycled cubes: results 0 and 2 share one buffer with two buffers; the latest result is intact
    cal2 = Calibrator(mv, ms, registrar=reg, registered_buffers=2)
    rec = _drive(cal2, mv, ms, np.random.default_rng(9), 5)
    assert rec[0].registered is not None
    assert rec[2].registered is not None
    assert np.shares_memory(rec[0].registered, rec[2].registered)
    np.testing.assert_array_equal(rec[-1].registered, sync[-1].registered)
    with pytest.raises(InputError, match="registered_buffers"):
        Calibrator(mv, registered_buffers=-1)


def test_default_recycling_never_overwrites_kept_results(rng: np.random.Generator) -> None:
    mv, ms, reg = _registrar_pair(rng)

    def fresh(v, s, out=None):  # no output_shape: the calibrator never hands it a buffer
        assert out is None
        return reg(v, s)

    truth = _drive(Calibrator(mv, ms, registrar=fresh), mv, ms, np.random.default_rng(9), 6)
    cal = Calibrator(mv, ms, registrar=reg)
    kept = _drive(cal, mv, ms, np.random.default_rng(9), 6)  # every result held
    assert cal._pool.reused == 0
    for i, (a, b) in enumerate(zip(kept, truth, strict=True)):
        assert a.registered is not None
        np.testing.assert_array_equal(a.registered, b.registered)
        for c in kept[:i]:
            assert not np.shares_memory(a.registered, c.registered)
    # results dropped as they come: their cubes are written again, and every result is still right
    cal = Calibrator(mv, ms, registrar=reg)
    gen = np.random.default_rng(9)
    last = None
    for k in range(6):
        (last,) = _drive(cal, mv, ms, gen, 1, start=k)
        np.testing.assert_array_equal(last.registered, truth[k].registered)
    assert cal._pool.reused >= 4
    # a view the caller keeps pins its cube too
    view = last.registered[..., 0]
    del last
    (nxt,) = _drive(cal, mv, ms, gen, 1, start=6)
    assert not np.shares_memory(view, nxt.registered)


def test_background_worker_error_reaches_the_caller(rng: np.random.Generator) -> None:
    mv, ms = _model(rng, (4, 5, 6), VNIR_WL), _model(rng, (3, 4, 4), SWIR_WL)

    def broken(v: np.ndarray, s: np.ndarray) -> SimpleNamespace:
        raise InputError("registrar exploded")

    cal = Calibrator(mv, ms, registrar=broken, background=True)
    with pytest.raises(InputError, match="registrar exploded"):
        _drive(cal, mv, ms, rng, 3)
    cal.close()
    cal.close()  # idempotent


def test_soak_background_accounting(rng: np.random.Generator) -> None:
    """The 300-frame soak in background mode: every frame accounted for at every step."""
    mv, ms = _model(rng, (4, 4, 6), VNIR_WL), _model(rng, (3, 3, 4), SWIR_WL)
    raw_v = _frame(mv, np.full((4, 4, 6), 0.5, np.float32), 1000.0, 10.0)
    raw_s = _frame(ms, np.full((3, 3, 4), 0.5, np.float32), 1000.0, 10.0)
    n_results = 0
    with Calibrator(mv, ms, registrar=_toy_registrar, max_queue=5, max_skew_ns=60 * MS, background=True) as cal:
        for k in range(150):
            t = k * 100 * MS
            if rng.random() > 0.1:
                cal.push_spectrum("vis-nir", np.full(8, 500.0), t + int(rng.integers(-5, 5)) * MS, 0.5)
            if rng.random() > 0.1:
                cal.push_spectrum("nir", np.full(8, 500.0), t, 50.0)
            cal.push_frame("vnir", raw_v, t, 10.0)
            cal.push_frame("swir", raw_s, t + 2 * MS, 10.0)
            if rng.random() > 0.3:
                n_results += len(list(cal.poll()))
            assert cal.stats.balanced
        n_results += len(list(cal.flush()))
        s = cal.stats
    assert s.pending == 0
    assert s.received == 300 == s.calibrated + s.dropped_queue + s.dropped_no_spectrum
    assert s.results == n_results > 0


@pytest.mark.parametrize(
    "cube",
    [
        np.ones((4, 5, 6), np.complex64),
        np.ones((4, 5, 6), bool),
        np.full((4, 5, 6), "1"),
        np.full((4, 5, 6), None, dtype=object),
    ],
    ids=["complex", "bool", "str", "object"],
)
def test_push_frame_refuses_non_real_cubes(rng: np.random.Generator, cube: np.ndarray) -> None:
    mv = _model(rng, (4, 5, 6), VNIR_WL)
    cal = Calibrator(mv)
    with pytest.raises(InputError, match=r"dtype .* is not real numbers"):
        cal.push_frame("vnir", cube, 10 * MS, 10.0)
    assert cal.stats.received == 0
    assert cal.stats.balanced


def test_push_spectrum_refuses_text(rng: np.random.Generator) -> None:
    cal = Calibrator(_model(rng, (4, 5, 6), VNIR_WL))
    with pytest.raises(InputError, match=r"dtype <U1 is not real numbers"):
        cal.push_spectrum("vis-nir", np.array(["a", "b"]), 0, 0.5)
    with pytest.raises(InputError, match="not real numbers"):
        cal.push_spectrum("vis-nir", [1.0, "x"], 0, 0.5)


def test_poll_accounts_for_every_frame_when_one_fails(rng: np.random.Generator) -> None:
    mv = _model(rng, (4, 5, 6), VNIR_WL)
    bad_level = 7777.0

    def predict(counts: np.ndarray, t: float) -> np.ndarray:
        if counts[0] == bad_level:
            raise InputError("model refuses this spectrum")
        return FakeWhite.predict(mv, counts, t)

    mv.predict = predict  # type: ignore[method-assign]
    cal = Calibrator(mv, max_queue=8)
    refl = rng.uniform(0.1, 0.9, (4, 5, 6)).astype(np.float32)
    for t_ms in (0, 1, 3, 4):  # frames at 0 and 1 ms pair with the bad spectrum, 3 and 4 ms with the good one
        cal.push_frame("vnir", _frame(mv, refl, 1000.0, 10.0), t_ms * MS, 10.0)
    cal.push_spectrum("vis-nir", np.full(8, bad_level), 1 * MS, 10.0)
    cal.push_spectrum("vis-nir", np.full(8, 1000.0), 3 * MS + MS // 2, 10.0)
    with pytest.raises(InputError, match="refuses this spectrum"):
        list(cal.poll())
    s = cal.stats
    assert s.failed == 1
    assert s.calibrated == 0
    assert s.pending == 3
    assert s.balanced
    with pytest.raises(InputError, match="refuses this spectrum"):
        list(cal.poll())  # the second frame pairs with the same bad spectrum
    out = list(cal.flush())
    s = cal.stats
    assert len(out) == 2
    assert s.failed == 2
    assert s.calibrated == 2
    assert s.pending == 0
    assert s.balanced
