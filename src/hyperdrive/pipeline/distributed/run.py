"""Campaign-scale jobs on Dask (``dask.distributed``): per-tile MLR fits and per-frame calibration.

Two partitionings:

* **by pixel tile** — :func:`fit_mlr_distributed`: every task streams the campaign's samples for
  one pixel tile, accumulates the MLR sufficient statistics (``XᵀX``, ``XᵀY``) and solves them
  (:func:`hyperdrive.calibration.models.mlr.mlr_sufficient_statistics`, ``solve_mlr``); the
  driver assembles the tiles with ``MLRWhiteModel.from_tiles``. The statistics of a tile are the
  columns of the whole-image statistics, so the model is *identical* to the single-process fit.
* **by frame** — :func:`calibrate_store_distributed`: frames (samples) of recorded stores are
  split into chunks; each task loads the model file, predicts the white per frame and writes its
  reflectance into its own region of the output's ``reflectance`` variable (a labelled xarray
  dataset in zarr, consolidated). Output equals the single-process run byte for
  byte (the white is predicted per frame: no state crosses a chunk boundary).

Where the work runs: ``scheduler="tcp://host:8786"`` connects to an existing cluster (the lab's),
``workers=N`` starts a ``LocalCluster(processes=True, n_workers=N, threads_per_worker=1)`` for the
call and closes it afterwards, ``threads=N`` a ``LocalCluster(processes=False, n_workers=1,
threads_per_worker=N)`` in this process (no process spawn, no imports, no model load in the
workers: it starts in well under a second and can pay from two tasks when a core is free, because
the per-frame work — zarr decompression and zstd compression, the MLR matrix product, the nogil
numba kernels — runs without the GIL); with none of them everything runs in this process (the
reference path).
Workers need hyperdrive installed and read access to the same paths (a shared filesystem).
"""

from __future__ import annotations

import contextlib
import threading
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import TEMP_MARK, sweep_stale_temps, temp_prefix
from hyperdrive.errors import HyperdriveError, InputError
from hyperdrive.pipeline.distributed.cluster import dask_client, map_tasks

__all__ = [
    "REFLECTANCE_VARIABLE",
    "calibrate_store",
    "calibrate_store_distributed",
    "dask_client",
    "fit_mlr_distributed",
    "map_tasks",
    "pixel_tiles",
]

#: default pixel tile height of the distributed MLR fit [pixels]: one row of campaign-store chunks
#: (``CampaignWriter`` writes 64 × 128 pixel chunks), so no task decompresses another's data; the
#: default width is the whole cube. Every task pays a fixed cost (opening the campaign, the split and
#: the tile correction of the features), which at 64 × 128 pixels (16 tasks for a full-size VNIR
#: cube) made a 2-thread cluster slower than one process (0.87–0.92× at 200 samples) and whole-width
#: tiles (4 tasks) faster (1.24–1.27×)
DEFAULT_TILE_ROWS = 64
#: default frames per calibration task [frames]
DEFAULT_FRAME_CHUNK = 16
#: data variable of the ``calibrate_store_distributed`` output
REFLECTANCE_VARIABLE = "reflectance"
_FRAME_VARS = ("camera_counts", "spectrometer_counts", "camera_integration_time_ms", "spectrometer_integration_time_ms")


def pixel_tiles(shape: tuple[int, int], tile_rows: int, tile_cols: int) -> list[tuple[slice, slice]]:
    """Row-major (row_slice, col_slice) tiles covering a (rows, cols) image exactly once."""
    if tile_rows < 1 or tile_cols < 1:
        raise InputError(f"tile size must be ≥ 1, got {tile_rows}×{tile_cols}")
    rows, cols = shape
    return [
        (slice(r, min(r + tile_rows, rows)), slice(c, min(c + tile_cols, cols)))
        for r in range(0, rows, tile_rows)
        for c in range(0, cols, tile_cols)
    ]


def _mlr_tile(
    path: str, split: str, augment: bool, seed: int, block: int, rows: slice, cols: slice
) -> tuple[slice, slice, NDArray[np.float64], bool, int]:
    from hyperdrive.calibration.models.base import Preprocessing
    from hyperdrive.calibration.models.mlr import mlr_sufficient_statistics, solve_mlr
    from hyperdrive.calibration.models.train import prepare_training_data
    from hyperdrive.io.campaign import open_campaign

    campaign = open_campaign(path)
    data, _ = prepare_training_data(
        campaign, Preprocessing.from_campaign(campaign), split=split, augment=augment, seed=seed
    )
    try:
        stats = mlr_sufficient_statistics(data, "train", rows=rows, cols=cols, block=block)
    except HyperdriveError:
        raise
    except Exception as exc:  # a damaged chunk surfaces as any of zarr's or the codecs' exception types
        raise InputError(
            f"{path}: cannot read pixels rows {rows.start}–{rows.stop - 1}, cols {cols.start}–{cols.stop - 1} "
            f"({type(exc).__name__}: {exc}); the store is damaged"
        ) from None
    weights, deficient = solve_mlr(stats.xtx, stats.xty)
    return rows, cols, weights, bool(deficient), stats.n


def fit_mlr_distributed(
    campaign: str | Path,
    *,
    split: str = "random",
    augment: bool = True,
    seed: int = 0,
    block: int | None = None,
    tile_rows: int = DEFAULT_TILE_ROWS,
    tile_cols: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    threads: int | None = None,
    client: Any = None,
    out: str | Path | None = None,
) -> Any:
    """Fit the per-pixel MLR white model tile by tile on Dask; identical to the single-process fit.

    Parameters
    ----------
    campaign : str or Path
        Campaign store (readable by every worker).
    split, augment, seed :
        As for ``train_white_model(..., "mlr")``.
    block : int, optional
        Samples per streamed block (default: the MLR module's; must match a fit it is compared to).
    tile_rows, tile_cols : int
        Pixel tile of one task [pixels]; ``tile_cols`` None: the cube's whole width. Smaller tiles
        make more tasks, for a cluster with more workers than ``rows / tile_rows``.
    workers, scheduler, threads :
        See :func:`dask_client`; ``client`` passes an existing client instead.
    out : str or Path, optional
        Save the model there (the models' own file format).

    Returns
    -------
    MLRWhiteModel
    """
    from hyperdrive.calibration.models.base import Preprocessing
    from hyperdrive.calibration.models.mlr import DEFAULT_BLOCK, MLRWhiteModel
    from hyperdrive.calibration.models.train import prepare_training_data
    from hyperdrive.io.campaign import open_campaign

    c = open_campaign(campaign)
    # the driver's preprocessing carries the tile correction each task fits the same way (no cube read)
    prepared, sky_view = prepare_training_data(
        c, Preprocessing.from_campaign(c), split=split, augment=augment, seed=seed
    )
    pre = prepared.preprocessing
    blk = int(DEFAULT_BLOCK if block is None else block)
    rows, cols, _ = c.cube_shape
    if tile_cols is None:
        tile_cols = cols
    args = [
        (str(c.path), split, augment, seed, blk, rs, cs) for rs, cs in pixel_tiles((rows, cols), tile_rows, tile_cols)
    ]
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(dask_client(workers=workers, scheduler=scheduler, threads=threads))
        results = map_tasks(_mlr_tile, args, client=client)
    metrics = {
        "n_train_rows": results[0][4],
        "rank_deficient": any(r[3] for r in results),
        "tiles": len(results),
    }
    config = {
        "block": blk,
        "split": split,
        "augment": augment,
        "seed": seed,
        "distributed_tiles": [tile_rows, tile_cols],
        "panel_sky_view": sky_view,
    }
    model = MLRWhiteModel.from_tiles(pre, [(r[0], r[1], r[2]) for r in results], config=config, metrics=metrics)
    if out is not None:
        model.save(out)
    return model


#: the white model last loaded by this process, by (path, mtime_ns, size): a worker process loads a
#: model file once for all its tasks instead of once per task (a full-size VNIR MLR model is ~200 MB)
_LOADED_MODEL: dict[tuple[str, int, int], Any] = {}
#: serialises loading: the threads of a threaded cluster share the model the first of them loads
_LOAD_LOCK = threading.Lock()


def _cached_white_model(model_path: str) -> Any:
    """``load_white_model(model_path)``, loaded again only when the file changed (one model kept)."""
    from hyperdrive.calibration.models import load_white_model

    try:
        st = Path(model_path).stat()
        key = (str(Path(model_path).resolve()), st.st_mtime_ns, st.st_size)
    except OSError:
        return load_white_model(model_path)  # raises the loader's own error for a missing file
    with _LOAD_LOCK:
        model = _LOADED_MODEL.get(key)
        if model is None:
            model = load_white_model(model_path)
            _LOADED_MODEL.clear()
            _LOADED_MODEL[key] = model
    return model


def _calibrate_chunk(model_path: str, store: str, out: str, start: int, stop: int, dark_scaling: str = "paper") -> int:
    import xarray as xr

    from hyperdrive.calibration.attitude import level_for_model
    from hyperdrive.calibration.white_cache import WhiteCache

    model = _cached_white_model(model_path)
    sl = slice(start, stop)
    try:
        ds = xr.open_zarr(store, chunks=None, consolidated=False)
        counts = np.asarray(ds["camera_counts"].isel(sample=sl).values)
        spectra = np.asarray(ds["spectrometer_counts"].isel(sample=sl).values, dtype=np.float64)
        t_cam = np.asarray(ds["camera_integration_time_ms"].isel(sample=sl).values, dtype=np.float64)
        t_spec = np.asarray(ds["spectrometer_integration_time_ms"].isel(sample=sl).values, dtype=np.float64)
        times = np.asarray(ds["time"].isel(sample=sl).values).astype("datetime64[ns]").astype(np.int64)
        nan = np.full(stop - start, np.nan)
        temp_cam, temp_spec = (
            np.asarray(ds[name].isel(sample=sl).values, dtype=np.float64) if name in ds else nan
            for name in ("camera_temperature_c", "spectrometer_temperature_c")
        )
    except Exception as exc:  # a damaged chunk surfaces as any of zarr's or the codecs' exception types
        raise InputError(
            f"{store}: cannot read frames {start}–{stop - 1} ({type(exc).__name__}: {exc}); the store is damaged"
        ) from None
    camera = str(getattr(model.preprocessing, "camera", "camera"))
    whites = WhiteCache(model, tolerance=0.0, camera=camera, dark_scaling=dark_scaling)
    refl = np.empty(counts.shape, dtype=np.float32)

    def temp(values: NDArray[np.float64], k: int) -> float | None:  # recorded sensor temperature [°C], if any
        return float(values[k]) if np.isfinite(values[k]) else None

    for k in range(counts.shape[0]):
        # as batch and streaming: the model's tile correction brings a (level) reading to the whole sky
        spectrum = level_for_model(model, spectra[k], float(t_spec[k]), None, temp(temp_spec, k), time_ns=int(times[k]))
        whites.update(spectrum, float(t_spec[k]), temperature_c=temp(temp_spec, k))
        refl[k] = whites.reflectance(counts[k], float(t_cam[k]), temperature_c=temp(temp_cam, k))
    import zarr

    zarr.open_array(str(Path(out) / REFLECTANCE_VARIABLE), mode="r+")[start:stop] = refl
    return stop - start


def calibrate_store(
    model: str | Path,
    store: str | Path,
    out: str | Path,
    *,
    chunk: int = DEFAULT_FRAME_CHUNK,
    dark_scaling: str = "paper",
) -> Path:
    """Single-process reference of :func:`calibrate_store_distributed`."""
    return calibrate_store_distributed(model, store, out, chunk=chunk, dark_scaling=dark_scaling)


def _check_model_fits_store(model: Any, model_path: Path, ds: Any, store: Path) -> None:
    """The model must be the store camera's: same cube shape, spectrometer pixels and camera name."""
    pre = model.preprocessing
    cube = tuple(ds["camera_counts"].shape[1:])
    n_pixels = int(ds["spectrometer_counts"].shape[1])
    camera = ds.attrs.get("camera")
    if cube != tuple(model.cube_shape) or n_pixels != pre.n_pixels or (camera and camera != pre.camera):
        raise InputError(
            f"{model_path}: a {pre.camera} model for {tuple(model.cube_shape)} cubes and {pre.n_pixels}-pixel spectra "
            f"does not fit {store} ({camera or 'unknown'} camera, {cube} cubes, {n_pixels}-pixel spectra); "
            "use the white model trained for this store's camera"
        )


def _output_dataset(model: Any, model_path: Path, ds: Any, store: Path, chunk: int, dark_scaling: str) -> Any:
    """Lazy (unwritten) labelled output: ``reflectance`` with coordinates and provenance attrs."""
    from hyperdrive._extras import require_extra

    require_extra("dask")
    import dask.array as da
    import xarray as xr

    from hyperdrive import __version__
    from hyperdrive.pipeline.batch.manifest import sha256

    n, rows, cols, bands = ds["camera_counts"].shape
    pre = model.preprocessing
    data = da.full((n, rows, cols, bands), np.nan, dtype=np.float32, chunks=(chunk, rows, cols, bands))
    coords: dict[str, Any] = {"wavelength_nm": ("band", np.asarray(pre.band_wavelength_nm, np.float64))}
    if "time" in ds.coords:
        coords["time"] = ("sample", ds["time"].values)
    attrs = {
        "units": "reflectance",
        "camera": pre.camera,
        "spectrometer": pre.spectrometer,
        "source_store": str(store),
        "model": str(model_path),
        "model_sha256": sha256(model_path),
        "model_kind": model.kind,
        "dark_scaling": dark_scaling,
        "frames_per_task": chunk,
        "created_by": f"hyperdrive {__version__} calibrate_store_distributed (eq. 11)",
    }
    refl = xr.DataArray(
        data,
        dims=("sample", "row", "col", "band"),
        attrs={"long_name": "reflectance (eq. 11), NaN where invalid", "units": "1"},
    )
    return xr.Dataset({REFLECTANCE_VARIABLE: refl}, coords=coords, attrs=attrs)


def calibrate_store_distributed(
    model: str | Path,
    store: str | Path,
    out: str | Path,
    *,
    chunk: int = DEFAULT_FRAME_CHUNK,
    workers: int | None = None,
    scheduler: str | None = None,
    threads: int | None = None,
    client: Any = None,
    dark_scaling: str = "paper",
) -> Path:
    """Reflectance (eq. 11) of every frame of a recorded store, partitioned by frame, into zarr.

    Parameters
    ----------
    model : str or Path
        White-model file (``WhiteModel.save``) for the store's camera.
    store : str or Path
        Zarr store with ``camera_counts (sample, row, col, band)``, ``spectrometer_counts (sample,
        spectral_pixel)``, ``camera_integration_time_ms`` and ``spectrometer_integration_time_ms``
        ``(sample,)`` — the campaign layout (a campaign store qualifies).
    out : str or Path
        Zarr store to create, an :class:`xarray.Dataset` with consolidated metadata
        (``xarray.open_zarr(out)``): ``reflectance (sample, row, col, band)`` float32 [unitless],
        NaN where invalid, chunked by ``chunk`` frames so that tasks never share a chunk;
        coordinates ``wavelength_nm (band)`` [nm] and, when the store has it, ``time (sample)``;
        attrs with the provenance (source store, model path and SHA-256, camera, ``dark_scaling``,
        hyperdrive version). Written under a hidden name beside ``out`` and renamed when every
        frame is done, so a failed run leaves nothing behind.
    chunk : int
        Frames per task [frames].
    workers, scheduler, threads, client :
        See :func:`dask_client`.
    dark_scaling : {"paper", "fixed"}
        How the dark term follows integration time
        (:data:`hyperdrive.calibration.gain.DARK_SCALINGS`), as for ``calibrate_run``.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    InputError
        Bad ``chunk``/``dark_scaling``, a store that is not in the campaign layout, a model of
        another camera or shape, or an existing ``out``.
    """
    import shutil
    import tempfile

    import xarray as xr

    from hyperdrive.calibration.gain import check_dark_scaling
    from hyperdrive.io.campaign import consolidate_store

    if chunk < 1:
        raise InputError(f"chunk must be ≥ 1 frame, got {chunk}")
    check_dark_scaling(dark_scaling)
    store_p, out_p, model_p = Path(store), Path(out), Path(model)
    try:
        ds = xr.open_zarr(store_p, chunks=None, consolidated=False)
    except Exception as exc:  # zarr raises many types for a missing or damaged store
        raise InputError(f"{store_p}: cannot open as a zarr store ({type(exc).__name__}: {exc})") from None
    missing = [v for v in _FRAME_VARS if v not in ds]
    if missing:
        raise InputError(f"{store_p}: lacks {missing}; expected the campaign layout (see hyperdrive.io.campaign)")
    if out_p.exists():
        raise InputError(f"{out_p}: already exists; remove it or choose another output")
    white_model = _cached_white_model(str(model_p))
    _check_model_fits_store(white_model, model_p, ds, store_p)
    n = int(ds["camera_counts"].shape[0])
    out_p.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_temps(out_p.parent)  # a killed run's staging store
    staging = Path(tempfile.mkdtemp(prefix=temp_prefix(out_p.name), suffix=TEMP_MARK + ".partial", dir=out_p.parent))
    try:
        skeleton = _output_dataset(white_model, model_p, ds, store_p, chunk, dark_scaling)
        skeleton.to_zarr(staging, mode="w", compute=False, consolidated=False)
        args = [
            (str(model_p), str(store_p), str(staging), s, min(s + chunk, n), dark_scaling) for s in range(0, n, chunk)
        ]
        with contextlib.ExitStack() as stack:
            if client is None:
                client = stack.enter_context(dask_client(workers=workers, scheduler=scheduler, threads=threads))
            done = sum(map_tasks(_calibrate_chunk, args, client=client))
        if done != n:
            raise InputError(f"{out_p}: {done} of {n} frames were written")
        consolidate_store(staging)
        staging.rename(out_p)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out_p
