"""Tests of hyperdrive.pipeline.batch.run: the `calibrate` engine on datasets, bags and single cubes."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.io.envi import load_cube_envi
from hyperdrive.io.messages import cube_message, spectrum_message
from hyperdrive.io.npzio import load_cube_npz
from hyperdrive.io.rosbag import BagWriter
from hyperdrive.pipeline.batch.run import MANIFEST_NAME, calibrate_run, detect_source
from hyperdrive.sensors.camera import load_camera

SHAPES = {"vnir": (4, 5, 24), "swir": (3, 3, 9)}
SATURATION = {"vnir": 1023.0, "swir": 8191.0}
T0 = 1_690_000_000_000_000_000
REFL_ATOL = 1e-4


class FakeModel:
    """White = dark + (mean spectrum / 40000) · gain(band): known, so reflectance is recoverable exactly."""

    def __init__(self, camera):
        cam = load_camera(camera)
        self.cube_shape = SHAPES[camera]
        self.preprocessing = SimpleNamespace(
            camera=camera,
            spectrometer="vis-nir" if camera == "vnir" else "nir",
            band_wavelength_nm=cam.wavelength_nm,
            n_pixels=256 if camera == "vnir" else 128,
            camera_saturation_count=SATURATION[camera],
            camera_base_integration_time_ms=1.0,
            spectrometer_base_integration_time_ms=0.5 if camera == "vnir" else 50.0,
            camera_dark_norm=np.full(SHAPES[camera], 0.01, np.float32),
        )
        self.calls = 0

    def predict(self, counts, t_ms):
        self.calls += 1
        gain = np.linspace(0.5, 0.9, self.cube_shape[2], dtype=np.float32)
        level = np.float32(np.mean(counts) / 40000.0 * (0.5 / t_ms if self.cube_shape[2] == 24 else 50.0 / t_ms))
        return self.preprocessing.camera_dark_norm + level * gain

    def to_arrays(self):
        return {"dark": self.preprocessing.camera_dark_norm}


def reference_reflectance(
    raw,
    dark,
    white,
    *,
    saturation_count,
    integration_time_ms,
    base_integration_time_ms,
    return_mask=False,
    dark_scaling="paper",
):
    """Eq. 11 written out plainly (independent of the library); ``fixed``: the dark does not scale."""
    scale = base_integration_time_ms / integration_time_ms
    num = (raw / saturation_count - dark / saturation_count) * scale
    den = white - (scale if dark_scaling == "paper" else 1.0) * dark / saturation_count
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(den > 0, num / den, np.nan).astype(np.float32)
    mask = np.where(raw >= saturation_count, 1, 0).astype(np.uint8) | np.where(den > 0, 0, 2).astype(np.uint8)
    out[mask > 0] = np.nan
    return (out, mask) if return_mask else out


def _raw_for(model, refl, spectrum, t_spec, t_cam=1.0):
    """Counts that reflectance ``refl`` produces under the fake model's white at camera time ``t_cam``."""
    d = model.preprocessing.camera_saturation_count
    dark = model.preprocessing.camera_dark_norm
    white = model.predict(spectrum, t_spec)
    model.calls -= 1
    base = model.preprocessing.camera_base_integration_time_ms
    ts = base / t_cam
    return ((refl * (white - ts * dark) / ts + dark) * d).astype(np.float32)  # inverse of eq. 11 ("paper")


def _dataset(tmp_path, rng, models, *, n=4):
    root = tmp_path / "drive"
    truth = {}
    for folder in ("VNIR_RAW", "SWIR_RAW", "SOLAR_SPECTRA", "METADATA"):
        (root / folder).mkdir(parents=True)
    for i in range(n):
        name = f"bagA_{i}"
        spectra = rng.uniform(20000, 40000, 384).astype(np.float32)
        meta = {
            "timestamp_ns": T0 + i * 10**9,
            "spectrometer_timestamp_ns": T0 + i * 10**9 + 1000,
            "vnir_integration_time_ms": 0.5,
            "swir_integration_time_ms": 1.0,
            "vis_nir_integration_time_ms": 0.5,
            "nir_integration_time_ms": 50.0,
            "vnir_shape": list(SHAPES["vnir"]),
            "swir_shape": list(SHAPES["swir"]),
        }
        for cam, sl, t_spec in (("vnir", slice(0, 256), 0.5), ("swir", slice(256, 384), 50.0)):
            refl = rng.uniform(0.05, 0.95, SHAPES[cam]).astype(np.float32)
            truth[(name, cam)] = refl
            t_cam = meta[f"{cam}_integration_time_ms"]
            raw = _raw_for(models[cam], refl, spectra[sl].astype(np.float64), t_spec, t_cam)
            np.save(root / f"{cam.upper()}_RAW" / f"{name}.npy", raw.reshape(-1))  # flat, as published
        np.save(root / "SOLAR_SPECTRA" / f"{name}.npy", spectra)
        (root / "METADATA" / f"{name}.json").write_text(json.dumps(meta))
    return root, truth


@pytest.fixture
def models():
    return {"vnir": FakeModel("vnir"), "swir": FakeModel("swir")}


def _run(path, out, models, **kw):
    return calibrate_run(
        path,
        out_dir=out,
        vnir_model=models["vnir"],
        swir_model=models["swir"],
        reflectance_fn=reference_reflectance,
        **kw,
    )


def test_dataset_run_recovers_reflectance_and_reports_bad_frames(tmp_path, rng, models):
    root, truth = _dataset(tmp_path, rng, models)
    bad = np.load(root / "SOLAR_SPECTRA" / "bagA_1.npy")
    bad[5] = np.nan
    np.save(root / "SOLAR_SPECTRA" / "bagA_1.npy", bad)  # NaN spectrum: both cameras of frame 1 fail
    np.save(root / "VNIR_RAW" / "bagA_2.npy", np.zeros((4, 5, 25), np.float32))  # 25 bands
    meta = json.loads((root / "METADATA" / "bagA_3.json").read_text())
    meta["spectrometer_timestamp_ns"] = meta["timestamp_ns"] + 5 * 10**9
    (root / "METADATA" / "bagA_3.json").write_text(json.dumps(meta))  # 5 s skew: dropped
    out = tmp_path / "out"
    summary = _run(root, out, models)
    assert (summary.done, summary.failed, summary.dropped, summary.skipped) == (3, 3, 2, 0)
    for name, cam in [("bagA_0", "vnir"), ("bagA_0", "swir"), ("bagA_2", "swir")]:
        rec = load_cube_npz(out / f"{cam.upper()}_REFLECTANCE" / f"{name}.npz")
        np.testing.assert_allclose(rec.cube, truth[(name, cam)], atol=REFL_ATOL)
        assert rec.units == "reflectance"
        assert rec.metadata["frame"] == name
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    frames = manifest["frames"]
    assert frames["bagA_0"]["cameras"]["vnir"]["status"] == "done"
    assert frames["bagA_0"]["cameras"]["vnir"]["skew_s"] == pytest.approx(1e-6)
    assert frames["bagA_0"]["cameras"]["vnir"]["camera_integration_time_ms"] == 0.5
    assert "NaN" in frames["bagA_1"]["cameras"]["vnir"]["error"]
    assert "bagA_1" in frames["bagA_1"]["cameras"]["swir"]["error"]
    err = frames["bagA_2"]["cameras"]["vnir"]["error"]
    assert "bagA_2.npy" in err
    assert "25 bands" in err
    assert frames["bagA_3"]["cameras"]["swir"]["status"] == "dropped"
    assert manifest["summary"]["done"] == 3
    assert str(summary).startswith("8 camera frames: 3 done")


def test_rerun_skips_verified_and_redoes_tampered(tmp_path, rng, models):
    root, _ = _dataset(tmp_path, rng, models, n=2)
    out = tmp_path / "out"
    first = _run(root, out, models)
    assert first.done == 4
    second = _run(root, out, models)
    assert (second.done, second.skipped) == (0, 4)
    target = out / "SWIR_REFLECTANCE" / "bagA_1.npz"
    data = bytearray(target.read_bytes())
    data[200] ^= 0xFF
    target.write_bytes(bytes(data))
    third = _run(root, out, models)
    assert (third.done, third.skipped) == (1, 3)
    # different options → different config: everything redone
    fourth = _run(root, out, models, max_skew_s=2.0)
    assert fourth.done == 4
    assert not list(out.rglob(".*.npz"))  # no temporary files left behind


def test_white_reused_while_spectrum_unchanged(tmp_path, rng, models):
    root, _ = _dataset(tmp_path, rng, models, n=3)
    same = np.load(root / "SOLAR_SPECTRA" / "bagA_0.npy")
    for i in (1, 2):
        np.save(root / "SOLAR_SPECTRA" / f"bagA_{i}.npy", same.astype(np.float64) * (1 + 1e-8 * i))
    summary = _run(root, tmp_path / "out", models, spectrum_tolerance=1e-6)
    assert summary.done == 6
    assert summary.whites_predicted == 2  # one per camera
    summary = _run(root, tmp_path / "out2", models, spectrum_tolerance=0.0)
    assert summary.whites_predicted == 6


def test_envi_output(tmp_path, rng, models):
    root, truth = _dataset(tmp_path, rng, models, n=1)
    out = tmp_path / "out"
    assert _run(root, out, models, format="envi").done == 2
    rec = load_cube_envi(out / "VNIR_REFLECTANCE" / "bagA_0.hdr")
    np.testing.assert_allclose(rec.cube, truth[("bagA_0", "vnir")], atol=REFL_ATOL)
    np.testing.assert_allclose(rec.wavelength_nm, load_camera("vnir").wavelength_nm)
    assert rec.mask is not None


def test_rerun_in_another_format_leaves_one_cube_per_frame(tmp_path, rng, models):
    root, truth = _dataset(tmp_path, rng, models, n=1)
    out = tmp_path / "out"
    assert _run(root, out, models).done == 2
    npz = out / "VNIR_REFLECTANCE" / "bagA_0.npz"
    assert npz.is_file()
    unrelated = out / "VNIR_REFLECTANCE" / "notes.txt"  # not a name a writer uses: kept
    unrelated.write_text("mine")
    summary = _run(root, out, models, format="envi")
    assert summary.done == 2
    assert not npz.exists()
    assert not (out / "SWIR_REFLECTANCE" / "bagA_0.npz").exists()
    assert unrelated.read_text() == "mine"
    assert any("removed 2 cube files an earlier run wrote in another format" in w for w in summary.warnings)
    np.testing.assert_allclose(
        load_cube_envi(out / "VNIR_REFLECTANCE" / "bagA_0.hdr").cube, truth[("bagA_0", "vnir")], atol=REFL_ATOL
    )
    summary = _run(root, out, models, format="zarr")
    assert (out / "VNIR_REFLECTANCE" / "bagA_0.zarr").is_dir()
    assert not (out / "VNIR_REFLECTANCE" / "bagA_0.hdr").exists()
    assert not (out / "VNIR_REFLECTANCE" / "bagA_0.img").exists()
    again = _run(root, out, models, format="zarr")  # same format: every frame verified and skipped
    assert again.skipped == 2
    assert not any("another format" in w for w in again.warnings)
    assert (out / "VNIR_REFLECTANCE" / "bagA_0.zarr").is_dir()


def test_an_earlier_format_that_cannot_be_removed_is_reported_and_left(tmp_path, rng, models, monkeypatch):
    root, _ = _dataset(tmp_path, rng, models, n=1)
    out = tmp_path / "out"
    _run(root, out, models)
    npz = out / "VNIR_REFLECTANCE" / "bagA_0.npz"
    real_unlink = Path.unlink

    def refuse(self, *a, **kw):
        if self == npz:
            raise PermissionError(13, "Permission denied")
        return real_unlink(self, *a, **kw)

    monkeypatch.setattr(Path, "unlink", refuse)
    summary = _run(root, out, models, format="npy")
    assert summary.done == 2
    assert npz.is_file()
    assert any(str(npz) in w and "could not be removed (Permission denied)" in w for w in summary.warnings)
    assert any("removed 1 cube files" in w for w in summary.warnings)  # the SWIR one


def test_bag_run_pairs_and_records_assumption(tmp_path, rng, models):
    path = tmp_path / "drive.bag"
    truth = []
    with BagWriter(path, format="ros1") as w:
        for i in range(3):
            t = T0 + i * 100_000_000
            spec = rng.uniform(20000, 40000, 256)
            w.write(
                "/ibsen_vnir/spectral_data",
                spectrum_message(
                    spec,
                    timestamp_ns=t + 5,
                    wavelength_nm=np.linspace(500, 1100, 256),
                    integration_time_ms=0.5,
                    flavour="ros1",
                ),
                t + 5,
            )
            refl = rng.uniform(0.1, 0.9, SHAPES["vnir"]).astype(np.float32)
            raw = _raw_for(models["vnir"], refl, spec.astype(np.float32).astype(np.float64), 0.5)
            w.write(
                "/ximea/cube_data",
                cube_message(raw, timestamp_ns=t, wavelength_nm=load_camera("vnir").wavelength_nm, flavour="ros1"),
                t,
            )
            truth.append(refl)
        # a cube 10 s after the last spectrum: dropped
        w.write(
            "/ximea/cube_data",
            cube_message(raw, timestamp_ns=T0 + 10**10, wavelength_nm=[], flavour="ros1"),
            T0 + 10**10,
        )
    out = tmp_path / "out"
    summary = calibrate_run(path, out_dir=out, vnir_model=models["vnir"], reflectance_fn=reference_reflectance)
    assert (summary.done, summary.dropped) == (3, 1)
    for i, refl in enumerate(truth):
        rec = load_cube_npz(out / "VNIR_REFLECTANCE" / f"drive_{i:04d}.npz")
        np.testing.assert_allclose(rec.cube, refl, atol=REFL_ATOL)
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert any("vnir camera integration time not recorded: model base 1.0 ms" in a for a in manifest["assumptions"])
    assert manifest["frames"]["drive_0000"]["cameras"]["vnir"]["skew_s"] == pytest.approx(5e-9)


def test_single_cube_and_spectrum(tmp_path, rng, models):
    spec = rng.uniform(20000, 40000, 384)
    refl = rng.uniform(0.1, 0.9, SHAPES["swir"]).astype(np.float32)
    raw = _raw_for(models["swir"], refl, spec[256:], 50.0)
    np.save(tmp_path / "cube.npy", raw.reshape(-1))
    np.save(tmp_path / "spec.npy", spec)
    out = tmp_path / "out"
    summary = calibrate_run(
        None,
        out_dir=out,
        swir_model=models["swir"],
        cube=tmp_path / "cube.npy",
        spectrum=tmp_path / "spec.npy",
        reflectance_fn=reference_reflectance,
    )
    assert summary.done == 1
    np.testing.assert_allclose(load_cube_npz(out / "SWIR_REFLECTANCE" / "cube.npz").cube, refl, atol=REFL_ATOL)


def test_missing_model_for_camera_fails_frames(tmp_path, rng, models):
    root, _ = _dataset(tmp_path, rng, models, n=1)
    summary = calibrate_run(
        root, out_dir=tmp_path / "o", vnir_model=models["vnir"], reflectance_fn=reference_reflectance
    )
    assert (summary.done, summary.failed) == (1, 1)
    assert "no --swir-model" in summary.warnings[0]


def test_errors(tmp_path, models):
    with pytest.raises(ConfigurationError, match="no white model"):
        calibrate_run(tmp_path, out_dir=tmp_path / "o")
    with pytest.raises(ConfigurationError, match="unknown output format 'tiff'"):
        calibrate_run(tmp_path, out_dir=tmp_path / "o", vnir_model=models["vnir"], format="tiff")
    with pytest.raises(InputError, match="not a dataset folder"):
        detect_source(tmp_path)
    with pytest.raises(ConfigurationError, match="needs both --cube"):
        detect_source(None, cube="x.npy")
    with pytest.raises(ConfigurationError, match="no input"):
        detect_source(None)
    with pytest.raises(InputError, match="spectrum_tolerance"):
        calibrate_run(tmp_path, out_dir=tmp_path / "o", vnir_model=models["vnir"], spectrum_tolerance=-1)


_HAVE_E2E = all(
    importlib.util.find_spec(m) is not None
    for m in (
        "hyperdrive.simulation.drive",
        "hyperdrive.simulation.campaign",
        "hyperdrive.calibration.models",
        "hyperdrive.calibration.reflectance",
    )
)
#: end-to-end accuracy on the tiny preset (60-sample campaign, MLR): |median recovered − median true|
#: per band, averaged over bands / worst band [reflectance]; measured 0.02–0.06 / ≤ 0.11
E2E_MEAN_ATOL = 0.08
E2E_MAX_ATOL = 0.15
TARGETS = ("spectralon", "checker_grey_1", "checker_grey_3", "checker_grey_6")


#: SWIR at the paper's signal level (simulator 2.0: ~5 % of full scale at 1 ms, a dark that is 84 % stable
#: bias) needs each frame's own dark: calibrate_run subtracts the model's dark at the frame's exposure and
#: METADATA temperature (hyperdrive.calibration.dark), which eq. 11 with the campaign's minimum cannot do at 4 ms.


@pytest.fixture(scope="module")
def e2e_errors(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str, str], np.ndarray]:
    """|median recovered − median true| per band, by (frame, camera, target), of a tiny campaign + drive run."""
    from hyperdrive.calibration.models import train_white_model
    from hyperdrive.simulation.campaign import simulate_campaign
    from hyperdrive.simulation.drive import simulate_drive

    tmp_path = tmp_path_factory.mktemp("e2e")
    model_paths = {}
    for cam in ("vnir", "swir"):
        simulate_campaign(tmp_path / f"{cam}.zarr", camera=cam, preset="tiny", seed=1, show_progress=False)
        model = train_white_model(tmp_path / f"{cam}.zarr", "mlr", show_progress=False, seed=0)
        model_paths[cam] = model.save(tmp_path / f"{cam}_mlr.npz")
    drive = simulate_drive(tmp_path / "drive", frames=2, preset="tiny", seed=3, show_progress=False)
    out = tmp_path / "out"
    summary = calibrate_run(
        drive, out_dir=out, vnir_model=model_paths["vnir"], swir_model=model_paths["swir"], show_progress=False
    )
    assert (summary.done, summary.failed, summary.dropped) == (4, 0, 0)
    ids = {v: int(k) for k, v in json.loads((drive / "TRUTH" / "materials.json").read_text()).items()}
    errors = {}
    for frame in ("sim_drive_0000", "sim_drive_0001"):
        for cam in ("vnir", "swir"):
            refl = load_cube_npz(out / f"{cam.upper()}_REFLECTANCE" / f"{frame}.npz").cube
            truth = np.load(drive / "TRUTH" / f"{frame}_{cam}_reflectance.npy")
            labels = np.load(drive / "TRUTH" / f"{frame}_{cam}_labels.npy")
            shadow = np.load(drive / "TRUTH" / f"{frame}_{cam}_shadow.npy")
            for target in TARGETS:
                sel = (labels == ids[target]) & ~shadow
                if sel.sum() < 5:
                    continue
                errors[frame, cam, target] = np.abs(np.nanmedian(refl[sel], axis=0) - np.nanmedian(truth[sel], axis=0))
    return errors


def _check_e2e(errors: dict[tuple[str, str, str], np.ndarray], camera: str) -> None:
    checked = 0
    for (frame, cam, target), err in errors.items():
        if cam != camera:
            continue
        assert err.mean() <= E2E_MEAN_ATOL, (frame, cam, target, err)
        assert err.max() <= E2E_MAX_ATOL, (frame, cam, target, err)
        checked += 1
    assert checked >= 6


@pytest.mark.extra("sim")
@pytest.mark.slow
@pytest.mark.skipif(not _HAVE_E2E, reason="needs hyperdrive.simulation.drive/campaign and hyperdrive.calibration")
def test_end_to_end_simulated_drive_recovers_targets(e2e_errors: dict[tuple[str, str, str], np.ndarray]) -> None:
    _check_e2e(e2e_errors, "vnir")


@pytest.mark.extra("sim")
@pytest.mark.slow
@pytest.mark.skipif(not _HAVE_E2E, reason="needs hyperdrive.simulation.drive/campaign and hyperdrive.calibration")
def test_end_to_end_simulated_drive_recovers_swir_targets(e2e_errors: dict[tuple[str, str, str], np.ndarray]) -> None:
    _check_e2e(e2e_errors, "swir")


def test_default_reflectance_matches_reference(tmp_path, rng, models):
    root, truth = _dataset(tmp_path, rng, models, n=1)
    out = tmp_path / "out"
    summary = calibrate_run(root, out_dir=out, vnir_model=models["vnir"], swir_model=models["swir"])
    assert summary.done == 2
    rec = load_cube_npz(out / "SWIR_REFLECTANCE" / "bagA_0.npz")
    np.testing.assert_allclose(rec.cube, truth[("bagA_0", "swir")], atol=REFL_ATOL)


def test_dark_scaling_option_reaches_the_equation_and_manifest(tmp_path, rng, models):
    root, truth = _dataset(tmp_path, rng, models, n=1)
    runs = {}
    for option in ("paper", "fixed"):
        out = tmp_path / option
        calibrate_run(root, out_dir=out, vnir_model=models["vnir"], swir_model=models["swir"], dark_scaling=option)
        runs[option] = load_cube_npz(out / "VNIR_REFLECTANCE" / "bagA_0.npz").cube
        assert json.loads((out / MANIFEST_NAME).read_text())["config"]["dark_scaling"] == option
        expected = _run(root, tmp_path / f"ref-{option}", models, dark_scaling=option)
        assert expected.done == 2
        np.testing.assert_allclose(
            runs[option], load_cube_npz(tmp_path / f"ref-{option}" / "VNIR_REFLECTANCE" / "bagA_0.npz").cube, atol=1e-5
        )
    np.testing.assert_allclose(runs["paper"], truth[("bagA_0", "vnir")], atol=REFL_ATOL)
    assert np.max(np.abs(runs["fixed"] - runs["paper"])) > 1e-4  # exposure ≠ base: the dark term differs
    with pytest.raises(InputError, match="dark_scaling must be one of"):
        calibrate_run(root, out_dir=tmp_path / "x", vnir_model=models["vnir"], dark_scaling="linear")


def test_cli_calibrate_errors(tmp_path, capsys):
    from hyperdrive.cli import run

    assert run(["calibrate", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "no white model" in capsys.readouterr().err
    assert run(["calibrate", "--cube", str(tmp_path / "x.npy"), "--vnir-model", str(tmp_path / "m.npz")]) == 2
    assert "m.npz" in capsys.readouterr().err


def _camera_bag(path, rng, models, *, fmt="ros1", n=2):
    """A bag with VNIR and SWIR cubes on the robot's topics and their spectra; returns the stamps."""
    flavour = "ros1" if fmt == "ros1" else "ros2"
    stamps = {"vnir": [], "swir": []}
    with BagWriter(path, format=fmt) as w:
        for i in range(n):
            t = T0 + i * 100_000_000
            for cam, topic, n_px, t_spec in (
                ("vnir", "/ibsen_vnir/spectral_data", 256, 0.5),
                ("swir", "/ibsen_nir/spectral_data", 128, 50.0),
            ):
                spec = rng.uniform(20000, 40000, n_px)
                msg = spectrum_message(
                    spec, timestamp_ns=t + 7, wavelength_nm=[], integration_time_ms=t_spec, flavour=flavour
                )
                w.write(topic, msg, t + 7)
                refl = rng.uniform(0.1, 0.9, SHAPES[cam]).astype(np.float32)
                raw = _raw_for(models[cam], refl, spec.astype(np.float32).astype(np.float64), t_spec)
                wl = load_camera(cam).wavelength_nm
                t_cam = t + (0 if cam == "vnir" else 3_000)
                cube_topic = "/ximea/cube_data" if cam == "vnir" else "/imec/data_cube"
                w.write(cube_topic, cube_message(raw, timestamp_ns=t_cam, wavelength_nm=wl, flavour=flavour), t_cam)
                stamps[cam].append(t_cam)
    return stamps


@pytest.mark.parametrize(("bag_format", "suffix"), [("ros1", ".bag"), ("rosbag2", "")])
def test_bag_out_round_trip(tmp_path, rng, models, bag_format, suffix):
    from hyperdrive.io.rosbag import BagReader

    stamps = _camera_bag(tmp_path / "in.bag", rng, models)
    out, bag_out = tmp_path / "out", tmp_path / f"refl{suffix}"
    summary = _run(tmp_path / "in.bag", out, models, bag_out=bag_out, bag_format=bag_format)
    assert (summary.done, summary.bag_cubes) == (4, 4)
    assert "4 cubes written to the bag" in str(summary)
    # a rerun skips every frame but still writes all of them to the (replaced) bag
    again = _run(tmp_path / "in.bag", out, models, bag_out=bag_out, bag_format=bag_format)
    assert (again.skipped, again.bag_cubes) == (4, 4)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left behind
    with BagReader(bag_out) as bag:
        cubes = list(bag.cubes())
        assert not bag.ignored_topics
    assert len(cubes) == 4
    topics = {"vnir": "/ximea/reflectance", "swir": "/imec/reflectance"}
    seen = {"vnir": [], "swir": []}
    for c in cubes:
        assert c.camera is not None
        assert c.topic == topics[c.camera]
        i = len(seen[c.camera])
        seen[c.camera].append(c.timestamp_ns)
        rec = load_cube_npz(out / f"{c.camera.upper()}_REFLECTANCE" / f"in_{i:04d}.npz")
        np.testing.assert_array_equal(c.cube, rec.cube)  # NaN where the npz has NaN
        np.testing.assert_allclose(c.wavelength_nm, rec.wavelength_nm, rtol=1e-6)
    assert seen == stamps
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["bag_out"]["cubes"] == 4
    assert manifest["frames"]["in_0000"]["cameras"]["swir"]["source_topic"] == "/imec/data_cube"


def test_bag_out_from_dataset_and_errors(tmp_path, rng, models):
    from hyperdrive.io.rosbag import BagReader
    from hyperdrive.pipeline.batch.outputs import reflectance_topic

    root, _ = _dataset(tmp_path, rng, models, n=2)
    summary = _run(root, tmp_path / "out", models, bag_out=tmp_path / "r.bag")
    assert summary.bag_cubes == 4
    with BagReader(tmp_path / "r.bag") as bag:
        got = sorted((c.timestamp_ns, c.topic) for c in bag.cubes())
    assert got == sorted((T0 + i * 10**9, t) for i in range(2) for t in ("/ximea/reflectance", "/imec/reflectance"))
    assert reflectance_topic("vnir", "/cams/left") == "/ximea/reflectance"  # not a VNIR topic: the default
    assert reflectance_topic("vnir", "/ximea/x/y") == "/ximea/reflectance"
    with pytest.raises(ConfigurationError, match="unknown bag format 'zip'"):
        _run(root, tmp_path / "o2", models, bag_out=tmp_path / "x.bag", bag_format="zip")
    with pytest.raises(ConfigurationError, match="a single cube has none"):
        calibrate_run(
            None,
            out_dir=tmp_path / "o3",
            swir_model=models["swir"],
            cube=tmp_path / "c.npy",
            spectrum=tmp_path / "s.npy",
            bag_out=tmp_path / "y.bag",
        )


def test_published_layout_without_metadata(tmp_path, rng):
    """Flat .npy cubes of the published shapes 215×407×24 / 168×211×9, no METADATA folder."""
    shapes = {"vnir": (215, 407, 24), "swir": (168, 211, 9)}
    models = {}
    for cam, shape in shapes.items():
        m = FakeModel(cam)
        m.cube_shape = shape
        m.preprocessing.camera_dark_norm = np.full(shape, 0.01, np.float32)
        models[cam] = m
    root = tmp_path / "published"
    for folder in ("VNIR_RAW", "SWIR_RAW", "SOLAR_SPECTRA", "RGB_RAW"):
        (root / folder).mkdir(parents=True)
    truth = {}
    for i in (3, 12):
        name = f"2023-05-10-12-00-00_{i}"
        spectra = rng.uniform(20000, 40000, 384).astype(np.float32)
        for cam, sl, t_spec in (("vnir", slice(0, 256), 0.5), ("swir", slice(256, 384), 50.0)):
            refl = rng.uniform(0.05, 0.95, shapes[cam]).astype(np.float32)
            truth[(name, cam)] = refl
            raw = _raw_for(models[cam], refl, spectra[sl].astype(np.float64), t_spec)
            np.save(root / f"{cam.upper()}_RAW" / f"{name}.npy", raw.reshape(-1))
        np.save(root / "SOLAR_SPECTRA" / f"{name}.npy", spectra)
    out = tmp_path / "out"
    summary = _run(root, out, models)
    assert (summary.done, summary.failed, summary.dropped) == (4, 0, 0)
    for (name, cam), refl in truth.items():
        rec = load_cube_npz(out / f"{cam.upper()}_REFLECTANCE" / f"{name}.npz")
        assert rec.cube.shape == shapes[cam]
        np.testing.assert_allclose(rec.cube, refl, atol=REFL_ATOL)
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["frames"]["2023-05-10-12-00-00_3"]["timestamp_ns"] is None
    assert any("camera integration time not recorded" in a for a in manifest["assumptions"])
    # no timestamps: a bag cannot hold these frames; they are left out with a warning
    again = _run(root, tmp_path / "out2", models, bag_out=tmp_path / "p.bag")
    assert again.bag_cubes == 0
    assert any("no timestamp" in w for w in again.warnings)


def test_bag_imu_topic_chosen_or_refused(tmp_path, rng, models):
    """A bag with two IMU topics needs ``imu_topic``; a model without a tile correction ignores the IMU."""
    from hyperdrive.io.errors import BagError
    from hyperdrive.io.messages import imu_message

    path = tmp_path / "imu.bag"
    with BagWriter(path, format="ros1") as w:
        spec = rng.uniform(20000, 40000, 256)
        w.write(
            "/ibsen_vnir/spectral_data",
            spectrum_message(
                spec, timestamp_ns=T0 + 5, wavelength_nm=np.linspace(500, 1100, 256), integration_time_ms=0.5,
                flavour="ros1",
            ),
            T0 + 5,
        )  # fmt: skip
        refl = rng.uniform(0.1, 0.9, SHAPES["vnir"]).astype(np.float32)
        raw = _raw_for(models["vnir"], refl, spec.astype(np.float32).astype(np.float64), 0.5)
        w.write("/ximea/cube_data", cube_message(raw, timestamp_ns=T0, wavelength_nm=[], flavour="ros1"), T0)
        for topic in ("/imu/a", "/imu/b"):
            w.write(topic, imu_message(2.0, 1.0, 90.0, timestamp_ns=T0, flavour="ros1"), T0)
    with pytest.raises(BagError, match="several IMU topics"):
        calibrate_run(path, out_dir=tmp_path / "o1", vnir_model=models["vnir"], reflectance_fn=reference_reflectance)
    summary = calibrate_run(
        path, out_dir=tmp_path / "o2", vnir_model=models["vnir"], reflectance_fn=reference_reflectance,
        imu_topic="/imu/a",
    )  # fmt: skip
    assert summary.done == 1
    got = load_cube_npz(tmp_path / "o2" / "VNIR_REFLECTANCE" / "imu_0000.npz").cube
    np.testing.assert_allclose(got, refl, atol=REFL_ATOL)
