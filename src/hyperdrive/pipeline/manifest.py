"""The run manifest of ``hyperdrive calibrate`` and the run summary.

``<out>/manifest.json`` records the run's configuration (and its hash), run-level assumptions,
per frame and camera the status (``done`` / ``failed`` / ``dropped``), timestamps, spectrum used,
skew, integration times, mask counts and every output file with its size and SHA-256, and the
summary counts. It is rewritten atomically after every frame; a rerun with the same configuration
hash reuses the frame records and skips frames whose outputs still verify (:func:`verified`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import atomic_path

__all__ = [
    "MANIFEST_NAME",
    "MANIFEST_VERSION",
    "MASK_BITS",
    "Manifest",
    "RunSummary",
    "mask_summary",
    "sha256",
    "verified",
]

MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1
#: mask bit → name (``reflectance(..., return_mask=True)``)
MASK_BITS: dict[int, str] = {1: "saturated", 2: "denominator", 4: "bad_input"}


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


class Manifest:
    """``manifest.json`` of one output folder; frame records carry over when the config hash matches."""

    def __init__(self, path: Path, config: dict[str, Any], config_hash: str) -> None:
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
        if path.is_file():
            try:
                old = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                old = {}
            if isinstance(old, dict) and old.get("config_hash") == config_hash:
                self.previous = old.get("frames", {})
                self.data["frames"] = dict(self.previous)

    def entry(self, frame: str, camera: str) -> dict[str, Any] | None:
        value = self.previous.get(frame, {}).get("cameras", {}).get(camera)
        return value if isinstance(value, dict) else None

    def record(self, frame: str, camera: str, timestamp_ns: int | None, entry: dict[str, Any]) -> None:
        slot = self.data["frames"].setdefault(frame, {"cameras": {}})
        slot["timestamp_ns"] = timestamp_ns
        slot.setdefault("cameras", {})[camera] = entry

    def assume(self, text: str) -> None:
        if text not in self.data["assumptions"]:
            self.data["assumptions"].append(text)

    def save(self, summary: RunSummary) -> None:
        self.data["summary"] = {
            "done": summary.done,
            "skipped": summary.skipped,
            "dropped": summary.dropped,
            "failed": summary.failed,
            "whites_predicted": summary.whites_predicted,
        }
        with atomic_path(self.path, suffix=".json") as tmp:
            tmp.write_text(json.dumps(self.data, indent=1, sort_keys=True), encoding="utf-8")


def verified(entry: dict[str, Any] | None, out_dir: Path) -> bool:
    """Whether a ``done`` record's outputs all exist with the recorded size and SHA-256."""
    if not entry or entry.get("status") != "done":
        return False
    for rec in entry.get("outputs", []):
        path = out_dir / rec["path"]
        if not path.is_file() or path.stat().st_size != rec["size"] or sha256(path) != rec["sha256"]:
            return False
    return bool(entry.get("outputs"))
