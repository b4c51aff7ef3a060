"""Batch calibration of recorded data: ``hyperdrive calibrate`` (paper eqs. 8–9, 11).

For every camera frame of the input (a dataset folder, a ROS bag, or one cube + spectrum), the
engine pairs the frame with its spectrum (nearest in time, within ``max_skew_s``), predicts the
white reference ``f(S)`` with the camera's white model (reused while the spectrum features stay
within ``spectrum_tolerance``, :class:`~hyperdrive.calibration.white_cache.WhiteCache`), applies the reflectance equation (eq. 11, dark counts =
``camera_dark_norm · D_I``) and writes one reflectance cube per camera per frame to
``<out>/<CAMERA>_REFLECTANCE/<frame>.npz`` (or ``.hdr`` + ``.img``), with ``manifest.json``.

Robustness: every output is written to a temporary file and renamed; each frame's record is
appended to the manifest's journal before the next frame starts (the manifest itself is rewritten
atomically at checkpoints, :mod:`.manifest`), so an interrupted run loses nothing. A rerun with the same inputs and
options skips frames whose outputs still match the size and SHA-256 recorded in the manifest. A bad
frame (corrupt file, band count disagreeing with the model, NaN spectrum) is recorded as
``failed`` with its error and the run carries on. Counts are per camera frame (a dataset frame with
a VNIR and a SWIR cube counts twice). With ``bag_out`` the reflectance cubes also go to a ROS bag
(:func:`~hyperdrive.pipeline.batch.outputs.write_reflectance_bag`).

Parts: inputs in :mod:`.sources`, manifest and summary in :mod:`.manifest`, cube files and the
bag in :mod:`.outputs`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import progress, remove_stale_temps
from hyperdrive.calibration.gain import check_dark_scaling
from hyperdrive.calibration.white_cache import WhiteCache, check_spectrum_tolerance
from hyperdrive.errors import ConfigurationError, DiskFullError, HyperdriveError, InputError
from hyperdrive.io.errors import FrameError
from hyperdrive.io.npzio import CubeRecord
from hyperdrive.io.pairing import CameraItem
from hyperdrive.io.rosbag import BAG_FORMATS
from hyperdrive.pipeline.batch.manifest import MANIFEST_NAME, Manifest, RunSummary, mask_summary, sha256, verified
from hyperdrive.pipeline.batch.outputs import (
    FORMATS,
    output_files,
    output_target,
    remove_other_outputs,
    write_reflectance_bag,
)
from hyperdrive.pipeline.batch.sources import SOURCES, detect_source

__all__ = ["FORMATS", "MANIFEST_NAME", "SOURCES", "RunSummary", "calibrate_run", "detect_source"]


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

        return load_white_model(value), str(value), sha256(Path(value))
    return value, f"<{type(value).__name__} object>", _model_fingerprint(value)


def _drop_unverified(manifest: Manifest, out: Path, checked: set[tuple[str, str]]) -> list[str]:
    """Drop the carried-over done records of frames this run did not see whose files no longer verify."""
    dropped = []
    for frame, slot in list(manifest.data["frames"].items()):
        for camera, entry in list(slot["cameras"].items()):
            if (frame, camera) in checked or entry.get("status") != "done" or verified(entry, out):
                continue
            del slot["cameras"][camera]
            dropped.append(f"frame {frame} {camera}: not in this run's input and its output changed; record dropped")
        if not slot["cameras"]:
            del manifest.data["frames"][frame]
    return dropped


def _default_reflectance() -> Callable[..., Any]:
    from hyperdrive.calibration.reflectance import reflectance

    return reflectance


def _calibrate_item(
    item: CameraItem,
    model: Any,
    whites: dict[str, WhiteCache],
    spectrum_tolerance: float,
    reflectance_fn: Callable[..., Any],
    darks: dict[str, NDArray[np.float32]],
    t_cam_override: float | None,
    manifest: Manifest,
    dark_scaling: str,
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
    # the spectrum's time, else the frame's (the tile correction needs the sun's position)
    reading_ns = item.spectrum_timestamp_ns if item.spectrum_timestamp_ns is not None else item.timestamp_ns
    if reading_ns is not None:
        from hyperdrive.calibration.attitude import Attitude, level_for_model

        attitude = None
        if item.attitude_deg is not None and item.spectrum_timestamp_ns is not None:
            try:
                attitude = Attitude(int(item.spectrum_timestamp_ns), *item.attitude_deg)
            except InputError as exc:
                raise FrameError(f"frame {item.frame}: {exc}") from None
        spectrum = level_for_model(
            model, spectrum, float(t_spec), attitude, item.spectrometer_temperature_c, time_ns=int(reading_ns)
        )
    cache = whites.get(item.camera)
    if cache is None:
        cache = whites[item.camera] = WhiteCache(model, tolerance=spectrum_tolerance, camera=item.camera)
    white, reused = cache.lookup(spectrum, float(t_spec), temperature_c=item.spectrometer_temperature_c)
    if item.camera not in darks:  # models here are duck-typed: only camera_dark_norm is required
        darks[item.camera] = np.asarray(pre.camera_dark_norm, np.float32) * np.float32(pre.camera_saturation_count)
    rho = getattr(pre, "white_reflectance", None)  # certified reflectance of the model's white target
    dark_counts, white_ref, scaling = darks[item.camera], white, dark_scaling
    if getattr(pre, "camera_dark", None) is not None:  # the frame's own dark at its exposure and temperature
        from hyperdrive.calibration.models.base import frame_dark_and_white

        if item.camera_temperature_c is None:
            manifest.assume(
                f"{item.camera} sensor temperature not recorded: model reference {pre.reference_temperature_c} °C"
            )
        dark_counts, white_ref, scaling = frame_dark_and_white(
            pre, white, float(t_cam), item.camera_temperature_c, dark_scaling
        )
    # the frame's own sidecar says where it saturates; the model's count only normalizes (eq. 11)
    model_sat = float(pre.camera_saturation_count)
    frame_sat = item.saturation_count
    extra: dict[str, Any] = {} if rho is None else {"white_reflectance": rho}
    if frame_sat is not None and frame_sat != model_sat:
        extra["saturated_at"] = frame_sat
    refl, mask = reflectance_fn(
        cube,
        dark_counts,
        white_ref,
        saturation_count=model_sat,
        integration_time_ms=float(t_cam),
        base_integration_time_ms=float(pre.camera_base_integration_time_ms),
        return_mask=True,
        dark_scaling=scaling,
        **extra,
    )
    refl = np.asarray(refl, dtype=np.float32)
    info = {
        "frame": item.frame,
        "camera": item.camera,
        "source_topic": item.source_topic,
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
        "saturation_count": model_sat if frame_sat is None else frame_sat,
        "saturation_source": "model" if frame_sat is None else "frame",
        "masks": mask_summary(refl, mask),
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
    bag_out: str | Path | None = None,
    bag_format: str = "ros1",
    dark_scaling: str = "paper",
    imu_topic: str | None = None,
    show_progress: bool = True,
) -> RunSummary:
    """Calibrate every camera frame of a recording into reflectance cubes (eq. 11).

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
        Reuse the last white reference while the model's spectrum features move by at most this,
        relative L2 (:mod:`hyperdrive.calibration.white_cache`, the streaming calibrator's
        definition too); the default re-predicts for every new spectrum [unitless].
    vnir_integration_time_ms, swir_integration_time_ms : float, optional
        Camera integration times [ms] where the input does not record them (``DataCube`` has no
        field for it); default: the model's base time. The assumption goes into the manifest.
    cube, spectrum : str or Path, optional
        A single counts cube (``.npy``, ``.npz`` cube record as ``demosaic`` writes, or ENVI ``.hdr``;
        24 or 9 bands) and its spectrum (``.npy``: 256, 128 or 384 counts).
    topic_hints : TopicHints, optional
        Topic-name hints for bags.
    reflectance_fn : callable, optional
        Reflectance equation with the signature of
        :func:`hyperdrive.calibration.reflectance.reflectance` (default), including ``dark_scaling``.
    bag_out : str or Path, optional
        Also write every reflectance cube of the output folder as ``hyper_drive/DataCube``
        messages with the input timestamps to this bag (replaced when the run completes), on
        ``/ximea/reflectance`` and ``/imec/reflectance`` (derived from the input topics, see
        :func:`~hyperdrive.pipeline.batch.outputs.reflectance_topic`).
    bag_format : {"ros1", "rosbag2", "ros2-sqlite3", "ros2-mcap"}
        ``ros1``: a ``.bag`` file; the others a ROS 2 bag folder (``rosbag2`` = sqlite3).
    dark_scaling : {"paper", "fixed"}
        How the dark term follows integration time
        (:data:`hyperdrive.calibration.reflectance.DARK_SCALINGS`); ``"paper"`` is eq. 11 as printed.
        The streaming :class:`~hyperdrive.pipeline.streaming.Calibrator` has the same option and default.
    imu_topic : str, optional
        A bag's ``sensor_msgs/Imu`` topic whose orientation levels the spectrometer tile (models with a
        tile correction; :mod:`hyperdrive.calibration.attitude`); default: the bag's only IMU topic, if any.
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
    check_dark_scaling(dark_scaling)
    if not (np.isfinite(max_skew_s) and max_skew_s >= 0):
        raise InputError(f"max_skew_s={max_skew_s} must be finite and ≥ 0 [s]")
    check_spectrum_tolerance(spectrum_tolerance)
    for name, value in (("vnir", vnir_integration_time_ms), ("swir", swir_integration_time_ms)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise InputError(f"{name}_integration_time_ms={value} must be finite and > 0 [ms]")
    models: dict[str, tuple[Any, str, str]] = {"vnir": _load_model(vnir_model), "swir": _load_model(swir_model)}
    if all(m[0] is None for m in models.values()):
        raise ConfigurationError("no white model given; pass --vnir-model and/or --swir-model")
    kind = detect_source(input_path, cube=cube, spectrum=spectrum)
    if bag_out is not None:
        if bag_format not in BAG_FORMATS:
            raise ConfigurationError(f"unknown bag format {bag_format!r}; choose one of {sorted(BAG_FORMATS)}")
        if kind == "single":
            raise ConfigurationError("--bag-out needs timestamped frames (a dataset or a bag); a single cube has none")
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
        "dark_scaling": dark_scaling,
        "imu_topic": imu_topic,
        "models": {cam: {"model": m[1], "fingerprint": m[2]} for cam, m in models.items() if m[0] is not None},
    }
    config_hash = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()
    warnings: list[str] = []
    # what a killed earlier run left: its temporary files (outputs, manifest) and bag staging folder
    stale = remove_stale_temps(out, recursive=True)
    if bag_out is not None:
        stale += remove_stale_temps(Path(bag_out).parent)
    if stale:
        warnings.append(f"removed {len(stale)} temporary files an interrupted run left: {[str(p) for p in stale]}")
    manifest = Manifest(
        out / MANIFEST_NAME, config, config_hash, outputs_for=lambda frame, camera: output_files(out, frame, camera)
    )
    warnings.extend(manifest.problems)
    checked: set[tuple[str, str]] = set()
    fn = reflectance_fn or _default_reflectance()
    whites: dict[str, WhiteCache] = {}
    darks: dict[str, NDArray[np.float32]] = {}
    overrides = {"vnir": vnir_integration_time_ms, "swir": swir_integration_time_ms}
    counts = {"done": 0, "skipped": 0, "dropped": 0, "failed": 0}
    bag_cubes: int | None = None
    replaced = 0  # files of another format an earlier run left for the frames this run writes
    source = SOURCES[kind](
        input_path,
        cube=cube,
        spectrum=spectrum,
        max_skew_s=max_skew_s,
        models={c: m[0] for c, m in models.items()},
        hints=topic_hints,
        imu_topic=imu_topic,
    )

    def summary() -> RunSummary:
        return RunSummary(
            out,
            manifest.path,
            whites_predicted=sum(c.predicted for c in whites.values()),
            warnings=list(warnings),
            bag_cubes=bag_cubes,
            **counts,
        )

    with source as items:
        iterator: Iterator[CameraItem] = progress(
            items, total=source.total, description="calibrating", enabled=show_progress
        )
        for item in iterator:
            checked.add((item.frame, item.camera))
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
            previous = manifest.entry(item.frame, item.camera)
            if verified(previous, out):
                counts["skipped"] += 1
                # the frame's timestamp as the input gives it, not as the manifest said
                manifest.record(item.frame, item.camera, item.timestamp_ns, previous)  # type: ignore[arg-type]
                continue
            if previous is not None and previous.get("status") == "done":
                warnings.append(f"frame {item.frame} {item.camera}: its output changed since it was written; redone")
            model = models.get(item.camera, (None, "", ""))[0]
            try:
                if model is None:
                    raise ConfigurationError(
                        f"frame {item.frame}: has a {item.camera.upper()} cube but no --{item.camera}-model was given"
                    )
                record, info = _calibrate_item(
                    item,
                    model,
                    whites,
                    spectrum_tolerance,
                    fn,
                    darks,
                    overrides.get(item.camera),
                    manifest,
                    dark_scaling,
                )
                files = FORMATS[format](output_target(out, item.frame, item.camera), record)
                gone, stuck = remove_other_outputs(out, item.frame, item.camera, files)
                replaced += len(gone)
                warnings.extend(stuck)
            except DiskFullError:
                raise
            except HyperdriveError as exc:
                counts["failed"] += 1
                warnings.append(str(exc))
                manifest.record(
                    item.frame, item.camera, item.timestamp_ns, {**base, "status": "failed", "error": str(exc)}
                )
                manifest.save(summary())
                continue
            outputs = [{"path": str(p.relative_to(out)), "size": p.stat().st_size, "sha256": sha256(p)} for p in files]
            counts["done"] += 1
            manifest.record(item.frame, item.camera, item.timestamp_ns, {**info, "status": "done", "outputs": outputs})
            manifest.save(summary())
    warnings.extend(source.warnings)
    warnings.extend(_drop_unverified(manifest, out, checked))
    if replaced:
        warnings.append(
            f"removed {replaced} cube files an earlier run wrote in another format for the frames of this run"
        )
    if bag_out is not None:
        bag_cubes, bag_warnings = write_reflectance_bag(
            bag_out, manifest.data, out, format=bag_format, hints=topic_hints
        )
        warnings.extend(bag_warnings)
        manifest.data["bag_out"] = {"path": str(bag_out), "format": bag_format, "cubes": bag_cubes}
    manifest.data["warnings"] = list(warnings)
    final = summary()
    manifest.save(final, final=True)
    return final
