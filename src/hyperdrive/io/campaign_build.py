"""Build a calibration campaign store from a lab's own recordings (the paper's set *P*).

:func:`build_campaign` reads every source (:mod:`~hyperdrive.io.campaign_sources`: ROS 1/2 bags,
dataset folders, raw-frame folders), separates capped dark captures (from ``dark_sources``, or
recognised by :func:`~hyperdrive.io.campaign_qc.is_capped_cube`), pairs each camera frame with
the nearest spectrometer reading (:func:`~hyperdrive.io.pairing.pair_nearest`, bounded skew),
applies the quality control of :mod:`~hyperdrive.io.campaign_qc` and writes a store
(:mod:`hyperdrive.io.campaign` schema plus the provenance of :mod:`~hyperdrive.io.campaign_store`).

Pass 1 decodes each frame once, keeps small descriptors and stages the counts (uint16) in a raw
file of the private work folder; pass 2 writes the accepted samples, in time order, to a new
store that replaces ``out`` atomically. ``append=True`` copies the existing samples first; samples
are keyed by provenance, so a source already in adds nothing.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import atomic_path
from hyperdrive.errors import CampaignError, ConfigurationError, InputError
from hyperdrive.io.campaign import open_campaign
from hyperdrive.io.campaign_candidates import Candidate, DarkReading
from hyperdrive.io.campaign_checks import pair_and_check
from hyperdrive.io.campaign_qc import (
    QCThresholds,
    band_image,
    image_blocks,
    is_capped_cube,
    is_capped_spectrum,
    saturated_fraction,
)
from hyperdrive.io.campaign_report import BuildReport, Rejection
from hyperdrive.io.campaign_sources import (
    RecordedCube,
    RecordedSpectrum,
    SourceError,
    Unreadable,
    read_source,
    source_kind,
)
from hyperdrive.io.campaign_store import (
    DARK_VARIABLES,
    StoreSamples,
    content_hash,
    recover,
    replace_store,
    sample_key,
    store_samples,
)
from hyperdrive.io.pairing import pair_nearest, seconds_to_ns
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.spectrometer import PAIRINGS, load_spectrometer

__all__ = ["BuildReport", "Rejection", "build_campaign"]


#: the cube of a candidate's record once its counts are staged (pass 2 reads the staging file)
_NO_CUBE = np.empty((0, 0, 0), np.float32)


def _bin(cube: NDArray[np.float32], b: int) -> NDArray[np.float32]:
    if b == 1:
        return cube
    r, c = cube.shape[0] // b, cube.shape[1] // b
    return cube[: r * b, : c * b].reshape(r, b, c, b, -1).mean(axis=(1, 3), dtype=np.float64).astype(np.float32)


def _counts_u16(cube: NDArray[np.float32]) -> NDArray[np.uint16]:
    return np.clip(np.rint(cube), 0, 65535).astype(np.uint16)


def _nan(v: float | None) -> float:
    return float("nan") if v is None else float(v)


class _Builder:
    def __init__(self, camera: str, thresholds: QCThresholds, binning: int, t_cam: float | None, report: BuildReport):
        self.camera = camera
        self.model = load_camera(camera)
        self.spec_model = load_spectrometer(PAIRINGS[camera])
        self.q = thresholds
        self.binning = binning
        self.t_cam = t_cam
        self.report = report
        self.candidates: list[Candidate] = []
        self.n_staged = 0  # cubes in the staging file (candidate slots)
        self.has_dark_sources = False
        self.spectra: list[RecordedSpectrum] = []
        # dark-looking readings of the main sources, and times of the white camera frames there
        self.maybe_dark: list[DarkReading] = []
        self.white_times: list[int] = []
        self.darks: dict[str, list[DarkReading]] = {"camera": [], "spectrometer": []}
        self.hashes: dict[int, str] = {}  # content hash → provenance key of the first frame
        self.shape: tuple[int, int, int] | None = None
        self.extra_attrs: dict[str, float] = {}  # site and panel geometry given to the build

    def _reject(self, rec: RecordedCube | Unreadable, reason: str, detail: str) -> None:
        ts = rec.timestamp_ns if isinstance(rec, RecordedCube) else None
        self.report.rejections.append(Rejection(rec.source, rec.entry, rec.message_time_ns, ts, reason, detail))

    def _ignore(self, what: str) -> None:
        self.report.ignored[what] = self.report.ignored.get(what, 0) + 1

    def _cam_time(self, rec: RecordedCube) -> float:
        t = rec.integration_time_ms if rec.integration_time_ms is not None else self.t_cam
        if t is None or not t > 0:
            raise SourceError(
                f"{rec.source}: {rec.entry} does not record the camera integration time; "
                "pass camera_integration_time_ms (CLI: --camera-integration-time-ms)"
            )
        return float(t)

    def resolve_darks(self, max_skew_s: float) -> None:
        """Dark-looking frames and readings of the main sources: darks, or samples of a dim light.

        Darks are taken with both caps on. A dark-looking camera frame within ``max_skew_s`` of a
        white (not dark-looking) reading, or a dark-looking reading within ``max_skew_s`` of a white
        frame, belongs to a sample (dawn, dusk, a cloud edge) that the quality control judges.
        """
        limit_ns = seconds_to_ns(max_skew_s)
        white_cubes = np.sort(np.asarray(self.white_times, dtype=np.int64))
        white_spectra = np.sort(np.asarray([r.timestamp_ns for r in self.spectra], dtype=np.int64))

        def near(t: int, times: NDArray[np.int64]) -> bool:
            return bool(pair_nearest([t], times, max_skew_ns=limit_ns).index[0] >= 0)

        for dk in self.maybe_dark:
            assert isinstance(dk.rec, RecordedSpectrum)
            if near(dk.rec.timestamp_ns, white_cubes):
                self.spectra.append(dk.rec)
            else:
                self.darks["spectrometer"].append(dk)
        self.maybe_dark = []
        self.spectra.sort(key=lambda r: r.timestamp_ns)
        kept = []
        for c in self.candidates:
            if c.dark_look is not None and not near(c.rec.timestamp_ns, white_spectra):
                assert c.counts is not None
                self.darks["camera"].append(DarkReading(c.rec, c.counts, self._cam_time(c.rec), c.dark_look))
            else:
                c.counts = None
                kept.append(c)
        self.candidates = kept

    def _check_shape(self, cube: NDArray[np.generic], rec: RecordedCube) -> None:
        if self.shape is None:
            self.shape = (int(cube.shape[0]), int(cube.shape[1]), int(cube.shape[2]))
        elif tuple(cube.shape) != self.shape:
            raise SourceError(
                f"{rec.source}: {rec.entry} has a {cube.shape} cube, earlier frames {self.shape}; "
                "build one campaign from one camera setup (same binning and region)"
            )

    def read(self, path: Path, *, dark: bool, staging: Any, existing: set[str], seen: set[str]) -> None:
        tally = {"cubes": 0, "spectra": 0, "unreadable": 0}
        self.report.sources.append({"path": str(path), "kind": source_kind(path), "darks": dark, "read": tally})
        sat_cam = float(self.model.saturation_value)
        sat_spec = float(self.spec_model.saturation_count)
        for rec in read_source(path, camera=self.camera):
            if isinstance(rec, Unreadable):
                tally["unreadable"] += 1
                self._reject(rec, "unreadable", rec.reason)
                continue
            if isinstance(rec, RecordedSpectrum):
                if rec.counts.size != self.spec_model.n_pixels:
                    self._ignore("spectrum_of_other_size")
                    continue
                tally["spectra"] += 1
                capped, why = is_capped_spectrum(rec.counts, sat_spec, self.q)
                capped = capped and not self.has_dark_sources
                if dark or capped:
                    t_s = rec.integration_time_ms or self.spec_model.default_integration_time_ms
                    how = "dark source" if dark else f"recognised: {why}"
                    dk = DarkReading(rec, np.asarray(rec.counts, np.float32), float(t_s), how)
                    (self.darks["spectrometer"] if dark else self.maybe_dark).append(dk)
                else:
                    self.spectra.append(rec)
                continue
            if rec.camera != self.camera:
                self._ignore(f"cube_of_{rec.camera or 'unknown'}_camera")
                continue
            tally["cubes"] += 1
            counts = _counts_u16(_bin(rec.cube, self.binning))
            self._check_shape(counts, rec)
            sat = float(rec.saturation_count or sat_cam)
            image = band_image(counts)  # once per frame: dark rule, panel shape and brightness use it
            capped, why = is_capped_cube(counts, sat, self.q, image=image)
            # with dark recordings given, the main sources hold samples only (a dim white can look capped)
            capped = capped and not self.has_dark_sources
            if dark:
                self.darks["camera"].append(DarkReading(rec, counts, self._cam_time(rec), "dark source"))
                continue
            if not capped:
                self.white_times.append(rec.timestamp_ns)
            digest = content_hash(counts)
            key = sample_key(rec.source, rec.entry, rec.message_time_ns)
            if key in existing or key in seen:
                self.report.n_already_in += 1
                self.hashes.setdefault(digest, key)
                continue
            seen.add(key)
            self._cam_time(rec)
            if digest in self.hashes:
                self._reject(rec, "duplicate", f"same counts as {self.hashes[digest]}")
                continue
            self.hashes[digest] = key
            staging.write(counts.data.cast("B"))
            self.n_staged += 1
            self.candidates.append(
                Candidate(
                    # the cube is in the staging file now: a candidate keeps its record without it, so
                    # memory does not grow with the samples (a full-size VNIR cube is 8.4 MB of float32)
                    replace(rec, cube=_NO_CUBE),
                    self.n_staged - 1,
                    saturated_fraction(rec.cube, sat),
                    image_blocks(image),
                    float(image.mean()),
                    digest,
                    dark_look=f"recognised: {why}" if capped else None,
                    counts=counts if capped else None,
                )
            )


def _store_darks(store: StoreSamples | None, builder: _Builder, existing_ds: Any) -> dict[str, Any]:
    """Dark arrays and variables (existing first, then new, deduplicated by provenance)."""
    out: dict[str, Any] = {}
    for kind in ("camera", "spectrometer"):
        arrays: list[NDArray[np.generic]] = []
        prov: list[str] = []
        vars_: dict[str, list[Any]] = {k: [] for k in DARK_VARIABLES}
        if store is not None:
            arrays.extend(np.asarray(existing_ds[f"{kind}_dark_counts"].values))
            prov.extend(store.dark_provenance[kind])
            for k in DARK_VARIABLES:
                vars_[k].extend(store.darks[kind][k].tolist())
        for dk in builder.darks[kind]:
            rec = dk.rec
            key = sample_key(rec.source, rec.entry, rec.message_time_ns)
            if key in prov:
                continue
            arrays.append(dk.data)
            prov.append(key)
            vars_["integration_time_ms"].append(dk.integration_time_ms)
            vars_["temperature_c"].append(_nan(rec.temperature_c))
            vars_["time_ns"].append(int(rec.timestamp_ns))
            builder.report.darks.append(
                {
                    "kind": kind,
                    "source": rec.source,
                    "entry": rec.entry,
                    "time_ns": int(rec.timestamp_ns),
                    "integration_time_ms": dk.integration_time_ms,
                    "temperature_c": rec.temperature_c,
                    "how": dk.how,
                }
            )
        if not arrays:
            raise SourceError(
                f"no {kind} dark captures in the sources or the store; record capped darks and pass them with "
                "dark_sources (CLI: --dark SOURCE)"
            )
        out[kind] = (np.stack(arrays), prov, {k: np.asarray(v, dtype=DARK_VARIABLES[k]) for k, v in vars_.items()})
    return out


def build_campaign(
    sources: Sequence[str | Path],
    *,
    camera: str,
    out: str | Path,
    dark_sources: Sequence[str | Path] = (),
    append: bool = False,
    max_skew_s: float = 1.0,
    min_interval_s: float | None = None,
    report: str | Path | None = None,
    camera_integration_time_ms: float | None = None,
    binning: int = 1,
    thresholds: QCThresholds | None = None,
    site: tuple[float, float] | tuple[float, float, float] | None = None,
    panel_sky_view: float | None = None,
) -> BuildReport:
    """Build (or extend) a campaign store from recordings.

    Parameters
    ----------
    sources : sequence of path
        ROS 1 ``.bag`` files, ROS 2 bag folders (sqlite3 / MCAP), dataset folders, raw-frame folders.
    camera : {"vnir", "swir"}
        Camera to calibrate; its spectrometer follows ``PAIRINGS``.
    out : path
        Zarr store to write.
    dark_sources : sequence of path
        Recordings of capped darks (every frame and reading in them is a dark).
    append : bool
        Add to an existing store of the same camera (samples already in are skipped).
    max_skew_s : float
        Largest camera–spectrometer time difference [s].
    min_interval_s : float, optional
        Keep at most one sample per this interval [s] (earliest wins).
    report : path, optional
        Also write the report as JSON.
    camera_integration_time_ms : float, optional
        Integration time for sources that do not record it (bags) [ms].
    binning : int
        Spatial block-mean binning of every cube (rows, cols // binning).
    thresholds : QCThresholds, optional
    site : (latitude_deg, longitude_deg[, altitude_m]), optional
        Where the campaign was recorded [deg north, deg east, m]: stored as ``site_latitude_deg`` …, so
        training fits the tile's attitude and whole-sky correction (:mod:`~hyperdrive.calibration.attitude`).
    panel_sky_view : float, optional
        Sky view of the white panel under the sensor head during the campaign [0–1], ``1 − A / (π d²)``
        for a head of area A [m²] at d [m] above the panel; stored as ``camera_target_sky_view`` so
        training brings the panel to a white under the whole sky (:mod:`~hyperdrive.calibration.panel`).

    Returns
    -------
    BuildReport

    Raises
    ------
    SourceError, BagError, DatasetError
        A source cannot be used; no spectrometer reading in range; no darks.
    CampaignError
        ``out`` exists without ``append``; the store to append to is of another camera or shape.
    """
    if camera not in PAIRINGS:
        raise ConfigurationError(f"unknown camera {camera!r}; choose one of {sorted(PAIRINGS)}")
    if not sources:
        raise InputError("no sources given; pass at least one recording")
    if not (np.isfinite(max_skew_s) and max_skew_s >= 0):
        raise InputError(f"max_skew_s={max_skew_s} must be a finite number ≥ 0 [s]")
    if min_interval_s is not None and not min_interval_s > 0:
        raise InputError(f"min_interval_s={min_interval_s} must be > 0 [s]")
    if int(binning) != binning or binning < 1:
        raise InputError(f"binning must be an integer ≥ 1, got {binning}")
    geometry = _site_attrs(site, panel_sky_view)
    q = thresholds or QCThresholds()
    target = Path(out)
    recover(target)
    existing_c = None
    if target.exists():
        if not append:
            raise CampaignError(
                f"{target}: already exists; pass append=True (CLI: --append) to add to it or choose another path"
            )
        existing_c = open_campaign(target)
        if existing_c.camera != camera:
            raise CampaignError(f"{target}: is a {existing_c.camera} campaign; cannot append {camera} recordings to it")
    store = store_samples(existing_c) if existing_c is not None else None
    existing = set(store.keys) if store is not None else set()
    rep = BuildReport(
        out=str(target),
        camera=camera,
        thresholds=q.to_dict(),
        n_existing=existing_c.n_samples if existing_c is not None else 0,
    )
    b = _Builder(camera, q, int(binning), camera_integration_time_ms, rep)
    b.extra_attrs = geometry
    if existing_c is not None and store is not None:
        b.shape = existing_c.cube_shape
        for key, h in zip(store.keys, store.variables["content_hash"], strict=True):
            if h:
                b.hashes.setdefault(int(h), key)
    for p in [*sources, *dark_sources]:
        source_kind(p)  # fail early, before any decoding
    with replace_store(target) as work:
        seen: set[str] = set()
        b.has_dark_sources = bool(dark_sources)
        with (work / "staging.u16").open("wb") as staging:
            for p in sources:
                b.read(Path(p).resolve(), dark=False, staging=staging, existing=existing, seen=seen)
            for p in dark_sources:
                b.read(Path(p).resolve(), dark=True, staging=staging, existing=existing, seen=seen)
        if b.shape is None:
            raise SourceError(f"no {camera} camera frames in {', '.join(map(str, sources))}")
        b.resolve_darks(max_skew_s)
        darks = _store_darks(store, b, existing_c.dataset if existing_c is not None else None)
        accepted = pair_and_check(b, darks, max_skew_s, min_interval_s, existing_c)
        rep.n_added = len(accepted)
        rep.n_samples = rep.n_existing + rep.n_added
        if rep.n_samples == 0:
            raise SourceError(f"no sample passed the quality control ({rep.summary()})")
        _write(work, b, accepted, darks, store, existing_c)
    if report is not None:
        with atomic_path(report) as tmp:  # a kill never leaves half a report
            tmp.write_text(json.dumps(rep.to_dict(), indent=1, default=str), encoding="utf-8")
    return rep


def _site_attrs(site: Any, panel_sky_view: float | None) -> dict[str, float]:
    """Store attributes of the recording site and the panel's sky view; a one-line error for bad values."""
    out: dict[str, float] = {}
    if site is not None:
        values = tuple(site)
        if len(values) not in (2, 3) or not all(np.isfinite(float(v)) for v in values):
            raise ConfigurationError(f"site must be (latitude_deg, longitude_deg[, altitude_m]) numbers, got {site!r}")
        lat, lon = float(values[0]), float(values[1])
        if abs(lat) > 90 or abs(lon) > 180:
            raise ConfigurationError(
                f"site latitude must be within ±90° and longitude ±180° (east positive), got {lat}, {lon}"
            )
        out.update({"site_latitude_deg": lat, "site_longitude_deg": lon})
        if len(values) == 3:
            out["site_altitude_m"] = float(values[2])
    if panel_sky_view is not None:
        from hyperdrive.calibration.panel import PANEL_SKY_VIEW_ATTR, validate_panel_sky_view

        out[PANEL_SKY_VIEW_ATTR] = validate_panel_sky_view(panel_sky_view)
    return out


def _write(
    work: Path,
    b: _Builder,
    accepted: list[Candidate],
    darks: dict[str, Any],
    store: StoreSamples | None,
    existing_c: Any,
) -> None:
    from hyperdrive.io.campaign_writeout import write_built_store

    write_built_store(work, b, accepted, darks, store, existing_c)
