"""The campaign white panel brought to a white under the whole sky (calibration/panel.py)."""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive.calibration.attitude import TileCorrection
from hyperdrive.calibration.panel import (
    campaign_panel_factors,
    panel_factors,
    resolve_panel_sky_view,
    validate_panel_sky_view,
)
from hyperdrive.errors import ConfigurationError, HyperdriveError
from hyperdrive.sensors import solar

LAT, LON = 42.36, -71.06  # Boston, the simulator's site
NOON_UTC_NS = int(np.datetime64("2023-06-16T16:45:00", "ns").astype(np.int64))


class _Dark:
    """A preprocessing stand-in whose spectrometer dark is 100 counts everywhere."""

    def spectrometer_dark_counts(self, t_ms, temperature_c=None):
        t = np.asarray(t_ms, dtype=np.float64)
        return np.full((*t.shape, 4), 100.0)


def _tile(scale: float = 1.0) -> TileCorrection:
    return TileCorrection(LAT, LON, 0.0, scale)


def _spectra(signal_per_ms: np.ndarray, t_ms: float = 2.0) -> np.ndarray:
    """4-pixel spectra whose dark-corrected sum over pixels is ``signal_per_ms`` [counts/ms]."""
    return 100.0 + np.repeat(np.asarray(signal_per_ms, dtype=np.float64)[:, None] * t_ms / 4.0, 4, axis=1)


def test_overcast_gets_one_over_the_sky_view_clear_sun_nearly_one() -> None:
    zenith, _ = solar.sun_position(np.int64(NOON_UTC_NS), LAT, LON)
    clear = float(solar.clear_sky_ghi(zenith))
    # readings at 8 % of the clear sky (grey cloud) and at the clear sky, with the scale 1 count/ms per W/m²
    sig = np.array([0.08 * clear, clear])
    s = panel_factors(_tile(), _Dark(), _spectra(sig), [2.0, 2.0], [NOON_UTC_NS] * 2, 0.98)
    f = solar.erbs_direct_share(sig, zenith, solar.day_of_year(np.int64(NOON_UTC_NS)))
    np.testing.assert_allclose(s, 1.0 / (f + 0.98 * (1 - f)), rtol=1e-12)
    assert s[0] == pytest.approx(1 / 0.98, rel=2e-3)  # nearly all diffuse: the hidden 2 % comes back
    assert 1.0 < s[1] < 1.005  # clear sun: only the diffuse part's share
    # a whole-sky panel needs no correction, and night readings are treated as all diffuse
    np.testing.assert_allclose(panel_factors(_tile(), _Dark(), _spectra(sig), [2.0, 2.0], [NOON_UTC_NS] * 2, 1.0), 1.0)
    night = NOON_UTC_NS + 12 * 3600 * 10**9
    assert panel_factors(_tile(), _Dark(), _spectra(sig[:1]), [2.0], [night], 0.9)[0] == pytest.approx(1 / 0.9)


@pytest.mark.parametrize("bad", [0.0, 0.3, 1.2, float("nan"), "x", None])
def test_sky_view_validated(bad) -> None:
    with pytest.raises(ConfigurationError, match="panel sky view"):
        validate_panel_sky_view(bad)


class _Store:
    def __init__(self, attrs):
        self.dataset = type("D", (), {"attrs": attrs})()


def test_auto_needs_a_recorded_sky_view_and_a_site() -> None:
    assert resolve_panel_sky_view(_Store({}), "auto") is None
    assert resolve_panel_sky_view(_Store({"camera_target_sky_view": 0.97}), "auto") is None  # no site
    site = {"site_latitude_deg": LAT, "site_longitude_deg": LON}
    assert resolve_panel_sky_view(_Store({**site, "camera_target_sky_view": 0.97}), "auto") == 0.97
    assert resolve_panel_sky_view(_Store({**site, "camera_target_sky_view": 1.0}), "auto") is None
    assert resolve_panel_sky_view(_Store(site), 0.95) == 0.95
    assert resolve_panel_sky_view(_Store(site), None) is None
    with pytest.raises(HyperdriveError, match="unknown panel_sky_view"):
        resolve_panel_sky_view(_Store(site), "on")
    with pytest.raises(ConfigurationError, match="site"):
        campaign_panel_factors(_Store({}), _Dark(), 0.98)


@pytest.mark.extra("sim")
def test_training_targets_and_static_white_brought_to_the_whole_sky(tmp_path) -> None:
    """A simulated campaign records its panel's sky view: the trained white and the baselines' capture are
    raised by the factor, the config says so, and ``panel_sky_view=None`` is the uncorrected model."""
    from hyperdrive.calibration.models import load_white_model, train_white_model
    from hyperdrive.evaluation import noon_capture
    from hyperdrive.io.campaign import open_campaign
    from hyperdrive.simulation.campaign import CAMERA_TARGET, simulate_campaign

    store = open_campaign(simulate_campaign(tmp_path / "c.zarr", camera="vnir", preset="tiny", show_progress=False))
    assert resolve_panel_sky_view(store) == CAMERA_TARGET.sky_view < 1.0
    on = train_white_model(store, "physical", seed=0, show_progress=False, augment=False)
    off = train_white_model(store, "physical", seed=0, show_progress=False, augment=False, panel_sky_view=None)
    assert on.config["panel_sky_view"] == CAMERA_TARGET.sky_view
    assert off.config["panel_sky_view"] is None
    assert load_white_model(on.save(tmp_path / "m")).config["panel_sky_view"] == CAMERA_TARGET.sky_view
    factors = campaign_panel_factors(
        store, on.preprocessing, CAMERA_TARGET.sky_view, tile=on.preprocessing.tile_correction,
        fit_samples=np.asarray(on.config["split"]["train"]),
    )  # fmt: skip
    assert np.all(factors >= 1.0)
    assert np.all(factors <= 1.0 / CAMERA_TARGET.sky_view + 1e-9)
    assert factors.max() - factors.min() > 0.005  # sunny and cloudy samples differ
    # the gain through the origin is a factor-weighted mean of the per-sample ratios
    ratio = on.gain / off.gain
    assert float(np.median(ratio)) == pytest.approx(float(np.mean(factors)), abs=0.004)
    assert float(ratio.min()) > 1.0
    train = np.asarray(on.config["split"]["train"])
    capture = noon_capture(store, train)
    assert capture.whole_sky_factor == pytest.approx(factors[capture.sample], rel=0.005)
    assert noon_capture(store, train, panel_sky_view=None).whole_sky_factor == 1.0
