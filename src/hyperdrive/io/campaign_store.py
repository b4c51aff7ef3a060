"""Provenance variables of built campaign stores, and writing a store safely (temp dir + rename).

A store built from recordings (:mod:`hyperdrive.io.campaign_build`) carries, beside the schema of
:mod:`hyperdrive.io.campaign`:

==================================  ==========================  =========================================
variable                            dims                        meaning
==================================  ==========================  =========================================
``provenance_source``               (sample,) int32             index into attr ``provenance_sources``
``provenance_entry``                (sample,) int32             index into attr ``provenance_entries``
                                                                (bag topic or file name)
``provenance_message_time_ns``      (sample,) int64             bag log time / file time [ns]
``spectrometer_time_ns``            (sample,) int64             time of the paired reading [ns]
``camera_temperature_c``            (sample,) float64           sensor temperature [°C], NaN unknown
``camera_gain``                     (sample,) float64           analog gain [unitless], NaN unknown
``spectrometer_temperature_c``      (sample,) float64           Spectra ``temp`` [°C], NaN unknown
``content_hash``                    (sample,) int64             hash of the counts (:func:`content_hash`;
                                                                0 unknown): finds re-sent frames
``camera_mean_counts``              (sample,) float64           mean of the cube [counts] (QC of appends)
``camera_dark_integration_time_ms`` (camera_dark_sample,)       [ms]; likewise ``..._temperature_c``,
                                                                ``..._time_ns`` and the
                                                                ``spectrometer_dark_*`` triple
==================================  ==========================  =========================================

Strings live in attributes (zarr v3 has no stable string type). A sample's **key** is
``<source file or folder name>|<entry>|<message time>``: building or appending a source already in
the store adds nothing, wherever the source now lies. Stores without these variables (simulated
campaigns) get keys ``<store name>|sample|<time>``.
"""

from __future__ import annotations

import os
import shutil
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import host_tag, pid_alive
from hyperdrive.io.campaign import Campaign

__all__ = [
    "DARK_VARIABLES",
    "SAMPLE_VARIABLES",
    "StoreSamples",
    "content_hash",
    "recover",
    "replace_store",
    "sample_key",
    "split_dark_variables",
    "store_samples",
]

#: per-sample variable → dtype (module docstring)
SAMPLE_VARIABLES: dict[str, type[np.generic]] = {
    "provenance_source": np.int32,
    "provenance_entry": np.int32,
    "provenance_message_time_ns": np.int64,
    "spectrometer_time_ns": np.int64,
    "camera_temperature_c": np.float64,
    "camera_gain": np.float64,
    "spectrometer_temperature_c": np.float64,
    "content_hash": np.int64,
    "camera_mean_counts": np.float64,
}
#: per-dark variables (``camera_dark_*`` on camera_dark_sample, ``spectrometer_dark_*`` on spectrometer_dark_sample)
DARK_VARIABLES: dict[str, type[np.generic]] = {
    "integration_time_ms": np.float64,
    "temperature_c": np.float64,
    "time_ns": np.int64,
}


def content_hash(counts: NDArray[np.uint16]) -> int:
    """64-bit hash of a cube's counts (CRC-32 and Adler-32 side by side; signed, never 0)."""
    data = np.ascontiguousarray(counts).data.cast("B")
    value = (zlib.crc32(data) << 32 | zlib.adler32(data)) - (1 << 63)
    return value or 1


def split_dark_variables(
    named: dict[str, tuple[str, NDArray[np.generic]]],
) -> tuple[dict[str, NDArray[np.generic]], dict[str, tuple[str, NDArray[np.generic]]]]:
    """Split per-dark variables into the schema's optional dark metadata and the rest.

    The schema (:data:`~hyperdrive.io.campaign.OPTIONAL_DARK_VARIABLES`) requires finite values,
    so a dark temperature unknown for some capture leaves the variable out (darks then count as
    of unknown temperature).
    """
    from hyperdrive.io.campaign import OPTIONAL_DARK_VARIABLES

    meta: dict[str, NDArray[np.generic]] = {}
    rest: dict[str, tuple[str, NDArray[np.generic]]] = {}
    for name, (dim, values) in named.items():
        if name not in OPTIONAL_DARK_VARIABLES:
            rest[name] = (dim, values)
        elif np.all(np.isfinite(np.asarray(values, dtype=np.float64))):
            meta[name] = values
    return meta, rest


def sample_key(source: str, entry: str, message_time_ns: int) -> str:
    """Provenance key of a sample (the source's file or folder name, not its full path)."""
    return f"{Path(source).name}|{entry}|{int(message_time_ns)}"


@dataclass(frozen=True)
class StoreSamples:
    """Provenance of the samples and darks of an existing store (small arrays, in store order).

    Attributes
    ----------
    sources, entries : list of str
        Source path and entry of each sample.
    variables : dict of name → (n,) ndarray
        ``SAMPLE_VARIABLES`` values, with the indices resolved away (``provenance_*`` kept as-is).
    darks : dict of "camera"/"spectrometer" → dict of name → ndarray
        ``DARK_VARIABLES`` of each dark capture.
    dark_provenance : dict of "camera"/"spectrometer" → list of str
    """

    sources: list[str]
    entries: list[str]
    variables: dict[str, NDArray[np.generic]]
    darks: dict[str, dict[str, NDArray[np.generic]]]
    dark_provenance: dict[str, list[str]]

    @property
    def keys(self) -> list[str]:
        """Sample keys (:func:`sample_key`)."""
        t = self.variables["provenance_message_time_ns"]
        return [sample_key(s, e, int(m)) for s, e, m in zip(self.sources, self.entries, t, strict=True)]


def store_samples(campaign: Campaign) -> StoreSamples:
    """Provenance of an opened store; stores without provenance variables get defaults."""
    ds = campaign.dataset
    n = campaign.n_samples
    time_ns = campaign.time_ns
    if all(v in ds for v in SAMPLE_VARIABLES):
        src_table = list(ds.attrs.get("provenance_sources", []))
        ent_table = list(ds.attrs.get("provenance_entries", []))
        si = np.asarray(ds["provenance_source"].values)
        ei = np.asarray(ds["provenance_entry"].values)
        sources = [str(src_table[i]) for i in si]
        entries = [str(ent_table[i]) for i in ei]
        variables = {k: np.asarray(ds[k].values, dtype=t) for k, t in SAMPLE_VARIABLES.items()}
    else:
        sources = [str(campaign.path)] * n
        entries = ["sample"] * n
        nan = np.full(n, np.nan)
        variables = {
            "provenance_source": np.zeros(n, np.int32),
            "provenance_entry": np.zeros(n, np.int32),
            "provenance_message_time_ns": time_ns.copy(),
            "spectrometer_time_ns": time_ns.copy(),
            "camera_temperature_c": nan.copy(),
            "camera_gain": nan.copy(),
            "spectrometer_temperature_c": nan.copy(),
            "content_hash": np.zeros(n, np.int64),
            "camera_mean_counts": np.full(n, np.nan),
        }
        if "truth_camera_temperature_c" in ds:
            variables["camera_temperature_c"] = np.asarray(ds["truth_camera_temperature_c"].values, np.float64)
    darks: dict[str, dict[str, NDArray[np.generic]]] = {}
    prov: dict[str, list[str]] = {}
    for kind in ("camera", "spectrometer"):
        m = int(ds.sizes[f"{kind}_dark_sample"])
        times = ds[f"{kind}_integration_time_ms"].values
        default_t = float(np.median(times)) if np.size(times) else 1.0
        darks[kind] = {}
        for name, t in DARK_VARIABLES.items():
            var = f"{kind}_dark_{name}"
            if var in ds:
                darks[kind][name] = np.asarray(ds[var].values, dtype=t)
            elif name == "integration_time_ms":
                darks[kind][name] = np.full(m, default_t)
            elif name == "time_ns":
                darks[kind][name] = np.zeros(m, np.int64)
            else:
                darks[kind][name] = np.full(m, np.nan)
        listed = list(ds.attrs.get(f"{kind}_dark_provenance", []))
        prov[kind] = listed if len(listed) == m else [f"{campaign.path.name}|{kind}_dark|{i}" for i in range(m)]
    return StoreSamples(sources, entries, variables, darks, prov)

    return True


def _stale(path: Path, kind: str) -> bool:
    """True when ``.<name>.<kind>-[<host>-]<pid>`` was left by this host's dead process (or this one).

    Another host's folder is never stale here: its process id means nothing on this machine.
    """
    host, _, pid = path.name.rsplit(f".{kind}-", 1)[-1].rpartition("-")
    if host not in ("", host_tag()):
        return False
    if not pid.isdigit():
        return True
    return int(pid) == os.getpid() or not pid_alive(int(pid))


def recover(out: Path) -> None:
    """Undo what a killed build left beside ``out``.

    A build writes into ``.<name>.build-<host>-<pid>`` and swaps with ``.<name>.old-<host>-<pid>``; if
    it died between the two renames, the previous store is put back; stale build folders of this
    host's dead processes are removed (another machine's are left to it).
    """
    parent = out.parent
    if not parent.is_dir():
        return
    for old in sorted(parent.glob(f".{out.name}.old-*")):
        if not _stale(old, "old"):
            continue
        if not out.exists():
            os.replace(old, out)
        else:
            shutil.rmtree(old, ignore_errors=True)
    for tmp in parent.glob(f".{out.name}.build-*"):
        if _stale(tmp, "build"):
            shutil.rmtree(tmp, ignore_errors=True)


@contextmanager
def replace_store(out: Path) -> Iterator[Path]:
    """Yield a private work folder; on success move its ``store`` onto ``out`` (old one replaced).

    A kill at any point leaves either the previous store or the new one at ``out``
    (:func:`recover` finishes the job on the next run); an exception leaves the previous one.
    """
    work = out.parent / f".{out.name}.build-{host_tag()}-{os.getpid()}"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    try:
        yield work
        new = work / "store"
        if out.exists():
            old = out.parent / f".{out.name}.old-{host_tag()}-{os.getpid()}"
            os.replace(out, old)
            os.replace(new, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(new, out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
