"""Seeded weather generator and the documented campaign geometry."""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.sensors.geometry import tilted_plane as _tilted_plane
from hyperdrive.simulation.campaign import CAMERA_TARGET, SPECTROMETER_TILE, occluder_sky_view
from hyperdrive.simulation.presets import preset_days
from hyperdrive.simulation.sun import CloudProcess
from hyperdrive.simulation.weather import day_from_dict, day_to_dict, generate_days, resolve_days


def test_generated_days_are_seeded_and_hold_every_sky_type() -> None:
    a, b = generate_days(6, seed=3), generate_days(6, seed=3)
    assert list(a) == list(b)
    assert [d.weather for d in a.values()] == [d.weather for d in b.values()]
    assert list(generate_days(6, seed=4).values()) != list(a.values())
    skies = {k.rsplit("-", 1)[1] for k in a}
    assert skies == {"clear", "broken", "overcast"}
    dates = [d.date for d in a.values()]
    assert dates == sorted(dates)
    assert len(set(dates)) == 6
    over = [d.weather for k, d in a.items() if k.endswith("overcast")]
    assert all(w.cloud_mean >= 8.0 for w in over)
    broken = [d.weather for k, d in a.items() if k.endswith("broken")]
    assert all(w.cloud_step_s <= 2.0 for w in broken)  # cloud edges on the scale of seconds
    with pytest.raises(InputError, match="positive"):
        generate_days(0)


def test_day_records_round_trip_and_presets() -> None:
    day = next(iter(generate_days(3, seed=0).values()))
    assert day_from_dict(day_to_dict(day)) == day
    with pytest.raises(InputError, match="malformed"):
        day_from_dict({"date": "x"})
    assert list(preset_days("tiny")) == ["clear", "hazy", "wet"]
    demo = preset_days("demo")
    assert len(demo) >= 5
    assert any(k.endswith("overcast") for k in demo)
    with pytest.raises(ConfigurationError, match="unknown day"):
        resolve_days(("monday",), 0, seed=0)


def test_broken_cloud_process_resolves_seconds() -> None:
    day = next(d for k, d in generate_days(6, seed=0).items() if k.endswith("broken"))
    clouds = CloudProcess.from_weather(day.weather, seed=1)
    t = day.time_ns(12.0) + np.arange(0, 60) * 10**9
    tau = clouds.optical_depth(t)
    assert np.std(np.diff(np.log(tau))) > 0.01  # τ changes second to second


def test_geometry_defaults_follow_the_hardware() -> None:
    # ferrule 4 cm above the tile, 5 mm occluder: 1 − 25/(25 + 1600)
    assert SPECTROMETER_TILE.sky_view == pytest.approx(1.0 - 25.0 / 1625.0, abs=1e-4)
    assert occluder_sky_view(0.0, 0.04) == 1.0
    assert CAMERA_TARGET.tilt_deg == 0.0
    assert 0.95 < CAMERA_TARGET.sky_view < 1.0
    with pytest.raises(ConfigurationError):
        occluder_sky_view(0.01, 0.0)


def test_tilted_plane_composes_attitude_and_heading() -> None:
    assert _tilted_plane(0.0, 0.0, 90.0, 0.0, 0.0) == (0.0, 0.0)
    tilt, facing = _tilted_plane(0.0, 0.0, 90.0, 5.0, 0.0)  # nose up 5°: the plane faces backwards
    assert tilt == pytest.approx(5.0)
    assert facing == pytest.approx(270.0)
    tilt, facing = _tilted_plane(0.0, 0.0, 0.0, 0.0, 3.0)  # right side down 3°: faces right (east heading north)
    assert tilt == pytest.approx(3.0)
    assert facing == pytest.approx(90.0)


@pytest.mark.extra("sim")
def test_scenario_file_sets_the_physical_settings(tmp_path) -> None:
    import json

    from hyperdrive.cli import run
    from hyperdrive.io.campaign import open_campaign
    from hyperdrive.simulation.scenario import default_scenario, load_scenario

    f = tmp_path / "s.json"
    f.write_text(json.dumps({"spectrometer_tile": {"sky_view": 0.55}, "attitude_std_deg": 0.0}))
    sc = load_scenario(f)
    assert sc.spectrometer_tile.sky_view == 0.55
    assert sc.spectrometer_tile.tilt_deg == SPECTROMETER_TILE.tilt_deg  # keys left out keep their defaults
    assert sc.camera_target == default_scenario().camera_target
    assert sc.attitude_std_deg == 0.0
    assert run(["simulate", "campaign", str(tmp_path / "c.zarr"), "--camera", "swir", "--preset", "tiny",
                "--scenario", str(f)]) == 0  # fmt: skip
    assert open_campaign(tmp_path / "c.zarr").dataset.attrs["spectrometer_tile_sky_view"] == 0.55
    for bad in ({"tile": {}}, {"camera_target": {"sky_view": 2}}, {"attitude_std_deg": "x"}):
        f.write_text(json.dumps(bad))
        with pytest.raises(ConfigurationError):
            load_scenario(f)
    f.write_text("{")
    assert (
        run(["simulate", "drive", str(tmp_path / "d"), "--preset", "tiny", "--frames", "1", "--scenario", str(f)]) == 2
    )


@pytest.mark.extra("sim")
def test_tile_shade_blocks_the_direct_sun_on_the_tile_only(tmp_path) -> None:
    """``tile_shade_fraction=1``: every tile reading loses the direct sun, the scene keeps it."""
    from hyperdrive.io.dataset import open_dataset
    from hyperdrive.simulation.drive import simulate_drive

    kw = {"frames": 1, "preset": "tiny", "seed": 2, "day": "clear", "show_progress": False}
    lit = next(iter(open_dataset(simulate_drive(tmp_path / "lit", **kw))))
    shaded = next(iter(open_dataset(simulate_drive(tmp_path / "shaded", tile_shade_fraction=1.0, **kw))))
    assert shaded.metadata["tile_shaded"] is True
    assert lit.metadata["tile_shaded"] is False
    assert shaded.spectrum_for("vnir").sum() < 0.5 * lit.spectrum_for("vnir").sum()
    np.testing.assert_array_equal(shaded.cube("vnir"), lit.cube("vnir"))
    with pytest.raises(InputError):
        simulate_drive(tmp_path / "bad", tile_shade_fraction=1.5, **kw)
