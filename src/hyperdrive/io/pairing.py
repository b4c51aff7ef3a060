"""Tell cameras and spectrometers apart, and pair each camera frame with the nearest spectrum.

Content decides first: a cube with 24 bands at the VNIR camera's wavelengths is ``"vnir"``, 9 bands
at the SWIR camera's wavelengths ``"swir"``; a spectrum of 256 pixels is ``"vis-nir"``, 128 pixels
``"nir"``, 384 (256 VIS-NIR then 128 NIR, as on ``/combined_spectra``) ``"combined"``. Topic names
are hints, used only when the content is ambiguous (e.g. a message without wavelengths and a band
count no camera has).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import InputError
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.spectrometer import PAIRINGS, load_spectrometer

__all__ = [
    "CAMERAS",
    "CameraItem",
    "Pairing",
    "TopicHints",
    "classify_cube",
    "classify_spectrum",
    "pair_nearest",
    "seconds_to_ns",
    "spectrometer_for",
    "split_combined",
]

#: camera name → built-in camera model name
CAMERAS: tuple[str, ...] = ("vnir", "swir")
#: spectrum kind → number of pixels (``combined`` = VIS-NIR followed by NIR)
SPECTRUM_PIXELS: dict[str, int] = {"vis-nir": 256, "nir": 128, "combined": 384}
#: largest distance between a message's wavelengths and a camera's band centres that still matches [nm]
WAVELENGTH_TOLERANCE_NM = 5.0


@dataclass(frozen=True)
class TopicHints:
    """Topic-name prefixes that hint at the device, used when content does not decide.

    Defaults are the HYPER DRIVE robot's topics.
    """

    cameras: dict[str, tuple[str, ...]] = field(default_factory=lambda: {"vnir": ("/ximea",), "swir": ("/imec",)})
    spectra: dict[str, tuple[str, ...]] = field(
        default_factory=lambda: {
            "vis-nir": ("/ibsen_vnir/spectral_data",),
            "nir": ("/ibsen_nir/spectral_data",),
            "combined": ("/combined_spectra",),
        }
    )

    def camera_for(self, topic: str) -> str | None:
        """Camera hinted by ``topic`` or None."""
        return next((cam for cam, prefixes in self.cameras.items() if topic.startswith(prefixes)), None)

    def spectrum_for(self, topic: str) -> str | None:
        """Spectrum kind hinted by ``topic`` or None."""
        return next((kind for kind, prefixes in self.spectra.items() if topic.startswith(prefixes)), None)

    def is_hinted(self, topic: str) -> bool:
        """Whether ``topic`` is one of the hinted device topics."""
        return self.camera_for(topic) is not None or self.spectrum_for(topic) is not None


def classify_cube(
    n_bands: int, wavelength_nm: ArrayLike | None = None, *, topic: str = "", hints: TopicHints | None = None
) -> str | None:
    """Which camera recorded a cube: ``"vnir"``, ``"swir"`` or None (unknown).

    Parameters
    ----------
    n_bands : int
        Bands of the cube.
    wavelength_nm : (n_bands,) array_like, optional
        Band centres the message carries [nm]; empty or None when absent.
    topic : str
        Topic name (hint only).
    hints : TopicHints, optional
    """
    wl = np.asarray([] if wavelength_nm is None else wavelength_nm, dtype=np.float64).reshape(-1)
    for cam in CAMERAS:
        model = load_camera(cam)
        if n_bands != model.n_bands:
            continue
        if wl.size == n_bands:
            if np.max(np.abs(np.sort(wl) - model.wavelength_nm)) <= WAVELENGTH_TOLERANCE_NM:
                return cam
            continue
        return cam
    hinted = (hints or TopicHints()).camera_for(topic)
    return hinted if hinted is not None and wl.size == 0 else None


def classify_spectrum(
    n_pixels: int, wavelength_nm: ArrayLike | None = None, *, topic: str = "", hints: TopicHints | None = None
) -> str | None:
    """Which spectrometer a spectrum comes from: ``"vis-nir"``, ``"nir"``, ``"combined"`` or None."""
    wl = np.asarray([] if wavelength_nm is None else wavelength_nm, dtype=np.float64).reshape(-1)
    for kind, n in SPECTRUM_PIXELS.items():
        if n_pixels != n:
            continue
        if wl.size == n and kind != "combined":
            ref = load_spectrometer(kind).wavelength_nm
            # a device's own wavelength calibration differs a little from the nominal grid
            if abs(wl[0] - ref[0]) > 50.0 or abs(wl[-1] - ref[-1]) > 50.0:
                continue
        return kind
    hinted = (hints or TopicHints()).spectrum_for(topic)
    return hinted if hinted is not None and n_pixels == SPECTRUM_PIXELS[hinted] else None


def split_combined(counts: ArrayLike) -> dict[str, NDArray[np.float64]]:
    """Split a combined spectrum (256 VIS-NIR counts then 128 NIR counts) by spectrometer [counts]."""
    arr = np.asarray(counts, dtype=np.float64).reshape(-1)
    if arr.size != SPECTRUM_PIXELS["combined"]:
        raise InputError(f"a combined spectrum has 384 values (256 VIS-NIR + 128 NIR); got {arr.size}")
    n = SPECTRUM_PIXELS["vis-nir"]
    return {"vis-nir": arr[:n], "nir": arr[n:]}


def spectrometer_for(camera: str) -> str:
    """The spectrometer that calibrates ``camera`` (``"vnir"`` → ``"vis-nir"``, ``"swir"`` → ``"nir"``)."""
    return PAIRINGS[camera]


@dataclass(frozen=True)
class Pairing:
    """Result of :func:`pair_nearest`.

    Attributes
    ----------
    index : (n_frames,) int64 ndarray
        Index of the paired spectrum per camera frame; -1 where dropped.
    skew_ns : (n_frames,) int64 ndarray
        |camera time − spectrum time| [ns]; -1 where dropped.
    n_dropped : int
        Frames with no spectrum within the maximum skew.
    """

    index: NDArray[np.int64]
    skew_ns: NDArray[np.int64]
    n_dropped: int


def seconds_to_ns(seconds: float, *, name: str = "max_skew_s") -> int:
    """A user-facing duration [s] as integer nanoseconds (rounded), the unit pairing works in.

    Raises
    ------
    InputError
        ``seconds`` is not a finite number ≥ 0 (``name`` says which option).
    """
    try:
        value = float(seconds)
    except (TypeError, ValueError):
        raise InputError(f"{name}={seconds!r} must be a finite number ≥ 0 [s]") from None
    if not np.isfinite(value) or value < 0:
        raise InputError(f"{name}={seconds} must be a finite number ≥ 0 [s]")
    return round(value * 1e9)


def pair_nearest(camera_time_ns: ArrayLike, spectrum_time_ns: ArrayLike, *, max_skew_ns: int) -> Pairing:
    """Pair every camera frame with the spectrum nearest in time, dropping pairs beyond ``max_skew_ns``.

    The one pairing rule of the package (batch, campaign building and the streaming calibrator):
    nearest timestamp, ties to the earlier spectrum (already fully integrated when the frame was
    taken), integer nanoseconds throughout.

    Parameters
    ----------
    camera_time_ns : (n_frames,) array_like of int
        Camera timestamps [ns].
    spectrum_time_ns : (n_spectra,) array_like of int
        Spectrum timestamps [ns], any order.
    max_skew_ns : int
        Largest accepted time difference [ns] (:func:`seconds_to_ns` converts an option in
        seconds); frames without a partner are dropped and counted.

    Examples
    --------
    >>> pair_nearest([0, 10, 5_000_000_000], [1, 9], max_skew_ns=1_000_000_000).index.tolist()
    [0, 1, -1]
    """
    cam = np.asarray(camera_time_ns, dtype=np.int64).reshape(-1)
    spec = np.asarray(spectrum_time_ns, dtype=np.int64).reshape(-1)
    if isinstance(max_skew_ns, bool) or not isinstance(max_skew_ns, int | np.integer) or max_skew_ns < 0:
        raise InputError(f"max_skew_ns={max_skew_ns!r} must be an integer ≥ 0 [ns]")
    index = np.full(cam.shape, -1, dtype=np.int64)
    skew = np.full(cam.shape, -1, dtype=np.int64)
    if spec.size and cam.size:
        order = np.argsort(spec, kind="stable")
        sorted_t = spec[order]
        right = np.clip(np.searchsorted(sorted_t, cam), 0, sorted_t.size - 1)
        left = np.clip(right - 1, 0, sorted_t.size - 1)
        d_left = np.abs(cam - sorted_t[left])
        d_right = np.abs(sorted_t[right] - cam)
        best = np.where(d_left <= d_right, left, right)
        best_skew = np.minimum(d_left, d_right)
        ok = best_skew <= int(max_skew_ns)
        index[ok] = order[best[ok]]
        skew[ok] = best_skew[ok]
    return Pairing(index=index, skew_ns=skew, n_dropped=int(np.count_nonzero(index < 0)))


@dataclass(frozen=True, eq=False)
class CameraItem:
    """One camera frame with its paired spectrum, ready to calibrate (arrays load on demand).

    Attributes
    ----------
    frame : str
        Frame name (``<bag>_<index>``).
    camera : str
        ``"vnir"`` or ``"swir"``.
    timestamp_ns : int or None
        Camera time [ns since epoch].
    load_cube : callable
        () → (rows, cols, bands) float32 cube [counts]; raises ``FrameError`` on a bad cube.
    load_spectrum : callable
        () → (n_pixels,) raw spectrum of the paired spectrometer [counts].
    spectrum_source : str
        Where the spectrum comes from (file or topic).
    spectrum_timestamp_ns : int or None
        Spectrum time [ns].
    skew_ns : int or None
        |camera − spectrum| time [ns].
    spectrometer_integration_time_ms, camera_integration_time_ms : float or None
        As recorded [ms]; None when the input does not say.
    fwhm_nm : (bands,) ndarray or None
        Band widths [nm] where known.
    dropped_reason : str or None
        Set when no spectrum lies within the maximum skew: the frame is dropped, not calibrated.
    source_topic : str or None
        Bag topic the cube came from (None for files).
    camera_temperature_c, spectrometer_temperature_c : float or None
        Sensor temperatures where the recording has them [°C] (dark models use them).
    attitude_deg : (pitch, roll, heading) tuple of float or None
        The robot's attitude at the spectrum [deg] where the recording has it (an IMU); the tile
        correction (:mod:`hyperdrive.calibration.attitude`) uses it.
    saturation_count : float or None
        Where this frame saturates, from its own raw-frame sidecar (``saturation_value``) or cube
        record [counts]; None when the input does not say (the white model's count applies).
    """

    frame: str
    camera: str
    timestamp_ns: int | None
    load_cube: Callable[[], NDArray[np.float32]]
    load_spectrum: Callable[[], NDArray[np.float64]]
    spectrum_source: str = ""
    spectrum_timestamp_ns: int | None = None
    skew_ns: int | None = None
    spectrometer_integration_time_ms: float | None = None
    camera_integration_time_ms: float | None = None
    fwhm_nm: NDArray[np.float64] | None = None
    dropped_reason: str | None = None
    source_topic: str | None = None
    camera_temperature_c: float | None = None
    spectrometer_temperature_c: float | None = None
    attitude_deg: tuple[float, float, float] | None = None
    saturation_count: float | None = None
