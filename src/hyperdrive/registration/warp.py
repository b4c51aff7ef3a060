"""Warp the VNIR and SWIR cubes into the RGB frame and crop them to their common rectangle.

Paper Section III-A: both cubes are mapped into the RGB frame with projective transforms and the
fused VIS–SWIR cube (1012×1666×33 for the HYPER DRIVE system) is cropped to the region the two
cameras share. Here:

1. the valid area of each camera in the RGB frame is the set of RGB pixels whose interpolation
   support lies entirely inside that cube (a warped all-ones image that stays exactly 1);
2. the two areas are intersected and the largest axis-aligned rectangle inside the intersection is
   found (:func:`maximal_rectangle`);
3. the warp restricted to that rectangle is prepared once (:class:`Registrar`); each frame is then
   warped straight into the output band planes, optionally on several threads and optionally into
   a downscaled RGB grid (``output_scale``). Bilinear warps with the default ``"float-maps"`` method
   run the fused numba kernel of :mod:`hyperdrive.registration.bilinear` (the support and weights
   of every output pixel computed once, the band-interleaved source read once, SIMD over bands);
   without numba, and for the other methods and interpolations, OpenCV warps cache-sized row
   tiles, four bands per call (:mod:`hyperdrive.registration.tiles`). Both use the same float32
   coordinates and agree to float32 rounding (≤ 1e-6 on values in [0, 1)).

NaN pixels stay NaN without smearing: a cube with NaN is resampled as value·weight / weight with
weight = finite mask, and an output pixel is NaN when less than half of its interpolation weight
comes from finite pixels.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive._kernels import kernel
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.registration.bilinear import FusedEngine, bilinear_table, uses_fused
from hyperdrive.registration.errors import RegistrationError
from hyperdrive.registration.homography import load_homographies, scale_homography, validate_homography
from hyperdrive.registration.rectangle import RECTANGLE_METHODS, Box, maximal_rectangle
from hyperdrive.registration.tiles import DEFAULT_TILE_ROWS, WARP_METHODS, CameraWarp, TileEngine

__all__ = [
    "INTERPOLATIONS",
    "RECTANGLE_METHODS",
    "WARP_METHODS",
    "Registrar",
    "RegistrationResult",
    "maximal_rectangle",
    "register",
    "valid_area",
]

#: interpolation name → OpenCV flag
INTERPOLATIONS: dict[str, int] = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC}

#: memory layouts of the registered cube; both are (rows, cols, bands) arrays. "bsq" backs it with
#: contiguous band planes (``cube[..., k]`` is contiguous, which makes band indices ~3× faster);
#: "bip" is a C-contiguous band-interleaved array
_LAYOUTS = ("bsq", "bip")


def valid_area(
    h: ArrayLike, cube_shape: tuple[int, int], rgb_shape: tuple[int, int], *, interpolation: str = "linear"
) -> NDArray[np.bool_]:
    """RGB pixels whose whole interpolation support lies inside a ``cube_shape`` cube mapped by ``h``.

    Parameters
    ----------
    h : (3, 3) array_like
        Cube pixels → RGB pixels, (x, y) = (col, row).
    cube_shape, rgb_shape : tuple of int
        ``(rows, cols)`` of the cube and the RGB frame [px].
    interpolation : {"nearest", "linear", "cubic"}
        Kernel the cubes will be resampled with.

    Returns
    -------
    (rgb_rows, rgb_cols) ndarray of bool
    """
    m = validate_homography(h)
    flag = _flag(interpolation)
    ones = np.ones((int(cube_shape[0]), int(cube_shape[1])), dtype=np.float32)
    w = cv2.warpPerspective(ones, m, (int(rgb_shape[1]), int(rgb_shape[0])), flags=flag, borderValue=0.0)
    return np.asarray(w >= (0.5 if flag == cv2.INTER_NEAREST else 1.0 - 1e-4))


def _flag(interpolation: str) -> int:
    if interpolation not in INTERPOLATIONS:
        raise ConfigurationError(f"unknown interpolation {interpolation!r}; use one of {sorted(INTERPOLATIONS)}")
    return INTERPOLATIONS[interpolation]


@dataclass(frozen=True)
class RegistrationResult:
    """A fused VIS–SWIR cube in the RGB frame.

    Attributes
    ----------
    cube : (rows, cols, bands) ndarray of float32
        VNIR and SWIR bands sorted by wavelength, cropped to ``box`` (no NaN from the warp itself).
    wavelength_nm : (bands,) ndarray of float64
        Band centre wavelengths, increasing [nm].
    box : tuple of int
        ``(row0, row1, col0, col1)`` of the crop in the (scaled) RGB grid, half-open [px of that grid].
    rgb : ndarray or None
        The RGB image cropped to ``box`` (a view; resized to the scaled grid first when
        ``output_scale < 1``), when one was given.
    output_scale : float
        Scale of the output grid relative to the RGB frame (1: native RGB pixels) [unitless].
    """

    cube: NDArray[np.float32]
    wavelength_nm: NDArray[np.float64]
    box: Box
    rgb: NDArray[np.generic] | None = None
    output_scale: float = 1.0


def _default_wavelengths(camera: str) -> NDArray[np.float64]:
    from hyperdrive.sensors.camera import load_camera

    return np.asarray(load_camera(camera).wavelength_nm, dtype=np.float64)


def _shape2(shape: tuple[int, ...], name: str) -> tuple[int, int]:
    if len(shape) < 2 or int(shape[0]) < 2 or int(shape[1]) < 2:
        raise InputError(f"{name} must start with (rows, cols) of at least 2×2, got {shape}")
    return int(shape[0]), int(shape[1])


_FLOAT_BITS = {
    np.dtype(np.float32): (np.uint32, np.uint32(0x7FFFFFFF), np.uint32(0x7F800000)),
    np.dtype(np.float64): (np.uint64, np.uint64(0x7FFFFFFFFFFFFFFF), np.uint64(0x7FF0000000000000)),
}


def _nonfinite(a: NDArray[Any]) -> tuple[bool, bool]:
    """``(holds inf, holds NaN)`` of an array (False, False for integers); one pass with numba."""
    if a.dtype.kind != "f" or a.size == 0:
        return False, False
    spec = _FLOAT_BITS.get(a.dtype)
    fn = kernel("nonfinite_kinds") if spec is not None and a.flags.c_contiguous else None
    if fn is None or spec is None:
        return bool(np.isinf(a).any()), bool(np.isnan(a).any())
    view, magnitude, inf = spec
    code = int(fn(a.reshape(-1).view(view), magnitude, inf))
    return bool(code & 1), bool(code & 2)


def _default_threads() -> int:
    return max(1, min(2, os.cpu_count() or 1))


class Registrar:
    """Precomputed registration of VNIR + SWIR cubes of fixed sizes into one RGB frame.

    The valid areas, the crop rectangle and the per-pixel warp tables are prepared once; each call
    then warps both cubes straight into the output (the fused kernel of
    :mod:`hyperdrive.registration.bilinear`, or OpenCV in row tiles: :mod:`hyperdrive.registration.tiles`).

    Parameters
    ----------
    vnir_shape, swir_shape : tuple of int
        ``(rows, cols)`` (a third entry, the band count, is ignored) of the cubes [px].
    rgb_shape : tuple of int
        ``(rows, cols)`` of the RGB frame [px].
    homographies : pair of (3, 3) array_like, optional
        ``(H_vnir→rgb, H_swir→rgb)`` on (x, y) = (col, row); default: the shipped HYPER DRIVE pair
        (for native 215×407 / 168×211 cubes and the 2052×2464 RGB frame; use
        :func:`~hyperdrive.registration.homography.scale_homography` for binned data).
    interpolation : {"linear", "nearest", "cubic"}
        Resampling kernel.
    vnir_wavelength_nm, swir_wavelength_nm : array_like, optional
        Band wavelengths [nm]; default: the shipped cameras' ``load_camera(...).wavelength_nm``.
    fixed_point : bool, optional
        Legacy switch: True selects ``method="fixed-maps"``, False ``"float-maps"``; None (default)
        leaves ``method`` in charge.
    layout : {"bsq", "bip"}
        Memory layout of ``.cube`` (always indexed (rows, cols, bands)): ``"bsq"`` (default) is a view of
        contiguous band planes, so band slices for indices are contiguous; ``"bip"`` is C-contiguous.
    method : {"float-maps", "perspective", "fixed-maps"}
        How each tile is warped (:data:`WARP_METHODS`); ``"float-maps"`` (default, one float32
        coordinate map per camera computed once) is about twice as fast as ``"perspective"``.
    output_scale : float
        Register into the RGB grid scaled by this factor, ``0 < s ≤ 1`` (0.5: a 1026×1232 grid for
        the 2052×2464 frame, pixel *i* centred on RGB pixel ``2i + 0.5``); the VNIR cube is ~19×
        upsampled at full scale, so 0.5 loses little and writes 4× less [unitless].
    threads : int, optional
        Worker threads over tiles (default: min(2, CPU count)); 1 runs in the calling thread.
    tile_rows : int
        Output rows per tile [px].

    Examples
    --------
    >>> reg = Registrar((215, 407), (168, 211), (2052, 2464))  # doctest: +SKIP
    >>> reg.output_shape  # doctest: +SKIP
    (1012, 1666, 33)
    """

    def __init__(
        self,
        vnir_shape: tuple[int, ...],
        swir_shape: tuple[int, ...],
        rgb_shape: tuple[int, ...],
        homographies: tuple[ArrayLike, ArrayLike] | None = None,
        *,
        interpolation: str = "linear",
        vnir_wavelength_nm: ArrayLike | None = None,
        swir_wavelength_nm: ArrayLike | None = None,
        fixed_point: bool | None = None,
        layout: str = "bsq",
        method: str = "float-maps",
        output_scale: float = 1.0,
        threads: int | None = None,
        tile_rows: int = DEFAULT_TILE_ROWS,
    ) -> None:
        self._flag = _flag(interpolation)
        if layout not in _LAYOUTS:
            raise ConfigurationError(f"unknown layout {layout!r}; use one of {sorted(_LAYOUTS)}")
        if fixed_point is not None:
            method = "fixed-maps" if fixed_point else "float-maps"
        if method not in WARP_METHODS:
            raise ConfigurationError(f"unknown warp method {method!r}; use one of {list(WARP_METHODS)}")
        scale = float(output_scale)
        if not (np.isfinite(scale) and 0.0 < scale <= 1.0):
            raise InputError(f"output_scale must lie in (0, 1], got {output_scale!r}")
        n_threads = _default_threads() if threads is None else int(threads)
        if n_threads < 1 or int(tile_rows) < 1:
            raise InputError(f"threads and tile_rows must be ≥ 1, got {threads} and {tile_rows}")
        self.layout = layout
        self.method = method
        self.interpolation = interpolation
        self.output_scale = scale
        self.vnir_shape = _shape2(tuple(vnir_shape), "vnir_shape")
        self.swir_shape = _shape2(tuple(swir_shape), "swir_shape")
        self.rgb_shape = _shape2(tuple(rgb_shape), "rgb_shape")
        #: the grid the output lives in: the RGB frame scaled by ``output_scale`` [px]
        self.grid_shape = (max(2, int(self.rgb_shape[0] * scale)), max(2, int(self.rgb_shape[1] * scale)))
        if homographies is None:
            homographies = load_homographies()
        if len(homographies) != 2:
            raise InputError("homographies must be a pair (H_vnir→rgb, H_swir→rgb) of 3×3 matrices")
        self.h_vnir = validate_homography(homographies[0], name="VNIR→RGB homography")
        self.h_swir = validate_homography(homographies[1], name="SWIR→RGB homography")
        wl_v = _default_wavelengths("vnir") if vnir_wavelength_nm is None else np.asarray(vnir_wavelength_nm, float)
        wl_s = _default_wavelengths("swir") if swir_wavelength_nm is None else np.asarray(swir_wavelength_nm, float)
        for name, wl in (("vnir_wavelength_nm", wl_v), ("swir_wavelength_nm", wl_s)):
            if wl.ndim != 1 or wl.size == 0 or not np.all(np.isfinite(wl)) or np.any(wl <= 0):
                raise InputError(f"{name} must be a non-empty 1-D array of positive finite wavelengths [nm]")
        self._n_vnir, self._n_swir = wl_v.size, wl_s.size
        wl = np.concatenate([wl_v, wl_s])
        order = np.argsort(wl, kind="stable")
        self.wavelength_nm: NDArray[np.float64] = wl[order]
        # position of each camera's band k in the sorted output
        dest = np.empty(wl.size, dtype=np.intp)
        dest[order] = np.arange(wl.size)

        hs = [self.h_vnir, self.h_swir]
        if scale != 1.0:
            hs = [scale_homography(h, rgb_scale=1.0 / scale) for h in hs]
        mask = valid_area(hs[0], self.vnir_shape, self.grid_shape, interpolation=interpolation)
        mask &= valid_area(hs[1], self.swir_shape, self.grid_shape, interpolation=interpolation)
        box = maximal_rectangle(mask)
        if box[1] - box[0] < 1 or box[3] - box[2] < 1:
            raise RegistrationError(
                "the VNIR and SWIR cubes do not overlap in the RGB frame; check the homographies, their direction "
                "(cube→RGB) and the cube/RGB sizes (use scale_homography for binned data)"
            )
        self.box: Box = box
        r0, r1, c0, c1 = box
        shift = np.array([[1.0, 0.0, -c0], [0.0, 1.0, -r0], [0.0, 0.0, 1.0]])
        dests = (dest[: self._n_vnir], dest[self._n_vnir :])
        crop = (r1 - r0, c1 - c0)
        self._engine: TileEngine | FusedEngine
        small = max(self.vnir_shape[0] * self.vnir_shape[1], self.swir_shape[0] * self.swir_shape[1]) < 2**31
        if small and uses_fused(self._flag, method, (self._n_vnir, self._n_swir)):  # int32 pixel tables
            tables = [
                bilinear_table(shift @ h, shape, crop)
                for h, shape in zip(hs, (self.vnir_shape, self.swir_shape), strict=True)
            ]
            self._engine = FusedEngine(tables, dests, self.output_shape, threads=n_threads)
        else:
            cams = [CameraWarp(shift @ h, crop, self._flag, method) for h in hs]
            self._engine = TileEngine(cams, dests, self.output_shape, tile_rows=tile_rows, threads=n_threads)

    @property
    def output_shape(self) -> tuple[int, int, int]:
        """``(rows, cols, bands)`` of the registered cube."""
        r0, r1, c0, c1 = self.box
        return (r1 - r0, c1 - c0, int(self.wavelength_nm.size))

    def _buffer(self, out: NDArray[np.float32] | None) -> NDArray[np.float32]:
        rows, cols, bands = self.output_shape
        if self.layout == "bip":
            if out is not None:
                raise ConfigurationError("out= is supported for layout='bsq' only")
            return np.empty((rows, cols, bands), dtype=np.float32)
        if out is None:
            return np.empty((bands, rows, cols), dtype=np.float32)
        planes = np.moveaxis(out, 2, 0)
        if out.shape != self.output_shape or out.dtype != np.float32 or not planes.flags.c_contiguous:
            raise InputError(
                f"out must be a float32 band-plane cube of shape {self.output_shape} (from a previous call "
                "with layout='bsq')"
            )
        return planes

    def _check(
        self, cube: ArrayLike, shape: tuple[int, int], n_bands: int, name: str
    ) -> tuple[NDArray[np.float32], bool]:
        """The cube as float32 and whether it may hold NaN (inf is refused)."""
        a = np.asarray(cube)
        if a.ndim == 2:
            a = a[..., None]
        if a.ndim != 3 or a.shape[:2] != shape or a.shape[2] != n_bands:
            raise InputError(
                f"{name} cube must have shape {(*shape, n_bands)} (rows, cols, bands) for this registrar, got {a.shape}"
            )
        if a.dtype.kind not in "uif":
            raise InputError(f"{name} cube must be numeric, got dtype {a.dtype}")
        has_inf, has_nan = _nonfinite(a)
        if has_inf:
            raise InputError(f"{name} cube contains inf; replace invalid pixels with NaN")
        return a.astype(np.float32, copy=False), has_nan

    def __call__(
        self,
        vnir_cube: ArrayLike,
        swir_cube: ArrayLike,
        *,
        rgb: ArrayLike | None = None,
        out: NDArray[np.float32] | None = None,
    ) -> RegistrationResult:
        """Register one frame pair.

        Parameters
        ----------
        vnir_cube : (vnir_rows, vnir_cols, n_vnir) array_like
            VNIR cube (digital counts or reflectance; NaN marks invalid pixels).
        swir_cube : (swir_rows, swir_cols, n_swir) array_like
            SWIR cube.
        rgb : (rgb_rows, rgb_cols[, 3]) array_like, optional
            RGB image to crop alongside.
        out : ndarray, optional
            ``layout="bsq"`` only: the ``.cube`` of an earlier result to overwrite, which saves the
            allocation and page faults of a new 220 MB cube per frame in a streaming loop.

        Returns
        -------
        RegistrationResult
        """
        v, v_nan = self._check(vnir_cube, self.vnir_shape, self._n_vnir, "VNIR")
        s, s_nan = self._check(swir_cube, self.swir_shape, self._n_swir, "SWIR")
        buf = self._buffer(out)
        if isinstance(self._engine, FusedEngine):
            self._engine.run((v, s), buf, (v_nan, s_nan), planes=self.layout == "bsq")
        else:
            self._engine.run((v, s), buf, planes=self.layout == "bsq")
        cube = np.moveaxis(buf, 0, 2) if self.layout == "bsq" else buf
        r0, r1, c0, c1 = self.box
        crop = None
        if rgb is not None:
            img = np.asarray(rgb)
            if img.shape[:2] != self.rgb_shape:
                raise InputError(f"rgb must have shape {self.rgb_shape} (+ channels), got {img.shape}")
            if self.output_scale != 1.0:
                img = cv2.resize(img, (self.grid_shape[1], self.grid_shape[0]), interpolation=cv2.INTER_AREA)
            crop = img[r0:r1, c0:c1]
        return RegistrationResult(
            cube=cube, wavelength_nm=self.wavelength_nm.copy(), box=self.box, rgb=crop, output_scale=self.output_scale
        )


def register(
    vnir_cube: ArrayLike,
    swir_cube: ArrayLike,
    rgb_shape: tuple[int, ...],
    homographies: tuple[ArrayLike, ArrayLike] | None = None,
    *,
    rgb: ArrayLike | None = None,
    interpolation: str = "linear",
    vnir_wavelength_nm: ArrayLike | None = None,
    swir_wavelength_nm: ArrayLike | None = None,
    layout: str = "bsq",
    output_scale: float = 1.0,
) -> RegistrationResult:
    """Warp a VNIR and a SWIR cube into the RGB frame and crop to their largest common rectangle.

    Paper Section III-A; with the shipped homographies, native cubes (215×407×24, 168×211×9) and the
    2052×2464 RGB frame the result is the paper's 1012×1666×33 cube. For many frames of one size use
    :class:`Registrar`, which precomputes the tables once.

    Parameters
    ----------
    vnir_cube : (rows, cols, n_vnir) array_like
        VNIR cube.
    swir_cube : (rows, cols, n_swir) array_like
        SWIR cube.
    rgb_shape : tuple of int
        ``(rows, cols)`` of the RGB frame [px] (a channel entry is ignored).
    homographies : pair of (3, 3) array_like, optional
        ``(H_vnir→rgb, H_swir→rgb)`` on (x, y) = (col, row); default: the shipped pair.
    rgb : array_like, optional
        RGB image, returned cropped.
    interpolation : {"linear", "nearest", "cubic"}
        Resampling kernel.
    vnir_wavelength_nm, swir_wavelength_nm : array_like, optional
        Band wavelengths [nm]; default: the shipped cameras'.
    layout : {"bsq", "bip"}
        Memory layout of ``.cube`` (see :class:`Registrar`).
    output_scale : float
        Scale of the output grid relative to the RGB frame, ``0 < s ≤ 1`` (default 1: native RGB
        pixels; see :class:`Registrar`) [unitless].

    Returns
    -------
    RegistrationResult
        ``.cube`` (rows, cols, bands) float32 sorted by wavelength, ``.wavelength_nm``, ``.box``, ``.rgb``.

    Examples
    --------
    >>> import numpy as np
    >>> res = register(np.ones((215, 407, 24)), np.ones((168, 211, 9)), (2052, 2464))  # doctest: +SKIP
    >>> res.cube.shape  # doctest: +SKIP
    (1012, 1666, 33)
    """
    v = np.asarray(vnir_cube)
    s = np.asarray(swir_cube)
    if v.ndim not in (2, 3) or s.ndim not in (2, 3):
        raise InputError(f"cubes must be (rows, cols, bands); got VNIR {v.shape} and SWIR {s.shape}")
    reg = Registrar(
        v.shape,
        s.shape,
        tuple(rgb_shape),
        homographies,
        interpolation=interpolation,
        vnir_wavelength_nm=vnir_wavelength_nm,
        swir_wavelength_nm=swir_wavelength_nm,
        layout=layout,
        output_scale=output_scale,
    )
    return reg(v, s, rgb=rgb)
