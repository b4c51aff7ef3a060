"""Writers of the simulated HYPER DRIVE dataset layout (drives and the testbed).

:func:`write_frame` writes one rendered :class:`Frame` (layout in :mod:`hyperdrive.simulation.drive`),
:func:`prepare_output` creates the folder with ``TRUTH/materials.json`` and :func:`write_manifest`
writes ``drive.json``. Every file is written atomically (temporary file, then rename).

Raw sensor frames (``simulate_drive(..., raw=True)``, binning 1 only) go to
``RAW/<name>_vnir.raw`` / ``RAW/<name>_swir.raw``, each with its vendor ``.raw.xml`` sidecar
(:func:`hyperdrive.io.rawframe.write_raw_frame`; float32 pixels as in the vendor's sample frame).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import TEMP_MARK, atomic_path
from hyperdrive.errors import InputError
from hyperdrive.io.rawframe import RawFrameHeader, write_raw_frame
from hyperdrive.simulation.footprints import SUPERSAMPLE
from hyperdrive.simulation.scenes import MATERIAL_IDS, MATERIAL_NAMES, PALETTE

__all__ = [
    "CAMERAS",
    "RAW_FOLDER",
    "Frame",
    "instance_labels",
    "prepare_output",
    "raw_frame_path",
    "save_jpg",
    "save_json",
    "save_npy",
    "segmentation_image",
    "write_frame",
    "write_manifest",
]

#: Hyperspectral cameras of the rig, in ``SOLAR_SPECTRA`` order of their spectrometers.
CAMERAS: tuple[str, ...] = ("vnir", "swir")
#: Folder of the raw sensor frames.
RAW_FOLDER = "RAW"


class RenderSettings(Protocol):
    """What :func:`write_manifest` reads of the renderer (:class:`hyperdrive.simulation.drive.Renderer`)."""

    preset: str
    binning: int
    unit_seed: int
    rgb_shape: tuple[int, int]
    cameras: dict[str, Any]

    def homographies(self) -> dict[str, Any]: ...


@dataclass
class Frame:
    """One rendered frame, ready to write (see :mod:`hyperdrive.simulation.drive` for the arrays).

    ``raw`` holds each camera's full raw sensor frame (sensor_rows, sensor_cols) float32 [counts]
    with its vendor header in ``raw_headers``; both are empty unless raw frames were asked for.
    """

    name: str
    cubes: dict[str, NDArray[np.float32]]
    rgb: NDArray[np.uint8]
    labels: dict[str, NDArray[np.int16]]
    reflectance: dict[str, NDArray[np.float32]]
    moisture: dict[str, NDArray[np.float32]]
    shadow: dict[str, NDArray[np.bool_]]
    regions: dict[str, NDArray[np.int8]]
    solar_spectra: NDArray[np.float32]
    metadata: dict[str, Any]
    raw: dict[str, NDArray[np.float32]] = field(default_factory=dict)
    raw_headers: dict[str, RawFrameHeader] = field(default_factory=dict)
    #: oracle white (flat 100 % white under the frame's global light, pixel gain included, no dark) [counts]
    white: dict[str, NDArray[np.float32]] = field(default_factory=dict)
    #: expected dark of the frame (its exposure and temperature) [counts]
    dark: dict[str, NDArray[np.float32]] = field(default_factory=dict)


def raw_frame_path(out: str | Path, name: str, camera: str) -> Path:
    """``<out>/RAW/<name>_<camera>.raw`` (its sidecar is the same path + ``.xml``)."""
    return Path(out) / RAW_FOLDER / f"{name}_{camera}.raw"


def save_npy(path: Path, array: NDArray[Any]) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, array, allow_pickle=False)


def save_json(path: Path, obj: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n", encoding="utf-8")


def save_jpg(path: Path, rgb: NDArray[np.uint8], quality: int = 95) -> None:
    import cv2

    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality]):
            raise OSError(f"cannot write JPEG {path}")


def segmentation_image(labels: NDArray[np.integer[Any]]) -> NDArray[np.uint8]:
    """Colour-code a material label map with :data:`~hyperdrive.simulation.scenes.PALETTE`.

    Parameters
    ----------
    labels : (rows, cols) int ndarray
        Material ids (0 → black).

    Returns
    -------
    (rows, cols, 3) uint8 ndarray
        R, G, B.
    """
    lut = np.zeros((len(MATERIAL_NAMES) + 1, 3), dtype=np.uint8)
    for name, colour in PALETTE.items():
        lut[MATERIAL_IDS[name]] = colour
    return np.asarray(lut[np.asarray(labels)])


def instance_labels(labels: NDArray[np.integer[Any]], name: str) -> dict[str, Any]:
    """Connected regions of each material (8-connectivity) as the ``INSTANCE_LABELS`` JSON record.

    Each instance has ``id``, ``label_id``, ``material``, ``bbox`` = [row0, col0, row1, col1]
    (inclusive–exclusive, pixels), ``area_px`` and ``centroid`` = [row, col] [pixels].
    """
    from scipy import ndimage

    instances: list[dict[str, Any]] = []
    for material in MATERIAL_NAMES:
        k = MATERIAL_IDS[material]
        comp, n = ndimage.label(labels == k, structure=np.ones((3, 3), dtype=bool))
        if n == 0:
            continue
        slices = ndimage.find_objects(comp)
        areas = np.bincount(comp.ravel(), minlength=n + 1)[1:]
        centroids = ndimage.center_of_mass(np.ones_like(comp), comp, range(1, n + 1))
        for i, (sl, area, cen) in enumerate(zip(slices, areas, centroids, strict=True)):
            instances.append(
                {
                    "id": len(instances) + 1,
                    "label_id": k,
                    "material": material,
                    "component": i + 1,
                    "bbox": [sl[0].start, sl[1].start, sl[0].stop, sl[1].stop],
                    "area_px": int(area),
                    "centroid": [round(float(cen[0]), 2), round(float(cen[1]), 2)],
                }
            )
    return {"image": name, "height": int(labels.shape[0]), "width": int(labels.shape[1]), "instances": instances}


def write_frame(out: Path, frame: Frame) -> None:
    """Write one :class:`Frame` into the dataset folder ``out`` (layout in :mod:`hyperdrive.simulation.drive`)."""
    n = frame.name
    save_npy(out / "VNIR_RAW" / f"{n}.npy", frame.cubes["vnir"])
    save_npy(out / "SWIR_RAW" / f"{n}.npy", frame.cubes["swir"])
    save_jpg(out / "RGB_RAW" / f"{n}.jpg", frame.rgb)
    save_jpg(out / "SEGMENTATIONS_RAW" / f"{n}_labeled.jpg", segmentation_image(frame.labels["rgb"]))
    save_json(out / "INSTANCE_LABELS" / f"{n}.json", instance_labels(frame.labels["rgb"], n))
    save_npy(out / "SOLAR_SPECTRA" / f"{n}.npy", frame.solar_spectra)
    save_json(out / "METADATA" / f"{n}.json", frame.metadata)
    truth = out / "TRUTH"
    for grid, labels in frame.labels.items():
        save_npy(truth / f"{n}_{grid}_labels.npy", labels)
    for c in CAMERAS:
        save_npy(truth / f"{n}_{c}_reflectance.npy", frame.reflectance[c])
        save_npy(truth / f"{n}_{c}_moisture.npy", frame.moisture[c])
        save_npy(truth / f"{n}_{c}_shadow.npy", frame.shadow[c])
        if c in frame.white:
            save_npy(truth / f"{n}_{c}_white.npy", frame.white[c])
            save_npy(truth / f"{n}_{c}_dark.npy", frame.dark[c])
    for c, pixels in frame.raw.items():
        write_raw_frame(raw_frame_path(out, n, c), pixels, frame.raw_headers[c])


#: what a simulated drive or testbed writes into its folder (``drive.json`` last)
_LAYOUT = {
    "VNIR_RAW", "SWIR_RAW", "RGB_RAW", "SEGMENTATIONS_RAW", "INSTANCE_LABELS", "SOLAR_SPECTRA", "METADATA",
    "TRUTH", RAW_FOLDER, "TESTBED",
}  # fmt: skip


def _interrupted(path: Path) -> bool:
    """True for a folder a killed simulation left: no ``drive.json`` (written last), nothing but the layout's
    folders and hyperdrive temporaries, and ``TRUTH/materials.json`` (written first) or only temporaries."""
    if (path / "drive.json").exists():
        return False
    entries = list(path.iterdir())
    if not entries or not all(
        (p.name in _LAYOUT and p.is_dir() and not p.is_symlink()) or TEMP_MARK in p.name for p in entries
    ):
        return False
    if (path / "TRUTH" / "materials.json").is_file():
        return True
    return all(TEMP_MARK in p.name for p in path.rglob("*") if not p.is_dir())


def prepare_output(out: str | Path, *, overwrite: bool) -> Path:
    """Create the dataset folder; refuse a non-empty one unless ``overwrite``.

    A folder that a killed simulation left unfinished (:func:`_interrupted`: no ``drive.json``) is
    emptied and written anew, so the rerun of a killed ``simulate drive``/``testbed`` leaves exactly
    what an uninterrupted run does.
    """
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise InputError(f"{path}: exists and is not a folder; choose a new output folder")
    if path.is_dir() and _interrupted(path):
        for child in path.iterdir():
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
    if path.is_dir() and any(path.iterdir()) and not overwrite:
        raise InputError(
            f"{path}: folder is not empty; choose a new output folder or pass overwrite=True (--overwrite)"
        )
    path.mkdir(parents=True, exist_ok=True)
    save_json(path / "TRUTH" / "materials.json", {str(MATERIAL_IDS[m]): m for m in MATERIAL_NAMES})
    return path


def write_manifest(
    out: Path,
    renderer: RenderSettings,
    *,
    kind: str,
    bag_name: str,
    seed: int,
    day: str,
    start_time_ns: int,
    names: list[str],
    extra: dict[str, Any] | None = None,
) -> None:
    """Write ``drive.json``: preset, seeds, frame names, shapes, palette and the homographies used."""
    save_json(
        out / "drive.json",
        {
            "kind": kind,
            "bag_name": bag_name,
            "preset": renderer.preset,
            "binning": renderer.binning,
            "seed": int(seed),
            "unit_seed": renderer.unit_seed,
            "day": day,
            "start_time_ns": int(start_time_ns),
            "frames": names,
            "homographies": renderer.homographies(),
            "homography_convention": "cube (x, y) = (col, row) -> RGB (x, y); binned: S_b^-1 H S_b, "
            "S_b = [[b, 0, (b-1)/2], [0, b, (b-1)/2], [0, 0, 1]]",
            "rgb_shape": list(renderer.rgb_shape),
            "vnir_shape": list(renderer.cameras["vnir"].shape),
            "swir_shape": list(renderer.cameras["swir"].shape),
            "supersample": SUPERSAMPLE,
            "palette": {m: list(PALETTE[m]) for m in MATERIAL_NAMES},
            **(extra or {}),
        },
    )
