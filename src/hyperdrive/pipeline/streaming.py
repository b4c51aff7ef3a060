"""Streaming calibrator: what runs on the robot, frame by frame.

Frames of the VNIR and SWIR cameras and spectra of their paired spectrometers arrive as they come
(any order, some missing). :class:`Calibrator` pairs each frame with the spectrum of its
spectrometer nearest in time (within ``max_skew_ns``), predicts the white reference from it —
only when the spectrum changed by more than ``spectrum_tolerance`` since the last prediction (the
paper: "the solar spectrum does not change on a per-minute basis") — applies the reflectance
equation (eq. 13), registers VNIR and SWIR into one cube when a registrar is given, and computes
terrain maps (NDVI, its Otsu vegetation mask, the soil-moisture index).

Frames wait in one bounded queue. When it is full the *oldest* waiting frame is dropped and
counted, so the calibrator never falls behind the cameras. Every frame received is accounted for:

``received == calibrated + dropped_queue + dropped_no_spectrum + pending``

(:class:`StreamStats`). A frame waits until its pairing is decided: a spectrum at or after its
timestamp has arrived (spectra of one spectrometer are assumed to arrive in time order), or the
newest spectrum or frame is more than ``max_skew_ns`` (``max_wait_ns``) later, or :meth:`flush`.

Examples
--------
>>> cal = Calibrator(vnir_model)  # doctest: +SKIP
>>> cal.push_spectrum("vis-nir", counts, t_ns, 0.5)  # doctest: +SKIP
>>> cal.push_frame("vnir", cube, t_ns, 10.0)  # doctest: +SKIP
>>> for result in cal.poll():  # doctest: +SKIP
...     result.reflectance["vnir"], result.maps["ndvi"]
"""

from __future__ import annotations

import bisect
import threading
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.pipeline.exposure import ExposureSuggestion, suggest_integration_time
from hyperdrive.sensors.spectrometer import PAIRINGS

__all__ = [
    "STREAM_INDICES",
    "CalibratedFrame",
    "Calibrator",
    "StreamStats",
    "WhiteModelLike",
    "normalized_difference_nearest",
    "otsu_mask",
]

#: denominators (white − dark) at or below this are invalid → NaN reflectance [normalized counts]
DENOMINATOR_EPS = 1e-6


class WhiteModelLike(Protocol):
    """What the calibrator needs of a white-reference model (``hyperdrive.calibration`` ``WhiteModel``)."""

    preprocessing: Any

    def predict(
        self, spectrometer_counts: NDArray[np.floating[Any]], spectrometer_integration_time_ms: float
    ) -> NDArray[np.float32]: ...


def normalized_difference_nearest(
    cube: NDArray[np.float32], wavelength_nm: NDArray[np.float64], a_nm: float, b_nm: float
) -> NDArray[np.float32]:
    """(I_a − I_b) / (I_a + I_b) with the bands nearest to ``a_nm`` and ``b_nm`` (eqs. 14, 16).

    Parameters
    ----------
    cube : (rows, cols, bands) ndarray [reflectance]
    wavelength_nm : (bands,) ndarray [nm]
    a_nm, b_nm : float
        Wanted band centres [nm].

    Returns
    -------
    (rows, cols) ndarray of float32
        NaN where the sum is 0 or an input is NaN.
    """
    ia = int(np.argmin(np.abs(wavelength_nm - a_nm)))
    ib = int(np.argmin(np.abs(wavelength_nm - b_nm)))
    a = cube[..., ia]
    b = cube[..., ib]
    s = a + b
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (a - b) / s
    out[s == 0] = np.nan
    return out.astype(np.float32, copy=False)


def otsu_mask(values: NDArray[np.float32], *, nbins: int = 256) -> NDArray[np.bool_]:
    """Binary Otsu split of the finite values: True above the threshold (vegetation for NDVI).

    Parameters
    ----------
    values : (rows, cols) ndarray
    nbins : int
        Histogram bins.

    Returns
    -------
    (rows, cols) ndarray of bool
        All False when fewer than two distinct finite values exist.
    """
    finite = np.isfinite(values)
    v = values[finite]
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 0.0)
    if v.size < 2 or lo == hi:
        return np.zeros(values.shape, dtype=bool)
    # skimage.filters.threshold_otsu's histogram and criterion, with bincount (≈20× faster than np.histogram)
    width = (hi - lo) / nbins
    idx = np.minimum(((v - lo) / width).astype(np.int64), nbins - 1)
    hist = np.bincount(idx, minlength=nbins).astype(np.float64)
    centers = lo + width * (np.arange(nbins) + 0.5)
    w1 = np.cumsum(hist)
    w2 = np.cumsum(hist[::-1])[::-1]
    m1 = np.cumsum(hist * centers) / w1
    with np.errstate(divide="ignore", invalid="ignore"):
        m2 = (np.cumsum((hist * centers)[::-1]) / w2[::-1])[::-1]
    variance = w1[:-1] * w2[1:] * (m1[:-1] - m2[1:]) ** 2
    thr = centers[int(np.nanargmax(variance))]
    mask = np.zeros(values.shape, dtype=bool)
    mask[finite] = v > thr
    return mask


#: terrain maps the calibrator can compute: name → (band a [nm], band b [nm], Otsu mask name or None)
STREAM_INDICES: dict[str, tuple[float, float, str | None]] = {
    "ndvi": (901.0, 661.0, "vegetation"),  # eq. 14
    "smc": (1300.0, 1119.0, None),  # eq. 16, the paper's soil-moisture index for sand
}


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
        Reflectance cubes (eq. 13), NaN where saturated or invalid.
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
        Registered VIS–SWIR cube (needs both cameras and a registrar).
    registered_wavelength_nm : (bands,) array or None [nm]
    maps : dict name → (rows, cols) array
        Terrain maps (index values and boolean masks) on the registered cube, else on each cube
        whose bands cover the index (``"<camera>/<name>"`` keys for single cubes).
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

    ``received == calibrated + dropped_queue + dropped_no_spectrum + pending`` always holds.
    """

    received: int
    calibrated: int
    dropped_queue: int
    dropped_no_spectrum: int
    pending: int
    white_regenerations: int
    spectra_received: int
    results: int

    @property
    def balanced(self) -> bool:
        """True when every received frame is accounted for."""
        return self.received == self.calibrated + self.dropped_queue + self.dropped_no_spectrum + self.pending


@dataclass
class _Frame:
    camera: str
    cube: NDArray[Any]
    timestamp_ns: int
    integration_time_ms: float


@dataclass
class _Done:
    camera: str
    timestamp_ns: int
    reflectance: NDArray[np.float32]
    spectrum_timestamp_ns: int
    integration_time_ms: float
    regenerated: bool
    exposure: ExposureSuggestion | None


class _WhiteState:
    """Cached white reference of one camera and the factors of eq. 13 derived from it."""

    def __init__(self, model: WhiteModelLike, camera: str) -> None:
        self.model = model
        self.camera = camera
        pp = model.preprocessing
        self.saturation = float(pp.camera_saturation_count)
        self.base_ms = float(pp.camera_base_integration_time_ms)
        self.dark = np.asarray(pp.camera_dark_norm, dtype=np.float32)
        self.features: NDArray[np.float64] | None = None
        self.white: NDArray[np.float32] | None = None
        self.inv_den: NDArray[np.float32] | None = None

    def spectrum_features(self, counts: NDArray[np.float64], t_ms: float) -> NDArray[np.float64]:
        feats = getattr(self.model.preprocessing, "features", None)
        if feats is None:
            return counts / t_ms
        return np.asarray(feats(counts, t_ms), dtype=np.float64).ravel()

    def update(self, counts: NDArray[np.float64], t_ms: float, tolerance: float) -> bool:
        """Predict a new white when the spectrum features moved more than ``tolerance``; True if so."""
        f = self.spectrum_features(counts, t_ms)
        if self.features is not None:
            ref = float(np.linalg.norm(self.features))
            if float(np.linalg.norm(f - self.features)) <= tolerance * max(ref, 1e-12):
                return False
        from_features = getattr(self.model, "predict_features", None)
        if callable(from_features) and hasattr(self.model.preprocessing, "features"):
            # features are already computed: skip predict()'s second pass over the spectrum
            white = np.asarray(from_features(f.astype(np.float32)[None, :])[0], dtype=np.float32)
        else:
            white = np.asarray(self.model.predict(counts, t_ms), dtype=np.float32)
        if white.ndim != 3 or (self.dark.ndim == 3 and white.shape != self.dark.shape):
            raise InputError(
                f"{self.camera}: white model returned shape {white.shape}, expected the camera cube {self.dark.shape}"
            )
        den = white - self.dark
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(den > DENOMINATOR_EPS, 1.0 / den, np.nan).astype(np.float32)
        self.features, self.white, self.inv_den = f, white, inv
        return True

    def reflectance(self, raw: NDArray[Any], t_ms: float) -> NDArray[np.float32]:
        """Eq. 13: ((I_raw/D_I − I_dark/D_I)·t_base/t_new) / (f(S) − I_dark/D_I)."""
        assert self.inv_den is not None
        scale = np.float32(self.base_ms / t_ms)
        out = np.multiply(raw, np.float32(scale / self.saturation), dtype=np.float32)
        out -= self.dark * scale
        out *= self.inv_den
        saturated = raw >= self.saturation
        if saturated.any():
            out[saturated] = np.nan
        return out


class Calibrator:
    """Per-frame calibration of live VNIR/SWIR streams with their spectrometers.

    Parameters
    ----------
    vnir_model, swir_model : WhiteModel, optional
        White-reference models (``hyperdrive.calibration.models``) of the cameras streamed; at
        least one. Each camera is paired with its spectrometer (``PAIRINGS``: vnir↔vis-nir, swir↔nir).
    registrar : callable, optional
        ``registrar(vnir_reflectance, swir_reflectance)`` (or an object with ``.register(vnir, swir)``)
        returning an object with ``.cube`` (rows, cols, bands) and ``.wavelength_nm``, e.g.
        ``hyperdrive.registration.Registrar``. Used when both cameras are streamed.
    spectrum_tolerance : float
        Relative L2 change of the model's spectrum features above which the white is predicted
        anew; below it the previous white is reused [unitless].
    max_queue : int
        Frames waiting at most; when full, the oldest is dropped and counted [frames].
    max_skew_ns : int
        Largest |frame − spectrum| time accepted for a pairing [ns]; also the largest VNIR–SWIR
        gap for a pair unless ``max_pair_skew_ns`` is given.
    max_pair_skew_ns : int, optional
        Largest |VNIR − SWIR| frame time for a registered pair [ns].
    max_wait_ns : int, optional
        A frame this much older than the newest frame is decided with the spectra at hand
        (default ``2 × max_skew_ns``) [ns].
    indices : sequence of str
        Terrain maps to compute, names of :data:`STREAM_INDICES`.
    suggest_exposure : bool
        Attach an :class:`~hyperdrive.pipeline.exposure.ExposureSuggestion` when the white changes.
    max_spectra : int
        Spectra kept per spectrometer for pairing [spectra].
    """

    def __init__(
        self,
        vnir_model: WhiteModelLike | None = None,
        swir_model: WhiteModelLike | None = None,
        *,
        registrar: Any = None,
        spectrum_tolerance: float = 0.01,
        max_queue: int = 8,
        max_skew_ns: int = 1_000_000_000,
        max_pair_skew_ns: int | None = None,
        max_wait_ns: int | None = None,
        indices: Sequence[str] = ("ndvi", "smc"),
        suggest_exposure: bool = True,
        max_spectra: int = 64,
    ) -> None:
        models = {name: m for name, m in (("vnir", vnir_model), ("swir", swir_model)) if m is not None}
        if not models:
            raise ConfigurationError("Calibrator needs at least one white model (vnir_model and/or swir_model)")
        unknown = [i for i in indices if i not in STREAM_INDICES]
        if unknown:
            raise ConfigurationError(f"unknown terrain indices {unknown}; choose from {sorted(STREAM_INDICES)}")
        if not (np.isfinite(spectrum_tolerance) and spectrum_tolerance >= 0):
            raise InputError(f"spectrum_tolerance must be ≥ 0, got {spectrum_tolerance}")
        if max_queue < 1 or max_spectra < 1:
            raise InputError(f"max_queue and max_spectra must be ≥ 1, got {max_queue} and {max_spectra}")
        if max_skew_ns < 0:
            raise InputError(f"max_skew_ns must be ≥ 0, got {max_skew_ns}")
        self._white = {cam: _WhiteState(m, cam) for cam, m in models.items()}
        self._spectrometer = {cam: PAIRINGS[cam] for cam in models}
        self._n_pixels = {PAIRINGS[cam]: getattr(m.preprocessing, "n_pixels", None) for cam, m in models.items()}
        self._registrar = registrar
        self._pairing = registrar is not None and len(models) == 2
        self.spectrum_tolerance = float(spectrum_tolerance)
        self.max_queue = int(max_queue)
        self.max_skew_ns = int(max_skew_ns)
        self.max_pair_skew_ns = int(max_pair_skew_ns if max_pair_skew_ns is not None else max_skew_ns)
        self.max_wait_ns = int(max_wait_ns if max_wait_ns is not None else 2 * max_skew_ns)
        self.indices = tuple(indices)
        self.suggest_exposure = suggest_exposure
        self._wavelengths: dict[str, NDArray[np.float64]] = {}
        for cam, m in models.items():
            wl = getattr(m, "band_wavelength_nm", None)
            if wl is None:
                wl = getattr(m.preprocessing, "band_wavelength_nm", None)
            if wl is not None:
                self._wavelengths[cam] = np.asarray(wl, dtype=np.float64)
        self._lock = threading.Lock()
        self._queue: deque[_Frame] = deque()
        self._spectra: dict[str, list[tuple[int, NDArray[np.float64], float]]] = {
            s: [] for s in self._spectrometer.values()
        }
        self._max_spectra = int(max_spectra)
        self._newest_frame_ns: int | None = None
        self._held: dict[str, deque[_Done]] = {cam: deque() for cam in models}
        self._newest_done_ns: dict[str, int] = {}
        self._n = dict.fromkeys(
            ("received", "calibrated", "dropped_queue", "dropped_no_spectrum", "white", "spectra", "results"), 0
        )

    # -- input ----------------------------------------------------------------------------------
    @property
    def cameras(self) -> tuple[str, ...]:
        """Cameras this calibrator accepts."""
        return tuple(self._white)

    def push_frame(self, camera: str, cube: ArrayLike, timestamp_ns: int, integration_time_ms: float) -> None:
        """Queue one demosaiced camera frame.

        Parameters
        ----------
        camera : str
            ``"vnir"`` or ``"swir"`` (one with a model).
        cube : (rows, cols, bands) array
            Raw demosaiced counts [counts].
        timestamp_ns : int
            Capture time [ns since epoch, UTC].
        integration_time_ms : float
            Camera integration time of the frame [ms].
        """
        if camera not in self._white:
            raise ConfigurationError(f"no white model for camera {camera!r}; this calibrator takes {self.cameras}")
        arr = np.asarray(cube)
        dark = self._white[camera].dark
        if arr.ndim != 3 or (dark.ndim == 3 and arr.shape != dark.shape):
            raise InputError(f"{camera} frame at {timestamp_ns} ns has shape {arr.shape}, expected {dark.shape}")
        if arr.dtype.kind == "f" and not np.isfinite(arr).all():
            raise InputError(f"{camera} frame at {timestamp_ns} ns holds NaN/inf counts; demosaic without NaN")
        t = _check_time(integration_time_ms, f"{camera} frame at {timestamp_ns} ns")
        ts = _check_timestamp(timestamp_ns)
        with self._lock:
            self._n["received"] += 1
            if len(self._queue) >= self.max_queue:
                self._queue.popleft()
                self._n["dropped_queue"] += 1
            self._queue.append(_Frame(camera, arr, ts, t))
            if self._newest_frame_ns is None or ts > self._newest_frame_ns:
                self._newest_frame_ns = ts

    def push_spectrum(
        self, spectrometer: str, counts: ArrayLike, timestamp_ns: int, integration_time_ms: float
    ) -> None:
        """Store one spectrometer reading of the white tile.

        Parameters
        ----------
        spectrometer : str
            ``"vis-nir"`` or ``"nir"``.
        counts : (n_pixels,) array
            Raw counts [counts].
        timestamp_ns : int
            [ns since epoch, UTC].
        integration_time_ms : float
            [ms].
        """
        if spectrometer not in self._spectra:
            raise ConfigurationError(
                f"spectrometer {spectrometer!r} is not paired with a streamed camera; expected one of {sorted(self._spectra)}"
            )
        c = np.asarray(counts, dtype=np.float64)
        if c.ndim != 1 or c.size == 0 or not np.isfinite(c).all():
            raise InputError(f"{spectrometer} spectrum at {timestamp_ns} ns must be a finite 1-D array, got {c.shape}")
        expected = self._n_pixels[spectrometer]
        if expected is not None and c.size != expected:
            raise InputError(
                f"{spectrometer} spectrum at {timestamp_ns} ns has {c.size} pixels, the model expects {expected}"
            )
        t = _check_time(integration_time_ms, f"{spectrometer} spectrum at {timestamp_ns} ns")
        ts = _check_timestamp(timestamp_ns)
        with self._lock:
            self._n["spectra"] += 1
            buf = self._spectra[spectrometer]
            bisect.insort(buf, (ts, c, t), key=lambda e: e[0])
            if len(buf) > self._max_spectra:
                del buf[0]

    # -- processing -----------------------------------------------------------------------------
    def poll(self) -> Iterator[CalibratedFrame]:
        """Calibrate every frame whose pairing is decided and yield the finished captures."""
        yield from self._process(final=False)

    def flush(self) -> Iterator[CalibratedFrame]:
        """Decide every waiting frame with the spectra at hand (end of stream) and yield the rest."""
        yield from self._process(final=True)

    def results(self, events: Iterator[tuple[str, tuple[Any, ...]]] | None = None) -> Iterator[CalibratedFrame]:
        """Generator over results; with ``events`` (``("frame"|"spectrum", args)``) it feeds them first.

        Without ``events`` this is :meth:`flush`.
        """
        if events is not None:
            pushers: dict[str, Callable[..., None]] = {"frame": self.push_frame, "spectrum": self.push_spectrum}
            for kind, args in events:
                pushers[kind](*args)
                yield from self.poll()
        yield from self.flush()

    @property
    def stats(self) -> StreamStats:
        """Frame accounting so far."""
        with self._lock:
            n = dict(self._n)
            pending = len(self._queue) + sum(len(h) for h in self._held.values())
        return StreamStats(
            received=n["received"],
            calibrated=n["calibrated"] - sum(len(h) for h in self._held.values()),
            dropped_queue=n["dropped_queue"],
            dropped_no_spectrum=n["dropped_no_spectrum"],
            pending=pending,
            white_regenerations=n["white"],
            spectra_received=n["spectra"],
            results=n["results"],
        )

    def _take_ready(self, final: bool) -> list[tuple[_Frame, tuple[int, NDArray[np.float64], float] | None]]:
        ready: list[tuple[_Frame, tuple[int, NDArray[np.float64], float] | None]] = []
        with self._lock:
            keep: deque[_Frame] = deque()
            for fr in self._queue:
                buf = self._spectra[self._spectrometer[fr.camera]]
                decided = final or (
                    self._newest_frame_ns is not None and self._newest_frame_ns - fr.timestamp_ns > self.max_wait_ns
                )
                if buf and buf[-1][0] >= fr.timestamp_ns:
                    decided = True
                if not decided:
                    keep.append(fr)
                    continue
                ready.append((fr, _nearest(buf, fr.timestamp_ns, self.max_skew_ns)))
            self._queue = keep
            oldest = min((f.timestamp_ns for f in keep), default=None)
            if oldest is not None:
                for buf in self._spectra.values():
                    # spectra too old for any waiting frame, but keep the newest for the next frames
                    while len(buf) > 1 and buf[1][0] < oldest - self.max_skew_ns:
                        del buf[0]
        return ready

    def _calibrate(self, fr: _Frame, spec: tuple[int, NDArray[np.float64], float]) -> _Done:
        state = self._white[fr.camera]
        ts_s, counts, t_s = spec
        regenerated = state.update(counts, t_s, self.spectrum_tolerance)
        exposure = None
        if regenerated:
            self._n["white"] += 1
            if self.suggest_exposure and state.white is not None:
                exposure = suggest_integration_time(
                    state.white, camera=fr.camera, base_integration_time_ms=state.base_ms, dark=state.dark
                )
        refl = state.reflectance(fr.cube, fr.integration_time_ms)
        return _Done(fr.camera, fr.timestamp_ns, refl, ts_s, fr.integration_time_ms, regenerated, exposure)

    def _process(self, *, final: bool) -> Iterator[CalibratedFrame]:
        for fr, spec in self._take_ready(final):
            if spec is None:
                with self._lock:
                    self._n["dropped_no_spectrum"] += 1
                continue
            done = self._calibrate(fr, spec)
            with self._lock:
                self._n["calibrated"] += 1
                self._held[done.camera].append(done)
                prev = self._newest_done_ns.get(done.camera)
                self._newest_done_ns[done.camera] = done.timestamp_ns if prev is None else max(prev, done.timestamp_ns)
            yield from self._emit(final=False)
        yield from self._emit(final=final)

    def _emit(self, *, final: bool) -> Iterator[CalibratedFrame]:
        if not self._pairing:
            for held in self._held.values():
                while held:
                    yield self._result([held.popleft()])
            return
        vn, sw = self._held["vnir"], self._held["swir"]
        while vn or sw:
            if vn and sw:
                a, b = vn[0], sw[0]
                if abs(a.timestamp_ns - b.timestamp_ns) <= self.max_pair_skew_ns:
                    vn.popleft()
                    sw.popleft()
                    yield self._result([a, b])
                    continue
                # the older of the two heads has no partner: the other stream has moved past it
                yield self._result([vn.popleft() if a.timestamp_ns < b.timestamp_ns else sw.popleft()])
                continue
            held, other = (vn, "swir") if vn else (sw, "vnir")
            head = held[0]
            newest_other = self._newest_done_ns.get(other)
            passed = newest_other is not None and newest_other - head.timestamp_ns > self.max_pair_skew_ns
            if final or passed or len(held) > self.max_queue:
                yield self._result([held.popleft()])
                continue
            break

    def _result(self, parts: list[_Done]) -> CalibratedFrame:
        refl = {p.camera: p.reflectance for p in parts}
        wl = {p.camera: self._band_wavelengths(p.camera, p.reflectance.shape[-1]) for p in parts}
        maps: dict[str, NDArray[Any]] = {}
        registered = reg_wl = None
        cam_skew = None
        if len(parts) == 2:
            cam_skew = _frame_ts(parts, "swir") - _frame_ts(parts, "vnir")
            reg = _call_registrar(self._registrar, refl["vnir"], refl["swir"])
            registered = np.asarray(reg.cube, dtype=np.float32)
            reg_wl = np.asarray(reg.wavelength_nm, dtype=np.float64)
            maps.update(self._maps(registered, reg_wl, prefix=""))
        else:
            p = parts[0]
            maps.update(self._maps(p.reflectance, wl[p.camera], prefix=f"{p.camera}/"))
        with self._lock:
            self._n["results"] += 1
        return CalibratedFrame(
            timestamp_ns=min(p.timestamp_ns for p in parts),
            cameras=tuple(p.camera for p in parts),
            reflectance=refl,
            wavelength_nm=wl,
            frame_timestamp_ns={p.camera: p.timestamp_ns for p in parts},
            spectrum_timestamp_ns={p.camera: p.spectrum_timestamp_ns for p in parts},
            skew_ns={p.camera: p.timestamp_ns - p.spectrum_timestamp_ns for p in parts},
            integration_time_ms={p.camera: p.integration_time_ms for p in parts},
            white_regenerated={p.camera: p.regenerated for p in parts},
            camera_skew_ns=cam_skew,
            registered=registered,
            registered_wavelength_nm=reg_wl,
            maps=maps,
            exposure={p.camera: p.exposure for p in parts if p.exposure is not None},
        )

    def _band_wavelengths(self, camera: str, n: int) -> NDArray[np.float64]:
        wl = self._wavelengths.get(camera)
        if wl is None or wl.size != n:
            from hyperdrive.sensors.camera import load_camera

            wl = np.asarray(load_camera(camera).wavelength_nm, dtype=np.float64)
            self._wavelengths[camera] = wl
        return wl

    def _maps(self, cube: NDArray[np.float32], wl: NDArray[np.float64], *, prefix: str) -> dict[str, NDArray[Any]]:
        out: dict[str, NDArray[Any]] = {}
        for name in self.indices:
            a_nm, b_nm, mask_name = STREAM_INDICES[name]
            # an index is computed only where the cube has bands within 30 nm of both wavelengths
            if min(np.abs(wl - a_nm).min(), np.abs(wl - b_nm).min()) > 30.0:
                continue
            values = normalized_difference_nearest(cube, wl, a_nm, b_nm)
            out[prefix + name] = values
            if mask_name is not None:
                out[prefix + mask_name] = otsu_mask(values)
        return out


def _frame_ts(parts: list[_Done], camera: str) -> int:
    """Frame timestamp of ``camera`` among the parts of a capture [ns]."""
    return next(p.timestamp_ns for p in parts if p.camera == camera)


def _call_registrar(registrar: Any, vnir: NDArray[np.float32], swir: NDArray[np.float32]) -> Any:
    fn = getattr(registrar, "register", None)
    return fn(vnir, swir) if callable(fn) else registrar(vnir, swir)


def _nearest(
    buf: list[tuple[int, NDArray[np.float64], float]], ts: int, max_skew: int
) -> tuple[int, NDArray[np.float64], float] | None:
    if not buf:
        return None
    i = bisect.bisect_left(buf, ts, key=lambda e: e[0])
    best = None
    for j in (i - 1, i):
        # ties go to the earlier spectrum (already fully integrated when the frame was taken)
        if (
            0 <= j < len(buf)
            and abs(buf[j][0] - ts) <= max_skew
            and (best is None or abs(buf[j][0] - ts) < abs(best[0] - ts))
        ):
            best = buf[j]
    return best


def _check_time(t: float, what: str) -> float:
    try:
        v = float(t)
    except (TypeError, ValueError):
        raise InputError(f"{what}: integration time must be a number [ms], got {t!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{what}: integration time must be finite and > 0 ms, got {t!r}")
    return v


def _check_timestamp(ts: int) -> int:
    if isinstance(ts, bool) or not isinstance(ts, int | np.integer):
        raise InputError(f"timestamp must be an integer [ns since epoch], got {ts!r}")
    return int(ts)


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
    }
