"""Cube files through every format: the registry's round trips, and the command chain
``demosaic → calibrate --cube → register → ndvi / moisture`` in each of ``CUBE_FORMATS``.

The chain runs on simulated data: raw sensor frames whose demosaic is a simulated campaign sample
(each cube pixel repeated over the 8 × 8 native pixels it bins), the sample's spectrum, and white
models trained on the tiny campaigns and spread to the full sensor grid the same way (the chain
tests the files between commands, not the models).
"""

from __future__ import annotations

import itertools
import json
import re
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.cli import EXIT_USER_ERROR, run
from hyperdrive.errors import FileFormatError
from hyperdrive.io.cubefile import CUBE_FORMATS, CUBE_SUFFIXES, load_cube_file, read_cube_record, write_cube
from hyperdrive.io.npzio import CubeRecord
from hyperdrive.sensors.camera import load_camera

FORMATS = sorted(CUBE_FORMATS)
LABELLED = sorted(name for name, fmt in CUBE_FORMATS.items() if fmt.labelled)
BINNING = 8  # of the tiny preset
RGB_SHAPE = (50, 100)  # small registration canvas (rows, cols)


def _record(rng: np.random.Generator, *, mask: bool = True) -> CubeRecord:
    cube = rng.random((5, 7, 4)).astype(np.float32)
    cube[0, 0, 0] = np.nan
    return CubeRecord(
        cube,
        np.array([500.0, 600.5, 700.25, 800.125]),
        np.array([10.0, 11.0, 12.0, 13.0]),
        units="reflectance",
        metadata={"frame": "f", "timestamp_ns": 123456789012345678, "nested": {"a": [1, 2]}},
        mask=(rng.random((5, 7, 4)) > 0.5).astype(np.uint8) if mask else None,
    )


@pytest.mark.parametrize("name", LABELLED)
@pytest.mark.parametrize("mask", [True, False])
def test_labelled_formats_round_trip_exactly(tmp_path: Path, rng: np.random.Generator, name: str, mask: bool) -> None:
    rec = _record(rng, mask=mask)
    path = tmp_path / f"cube{CUBE_FORMATS[name].suffix}"
    written = write_cube(path, rec)
    assert written[0] == path
    assert read_cube_record(path).equals(rec)
    cube, wl, units = load_cube_file(path)
    assert cube.dtype == np.float32
    assert units == "reflectance"
    np.testing.assert_array_equal(wl, rec.wavelength_nm)


def test_rewriting_a_zarr_store_replaces_it(tmp_path: Path, rng: np.random.Generator) -> None:
    first, second = _record(rng), _record(rng, mask=False)
    write_cube(tmp_path / "c.zarr", first)
    write_cube(tmp_path / "c.zarr", second)
    assert read_cube_record(tmp_path / "c.zarr").equals(second)
    assert [p.name for p in tmp_path.iterdir()] == ["c.zarr"]  # no temporary left


def test_zarr_store_is_a_labelled_xarray_dataset(tmp_path: Path, rng: np.random.Generator) -> None:
    import xarray as xr

    rec = _record(rng)
    write_cube(tmp_path / "c.zarr", rec)
    with xr.open_zarr(tmp_path / "c.zarr", consolidated=False) as ds:
        assert ds["cube"].dims == ("row", "col", "band")
        assert ds["wavelength"].attrs["units"] == "nm"
        np.testing.assert_array_equal(ds["wavelength"].values, rec.wavelength_nm)
        assert ds["cube"].attrs["units"] == "reflectance"


def test_plain_npy_keeps_the_cube_and_takes_wavelengths_from_a_camera(tmp_path: Path, rng: np.random.Generator) -> None:
    vnir, swir = load_camera("vnir"), load_camera("swir")
    cube = rng.random((3, 4, vnir.n_bands + swir.n_bands)).astype(np.float32)
    rec = CubeRecord(cube, np.arange(cube.shape[2], dtype=np.float64) + 600)
    write_cube(tmp_path / "c.npy", rec)
    data, wl, units = load_cube_file(tmp_path / "c.npy")
    np.testing.assert_array_equal(data, cube)
    assert wl is None
    assert units == "unknown"
    _, wl, _ = load_cube_file(tmp_path / "c.npy", default_camera=("vnir", "vnir+swir"))
    np.testing.assert_array_equal(wl, np.concatenate([vnir.wavelength_nm, swir.wavelength_nm]))
    with pytest.raises(FileFormatError, match=r"c\.npy: a plain \.npy cube of 33 bands carries no wavelengths"):
        read_cube_record(tmp_path / "c.npy", default_camera="vnir")


def test_unknown_suffix_lists_the_supported_ones(tmp_path: Path, rng: np.random.Generator) -> None:
    listed = ", ".join(CUBE_SUFFIXES)
    with pytest.raises(FileFormatError, match=rf"c\.tif: unsupported cube file suffix '\.tif'; use one of {listed}$"):
        write_cube(tmp_path / "c.tif", _record(rng))
    (tmp_path / "c.tif").write_bytes(b"x")
    with pytest.raises(FileFormatError, match=r"unsupported cube file suffix '\.tif'"):
        load_cube_file(tmp_path / "c.tif")


def test_damaged_zarr_store_is_a_one_line_error(tmp_path: Path, rng: np.random.Generator) -> None:
    write_cube(tmp_path / "c.zarr", _record(rng))
    (tmp_path / "c.zarr" / "zarr.json").write_text("{not json")
    with pytest.raises(FileFormatError, match=r"c\.zarr: cannot open zarr cube store"):
        load_cube_file(tmp_path / "c.zarr")
    (tmp_path / "other.zarr").mkdir()
    with pytest.raises(FileFormatError, match=r"other\.zarr: cannot open zarr cube store"):
        load_cube_file(tmp_path / "other.zarr")


# -- the command chain -------------------------------------------------------------------------------


def _spread(model_path: Path, out: Path) -> Path:
    """The model with every per-pixel array spread over the full sensor grid (BINNING × BINNING, edge padded)."""
    from hyperdrive.calibration.models import WHITE_MODELS
    from hyperdrive.calibration.models.fileformat import build_model, read_model_file

    contents = read_model_file(model_path)
    model = build_model(model_path, contents, WHITE_MODELS[contents.kind])
    rows, cols, _ = model.cube_shape
    full = load_camera(model.preprocessing.camera).cube_shape()

    def spread(a: np.ndarray) -> np.ndarray:
        if a.ndim == 2 and a.shape[1] == rows * cols * model.cube_shape[2]:  # mlr: (p, rows·cols·bands)
            a = a.reshape(a.shape[0], rows, cols, -1)
        for axis in range(a.ndim - 1):
            if a.shape[axis : axis + 2] == (rows, cols):
                up = np.repeat(np.repeat(a, BINNING, axis=axis), BINNING, axis=axis + 1)
                pad = [(0, 0)] * a.ndim
                pad[axis] = (0, full[0] - up.shape[axis])
                pad[axis + 1] = (0, full[1] - up.shape[axis + 1])
                return np.pad(up, pad, mode="edge")
        return a

    pre = {k: spread(v) for k, v in contents.pre.items()}
    params = {k: spread(v) for k, v in contents.params.items()}
    meta = json.loads(json.dumps(contents.meta))
    if meta["preprocessing"].get("camera_dark"):  # the camera dark model records its grid
        meta["preprocessing"]["camera_dark"]["shape"] = list(full)
    spread_contents = contents._replace(meta=meta, pre=pre, params=params)
    return build_model(model_path, spread_contents, WHITE_MODELS[contents.kind]).save(out)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Raw frames, spectra and full-grid white models of both cameras; homographies, an RGB frame, a box mask."""
    from conftest import missing_extra_reason

    reason = missing_extra_reason("sim")  # the inputs are simulated
    if reason is not None:
        pytest.skip(reason)
    from hyperdrive.calibration.models import train_white_model
    from hyperdrive.io.campaign import open_campaign
    from hyperdrive.io.rawframe import header_for, write_raw_frame
    from hyperdrive.simulation.campaign import simulate_campaign
    from hyperdrive.simulation.campaign_recording_writers import _raw_frame

    root = tmp_path_factory.mktemp("chain")
    e: dict[str, Path] = {"root": root}
    for cam in ("vnir", "swir"):
        store = simulate_campaign(root / f"{cam}.zarr", camera=cam, preset="tiny", seed=1, show_progress=False)
        model = train_white_model(store, "mlr", show_progress=False).save(root / f"{cam}_tiny.npz")
        e[f"{cam}_model"] = _spread(model, root / f"{cam}.npz")
        campaign = open_campaign(store)
        spectra = campaign.load_small("spectrometer_counts")
        brightest = int(np.argmax(spectra.sum(axis=1)))  # a dim sample's white is close to its dark
        _, counts = next(itertools.islice(campaign.sample_blocks(block=1), brightest, None))
        frame = _raw_frame(np.asarray(counts[0]), cam, BINNING)
        header = header_for(
            frame, integration_time_ms=float(campaign.load_small("camera_integration_time_ms")[brightest]), timestamp_ns=1_700_000_000_000_000_000,
            saturation_value=float(load_camera(cam).saturation_value),
        )  # fmt: skip
        e[f"{cam}_raw"], _ = write_raw_frame(root / f"{cam}_frame", frame, header)
        np.save(root / f"{cam}_spectrum.npy", spectra[brightest])
        e[f"{cam}_spectrum"] = root / f"{cam}_spectrum.npy"
        rows, cols, _ = load_camera(cam).cube_shape()
        h = np.diag([RGB_SHAPE[1] / cols, RGB_SHAPE[0] / rows, 1.0])  # cube (x, y) = (col, row) → canvas
        np.savetxt(root / f"{cam}_h.txt", h)
        e[f"{cam}_h"] = root / f"{cam}_h.txt"
    np.save(root / "rgb.npy", np.zeros((*RGB_SHAPE, 3), np.uint8))
    e["rgb"] = root / "rgb.npy"
    return e


def _ok(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    code = run(argv)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return captured.out


def _chain(fmt: str, e: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> dict[str, np.ndarray]:
    suffix = CUBE_FORMATS[fmt].suffix
    work = e["root"] / fmt
    reflectance = {}
    for cam in ("vnir", "swir"):
        counts = work / f"{cam}_counts{suffix}"
        _ok(["demosaic", str(e[f"{cam}_raw"]), "--camera", cam, "--out", str(counts)], capsys)
        out = work / f"{cam}_run"
        _ok(["calibrate", "--cube", str(counts), "--spectrum", str(e[f"{cam}_spectrum"]),
             f"--{cam}-model", str(e[f"{cam}_model"]), "--format", fmt, "--out", str(out)], capsys)  # fmt: skip
        manifest = json.loads((out / "manifest.json").read_text())
        [slot] = manifest["frames"].values()
        assert slot["cameras"][cam]["status"] == "done"
        reflectance[cam] = out / f"{cam.upper()}_REFLECTANCE" / f"{cam}_counts{suffix}"
        assert reflectance[cam].exists()
    registered = work / f"registered{suffix}"
    _ok(["register", str(reflectance["vnir"]), str(reflectance["swir"]), "--rgb", str(e["rgb"]),
         "--homography", str(e["vnir_h"]), "--homography", str(e["swir_h"]),
         "--format", fmt, "--out", str(work / "registered")], capsys)  # fmt: skip
    assert registered.exists()
    _ok(["ndvi", str(registered), "--out", str(work / "ndvi")], capsys)
    cube, wl, _ = load_cube_file(registered, default_camera="vnir+swir")
    rows, cols = cube.shape[:2]
    np.save(work / "mask.npy", np.repeat(1 + 3 * np.arange(rows) // rows, cols).reshape(rows, cols))
    boxes = [{"id": 1, "moisture_pct": 5.0}, {"id": 2, "moisture_pct": 20.0}, {"id": 3, "moisture_pct": 45.0}]
    (work / "boxes.json").write_text(json.dumps({"boxes": boxes}))
    _ok(["moisture", "fit", str(registered), "--mask", str(work / "mask.npy"), "--boxes", str(work / "boxes.json"),
         "--out", str(work / "moisture.json")], capsys)  # fmt: skip
    _ok(["moisture", "predict", str(registered), "--model", str(work / "moisture.json"),
         "--out", str(work / "moisture")], capsys)  # fmt: skip
    with (
        np.load(work / "ndvi" / "registered_ndvi.npz") as z,
        np.load(work / "moisture" / "registered_moisture.npz") as m,
    ):
        return {
            "registered": cube,
            "wavelength_nm": np.asarray(wl),
            "ndvi": z["ndvi"],
            "vegetation": z["vegetation"],
            "moisture_pct": m["moisture_pct"],
        }


@pytest.mark.parametrize("fmt", FORMATS)
def test_the_command_chain_runs_through_every_format(
    fmt: str, inputs: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    results = _chain(fmt, inputs, capsys)
    assert results["registered"].shape[2] == 33
    assert np.isfinite(results["ndvi"]).mean() > 0.5
    assert np.isfinite(results["moisture_pct"]).mean() > 0.5
    # every format carries the same numbers from command to command: compare with the npz chain
    reference = inputs["root"] / "npz"
    if fmt != "npz":
        if not (reference / "registered.npz").exists():
            _chain("npz", inputs, capsys)
        ref = _chain_outputs(reference)
        for key in ("registered", "wavelength_nm", "ndvi", "vegetation", "moisture_pct"):
            np.testing.assert_array_equal(results[key], ref[key], err_msg=f"{fmt}: {key}")


def _chain_outputs(work: Path) -> dict[str, np.ndarray]:
    cube, wl, _ = load_cube_file(work / "registered.npz")
    with (
        np.load(work / "ndvi" / "registered_ndvi.npz") as z,
        np.load(work / "moisture" / "registered_moisture.npz") as m,
    ):
        return {"registered": cube, "wavelength_nm": wl, "ndvi": z["ndvi"], "vegetation": z["vegetation"],
                "moisture_pct": m["moisture_pct"]}  # fmt: skip


def test_demosaic_to_an_unknown_suffix_is_one_line(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = run(["demosaic", str(inputs["swir_raw"]), "--camera", "swir", "--out", str(tmp_path / "c.tif")])
    err = capsys.readouterr().err
    assert code == EXIT_USER_ERROR
    assert err.strip() == (
        f"hyperdrive: error: {tmp_path / 'c.tif'}: unsupported cube file suffix '.tif'; use one of "
        + ", ".join(CUBE_SUFFIXES)
    )
    assert not (tmp_path / "c.tif").exists()


def _bad_cubes(folder: Path) -> dict[str, Path]:
    """Cube files every reader must refuse: unknown suffix, missing, junk of each format, a 2-D array."""
    folder.mkdir(parents=True, exist_ok=True)
    bad = {name: folder / name for name in ("c.tif", "missing.npz", "missing.zarr", "junk.npz", "junk.hdr", "junk.npy")}
    for name in ("c.tif", "junk.npz", "junk.hdr", "junk.npy"):
        bad[name].write_bytes(b"junk")
    bad["empty.zarr"] = folder / "empty.zarr"
    bad["empty.zarr"].mkdir()
    bad["flat.npy"] = folder / "flat.npy"
    np.save(bad["flat.npy"], np.ones((4, 5), np.float32))
    return bad


@pytest.mark.parametrize("command", ["calibrate", "register", "ndvi", "moisture fit", "moisture predict"])
def test_a_bad_cube_is_one_line_and_exit_2(
    command: str, inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    e = inputs
    if not (e["root"] / "npz" / "moisture.json").exists():
        _chain("npz", e, capsys)
    chain = e["root"] / "npz"
    for name, cube in _bad_cubes(tmp_path / "bad").items():
        argv = {
            "calibrate": ["calibrate", "--cube", str(cube), "--spectrum", str(e["vnir_spectrum"]),
                          "--vnir-model", str(e["vnir_model"]), "--out", str(tmp_path / "run")],
            "register": ["register", str(cube), str(cube), "--rgb", str(e["rgb"]), "--homography", str(e["vnir_h"]),
                         "--homography", str(e["swir_h"]), "--out", str(tmp_path / "registered")],
            "ndvi": ["ndvi", str(cube), "--out", str(tmp_path / "ndvi")],
            "moisture fit": ["moisture", "fit", str(cube), "--mask", str(chain / "mask.npy"),
                             "--boxes", str(chain / "boxes.json"), "--out", str(tmp_path / "m.json")],
            "moisture predict": ["moisture", "predict", str(cube), "--model", str(chain / "moisture.json"),
                                 "--out", str(tmp_path / "moisture")],
        }[command]  # fmt: skip
        code = run(argv)
        err = capsys.readouterr().err
        assert code == EXIT_USER_ERROR, (name, err)
        assert len(err.strip().splitlines()) == 1, (name, err)
        assert err.startswith("hyperdrive: error: "), (name, err)
        assert cube.name in err, (name, err)


@pytest.mark.parametrize(
    ("raw", "match"),
    [
        ("junk.npy", r"junk\.npy: not a readable \.npy array header"),
        ("flat.npy", r"raw frame has shape \(4, 5\)"),
        ("missing.raw", r"missing\.raw\.xml: no such raw-frame sidecar"),
    ],
)
def test_demosaic_of_a_bad_raw_frame_is_one_line(
    raw: str, match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = _bad_cubes(tmp_path)
    path = bad.get(raw, tmp_path / raw)
    code = run(["demosaic", str(path), "--camera", "vnir", "--out", str(tmp_path / "c.zarr")])
    err = capsys.readouterr().err
    assert code == EXIT_USER_ERROR
    assert len(err.strip().splitlines()) == 1
    assert re.search(match, err), err
    assert not (tmp_path / "c.zarr").exists()


@pytest.mark.parametrize("fmt", FORMATS)
def test_register_reads_a_calibrated_run_folder_of_every_format(
    fmt: str, inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    suffix = CUBE_FORMATS[fmt].suffix
    work = inputs["root"] / fmt
    if not (work / f"registered{suffix}").exists():
        _chain(fmt, inputs, capsys)
    run_dir = tmp_path / "run"
    for cam in ("vnir", "swir"):  # one frame "f1": the chain's reflectance cube (with its ENVI image and mask)
        source = work / f"{cam}_run" / f"{cam.upper()}_REFLECTANCE"
        target = run_dir / f"{cam.upper()}_REFLECTANCE"
        target.mkdir(parents=True)
        for p in source.iterdir():
            name = p.name.replace(f"{cam}_counts", "f1")
            (shutil.copytree if p.is_dir() else shutil.copy2)(p, target / name)
    e = inputs
    _ok(["register", str(run_dir), "--homography", str(e["vnir_h"]), "--homography", str(e["swir_h"]),
         "--format", fmt, "--out", str(tmp_path / "out")], capsys)  # fmt: skip
    manifest = json.loads((tmp_path / "out" / "registration.json").read_text())
    assert list(manifest["frames"]) == ["f1"]
    assert manifest["skipped"] == []
    single, wl, _ = load_cube_file(work / f"registered{suffix}", default_camera="vnir+swir")
    from_run, wl_run, _ = load_cube_file(tmp_path / "out" / "REGISTERED" / f"f1{suffix}", default_camera="vnir+swir")
    np.testing.assert_array_equal(from_run, single)
    np.testing.assert_array_equal(wl_run, wl)
