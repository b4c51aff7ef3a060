"""Tests of hyperdrive.simulation.materials (library spectra, MARMIT soil moisture)."""

from __future__ import annotations

import hashlib
import json
from importlib import resources

import numpy as np
import pytest

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.simulation.materials import (
    MATERIALS,
    MATERIALS_SHA256,
    MAX_MOISTURE_PCT,
    _tav90,
    library_parameters,
    material_reflectance,
    soil_reflectance,
    water_absorption_per_cm,
)
from hyperdrive.simulation.sun import WAVELENGTH_NM

REQUIRED = [
    "spectralon",
    *(f"checker_grey_{k}" for k in range(1, 7)),
    "vegetation_healthy",
    "vegetation_stressed",
    "vegetation_dry",
    "soil",
    "sand",
    "asphalt",
    "concrete",
    "water",
]
#: VNIR camera bands used for NDVI (red, NIR) [nm]
RED_NM, NIR_NM = 661.0, 901.0


def _ndvi(name: str) -> float:
    red, nir = material_reflectance(name, [RED_NM, NIR_NM])
    return float((nir - red) / (nir + red))


def test_library_file_intact() -> None:
    raw = resources.files("hyperdrive.data").joinpath("materials", "materials.npz").read_bytes()
    assert hashlib.sha256(raw).hexdigest() == MATERIALS_SHA256
    import io

    with np.load(io.BytesIO(raw), allow_pickle=False) as d:
        assert d["wavelength_nm"].shape == (1401,)
        np.testing.assert_array_equal(d["wavelength_nm"], WAVELENGTH_NM)
        assert d["reflectance"].shape == (len(d["names"]), 1401)
        assert np.all((d["reflectance"] >= 0) & (d["reflectance"] <= 1))
        assert sorted(str(n) for n in d["names"]) == sorted(MATERIALS)
        assert np.all(d["water_absorption_per_cm"] > 0)
        params = json.loads(str(d["parameters"]))
    assert "prosail" in params["source"]
    assert params["canopies"]["vegetation_healthy"]["lai"] > 0
    assert library_parameters() == params


@pytest.mark.parametrize("name", REQUIRED)
def test_every_required_material(name: str) -> None:
    r = material_reflectance(name)
    assert r.shape == WAVELENGTH_NM.shape
    assert r.dtype == np.float64
    assert np.all((r >= 0) & (r <= 1))


def test_spectralon_and_greys() -> None:
    assert np.all(np.abs(material_reflectance("spectralon") - 0.99) <= 0.011)
    means = [material_reflectance(f"checker_grey_{k}", [550.0])[0] for k in range(1, 7)]
    assert means == sorted(means, reverse=True)
    assert means[0] == pytest.approx(0.90, abs=0.01)
    assert means[-1] == pytest.approx(0.031, abs=0.01)


def test_ndvi_healthy_vegetation_and_water() -> None:
    assert _ndvi("vegetation_healthy") > 0.6
    assert _ndvi("water") < 0
    assert _ndvi("vegetation_healthy") > _ndvi("vegetation_stressed") > _ndvi("vegetation_dry")


def test_leaf_water_dips() -> None:
    r = material_reflectance("vegetation_healthy", [1100.0, 1200.0, 1270.0])
    assert r[1] < r[0]
    assert r[1] < r[2]


def test_interpolation_matches_grid() -> None:
    full = material_reflectance("soil")
    half = material_reflectance("soil", [700.5])
    assert half[0] == pytest.approx(0.5 * (full[300] + full[301]))


def test_wet_sand_darker_in_swir() -> None:
    swir = np.array([1122.0, 1211.0, 1300.0, 1466.0, 1657.0])
    dry = material_reflectance("sand", swir)
    wet = material_reflectance("sand", swir, moisture_pct=MAX_MOISTURE_PCT)
    assert np.all(wet < dry)
    levels = material_reflectance("sand", [1300.0], moisture_pct=np.array([0.0, 10.0, 25.0, 48.1]))[:, 0]
    assert np.all(np.diff(levels) < 0)


def test_soil_reflectance_zero_moisture_is_dry_and_broadcasts() -> None:
    dry = material_reflectance("soil")
    np.testing.assert_allclose(soil_reflectance(dry, 0.0), dry, atol=1e-12)
    out = soil_reflectance(dry, np.full((2, 3), 20.0))
    assert out.shape == (2, 3, WAVELENGTH_NM.size)


def test_marmit_full_cover_hand_value() -> None:
    # fully covered (tiny cover scale), no absorption where kw → tiny film: R = r12 + t12 t21 R / (1 - r21 R)
    n = 1.333
    t12 = _tav90(n)
    t21 = t12 / n**2
    dry = np.full(WAVELENGTH_NM.shape, 0.4)
    out = soil_reflectance(dry, 48.1, film_cm_per_pct=0.0, cover_scale_pct=1e-6)
    expected = (1 - t12) + t12 * t21 * 0.4 / (1 - (1 - t21) * 0.4)
    np.testing.assert_allclose(out, expected, rtol=1e-9)


def test_tav_reference_values() -> None:
    # normal-incidence Fresnel bounds: hemispherical transmittance lies below 1 − ((n−1)/(n+1))²
    for n in (1.333, 1.5):
        assert 0.85 < _tav90(n) < 1 - ((n - 1) / (n + 1)) ** 2
    assert _tav90(1.333) > _tav90(1.5)
    assert _tav90(1.0001) == pytest.approx(1.0, abs=1e-3)


def test_water_absorption_values() -> None:
    kw = water_absorption_per_cm([970.0, 1450.0])
    assert 0.3 < kw[0] < 0.7  # Hale & Querry ≈ 0.45 cm⁻¹
    assert 20 < kw[1] < 40  # ≈ 28–31 cm⁻¹


def test_errors() -> None:
    with pytest.raises(ConfigurationError, match="unknown material"):
        material_reflectance("cheese")
    with pytest.raises(InputError, match="library covers"):
        material_reflectance("soil", [350.0])
    with pytest.raises(InputError, match="1-D"):
        material_reflectance("soil", np.zeros((2, 2)))
    with pytest.raises(InputError, match="takes no moisture_pct"):
        material_reflectance("asphalt", moisture_pct=10.0)
    dry = material_reflectance("soil")
    with pytest.raises(InputError, match="moisture_pct must be within"):
        soil_reflectance(dry, 60.0)
    with pytest.raises(InputError, match="moisture_pct must be within"):
        soil_reflectance(dry, np.nan)
    with pytest.raises(InputError, match="one value per wavelength"):
        soil_reflectance(dry[:10], 5.0)
    with pytest.raises(InputError, match="within"):
        soil_reflectance(dry * 5, 5.0)
