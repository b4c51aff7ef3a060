"""Developer script: build ``materials.npz``, the reflectance library of :mod:`hyperdrive.simulation.materials`.

Not part of the library and never imported by it. It needs the GPL ``prosail`` package (PROSPECT-D +
4SAIL, J. Gómez-Dans), which must **not** become a dependency of hyperdrive; install it aside::

    pip install --target /tmp/prosail_env prosail numba
    PYTHONPATH=/tmp/prosail_env python src/hyperdrive/data/materials/build_materials.py

The output holds only numbers (no pickle): ``wavelength_nm (1401,)``, ``names (n,)``,
``reflectance (n, 1401)``, ``water_absorption_per_cm (1401,)`` (PROSPECT-D's ``kw``) and
``parameters`` (a JSON string with every parameter below). After rebuilding, update
``MATERIALS_SHA256`` in ``hyperdrive/simulation/materials.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

#: 400–1800 nm, 1 nm (PROSPECT/SAIL tables run 400–2500 nm in 1 nm steps)
WAVELENGTH_NM = np.arange(400, 1801, dtype=np.float64)

#: PROSAIL canopies: PROSPECT-D leaf (N, Cab [µg/cm²], Car [µg/cm²], Cbrown, Cw [cm], Cm [g/cm²]),
#: 4SAIL canopy (LAI, ellipsoidal leaf angle distribution with mean angle lidfa [deg], hotspot),
#: sun/view geometry [deg] and soil background brightness (rsoil) and dryness (psoil = 1: dry).
CANOPIES: dict[str, dict[str, float]] = {
    "vegetation_healthy": {
        "n": 1.5,
        "cab": 50.0,
        "car": 10.0,
        "cbrown": 0.0,
        "cw": 0.015,
        "cm": 0.009,
        "lai": 4.0,
        "lidfa": 57.0,
        "hspot": 0.01,
        "tts": 30.0,
        "tto": 10.0,
        "psi": 0.0,
        "rsoil": 0.6,
        "psoil": 1.0,
    },
    "vegetation_stressed": {
        "n": 1.6,
        "cab": 18.0,
        "car": 6.0,
        "cbrown": 0.35,
        "cw": 0.008,
        "cm": 0.008,
        "lai": 2.0,
        "lidfa": 57.0,
        "hspot": 0.01,
        "tts": 30.0,
        "tto": 10.0,
        "psi": 0.0,
        "rsoil": 0.6,
        "psoil": 1.0,
    },
    "vegetation_dry": {
        "n": 2.0,
        "cab": 3.0,
        "car": 2.0,
        "cbrown": 1.2,
        "cw": 0.001,
        "cm": 0.012,
        "lai": 1.5,
        "lidfa": 57.0,
        "hspot": 0.01,
        "tts": 30.0,
        "tto": 10.0,
        "psi": 0.0,
        "rsoil": 0.6,
        "psoil": 1.0,
    },
}

#: Bare soils: PROSAIL's dry soil spectrum (``rsoil1``) scaled by a brightness factor, capped.
SOILS: dict[str, dict[str, float]] = {
    "soil": {"brightness": 0.6, "cap": 1.0},
    "sand": {"brightness": 1.25, "cap": 0.7},
}

#: Analytic spectra (not from PROSAIL), anchored to published values:
#: Spectralon SRS-99 (Labsphere: ≈0.99 VIS–NIR, ≈0.98 near 1800 nm); the grey row of the 24-patch
#: colour checker (white 9.5 → black 2, approx. luminous reflectances 0.90, 0.59, 0.36, 0.19, 0.09, 0.03;
#: the pigments stay close to neutral into the NIR, slightly brighter there); asphalt (aged,
#: ≈0.05 → 0.12) and concrete (≈0.25 → 0.38, weak hydroxyl dip at 1400 nm) from the USGS/ECOSTRESS
#: libraries' shapes; standing water = Fresnel surface reflection (0.02) + a volume term
#: ``0.04·exp(−2·kw·depth)`` with PROSPECT's water absorption and an effective depth.
ANALYTIC: dict[str, dict[str, float]] = {
    "spectralon": {"vis": 0.99, "swir": 0.98},
    "checker_grey_1": {"vis": 0.90, "nir_gain": 0.02},
    "checker_grey_2": {"vis": 0.59, "nir_gain": 0.03},
    "checker_grey_3": {"vis": 0.36, "nir_gain": 0.03},
    "checker_grey_4": {"vis": 0.19, "nir_gain": 0.02},
    "checker_grey_5": {"vis": 0.09, "nir_gain": 0.015},
    "checker_grey_6": {"vis": 0.031, "nir_gain": 0.01},
    "asphalt": {"r400": 0.05, "r1800": 0.12},
    "concrete": {"r400": 0.25, "r1000": 0.35, "r1800": 0.38, "dip1400": 0.03},
    "water": {"surface": 0.02, "volume": 0.04, "depth_cm": 10.0},
}


def _smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    u = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def build(out: Path) -> None:
    import prosail  # GPL: developer-only

    lib = prosail.spectral_lib
    sel = slice(0, WAVELENGTH_NM.size)  # tables start at 400 nm
    kw = np.asarray(lib.prospectd.kw, dtype=np.float64)[sel]
    rsoil1 = np.asarray(lib.soil.rsoil1, dtype=np.float64)[sel]
    wl = WAVELENGTH_NM
    spectra: dict[str, np.ndarray] = {}
    for name, p in CANOPIES.items():
        r = prosail.run_prosail(
            p["n"],
            p["cab"],
            p["car"],
            p["cbrown"],
            p["cw"],
            p["cm"],
            p["lai"],
            p["lidfa"],
            p["hspot"],
            p["tts"],
            p["tto"],
            p["psi"],
            prospect_version="D",
            typelidf=2,
            rsoil=p["rsoil"],
            psoil=p["psoil"],
            factor="SDR",
        )
        spectra[name] = np.asarray(r, dtype=np.float64)[sel]
    for name, p in SOILS.items():
        spectra[name] = np.minimum(p["brightness"] * rsoil1, p["cap"])
    a = ANALYTIC
    spectra["spectralon"] = a["spectralon"]["vis"] - (a["spectralon"]["vis"] - a["spectralon"]["swir"]) * _smoothstep(
        wl, 1300.0, 1800.0
    )
    for k in range(1, 7):
        p = a[f"checker_grey_{k}"]
        spectra[f"checker_grey_{k}"] = p["vis"] + p["nir_gain"] * _smoothstep(wl, 700.0, 1000.0)
    p = a["asphalt"]
    spectra["asphalt"] = p["r400"] + (p["r1800"] - p["r400"]) * (wl - 400.0) / 1400.0
    p = a["concrete"]
    base = np.interp(wl, [400.0, 1000.0, 1800.0], [p["r400"], p["r1000"], p["r1800"]])
    spectra["concrete"] = base - p["dip1400"] * np.exp(-0.5 * ((wl - 1410.0) / 25.0) ** 2)
    p = a["water"]
    spectra["water"] = p["surface"] + p["volume"] * np.exp(-2.0 * kw * p["depth_cm"])

    names = sorted(spectra)
    reflectance = np.stack([np.clip(spectra[n], 0.0, 1.0) for n in names])
    parameters = {
        "source": "prosail 2.0.5 (PROSPECT-D + 4SAIL), spectral_lib soil rsoil1 and prospectd kw",
        "canopies": CANOPIES,
        "soils": SOILS,
        "analytic": ANALYTIC,
    }
    np.savez(
        out,
        wavelength_nm=wl,
        names=np.array(names),
        reflectance=reflectance,
        water_absorption_per_cm=kw,
        parameters=np.array(json.dumps(parameters, sort_keys=True)),
    )


if __name__ == "__main__":
    build(Path(__file__).with_name("materials.npz"))
