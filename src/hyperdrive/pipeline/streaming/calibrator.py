"""Streaming calibrator: what runs on the robot, frame by frame.

Frames of the VNIR and SWIR cameras and spectra of their paired spectrometers arrive as they come
(any order, some missing). :class:`Calibrator` pairs each frame with the spectrum of its
spectrometer nearest in time (within ``max_skew_ns``), predicts the white reference from it —
only when the spectrum changed by more than ``spectrum_tolerance`` since the last prediction (the
paper: "the solar spectrum does not change on a per-minute basis") — applies the reflectance
equation (eq. 11, ``dark_scaling`` as in ``calibrate_run``), registers VNIR and SWIR into one cube when a registrar is given, and computes
terrain maps (NDVI, its Otsu vegetation mask, the soil-moisture index).

Speed (see the README's "Performance" section): reflectance is a prepared per-pixel gain
(:class:`~hyperdrive.calibration.white_cache.WhiteCache`, the white cache batch and Dask use too); ``register_cube=False`` computes the indices on the native cubes and
registers only those maps (:mod:`.stream_maps`); registered cubes are recycled
(:mod:`.stream_buffers`) instead of allocating 222 MB per capture; ``background=True`` registers and computes the
maps on a worker thread (bounded hand-off) while the caller pairs and calibrates the next frames.

Frames wait in one bounded queue. When it is full the *oldest* waiting frame is dropped and
counted, so the calibrator never falls behind the cameras. Every frame received is accounted for:

``received == calibrated + dropped_queue + dropped_no_spectrum + failed + pending``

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
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.calibration.attitude import Attitude, level_for_model
from hyperdrive.calibration.exposure import suggest_integration_time
from hyperdrive.calibration.white_cache import WhiteCache, check_spectrum_tolerance
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.io.pairing import pair_nearest
from hyperdrive.pipeline.streaming.buffers import CubePool
from hyperdrive.pipeline.streaming.maps import TerrainMaps
from hyperdrive.pipeline.streaming.records import (
    CalibratedFrame,
    StreamStats,
    WhiteModelLike,
    _check_time,
    _check_timestamp,
    _Done,
    _Frame,
    _Reading,
    _real_array,
    _temperature,
    stats_mapping,
)
from hyperdrive.pipeline.streaming.worker import ResultWorker
from hyperdrive.sensors.spectrometer import PAIRINGS

__all__ = ["CalibratedFrame", "Calibrator", "StreamStats", "WhiteModelLike", "stats_mapping"]

#: captures handed to the background worker at most (the hand-off queue bound) [captures]
_MAX_IN_FLIGHT = 2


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
        anew; below it the previous white is reused (the one definition,
        :mod:`hyperdrive.calibration.white_cache`) [unitless].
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
        Terrain maps to compute, names of :data:`hyperdrive.terrain.indices.INDICES` (computed with
        :func:`hyperdrive.terrain.indices.normalized_difference`; NDVI also gives its Otsu
        vegetation mask, :func:`hyperdrive.terrain.segmentation.otsu_split`).
    suggest_exposure : bool
        Attach an :class:`~hyperdrive.calibration.exposure.ExposureSuggestion` when the white changes.
    max_spectra : int
        Spectra kept per spectrometer for pairing [spectra].
    register_cube : bool
        True (default): register the full VIS–SWIR cube (``.registered``) and compute the maps on it.
        False: compute the indices on the native cubes and register only the maps (``.registered``
        is None); needs a :class:`~hyperdrive.registration.Registrar`. The fast mode.
    registered_buffers : int
        0 (default): safe recycling, where a registered cube is reused only once no result or view
        references it, so results you keep are never overwritten. N > 0: recycle N cubes in turn, so
        a result's ``.registered`` is overwritten N captures later; copy it to keep it longer
        (:mod:`~hyperdrive.pipeline.streaming.buffers`) [cubes].
    background : bool
        Register and compute maps on one worker thread; at most two captures wait for it, so
        ``poll`` blocks (backpressure) rather than queueing without bound. Results keep their order.
        Call :meth:`close` (or use the calibrator as a context manager) to stop the thread.
    dark_scaling : {"paper", "fixed"}
        How the dark term follows integration time (``calibration.reflectance.DARK_SCALINGS``);
        the same default as :func:`hyperdrive.calibration.reflectance.reflectance` and ``calibrate``.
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
        register_cube: bool = True,
        registered_buffers: int = 0,
        background: bool = False,
        dark_scaling: str = "paper",
    ) -> None:
        models = {name: m for name, m in (("vnir", vnir_model), ("swir", swir_model)) if m is not None}
        if not models:
            raise ConfigurationError("Calibrator needs at least one white model (vnir_model and/or swir_model)")
        self._terrain = TerrainMaps(indices)
        if registered_buffers < 0:
            raise InputError(f"registered_buffers must be ≥ 0, got {registered_buffers}")
        tolerance = check_spectrum_tolerance(spectrum_tolerance)
        if max_queue < 1 or max_spectra < 1:
            raise InputError(f"max_queue and max_spectra must be ≥ 1, got {max_queue} and {max_spectra}")
        if max_skew_ns < 0:
            raise InputError(f"max_skew_ns must be ≥ 0, got {max_skew_ns}")
        self._white = {
            cam: WhiteCache(m, tolerance=tolerance, camera=cam, dark_scaling=dark_scaling) for cam, m in models.items()
        }
        self._spectrometer = {cam: PAIRINGS[cam] for cam in models}
        self._n_pixels = {PAIRINGS[cam]: getattr(m.preprocessing, "n_pixels", None) for cam, m in models.items()}
        self._tile_models = {PAIRINGS[cam]: m for cam, m in models.items()}
        self._registrar = registrar
        self._pairing = registrar is not None and len(models) == 2
        self.spectrum_tolerance = tolerance
        self.max_queue = int(max_queue)
        self.max_skew_ns = int(max_skew_ns)
        self.max_pair_skew_ns = int(max_pair_skew_ns if max_pair_skew_ns is not None else max_skew_ns)
        self.max_wait_ns = int(max_wait_ns if max_wait_ns is not None else 2 * max_skew_ns)
        self.indices = tuple(indices)
        self.suggest_exposure = suggest_exposure
        self.register_cube = bool(register_cube)
        self._pool = CubePool(int(registered_buffers))
        self.background = bool(background)
        self._worker: ResultWorker[list[_Done], CalibratedFrame] | None = (
            ResultWorker(self._result, max_in_flight=_MAX_IN_FLIGHT) if self.background else None
        )
        self._wavelengths: dict[str, NDArray[np.float64]] = {}
        for cam, m in models.items():
            wl = getattr(m, "band_wavelength_nm", None)
            if wl is None:
                wl = getattr(m.preprocessing, "band_wavelength_nm", None)
            if wl is not None:
                self._wavelengths[cam] = np.asarray(wl, dtype=np.float64)
        self._lock = threading.Lock()
        self._queue: deque[_Frame] = deque()
        self._spectra: dict[str, list[_Reading]] = {s: [] for s in self._spectrometer.values()}
        self._max_spectra = int(max_spectra)
        self._newest_frame_ns: int | None = None
        self._held: dict[str, deque[_Done]] = {cam: deque() for cam in models}
        self._newest_done_ns: dict[str, int] = {}
        self._n = dict.fromkeys(
            ("received", "calibrated", "dropped_queue", "dropped_no_spectrum", "failed", "white", "spectra", "results"),
            0,
        )

    # -- input ----------------------------------------------------------------------------------
    @property
    def cameras(self) -> tuple[str, ...]:
        """Cameras this calibrator accepts."""
        return tuple(self._white)

    def push_frame(
        self,
        camera: str,
        cube: ArrayLike,
        timestamp_ns: int,
        integration_time_ms: float,
        temperature_c: float | None = None,
    ) -> None:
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

        Raises
        ------
        InputError
            Not a real-valued (integer or float) cube, wrong shape, NaN/inf counts, bad time.
        """
        if camera not in self._white:
            raise ConfigurationError(f"no white model for camera {camera!r}; this calibrator takes {self.cameras}")
        arr = _real_array(cube, f"{camera} frame at {timestamp_ns} ns")
        dark = self._white[camera].dark_norm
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
            self._queue.append(_Frame(camera, arr, ts, t, _temperature(temperature_c, camera, timestamp_ns)))
            if self._newest_frame_ns is None or ts > self._newest_frame_ns:
                self._newest_frame_ns = ts

    def push_spectrum(
        self,
        spectrometer: str,
        counts: ArrayLike,
        timestamp_ns: int,
        integration_time_ms: float,
        temperature_c: float | None = None,
        attitude_deg: tuple[float, float, float] | None = None,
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
        temperature_c : float, optional
            Spectrometer temperature [°C] (the Spectra ``temp``), for a model's spectrometer dark model.
        attitude_deg : (pitch, roll, heading), optional
            The robot's attitude at the reading [deg] (IMU; pitch nose up, roll right side down, heading
            clockwise from north): the reading is levelled with the model's tile correction
            (:func:`~hyperdrive.calibration.attitude.level_for_model`) before it is stored.

        Raises
        ------
        InputError
            Not a finite, non-negative, real-valued 1-D array of the model's length, or a bad time.
        """
        if spectrometer not in self._spectra:
            raise ConfigurationError(
                f"spectrometer {spectrometer!r} is not paired with a streamed camera; expected one of {sorted(self._spectra)}"
            )
        c = _real_array(counts, f"{spectrometer} spectrum at {timestamp_ns} ns").astype(np.float64, copy=False)
        if c.ndim != 1 or c.size == 0 or not np.isfinite(c).all():
            raise InputError(f"{spectrometer} spectrum at {timestamp_ns} ns must be a finite 1-D array, got {c.shape}")
        if np.any(c < 0):
            # rejected here, where the reading enters, rather than by the white model at pairing time
            raise InputError(f"{spectrometer} spectrum at {timestamp_ns} ns has negative values; raw counts are ≥ 0")
        expected = self._n_pixels[spectrometer]
        if expected is not None and c.size != expected:
            raise InputError(
                f"{spectrometer} spectrum at {timestamp_ns} ns has {c.size} pixels, the model expects {expected}"
            )
        t = _check_time(integration_time_ms, f"{spectrometer} spectrum at {timestamp_ns} ns")
        ts = _check_timestamp(timestamp_ns)
        temp = _temperature(temperature_c, spectrometer, timestamp_ns)
        attitude = None
        if attitude_deg is not None:
            try:
                pitch, roll, heading = (float(a) for a in attitude_deg)
            except (TypeError, ValueError):
                raise InputError(
                    f"{spectrometer} spectrum at {timestamp_ns} ns: attitude_deg must be (pitch, roll, heading) "
                    f"numbers [deg], got {attitude_deg!r}"
                ) from None
            attitude = Attitude(ts, pitch, roll, heading)
        # a model's tile correction brings every reading to a level tile under the whole sky
        c = level_for_model(self._tile_models[spectrometer], c, t, attitude, temp, time_ns=ts)
        with self._lock:
            self._n["spectra"] += 1
            buf = self._spectra[spectrometer]
            bisect.insort(buf, (ts, c, t, temp), key=lambda e: e[0])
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
            failed=n["failed"],
            dropped_queue=n["dropped_queue"],
            dropped_no_spectrum=n["dropped_no_spectrum"],
            pending=pending,
            white_regenerations=n["white"],
            spectra_received=n["spectra"],
            results=n["results"],
        )

    def _take_ready(self, final: bool) -> list[tuple[_Frame, _Reading | None]]:
        ready: list[tuple[_Frame, _Reading | None]] = []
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
                j = int(pair_nearest([fr.timestamp_ns], [e[0] for e in buf], max_skew_ns=self.max_skew_ns).index[0])
                ready.append((fr, buf[j] if j >= 0 else None))
            self._queue = keep
            oldest = min((f.timestamp_ns for f in keep), default=None)
            if oldest is not None:
                for buf in self._spectra.values():
                    # spectra too old for any waiting frame, but keep the newest for the next frames
                    while len(buf) > 1 and buf[1][0] < oldest - self.max_skew_ns:
                        del buf[0]
        return ready

    def _calibrate(self, fr: _Frame, spec: _Reading) -> _Done:
        state = self._white[fr.camera]
        ts_s, counts, t_s, temp_s = spec
        regenerated = state.update(counts, t_s, temperature_c=temp_s)
        exposure = None
        if regenerated:
            self._n["white"] += 1
            if self.suggest_exposure and state.white is not None:
                exposure = suggest_integration_time(
                    state.white,
                    camera=fr.camera,
                    base_integration_time_ms=state.base_integration_time_ms,
                    dark=state.dark_norm,
                )
        refl = state.reflectance(fr.cube, fr.integration_time_ms, temperature_c=fr.temperature_c)
        return _Done(fr.camera, fr.timestamp_ns, refl, ts_s, fr.integration_time_ms, regenerated, exposure)

    def _process(self, *, final: bool) -> Iterator[CalibratedFrame]:
        w = self._worker
        if w is not None:
            w.raise_error()
            yield from w.drain()
        ready = self._take_ready(final)
        taken = 0  # frames of ``ready`` accounted for; the rest go back to the queue whatever happens
        try:
            for fr, spec in ready:
                taken += 1
                if spec is None:
                    with self._lock:
                        self._n["dropped_no_spectrum"] += 1
                    continue
                try:
                    done = self._calibrate(fr, spec)
                except BaseException:
                    with self._lock:
                        self._n["failed"] += 1
                    raise
                yield from self._hold(done)
        finally:
            if taken < len(ready):
                with self._lock:
                    self._queue.extendleft(fr for fr, _ in reversed(ready[taken:]))
                    while len(self._queue) > self.max_queue:
                        self._queue.popleft()
                        self._n["dropped_queue"] += 1
        for parts in self._emit(final=final):
            yield from self._complete(parts)
        if w is not None:
            if final:
                w.join()
            yield from w.drain()

    def _hold(self, done: _Done) -> Iterator[CalibratedFrame]:
        """Count a calibrated frame, hold it for pairing and yield the captures it completes."""
        with self._lock:
            self._n["calibrated"] += 1
            self._held[done.camera].append(done)
            prev = self._newest_done_ns.get(done.camera)
            self._newest_done_ns[done.camera] = done.timestamp_ns if prev is None else max(prev, done.timestamp_ns)
        for parts in self._emit(final=False):
            yield from self._complete(parts)

    def _complete(self, parts: list[_Done]) -> Iterator[CalibratedFrame]:
        if self._worker is None:
            yield self._result(parts)
        else:
            yield from self._worker.submit(parts)

    def close(self) -> None:
        """Stop the background worker (after the captures handed to it); a no-op without one."""
        if self._worker is not None:
            self._worker.close()

    def __enter__(self) -> Calibrator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _emit(self, *, final: bool) -> Iterator[list[_Done]]:
        if not self._pairing:
            for held in self._held.values():
                while held:
                    yield [held.popleft()]
            return
        vn, sw = self._held["vnir"], self._held["swir"]
        while vn or sw:
            if vn and sw:
                a, b = vn[0], sw[0]
                if abs(a.timestamp_ns - b.timestamp_ns) <= self.max_pair_skew_ns:
                    vn.popleft()
                    sw.popleft()
                    yield [a, b]
                    continue
                # the older of the two heads has no partner: the other stream has moved past it
                yield [vn.popleft() if a.timestamp_ns < b.timestamp_ns else sw.popleft()]
                continue
            held, other = (vn, "swir") if vn else (sw, "vnir")
            head = held[0]
            newest_other = self._newest_done_ns.get(other)
            passed = newest_other is not None and newest_other - head.timestamp_ns > self.max_pair_skew_ns
            if final or passed or len(held) > self.max_queue:
                yield [held.popleft()]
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
            if self.register_cube:
                reg = _call_registrar(self._registrar, refl["vnir"], refl["swir"], self._buffer())
                registered = np.asarray(reg.cube, dtype=np.float32)
                reg_wl = np.asarray(reg.wavelength_nm, dtype=np.float64)
                maps.update(self._terrain.on_cube(registered, reg_wl, prefix=""))
            else:
                maps.update(self._terrain.registered_from_native(refl, wl, self._registrar))
        else:
            p = parts[0]
            maps.update(self._terrain.on_cube(p.reflectance, wl[p.camera], prefix=f"{p.camera}/"))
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

    def _buffer(self) -> NDArray[np.float32] | None:
        """The cube to register into (:class:`~hyperdrive.pipeline.streaming.buffers.CubePool`), None to allocate."""
        shape = getattr(self._registrar, "output_shape", None)
        if shape is None or getattr(self._registrar, "layout", "bsq") != "bsq":
            return None
        return self._pool.get(shape)


def _frame_ts(parts: list[_Done], camera: str) -> int:
    """Frame timestamp of ``camera`` among the parts of a capture [ns]."""
    return next(p.timestamp_ns for p in parts if p.camera == camera)


def _call_registrar(
    registrar: Any, vnir: NDArray[np.float32], swir: NDArray[np.float32], out: NDArray[np.float32] | None
) -> Any:
    fn = getattr(registrar, "register", None)
    if callable(fn):
        return fn(vnir, swir)
    return registrar(vnir, swir) if out is None else registrar(vnir, swir, out=out)
