"""Lens undistortion from the shipped HYPER DRIVE intrinsics.

The ``*_params.mat`` files hold ``intrinsicMatrix`` and ``distortionCoefficients`` as exported
from MATLAB. MATLAB's ``cameraParameters.IntrinsicMatrix`` is the transpose of OpenCV's camera
matrix ``K``; the shipped files, however, already store ``K`` in OpenCV layout (principal point in
the last column). :func:`load_intrinsics` accepts both: a matrix whose last *row* holds the
principal point is transposed. The five distortion coefficients are in OpenCV order
``(k1, k2, p1, p2, k3)``.

Intrinsics are in the pixel grid of the image they were calibrated on: the demosaiced cube grid
for the VNIR (``ximea``, 215×407) and SWIR (``imec``, 168×211) cameras and the full frame for the
RGB camera (``alvium``, 2052×2464).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import scipy.io
from numpy.typing import NDArray

from hyperdrive.errors import FileFormatError, InputError

__all__ = ["BUILTIN_INTRINSICS", "LensIntrinsics", "Undistorter", "load_intrinsics", "undistort"]

#: camera name → shipped MATLAB file (``vnir``/``swir``/``rgb`` are aliases of the vendor names)
BUILTIN_INTRINSICS: dict[str, str] = {
    "vnir": "ximea_params.mat",
    "ximea": "ximea_params.mat",
    "swir": "imec_params.mat",
    "imec": "imec_params.mat",
    "rgb": "alvium_params.mat",
    "alvium": "alvium_params.mat",
}


@dataclass(frozen=True)
class LensIntrinsics:
    """Pinhole intrinsics and lens distortion of one camera.

    Attributes
    ----------
    camera_matrix : (3, 3) ndarray
        OpenCV camera matrix ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px].
    dist_coeffs : (5,) ndarray
        Distortion coefficients ``(k1, k2, p1, p2, k3)`` [dimensionless].
    image_size : tuple of int or None
        ``(rows, cols)`` of the calibrated image when the file records it [px].
    source : str
        File the values came from.
    """

    camera_matrix: NDArray[np.float64]
    dist_coeffs: NDArray[np.float64]
    image_size: tuple[int, int] | None
    source: str


def _read_mat(path: Path | str, source: str) -> LensIntrinsics:
    try:
        data = scipy.io.loadmat(path)
    except (OSError, ValueError, TypeError) as exc:
        raise FileFormatError(f"{source}: not a readable MATLAB .mat file ({exc}); pass a *_params.mat file") from exc
    for key in ("intrinsicMatrix", "distortionCoefficients"):
        if key not in data:
            raise FileFormatError(f"{source}: variable {key!r} is missing; expected a MATLAB camera-parameters export")
    k = np.asarray(data["intrinsicMatrix"], dtype=np.float64)
    d = np.asarray(data["distortionCoefficients"], dtype=np.float64).ravel()
    if k.shape != (3, 3) or not np.all(np.isfinite(k)):
        raise FileFormatError(f"{source}: intrinsicMatrix must be a finite 3×3 matrix, got shape {k.shape}")
    if np.any(k[2, :2] != 0) and np.all(k[:2, 2] == 0):
        k = k.T  # MATLAB layout: principal point in the last row
    if d.size not in (4, 5, 8) or not np.all(np.isfinite(d)):
        raise FileFormatError(f"{source}: distortionCoefficients must hold 4, 5 or 8 finite values, got {d.size}")
    size = None
    if "imageSize" in data:
        s = np.asarray(data["imageSize"]).ravel()
        size = (int(s[0]), int(s[1]))
    return LensIntrinsics(camera_matrix=k, dist_coeffs=d, image_size=size, source=source)


def load_intrinsics(name: str | Path) -> LensIntrinsics:
    """Load lens intrinsics by camera name or from a ``.mat`` file.

    Parameters
    ----------
    name : str or Path
        ``"vnir"``/``"ximea"``, ``"swir"``/``"imec"``, ``"rgb"``/``"alvium"`` (shipped files) or a path.

    Returns
    -------
    LensIntrinsics

    Examples
    --------
    >>> load_intrinsics("vnir").camera_matrix.shape
    (3, 3)
    """
    key = str(name).lower()
    if key in BUILTIN_INTRINSICS:
        ref = resources.files("hyperdrive.data.hyper_drive").joinpath(BUILTIN_INTRINSICS[key])
        with resources.as_file(ref) as path:
            return _read_mat(path, BUILTIN_INTRINSICS[key])
    path = Path(name)
    if not path.is_file():
        raise FileFormatError(
            f"{path}: no such intrinsics file; use one of {sorted(BUILTIN_INTRINSICS)} or a path to a *_params.mat"
        )
    return _read_mat(path, str(path))


class Undistorter:
    """Undistort images or cubes of one fixed size; the remap tables are built once.

    Parameters
    ----------
    intrinsics : LensIntrinsics
        Camera intrinsics (in the pixel grid of the images to undistort).
    shape : tuple of int
        ``(rows, cols)`` of the images [px].
    interpolation : {"linear", "nearest", "cubic"}
        Resampling kernel.

    Notes
    -----
    The output keeps the camera matrix (``newCameraMatrix = K``), so pixel coordinates stay comparable
    with the distorted image. Float input: pixels whose interpolation support leaves the input become NaN
    in every band; integer input is zero-filled (blended with 0 at the edge).
    Cubes ``(rows, cols, bands)`` are remapped in chunks of at most 512 channels (OpenCV's limit).
    """

    def __init__(self, intrinsics: LensIntrinsics, shape: tuple[int, int], *, interpolation: str = "linear") -> None:
        if len(shape) != 2 or min(shape) < 1:
            raise InputError(f"shape must be (rows, cols) with positive sizes, got {shape}")
        if interpolation not in _INTERPOLATION:
            raise InputError(f"unknown interpolation {interpolation!r}; use one of {sorted(_INTERPOLATION)}")
        self.shape = (int(shape[0]), int(shape[1]))
        self.intrinsics = intrinsics
        self._flag = _INTERPOLATION[interpolation]
        k = intrinsics.camera_matrix
        self._map1, self._map2 = cv2.initUndistortRectifyMap(
            k, intrinsics.dist_coeffs, None, k, (self.shape[1], self.shape[0]), cv2.CV_32FC1
        )
        ones = np.ones(self.shape, dtype=np.float32)
        weight = cv2.remap(ones, self._map1, self._map2, self._flag, borderValue=0)
        # pixels whose interpolation support leaves the input
        self._outside = weight < (0.5 if self._flag == cv2.INTER_NEAREST else 1.0 - 1e-4)

    def __call__(self, image: NDArray[np.generic]) -> NDArray[np.generic]:
        """Undistort ``image`` (rows, cols) or ``(rows, cols, bands)``; same dtype and shape."""
        img = np.asarray(image)
        if img.ndim not in (2, 3) or img.shape[:2] != self.shape:
            raise InputError(f"image must have shape {self.shape} or {self.shape} + (bands,), got {img.shape}")
        if img.ndim == 2:
            out = cv2.remap(img, self._map1, self._map2, self._flag, borderValue=0)
        else:
            # OpenCV's cubic remap handles at most 4 channels per call, and any kernel at most 512
            step = 4 if self._flag == cv2.INTER_CUBIC else 512
            chunks = [
                cv2.remap(
                    np.ascontiguousarray(img[..., s : s + step]), self._map1, self._map2, self._flag, borderValue=0
                )
                for s in range(0, img.shape[2], step)
            ]
            chunks = [c[..., None] if c.ndim == 2 else c for c in chunks]
            out = np.concatenate(chunks, axis=2) if len(chunks) > 1 else chunks[0]
        if img.dtype.kind == "f":
            # OpenCV's border value has 4 entries only, so NaN is set from the outside mask for every band
            out[self._outside] = np.nan
        return np.asarray(out)


_INTERPOLATION: dict[str, int] = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC}


def undistort(
    image: NDArray[np.generic], intrinsics: LensIntrinsics | str | Path, *, interpolation: str = "linear"
) -> NDArray[np.generic]:
    """Undistort one image or cube (see :class:`Undistorter` to reuse the tables for many frames).

    Parameters
    ----------
    image : (rows, cols) or (rows, cols, bands) ndarray
        Image or cube in the pixel grid the intrinsics were calibrated on.
    intrinsics : LensIntrinsics or str or Path
        Intrinsics, or a name/path for :func:`load_intrinsics`.
    interpolation : {"linear", "nearest", "cubic"}
        Resampling kernel.

    Returns
    -------
    ndarray
        Same shape and dtype as ``image``.
    """
    intr = intrinsics if isinstance(intrinsics, LensIntrinsics) else load_intrinsics(intrinsics)
    img = np.asarray(image)
    if img.ndim not in (2, 3):
        raise InputError(f"image must be (rows, cols) or (rows, cols, bands), got shape {img.shape}")
    return Undistorter(intr, (img.shape[0], img.shape[1]), interpolation=interpolation)(img)
