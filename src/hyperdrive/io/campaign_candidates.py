"""What the checks and the write-out of a campaign build share: candidate frames, darks, the build state.

:class:`BuildState` lists what :mod:`~hyperdrive.io.campaign_checks` and
:mod:`~hyperdrive.io.campaign_writeout` read of the builder in :mod:`~hyperdrive.io.campaign_build`
(so that neither imports the builder).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from hyperdrive.io.campaign_report import BuildReport
from hyperdrive.io.campaign_sources import RecordedCube, RecordedSpectrum

__all__ = ["BuildState", "Candidate", "DarkReading"]


@dataclass
class Candidate:
    """A camera frame that passed the first checks, with its staging slot and, once paired, its spectrum."""

    rec: RecordedCube
    slot: int  # row in the staging file
    saturated: float
    blocks: NDArray[np.float64]
    mean: float
    digest: int
    dark_look: str | None = None  # why the frame looks capped (resolved by `resolve_darks`)
    counts: NDArray[np.uint16] | None = None  # kept for frames that look capped
    spectrum: RecordedSpectrum | None = None
    skew_ns: int = -1


@dataclass(frozen=True, eq=False)
class DarkReading:
    """A dark camera frame or spectrometer reading, and how it was recognised."""

    rec: RecordedCube | RecordedSpectrum
    data: NDArray[np.generic]  # (rows, cols, bands) uint16 or (n_pixels,) float32 [counts]
    integration_time_ms: float
    how: str  # "dark source" or "recognised: <level, structure>"


class BuildState(Protocol):
    """The builder of one camera's campaign, as its checks and its write-out see it."""

    camera: str
    model: Any
    spec_model: Any
    q: Any
    binning: int
    report: BuildReport
    candidates: list[Candidate]
    spectra: list[RecordedSpectrum]
    n_staged: int
    shape: tuple[int, int, int] | None

    def _reject(self, rec: Any, reason: str, detail: str) -> None: ...

    def _ignore(self, what: str) -> None: ...

    def _cam_time(self, rec: RecordedCube) -> float: ...
