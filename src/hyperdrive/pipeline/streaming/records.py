"""Records of the streaming calibrator: what goes in (white models), what comes out, and the accounting."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from hyperdrive.calibration.exposure import ExposureSuggestion
from hyperdrive.errors import InputError

__all__ = ["CalibratedFrame", "StreamStats", "WhiteModelLike", "stats_mapping"]


class WhiteModelLike(Protocol):
    """What the calibrator needs of a white-reference model (``hyperdrive.calibration`` ``WhiteModel``)."""

    preprocessing: Any

    def predict(
        self, spectrometer_counts: NDArray[np.floating[Any]], spectrometer_integration_time_ms: float
    ) -> NDArray[np.float32]: ...


@dataclass(frozen=True)
class CalibratedFrame:
    """One calibrated capture: a frame of one camera, or a VNIR+SWIR pair when both are streamed.

    Attributes
    ----------
    timestamp_ns : int
        Timestamp of the capture (earliest frame of it) [ns since epoch, UTC].
    cameras : tuple of str
        Cameras present.
    reflectance : dict camera → (rows, cols, bands) float32
        Reflectance cubes (eq. 11), NaN where saturated or invalid.
    wavelength_nm : dict camera → (bands,) array [nm]
    frame_timestamp_ns, spectrum_timestamp_ns : dict camera → int [ns]
    skew_ns : dict camera → int
        Frame minus spectrum timestamp [ns].
    integration_time_ms : dict camera → float [ms]
    white_regenerated : dict camera → bool
        True when the white reference was predicted afresh for this frame, False when reused.
    camera_skew_ns : int or None
        SWIR minus VNIR frame timestamp of a pair [ns].
    registered : (rows, cols, bands) float32 or None
        Registered VIS–SWIR cube (needs both cameras and a registrar; None with
        ``register_cube=False``). Its memory is recycled once nothing references it (default), or
        N captures later with ``registered_buffers=N`` (copy it to keep it).
    registered_wavelength_nm : (bands,) array or None [nm]
    maps : dict name → (rows, cols) array
        Terrain maps (index values and boolean masks) in the registered crop — from the registered
        cube, or with ``register_cube=False`` computed on the native cubes and then registered —
        else on each single cube whose bands cover the index (``"<camera>/<name>"`` keys).
    exposure : dict camera → ExposureSuggestion
        Suggested next integration time (only when the white was regenerated).
    """

    timestamp_ns: int
    cameras: tuple[str, ...]
    reflectance: dict[str, NDArray[np.float32]]
    wavelength_nm: dict[str, NDArray[np.float64]]
    frame_timestamp_ns: dict[str, int]
    spectrum_timestamp_ns: dict[str, int]
    skew_ns: dict[str, int]
    integration_time_ms: dict[str, float]
    white_regenerated: dict[str, bool]
    camera_skew_ns: int | None = None
    registered: NDArray[np.float32] | None = None
    registered_wavelength_nm: NDArray[np.float64] | None = None
    maps: dict[str, NDArray[Any]] = field(default_factory=dict)
    exposure: dict[str, ExposureSuggestion] = field(default_factory=dict)


@dataclass(frozen=True)
class StreamStats:
    """Frame accounting of a :class:`Calibrator` [frames].

    ``received == calibrated + dropped_queue + dropped_no_spectrum + failed + pending`` always
    holds; ``failed`` counts frames whose calibration raised (the error reached the caller of
    ``poll``/``flush``; the other frames it had taken wait for the next call).
    """

    received: int
    calibrated: int
    dropped_queue: int
    dropped_no_spectrum: int
    pending: int
    white_regenerations: int
    spectra_received: int
    results: int
    failed: int = 0

    @property
    def balanced(self) -> bool:
        """True when every received frame is accounted for."""
        accounted = self.calibrated + self.dropped_queue + self.dropped_no_spectrum + self.failed + self.pending
        return self.received == accounted


@dataclass
class _Frame:
    camera: str
    cube: NDArray[Any]
    timestamp_ns: int
    integration_time_ms: float
    temperature_c: float | None = None


#: one buffered spectrometer reading: (time [ns], counts, integration time [ms], temperature [°C] or None)
_Reading = tuple[int, NDArray[np.float64], float, float | None]


def _temperature(value: float | None, device: str, timestamp_ns: int) -> float | None:
    """A pushed sensor temperature [°C], checked (None: not recorded)."""
    if value is None:
        return None
    try:
        t = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{device} at {timestamp_ns} ns: temperature_c must be a number [°C], got {value!r}") from None
    if not np.isfinite(t):
        raise InputError(f"{device} at {timestamp_ns} ns: temperature_c must be finite [°C], got {value!r}")
    return t


@dataclass
class _Done:
    camera: str
    timestamp_ns: int
    reflectance: NDArray[np.float32]
    spectrum_timestamp_ns: int
    integration_time_ms: float
    regenerated: bool
    exposure: ExposureSuggestion | None


def stats_mapping(stats: StreamStats) -> Mapping[str, int]:
    """``StreamStats`` as a plain mapping (for JSON summaries)."""
    return {
        "received": stats.received,
        "calibrated": stats.calibrated,
        "dropped_queue": stats.dropped_queue,
        "dropped_no_spectrum": stats.dropped_no_spectrum,
        "pending": stats.pending,
        "white_regenerations": stats.white_regenerations,
        "spectra_received": stats.spectra_received,
        "results": stats.results,
        "failed": stats.failed,
    }


def _check_time(t: float, what: str) -> float:
    try:
        v = float(t)
    except (TypeError, ValueError):
        raise InputError(f"{what}: integration time must be a number [ms], got {t!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{what}: integration time must be finite and > 0 ms, got {t!r}")
    return v


def _real_array(values: Any, what: str) -> NDArray[Any]:
    """``values`` as an integer or float array; InputError for bool, complex, text or objects."""
    try:
        arr = np.asarray(values)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise InputError(f"{what}: not an array of numbers ({exc})") from None
    if arr.dtype.kind not in "iuf":
        raise InputError(f"{what}: dtype {arr.dtype} is not real numbers; pass integer or float counts")
    return arr


def _check_timestamp(ts: int) -> int:
    if isinstance(ts, bool) or not isinstance(ts, int | np.integer):
        raise InputError(f"timestamp must be an integer [ns since epoch], got {ts!r}")
    return int(ts)
