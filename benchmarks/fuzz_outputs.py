"""Fuzz seeds and readers for the files hyperdrive reads back from itself: model files and the manifest.

For both, accepting a modified file is only right when the result is unchanged, so each reader has a
``fingerprint`` of what it returned: an input that loads or resumes without an error but whose
fingerprint differs from the pristine seed's is a *silent acceptance* (``Outcome.status == "silent"``).

- ``model``: :func:`~hyperdrive.calibration.models.load_white_model` on a small trained low-rank
  model; the fingerprint is every array and metadata value the loaded model holds.
- ``manifest``: ``calibrate`` resumed (:func:`~hyperdrive.pipeline.batch.run.calibrate_run`) on a
  finished run whose output folder (``manifest.json`` mostly, the reflectance files too) was
  mutated, with ``--bag-out``; the fingerprint is every output file, the bag and the manifest's frame
  records, which must come out exactly as from the uninterrupted run.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from hyperdrive.calibration.models import load_white_model, train_white_model
from hyperdrive.io.campaign import CampaignWriter, open_campaign
from hyperdrive.pipeline.batch.run import MANIFEST_NAME, calibrate_run
from hyperdrive.sensors.camera import load_camera

T0 = 1_675_897_710_763_760_123


def _digest(h: Any, value: Any) -> None:
    if isinstance(value, dict):
        for k in sorted(value, key=str):
            h.update(repr(k).encode())
            _digest(h, value[k])
    elif isinstance(value, list | tuple):
        for v in value:
            _digest(h, v)
    elif isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    else:
        h.update(repr(value).encode())


# -- model file ------------------------------------------------------------------------------------
def seed_model(d: Path, rng: np.random.Generator) -> Path:
    rows, cols, bands, pixels, n = 3, 4, 3, 8, 24
    gain = rng.uniform(0.5, 1.0, (rows, cols, bands))
    mix = rng.uniform(0, 1, (bands, pixels))
    with CampaignWriter(
        d / "c.zarr",
        camera_dark_counts=rng.integers(10, 20, (2, rows, cols, bands)).astype(np.uint16),
        spectrometer_dark_counts=rng.uniform(1, 5, (2, pixels)).astype(np.float32),
        band_wavelength_nm=[700.0, 800.0, 900.0],
        spectrometer_wavelength_nm=np.linspace(500, 1100, pixels),
        attrs={"camera": "vnir", "spectrometer": "vis-nir", "camera_saturation_count": 1023,
               "spectrometer_saturation_count": 65535},
        sample_chunk=8,
    ) as writer:  # fmt: skip
        spectra = rng.uniform(1000, 50000, (n, pixels)).astype(np.float32)
        white = 20 + gain[None] * (spectra @ mix.T)[:, None, None, :] / 100.0
        writer.append(
            camera_counts=np.clip(white, 0, 1023).astype(np.uint16),
            spectrometer_counts=spectra,
            camera_integration_time_ms=0.5,
            spectrometer_integration_time_ms=0.5,
            time_ns=T0 + np.arange(n) * 10**9,
        )
    model = train_white_model(open_campaign(d / "c.zarr"), "lowrank", show_progress=False)
    path = model.save(d / "model.npz")
    import shutil

    shutil.rmtree(d / "c.zarr")
    return path


def read_model(p: Path) -> Any:
    return load_white_model(p)


def model_fingerprint(p: Path, model: Any) -> str:
    h = hashlib.sha256(model.kind.encode())
    pre = model.preprocessing
    _digest(h, [pre.to_arrays(), pre.to_metadata(), model.to_arrays(), model.config, model.metrics])
    return h.hexdigest()


# -- manifest / resume -----------------------------------------------------------------------------
class _Model:
    """A white model with a known prediction (dark + level · gain) for the 9-band SWIR cubes of the dataset seed."""

    cube_shape = (4, 5, 9)

    def __init__(self) -> None:
        self.preprocessing = SimpleNamespace(
            camera="swir",
            spectrometer="nir",
            band_wavelength_nm=load_camera("swir").wavelength_nm,
            n_pixels=128,
            camera_saturation_count=7100.0,
            camera_base_integration_time_ms=1.0,
            spectrometer_base_integration_time_ms=50.0,
            camera_dark_norm=np.full(self.cube_shape, 0.01, np.float32),
        )

    def predict(self, counts: Any, t_ms: float) -> Any:
        level = np.float32(np.mean(counts) / 40000.0 * 50.0 / t_ms)
        return self.preprocessing.camera_dark_norm + level * np.linspace(0.5, 0.9, 9, dtype=np.float32)

    def to_arrays(self) -> dict[str, Any]:
        return {"dark": self.preprocessing.camera_dark_norm}


_MODEL = _Model()


def _resume(out: Path) -> Any:
    drive = Path((out.parent / "input.txt").read_text(encoding="utf-8"))  # one path for every case: one config
    return calibrate_run(
        drive, out_dir=out, swir_model=_MODEL, bag_out=out.parent / "bag" / "r.bag", show_progress=False
    )


def seed_manifest(d: Path, rng: np.random.Generator, dataset: Callable[[Path, np.random.Generator], Path]) -> Path:
    """A finished ``calibrate`` run (``d/out``) of the ``dataset`` seed (2 SWIR frames) with ``--bag-out``."""
    drive = dataset(d, rng)
    (d / "input.txt").write_text(str(drive.resolve()), encoding="utf-8")
    (d / "bag").mkdir()
    _resume(d / "out")
    return d / "out"


def read_manifest(out: Path) -> Any:
    return _resume(out)


def manifest_fingerprint(out: Path, summary: Any) -> str:
    h = hashlib.sha256()
    for root in (out, out.parent / "bag"):
        for p in sorted(root.rglob("*")):
            if p.is_file() and not p.is_symlink() and p.name != MANIFEST_NAME:
                h.update(str(p.relative_to(out.parent)).encode())
                h.update(p.read_bytes())
            elif p.name != MANIFEST_NAME and not p.is_dir():
                h.update(f"{p.relative_to(out.parent)} is not a file".encode())
    frames = json.loads((out / MANIFEST_NAME).read_text(encoding="utf-8"))["frames"]
    _digest(h, frames)
    return h.hexdigest()


_HOSTILE_PATHS = [
    "../../evil.npz",
    "/etc/passwd",
    "SWIR_REFLECTANCE",
    "",
    ".",
    "manifest.json",
    "SWIR_REFLECTANCE/../x",
]


def mutate_manifest(path: Path, rng: np.random.Generator) -> str:
    """Edits a resume must not trust: output records swapped between frames, paths elsewhere, statuses."""
    data = json.loads(path.read_text(encoding="utf-8"))
    records = [(f, c, e) for f, slot in data["frames"].items() for c, e in slot["cameras"].items()]
    kind = str(rng.choice(["swap", "path", "status", "drop-file", "size"]))
    f, c, entry = records[int(rng.integers(len(records)))]
    outputs = entry.get("outputs") or [{}]
    out = outputs[int(rng.integers(len(outputs)))]
    if kind == "swap" and len(records) > 1:
        g, d, other = records[(records.index((f, c, entry)) + 1) % len(records)]
        entry["outputs"] = other.get("outputs")
        what = f"{f} {c} claims {g} {d}'s outputs"
    elif kind == "path":
        out["path"] = _HOSTILE_PATHS[int(rng.integers(len(_HOSTILE_PATHS)))]
        what = f"{f} {c} output path → {out['path']!r}"
    elif kind == "status":
        entry["status"] = str(rng.choice(["done", "failed", "dropped", "finished"]))
        what = f"{f} {c} status → {entry['status']}"
    elif kind == "drop-file":
        victim = path.parent / str(out.get("path", ""))
        if victim.is_file():
            victim.unlink()
        what = f"{f} {c}: output file deleted, record kept"
    else:
        out["size"] = int(rng.integers(0, 10**6))
        what = f"{f} {c} output size → {out['size']}"
    path.write_text(json.dumps(data), encoding="utf-8")
    return f"manifest: {what}"
