"""Bad input to every command: one line ``hyperdrive: error: …`` on stderr, exit code 2, no traceback.

The table runs each case through :func:`hyperdrive.cli.run` (the console script's body); a few
run as real processes, so that anything else writing to stderr (Dask workers, Python warnings)
would show. Exit 0 is success only: a run that calibrated nothing exits 2.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.cli import EXIT_USER_ERROR, run

# simulated data (solar spectra from pvlib): skipped with the reason without the [sim] extra
pytestmark = pytest.mark.extra("sim")

Env = dict[str, Path]


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory) -> Env:
    """Tiny campaigns and models of both cameras, a one-frame drive, its calibrated run and registered cube."""
    from hyperdrive.calibration.models import train_white_model
    from hyperdrive.io.npzio import CubeRecord, save_cube_npz
    from hyperdrive.pipeline.batch.run import calibrate_run
    from hyperdrive.simulation.campaign import simulate_campaign
    from hyperdrive.simulation.drive import simulate_drive

    root = tmp_path_factory.mktemp("bad_input")
    e: Env = {"root": root}
    (root / "empty_src").mkdir()
    for cam in ("vnir", "swir"):
        e[f"{cam}_store"] = simulate_campaign(
            root / f"{cam}.zarr", camera=cam, preset="tiny", seed=1, show_progress=False
        )
        e[f"{cam}_model"] = train_white_model(e[f"{cam}_store"], "mlr", show_progress=False).save(root / f"{cam}.npz")
    e["drive"] = simulate_drive(root / "drive", frames=1, preset="tiny", show_progress=False)
    e["run"] = root / "run"
    summary = calibrate_run(
        e["drive"], out_dir=e["run"], vnir_model=e["vnir_model"], swir_model=e["swir_model"], show_progress=False
    )
    assert summary.done == 2
    assert run(["register", str(e["run"]), "--binning", "8", "--out", str(root / "reg")]) == 0
    e["registered"] = next((root / "reg" / "REGISTERED").glob("*.npz"))
    e["reflectance_cube"] = next((e["run"] / "SWIR_REFLECTANCE").glob("*.npz"))
    e["frame"] = Path(e["reflectance_cube"].stem)
    # a single frame's counts as `hyperdrive demosaic` writes them (a CubeRecord .npz) and its spectrum
    counts = np.load(e["drive"] / "SWIR_RAW" / f"{e['frame']}.npy")
    e["counts_npz"] = save_cube_npz(
        root / "counts.npz", CubeRecord(counts, np.linspace(1100, 1700, counts.shape[2]), units="counts")
    )
    e["spectrum"] = e["drive"] / "SOLAR_SPECTRA" / f"{e['frame']}.npy"
    # files that are not what their name says
    (root / "text.npy").write_text("hello\n")
    e["text_npy"] = root / "text.npy"
    np.save(root / "flat.npy", np.zeros((4, 4), np.float32))
    e["flat_npy"] = root / "flat.npy"
    (root / "garbage.txt").write_text("{not json")
    e["garbage"] = root / "garbage.txt"
    rows, cols = np.load(e["registered"])["cube"].shape[:2]
    np.save(root / "mask.npy", np.repeat(1 + 3 * np.arange(rows) // rows, cols).reshape(rows, cols))  # boxes 1–3
    e["mask"] = root / "mask.npy"
    np.save(root / "small_mask.npy", np.ones((3, 3), np.int64))
    e["small_mask"] = root / "small_mask.npy"
    (root / "boxes.json").write_text(
        json.dumps({"boxes": [{"id": k + 1, "moisture_pct": m} for k, m in enumerate((3.0, 30.0, 45.0))]})
    )
    e["boxes"] = root / "boxes.json"
    e["moisture_model"] = root / "moisture.json"
    assert run(["moisture", "fit", str(e["registered"]), "--mask", str(e["mask"]), "--boxes", str(e["boxes"]),
                "--out", str(e["moisture_model"]), "--band-pair", "1300", "1119"]) == 0  # fmt: skip
    return e


def _dataset_with_metadata(e: Env, name: str, **changes: object) -> Path:
    """A copy of the drive whose frame METADATA has ``changes`` (a value None removes SOLAR_SPECTRA)."""
    import shutil

    target = e["root"] / name
    if not target.exists():
        shutil.copytree(e["drive"], target)
        meta_path = target / "METADATA" / f"{e['frame']}.json"
        meta = json.loads(meta_path.read_text())
        meta.update(changes)
        meta_path.write_text(json.dumps(meta))
    return target


def _no_spectra(e: Env) -> Path:
    import shutil

    target = e["root"] / "no_spectra"
    if not target.exists():
        shutil.copytree(e["drive"], target)
        shutil.rmtree(target / "SOLAR_SPECTRA")
    return target


def _boxes(e: Env, name: str, doc: object) -> Path:
    path = e["root"] / f"{name}.json"
    path.write_text(json.dumps(doc))
    return path


def _combined_bag(e: Env) -> Path:
    """A bag whose /combined_spectra message carries one positive integrationTime for both spectrometers."""
    from hyperdrive.io.messages import cube_message, spectrum_message
    from hyperdrive.io.rosbag import BagWriter

    path = e["root"] / "combined.bag"
    if not path.exists():
        counts = np.load(e["drive"] / "SWIR_RAW" / f"{e['frame']}.npy")
        t = 1_700_000_000_000_000_000
        with BagWriter(path, format="ros1") as w:
            w.write("/imec/data_cube", cube_message(counts, timestamp_ns=t, wavelength_nm=[], flavour="ros1"), t)
            spec = spectrum_message(
                np.load(e["spectrum"]), timestamp_ns=t, wavelength_nm=[], integration_time_ms=50.0, flavour="ros1"
            )
            w.write("/combined_spectra", spec, t)
    return path


def _homography_file(e: Env) -> Path:
    path = e["root"] / "h.txt"
    path.write_text("1 0 0\n0 1 0\n")
    return path


S = str
#: (case id, argv from the fixture paths, text the one-line message must contain)
# fmt: off
CASES: list[tuple[str, Callable[[Env], list[str]], str]] = [
    # command line itself
    ("unknown-command", lambda e: ["no-such-command"], "No such command"),
    ("simulate-unknown", lambda e: ["simulate", "nope"], "No such command"),
    ("moisture-unknown", lambda e: ["moisture", "nope"], "No such command"),
    ("unknown-option", lambda e: ["train", S(e["swir_store"]), "--bogus"], "--bogus"),
    ("int-not-a-number", lambda e: ["train", S(e["swir_store"]), "--seed", "x"], "--seed"),
    # train
    ("train-missing-store", lambda e: ["train", S(e["root"] / "none.zarr")], "none.zarr"),
    ("train-store-is-text", lambda e: ["train", S(e["garbage"])], "garbage.txt"),
    ("train-method", lambda e: ["train", S(e["swir_store"]), "--method", "svm"], "--method"),
    ("train-split", lambda e: ["train", S(e["swir_store"]), "--split", "x"], "--split"),
    ("train-device", lambda e: ["train", S(e["swir_store"]), "--device", "tpu"], "--device"),
    ("train-seed-negative", lambda e: ["train", S(e["swir_store"]), "--seed", "-1"], "--seed"),
    ("train-out-under-a-file", lambda e: ["train", S(e["swir_store"]), "--out", S(e["garbage"] / "m.npz")], "garbage"),
    ("train-features", lambda e: ["train", S(e["swir_store"]), "--features", "best"], "--features"),
    ("train-dark", lambda e: ["train", S(e["swir_store"]), "--dark", "guess"], "--dark"),
    ("train-white", lambda e: ["train", S(e["swir_store"]), "--white-reflectance", "x"], "--white-reflectance"),
    # campaign build | info | merge, simulate campaign-recording
    ("campaign-build-empty", lambda e: ["campaign", "build", S(e["root"] / "empty_src"), "--camera", "swir",
                                        "--out", S(e["root"] / "b.zarr")], "empty_src"),
    ("campaign-info-missing", lambda e: ["campaign", "info", S(e["root"] / "none.zarr")], "none.zarr"),
    ("campaign-merge-missing", lambda e: ["campaign", "merge", S(e["root"] / "a.zarr"), S(e["root"] / "c.zarr"),
                                          "--out", S(e["root"] / "m.zarr")], "a.zarr"),
    ("recording-format", lambda e: ["simulate", "campaign-recording", S(e["root"] / "rec"), "--camera", "swir",
                                    "--format", "tape"], "tape"),
    # heldout
    ("heldout-preset", lambda e: ["heldout", S(e["root"] / "ho"), "--preset", "x"], "--preset"),
    ("heldout-seed", lambda e: ["heldout", S(e["root"] / "ho"), "--seed", "-1"], "--seed"),
    ("heldout-frames", lambda e: ["heldout", S(e["root"] / "ho"), "--frames", "0"], "--frames"),
    ("heldout-epochs", lambda e: ["heldout", S(e["root"] / "ho"), "--mlp-epochs", "0"], "--mlp-epochs"),
    ("heldout-device", lambda e: ["heldout", S(e["root"] / "ho"), "--device", "tpu"], "--device"),
    ("heldout-methods", lambda e: ["heldout", S(e["root"] / "ho"), "--preset", "tiny", "--methods", "svm"], "svm"),
    ("heldout-days", lambda e: ["heldout", S(e["root"] / "ho2"), "--preset", "tiny", "--days", "snow"], "snow"),
    # evaluate
    ("evaluate-missing-model", lambda e: ["evaluate", S(e["swir_store"]), S(e["root"] / "none.npz")], "none.npz"),
    ("evaluate-model-not-npz", lambda e: ["evaluate", S(e["swir_store"]), S(e["garbage"])], "garbage.txt"),
    ("evaluate-subset", lambda e: ["evaluate", S(e["swir_store"]), S(e["swir_model"]), "--subset", "x"], "--subset"),
    ("evaluate-other-camera", lambda e: ["evaluate", S(e["vnir_store"]), S(e["swir_model"])], "trained for this"),
    # demosaic
    ("demosaic-missing", lambda e: ["demosaic", S(e["root"] / "f.raw"), "--camera", "swir", "--out", "o.npz"], "f.raw"),
    ("demosaic-camera", lambda e: ["demosaic", S(e["flat_npy"]), "--camera", "x", "--out", "o.npz"], "camera"),
    ("demosaic-out-suffix", lambda e: ["demosaic", S(e["flat_npy"]), "--camera", "swir", "--out", "o.tif"], "o.tif"),
    ("demosaic-border", lambda e: ["demosaic", S(e["flat_npy"]), "--camera", "swir", "--out", "o.npz", "--border", "-1"],
     "--border"),
    ("demosaic-text-npy", lambda e: ["demosaic", S(e["text_npy"]), "--camera", "swir", "--out", "o.npz"], "text.npy"),
    ("demosaic-wrong-size", lambda e: ["demosaic", S(e["flat_npy"]), "--camera", "swir", "--out", "o.npz"], "(4, 4)"),
    # calibrate: options
    ("calibrate-no-input", lambda e: ["calibrate", "--swir-model", S(e["swir_model"])], "no input"),
    ("calibrate-no-model", lambda e: ["calibrate", S(e["drive"])], "--vnir-model"),
    ("calibrate-missing-input", lambda e: ["calibrate", S(e["root"] / "nowhere"), "--swir-model", S(e["swir_model"])],
     "nowhere"),
    ("calibrate-skew-nan", lambda e: ["calibrate", S(e["drive"]), "--swir-model", S(e["swir_model"]),
                                      "--max-skew-s", "nan"], "--max-skew-s"),
    ("calibrate-skew-negative", lambda e: ["calibrate", S(e["drive"]), "--swir-model", S(e["swir_model"]),
                                           "--max-skew-s", "-1"], "--max-skew-s"),
    ("calibrate-skew-inf", lambda e: ["calibrate", S(e["drive"]), "--swir-model", S(e["swir_model"]),
                                      "--max-skew-s", "inf"], "--max-skew-s"),
    ("calibrate-tolerance-nan", lambda e: ["calibrate", S(e["drive"]), "--swir-model", S(e["swir_model"]),
                                           "--spectrum-tolerance", "nan"], "--spectrum-tolerance"),
    ("calibrate-time-zero", lambda e: ["calibrate", S(e["drive"]), "--swir-model", S(e["swir_model"]),
                                       "--swir-integration-time-ms", "0"], "--swir-integration-time-ms"),
    ("calibrate-format", lambda e: ["calibrate", S(e["drive"]), "--swir-model", S(e["swir_model"]),
                                    "--format", "tiff"], "--format"),
    ("calibrate-dark-scaling", lambda e: ["calibrate", S(e["drive"]), "--swir-model", S(e["swir_model"]),
                                          "--dark-scaling", "x"], "--dark-scaling"),
    ("calibrate-bag-format", lambda e: ["calibrate", S(e["drive"]), "--swir-model", S(e["swir_model"]),
                                        "--bag-out", S(e["root"] / "o.bag"), "--bag-format", "zip"], "--bag-format"),
    ("calibrate-model-corrupt", lambda e: ["calibrate", S(e["drive"]), "--swir-model", S(e["garbage"])],
     "garbage.txt"),
    # calibrate: one cube
    ("calibrate-cube-no-spectrum", lambda e: ["calibrate", "--cube", S(e["counts_npz"]),
                                              "--swir-model", S(e["swir_model"])], "--spectrum"),
    ("calibrate-cube-text-npy", lambda e: ["calibrate", "--cube", S(e["text_npy"]), "--spectrum", S(e["spectrum"]),
                                           "--swir-model", S(e["swir_model"])], "text.npy"),
    ("calibrate-cube-suffix", lambda e: ["calibrate", "--cube", S(e["garbage"]), "--spectrum", S(e["spectrum"]),
                                         "--swir-model", S(e["swir_model"])], "unsupported cube file"),
    ("calibrate-cube-reflectance", lambda e: ["calibrate", "--cube", S(e["reflectance_cube"]),
                                              "--spectrum", S(e["spectrum"]), "--swir-model", S(e["swir_model"]),
                                              "--out", S(e["root"] / "o_refl")], "not camera counts"),
    ("calibrate-spectrum-text", lambda e: ["calibrate", "--cube", S(e["counts_npz"]), "--spectrum", S(e["text_npy"]),
                                           "--swir-model", S(e["swir_model"])], "text.npy"),
    # calibrate: data
    ("calibrate-metadata-shape", lambda e: ["calibrate", S(_dataset_with_metadata(e, "m1", swir_shape="abc")),
                                            "--swir-model", S(e["swir_model"])], "swir_shape"),
    ("calibrate-metadata-stamp", lambda e: ["calibrate", S(_dataset_with_metadata(e, "m2", timestamp_ns="noon")),
                                            "--swir-model", S(e["swir_model"])], "timestamp_ns"),
    ("calibrate-metadata-time", lambda e: ["calibrate", S(_dataset_with_metadata(e, "m3", nir_integration_time_ms=-5)),
                                           "--swir-model", S(e["swir_model"])], "nir_integration_time_ms"),
    ("calibrate-all-dropped", lambda e: ["calibrate", S(_no_spectra(e)), "--vnir-model", S(e["vnir_model"]),
                                         "--swir-model", S(e["swir_model"]), "--out", S(e["root"] / "o_drop")],
     "no camera frame was calibrated"),
    ("calibrate-combined-time", lambda e: ["calibrate", S(_combined_bag(e)), "--swir-model", S(e["swir_model"]),
                                           "--out", S(e["root"] / "o_comb")], "integrationTime"),
    # simulate
    ("campaign-camera", lambda e: ["simulate", "campaign", S(e["root"] / "c.zarr"), "--camera", "x"], "--camera"),
    ("campaign-preset", lambda e: ["simulate", "campaign", S(e["root"] / "c.zarr"), "--preset", "x"], "--preset"),
    ("campaign-seed", lambda e: ["simulate", "campaign", S(e["root"] / "c.zarr"), "--seed", "-2"], "--seed"),
    ("campaign-unit-seed", lambda e: ["simulate", "campaign", S(e["root"] / "c.zarr"), "--unit-seed", "-2"],
     "--unit-seed"),
    ("campaign-exists", lambda e: ["simulate", "campaign", S(e["swir_store"]), "--preset", "tiny"], "--overwrite"),
    ("drive-frames", lambda e: ["simulate", "drive", S(e["root"] / "d"), "--frames", "0"], "--frames"),
    ("drive-interval", lambda e: ["simulate", "drive", S(e["root"] / "d"), "--interval", "nan"], "--interval"),
    ("drive-day", lambda e: ["simulate", "drive", S(e["root"] / "d"), "--day", "x", "--preset", "tiny"], "--day"),
    ("drive-preset", lambda e: ["simulate", "drive", S(e["root"] / "d"), "--preset", "x"], "--preset"),
    ("drive-not-empty", lambda e: ["simulate", "drive", S(e["drive"]), "--preset", "tiny"], "--overwrite"),
    ("testbed-captures", lambda e: ["simulate", "testbed", S(e["root"] / "t"), "--captures", "0"], "--captures"),
    ("testbed-preset", lambda e: ["simulate", "testbed", S(e["root"] / "t"), "--preset", "x"], "--preset"),
    # register
    ("register-missing", lambda e: ["register", S(e["root"] / "a.npy"), S(e["root"] / "b.npy"), "--out", "o"],
     "no such cube file"),
    ("register-three", lambda e: ["register", S(e["flat_npy"])] * 1 + [S(e["flat_npy"])] * 2 + ["--out", "o"],
     "two cube files"),
    ("register-format", lambda e: ["register", S(e["run"]), "--out", "o", "--format", "tiff"], "--format"),
    ("register-binning", lambda e: ["register", S(e["run"]), "--out", "o", "--binning", "0"], "--binning"),
    ("register-not-a-run", lambda e: ["register", S(e["root"]), "--out", "o"], "not a calibrated run"),
    ("register-rgb-missing-folder", lambda e: ["register", S(e["run"]), "--out", S(e["root"] / "o_rgb"),
                                               "--binning", "8", "--rgb", S(e["root"] / "no_rgb")], "--rgb"),
    ("register-rgb-text-npy", lambda e: ["register", S(next((e["run"] / "VNIR_REFLECTANCE").glob("*.npz"))),
                                         S(e["reflectance_cube"]), "--binning", "8", "--out", S(e["root"] / "o.npz"),
                                         "--rgb", S(e["text_npy"])], "text.npy"),
    ("register-rgb-missing-file", lambda e: ["register", S(next((e["run"] / "VNIR_REFLECTANCE").glob("*.npz"))),
                                             S(e["reflectance_cube"]), "--binning", "8", "--out",
                                             S(e["root"] / "o.npz"), "--rgb", S(e["root"] / "no.jpg")], "no.jpg"),
    ("register-interpolation", lambda e: ["register", S(e["run"]), "--out", S(e["root"] / "o_interp"), "--binning", "8",
                                          "--interpolation", "sinc"], "--interpolation"),
    ("register-homography-one", lambda e: ["register", S(e["run"]), "--out", "o", "--homography", S(e["garbage"])],
     "--homography"),
    ("register-homography-bad", lambda e: ["register", S(e["run"]), "--out", "o", "--homography",
                                           S(_homography_file(e)), "--homography", S(_homography_file(e))], "h.txt"),
    # ndvi
    ("ndvi-missing", lambda e: ["ndvi", S(e["root"] / "x.npz"), "--out", "o"], "x.npz"),
    ("ndvi-flat", lambda e: ["ndvi", S(e["flat_npy"]), "--out", "o"], "(rows, cols, bands)"),
    ("ndvi-text-npy", lambda e: ["ndvi", S(e["text_npy"]), "--out", "o"], "text.npy"),
    ("ndvi-method", lambda e: ["ndvi", S(e["registered"]), "--out", S(e["root"] / "o_ndvi"), "--method", "x"], "--method"),
    # moisture fit
    ("fit-mask-count", lambda e: ["moisture", "fit", S(e["registered"]), "--boxes", S(e["boxes"]), "--out", "m.json",
                                  "--mask", S(e["mask"]), "--mask", S(e["mask"])], "--mask"),
    ("fit-mask-text", lambda e: ["moisture", "fit", S(e["registered"]), "--mask", S(e["text_npy"]),
                                 "--boxes", S(e["boxes"]), "--out", "m.json"], "text.npy"),
    ("fit-mask-shape", lambda e: ["moisture", "fit", S(e["registered"]), "--mask", S(e["small_mask"]),
                                  "--boxes", S(e["boxes"]), "--out", "m.json"], "small_mask.npy"),
    ("fit-boxes-not-json", lambda e: ["moisture", "fit", S(e["registered"]), "--mask", S(e["mask"]),
                                      "--boxes", S(e["garbage"]), "--out", "m.json"], "garbage.txt"),
    ("fit-boxes-not-list", lambda e: ["moisture", "fit", S(e["registered"]), "--mask", S(e["mask"]),
                                      "--boxes", S(_boxes(e, "b1", {"boxes": 5})), "--out", "m.json"], "b1.json"),
    ("fit-boxes-id", lambda e: ["moisture", "fit", S(e["registered"]), "--mask", S(e["mask"]),
                                "--boxes", S(_boxes(e, "b2", {"boxes": [{"id": "x", "moisture_pct": 1}]})),
                                "--out", "m.json"], "'id'"),
    ("fit-boxes-no-moisture", lambda e: ["moisture", "fit", S(e["registered"]), "--mask", S(e["mask"]),
                                         "--boxes", S(_boxes(e, "b3", {"boxes": [{"id": 1}]})), "--out", "m.json"],
     "moisture_pct"),
    ("fit-boxes-moisture-text", lambda e: ["moisture", "fit", S(e["registered"]), "--mask", S(e["mask"]), "--boxes",
                                           S(_boxes(e, "b4", {"boxes": [{"id": 1, "moisture_pct": "wet"}]})),
                                           "--out", "m.json"], "moisture_pct"),
    ("fit-boxes-no-id", lambda e: ["moisture", "fit", S(e["registered"]), "--mask", S(e["mask"]), "--boxes",
                                   S(_boxes(e, "b5", {"boxes": [{"moisture_pct": 3}]})), "--out", "m.json"], "'id'"),
    ("fit-boxes-repeat", lambda e: ["moisture", "fit", S(e["registered"]), "--mask", S(e["mask"]), "--boxes",
                                    S(_boxes(e, "b6", {"boxes": [{"id": 1, "moisture_pct": 3}] * 2})),
                                    "--out", "m.json"], "repeat"),
    ("fit-dry-nan", lambda e: ["moisture", "fit", S(e["registered"]), "--mask", S(e["mask"]), "--boxes", S(e["boxes"]),
                               "--out", "m.json", "--dry-max-pct", "nan"], "--dry-max-pct"),
    ("fit-band-pair-nan", lambda e: ["moisture", "fit", S(e["registered"]), "--mask", S(e["mask"]),
                                     "--boxes", S(e["boxes"]), "--out", "m.json", "--band-pair", "nan", "1119"],
     "--band-pair"),
    # moisture predict
    ("predict-missing-model", lambda e: ["moisture", "predict", S(e["registered"]), "--model", S(e["root"] / "m.json"),
                                         "--out", "o"], "m.json"),
    ("predict-model-garbage", lambda e: ["moisture", "predict", S(e["registered"]), "--model", S(e["garbage"]),
                                         "--out", "o"], "garbage.txt"),
    ("predict-soil", lambda e: ["moisture", "predict", S(e["registered"]), "--model", S(e["moisture_model"]),
                                "--out", "o", "--soil", "clay"], "clay"),
    ("predict-cube-missing", lambda e: ["moisture", "predict", S(e["root"] / "x.npz"), "--model",
                                        S(e["moisture_model"]), "--out", "o"], "x.npz"),
    # demo
    ("demo-preset", lambda e: ["demo", "--out", S(e["root"] / "demo"), "--preset", "x"], "--preset"),
    ("demo-seed", lambda e: ["demo", "--out", S(e["root"] / "demo"), "--seed", "-1"], "--seed"),
    ("demo-device", lambda e: ["demo", "--out", S(e["root"] / "demo"), "--device", "tpu", "--preset", "tiny"],
     "--device"),
    # fit-distributed
    ("fit-d-missing", lambda e: ["fit-distributed", S(e["root"] / "none.zarr"), "--out", "m.npz"], "none.zarr"),
    ("fit-d-workers", lambda e: ["fit-distributed", S(e["swir_store"]), "--out", "m.npz", "--workers", "0"],
     "--workers"),
    ("fit-d-tile", lambda e: ["fit-distributed", S(e["swir_store"]), "--out", "m.npz", "--tile-rows", "0"],
     "--tile-rows"),
    ("fit-d-split", lambda e: ["fit-distributed", S(e["swir_store"]), "--out", "m.npz", "--split", "x"], "--split"),
    ("fit-d-both", lambda e: ["fit-distributed", S(e["swir_store"]), "--out", "m.npz", "--workers", "1",
                              "--scheduler", "tcp://127.0.0.1:1"], "not workers and scheduler"),
    ("fit-d-threads", lambda e: ["fit-distributed", S(e["swir_store"]), "--out", "m.npz", "--threads", "0"],
     "--threads"),
    ("fit-d-threads-workers", lambda e: ["fit-distributed", S(e["swir_store"]), "--out", "m.npz", "--threads", "1",
                                         "--workers", "1"], "not workers and threads"),
    # calibrate-distributed
    ("cal-d-missing-model", lambda e: ["calibrate-distributed", S(e["root"] / "none.npz"), S(e["swir_store"]),
                                       "--out", S(e["root"] / "d1")], "none.npz"),
    ("cal-d-missing-store", lambda e: ["calibrate-distributed", S(e["swir_model"]), S(e["root"] / "none.zarr"),
                                       "--out", S(e["root"] / "d2")], "none.zarr"),
    ("cal-d-other-camera", lambda e: ["calibrate-distributed", S(e["swir_model"]), S(e["vnir_store"]),
                                      "--out", S(e["root"] / "d3")], "does not fit"),
    ("cal-d-chunk", lambda e: ["calibrate-distributed", S(e["swir_model"]), S(e["swir_store"]),
                               "--out", S(e["root"] / "d4"), "--chunk", "0"], "--chunk"),
    ("cal-d-dark-scaling", lambda e: ["calibrate-distributed", S(e["swir_model"]), S(e["swir_store"]),
                                      "--out", S(e["root"] / "d5"), "--dark-scaling", "x"], "--dark-scaling"),
    ("cal-d-threads", lambda e: ["calibrate-distributed", S(e["swir_model"]), S(e["swir_store"]),
                                 "--out", S(e["root"] / "d6"), "--threads", "0"], "--threads"),
    ("cal-d-threads-scheduler", lambda e: ["calibrate-distributed", S(e["swir_model"]), S(e["swir_store"]),
                                           "--out", S(e["root"] / "d7"), "--threads", "2",
                                           "--scheduler", "tcp://127.0.0.1:1"], "not threads and scheduler"),
]
# fmt: on


def _one_line(code: int, err: str, needle: str) -> str:
    assert "Traceback" not in err, err
    assert code == EXIT_USER_ERROR, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("hyperdrive: error: "), lines[0]
    assert needle in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize(("argv", "needle"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_and_exit_2(
    env: Env,
    argv: Callable[[Env], list[str]],
    needle: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(env["root"])  # relative outputs ("o", "m.json") land in the fixture folder
    code = run(argv(env))
    _one_line(code, capsys.readouterr().err, needle)


def test_every_command_has_a_case(env: Env) -> None:
    from hyperdrive.cli import _register_commands, app

    _register_commands()
    commands = {c.name for c in app.registered_commands}
    for group in app.registered_groups:
        assert group.typer_instance is not None
        commands |= {f"{group.name} {c.name}" for c in group.typer_instance.registered_commands}
    covered = set()
    for _, argv, _ in CASES:
        words = argv(env)
        covered |= {words[0], " ".join(words[:2])}
    assert len(commands) >= 14
    assert commands <= covered, commands - covered


def _process(argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    src = Path(__file__).resolve().parents[1] / "src"
    environ = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    environ["HYPERDRIVE_NO_PROGRESS"] = "1"
    return subprocess.run(
        [sys.executable, "-m", "hyperdrive", *argv], cwd=cwd, env=environ, capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    ("case", "extra"),
    [("train-seed-negative", []), ("calibrate-skew-nan", []), ("cal-d-other-camera", ["--workers", "1"])],
)
def test_bad_input_in_a_real_process(env: Env, case: str, extra: list[str]) -> None:
    """Nothing else reaches stderr: no Dask worker report, no warning, no traceback."""
    argv, needle = next((c[1], c[2]) for c in CASES if c[0] == case)
    result = _process([*argv(env), *extra], env["root"])
    _one_line(result.returncode, result.stderr, needle)


@pytest.mark.extra("dask")
def test_damaged_store_on_dask_workers_is_one_line_and_leaves_nothing(env: Env) -> None:
    """A chunk that fails to decode on a worker: one line (no worker report), no partial output; a retry works."""
    import shutil

    damaged = env["root"] / "damaged.zarr"
    if not damaged.exists():
        shutil.copytree(env["swir_store"], damaged)
        chunk = sorted(p for p in (damaged / "camera_counts" / "c").rglob("*") if p.is_file())[-1]
        chunk.write_bytes(b"not zstd")
    out = env["root"] / "d_damaged"
    result = _process(["calibrate-distributed", str(env["swir_model"]), str(damaged), "--out", str(out),
                       "--workers", "1", "--chunk", "16"], env["root"])  # fmt: skip
    _one_line(result.returncode, result.stderr, "damaged.zarr: cannot read frames")
    assert list(out.iterdir()) == []
    code = run(["calibrate-distributed", str(env["swir_model"]), str(env["swir_store"]), "--out", str(out)])
    assert code == 0
    assert [p.name for p in out.iterdir()] == ["swir.reflectance.zarr"]
    result = _process(["fit-distributed", str(damaged), "--out", str(out / "m.npz"), "--workers", "1"], env["root"])
    _one_line(result.returncode, result.stderr, "damaged.zarr: cannot read pixels")


def test_missing_rgb_folder_was_exit_0(env: Env, capsys: pytest.CaptureFixture[str]) -> None:
    """An --rgb folder holding none of the run's frames is refused before any work (was: exit 0, no RGB)."""
    empty = env["root"] / "empty_rgb"
    empty.mkdir(exist_ok=True)
    out = env["root"] / "o_empty_rgb"
    code = run(["register", str(env["run"]), "--out", str(out), "--binning", "8", "--rgb", str(empty)])
    _one_line(code, capsys.readouterr().err, "no <frame>.jpg")
    assert not out.exists()
    code = run(
        ["register", str(env["run"]), "--out", str(out), "--binning", "8", "--rgb", str(env["drive"] / "RGB_RAW")]
    )
    assert code == 0, capsys.readouterr().err
    assert next((out / "REGISTERED").glob("*_rgb.png"))


def test_calibrate_cube_reads_what_demosaic_writes(env: Env, capsys: pytest.CaptureFixture[str]) -> None:
    """--cube takes the .npz (CubeRecord) and ENVI .hdr of `hyperdrive demosaic` as well as a .npy."""
    from hyperdrive.io.envi import save_cube_envi
    from hyperdrive.io.npzio import load_cube_npz

    record = load_cube_npz(env["counts_npz"])
    hdr = save_cube_envi(env["root"] / "counts_envi.hdr", record)
    np.save(env["root"] / "counts.npy", record.cube)
    results = {}
    for cube in (env["counts_npz"], hdr, env["root"] / "counts.npy"):
        out = env["root"] / f"o_cube_{cube.suffix[1:]}"
        argv = ["calibrate", "--cube", str(cube), "--spectrum", str(env["spectrum"]), "--swir-model"]
        code = run([*argv, str(env["swir_model"]), "--out", str(out)])
        assert code == 0, capsys.readouterr().err
        results[cube.suffix] = load_cube_npz(next((out / "SWIR_REFLECTANCE").glob("*.npz"))).cube
    np.testing.assert_array_equal(results[".npz"], results[".npy"])
    np.testing.assert_array_equal(results[".hdr"], results[".npy"])


def test_train_mlp_summary_prints_training_rows(env: Env, capsys: pytest.CaptureFixture[str]) -> None:
    code = run(["train", str(env["swir_store"]), "--method", "mlp", "--out", str(env["root"] / "mlp.npz")])
    out = capsys.readouterr().out
    assert code == 0
    assert "? training rows" not in out
    from hyperdrive.calibration.models import load_white_model

    rows = load_white_model(env["root"] / "mlp.npz").metrics["n_train_rows"]
    assert rows > 0
    assert f"{rows} training rows" in out


def test_multi_line_library_message_prints_as_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    from hyperdrive.cli import _register_commands, app
    from hyperdrive.errors import FileFormatError

    _register_commands()

    @app.command("raise-multiline-for-test", hidden=True)
    def _raise() -> None:
        raise FileFormatError("x.zarr: cannot open\n  (zarr says:\n  no group found)")

    try:
        code = run(["raise-multiline-for-test"])
    finally:
        app.registered_commands = [c for c in app.registered_commands if c.name != "raise-multiline-for-test"]
    line = _one_line(code, capsys.readouterr().err, "x.zarr")
    assert line == "hyperdrive: error: x.zarr: cannot open (zarr says: no group found)"
