"""Tests of hyperdrive.simulation.sun (SPECTRL2 sunlight and clouds)."""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive.errors import InputError
from hyperdrive.simulation.sun import (
    BOSTON,
    DAYS,
    WAVELENGTH_NM,
    CloudProcess,
    irradiance_on_plane,
    solar_spectrum,
)

#: a dip must be this much below both neighbours 30 nm away [relative]
DIP_DEPTH = 0.05


def _idx(wl: float) -> int:
    return int(np.argmin(np.abs(WAVELENGTH_NM - wl)))


def test_grid() -> None:
    assert WAVELENGTH_NM.dtype == np.float64
    assert WAVELENGTH_NM[0] == 400.0
    assert WAVELENGTH_NM[-1] == 1800.0
    assert np.all(np.diff(WAVELENGTH_NM) == 1.0)


def test_three_days_one_wet() -> None:
    assert len(DAYS) == 3
    water = sorted(d.weather.precipitable_water_cm for d in DAYS.values())
    assert len(set(water)) == 3
    assert DAYS["wet"].weather.precipitable_water_cm == water[-1]
    assert len({d.date for d in DAYS.values()}) == 3


def test_day_time_ns_local_clock() -> None:
    # 2023-06-14 12:00 EDT = 16:00 UTC
    t = DAYS["clear"].time_ns(12.0)
    assert int(t) == int(np.datetime64("2023-06-14T16:00:00", "ns").astype(np.int64))


@pytest.mark.extra("sim")
def test_noon_exceeds_dawn_at_every_wavelength() -> None:
    day = DAYS["clear"]
    s = solar_spectrum(day.time_ns(np.array([6.0, 13.0])), weather=day.weather)
    gh = s.global_horizontal
    assert gh.shape == (2, WAVELENGTH_NM.size)
    assert np.all(gh[1] > gh[0])
    assert s.zenith_deg[1] < 25.0 < s.zenith_deg[0]


@pytest.mark.extra("sim")
def test_scalar_time_gives_1d_fields() -> None:
    s = solar_spectrum(DAYS["clear"].time_ns(13.0))
    assert s.direct_normal.shape == (WAVELENGTH_NM.size,)
    assert s.diffuse_horizontal.shape == (WAVELENGTH_NM.size,)
    assert np.ndim(s.zenith_deg) == 0


@pytest.mark.extra("sim")
@pytest.mark.parametrize("centre", [940.0, 1130.0])
def test_water_vapour_dips(centre: float) -> None:
    s = solar_spectrum(DAYS["wet"].time_ns(13.0), weather=DAYS["wet"].weather)
    gh = s.global_horizontal
    lo = gh[_idx(centre - 40) : _idx(centre + 40)]
    k = int(np.argmin(lo)) + _idx(centre - 40)
    assert abs(WAVELENGTH_NM[k] - centre) <= 20.0
    assert gh[k] < (1 - DIP_DEPTH) * min(gh[_idx(centre - 30)], gh[_idx(centre + 30)])


@pytest.mark.extra("sim")
def test_wetter_air_absorbs_more_at_940() -> None:
    t = DAYS["clear"].time_ns(13.0)
    dry = solar_spectrum(t, weather=DAYS["clear"].weather).direct_normal[_idx(940)]
    wet = solar_spectrum(t, weather=DAYS["wet"].weather).direct_normal[_idx(940)]
    assert wet < 0.9 * dry


@pytest.mark.extra("sim")
def test_night_is_dark() -> None:
    s = solar_spectrum(DAYS["clear"].time_ns(1.0))
    assert np.all(s.direct_normal == 0)
    assert np.all(s.diffuse_horizontal == 0)


@pytest.mark.extra("sim")
def test_clouds_dim_beam_and_raise_diffuse_share() -> None:
    t = DAYS["clear"].time_ns(13.0)
    clear = solar_spectrum(t, cloud=0.0)
    thin = solar_spectrum(t, cloud=1.0)
    assert np.all(thin.direct_normal <= clear.direct_normal)
    share_clear = clear.diffuse_horizontal.sum() / clear.global_horizontal.sum()
    share_thin = thin.diffuse_horizontal.sum() / thin.global_horizontal.sum()
    assert share_thin > share_clear
    assert thin.global_horizontal.sum() < clear.global_horizontal.sum()


def test_cloud_process_reproducible_and_seeded() -> None:
    times = DAYS["wet"].time_ns(np.linspace(7, 9, 121))  # one minute apart
    a = CloudProcess(3, mean=2.0, variability=1.0).optical_depth(times)
    b = CloudProcess(3, mean=2.0, variability=1.0).optical_depth(times[::-1])[::-1]
    c = CloudProcess(4, mean=2.0, variability=1.0).optical_depth(times)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(a > 0)
    # correlated in time (timescale 20 min): neighbours one minute apart nearly agree
    assert np.corrcoef(np.log(a[:-1]), np.log(a[1:]))[0, 1] > 0.8


def test_cloud_process_mean() -> None:
    times = DAYS["wet"].time_ns(np.linspace(0, 24 * 20, 20000)[:-1] % 24)  # dense over one day
    tau = CloudProcess(0, mean=3.0, variability=0.5, timescale_s=600).optical_depth(times)
    assert tau.mean() == pytest.approx(3.0, rel=0.25)


@pytest.mark.extra("sim")
def test_irradiance_on_plane_hand_values() -> None:
    s = solar_spectrum(DAYS["clear"].time_ns(13.0))
    facing = irradiance_on_plane(s, tilt_deg=float(s.zenith_deg), azimuth_deg=float(s.azimuth_deg), sky_view=0.0)
    np.testing.assert_allclose(facing, s.direct_normal, rtol=1e-9)
    flat = irradiance_on_plane(s, tilt_deg=0.0, azimuth_deg=0.0)
    np.testing.assert_allclose(flat, s.global_horizontal, rtol=1e-9)
    shade = irradiance_on_plane(s, tilt_deg=0.0, azimuth_deg=0.0, shadowed=True, sky_view=0.5)
    np.testing.assert_allclose(shade, 0.5 * s.diffuse_horizontal, rtol=1e-9)


@pytest.mark.extra("sim")
def test_irradiance_on_plane_broadcasts_over_times() -> None:
    s = solar_spectrum(DAYS["clear"].time_ns(np.array([9.0, 12.0, 15.0])))
    e = irradiance_on_plane(s, tilt_deg=10.0, azimuth_deg=180.0, sky_view=0.8, shadowed=np.array([0, 1, 0]))
    assert e.shape == (3, WAVELENGTH_NM.size)
    assert e[1].sum() < e[0].sum()


@pytest.mark.extra("sim")
def test_errors() -> None:
    t = DAYS["clear"].time_ns(13.0)
    with pytest.raises(InputError, match="integer nanoseconds"):
        solar_spectrum(1.5)
    with pytest.raises(InputError, match="scalar or 1-D"):
        solar_spectrum(np.zeros((2, 2), dtype=np.int64))
    with pytest.raises(InputError, match="cloud optical depth"):
        solar_spectrum(t, cloud=-1.0)
    s = solar_spectrum(t)
    with pytest.raises(InputError, match="tilt_deg"):
        irradiance_on_plane(s, tilt_deg=200.0, azimuth_deg=0.0)
    with pytest.raises(InputError, match="sky_view"):
        irradiance_on_plane(s, tilt_deg=0.0, azimuth_deg=0.0, sky_view=1.5)
    with pytest.raises(InputError, match="cloud mean"):
        CloudProcess(0, mean=-1.0)
    with pytest.raises(InputError, match="timescale_s"):
        CloudProcess(0, timescale_s=0.0)


def test_site_pressure() -> None:
    assert BOSTON.surface_pressure_pa == pytest.approx(101325.0 * (1 - 2.25577e-5 * 10) ** 5.25588)
