"""Warp the VNIR and SWIR cubes into the RGB frame and crop them to their common rectangle.

Paper Section III-A: both cubes are mapped into the RGB frame with projective transforms and the
fused VIS–SWIR cube (1012×1666×33 for the HYPER DRIVE system) is cropped to the region the two
cameras share. Here:

1. the valid area of each camera in the RGB frame is the set of RGB pixels whose interpolation
   support lies entirely inside that cube (a warped all-ones image that stays exactly 1);
2. the two areas are intersected and the largest axis-aligned rectangle inside the intersection is
   found (:func:`maximal_rectangle`);
3. remap tables restricted to that rectangle are built once (:class:`Registrar`), so each frame costs
   one ``cv2.remap`` per camera.

NaN pixels stay NaN without smearing: a cube with NaN is resampled as value·weight / weight with
weight = finite mask, and an output pixel is NaN when less than half of its interpolation weight
comes from finite pixels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.registration.errors import RegistrationError
from hyperdrive.registration.homography import load_homographies, validate_homography

__all__ = [
    "INTERPOLATIONS",
    "RECTANGLE_METHODS",
    "Registrar",
    "RegistrationResult",
    "maximal_rectangle",
    "register",
    "valid_area",
]

#: interpolation name → OpenCV flag
INTERPOLATIONS: dict[str, int] = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC}

#: OpenCV's channel limit per Mat (CV_CN_MAX)
_MAX_CHANNELS = 512

Box = tuple[int, int, int, int]

#: memory layouts of the registered cube; both are (rows, cols, bands) arrays. "bsq" backs it with
#: contiguous band planes (``cube[..., k]`` is contiguous, which makes band indices ~3× faster);
#: "bip" is a C-contiguous band-interleaved array
_LAYOUTS = ("bsq", "bip")


def _rect_histogram_stack(mask: NDArray[np.bool_]) -> tuple[int, Box]:
    # the classic O(rows·cols) algorithm: per row, the largest rectangle under the column-height histogram
    rows, cols = mask.shape
    heights = np.zeros(cols + 1, dtype=np.int64)
    best: tuple[int, Box] = (0, (0, 0, 0, 0))
    for r in range(rows):
        heights[:cols] = np.where(mask[r], heights[:cols] + 1, 0)
        hist = heights.tolist()
        stack: list[tuple[int, int]] = []  # (start column, height), heights increasing
        for c, h in enumerate(hist):
            start = c
            while stack and stack[-1][1] >= h:
                s, sh = stack.pop()
                area = sh * (c - s)
                if area > best[0]:
                    best = (area, (r - sh + 1, r + 1, s, c))
                start = s
            stack.append((start, h))
    return best


def _rect_row_dp(mask: NDArray[np.bool_]) -> tuple[int, Box]:
    # the same O(rows·cols) bound with NumPy-vectorised rows: for each column keep the height of the
    # run of ones ending in this row and the widest [left, right) span that run admits (LeetCode 85 DP)
    rows, cols = mask.shape
    idx = np.arange(cols)
    height = np.zeros(cols, dtype=np.int64)
    left = np.zeros(cols, dtype=np.int64)
    right = np.full(cols, cols, dtype=np.int64)
    best: tuple[int, Box] = (0, (0, 0, 0, 0))
    for r in range(rows):
        row = mask[r]
        if not row.any():
            height[:] = 0
            left[:] = 0
            right[:] = cols
            continue
        height = np.where(row, height + 1, 0)
        cur_left = np.maximum.accumulate(np.where(row, 0, idx + 1))
        cur_right = np.minimum.accumulate(np.where(row, cols, idx)[::-1])[::-1]
        left = np.where(row, np.maximum(left, cur_left), 0)
        right = np.where(row, np.minimum(right, cur_right), cols)
        area = (right - left) * height
        c = int(np.argmax(area))
        if area[c] > best[0]:
            best = (int(area[c]), (r - int(height[c]) + 1, r + 1, int(left[c]), int(right[c])))
    return best


#: maximal-rectangle algorithms (both exact, O(rows·cols)); "row-dp" is vectorised and ~50× faster
RECTANGLE_METHODS: dict[str, Callable[[NDArray[np.bool_]], tuple[int, Box]]] = {
    "histogram-stack": _rect_histogram_stack,
    "row-dp": _rect_row_dp,
}


def maximal_rectangle(mask: ArrayLike, *, method: str = "row-dp") -> Box:
    """Largest axis-aligned rectangle of ``True`` pixels in a binary mask.

    Parameters
    ----------
    mask : (rows, cols) array_like of bool
        Binary mask.
    method : {"row-dp", "histogram-stack"}
        Algorithm (see :data:`RECTANGLE_METHODS`); both are exact and O(rows·cols).

    Returns
    -------
    tuple of int
        ``(row0, row1, col0, col1)``, half-open (``mask[row0:row1, col0:col1]`` is all True);
        ``(0, 0, 0, 0)`` for an all-False mask.

    Examples
    --------
    >>> import numpy as np
    >>> m = np.zeros((4, 5), bool); m[1:3, 1:5] = True
    >>> maximal_rectangle(m)
    (1, 3, 1, 5)
    """
    m = np.asarray(mask)
    if m.ndim != 2:
        raise InputError(f"mask must be 2-D (rows, cols), got shape {m.shape}")
    if method not in RECTANGLE_METHODS:
        raise ConfigurationError(f"unknown maximal-rectangle method {method!r}; use one of {sorted(RECTANGLE_METHODS)}")
    m = m.astype(bool, copy=False)
    if not m.any():
        return (0, 0, 0, 0)
    # only the bounding box of the mask can hold the rectangle
    rr = np.flatnonzero(m.any(axis=1))
    cc = np.flatnonzero(m.any(axis=0))
    r0, c0 = int(rr[0]), int(cc[0])
    _, (a, b, c, d) = RECTANGLE_METHODS[method](m[r0 : rr[-1] + 1, c0 : cc[-1] + 1])
    return (a + r0, b + r0, c + c0, d + c0)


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
        ``(row0, row1, col0, col1)`` of the crop in the RGB frame, half-open [px].
    rgb : ndarray or None
        The RGB image cropped to ``box`` (a view), when one was given.
    """

    cube: NDArray[np.float32]
    wavelength_nm: NDArray[np.float64]
    box: Box
    rgb: NDArray[np.generic] | None = None


def _default_wavelengths(camera: str) -> NDArray[np.float64]:
    from hyperdrive.sensors.camera import load_camera

    return np.asarray(load_camera(camera).wavelength_nm, dtype=np.float64)


def _shape2(shape: tuple[int, ...], name: str) -> tuple[int, int]:
    if len(shape) < 2 or int(shape[0]) < 2 or int(shape[1]) < 2:
        raise InputError(f"{name} must start with (rows, cols) of at least 2×2, got {shape}")
    return int(shape[0]), int(shape[1])


class Registrar:
    """Precomputed registration of VNIR + SWIR cubes of fixed sizes into one RGB frame.

    The valid areas, the crop rectangle and the remap tables (restricted to the crop) are computed
    once; each call then costs one ``cv2.remap`` per camera plus the band interleave.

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
        Use OpenCV's fixed-point maps (1/32 px) instead of float maps. Default: fixed-point for the
        band-interleaved layout (faster for many channels), float for band planes (OpenCV's
        single-channel float path is the faster one there).
    layout : {"bsq", "bip"}
        Memory layout of ``.cube`` (always indexed (rows, cols, bands)): ``"bsq"`` (default) is a view of
        contiguous band planes, so band slices for indices are contiguous; ``"bip"`` is C-contiguous.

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
    ) -> None:
        self._flag = _flag(interpolation)
        if layout not in _LAYOUTS:
            raise ConfigurationError(f"unknown layout {layout!r}; use one of {sorted(_LAYOUTS)}")
        self.layout = layout
        self.interpolation = interpolation
        self.vnir_shape = _shape2(tuple(vnir_shape), "vnir_shape")
        self.swir_shape = _shape2(tuple(swir_shape), "swir_shape")
        self.rgb_shape = _shape2(tuple(rgb_shape), "rgb_shape")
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
        self._order: NDArray[np.intp] | None = None if np.array_equal(order, np.arange(wl.size)) else order
        self.wavelength_nm: NDArray[np.float64] = wl[order]
        # position of each camera's band k in the sorted output
        dest = np.empty(wl.size, dtype=np.intp)
        dest[order] = np.arange(wl.size)
        self._dest = (dest[: self._n_vnir], dest[self._n_vnir :])

        mask = valid_area(self.h_vnir, self.vnir_shape, self.rgb_shape, interpolation=interpolation)
        mask &= valid_area(self.h_swir, self.swir_shape, self.rgb_shape, interpolation=interpolation)
        box = maximal_rectangle(mask)
        if box[1] - box[0] < 1 or box[3] - box[2] < 1:
            raise RegistrationError(
                "the VNIR and SWIR cubes do not overlap in the RGB frame; check the homographies, their direction "
                "(cube→RGB) and the cube/RGB sizes (use scale_homography for binned data)"
            )
        self.box: Box = box
        fixed = layout == "bip" if fixed_point is None else bool(fixed_point)
        self._maps = [self._maps_for(self.h_vnir, fixed), self._maps_for(self.h_swir, fixed)]

    @property
    def output_shape(self) -> tuple[int, int, int]:
        """``(rows, cols, bands)`` of the registered cube."""
        r0, r1, c0, c1 = self.box
        return (r1 - r0, c1 - c0, int(self.wavelength_nm.size))

    def _maps_for(self, h: NDArray[np.float64], fixed_point: bool) -> tuple[Any, Any]:
        r0, r1, c0, c1 = self.box
        inv = np.linalg.inv(h)
        x = np.arange(c0, c1, dtype=np.float64)
        y = np.arange(r0, r1, dtype=np.float64)[:, None]
        den = inv[2, 0] * x + inv[2, 1] * y + inv[2, 2]
        mx = ((inv[0, 0] * x + inv[0, 1] * y + inv[0, 2]) / den).astype(np.float32)
        my = ((inv[1, 0] * x + inv[1, 1] * y + inv[1, 2]) / den).astype(np.float32)
        if fixed_point and self._flag != cv2.INTER_NEAREST:
            m1, m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
            return m1, m2
        return mx, my

    def _remap(self, cube: NDArray[np.float32], which: int) -> NDArray[np.float32]:
        m1, m2 = self._maps[which]
        chunks = []
        # OpenCV's cubic remap handles at most 4 channels per call
        step = 4 if self._flag == cv2.INTER_CUBIC else _MAX_CHANNELS
        for s in range(0, cube.shape[2], step):
            part = np.ascontiguousarray(cube[..., s : s + step])
            # replicate: the crop lies inside the valid area, so the border is never sampled except for
            # sub-pixel differences between warpPerspective's and remap's coordinate rounding
            out = cv2.remap(part, m1, m2, self._flag, borderMode=cv2.BORDER_REPLICATE)
            chunks.append(out.reshape(out.shape[0], out.shape[1], part.shape[2]))
        out = chunks[0] if len(chunks) == 1 else np.concatenate(chunks, axis=2)
        return np.asarray(out, dtype=np.float32)

    def _warp(self, cube: NDArray[np.float32], which: int) -> NDArray[np.float32]:
        finite = np.isfinite(cube)
        if self._flag == cv2.INTER_NEAREST or finite.all():
            return self._remap(cube, which)
        weight = self._remap(finite.astype(np.float32), which)
        value = self._remap(np.where(finite, cube, np.float32(0)), which)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = value / weight
        out[weight < 0.5] = np.nan
        return out.astype(np.float32, copy=False)

    def _warp_planes(
        self, v: NDArray[np.float32], s: NDArray[np.float32], out: NDArray[np.float32] | None
    ) -> NDArray[np.float32]:
        rows, cols, bands = self.output_shape
        if out is None:
            planes = np.empty((bands, rows, cols), dtype=np.float32)
        else:
            planes = np.moveaxis(out, 2, 0)
            if out.shape != self.output_shape or out.dtype != np.float32 or not planes.flags.c_contiguous:
                raise InputError(
                    f"out must be a float32 band-plane cube of shape {self.output_shape} (from a previous call "
                    "with layout='bsq')"
                )
        for which, cube in enumerate((v, s)):
            dest = self._dest[which]
            if self._flag != cv2.INTER_NEAREST and not np.isfinite(cube).all():
                warped = self._warp(cube, which)
                for k, d in enumerate(dest):
                    planes[d] = warped[..., k]
                continue
            m1, m2 = self._maps[which]
            src = np.ascontiguousarray(np.moveaxis(cube, 2, 0))  # small: native cube size
            for k, d in enumerate(dest):
                cv2.remap(src[k], m1, m2, self._flag, dst=planes[d], borderMode=cv2.BORDER_REPLICATE)
        return np.moveaxis(planes, 0, 2)

    def _check(self, cube: ArrayLike, shape: tuple[int, int], n_bands: int, name: str) -> NDArray[np.float32]:
        a = np.asarray(cube)
        if a.ndim == 2:
            a = a[..., None]
        if a.ndim != 3 or a.shape[:2] != shape or a.shape[2] != n_bands:
            raise InputError(
                f"{name} cube must have shape {(*shape, n_bands)} (rows, cols, bands) for this registrar, got {a.shape}"
            )
        if a.dtype.kind not in "uif":
            raise InputError(f"{name} cube must be numeric, got dtype {a.dtype}")
        if np.isinf(a).any() if a.dtype.kind == "f" else False:
            raise InputError(f"{name} cube contains inf; replace invalid pixels with NaN")
        return a.astype(np.float32, copy=False)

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
        v = self._check(vnir_cube, self.vnir_shape, self._n_vnir, "VNIR")
        s = self._check(swir_cube, self.swir_shape, self._n_swir, "SWIR")
        if self.layout == "bip":
            if out is not None:
                raise ConfigurationError("out= is supported for layout='bsq' only")
            cube = np.concatenate([self._warp(v, 0), self._warp(s, 1)], axis=2)
            if self._order is not None:
                cube = np.ascontiguousarray(cube[..., self._order])
        else:
            cube = self._warp_planes(v, s, out)
        r0, r1, c0, c1 = self.box
        crop = None
        if rgb is not None:
            img = np.asarray(rgb)
            if img.shape[:2] != self.rgb_shape:
                raise InputError(f"rgb must have shape {self.rgb_shape} (+ channels), got {img.shape}")
            crop = img[r0:r1, c0:c1]
        return RegistrationResult(cube=cube, wavelength_nm=self.wavelength_nm.copy(), box=self.box, rgb=crop)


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
    )
    return reg(v, s, rgb=rgb)
