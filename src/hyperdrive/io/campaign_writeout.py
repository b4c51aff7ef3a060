"""Pass 2 of a campaign build: write existing and accepted samples, in time order, to a new store."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.io.campaign import Campaign, CampaignWriter
from hyperdrive.io.campaign_qc import REASONS
from hyperdrive.io.campaign_store import SAMPLE_VARIABLES, StoreSamples, split_dark_variables

if TYPE_CHECKING:
    from hyperdrive.io.campaign_candidates import BuildState, Candidate

__all__ = ["write_built_store"]

_BLOCK = 16
#: samples per append call (a multiple of _BLOCK: fewer store updates, memory ≤ _WRITE × cube size)
_WRITE = 2 * _BLOCK


def _table(values: list[str]) -> tuple[list[str], NDArray[np.int32]]:
    index: dict[str, int] = {}
    out = np.empty(len(values), np.int32)
    for i, v in enumerate(values):
        out[i] = index.setdefault(v, len(index))
    return list(index), out


def write_built_store(
    work: Path,
    b: BuildState,
    accepted: list[Candidate],
    darks: dict[str, Any],
    store: StoreSamples | None,
    existing: Campaign | None,
) -> Path:
    """Write ``work/store`` from the existing store (may be None) and the staged accepted samples."""
    rows, cols, bands = b.shape  # type: ignore[misc]
    staged = (
        np.memmap(work / "staging.u16", dtype=np.uint16, mode="r", shape=(b.n_staged, rows, cols, bands))
        if b.n_staged
        else None
    )
    # one row per output sample: (time, origin 0 = existing / 1 = new, index)
    order: list[tuple[int, int, int]] = []
    if existing is not None:
        order += [(int(t), 0, i) for i, t in enumerate(existing.time_ns)]
    order += [(c.rec.timestamp_ns, 1, k) for k, c in enumerate(accepted)]
    order.sort()
    sources: list[str] = []
    entries: list[str] = []
    sv: dict[str, list[Any]] = {k: [] for k in SAMPLE_VARIABLES}
    times, t_cam, t_spec = [], [], []
    ds_old = existing.dataset if existing is not None else None
    for t, origin, i in order:
        times.append(t)
        if origin == 0:
            assert store is not None
            sources.append(store.sources[i])
            entries.append(store.entries[i])
            for k in SAMPLE_VARIABLES:
                sv[k].append(store.variables[k][i])
        else:
            c = accepted[i]
            assert c.spectrum is not None
            sources.append(c.rec.source)
            entries.append(c.rec.entry)
            sv["provenance_message_time_ns"].append(c.rec.message_time_ns)
            sv["spectrometer_time_ns"].append(c.spectrum.timestamp_ns)
            sv["camera_temperature_c"].append(np.nan if c.rec.temperature_c is None else c.rec.temperature_c)
            sv["camera_gain"].append(np.nan if c.rec.gain is None else c.rec.gain)
            sv["spectrometer_temperature_c"].append(
                np.nan if c.spectrum.temperature_c is None else c.spectrum.temperature_c
            )
            sv["content_hash"].append(c.digest)
            sv["camera_mean_counts"].append(c.mean)
    src_table, src_idx = _table(sources)
    ent_table, ent_idx = _table(entries)
    old_t_cam = existing.load_small("camera_integration_time_ms") if existing is not None else None
    old_t_spec = existing.load_small("spectrometer_integration_time_ms") if existing is not None else None
    old_spec = existing.load_small("spectrometer_counts") if existing is not None else None
    for _, origin, i in order:
        if origin == 0:
            assert old_t_cam is not None
            assert old_t_spec is not None
            t_cam.append(float(old_t_cam[i]))
            t_spec.append(float(old_t_spec[i]))
        else:
            c = accepted[i]
            assert c.spectrum is not None
            t_cam.append(b._cam_time(c.rec))
            t_spec.append(float(c.spectrum.integration_time_ms or b.spec_model.default_integration_time_ms))
    attrs: dict[str, object] = dict(existing.dataset.attrs) if existing is not None else {}
    counts = {r: int(v) for r, v in dict(attrs.get("build_rejection_counts", {}) or {}).items()}  # type: ignore[call-overload]
    for reason, v in b.report.counts.items():
        counts[reason] = counts.get(reason, 0) + v
    history = list(attrs.get("build_history", []) or [])  # type: ignore[call-overload]
    history.append(
        {
            "built_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "sources": [s["path"] for s in b.report.sources],
            "added": len(accepted),
            "rejected": {k: v for k, v in b.report.counts.items() if v},
        }
    )
    attrs.update(
        {
            "camera": b.camera,
            "spectrometer": b.spec_model.name,
            "camera_saturation_count": int(b.model.saturation_value),
            "spectrometer_saturation_count": int(b.spec_model.saturation_count),
            "built_from_recordings": True,
            "binning": int(b.binning),
            "provenance_sources": src_table,
            "provenance_entries": ent_table,
            "camera_dark_provenance": darks["camera"][1],
            "spectrometer_dark_provenance": darks["spectrometer"][1],
            "build_rejection_counts": {r: counts.get(r, 0) for r in dict.fromkeys([*REASONS, *counts])},
            "build_history": history,
            **getattr(b, "extra_attrs", {}),
        }
    )
    cam_d, _, cam_vars = darks["camera"]
    spec_d, _, spec_vars = darks["spectrometer"]
    dark_vars: dict[str, tuple[str, Any]] = {}
    for k, v in cam_vars.items():
        dark_vars[f"camera_dark_{k}"] = ("camera_dark_sample", v)
    for k, v in spec_vars.items():
        dark_vars[f"spectrometer_dark_{k}"] = ("spectrometer_dark_sample", v)
    dark_meta, dark_rest = split_dark_variables(dark_vars)
    writer = CampaignWriter(
        work / "store",
        camera_dark_counts=np.asarray(cam_d, np.uint16),
        spectrometer_dark_counts=np.asarray(spec_d, np.float32),
        band_wavelength_nm=b.model.wavelength_nm,
        spectrometer_wavelength_nm=b.spec_model.wavelength_nm,
        attrs=attrs,
        dark_metadata=dark_meta,
        dark_variables=dark_rest,
        sample_chunk=_BLOCK,
        fast_compression=True,
    )
    sv["provenance_source"] = list(src_idx)
    sv["provenance_entry"] = list(ent_idx)
    old_cube = ds_old["camera_counts"] if ds_old is not None else None
    for start in range(0, len(order), _WRITE):
        part = order[start : start + _WRITE]
        cubes = np.empty((len(part), rows, cols, bands), np.uint16)
        spec = np.empty((len(part), b.spec_model.n_pixels), np.float32)
        old_pos = [pos for pos, (_, o, _) in enumerate(part) if o == 0]
        if old_pos:
            assert old_cube is not None
            assert old_spec is not None
            idx = [part[pos][2] for pos in old_pos]
            cubes[old_pos] = np.asarray(old_cube.isel(sample=idx).values)
            spec[old_pos] = old_spec[idx]
        for pos, (_, o, i) in enumerate(part):
            if o == 1:
                c = accepted[i]
                assert staged is not None
                assert c.spectrum is not None
                cubes[pos] = staged[c.slot]
                spec[pos] = c.spectrum.counts
        sl = slice(start, start + len(part))
        writer.append(
            camera_counts=cubes,
            spectrometer_counts=spec,
            camera_integration_time_ms=np.asarray(t_cam[sl]),
            spectrometer_integration_time_ms=np.asarray(t_spec[sl]),
            time_ns=np.asarray(times[sl], np.int64),
            sample_variables={k: np.asarray(v[sl], dtype=SAMPLE_VARIABLES[k]) for k, v in sv.items()},
        )
    writer.close()
    del staged
    return work / "store"
