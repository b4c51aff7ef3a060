"""The run manifest of ``hyperdrive calibrate`` and the run summary.

``<out>/manifest.json`` records the run's configuration (and its hash), run-level assumptions,
per frame and camera the status (``done`` / ``failed`` / ``dropped``), timestamps, spectrum used,
skew, integration times, mask counts and every output file with its size and SHA-256, and the
summary counts; each frame record carries ``record_sha256``, the SHA-256 of its own other fields. It is written atomically at checkpoints (the start and end of a run, and whenever the
journal has grown as long as the manifest, so the total cost is linear in the frames); each frame
record in between is appended to ``manifest.journal`` (:mod:`.journal`) before the next frame
starts. The file is compact JSON (``python -m json.tool manifest.json`` shows it indented). A
rerun with the same configuration hash reuses the frame records of both and skips frames
whose outputs still verify (:func:`verified`).

A rerun trusts nothing in the file it reads back: every record is checked on load (types, a known
status, output paths inside the output folder and naming this frame's own files, no file claimed
twice, each file present with the recorded size, and its ``record_sha256`` matching, so that an edited
mask count or integration time is not carried into the new manifest), journal records as much as the
manifest's; a record that fails is dropped, its frame redone and the reason listed in
:attr:`Manifest.problems`. An unreadable manifest redoes every frame; a ``manifest.json`` that is not a
regular file (a folder, a FIFO) is refused with :class:`~hyperdrive.errors.InputError` before anything
is written.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.calibration.gain import INVALID_DENOMINATOR, INVALID_INPUT, INVALID_SATURATED
from hyperdrive.errors import InputError
from hyperdrive.pipeline.batch.journal import JOURNAL_NAME, Journal, merge_journal

__all__ = [
    "JOURNAL_NAME",
    "MANIFEST_NAME",
    "MANIFEST_VERSION",
    "MASK_BITS",
    "Manifest",
    "RunSummary",
    "mask_summary",
    "record_problem",
    "record_seal",
    "sha256",
    "verified",
]

MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1
#: mask bit → name (``reflectance(..., return_mask=True)``)
MASK_BITS: dict[int, str] = {
    int(INVALID_SATURATED): "saturated",
    int(INVALID_DENOMINATOR): "denominator",
    int(INVALID_INPUT): "bad_input",
}
_STATUSES = frozenset({"done", "failed", "dropped"})
_HEX64 = re.compile(r"[0-9a-f]{64}")
#: a checkpoint (full manifest rewrite) is due once the journal holds this many records and at
#: least as many as the last checkpoint: the rewrites then cost O(1) per frame, amortized
CHECKPOINT_MIN_RECORDS = 256


@dataclass(frozen=True)
class RunSummary:
    """Outcome of :func:`calibrate_run` (counts are camera frames).

    Attributes
    ----------
    out_dir, manifest_path : Path
    done : int
        Frames calibrated in this run.
    skipped : int
        Frames already done by an earlier run and verified (size + SHA-256).
    dropped : int
        Frames without a spectrum within ``max_skew_s``.
    failed : int
        Bad frames reported in the manifest and skipped.
    whites_predicted : int
        White references predicted (the rest were reused).
    warnings : list of str
    bag_cubes : int or None
        Cubes written to the output bag (None: no bag asked for).
    """

    out_dir: Path
    manifest_path: Path
    done: int = 0
    skipped: int = 0
    dropped: int = 0
    failed: int = 0
    whites_predicted: int = 0
    warnings: list[str] = field(default_factory=list)
    bag_cubes: int | None = None

    @property
    def total(self) -> int:
        """All camera frames seen."""
        return self.done + self.skipped + self.dropped + self.failed

    def __str__(self) -> str:
        return (
            f"{self.total} camera frames: {self.done} done, {self.skipped} skipped (already done), "
            f"{self.dropped} dropped (no spectrum within the skew), {self.failed} failed; "
            f"{self.whites_predicted} white references predicted; manifest {self.manifest_path}"
            + ("" if self.bag_cubes is None else f"; {self.bag_cubes} cubes written to the bag")
        )


def sha256(path: Path) -> str:
    """SHA-256 hex digest of a file, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def mask_summary(refl: NDArray[np.float32], mask: NDArray[Any] | None) -> dict[str, Any]:
    """NaN count, mask-bit counts (:data:`MASK_BITS`) and valid share of a reflectance cube."""
    summary: dict[str, Any] = {"pixels": int(refl.size), "nan": int(np.count_nonzero(np.isnan(refl)))}
    if mask is not None:
        for bit, name in MASK_BITS.items():
            summary[name] = int(np.count_nonzero(np.asarray(mask) & bit))
    summary["valid_fraction"] = round(1.0 - summary["nan"] / max(summary["pixels"], 1), 6)
    return summary


def record_seal(entry: dict[str, Any]) -> str:
    """SHA-256 of a frame record's fields (``record_sha256`` excepted) as canonical JSON."""
    fields = {k: v for k, v in entry.items() if k != "record_sha256"}
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode("utf-8")).hexdigest()


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _output_problem(rec: Any, out_dir: Path, root: Path, allowed: set[Path] | None) -> str | None:
    if not isinstance(rec, dict):
        return "an output record is not an object"
    path, size, digest = rec.get("path"), rec.get("size"), rec.get("sha256")
    if not isinstance(path, str) or not path:
        return f"output path {path!r} is not a file name"
    if not isinstance(size, int) or isinstance(size, bool) or size < 0:
        return f"{path}: size {size!r} is not a byte count"
    if not isinstance(digest, str) or not _HEX64.fullmatch(digest):
        return f"{path}: sha256 {digest!r} is not a SHA-256 hex digest"
    rel = Path(path)
    full = out_dir / rel
    if rel.is_absolute() or ".." in rel.parts or not full.resolve().is_relative_to(root):
        return f"output path {path!r} leads outside the output folder"
    if (
        allowed is not None and full not in allowed and not any(q in allowed for q in full.parents)
    ):  # zarr: a store's files
        return f"output path {path!r} is not this frame's file"
    if not full.is_file():
        return f"{path} is missing"
    if full.stat().st_size != size:
        return f"{path} has {full.stat().st_size} bytes, the record says {size}"
    return None


def record_problem(frame: str, camera: str, entry: Any, out_dir: Path, allowed: set[Path] | None = None) -> str | None:
    """Why a frame record read back from a manifest cannot be trusted (None: it can).

    Parameters
    ----------
    frame, camera : str
        The record's keys in the manifest.
    entry : object
        The record as parsed from JSON.
    out_dir : Path
        The output folder the record's paths are relative to.
    allowed : set of Path, optional
        The files the writers may produce for this frame and camera (``out_dir / ...``); None
        accepts any file inside ``out_dir``.
    """
    if not isinstance(entry, dict):
        return "the record is not an object"
    status = entry.get("status")
    if not isinstance(status, str) or status not in _STATUSES:
        return f"unknown status {status!r}"
    if entry.get("timestamp_ns") is not None and not _is_int(entry["timestamp_ns"]):
        return f"timestamp_ns {entry['timestamp_ns']!r} is not an integer [ns]"
    if status != "done":
        return None
    if entry.get("frame") != frame or entry.get("camera") != camera:
        return f"the record describes frame {entry.get('frame')!r} camera {entry.get('camera')!r}"
    if entry.get("source_topic") is not None and not isinstance(entry["source_topic"], str):
        return f"source_topic {entry['source_topic']!r} is not a topic name"
    outputs = entry.get("outputs")
    if not isinstance(outputs, list) or not outputs:
        return "a done record without an output list"
    root = out_dir.resolve()
    for rec in outputs:
        problem = _output_problem(rec, out_dir, root, allowed)
        if problem:
            return problem
    paths = [rec["path"] for rec in outputs]
    if len(set(paths)) != len(paths):
        return "an output file is listed twice"
    seal = entry.get("record_sha256")
    if seal is None:
        return "the record has no record_sha256 (written by an older hyperdrive)"
    if seal != record_seal(entry):
        return "the record was edited after it was written (its record_sha256 does not match)"
    return None


class Manifest:
    """``manifest.json`` of one output folder; frame records carry over when the config hash matches.

    Parameters
    ----------
    path : Path
        ``<out>/manifest.json``.
    config : dict
        The run configuration (JSON-able).
    config_hash : str
        Its hash: records of a manifest with another hash are not reused.
    outputs_for : callable, optional
        ``(frame, camera) → set of Path``: the files the writers may produce for a frame (see
        :func:`record_problem`).

    Attributes
    ----------
    problems : list of str
        Records dropped on load (their frames are redone), one line each.
    """

    def __init__(
        self,
        path: Path,
        config: dict[str, Any],
        config_hash: str,
        *,
        outputs_for: Callable[[str, str], set[Path]] | None = None,
    ) -> None:
        self.path = path
        self.data: dict[str, Any] = {
            "version": MANIFEST_VERSION,
            "config": config,
            "config_hash": config_hash,
            "assumptions": [],
            "frames": {},
            "summary": {},
        }
        self.previous: dict[str, Any] = {}
        self.problems: list[str] = []
        if os.path.lexists(path) and not path.is_file():
            raise InputError(
                f"{path}: is not a regular file (a folder, a FIFO or a link to one); move it away and rerun"
            )
        self.journal = Journal(path, config_hash)
        self._pending: list[tuple[str, str, int | None, dict[str, Any]]] = []
        self._checkpoint_records = 0
        self._started = False
        if path.is_file():
            try:
                raw = path.read_bytes()
                old = json.loads(raw.decode("utf-8"))
            except (OSError, ValueError, RecursionError) as exc:
                self.problems.append(f"{path}: unreadable ({type(exc).__name__}); every frame is redone")
                raw, old = b"", {}
            if isinstance(old, dict) and old.get("config_hash") == config_hash:
                frames, _ = merge_journal(self.journal.path, raw, config_hash, old.get("frames"), self.problems)
                self.previous = self._trusted(frames, outputs_for)
                self.data["frames"] = {
                    frame: {**slot, "cameras": dict(slot["cameras"])} for frame, slot in self.previous.items()
                }

    def _trusted(self, frames: Any, outputs_for: Callable[[str, str], set[Path]] | None) -> dict[str, Any]:
        """The records of ``frames`` that pass :func:`record_problem`, no file claimed twice."""
        where = self.path
        if not isinstance(frames, dict):
            self.problems.append(f"{where}: 'frames' is not an object; every frame is redone")
            return {}
        kept: dict[str, Any] = {}
        owners: dict[str, list[tuple[str, str]]] = {}
        for frame, slot in frames.items():
            cameras = slot.get("cameras") if isinstance(slot, dict) else None
            if not isinstance(cameras, dict):
                self.problems.append(f"{where}: frame {frame!r}: malformed record; the frame is redone")
                continue
            ts = slot.get("timestamp_ns")
            good: dict[str, Any] = {}
            for camera, entry in cameras.items():
                allowed = outputs_for(frame, camera) if outputs_for is not None else None
                problem = record_problem(frame, camera, entry, self.path.parent, allowed)
                if problem:
                    self.problems.append(f"{where}: frame {frame!r} {camera}: {problem}; the frame is redone")
                    continue
                good[camera] = entry
                for rec in entry.get("outputs", []):
                    owners.setdefault(rec["path"], []).append((frame, camera))
            if good:
                kept[frame] = {"timestamp_ns": ts if _is_int(ts) else None, "cameras": good}
        for rel, claims in owners.items():
            if len(claims) < 2:
                continue
            for frame, camera in claims:
                if camera in kept.get(frame, {}).get("cameras", {}):
                    del kept[frame]["cameras"][camera]
                    self.problems.append(
                        f"{where}: frame {frame!r} {camera}: {rel} is claimed by {len(claims)} records; the frame is redone"
                    )
        return {frame: slot for frame, slot in kept.items() if slot["cameras"]}

    def entry(self, frame: str, camera: str) -> dict[str, Any] | None:
        value = self.previous.get(frame, {}).get("cameras", {}).get(camera)
        return value if isinstance(value, dict) else None

    def record(self, frame: str, camera: str, timestamp_ns: int | None, entry: dict[str, Any]) -> None:
        """Set a frame record; :meth:`save` makes it durable."""
        slot = self.data["frames"].setdefault(frame, {"cameras": {}})
        slot["timestamp_ns"] = timestamp_ns
        sealed = {**entry, "record_sha256": record_seal(entry)}
        slot.setdefault("cameras", {})[camera] = sealed
        self._pending.append((frame, camera, timestamp_ns, sealed))

    def assume(self, text: str) -> None:
        if text not in self.data["assumptions"]:
            self.data["assumptions"].append(text)

    def save(self, summary: RunSummary, *, final: bool = False) -> None:
        """Make the records so far durable: appended to the journal, or a checkpoint when one is due.

        Parameters
        ----------
        summary : RunSummary
            The counts so far (written at checkpoints).
        final : bool
            The run is over: write the whole manifest and remove the journal.
        """
        self.data["summary"] = {
            "done": summary.done,
            "skipped": summary.skipped,
            "dropped": summary.dropped,
            "failed": summary.failed,
            "whites_predicted": summary.whites_predicted,
        }
        due = self.journal.lines + len(self._pending) >= max(CHECKPOINT_MIN_RECORDS, self._checkpoint_records)
        if final or not self._started or due:
            self.checkpoint(final=final)
        elif self._pending:
            self.journal.append(self._pending)
        self._pending = []

    def checkpoint(self, *, final: bool = False) -> None:
        """Write the whole manifest; start an empty journal after it (``final``: remove the journal)."""
        # compact: the C encoder (``indent`` falls back to the pure-Python one, ~10× slower per record)
        self.journal.checkpoint(json.dumps(self.data, sort_keys=True, separators=(",", ":")), keep_journal=not final)
        self._pending = []
        self._started = True
        self._checkpoint_records = sum(len(slot["cameras"]) for slot in self.data["frames"].values())


def verified(entry: dict[str, Any] | None, out_dir: Path) -> bool:
    """Whether a ``done`` record's outputs all exist with the recorded size and SHA-256.

    ``entry`` is a record :class:`Manifest` has checked on load (or written in this run).
    """
    if not entry or entry.get("status") != "done":
        return False
    for rec in entry.get("outputs", []):
        path = out_dir / rec["path"]
        if not path.is_file() or path.stat().st_size != rec["size"] or sha256(path) != rec["sha256"]:
            return False
    return bool(entry.get("outputs"))
