"""The calibration path's sun (sensors/solar.py): published formulas, checked against pvlib where installed."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from hyperdrive.sensors import solar

T_2023 = np.datetime64("2023-01-01", "ns").astype(np.int64)


def test_equinox_noon_and_night() -> None:
    """At the March equinox the sun at local solar noon stands at the latitude's zenith, due south/north."""
    noon_greenwich = np.datetime64("2023-03-20T12:07:00", "ns").astype(np.int64)  # equation of time ≈ +7 min
    z, a = solar.sun_position(noon_greenwich, 42.0, 0.0)
    assert float(z) == pytest.approx(42.0, abs=0.5)
    assert float(a) == pytest.approx(180.0, abs=2.0)
    z, a = solar.sun_position(noon_greenwich, -30.0, 0.0)
    assert float(z) == pytest.approx(30.0, abs=0.5)
    assert min(float(a), 360 - float(a)) < 2.0  # north
    midnight = noon_greenwich + 12 * 3600 * 10**9
    assert float(solar.sun_position(midnight, 42.0, 0.0)[0]) > 120
    assert solar.day_of_year(np.array([T_2023, T_2023 + 40 * 86400 * 10**9])).tolist() == [1, 41]


def test_clear_sky_and_erbs_formulas() -> None:
    assert float(solar.clear_sky_ghi(0.0)) == pytest.approx(1098.0 * np.exp(-0.059))
    assert float(solar.clear_sky_ghi(95.0)) == 0.0
    e0 = float(solar.extraterrestrial_irradiance(1))
    assert 1405 < e0 < 1420  # perihelion
    # Erbs: kt ≤ 0.22 → diffuse fraction 1 − 0.09 kt; kt > 0.8 → 0.165
    kt_low = 0.1 * e0
    assert float(solar.erbs_direct_share(kt_low, 0.0, 1)) == pytest.approx(0.09 * 0.1)
    assert float(solar.erbs_direct_share(0.9 * e0, 0.0, 1)) == pytest.approx(1 - 0.165)
    assert float(solar.erbs_direct_share(500.0, 88.0, 1)) == 0.0
    assert float(solar.erbs_direct_share(0.0, 30.0, 1)) == 0.0


def test_agrees_with_pvlib() -> None:
    pytest.importorskip("pvlib")
    import pandas as pd
    from pvlib.clearsky import haurwitz
    from pvlib.irradiance import erbs

    from hyperdrive.sensors.geometry import sun_position as spa

    rng = np.random.default_rng(0)
    t = T_2023 + rng.integers(0, 365 * 86400, 500) * 10**9
    for lat, lon in ((42.34, -71.09), (-33.9, 151.2), (64.1, -21.9), (0.0, 30.0)):
        z1, a1 = solar.sun_position(t, lat, lon)
        z2, a2 = spa(t, lat, lon)
        day = z2 < 85
        assert np.abs(z1 - z2)[day].max() < 0.03
        assert np.abs((a1 - a2 + 180) % 360 - 180)[day].max() < 0.1
    z = np.linspace(0, 89, 30)
    np.testing.assert_allclose(solar.clear_sky_ghi(z), haurwitz(pd.Series(z))["ghi"].to_numpy(), rtol=1e-12)
    ghi, zz, doy = rng.uniform(1, 1100, 200), rng.uniform(0, 86, 200), rng.integers(1, 366, 200)
    f_pvlib = np.clip(1 - np.asarray(erbs(ghi, zz, doy)["dhi"]) / ghi, 0, 1)
    np.testing.assert_allclose(solar.erbs_direct_share(ghi, zz, doy), f_pvlib, atol=2e-3)


def test_tile_correction_needs_no_pvlib(monkeypatch: pytest.MonkeyPatch) -> None:
    """The attitude correction runs on a core install: with pvlib hidden it still corrects."""
    from hyperdrive.calibration.attitude import Attitude, TileCorrection

    for name in [m for m in sys.modules if m == "pvlib" or m.startswith("pvlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "pvlib", None)  # import pvlib → ImportError
    corr = TileCorrection(42.34, -71.09, 10.0, clear_sky_scale=10.0)
    t = int(np.datetime64("2023-06-16T14:00:00", "ns").astype(np.int64))  # 10:00 local, sunny
    # nose up 3° while heading away from the sun (azimuth 106°): the tile faces the sun, reads high
    assert 0.9 < corr.factor(10.0 * 800.0, Attitude(t, 3.0, 0.0, 286.0)) < 0.99
    assert 1.01 < corr.factor(10.0 * 800.0, Attitude(t, 3.0, 0.0, 106.0)) < 1.1  # facing away: reads low
