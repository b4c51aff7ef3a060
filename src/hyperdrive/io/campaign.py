"""Calibration campaign store: one camera and one spectrometer looking at white references.

A campaign is the paper's set *P* of synchronized samples. It is an :class:`xarray.Dataset` kept in
zarr with exactly these names (the schema every tool of hyperdrive reads and writes):

================================  ===============================================  ==========
variable                          dims                                             units
================================  ===============================================  ==========
``camera_counts``                 (sample, row, col, band)                         counts (uint16)
``spectrometer_counts``           (sample, spectral_pixel)                         counts
``camera_integration_time_ms``    (sample,)                                        ms
``spectrometer_integration_time_ms`` (sample,)                                     ms
``camera_dark_counts``            (camera_dark_sample, row, col, band)             counts
``spectrometer_dark_counts``      (spectrometer_dark_sample, spectral_pixel)       counts
coord ``time``                    (sample,)                                        datetime64[ns] UTC
coord ``band_wavelength_nm``      (band,)                                          nm
coord ``spectrometer_wavelength_nm`` (spectral_pixel,)                             nm
================================  ===============================================  ==========

attrs: ``camera``, ``spectrometer`` (names), ``camera_saturation_count``,
``spectrometer_saturation_count`` [counts].

Optional dark metadata (:data:`OPTIONAL_DARK_VARIABLES`; written by the simulator, needed by
:mod:`hyperdrive.calibration.dark` to model the dark in exposure and temperature):
``camera_dark_integration_time_ms`` and ``camera_dark_temperature_c`` (camera_dark_sample,) [ms, °C],
``spectrometer_dark_integration_time_ms`` and ``spectrometer_dark_temperature_c``
(spectrometer_dark_sample,) [ms, °C]. Without them a store's darks are taken to be at the
campaign's own integration time and an unknown temperature.

Optional simulation ground truth (written by :mod:`hyperdrive.simulation`) lets evaluation compare
predictions with the noise-free white reference:

* ``truth_band_signal (sample, band)`` — noise-free signal of a unit-gain pixel [counts]
* ``truth_pixel_gain (row, col, band)`` — vignetting × response non-uniformity [unitless]
* ``truth_dark_offset (row, col, band)`` — expected dark counts at unit dark scale [counts]
* ``truth_dark_scale (sample,)`` — dark growth with temperature and integration time [unitless]

and, optionally, a dark current apart from the offset:

* ``truth_dark_current (row, col, band)`` — dark current at 25 °C [counts/ms]
* ``truth_dark_current_scale (sample,)`` — its multiplier, t · 2^((T − 25 °C)/doubling) [ms]

so that the expected white in counts is
``truth_pixel_gain * truth_band_signal[s] + truth_dark_offset * truth_dark_scale[s]
(+ truth_dark_current * truth_dark_current_scale[s])`` (:func:`expected_white_counts`). Any other
``truth_*`` variable is kept and ignored.

Campaigns can be ~10 GB: :func:`open_campaign` never loads the counts; use
:meth:`Campaign.sample_blocks` or :meth:`Campaign.pixel_tiles` to stream them.

Hostile stores: declared sizes are checked before anything is read — sides of at most
:data:`MAX_SIDE`, at most :data:`MAX_DARK_CAPTURES` dark captures, and every chunk of the
per-sample vectors and wavelength coordinates must be stored (a store declaring 10⁹ samples in
three stored chunks is refused). Memory bound of :func:`open_campaign`: the per-sample vectors and
coordinates it validates (≈ 24 bytes per sample). Any error of zarr or its codecs while reading
(a damaged chunk) becomes a :class:`~hyperdrive.errors.CampaignError` naming the variable.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
import zarr
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import CampaignError, InputError
from hyperdrive.io._guard import regular_file, regular_tree

__all__ = [
    "OPTIONAL_DARK_CURRENT_TRUTH",
    "OPTIONAL_DARK_VARIABLES",
    "OPTIONAL_TRUTH_VARIABLES",
    "REQUIRED_ATTRS",
    "REQUIRED_VARIABLES",
    "Campaign",
    "CampaignWriter",
    "consolidate_store",
    "expected_white_counts",
    "open_campaign",
]

#: Required data variables and their dims.
REQUIRED_VARIABLES: dict[str, tuple[str, ...]] = {
    "camera_counts": ("sample", "row", "col", "band"),
    "spectrometer_counts": ("sample", "spectral_pixel"),
    "camera_integration_time_ms": ("sample",),
    "spectrometer_integration_time_ms": ("sample",),
    "camera_dark_counts": ("camera_dark_sample", "row", "col", "band"),
    "spectrometer_dark_counts": ("spectrometer_dark_sample", "spectral_pixel"),
}
REQUIRED_COORDS: dict[str, tuple[str, ...]] = {
    "time": ("sample",),
    "band_wavelength_nm": ("band",),
    "spectrometer_wavelength_nm": ("spectral_pixel",),
}
REQUIRED_ATTRS = ("camera", "spectrometer", "camera_saturation_count", "spectrometer_saturation_count")
OPTIONAL_TRUTH_VARIABLES: dict[str, tuple[str, ...]] = {
    "truth_band_signal": ("sample", "band"),
    "truth_pixel_gain": ("row", "col", "band"),
    "truth_dark_offset": ("row", "col", "band"),
    "truth_dark_scale": ("sample",),
}
#: Optional dark-current truth (both or neither), added to the expected white when present.
OPTIONAL_DARK_CURRENT_TRUTH: dict[str, tuple[str, ...]] = {
    "truth_dark_current": ("row", "col", "band"),
    "truth_dark_current_scale": ("sample",),
}
#: Optional exposure and temperature of every dark capture [ms, °C].
OPTIONAL_DARK_VARIABLES: dict[str, tuple[str, ...]] = {
    "camera_dark_integration_time_ms": ("camera_dark_sample",),
    "camera_dark_temperature_c": ("camera_dark_sample",),
    "spectrometer_dark_integration_time_ms": ("spectrometer_dark_sample",),
    "spectrometer_dark_temperature_c": ("spectrometer_dark_sample",),
}
#: largest row, col, band, spectral-pixel or sample-dimension size a store may declare
MAX_SIDE = 1 << 20
#: largest number of dark captures a store may declare (campaigns take tens)
MAX_DARK_CAPTURES = 10_000
#: variables open_campaign reads in full: every chunk of them must be stored
_DENSE = (
    "time",
    "camera_integration_time_ms",
    "spectrometer_integration_time_ms",
    "band_wavelength_nm",
    "spectrometer_wavelength_nm",
)
_SAMPLE_VARS = (
    "camera_counts",
    "spectrometer_counts",
    "camera_integration_time_ms",
    "spectrometer_integration_time_ms",
)


@dataclass(frozen=True)
class Campaign:
    """A validated, lazily opened campaign store.

    Attributes
    ----------
    path : Path
        Location of the zarr store.
    dataset : xarray.Dataset
        The lazily loaded dataset (nothing read until indexed).
    """

    path: Path
    dataset: xr.Dataset

    @property
    def n_samples(self) -> int:
        """Number of synchronized samples."""
        return int(self.dataset.sizes["sample"])

    @property
    def cube_shape(self) -> tuple[int, int, int]:
        """(rows, cols, bands) of every camera cube."""
        s = self.dataset.sizes
        return int(s["row"]), int(s["col"]), int(s["band"])

    @property
    def camera(self) -> str:
        """Camera name (attr ``camera``)."""
        return str(self.dataset.attrs["camera"])

    @property
    def spectrometer(self) -> str:
        """Spectrometer name (attr ``spectrometer``)."""
        return str(self.dataset.attrs["spectrometer"])

    @property
    def camera_saturation_count(self) -> float:
        """Camera saturation count D_I [counts]."""
        return float(self.dataset.attrs["camera_saturation_count"])

    @property
    def spectrometer_saturation_count(self) -> float:
        """Spectrometer saturation count D_S [counts]."""
        return float(self.dataset.attrs["spectrometer_saturation_count"])

    @property
    def band_wavelength_nm(self) -> NDArray[np.float64]:
        """Camera band centres [nm]."""
        return np.asarray(self.dataset["band_wavelength_nm"].values, dtype=np.float64)

    @property
    def spectrometer_wavelength_nm(self) -> NDArray[np.float64]:
        """Spectrometer pixel centres [nm]."""
        return np.asarray(self.dataset["spectrometer_wavelength_nm"].values, dtype=np.float64)

    @property
    def time_ns(self) -> NDArray[np.int64]:
        """Sample timestamps [ns since the Unix epoch, UTC]."""
        return np.asarray(self.dataset["time"].values).astype("datetime64[ns]").astype(np.int64)

    @property
    def has_truth(self) -> bool:
        """True when the simulation ground truth needed by :func:`expected_white_counts` is present."""
        return all(name in self.dataset for name in OPTIONAL_TRUTH_VARIABLES)

    @property
    def camera_dark_integration_time_ms(self) -> NDArray[np.float64]:
        """Exposure of every camera dark capture [ms]; the median sample time where the store has none."""
        if "camera_dark_integration_time_ms" in self.dataset:
            return np.asarray(self.dataset["camera_dark_integration_time_ms"].values, dtype=np.float64)
        t = float(np.median(np.asarray(self.dataset["camera_integration_time_ms"].values, dtype=np.float64)))
        return np.full(int(self.dataset.sizes["camera_dark_sample"]), t)

    @property
    def camera_dark_temperature_c(self) -> NDArray[np.float64] | None:
        """Sensor temperature of every camera dark capture [°C]; None where the store has none."""
        if "camera_dark_temperature_c" not in self.dataset:
            return None
        return np.asarray(self.dataset["camera_dark_temperature_c"].values, dtype=np.float64)

    def load_small(self, name: str) -> NDArray[np.generic]:
        """Load a (small) variable fully, e.g. integration times or spectrometer counts.

        Raises
        ------
        CampaignError
            A chunk of the variable cannot be read or decoded.
        """
        return _read(self.dataset[name], f"{self.path}: variable {name!r}")

    def sample_blocks(self, block: int = 32) -> Iterator[tuple[slice, NDArray[np.uint16]]]:
        """Yield ``(sample_slice, camera_counts[sample_slice])`` blocks in sample order.

        Memory is bounded by ``block × rows × cols × bands`` counts.
        """
        if block < 1:
            raise InputError(f"block must be ≥ 1, got {block}")
        var = self.dataset["camera_counts"]
        for start in range(0, self.n_samples, block):
            sl = slice(start, min(start + block, self.n_samples))
            yield sl, _read(var.isel(sample=sl), f"{self.path}: camera_counts samples {sl.start}–{sl.stop - 1}")

    def dark_blocks(self, block: int = 32) -> Iterator[NDArray[np.uint16]]:
        """Yield ``camera_dark_counts`` in blocks of ``block`` captures (memory bound: one block) [counts].

        Raises
        ------
        CampaignError
            A chunk cannot be read or decoded.
        """
        if block < 1:
            raise InputError(f"block must be ≥ 1, got {block}")
        var = self.dataset["camera_dark_counts"]
        n = int(self.dataset.sizes["camera_dark_sample"])
        for start in range(0, n, block):
            sl = slice(start, min(start + block, n))
            yield _read(
                var.isel(camera_dark_sample=sl), f"{self.path}: camera_dark_counts captures {sl.start}–{sl.stop - 1}"
            )

    def pixel_tiles(
        self, tile_rows: int = 64, tile_cols: int = 64
    ) -> Iterator[tuple[slice, slice, NDArray[np.uint16]]]:
        """Yield ``(row_slice, col_slice, camera_counts[:, rows, cols, :])`` tiles.

        Each tile holds every sample of its pixels, ``(sample, tile_rows, tile_cols, band)``.
        """
        if tile_rows < 1 or tile_cols < 1:
            raise InputError(f"tile size must be ≥ 1, got {tile_rows}×{tile_cols}")
        rows, cols, _ = self.cube_shape
        var = self.dataset["camera_counts"]
        for r0 in range(0, rows, tile_rows):
            for c0 in range(0, cols, tile_cols):
                rs, cs = slice(r0, min(r0 + tile_rows, rows)), slice(c0, min(c0 + tile_cols, cols))
                where = f"{self.path}: camera_counts rows {r0}–{rs.stop - 1}, cols {c0}–{cs.stop - 1}"
                yield rs, cs, _read(var.isel(row=rs, col=cs), where)


def expected_white_counts(
    campaign: Campaign, samples: ArrayLike | slice, *, rows: slice = slice(None), cols: slice = slice(None)
) -> NDArray[np.float32]:
    """Noise-free expected camera counts of the white target (simulated campaigns only).

    Parameters
    ----------
    campaign : Campaign
        A campaign with the ``truth_*`` variables (see module docstring).
    samples : slice or array of int
        Which samples.
    rows, cols : slice
        Pixel window.

    Returns
    -------
    (n, rows, cols, band) ndarray of float32
        Expected counts including dark, before noise, quantization and clipping [counts].
    """
    if not campaign.has_truth:
        raise CampaignError(
            f"{campaign.path}: no simulation ground truth (truth_* variables); only simulated campaigns have it"
        )
    ds = campaign.dataset
    sel = samples if isinstance(samples, slice) else np.asarray(samples)
    signal = np.asarray(ds["truth_band_signal"].isel(sample=sel).values, dtype=np.float32)
    scale = np.asarray(ds["truth_dark_scale"].isel(sample=sel).values, dtype=np.float32)
    gain = np.asarray(ds["truth_pixel_gain"].isel(row=rows, col=cols).values, dtype=np.float32)
    dark = np.asarray(ds["truth_dark_offset"].isel(row=rows, col=cols).values, dtype=np.float32)
    out = gain[None] * signal[:, None, None, :] + dark[None] * scale[:, None, None, None]
    if all(name in ds for name in OPTIONAL_DARK_CURRENT_TRUTH):
        current = np.asarray(ds["truth_dark_current"].isel(row=rows, col=cols).values, dtype=np.float32)
        k = np.asarray(ds["truth_dark_current_scale"].isel(sample=sel).values, dtype=np.float32)
        out += current[None] * k[:, None, None, None]
    return out


def _read(var: xr.DataArray, where: str) -> NDArray[Any]:
    """``var``'s values; a damaged chunk (zstd, reshape, ...) becomes a CampaignError naming ``where``."""
    try:
        return np.asarray(var.values)
    except MemoryError:
        raise CampaignError(f"{where}: too large to load; the store's declared sizes are wrong") from None
    except Exception as exc:  # zarr and its codecs raise many unrelated types for a damaged chunk
        raise CampaignError(
            f"{where}: cannot read ({type(exc).__name__}: {exc}); the store is damaged — rewrite it"
        ) from None


def _stored_sizes(p: Path, ds: xr.Dataset) -> list[str]:
    """Problems with declared sizes, found from the metadata and the stored chunk keys only."""
    problems = [
        f"dimension {dim!r} declares {n} entries (at most {MAX_SIDE})" for dim, n in ds.sizes.items() if n > MAX_SIDE
    ]
    for dim in ("camera_dark_sample", "spectrometer_dark_sample"):
        if ds.sizes.get(dim, 0) > MAX_DARK_CAPTURES:
            problems.append(f"{dim!r} declares {ds.sizes[dim]} dark captures (at most {MAX_DARK_CAPTURES})")
    if problems:
        return problems
    try:
        # the per-array metadata (as _open_zarr), not a consolidated copy that an edit leaves stale
        group = zarr.open_group(p, mode="r", use_consolidated=False)
        for name in _DENSE:
            if name in group:
                arr = group[name]
                if not isinstance(arr, zarr.Array):
                    continue
                stored, expected = arr.nchunks_initialized, arr.nchunks
                # zarr leaves out chunks equal to the fill value, so a missing chunk is an error only if
                # more than one chunk's worth of data is missing (a truncated or edited store)
                if stored < expected - 1:
                    problems.append(
                        f"{name!r} declares {arr.shape[0]} entries in {expected} chunks but {stored} are stored "
                        "(truncated or edited store)"
                    )
    except Exception as exc:  # zarr raises many unrelated types for a damaged store
        problems.append(f"cannot list the stored chunks ({type(exc).__name__}: {exc})")
    return problems


def _validate(ds: xr.Dataset, where: str) -> None:
    problems: list[str] = []
    for name, dims in {**REQUIRED_VARIABLES, **REQUIRED_COORDS}.items():
        if name not in ds.variables:
            problems.append(f"missing variable {name!r} {dims}")
        elif tuple(ds[name].dims) != dims:
            problems.append(f"{name!r} has dims {tuple(ds[name].dims)}, expected {dims}")
    for name, dims in {**OPTIONAL_TRUTH_VARIABLES, **OPTIONAL_DARK_CURRENT_TRUTH, **OPTIONAL_DARK_VARIABLES}.items():
        if name in ds.variables and tuple(ds[name].dims) != dims:
            problems.append(f"{name!r} has dims {tuple(ds[name].dims)}, expected {dims}")
    for attr in REQUIRED_ATTRS:
        if attr not in ds.attrs:
            problems.append(f"missing attribute {attr!r}")
    if not problems:
        if ds.sizes["sample"] < 1:
            problems.append("no samples")
        if ds.sizes["camera_dark_sample"] < 1 or ds.sizes["spectrometer_dark_sample"] < 1:
            problems.append("no dark captures (camera_dark_sample and spectrometer_dark_sample must be ≥ 1)")
        if not np.issubdtype(ds["time"].dtype, np.datetime64):
            problems.append(f"'time' has dtype {ds['time'].dtype}, expected datetime64[ns]")
        for attr in ("camera_saturation_count", "spectrometer_saturation_count"):
            try:
                ok = float(ds.attrs[attr]) > 0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                problems.append(f"attribute {attr!r} must be a positive number, got {ds.attrs[attr]!r}")
        for name in (
            "camera_integration_time_ms",
            "spectrometer_integration_time_ms",
            "camera_dark_integration_time_ms",
            "spectrometer_dark_integration_time_ms",
        ):
            if name not in ds.variables:
                continue
            t = _numbers(ds[name], f"{where}: variable {name!r}")
            if not np.all(np.isfinite(t) & (t > 0)):
                problems.append(f"{name!r} must be finite and > 0 ms everywhere")
        for name in ("camera_dark_temperature_c", "spectrometer_dark_temperature_c"):
            if name in ds.variables and not np.all(np.isfinite(np.asarray(ds[name].values, dtype=np.float64))):
                problems.append(f"{name!r} must be finite everywhere [°C]")
        for name in ("band_wavelength_nm", "spectrometer_wavelength_nm"):
            w = _numbers(ds[name], f"{where}: coordinate {name!r}")
            if not (np.all(np.isfinite(w)) and np.all(np.diff(w) > 0)):
                problems.append(f"{name!r} must be finite and strictly increasing [nm]")
    if problems:
        raise CampaignError(f"{where}: not a valid campaign store: " + "; ".join(problems))


def consolidate_store(path: str | Path) -> Path:
    """Write a zarr store's consolidated metadata, so that plain ``xarray.open_zarr`` opens it quietly.

    Our readers do not depend on it (they read the per-array metadata, which a later append
    cannot make stale). zarr warns that consolidated metadata is not yet part of the zarr
    format 3 specification; zarr-python and xarray read it, so the warning is silenced here.
    """
    import warnings

    import zarr

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Cc]onsolidated metadata.*", category=UserWarning)
        zarr.consolidate_metadata(str(path))
    return Path(path)


def _numbers(var: xr.DataArray, where: str) -> NDArray[np.float64]:
    values = _read(var, where)
    if values.dtype.kind not in "iuf":
        raise CampaignError(f"{where}: dtype {values.dtype} is not real numbers")
    return values.astype(np.float64, copy=False)


def _open_zarr(p: Path) -> xr.Dataset:
    # Per-array metadata, not the consolidated copy: always current, and stores written before
    # consolidation (or by other tools) open the same way.
    return xr.open_zarr(p, chunks=None, consolidated=False)


def open_campaign(path: str | Path) -> Campaign:
    """Open and validate a campaign store without loading its counts.

    Parameters
    ----------
    path : str or Path
        A zarr store written by :class:`CampaignWriter` (or any tool following the schema).

    Raises
    ------
    CampaignError
        Missing or inconsistent variables, dims or attributes, sizes beyond the stated bounds, or
        a damaged chunk; the message lists every problem (or names the variable).

    Examples
    --------
    >>> c = open_campaign("campaign.zarr")  # doctest: +SKIP
    >>> c.n_samples, c.cube_shape  # doctest: +SKIP
    """
    p = Path(path)
    if not p.exists():
        raise CampaignError(
            f"{p}: no such campaign store; create one with 'hyperdrive campaign build' (recordings) or 'hyperdrive simulate campaign'"
        )
    if p.is_dir():
        regular_tree(p, CampaignError, "campaign store")
    else:
        regular_file(p, CampaignError, "campaign store")
    try:
        ds = _open_zarr(p)
    except Exception as exc:  # zarr raises many unrelated types for a damaged store
        raise CampaignError(f"{p}: cannot open as zarr ({type(exc).__name__}: {exc})") from None
    problems = _stored_sizes(p, ds)
    if problems:
        raise CampaignError(f"{p}: not a valid campaign store: " + "; ".join(problems))
    _validate(ds, str(p))
    return Campaign(p, ds)


class CampaignWriter:
    """Stream samples into a new campaign store (bounded memory).

    Parameters
    ----------
    path : str or Path
        Zarr store to create (must not exist unless ``overwrite``).
    camera_dark_counts : (n_dark, rows, cols, bands) array [counts]
    spectrometer_dark_counts : (n_dark, n_pixels) array [counts]
    band_wavelength_nm : (bands,) array [nm]
    spectrometer_wavelength_nm : (n_pixels,) array [nm]
    attrs : dict
        Must hold ``camera``, ``spectrometer``, ``camera_saturation_count`` and
        ``spectrometer_saturation_count``; may hold anything JSON-serialisable.
    static_truth : dict of name → array, optional
        ``truth_pixel_gain``, ``truth_dark_offset`` and optionally ``truth_dark_current`` (row, col, band).
    dark_metadata : dict of name → array, optional
        Any of :data:`OPTIONAL_DARK_VARIABLES`, one value per dark capture [ms, °C].
    dark_variables : dict of name → (dim, array), optional
        Other per-dark variables kept with their dtype, ``dim`` being ``camera_dark_sample`` or
        ``spectrometer_dark_sample`` (e.g. the capture times of built stores).
    sample_chunk : int
        Samples per zarr chunk along ``sample``.
    fast_compression : bool
        Compress ``camera_counts`` with Blosc (LZ4 level 1, byte shuffle) instead of zarr's
        default zstd: about 3–4× faster to write and faster to read, files about the same size
        (measured on noisy synthetic counts). Readers need nothing new. Built stores use it.

    Use :meth:`append` for each block of samples, then :meth:`close` (or a ``with`` block).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        camera_dark_counts: ArrayLike,
        spectrometer_dark_counts: ArrayLike,
        band_wavelength_nm: ArrayLike,
        spectrometer_wavelength_nm: ArrayLike,
        attrs: dict[str, object],
        static_truth: dict[str, ArrayLike] | None = None,
        dark_variables: Mapping[str, tuple[str, ArrayLike]] | None = None,
        sample_chunk: int = 16,
        overwrite: bool = False,
        fast_compression: bool = False,
        dark_metadata: Mapping[str, ArrayLike] | None = None,
    ) -> None:
        self.path = Path(path)
        self._fast = bool(fast_compression)
        if self.path.exists() and not overwrite:
            raise CampaignError(
                f"{self.path}: already exists; pass overwrite=True (CLI: --overwrite) or choose another path"
            )
        missing = [a for a in REQUIRED_ATTRS if a not in attrs]
        if missing:
            raise InputError(f"campaign attrs lack {missing}")
        cam_dark = np.asarray(camera_dark_counts)
        spec_dark = np.asarray(spectrometer_dark_counts)
        if cam_dark.ndim != 4 or spec_dark.ndim != 2:
            raise InputError(
                f"dark counts must be (n, row, col, band) and (n, spectral_pixel), got {cam_dark.shape} and {spec_dark.shape}"
            )
        self._shape = cam_dark.shape[1:]
        self._n_pixels = spec_dark.shape[1]
        self._chunk = int(sample_chunk)
        self._n = 0
        self._static: dict[str, ArrayLike] = dict(static_truth or {})
        static_dims = {**OPTIONAL_TRUTH_VARIABLES, **OPTIONAL_DARK_CURRENT_TRUTH}
        meta = dict(dark_metadata or {})
        n_dark = {"camera_dark_sample": cam_dark.shape[0], "spectrometer_dark_sample": spec_dark.shape[0]}
        for k, v in meta.items():
            if k not in OPTIONAL_DARK_VARIABLES:
                raise InputError(f"unknown dark metadata {k!r}; choose among {sorted(OPTIONAL_DARK_VARIABLES)}")
            dim = OPTIONAL_DARK_VARIABLES[k][0]
            if np.shape(v) != (n_dark[dim],):
                raise InputError(f"{k} must hold one value per dark capture ({n_dark[dim]},), got {np.shape(v)}")
        self._base = xr.Dataset(
            {
                "camera_dark_counts": (("camera_dark_sample", "row", "col", "band"), cam_dark),
                "spectrometer_dark_counts": (("spectrometer_dark_sample", "spectral_pixel"), spec_dark),
                **{k: (static_dims[k], np.asarray(v, dtype=np.float32)) for k, v in self._static.items()},
                **{k: (OPTIONAL_DARK_VARIABLES[k], np.asarray(v, dtype=np.float64)) for k, v in meta.items()},
                **{k: ((dim,), np.asarray(v)) for k, (dim, v) in (dark_variables or {}).items()},
            },
            coords={
                "band_wavelength_nm": ("band", np.asarray(band_wavelength_nm, dtype=np.float64)),
                "spectrometer_wavelength_nm": (
                    "spectral_pixel",
                    np.asarray(spectrometer_wavelength_nm, dtype=np.float64),
                ),
            },
            attrs=dict(attrs),
        )

    def __enter__(self) -> CampaignWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def append(
        self,
        *,
        camera_counts: ArrayLike,
        spectrometer_counts: ArrayLike,
        camera_integration_time_ms: ArrayLike,
        spectrometer_integration_time_ms: ArrayLike,
        time_ns: ArrayLike,
        truth: dict[str, ArrayLike] | None = None,
        sample_variables: Mapping[str, ArrayLike] | None = None,
    ) -> None:
        """Append a block of samples.

        Parameters
        ----------
        camera_counts : (n, rows, cols, bands) array of uint16 [counts]
        spectrometer_counts : (n, n_pixels) array [counts]
        camera_integration_time_ms, spectrometer_integration_time_ms : (n,) arrays [ms]
        time_ns : (n,) int array [ns since epoch, UTC]
        truth : dict, optional
            Per-sample truth: ``truth_band_signal (n, band)``, ``truth_dark_scale (n,)`` and optionally
            ``truth_dark_current_scale (n,)``.
        sample_variables : dict, optional
            Extra ``(n,)`` variables kept with their own dtype (provenance, temperatures, ...).
        """
        cam = np.asarray(camera_counts)
        spec = np.asarray(spectrometer_counts, dtype=np.float32)
        if cam.ndim != 4 or cam.shape[1:] != self._shape:
            raise InputError(f"camera_counts must be (n, {', '.join(map(str, self._shape))}), got {cam.shape}")
        n = cam.shape[0]
        if spec.shape != (n, self._n_pixels):
            raise InputError(f"spectrometer_counts must be ({n}, {self._n_pixels}), got {spec.shape}")
        data: dict[str, tuple[tuple[str, ...], NDArray[np.generic]]] = {
            "camera_counts": (REQUIRED_VARIABLES["camera_counts"], cam.astype(np.uint16, copy=False)),
            "spectrometer_counts": (REQUIRED_VARIABLES["spectrometer_counts"], spec),
            "camera_integration_time_ms": (
                ("sample",),
                np.broadcast_to(np.asarray(camera_integration_time_ms, dtype=np.float64), (n,)).copy(),
            ),
            "spectrometer_integration_time_ms": (
                ("sample",),
                np.broadcast_to(np.asarray(spectrometer_integration_time_ms, dtype=np.float64), (n,)).copy(),
            ),
        }
        for k, v in (truth or {}).items():
            known = {**OPTIONAL_TRUTH_VARIABLES, **OPTIONAL_DARK_CURRENT_TRUTH}
            dims = known.get(k, ("sample", *tuple(f"{k}_dim{i}" for i in range(np.ndim(v) - 1))))
            data[k] = (dims, np.asarray(v, dtype=np.float32))
        for k, v in (sample_variables or {}).items():
            arr = np.asarray(v)
            if arr.shape != (n,):
                raise InputError(f"sample variable {k!r} must have shape ({n},), got {arr.shape}")
            data[k] = (("sample",), arr)
        times = np.asarray(time_ns, dtype=np.int64).astype("datetime64[ns]")
        # appending rewrites the group attributes, so every block carries them
        block = xr.Dataset(data, coords={"time": ("sample", times)}, attrs=dict(self._base.attrs))
        if self._n == 0:
            ds = xr.merge([self._base, block], combine_attrs="override")
            ds.attrs = dict(self._base.attrs)
            encoding = {
                "camera_counts": {"chunks": (self._chunk, *self._tile_chunks()), **self._codec()},
                "spectrometer_counts": {"chunks": (self._chunk * 16, self._n_pixels)},
                "time": {"units": "nanoseconds since 1970-01-01", "dtype": "int64"},
            }
            ds.to_zarr(self.path, mode="w", encoding=encoding, consolidated=False)
        else:
            block.to_zarr(self.path, append_dim="sample", consolidated=False)
        self._n += n

    def _codec(self) -> dict[str, object]:
        if not self._fast:
            return {}
        from zarr.codecs import BloscCodec

        return {"compressors": [BloscCodec(cname="lz4", clevel=1, shuffle="shuffle")]}

    def _tile_chunks(self) -> tuple[int, int, int]:
        rows, cols, bands = self._shape
        return min(rows, 64), min(cols, 128), bands

    def close(self) -> None:
        """Finish the store: consolidate its metadata and check that it opens as a valid campaign."""
        if self._n == 0:
            raise CampaignError(f"{self.path}: no samples were appended; a campaign needs at least one")
        consolidate_store(self.path)
        open_campaign(self.path)
