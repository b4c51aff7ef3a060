"""Inspect and merge campaign stores (``hyperdrive campaign info`` / ``merge``).

Days and hours in :func:`campaign_info` are UTC calendar days and hours of the sample times.
The irradiance range is the spectrometer's dark-subtracted mean count rate [counts/ms], the
quantity the white models scale with.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from hyperdrive.errors import CampaignError
from hyperdrive.io.campaign import Campaign, CampaignWriter, open_campaign
from hyperdrive.io.campaign_store import (
    DARK_VARIABLES,
    SAMPLE_VARIABLES,
    recover,
    replace_store,
    split_dark_variables,
    store_samples,
)

__all__ = ["campaign_info", "format_info", "merge_campaigns", "plot_coverage"]

_BLOCK = 16


def _range(values: np.ndarray) -> list[float] | None:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return None if v.size == 0 else [float(v.min()), float(v.max())]


def campaign_info(path: str | Path) -> dict[str, Any]:
    """Summary of a campaign store (small variables only; no cube is read).

    Returns
    -------
    dict
        ``n_samples``, ``camera``, ``spectrometer``, ``cube_shape``, ``samples_per_day``
        (UTC date → n), ``samples_per_hour`` (UTC hour → n), ``camera_integration_time_ms`` and
        ``spectrometer_integration_time_ms`` (value → n) [ms], ``samples_per_day_hour``
        (date → hour → n), ``camera_temperature_c`` (min, max)
        [°C], ``irradiance_counts_per_ms`` (min, max), ``darks`` and ``rejection_counts``.
    """
    c = open_campaign(path)
    ds = c.dataset
    t = c.time_ns.astype("datetime64[ns]")
    day_of = [str(d) for d in t.astype("datetime64[D]")]
    hour_of = [int(h) for h in (t.astype("datetime64[h]") - t.astype("datetime64[D]")).astype(np.int64)]
    days, hours = Counter(day_of), Counter(hour_of)
    per_day_hour: dict[str, dict[int, int]] = {}
    for d, h in zip(day_of, hour_of, strict=True):
        per_day_hour.setdefault(d, {})
        per_day_hour[d][h] = per_day_hour[d].get(h, 0) + 1
    temp_var = "camera_temperature_c" if "camera_temperature_c" in ds else "truth_camera_temperature_c"
    spec = c.load_small("spectrometer_counts").astype(np.float64)
    dark = float(np.asarray(ds["spectrometer_dark_counts"].values, np.float64).mean())
    rate = (spec.mean(axis=1) - dark) / c.load_small("spectrometer_integration_time_ms")
    darks: dict[str, Any] = {}
    store = store_samples(c)
    for kind in ("camera", "spectrometer"):
        v = store.darks[kind]
        darks[kind] = {
            "n": int(ds.sizes[f"{kind}_dark_sample"]),
            "integration_time_ms": sorted({float(x) for x in v["integration_time_ms"]}),
            "temperature_c": _range(v["temperature_c"]),
        }
    return {
        "path": str(c.path),
        "camera": c.camera,
        "spectrometer": c.spectrometer,
        "n_samples": c.n_samples,
        "cube_shape": list(c.cube_shape),
        "samples_per_day": dict(sorted(days.items())),
        "samples_per_hour": dict(sorted(hours.items())),
        "samples_per_day_hour": {d: dict(sorted(v.items())) for d, v in sorted(per_day_hour.items())},
        "camera_integration_time_ms": dict(Counter(float(x) for x in c.load_small("camera_integration_time_ms"))),
        "spectrometer_integration_time_ms": dict(
            Counter(float(x) for x in c.load_small("spectrometer_integration_time_ms"))
        ),
        "camera_temperature_c": _range(ds[temp_var].values) if temp_var in ds else None,
        "irradiance_counts_per_ms": _range(rate),
        "darks": darks,
        "rejection_counts": dict(ds.attrs.get("build_rejection_counts", {}) or {}),
    }


def format_info(info: dict[str, Any]) -> str:
    """Human-readable lines of :func:`campaign_info`."""

    def rng(v: list[float] | None, unit: str) -> str:
        return "unknown" if v is None else f"{v[0]:.4g} – {v[1]:.4g} {unit}"

    lines = [
        f"{info['path']}: {info['n_samples']} samples, {info['camera']} + {info['spectrometer']}, cube {'×'.join(map(str, info['cube_shape']))}",
        "samples per day (UTC): " + ", ".join(f"{d} {n}" for d, n in info["samples_per_day"].items()),
        "samples per hour (UTC): " + ", ".join(f"{h:02d}h {n}" for h, n in info["samples_per_hour"].items()),
        *(
            f"  {d}: " + " ".join(f"{h:02d}h×{n}" for h, n in by_hour.items())
            for d, by_hour in info["samples_per_day_hour"].items()
        ),
        "camera integration times: "
        + ", ".join(f"{t:g} ms ×{n}" for t, n in info["camera_integration_time_ms"].items()),
        "spectrometer integration times: "
        + ", ".join(f"{t:g} ms ×{n}" for t, n in info["spectrometer_integration_time_ms"].items()),
        f"camera temperature: {rng(info['camera_temperature_c'], '°C')}",
        f"irradiance (spectrometer): {rng(info['irradiance_counts_per_ms'], 'counts/ms')}",
    ]
    for kind, d in info["darks"].items():
        times = ", ".join(f"{t:g}" for t in d["integration_time_ms"])
        lines.append(f"{kind} darks: {d['n']} at {times} ms, temperature {rng(d['temperature_c'], '°C')}")
    rej = info["rejection_counts"]
    lines.append("rejected at build: " + (", ".join(f"{k} {v}" for k, v in rej.items()) if rej else "not recorded"))
    return "\n".join(lines)


def plot_coverage(path: str | Path, out: str | Path) -> Path:
    """PNG of the samples over the day (UTC hour), one row per day (needs the ``[report]`` extra)."""
    from hyperdrive._extras import import_extra

    matplotlib = import_extra("matplotlib", "report")

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = open_campaign(path)
    t = c.time_ns.astype("datetime64[ns]")
    day = t.astype("datetime64[D]")
    hour = (t - day).astype(np.int64) / 3.6e12
    names = sorted({str(d) for d in day})
    fig, ax = plt.subplots(figsize=(8, 1 + 0.5 * len(names)))
    for k, name in enumerate(names):
        sel = day == np.datetime64(name)
        ax.plot(hour[sel], np.full(int(sel.sum()), k), "|", markersize=14)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlim(0, 24)
    ax.set_xlabel("hour of day (UTC)")
    ax.set_title(f"{c.path.name}: {c.n_samples} samples")
    fig.tight_layout()
    target = Path(out)
    fig.savefig(target, dpi=100)
    plt.close(fig)
    return target


def _check_compatible(a: Campaign, b: Campaign) -> None:
    problems = []
    if a.camera != b.camera:
        problems.append(f"cameras differ ({a.camera} vs {b.camera})")
    if a.cube_shape != b.cube_shape:
        problems.append(f"cube shapes differ ({a.cube_shape} vs {b.cube_shape})")
    if a.spectrometer_wavelength_nm.shape != b.spectrometer_wavelength_nm.shape:
        problems.append("spectrometers differ")
    if problems:
        raise CampaignError(f"cannot merge {a.path} and {b.path}: " + "; ".join(problems))


def merge_campaigns(a: str | Path, b: str | Path, out: str | Path) -> Campaign:
    """Merge two stores of one camera into ``out`` (samples keyed by provenance; ``a`` wins ties).

    Samples are written in time order; darks of both are kept (deduplicated by provenance).
    Simulation truth variables are not carried over.

    Raises
    ------
    CampaignError
        ``out`` exists, or the stores are of different cameras, cube shapes or spectrometers.
    """
    target = Path(out)
    recover(target)
    if target.exists():
        raise CampaignError(f"{target}: already exists; choose another path for the merged store")
    ca, cb = open_campaign(a), open_campaign(b)
    _check_compatible(ca, cb)
    stores = [store_samples(ca), store_samples(cb)]
    seen: set[str] = set()
    order: list[tuple[int, int, int]] = []
    for o, (c, s) in enumerate(zip((ca, cb), stores, strict=True)):
        for i, (key, t) in enumerate(zip(s.keys, c.time_ns, strict=True)):
            if key not in seen:
                seen.add(key)
                order.append((int(t), o, i))
    order.sort()
    dark_arrays: dict[str, list[Any]] = {"camera": [], "spectrometer": []}
    dark_prov: dict[str, list[str]] = {"camera": [], "spectrometer": []}
    dark_vars: dict[str, list[Any]] = {}
    for c, s in zip((ca, cb), stores, strict=True):
        for kind in ("camera", "spectrometer"):
            arr = np.asarray(c.dataset[f"{kind}_dark_counts"].values)
            for j, key in enumerate(s.dark_provenance[kind]):
                if key in dark_prov[kind]:
                    continue
                dark_prov[kind].append(key)
                dark_arrays[kind].append(arr[j])
                for name in DARK_VARIABLES:
                    dark_vars.setdefault(f"{kind}_dark_{name}", []).append(s.darks[kind][name][j])
    sources = [stores[o].sources[i] for _, o, i in order]
    entries = [stores[o].entries[i] for _, o, i in order]
    src_table = list(dict.fromkeys(sources))
    ent_table = list(dict.fromkeys(entries))
    src_pos = {s: k for k, s in enumerate(src_table)}
    ent_pos = {e: k for k, e in enumerate(ent_table)}
    attrs = {k: v for k, v in ca.dataset.attrs.items() if not k.startswith(("simulat", "truth"))}
    counts = dict(ca.dataset.attrs.get("build_rejection_counts", {}) or {})
    for k, v in dict(cb.dataset.attrs.get("build_rejection_counts", {}) or {}).items():
        counts[k] = int(counts.get(k, 0)) + int(v)
    attrs.update(
        {
            "provenance_sources": src_table,
            "provenance_entries": ent_table,
            "camera_dark_provenance": dark_prov["camera"],
            "spectrometer_dark_provenance": dark_prov["spectrometer"],
            "build_rejection_counts": counts,
            "merged_from": [str(ca.path), str(cb.path)],
        }
    )
    dark_meta, dark_rest = split_dark_variables(
        {
            k: (("camera_dark_sample" if k.startswith("camera") else "spectrometer_dark_sample"), np.asarray(v))
            for k, v in dark_vars.items()
        }
    )
    with replace_store(target) as work:
        writer = CampaignWriter(
            work / "store",
            camera_dark_counts=np.stack(dark_arrays["camera"]).astype(np.uint16),
            spectrometer_dark_counts=np.stack(dark_arrays["spectrometer"]).astype(np.float32),
            band_wavelength_nm=ca.band_wavelength_nm,
            spectrometer_wavelength_nm=ca.spectrometer_wavelength_nm,
            attrs=attrs,
            dark_metadata=dark_meta,
            dark_variables=dark_rest,
            sample_chunk=_BLOCK,
            fast_compression=True,
        )
        small = [
            {
                n: c.load_small(n)
                for n in ("spectrometer_counts", "camera_integration_time_ms", "spectrometer_integration_time_ms")
            }
            for c in (ca, cb)
        ]
        for start in range(0, len(order), _BLOCK):
            part = order[start : start + _BLOCK]
            cubes = np.stack([np.asarray((ca, cb)[o].dataset["camera_counts"][i].values) for _, o, i in part])
            sv = {
                k: np.asarray([stores[o].variables[k][i] for _, o, i in part], dtype=t)
                for k, t in SAMPLE_VARIABLES.items()
            }
            sv["provenance_source"] = np.asarray([src_pos[stores[o].sources[i]] for _, o, i in part], np.int32)
            sv["provenance_entry"] = np.asarray([ent_pos[stores[o].entries[i]] for _, o, i in part], np.int32)
            writer.append(
                camera_counts=cubes,
                spectrometer_counts=np.stack([small[o]["spectrometer_counts"][i] for _, o, i in part]),
                camera_integration_time_ms=np.asarray([small[o]["camera_integration_time_ms"][i] for _, o, i in part]),
                spectrometer_integration_time_ms=np.asarray(
                    [small[o]["spectrometer_integration_time_ms"][i] for _, o, i in part]
                ),
                time_ns=np.asarray([t for t, _, _ in part], np.int64),
                sample_variables=sv,
            )
        writer.close()
    return open_campaign(target)
