"""The report of a campaign build: samples added, rejections with reasons, darks, sources."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hyperdrive.io.campaign_qc import REASONS

__all__ = ["BuildReport", "Rejection"]


@dataclass(frozen=True)
class Rejection:
    """A recorded frame left out of the store: ``reason`` (one of ``REASONS``) and a ``detail``."""

    source: str
    entry: str
    message_time_ns: int | None
    timestamp_ns: int | None
    reason: str
    detail: str


@dataclass
class BuildReport:
    """What a build did.

    Attributes
    ----------
    out : str
        The store.
    camera : str
    n_existing, n_added, n_samples : int
        Samples before, added, after.
    n_already_in : int
        Frames skipped because their provenance key is already in the store (rebuild / re-append).
    rejections : list of Rejection
    counts : dict of reason → int
    darks : list of dict
        Dark captures added: kind, source, entry, time [ns], integration time [ms], temperature [°C], how.
    ignored : dict of str → int
        Frames of other cameras / spectrometers, and undecided checks.
    sources : list of dict
        Each source: path, kind, cubes, spectra, unreadable.
    thresholds : dict
    """

    out: str
    camera: str
    n_existing: int = 0
    n_added: int = 0
    n_samples: int = 0
    n_already_in: int = 0
    rejections: list[Rejection] = field(default_factory=list)
    darks: list[dict[str, Any]] = field(default_factory=list)
    ignored: dict[str, int] = field(default_factory=dict)
    sources: list[dict[str, Any]] = field(default_factory=list)
    thresholds: dict[str, float] = field(default_factory=dict)

    @property
    def counts(self) -> dict[str, int]:
        """Rejections per reason (every reason listed, zeros included)."""
        out = dict.fromkeys(REASONS, 0)
        for r in self.rejections:
            out[r.reason] = out.get(r.reason, 0) + 1
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        return {
            "out": self.out,
            "camera": self.camera,
            "n_existing": self.n_existing,
            "n_added": self.n_added,
            "n_samples": self.n_samples,
            "n_already_in": self.n_already_in,
            "rejection_counts": self.counts,
            "rejections": [r.__dict__ for r in self.rejections],
            "darks": self.darks,
            "ignored": self.ignored,
            "sources": self.sources,
            "thresholds": self.thresholds,
        }

    def summary(self) -> str:
        """One line for the CLI."""
        rej = ", ".join(f"{k} {v}" for k, v in self.counts.items() if v) or "none"
        return (
            f"{self.out}: {self.n_samples} samples ({self.n_added} added, {self.n_already_in} already in); "
            f"{len(self.darks)} darks added; rejected: {rej}"
        )
