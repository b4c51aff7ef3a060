"""Acceptance on simulated data: vegetation IoU on drives, moisture regression on the testbed.

True band reflectance from the simulator stands in for calibrated cubes (the helpers take any cube,
so the calibrated version plugs in unchanged); raw counts are the uncalibrated comparison.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.registration import Registrar
from hyperdrive.terrain import fit_moisture_model, vegetation_iou

# simulated data (solar spectra from pvlib): skipped with the reason without the [sim] extra
pytestmark = pytest.mark.extra("sim")

#: acceptance: vegetation IoU against truth on calibrated cubes
MIN_VEGETATION_IOU = 0.9
#: frames with less vegetation than this are skipped (binary Otsu assumes two classes are present)
MIN_VEGETATION_FRACTION = 0.05
#: the testbed regression must explain at least this much variance (true reflectance)
MIN_TESTBED_R2 = 0.85
#: and classify this share of box pixels into the right dry/moist/saturated class
MIN_CLASS_ACCURACY = 0.8


def _registrar(folder: Path, vnir: np.ndarray, swir: np.ndarray) -> Registrar:
    drive = json.loads((folder / "drive.json").read_text())
    h = drive["homographies"]
    return Registrar(
        vnir.shape, swir.shape, tuple(drive["rgb_shape"]), (np.array(h["vnir_to_rgb"]), np.array(h["swir_to_rgb"]))
    )


def _load(folder: Path, name: str, kind: str) -> tuple[np.ndarray, np.ndarray]:
    if kind == "truth":
        return (
            np.load(folder / "TRUTH" / f"{name}_vnir_reflectance.npy"),
            np.load(folder / "TRUTH" / f"{name}_swir_reflectance.npy"),
        )
    return np.load(folder / "VNIR_RAW" / f"{name}.npy"), np.load(folder / "SWIR_RAW" / f"{name}.npy")


def drive_vegetation_iou(cube: np.ndarray, wavelength_nm: np.ndarray, truth: np.ndarray) -> float:
    """IoU of the NDVI/Otsu mask of a registered cube against the truth mask (any cube: calibrated or raw)."""
    score, _ = vegetation_iou(cube, wavelength_nm, truth)
    return score


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hyperdrive.simulation.drive import simulate_drive

    return simulate_drive(tmp_path_factory.mktemp("drive") / "d", frames=2, preset="demo", seed=0, show_progress=False)


@pytest.fixture(scope="module")
def testbed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hyperdrive.simulation.testbed import simulate_testbed

    return simulate_testbed(tmp_path_factory.mktemp("testbed") / "t", preset="tiny", seed=0, show_progress=False)


def test_vegetation_iou_on_simulated_drive(drive: Path) -> None:
    meta = json.loads((drive / "drive.json").read_text())
    materials = json.loads((drive / "TRUTH" / "materials.json").read_text())
    vegetation = [int(k) for k, v in materials.items() if v.startswith("vegetation")]
    scores: dict[str, list[float]] = {"truth": [], "raw": []}
    for name in meta["frames"]:
        labels = np.load(drive / "TRUTH" / f"{name}_rgb_labels.npy")
        for kind in scores:
            vnir, swir = _load(drive, name, kind)
            reg = _registrar(drive, vnir, swir)
            r0, r1, c0, c1 = reg.box
            truth = np.isin(labels[r0:r1, c0:c1], vegetation)
            if truth.mean() < MIN_VEGETATION_FRACTION:
                continue
            scores[kind].append(drive_vegetation_iou(reg(vnir, swir).cube, reg.wavelength_nm, truth))
    assert scores["truth"]
    print(f"vegetation IoU: calibrated (true reflectance) {scores['truth']}, uncalibrated (counts) {scores['raw']}")
    assert min(scores["truth"]) >= MIN_VEGETATION_IOU
    assert len(scores["raw"]) == len(scores["truth"])


def test_moisture_regression_on_simulated_testbed(testbed: Path) -> None:
    meta = json.loads((testbed / "drive.json").read_text())
    boxes = json.loads((testbed / "TESTBED" / "boxes.json").read_text())["boxes"]
    pixels: dict[int, list[np.ndarray]] = {b["id"]: [] for b in boxes}
    for name in meta["frames"]:
        vnir, swir = _load(testbed, name, "truth")
        reg = _registrar(testbed, vnir, swir)
        r0, r1, c0, c1 = reg.box
        mask = np.load(testbed / "TESTBED" / f"{name}_box_mask_rgb.npy")[r0:r1, c0:c1]
        cube = reg(vnir, swir).cube
        for b in boxes:
            pixels[b["id"]].append(cube[mask == b["id"]])
    data, labels = [], []
    for b in boxes:
        p = np.concatenate(pixels[b["id"]])
        probe = float(np.mean(b["probe_readings_pct"]))  # the probes are the ground truth, as in the paper
        data.append((p[np.isfinite(p).all(axis=1)], probe))
        labels.append("dry" if probe < 8 else "saturated" if probe > 40 else "moist")
    model, search = fit_moisture_model(data, reg.wavelength_nm, class_labels=labels)
    assert search is not None
    smc, _ = fit_moisture_model(data, reg.wavelength_nm, band_pair_nm=(1300, 1119), class_labels=labels)
    for m in (model, smc):
        predicted = [m.classify(m.predict(p, reg.wavelength_nm)) for p, _ in data]
        accuracy = np.mean(
            np.concatenate([c == m.class_names.index(lab) for c, lab in zip(predicted, labels, strict=True)])
        )
        print(
            f"testbed {m.band_a_nm:.0f}/{m.band_b_nm:.0f} nm: R² {m.r2:.3f}, RMSE {m.rmse_pct:.2f} %, class accuracy {accuracy:.3f}"
        )
        assert m.r2 >= MIN_TESTBED_R2
        assert accuracy >= MIN_CLASS_ACCURACY


#: share of registered pixels whose VNIR/SWIR label equals the RGB label (edges of binned pixels disagree)
MIN_LABEL_AGREEMENT = 0.85


def test_registration_aligns_simulated_labels(drive: Path) -> None:
    meta = json.loads((drive / "drive.json").read_text())
    h = meta["homographies"]
    name = meta["frames"][0]
    lv = np.load(drive / "TRUTH" / f"{name}_vnir_labels.npy").astype(np.float32)
    ls = np.load(drive / "TRUTH" / f"{name}_swir_labels.npy").astype(np.float32)
    lr = np.load(drive / "TRUTH" / f"{name}_rgb_labels.npy")
    pair = (np.array(h["vnir_to_rgb"]), np.array(h["swir_to_rgb"]))
    reg = Registrar(lv.shape, ls.shape, tuple(meta["rgb_shape"]), pair, interpolation="nearest",
                    vnir_wavelength_nm=[700.0], swir_wavelength_nm=[1200.0])  # fmt: skip
    r0, r1, c0, c1 = reg.box
    out = reg(lv, ls).cube
    truth = lr[r0:r1, c0:c1]
    agree = [float(np.mean(out[..., k] == truth)) for k in range(2)]
    # a wrong mapping (the other camera's homography) must disagree far more
    wrong = Registrar(lv.shape, ls.shape, tuple(meta["rgb_shape"]), (pair[1], pair[0]), interpolation="nearest",
                      vnir_wavelength_nm=[700.0], swir_wavelength_nm=[1200.0])  # fmt: skip
    w0, w1, v0, v1 = wrong.box
    bad = float(np.mean(wrong(lv, ls).cube[..., 0] == lr[w0:w1, v0:v1]))
    print(f"label agreement VNIR {agree[0]:.3f}, SWIR {agree[1]:.3f}; swapped homographies {bad:.3f}")
    assert min(agree) >= MIN_LABEL_AGREEMENT
    assert bad < min(agree) - 0.1
