"""Scenario files: the physical settings of a simulation that decide accuracy, in one JSON file.

``hyperdrive simulate campaign|drive --scenario FILE.json`` reads them; :func:`default_scenario`
gives the documented defaults (each justified where it is defined), which a file overrides key by key::

    {
      "camera_target":     {"tilt_deg": 0.0, "azimuth_deg": 180.0, "sky_view": 0.9791, "ground_albedo": 0.2},
      "spectrometer_tile": {"tilt_deg": 0.0, "azimuth_deg": 0.0, "sky_view": 0.9846, "ground_albedo": 0.0},
      "attitude_std_deg": 2.0,
      "tile_shade_fraction": 0.0
    }

``camera_target`` is the campaign's white panel, ``spectrometer_tile`` the tile under the fibre (campaign
and drive), ``attitude_std_deg`` the robot's per-frame pitch and roll spread on a drive [deg], ``tile_shade_fraction``
the share of drive frames whose tile is shaded by the mast or a tree while the scene is sunlit [0–1].
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hyperdrive.errors import ConfigurationError
from hyperdrive.simulation.campaign import CAMERA_TARGET, SPECTROMETER_TILE, Plane
from hyperdrive.simulation.drive import DRIVE_ATTITUDE_STD_DEG, TILE_SHADE_FRACTION

__all__ = ["Scenario", "default_scenario", "load_scenario"]


@dataclass(frozen=True)
class Scenario:
    """Physical settings of a simulation (see the module docstring; units in the field names)."""

    camera_target: Plane = CAMERA_TARGET
    spectrometer_tile: Plane = SPECTROMETER_TILE
    attitude_std_deg: float = DRIVE_ATTITUDE_STD_DEG
    tile_shade_fraction: float = TILE_SHADE_FRACTION

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return dataclasses.asdict(self)


def default_scenario() -> Scenario:
    """The documented defaults."""
    return Scenario()


def _plane(value: Any, base: Plane, where: str) -> Plane:
    if not isinstance(value, dict):
        raise ConfigurationError(f"{where} must be an object with tilt_deg, azimuth_deg, sky_view, ground_albedo")
    unknown = set(value) - {f.name for f in dataclasses.fields(Plane)}
    if unknown:
        raise ConfigurationError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    try:
        plane = dataclasses.replace(base, **{k: float(v) for k, v in value.items()})
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{where}: values must be numbers ({exc})") from None
    if not (0.0 <= plane.tilt_deg <= 90.0 and 0.0 <= plane.sky_view <= 1.0 and 0.0 <= plane.ground_albedo <= 1.0):
        raise ConfigurationError(f"{where}: tilt_deg must lie in [0, 90], sky_view and ground_albedo in [0, 1]")
    return plane


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario file; keys it leaves out keep their defaults.

    Raises
    ------
    ConfigurationError
        Unreadable JSON, unknown keys or values out of range; the message names the file and the key.
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigurationError(f"{p}: cannot read the scenario file ({exc}); write a JSON object") from None
    if not isinstance(doc, dict):
        raise ConfigurationError(f"{p}: a scenario file holds one JSON object")
    base = default_scenario()
    unknown = set(doc) - {f.name for f in dataclasses.fields(Scenario)}
    if unknown:
        raise ConfigurationError(f"{p}: unknown key(s) {', '.join(sorted(unknown))}; allowed: camera_target, "
                                 "spectrometer_tile, attitude_std_deg, tile_shade_fraction")  # fmt: skip
    target = (
        _plane(doc["camera_target"], base.camera_target, f"{p}: camera_target")
        if "camera_target" in doc
        else base.camera_target
    )
    tile = (
        _plane(doc["spectrometer_tile"], base.spectrometer_tile, f"{p}: spectrometer_tile")
        if "spectrometer_tile" in doc
        else base.spectrometer_tile
    )
    att = doc.get("attitude_std_deg", base.attitude_std_deg)
    if isinstance(att, bool) or not isinstance(att, int | float) or not (0.0 <= float(att) <= 30.0):
        raise ConfigurationError(f"{p}: attitude_std_deg must be a number in [0, 30] deg, got {att!r}")
    shade = doc.get("tile_shade_fraction", base.tile_shade_fraction)
    if isinstance(shade, bool) or not isinstance(shade, int | float) or not (0.0 <= float(shade) <= 1.0):
        raise ConfigurationError(f"{p}: tile_shade_fraction must be a number in [0, 1], got {shade!r}")
    return Scenario(target, tile, float(att), float(shade))
