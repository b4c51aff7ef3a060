"""Batch calibration of recorded data: ``hyperdrive calibrate`` (paper eqs. 11, 13, 19).

For every camera frame of the input (a dataset folder, a ROS bag, or one cube + spectrum), the
engine pairs the frame with its spectrum (nearest in time, within ``max_skew_s``), predicts the
white reference ``f(S)`` with the camera's white model (reused while the spectrum stays within
``spectrum_tolerance``), applies the reflectance equation (eq. 19, dark counts =
``camera_dark_norm · D_I``) and writes one reflectance cube per camera per frame to
``<out>/<CAMERA>_REFLECTANCE/<frame>.npz`` (or ``.hdr`` + ``.img``), with ``manifest.json``.

Robustness: every output is written to a temporary file and renamed; the manifest is rewritten
atomically after each frame, so an interrupted run loses nothing. A rerun with the same inputs and
options skips frames whose outputs still match the size and SHA-256 recorded in the manifest. A bad
frame (corrupt file, band count disagreeing with the model, NaN spectrum) is recorded as
``failed`` with its error and the run carries on. Counts are per camera frame (a dataset frame with
a VNIR and a SWIR cube counts twice).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import atomic_path, progress
from hyperdrive.errors import ConfigurationError, HyperdriveError, InputError
from hyperdrive.io.dataset import camera_items, is_dataset, open_dataset
from hyperdrive.io.envi import save_cube_envi
from hyperdrive.io.errors import FrameError
from hyperdrive.io.npzio import CubeRecord, save_cube_npz
from hyperdrive.io.pairing import CameraItem, TopicHints, classify_spectrum, split_combined
from hyperdrive.io.rosbag import BagReader, bag_camera_items
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.spectrometer import PAIRINGS

__all__ = ["FORMATS", "MANIFEST_NAME", "SOURCES", "RunSummary", "calibrate_run", "detect_source"]

MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1
#: mask bit → name (``reflectance(..., return_mask=True)``)
MASK_BITS: dict[int, str] = {1: "saturated", 2: "denominator", 4: "bad_input"}


def _write_npz(path: Path, record: CubeRecord) -> list[Path]:
    return [save_cube_npz(path.with_suffix(".npz"), record)]


def _write_envi(path: Path, record: CubeRecord) -> list[Path]:
    hdr = save_cube_envi(path.with_suffix(".hdr"), record)
    files = [hdr, hdr.with_suffix(".img")]
    if record.mask is not None:
        mask = hdr.with_name(hdr.stem + "_mask.hdr")
        files += [mask, mask.with_suffix(".img")]
    return files


#: output format → writer(path without suffix, record) → written files
FORMATS: dict[str, Callable[[Path, CubeRecord], list[Path]]] = {"npz": _write_npz, "envi": _write_envi}


@dataclass(frozen=True)
class RunSummary:
    """Outcome of :func:`calibrate_run` (counts are camera frames).

    Attributes
    ----------
    out_dir, manifest_path : Path
    done : int
        Frames calibrated in this run.
    skipped : int
        Frames already done by an earlier run and verified (size + SHA-256).
    dropped : int
        Frames without a spectrum within ``max_skew_s``.
    failed : int
        Bad frames reported in the manifest and skipped.
    whites_predicted : int
        White references predicted (the rest were reused).
    warnings : list of str
    """

    out_dir: Path
    manifest_path: Path
    done: int = 0
    skipped: int = 0
    dropped: int = 0
    failed: int = 0
    whites_predicted: int = 0
    warnings: list[str] = field(default_factory=list)

    @property
    def total(self) -> int:
        """All camera frames seen."""
        return self.done + self.skipped + self.dropped + self.failed

    def __str__(self) -> str:
        return (
            f"{self.total} camera frames: {self.done} done, {self.skipped} skipped (already done), "
            f"{self.dropped} dropped (no spectrum within the skew), {self.failed} failed; "
            f"{self.whites_predicted} white references predicted; manifest {self.manifest_path}"
        )


class _Source:
    """Context manager yielding the input's :class:`CameraItem` s; ``total`` for the progress bar."""

    total: int | None = None

    def __init__(
        self, path: Any, *, max_skew_s: float, models: dict[str, Any], hints: TopicHints | None, **kw: Any
    ) -> None:
        self.path = path
        self.max_skew_s = max_skew_s
        self.models = models
        self.hints = hints
        self.options = kw
        self.warnings: list[str] = []

    def __enter__(self) -> Iterator[CameraItem]:
        raise NotImplementedError

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        return None


class _DatasetSource(_Source):
    def __enter__(self) -> Iterator[CameraItem]:
        dataset = open_dataset(self.path)
        self.total = sum(len(f.cameras) for f in dataset)
        return camera_items(dataset, max_skew_s=self.max_skew_s)


class _BagSource(_Source):
    def __enter__(self) -> Iterator[CameraItem]:
        self.bag = BagReader(self.path, hints=self.hints)
        self.bag.open()
        self.total = self.bag.count_cubes()
        if self.bag.ignored_topics:
            self.warnings.append(f"{self.path}: ignored topics of other types: {sorted(self.bag.ignored_topics)}")
        return bag_camera_items(self.bag, max_skew_s=self.max_skew_s)

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.bag.close()


def _load_npy(path: Path, what: str) -> NDArray[Any]:
    if not path.is_file():
        raise InputError(f"{path}: no such {what} file")
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise FrameError(f"{path}: cannot read {what} ({exc})") from None


class _SingleSource(_Source):
    """One cube (``.npy``) + one spectrum (``.npy``); the camera follows from the cube's size."""

    def __enter__(self) -> Iterator[CameraItem]:
        cube_path, spec_path = Path(self.options["cube"]), Path(self.options["spectrum"])
        data = _load_npy(cube_path, "cube")
        candidates = [
            c for c, m in self.models.items() if m is not None and data.size == int(np.prod(m.cube_shape))
        ] or [c for c in ("vnir", "swir") if data.ndim == 3 and data.shape[-1] == load_camera(c).n_bands]
        if not candidates:
            raise FrameError(
                f"{cube_path}: cube of shape {data.shape} fits no given white model "
                f"({ {c: tuple(m.cube_shape) for c, m in self.models.items() if m is not None} })"
            )
        camera = candidates[0]
        shape = tuple(self.models[camera].cube_shape) if self.models.get(camera) is not None else data.shape
        counts = _load_npy(spec_path, "spectrum").astype(np.float64).reshape(-1)
        kind = classify_spectrum(counts.size)
        if kind == "combined":
            counts = split_combined(counts)[PAIRINGS[camera]]
        elif kind != PAIRINGS[camera]:
            raise FrameError(
                f"{spec_path}: spectrum has {counts.size} values; the {camera} camera needs a {PAIRINGS[camera]} "
                "spectrum (256 VIS-NIR, 128 NIR or 384 combined counts)"
            )
        cube = data.reshape(shape) if data.size == int(np.prod(shape)) else data
        self.total = 1
        item = CameraItem(
            frame=cube_path.stem,
            camera=camera,
            timestamp_ns=None,
            load_cube=lambda: np.asarray(cube, dtype=np.float32),
            load_spectrum=lambda: counts,
            spectrum_source=str(spec_path),
            fwhm_nm=load_camera(camera).fwhm_nm,
        )
        return iter([item])


#: input kind → source
SOURCES: dict[str, type[_Source]] = {"dataset": _DatasetSource, "bag": _BagSource, "single": _SingleSource}


def detect_source(path: str | Path | None, *, cube: Any = None, spectrum: Any = None) -> str:
    """``"single"`` (cube + spectrum), ``"dataset"`` (folder with VNIR_RAW/SWIR_RAW) or ``"bag"``."""
    if cube is not None or spectrum is not None:
        if cube is None or spectrum is None:
            raise ConfigurationError("a single-frame run needs both --cube CUBE.npy and --spectrum SPECTRUM.npy")
        if path is not None:
            raise ConfigurationError("pass either INPUT or --cube/--spectrum, not both")
        return "single"
    if path is None:
        raise ConfigurationError("no input: pass a dataset folder, a bag, or --cube and --spectrum")
    p = Path(path)
    if is_dataset(p):
        return "dataset"
    if (p.is_file() and p.suffix == ".bag") or (p.is_dir() and (p / "metadata.yaml").is_file()):
        return "bag"
    raise InputError(
        f"{p}: not a dataset folder (VNIR_RAW/SWIR_RAW), a ROS 1 .bag or a ROS 2 bag folder (metadata.yaml)"
    )


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _model_fingerprint(model: Any) -> str:
    digest = hashlib.sha256(type(model).__name__.encode())
    arrays = model.to_arrays() if hasattr(model, "to_arrays") else {}
    for name in sorted(arrays):
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(arrays[name]).tobytes())
    digest.update(np.ascontiguousarray(model.preprocessing.camera_dark_norm).tobytes())
    return digest.hexdigest()


def _load_model(value: Any) -> tuple[Any, str, str]:
    """(model, description, fingerprint) for a path or a model object."""
    if value is None:
        return None, "", ""
    if isinstance(value, str | Path):
        from hyperdrive.calibration.models import load_white_model

        return load_white_model(value), str(value), _sha256(Path(value))
    return value, f"<{type(value).__name__} object>", _model_fingerprint(value)


def _default_reflectance() -> Callable[..., Any]:
    from hyperdrive.calibration.reflectance import reflectance

    return reflectance


class _WhiteCache:
    """Keeps the last white reference per camera; reuses it while the spectrum stays within tolerance."""

    def __init__(self, tolerance: float) -> None:
        self.tolerance = tolerance
        self._last: dict[str, tuple[NDArray[np.float64], float, NDArray[np.float32]]] = {}
        self.predicted = 0

    def get(
        self, camera: str, model: Any, spectrum: NDArray[np.float64], t_ms: float
    ) -> tuple[NDArray[np.float32], bool]:
        last = self._last.get(camera)
        if last is not None and last[1] == t_ms and last[0].shape == spectrum.shape:
            scale = max(float(np.max(np.abs(last[0]))), 1e-12)
            if float(np.max(np.abs(spectrum - last[0]))) <= self.tolerance * scale:
                return last[2], True
        white = np.asarray(model.predict(spectrum, t_ms), dtype=np.float32)
        self._last[camera] = (spectrum.copy(), t_ms, white)
        self.predicted += 1
        return white, False


def _mask_summary(refl: NDArray[np.float32], mask: NDArray[Any] | None) -> dict[str, Any]:
    summary: dict[str, Any] = {"pixels": int(refl.size), "nan": int(np.count_nonzero(np.isnan(refl)))}
    if mask is not None:
        for bit, name in MASK_BITS.items():
            summary[name] = int(np.count_nonzero(np.asarray(mask) & bit))
    summary["valid_fraction"] = round(1.0 - summary["nan"] / max(summary["pixels"], 1), 6)
    return summary


class _Manifest:
    def __init__(self, path: Path, config: dict[str, Any], config_hash: str) -> None:
        self.path = path
        self.data: dict[str, Any] = {
            "version": MANIFEST_VERSION,
            "config": config,
            "config_hash": config_hash,
            "assumptions": [],
            "frames": {},
            "summary": {},
        }
        self.previous: dict[str, Any] = {}
        if path.is_file():
            try:
                old = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                old = {}
            if isinstance(old, dict) and old.get("config_hash") == config_hash:
                self.previous = old.get("frames", {})
                self.data["frames"] = dict(self.previous)

    def entry(self, frame: str, camera: str) -> dict[str, Any] | None:
        value = self.previous.get(frame, {}).get("cameras", {}).get(camera)
        return value if isinstance(value, dict) else None

    def record(self, frame: str, camera: str, timestamp_ns: int | None, entry: dict[str, Any]) -> None:
        slot = self.data["frames"].setdefault(frame, {"cameras": {}})
        slot["timestamp_ns"] = timestamp_ns
        slot.setdefault("cameras", {})[camera] = entry

    def assume(self, text: str) -> None:
        if text not in self.data["assumptions"]:
            self.data["assumptions"].append(text)

    def save(self, summary: RunSummary) -> None:
        self.data["summary"] = {
            "done": summary.done,
            "skipped": summary.skipped,
            "dropped": summary.dropped,
            "failed": summary.failed,
            "whites_predicted": summary.whites_predicted,
        }
        with atomic_path(self.path, suffix=".json") as tmp:
            tmp.write_text(json.dumps(self.data, indent=1, sort_keys=True), encoding="utf-8")


def _verified(entry: dict[str, Any] | None, out_dir: Path) -> bool:
    if not entry or entry.get("status") != "done":
        return False
    for rec in entry.get("outputs", []):
        path = out_dir / rec["path"]
        if not path.is_file() or path.stat().st_size != rec["size"] or _sha256(path) != rec["sha256"]:
            return False
    return bool(entry.get("outputs"))


def _calibrate_item(
    item: CameraItem,
    model: Any,
    whites: _WhiteCache,
    reflectance_fn: Callable[..., Any],
    darks: dict[str, NDArray[np.float32]],
    t_cam_override: float | None,
    manifest: _Manifest,
) -> tuple[CubeRecord, dict[str, Any]]:
    pre = model.preprocessing
    cube = item.load_cube()
    if cube.shape != tuple(model.cube_shape):
        raise FrameError(
            f"frame {item.frame}: {item.camera.upper()} cube has shape {cube.shape} ({cube.shape[-1]} bands) but the "
            f"{item.camera} white model expects {tuple(model.cube_shape)} ({model.cube_shape[-1]} bands)"
        )
    spectrum = item.load_spectrum()
    if spectrum.shape != (pre.n_pixels,):
        raise FrameError(f"frame {item.frame}: spectrum has {spectrum.size} values, model expects {pre.n_pixels}")
    if not np.all(np.isfinite(spectrum)):
        raise FrameError(f"frame {item.frame}: {item.spectrum_source} spectrum holds NaN or inf")
    t_spec = item.spectrometer_integration_time_ms
    if t_spec is None:
        t_spec = float(pre.spectrometer_base_integration_time_ms)
        manifest.assume(f"{pre.spectrometer} spectrometer integration time not recorded: model base {t_spec} ms")
    t_cam = t_cam_override if t_cam_override is not None else item.camera_integration_time_ms
    if t_cam is None:
        t_cam = float(pre.camera_base_integration_time_ms)
        manifest.assume(f"{item.camera} camera integration time not recorded: model base {t_cam} ms")
    white, reused = whites.get(item.camera, model, spectrum, float(t_spec))
    if item.camera not in darks:
        darks[item.camera] = (
            np.asarray(pre.camera_dark_norm, np.float32) * np.float32(pre.camera_saturation_count)
        ).astype(np.float32)
    refl, mask = reflectance_fn(
        cube,
        darks[item.camera],
        white,
        saturation_count=pre.camera_saturation_count,
        integration_time_ms=float(t_cam),
        base_integration_time_ms=float(pre.camera_base_integration_time_ms),
        return_mask=True,
    )
    refl = np.asarray(refl, dtype=np.float32)
    info = {
        "frame": item.frame,
        "camera": item.camera,
        "timestamp_ns": item.timestamp_ns,
        "spectrum": {
            "source": item.spectrum_source,
            "timestamp_ns": item.spectrum_timestamp_ns,
            "integration_time_ms": float(t_spec),
            "white_reused": reused,
        },
        "skew_s": None if item.skew_ns is None else item.skew_ns / 1e9,
        "camera_integration_time_ms": float(t_cam),
        "base_integration_time_ms": float(pre.camera_base_integration_time_ms),
        "masks": _mask_summary(refl, mask),
    }
    fwhm = item.fwhm_nm if item.fwhm_nm is not None and len(item.fwhm_nm) == refl.shape[-1] else None
    record = CubeRecord(
        cube=refl,
        wavelength_nm=np.asarray(pre.band_wavelength_nm, dtype=np.float64),
        fwhm_nm=fwhm,
        units="reflectance",
        metadata={k: v for k, v in info.items() if k != "masks"},
        mask=None if mask is None else np.asarray(mask, dtype=np.uint8),
    )
    return record, info


def calibrate_run(
    input_path: str | Path | None,
    *,
    out_dir: str | Path,
    vnir_model: Any = None,
    swir_model: Any = None,
    format: str = "npz",
    max_skew_s: float = 1.0,
    spectrum_tolerance: float = 1e-6,
    vnir_integration_time_ms: float | None = None,
    swir_integration_time_ms: float | None = None,
    cube: str | Path | None = None,
    spectrum: str | Path | None = None,
    topic_hints: Any = None,
    reflectance_fn: Callable[..., Any] | None = None,
    show_progress: bool = True,
) -> RunSummary:
    """Calibrate every camera frame of a recording into reflectance cubes (eq. 19).

    Parameters
    ----------
    input_path : str or Path or None
        Dataset folder, ROS 1 ``.bag`` or ROS 2 bag folder; None with ``cube`` + ``spectrum``.
    out_dir : str or Path
        Output folder (``<CAMERA>_REFLECTANCE/…`` and ``manifest.json``).
    vnir_model, swir_model : path or WhiteModel, optional
        White models; either may be omitted when the input has no frames of that camera.
    format : {"npz", "envi"}
        Output cube format.
    max_skew_s : float
        Largest camera–spectrum time difference [s]; frames beyond it are dropped and counted.
    spectrum_tolerance : float
        Reuse the last white reference while max |S − S_prev| ≤ tolerance · max |S_prev| [unitless].
    vnir_integration_time_ms, swir_integration_time_ms : float, optional
        Camera integration times [ms] where the input does not record them (``DataCube`` has no
        field for it); default: the model's base time. The assumption goes into the manifest.
    cube, spectrum : str or Path, optional
        A single cube (``.npy``, 24 or 9 bands) and its spectrum (``.npy``: 256, 128 or 384 counts).
    topic_hints : TopicHints, optional
        Topic-name hints for bags.
    reflectance_fn : callable, optional
        Reflectance equation with the signature of
        :func:`hyperdrive.calibration.reflectance.reflectance` (default).
    show_progress : bool

    Returns
    -------
    RunSummary

    Examples
    --------
    >>> calibrate_run("drive", out_dir="out", vnir_model="vnir.npz", swir_model="swir.npz")  # doctest: +SKIP
    """
    if format not in FORMATS:
        raise ConfigurationError(f"unknown output format {format!r}; choose one of {sorted(FORMATS)}")
    if not (np.isfinite(spectrum_tolerance) and spectrum_tolerance >= 0):
        raise InputError(f"spectrum_tolerance={spectrum_tolerance} must be finite and ≥ 0")
    for name, value in (("vnir", vnir_integration_time_ms), ("swir", swir_integration_time_ms)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise InputError(f"{name}_integration_time_ms={value} must be finite and > 0 [ms]")
    models: dict[str, tuple[Any, str, str]] = {"vnir": _load_model(vnir_model), "swir": _load_model(swir_model)}
    if all(m[0] is None for m in models.values()):
        raise ConfigurationError("no white model given; pass --vnir-model and/or --swir-model")
    kind = detect_source(input_path, cube=cube, spectrum=spectrum)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    config = {
        "input": str(input_path if input_path is not None else cube),
        "spectrum": None if spectrum is None else str(spectrum),
        "source": kind,
        "format": format,
        "max_skew_s": float(max_skew_s),
        "spectrum_tolerance": float(spectrum_tolerance),
        "vnir_integration_time_ms": vnir_integration_time_ms,
        "swir_integration_time_ms": swir_integration_time_ms,
        "models": {cam: {"model": m[1], "fingerprint": m[2]} for cam, m in models.items() if m[0] is not None},
    }
    config_hash = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()
    manifest = _Manifest(out / MANIFEST_NAME, config, config_hash)
    fn = reflectance_fn or _default_reflectance()
    whites = _WhiteCache(spectrum_tolerance)
    darks: dict[str, NDArray[np.float32]] = {}
    overrides = {"vnir": vnir_integration_time_ms, "swir": swir_integration_time_ms}
    counts = {"done": 0, "skipped": 0, "dropped": 0, "failed": 0}
    warnings: list[str] = []
    source = SOURCES[kind](
        input_path,
        cube=cube,
        spectrum=spectrum,
        max_skew_s=max_skew_s,
        models={c: m[0] for c, m in models.items()},
        hints=topic_hints,
    )

    def summary() -> RunSummary:
        return RunSummary(out, manifest.path, whites_predicted=whites.predicted, warnings=list(warnings), **counts)

    with source as items:
        iterator: Iterator[CameraItem] = progress(
            items, total=source.total, description="calibrating", enabled=show_progress
        )
        for item in iterator:
            base: dict[str, Any] = {"timestamp_ns": item.timestamp_ns}
            if item.dropped_reason is not None:
                counts["dropped"] += 1
                manifest.record(
                    item.frame,
                    item.camera,
                    item.timestamp_ns,
                    {**base, "status": "dropped", "reason": item.dropped_reason},
                )
                manifest.save(summary())
                continue
            if _verified(manifest.entry(item.frame, item.camera), out):
                counts["skipped"] += 1
                continue
            model = models.get(item.camera, (None, "", ""))[0]
            try:
                if model is None:
                    raise ConfigurationError(
                        f"frame {item.frame}: has a {item.camera.upper()} cube but no --{item.camera}-model was given"
                    )
                record, info = _calibrate_item(item, model, whites, fn, darks, overrides.get(item.camera), manifest)
                target = out / f"{item.camera.upper()}_REFLECTANCE" / item.frame
                files = FORMATS[format](target, record)
            except HyperdriveError as exc:
                counts["failed"] += 1
                warnings.append(str(exc))
                manifest.record(
                    item.frame, item.camera, item.timestamp_ns, {**base, "status": "failed", "error": str(exc)}
                )
                manifest.save(summary())
                continue
            outputs = [{"path": str(p.relative_to(out)), "size": p.stat().st_size, "sha256": _sha256(p)} for p in files]
            counts["done"] += 1
            manifest.record(item.frame, item.camera, item.timestamp_ns, {**info, "status": "done", "outputs": outputs})
            manifest.save(summary())
    warnings.extend(source.warnings)
    manifest.data["warnings"] = list(warnings)
    final = summary()
    manifest.save(final)
    return final
