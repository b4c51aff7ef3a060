"""Tests of hyperdrive.pipeline.distributed.run on a 2-worker local Dask cluster (tiny campaign)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.io.campaign import CampaignWriter
from hyperdrive.pipeline.distributed.run import (
    calibrate_store,
    calibrate_store_distributed,
    dask_client,
    fit_mlr_distributed,
    map_tasks,
    pixel_tiles,
)

SHAPE = (7, 10, 4)  # rows, cols, bands: tiles of 4×4 leave ragged edges


def _campaign(path: Path, rng: np.random.Generator, n: int = 30) -> Path:
    _rows, _cols, _bands = SHAPE
    wl = np.array([680.0, 750.0, 820.0, 900.0])
    spec_wl = np.linspace(600, 1000, 20)
    gain = rng.uniform(0.5, 1.0, SHAPE)
    level = rng.uniform(0.2, 0.6, (n, 1))
    spectra = 60000 * level * rng.uniform(0.8, 1.0, (1, 20)) + rng.normal(0, 50, (n, 20))
    band_signal = 600 * level * np.array([[0.9, 1.0, 1.1, 0.8]])
    cubes = gain[None] * band_signal[:, None, None, :] + 20 + rng.normal(0, 3, (n, *SHAPE))
    with CampaignWriter(
        path,
        camera_dark_counts=np.full((2, *SHAPE), 20, np.uint16) + rng.integers(0, 3, (2, *SHAPE)).astype(np.uint16),
        spectrometer_dark_counts=np.full((2, 20), 100.0),
        band_wavelength_nm=wl,
        spectrometer_wavelength_nm=spec_wl,
        attrs={
            "camera": "vnir",
            "spectrometer": "vis-nir",
            "camera_saturation_count": 1023,
            "spectrometer_saturation_count": 65535,
        },
    ) as w:
        w.append(
            camera_counts=np.clip(cubes, 0, 1023).astype(np.uint16),
            spectrometer_counts=np.clip(spectra, 0, 65535),
            camera_integration_time_ms=np.full(n, 10.0),
            spectrometer_integration_time_ms=np.full(n, 0.5),
            time_ns=1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 60_000_000_000,
        )
    return path


@pytest.fixture(scope="module")
def client():
    """One 2-process local cluster for the module, closed at the end."""
    with dask_client(workers=2) as c:
        yield c


def test_pixel_tiles_cover_once() -> None:
    tiles = pixel_tiles((7, 10), 4, 4)
    cover = np.zeros((7, 10), int)
    for rs, cs in tiles:
        cover[rs, cs] += 1
    assert (cover == 1).all()
    assert len(tiles) == 6
    with pytest.raises(InputError, match="tile size"):
        pixel_tiles((7, 10), 0, 4)


@pytest.mark.extra("dask")
def test_mlr_fit_on_two_workers_identical_to_single_process(client, tmp_path: Path, rng) -> None:
    from hyperdrive.calibration.models import train_white_model

    path = _campaign(tmp_path / "c.zarr", rng)
    single = train_white_model(path, "mlr", seed=3, show_progress=False)
    dist = fit_mlr_distributed(path, seed=3, tile_rows=4, tile_cols=4, client=client, out=tmp_path / "m.npz")
    np.testing.assert_array_equal(dist.to_arrays()["weights"], single.to_arrays()["weights"])
    spec = np.full(20, 30000.0)
    np.testing.assert_array_equal(dist.predict(spec, 0.5), single.predict(spec, 0.5))
    assert (tmp_path / "m.npz").exists()


@pytest.mark.extra("dask")
def test_calibrate_store_by_frame_identical(client, tmp_path: Path, rng) -> None:
    from hyperdrive.calibration.models import train_white_model

    path = _campaign(tmp_path / "c.zarr", rng, n=20)
    model = train_white_model(path, "mlr", split="none", augment=False, show_progress=False)
    model_path = tmp_path / "m.npz"
    model.save(model_path)
    ref = calibrate_store(model_path, path, tmp_path / "ref.zarr", chunk=20)
    out = calibrate_store_distributed(model_path, path, tmp_path / "d.zarr", chunk=6, client=client)
    a, b = _reflectance(ref), _reflectance(out)
    assert a.shape == (20, *SHAPE)
    np.testing.assert_array_equal(a, b)
    # the white target seen by the camera is the white reference: reflectance ≈ 1
    assert abs(float(np.nanmedian(a)) - 1.0) < 0.05
    fixed = calibrate_store_distributed(
        model_path, path, tmp_path / "f.zarr", chunk=6, client=client, dark_scaling="fixed"
    )
    ref_fixed = calibrate_store(model_path, path, tmp_path / "rf.zarr", chunk=20, dark_scaling="fixed")
    np.testing.assert_array_equal(_reflectance(fixed), _reflectance(ref_fixed))


def _mlr_file(campaign: Path, out: Path) -> Path:
    """An MLR model of the whole campaign (no split, no augmentation), saved to ``out``."""
    from hyperdrive.calibration.models import train_white_model

    return train_white_model(campaign, "mlr", split="none", augment=False, show_progress=False).save(out)


def _reflectance(path: Path) -> np.ndarray:
    import xarray as xr

    with xr.open_zarr(path) as ds:  # plain open: consolidated metadata, no warning
        return ds["reflectance"].values


@pytest.mark.extra("dask")
def test_calibrate_store_writes_a_labelled_consolidated_dataset(tmp_path: Path, rng) -> None:
    import xarray as xr

    from hyperdrive.pipeline.batch.manifest import sha256

    path = _campaign(tmp_path / "c.zarr", rng, n=7)
    model_path = _mlr_file(path, tmp_path / "m.npz")
    out = calibrate_store(model_path, path, tmp_path / "r.zarr", chunk=3)
    with xr.open_zarr(out) as ds:
        refl = ds["reflectance"]
        assert refl.dims == ("sample", "row", "col", "band")
        assert refl.shape == (7, *SHAPE)
        assert refl.dtype == np.float32
        assert refl.encoding["chunks"] == (3, *SHAPE)
        np.testing.assert_array_equal(ds["wavelength_nm"].values, [680.0, 750.0, 820.0, 900.0])
        with xr.open_zarr(path) as src:
            np.testing.assert_array_equal(ds["time"].values, src["time"].values)
        assert ds.attrs["camera"] == "vnir"
        assert ds.attrs["source_store"] == str(path)
        assert ds.attrs["model_sha256"] == sha256(model_path)
        assert ds.attrs["dark_scaling"] == "paper"
        assert np.isfinite(refl.values).mean() > 0.9
    import zarr

    assert zarr.open_group(str(out), mode="r").metadata.consolidated_metadata is not None


@pytest.mark.extra("dask")
def test_failed_calibrate_store_leaves_nothing_and_a_retry_works(tmp_path: Path, rng, monkeypatch) -> None:
    from hyperdrive.pipeline.distributed import run as distributed

    path = _campaign(tmp_path / "c.zarr", rng, n=7)
    model_path = _mlr_file(path, tmp_path / "m.npz")
    real = distributed._calibrate_chunk

    def fail_second(model: str, store: str, out: str, start: int, stop: int, dark_scaling: str) -> int:
        if start > 0:
            raise InputError(f"{store}: frames {start}:{stop} unreadable")
        return real(model, store, out, start, stop, dark_scaling)

    monkeypatch.setattr(distributed, "_calibrate_chunk", fail_second)
    with pytest.raises(InputError, match="unreadable"):
        calibrate_store(model_path, path, tmp_path / "out" / "r.zarr", chunk=3)
    assert list((tmp_path / "out").iterdir()) == []  # no partial store, no staging folder
    monkeypatch.setattr(distributed, "_calibrate_chunk", real)
    out = calibrate_store(model_path, path, tmp_path / "out" / "r.zarr", chunk=3)
    assert _reflectance(out).shape == (7, *SHAPE)
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["r.zarr"]


def test_calibrate_store_refuses_another_cameras_model(tmp_path: Path, rng) -> None:

    path = _campaign(tmp_path / "c.zarr", rng, n=7)
    other = tmp_path / "other.zarr"
    _campaign(other, rng, n=7)
    import xarray as xr

    with xr.open_zarr(other) as ds:
        ds.attrs["camera"] = "swir"
        ds.load().to_zarr(tmp_path / "swir.zarr", consolidated=False)
    model_path = _mlr_file(path, tmp_path / "m.npz")
    with pytest.raises(InputError, match=r"does not fit .*swir camera"):
        calibrate_store(model_path, tmp_path / "swir.zarr", tmp_path / "r.zarr")
    assert not (tmp_path / "r.zarr").exists()


@pytest.mark.extra("dask")
def test_map_tasks_in_process_and_errors(tmp_path: Path) -> None:
    assert map_tasks(pow, [(2, 3), (3, 2)]) == [8, 9]
    with (
        pytest.raises(ConfigurationError, match="not workers and scheduler"),
        dask_client(workers=1, scheduler="tcp://x:1"),
    ):
        pass
    with pytest.raises(ConfigurationError, match="not workers and threads"), dask_client(workers=1, threads=2):
        pass
    with pytest.raises(InputError, match="workers must be"), dask_client(workers=0):
        pass
    with pytest.raises(InputError, match="threads must be an integer"), dask_client(threads=0):
        pass
    with pytest.raises(InputError, match="threads must be an integer"), dask_client(threads=1.5):  # type: ignore[arg-type]
        pass
    with dask_client() as c:
        assert c is None
    with pytest.raises(InputError, match="cannot open as a zarr store"):
        calibrate_store_distributed("m.npz", tmp_path / "missing.zarr", tmp_path / "o.zarr")
    with pytest.raises(InputError, match="dark_scaling must be one of"):
        calibrate_store_distributed("m.npz", tmp_path / "missing.zarr", tmp_path / "o.zarr", dark_scaling="x")
    with pytest.raises(InputError, match="chunk must be"):
        calibrate_store_distributed("m.npz", tmp_path / "missing.zarr", tmp_path / "o.zarr", chunk=0)


@pytest.mark.extra("dask")
def test_cli_fit_and_calibrate_distributed_on_a_local_cluster(tmp_path: Path, rng) -> None:
    from hyperdrive.calibration.models import load_white_model, train_white_model
    from hyperdrive.cli import run

    path = _campaign(tmp_path / "c.zarr", rng, n=20)
    model_path = tmp_path / "m.npz"
    rc = run(["fit-distributed", str(path), "--out", str(model_path), "--workers", "2"])
    assert rc == 0
    rc = run(["fit-distributed", str(path), "--out", str(tmp_path / "t.npz"), "--tile-rows", "3", "--tile-cols", "4"])
    assert rc == 0
    single = train_white_model(path, "mlr", show_progress=False)
    for p in (model_path, tmp_path / "t.npz"):
        np.testing.assert_array_equal(load_white_model(p).to_arrays()["weights"], single.to_arrays()["weights"])
    out = tmp_path / "refl"
    argv = ["calibrate-distributed", str(model_path), str(path), "--out", str(out), "--workers", "2"]
    assert run([*argv, "--dark-scaling", "fixed"]) == 0
    refl = _reflectance(out / "c.reflectance.zarr")
    assert refl.shape == (20, *SHAPE)
    assert abs(float(np.nanmedian(refl)) - 1.0) < 0.05


@pytest.mark.extra("dask")
def test_a_process_loads_the_model_file_once_for_all_its_chunks_and_again_when_it_changes(
    tmp_path: Path, rng, monkeypatch
) -> None:
    import os

    from hyperdrive.calibration import models
    from hyperdrive.calibration.models import train_white_model
    from hyperdrive.pipeline.distributed import run

    path = _campaign(tmp_path / "c.zarr", rng, n=9)
    model_path = _mlr_file(path, tmp_path / "m.npz")
    ref = calibrate_store(model_path, path, tmp_path / "ref.zarr", chunk=9)
    loads: list[str] = []
    real = models.load_white_model

    def counting(p):
        loads.append(str(p))
        return real(p)

    monkeypatch.setattr(models, "load_white_model", counting)
    monkeypatch.setattr(run, "_LOADED_MODEL", {})
    out = calibrate_store(model_path, path, tmp_path / "r.zarr", chunk=2)  # 5 chunks in this process
    np.testing.assert_array_equal(_reflectance(out), _reflectance(ref))
    assert loads == [str(model_path)]  # once, for the driver's check and every chunk
    # another model written to the same file is loaded again, not served from the cache
    train_white_model(path, "mlr", split="random", augment=True, show_progress=False).save(model_path)
    st = os.stat(model_path)
    os.utime(model_path, ns=(st.st_atime_ns, st.st_mtime_ns + 1))
    changed = calibrate_store(model_path, path, tmp_path / "r2.zarr", chunk=2)
    assert loads == [str(model_path)] * 2
    assert not np.array_equal(_reflectance(changed), _reflectance(ref), equal_nan=True)


@pytest.mark.extra("dask")
def test_threaded_local_cluster_gives_the_single_process_results(tmp_path: Path, rng, monkeypatch) -> None:
    """threads=N: an in-process cluster whose threads share one loaded model; same bytes as one process."""
    import threading

    from hyperdrive.calibration import models
    from hyperdrive.calibration.models import train_white_model
    from hyperdrive.pipeline.distributed import run

    path = _campaign(tmp_path / "c.zarr", rng, n=20)
    single = train_white_model(path, "mlr", seed=3, show_progress=False)
    fit = fit_mlr_distributed(path, seed=3, tile_rows=4, tile_cols=4, threads=3)
    np.testing.assert_array_equal(fit.to_arrays()["weights"], single.to_arrays()["weights"])
    # the default tile: 64 rows (here, the whole cube) × the cube's width, one task
    whole = fit_mlr_distributed(path, seed=3, threads=2)
    from hyperdrive.io.campaign import open_campaign

    assert whole.config["distributed_tiles"] == [64, open_campaign(path).cube_shape[1]]
    assert whole.metrics["tiles"] == 1
    np.testing.assert_array_equal(whole.to_arrays()["weights"], single.to_arrays()["weights"])
    model_path = _mlr_file(path, tmp_path / "m.npz")
    ref = calibrate_store(model_path, path, tmp_path / "ref.zarr", chunk=20)
    loads: list[str] = []
    task_threads: set[int] = set()
    real_load, real_chunk = models.load_white_model, run._calibrate_chunk

    def counting(p):
        loads.append(str(p))
        return real_load(p)

    def chunk(*a):
        task_threads.add(threading.get_ident())
        return real_chunk(*a)

    monkeypatch.setattr(models, "load_white_model", counting)
    monkeypatch.setattr(run, "_LOADED_MODEL", {})
    monkeypatch.setattr(run, "_calibrate_chunk", chunk)
    out = calibrate_store_distributed(model_path, path, tmp_path / "t.zarr", chunk=3, threads=2)
    np.testing.assert_array_equal(_reflectance(out), _reflectance(ref))
    assert loads == [str(model_path)]  # the driver's load serves every worker thread
    assert threading.get_ident() not in task_threads  # the chunks ran on the cluster's threads, not here
    fixed = calibrate_store_distributed(model_path, path, tmp_path / "f.zarr", chunk=7, threads=2, dark_scaling="fixed")
    ref_fixed = calibrate_store(model_path, path, tmp_path / "rf.zarr", chunk=20, dark_scaling="fixed")
    np.testing.assert_array_equal(_reflectance(fixed), _reflectance(ref_fixed))


@pytest.mark.extra("dask")
def test_cli_calibrate_distributed_on_local_threads(tmp_path: Path, rng) -> None:
    from hyperdrive.cli import run

    path = _campaign(tmp_path / "c.zarr", rng, n=12)
    model_path = _mlr_file(path, tmp_path / "m.npz")
    ref = calibrate_store(model_path, path, tmp_path / "ref.zarr", chunk=12)
    out = tmp_path / "refl"
    argv = ["calibrate-distributed", str(model_path), str(path), "--out", str(out), "--threads", "2", "--chunk", "5"]
    assert run(argv) == 0
    np.testing.assert_array_equal(_reflectance(out / "c.reflectance.zarr"), _reflectance(ref))
    assert run(["fit-distributed", str(path), "--out", str(tmp_path / "f.npz"), "--threads", "2"]) == 0


@pytest.mark.extra("dask")
def test_local_worker_processes_use_this_processes_blas_thread_count(client) -> None:
    """Dask's default OPENBLAS_NUM_THREADS=1 changes a few ulps of the MLR white at full size."""
    threadpoolctl = pytest.importorskip("threadpoolctl")

    def blas_threads() -> list[int]:
        import numpy  # noqa: F401  (BLAS loaded)
        from threadpoolctl import threadpool_info

        return sorted(int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas")

    here = blas_threads()
    assert here, threadpoolctl.threadpool_info()
    # the workers may have loaded fewer BLAS libraries than this process (torch's, scipy's …): the
    # thread counts they run with are this process's
    workers = list(client.run(blas_threads).values())
    assert len(workers) == 2  # both workers of the fixture
    assert all(w and max(w) == max(here) for w in workers), (workers, here)
