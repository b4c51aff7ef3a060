"""Full raw snapshot-mosaic sensor frames of a simulated camera unit (binning 1 only).

A :class:`~hyperdrive.simulation.sensors.CameraSimulator` renders the demosaiced cube: the
selected bands of the mosaic cells inside the one-cell border (215×407×24 VNIR, 168×211×9 SWIR).
The sensor also records the border cells and the unselected positions (VNIR band index 20, 659 nm),
so :class:`RawSensor` completes the unit with

* band weights of every mosaic position, from the vendor responses with the same optics and photon
  weighting as :meth:`CameraSimulator._weights <hyperdrive.simulation.sensors.CameraSimulator>`;
* fixed patterns of every (cell, position): the unit's own ``pixel_gain`` / ``dark_bias`` /
  ``dark_current`` where the cube has them; elsewhere the smooth vignetting of the nearest band in
  wavelength (5×5 mean of its gain map), extended one cell outwards by linear extrapolation (the
  fall-off continues towards the edges), times a fresh PRNU of the middle of the camera's range, and
  fresh bias and dark-current maps of the camera's physics (hot and defect pixels included);
* the same noise model (shot + read noise, quantisation, clipping) for every pixel.

Sensor pixels outside the whole mosaic cells of the filter area (the last 3 rows and columns of the
VNIR sensor, the first row/column and the last 1 of the SWIR sensor) see no filter of the pattern;
they record dark counts (bias + dark current + noise).

:meth:`RawSensor.frame` puts the cube's own counts into the frame, so that
``demosaic(frame, camera)`` returns exactly the cube the simulator wrote.
"""

from __future__ import annotations

import zlib

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from hyperdrive.errors import InputError
from hyperdrive.io.rawframe import RawFrameHeader, header_for
from hyperdrive.sensors.mosaic import mosaic
from hyperdrive.simulation.camera_physics import dark_current_maps
from hyperdrive.simulation.sensors import CameraSimulator
from hyperdrive.simulation.sun import WAVELENGTH_NM

__all__ = ["RawSensor", "position_weights", "raw_frames"]

#: window of the mean that separates vignetting from PRNU [mosaic cells]
_SMOOTH_CELLS = 5


def _seed(*parts: int | str) -> list[int]:
    return [zlib.crc32(p.encode()) if isinstance(p, str) else int(p) & 0xFFFFFFFF for p in parts]


def position_weights(sim: CameraSimulator, positions: tuple[int, ...]) -> NDArray[np.float64]:
    """Band weights of mosaic ``positions`` (vendor band indices) on the simulation grid.

    Response × optics transmission × photon weight (λ / 1000 nm) × dλ / π, as the simulator's
    own ``weights`` for the selected bands.

    Returns
    -------
    (len(positions), n_wl) ndarray [per sr]
    """
    cam = sim.camera
    optics = np.ones_like(WAVELENGTH_NM)
    for comp in cam.optical_components:
        t = np.interp(WAVELENGTH_NM, comp.sample_points_nm, comp.transmission, left=0.0, right=0.0)
        optics *= np.clip(t, 0.0, 1.0)
    by_index = {b.index: b for b in cam.bands}
    resp = np.zeros((len(positions), WAVELENGTH_NM.size))
    for row, k in enumerate(positions):
        resp[row] = np.clip(
            np.interp(WAVELENGTH_NM, cam.sample_points_nm, by_index[k].response, left=0, right=0), 0, None
        )
    return np.asarray(resp * optics * (WAVELENGTH_NM / 1000.0) * np.gradient(WAVELENGTH_NM) / np.pi)


class RawSensor:
    """Complete a binning-1 camera unit to full raw sensor frames.

    Parameters
    ----------
    sim : CameraSimulator
        The unit (binning 1); its fixed patterns stay those of the cube pixels.

    Attributes
    ----------
    selected : tuple of int
        Vendor band index of each cube band (cube order).
    extra : tuple of int
        Mosaic positions the cube does not hold (VNIR: ``(20,)``; SWIR: none).
    extra_weights : (n_extra, n_wl) ndarray
        Band weights of ``extra`` (see :func:`position_weights`) [per sr].
    gain, bias, current : (grid_rows, grid_cols, n_mosaic) float32 ndarray
        Fixed patterns of every mosaic cell and position, vendor band-index order
        [unitless, counts, counts/ms at 25 °C].
    background_bias, background_current : (sensor_rows, sensor_cols) float32 ndarray
        Dark of every sensor pixel (used outside the whole mosaic cells) [counts, counts/ms at 25 °C].

    Examples
    --------
    >>> from hyperdrive.sensors.camera import load_camera
    >>> raw = RawSensor(CameraSimulator(load_camera("vnir")))  # doctest: +SKIP
    >>> raw.extra  # doctest: +SKIP
    (20,)
    """

    def __init__(self, sim: CameraSimulator) -> None:
        if sim.binning != 1:
            raise InputError(
                f"raw sensor frames exist only at binning 1, got binning {sim.binning}: a binned preset's cube is "
                "not decimated from a sensor frame; use preset 'paper' or leave raw frames off"
            )
        cam = sim.camera
        self.sim = sim
        self.camera = cam
        self.selected: tuple[int, ...] = tuple(int(k) for k in cam.band_indices)
        self.extra: tuple[int, ...] = tuple(k for k in range(cam.n_mosaic) if k not in self.selected)
        self.extra_weights = position_weights(sim, self.extra)
        #: column of each mosaic position in a signal laid out as (cube bands, then extra)
        self.columns = np.argsort(np.array(self.selected + self.extra, dtype=np.int64))
        self.gain, self.bias, self.current, self.background_bias, self.background_current = self._fixed_patterns()

    def _fixed_patterns(self) -> tuple[NDArray[np.float32], ...]:
        cam, sim = self.camera, self.sim
        rng = np.random.default_rng(_seed(sim.unit_seed, cam.name, "raw-fpn"))
        grid_rows, grid_cols = cam.mosaic_grid_shape
        rows, cols, _ = sim.shape
        smooth = np.empty((rows, cols, cam.n_mosaic), dtype=np.float64)
        for j, k in enumerate(self.selected):
            smooth[..., k] = ndimage.uniform_filter(sim.pixel_gain[..., j].astype(np.float64), _SMOOTH_CELLS)
        wavelength = {b.index: b.wavelength_nm for b in cam.bands}
        for k in self.extra:
            nearest = min(self.selected, key=lambda s: abs(wavelength[s] - wavelength[k]))
            smooth[..., k] = smooth[..., nearest]
        pad = ((grid_rows - rows) // 2, (grid_cols - cols) // 2)
        widths = ((pad[0], grid_rows - rows - pad[0]), (pad[1], grid_cols - cols - pad[1]), (0, 0))
        smooth = np.pad(smooth, widths, mode="reflect", reflect_type="odd")
        prnu = float(np.mean(sim.physics.prnu_sigma_range))
        gain = (np.clip(smooth, 0.0, None) * (1.0 + prnu * rng.standard_normal(smooth.shape))).astype(np.float32)
        bias, current = dark_current_maps(sim.physics, smooth.shape, rng)
        inner = (slice(pad[0], pad[0] + rows), slice(pad[1], pad[1] + cols), list(self.selected))
        gain[inner] = sim.pixel_gain
        bias[inner] = sim.dark_bias
        current[inner] = sim.dark_current
        background_bias, background_current = dark_current_maps(sim.physics, (cam.sensor_rows, cam.sensor_cols), rng)
        return gain, bias, current, background_bias, background_current

    def extra_table(
        self, irradiance: NDArray[np.float64], reflectance: NDArray[np.float64], integration_time_ms: float
    ) -> NDArray[np.float64]:
        """Unit-gain signal of the ``extra`` positions (``CameraSimulator.band_signal`` for them).

        Parameters
        ----------
        irradiance : (n_wl,) ndarray [W m⁻² nm⁻¹]
        reflectance : (n_entries, n_wl) ndarray [0–1]
        integration_time_ms : float [ms]

        Returns
        -------
        (n_entries, n_extra) ndarray [counts]
        """
        return np.asarray(
            ((reflectance * irradiance) @ self.extra_weights.T) * (self.sim.gain_counts_per_unit * integration_time_ms)
        )

    def frame(
        self,
        signal: NDArray[np.floating],
        cube_counts: NDArray[np.uint16],
        integration_time_ms: float,
        *,
        temperature_c: float,
        rng: np.random.Generator,
    ) -> NDArray[np.float32]:
        """One raw sensor frame around the cube counts already exposed.

        Parameters
        ----------
        signal : (grid_rows, grid_cols, n_bands + n_extra) ndarray
            Unit-gain signal of every mosaic cell: cube bands (cube order) then ``extra`` [counts].
        cube_counts : (rows, cols, n_bands) uint16 ndarray
            The exposed cube (``CameraSimulator.expose``) [counts]; copied into the frame unchanged.
        integration_time_ms : float [ms]
        temperature_c : float [°C]
        rng : numpy.random.Generator
            Noise of the completed pixels (keep it apart from the cube's generator).

        Returns
        -------
        (sensor_rows, sensor_cols) float32 ndarray
            [counts]; ``demosaic(frame, camera)`` equals ``cube_counts``.
        """
        cam, sim = self.camera, self.sim
        expected = (*cam.mosaic_grid_shape, cam.n_mosaic)
        if signal.shape != expected or cube_counts.shape != sim.shape:
            raise InputError(
                f"raw frame of {cam.name}: signal {signal.shape} / cube {cube_counts.shape} must be {expected} / "
                f"{sim.shape}"
            )
        scale = np.float32(sim.dark_scale(integration_time_ms, temperature_c))
        per_position = signal[..., self.columns].astype(np.float32)
        mean = np.maximum(self.gain * per_position + self.bias + self.current * scale, np.float32(0.0))
        # the simulator's own noise model (shot + read noise, quantisation, clipping)
        counts = sim._noisy(mean, self.bias, rng)
        rows, cols, _ = sim.shape
        r0, c0 = (expected[0] - rows) // 2, (expected[1] - cols) // 2
        counts[r0 : r0 + rows, c0 : c0 + cols, list(self.selected)] = cube_counts
        background_mean = self.background_bias + self.background_current * scale
        background = sim._noisy(background_mean, self.background_bias, rng)
        return np.asarray(mosaic(counts, cam, dtype=np.float32, background=background), dtype=np.float32)


def raw_frames(
    sensors: dict[str, RawSensor],
    signal: dict[str, NDArray[np.floating]],
    counts: dict[str, NDArray[np.uint16]],
    times: dict[str, float],
    time_ns: int,
    temperature_c: float,
    rng: np.random.Generator,
) -> tuple[dict[str, NDArray[np.float32]], dict[str, RawFrameHeader]]:
    """Raw frames and vendor headers of every camera of one rendered frame.

    Parameters
    ----------
    sensors : dict
        Camera → :class:`RawSensor`.
    signal, counts : dict
        Camera → full-grid signal and exposed cube (see :meth:`RawSensor.frame`).
    times : dict
        Camera → integration time [ms].
    time_ns : int
        Acquisition time [ns since epoch, UTC].
    temperature_c : float
        Sensor temperature [°C].
    rng : numpy.random.Generator

    Returns
    -------
    (dict, dict)
        Camera → (sensor_rows, sensor_cols) float32 frame [counts]; camera → header.
    """
    frames: dict[str, NDArray[np.float32]] = {}
    headers: dict[str, RawFrameHeader] = {}
    for c, sensor in sensors.items():
        frame = sensor.frame(signal[c], counts[c], times[c], temperature_c=temperature_c, rng=rng)
        frames[c] = frame
        headers[c] = header_for(
            frame,
            integration_time_ms=times[c],
            timestamp_ns=int(time_ns),
            saturation_value=float(sensor.camera.saturation_value),
            temperature_c=temperature_c,
            sensor_bit_depth=sensor.camera.bit_depth,
        )
    return frames, headers
