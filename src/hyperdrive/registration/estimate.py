"""Estimate cube→RGB homographies: from point pairs, a checkerboard, or image features.

Every estimator returns a :class:`HomographyEstimate` that is falsy (scikit-image style) when the
fit is refused, carrying the reason: too few points or inliers, or an RMS reprojection error above
``max_rms_px``. Pass ``raise_on_failure=True`` to get a
:class:`~hyperdrive.registration.errors.RegistrationError` instead. Homographies map
(x, y) = (col, row) pixels of the hyperspectral band image to pixels of the RGB image.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.registration.errors import RegistrationError
from hyperdrive.registration.homography import transform_points

__all__ = [
    "DETECTORS",
    "HomographyEstimate",
    "estimate_homography_from_checkerboard",
    "estimate_homography_from_features",
    "estimate_homography_from_points",
    "to_uint8",
]

#: fewest point pairs a homography (8 degrees of freedom) can be fitted from
MIN_POINTS = 4


@dataclass(frozen=True)
class HomographyEstimate:
    """Outcome of a homography fit; ``bool(estimate)`` is False when it was refused.

    Attributes
    ----------
    homography : (3, 3) ndarray or None
        Band pixels → RGB pixels on (x, y) = (col, row), ``H[2, 2] = 1``; None when no fit was possible.
        A refused fit keeps its matrix for inspection, but do not use it.
    rms_error_px : float
        RMS reprojection error over the inliers, in RGB pixels [px] (NaN without a fit).
    n_points : int
        Point pairs (or matches) offered to the fit.
    n_inliers : int
        Pairs consistent with the fit.
    reason : str
        Empty when accepted, otherwise why the fit was refused.
    method : str
        ``"points"``, ``"checkerboard"`` or ``"features:<detector>"``.
    inliers : (n_points,) ndarray of bool
        Inlier flags of the offered pairs.
    """

    homography: NDArray[np.float64] | None
    rms_error_px: float
    n_points: int
    n_inliers: int
    reason: str
    method: str
    inliers: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))

    @property
    def success(self) -> bool:
        """True when the fit was accepted."""
        return self.homography is not None and not self.reason

    def __bool__(self) -> bool:
        return self.success


def _fail(
    reason: str,
    method: str,
    *,
    raise_on_failure: bool,
    n_points: int = 0,
    homography: NDArray[np.float64] | None = None,
    rms: float = float("nan"),
    inliers: NDArray[np.bool_] | None = None,
) -> HomographyEstimate:
    if raise_on_failure:
        raise RegistrationError(f"homography from {method} refused: {reason}")
    mask = np.zeros(n_points, dtype=bool) if inliers is None else inliers
    return HomographyEstimate(homography, rms, n_points, int(mask.sum()), reason, method, mask)


def _judge(
    src: NDArray[np.float64],
    dst: NDArray[np.float64],
    h: NDArray[np.float64] | None,
    inliers: NDArray[np.bool_],
    method: str,
    *,
    max_rms_px: float,
    min_inliers: int,
    raise_on_failure: bool,
) -> HomographyEstimate:
    n = len(src)
    if h is None or not np.all(np.isfinite(h)) or abs(h[2, 2]) < 1e-15:
        return _fail(
            "OpenCV found no homography (degenerate or collinear points)",
            method,
            raise_on_failure=raise_on_failure,
            n_points=n,
        )
    h = h / h[2, 2]
    k = int(inliers.sum())
    proj = transform_points(h, src[inliers])
    err = np.sqrt(np.mean(np.sum((proj - dst[inliers]) ** 2, axis=1))) if k else float("nan")
    rms = float(err) if np.isfinite(err) else float("inf")
    if k < min_inliers:
        return _fail(
            f"only {k} inliers of {n} pairs, need at least {min_inliers}; supply more or better-spread correspondences",
            method,
            raise_on_failure=raise_on_failure,
            n_points=n,
            homography=h,
            rms=rms,
            inliers=inliers,
        )
    if not rms <= max_rms_px:
        return _fail(
            f"RMS reprojection error {rms:.3g} px exceeds max_rms_px={max_rms_px:g}; check the correspondences "
            "(or raise the threshold if this accuracy is acceptable)",
            method,
            raise_on_failure=raise_on_failure,
            n_points=n,
            homography=h,
            rms=rms,
            inliers=inliers,
        )
    return HomographyEstimate(h, rms, n, k, "", method, inliers)


def _points(xy: ArrayLike, name: str) -> NDArray[np.float64]:
    p = np.asarray(xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InputError(f"{name} must have shape (n, 2) as (x, y) = (col, row), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{name} contains NaN or inf")
    return p


def estimate_homography_from_points(
    src_xy: ArrayLike,
    dst_xy: ArrayLike,
    *,
    ransac_threshold_px: float | None = None,
    max_rms_px: float = 2.0,
    min_inliers: int = MIN_POINTS,
    raise_on_failure: bool = False,
) -> HomographyEstimate:
    """Fit a homography to user-picked point pairs (normalised DLT, optionally inside RANSAC).

    Parameters
    ----------
    src_xy : (n, 2) array_like
        Points in the band image, (x, y) = (col, row) [px].
    dst_xy : (n, 2) array_like
        The same points in the RGB image [px].
    ransac_threshold_px : float, optional
        Reject outliers with RANSAC at this reprojection threshold [px]; None fits all pairs by least squares.
    max_rms_px : float
        Refuse a fit whose RMS reprojection error exceeds this [px].
    min_inliers : int
        Refuse a fit with fewer inliers.
    raise_on_failure : bool
        Raise :class:`RegistrationError` instead of returning a falsy estimate.

    Returns
    -------
    HomographyEstimate

    Examples
    --------
    >>> src = [[0, 0], [10, 0], [10, 10], [0, 10]]
    >>> est = estimate_homography_from_points(src, [[5, 5], [25, 5], [25, 25], [5, 25]])
    >>> bool(est), round(float(est.homography[0, 0]), 6)
    (True, 2.0)
    """
    src = _points(src_xy, "src_xy")
    dst = _points(dst_xy, "dst_xy")
    if len(src) != len(dst):
        raise InputError(f"src_xy and dst_xy must hold the same number of points, got {len(src)} and {len(dst)}")
    if len(src) < MIN_POINTS:
        return _fail(
            f"{len(src)} point pairs given, a homography needs at least {MIN_POINTS}",
            "points",
            raise_on_failure=raise_on_failure,
            n_points=len(src),
        )
    if ransac_threshold_px is None:
        h, _ = cv2.findHomography(src, dst, 0)
        mask = np.ones(len(src), dtype=bool)
    else:
        h, m = cv2.findHomography(src, dst, cv2.RANSAC, float(ransac_threshold_px))
        mask = np.zeros(len(src), dtype=bool) if m is None else m.ravel().astype(bool)
    return _judge(
        src,
        dst,
        None if h is None else np.asarray(h, dtype=np.float64),
        mask,
        "points",
        max_rms_px=max_rms_px,
        min_inliers=max(min_inliers, MIN_POINTS),
        raise_on_failure=raise_on_failure,
    )


def to_uint8(image: ArrayLike, *, percentiles: tuple[float, float] = (1.0, 99.0)) -> NDArray[np.uint8]:
    """Contrast-stretch a band image (any dtype, NaN allowed) or an RGB image to 8-bit grey.

    Parameters
    ----------
    image : (rows, cols) or (rows, cols, 3) array_like
        Image; colour images are converted to grey first.
    percentiles : pair of float
        Low/high percentiles mapped to 0 and 255 [%].

    Returns
    -------
    (rows, cols) ndarray of uint8
        NaN pixels become 0.
    """
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img.astype(np.float32), cv2.COLOR_RGB2GRAY if img.shape[2] == 3 else cv2.COLOR_RGBA2GRAY)
    if img.ndim != 2:
        raise InputError(f"image must be (rows, cols) or (rows, cols, 3), got shape {img.shape}")
    img = img.astype(np.float32)
    finite = np.isfinite(img)
    if not finite.any():
        raise InputError("image has no finite pixels")
    lo, hi = np.percentile(img[finite], percentiles)
    scale = 255.0 / (hi - lo) if hi > lo else 0.0
    out = np.clip((np.where(finite, img, lo) - lo) * scale, 0, 255)
    return out.astype(np.uint8)


def estimate_homography_from_checkerboard(
    band_image: ArrayLike,
    rgb_image: ArrayLike,
    pattern_size: tuple[int, int],
    *,
    max_rms_px: float = 2.0,
    raise_on_failure: bool = False,
) -> HomographyEstimate:
    """Fit a homography from a checkerboard seen by a hyperspectral band image and the RGB image.

    Parameters
    ----------
    band_image : (rows, cols) array_like
        One band of the cube (any scale; contrast-stretched internally).
    rgb_image : (rgb_rows, rgb_cols[, 3]) array_like
        RGB image.
    pattern_size : tuple of int
        Inner corners per row and per column of the board ``(n_cols, n_rows)`` (OpenCV convention).
    max_rms_px : float
        Refuse a fit whose RMS reprojection error exceeds this [RGB px].
    raise_on_failure : bool
        Raise :class:`RegistrationError` instead of returning a falsy estimate.

    Returns
    -------
    HomographyEstimate

    Notes
    -----
    Corners are refined to sub-pixel accuracy (``cv2.cornerSubPix``). A board can be detected with
    its corner order reversed in one of the images (180° symmetry); both orders are fitted and the
    one with the lower error is kept.
    """
    pattern = (int(pattern_size[0]), int(pattern_size[1]))
    if min(pattern) < 2:
        raise InputError(f"pattern_size must count at least 2×2 inner corners, got {pattern_size}")
    found = []
    for name, image in (("band image", band_image), ("RGB image", rgb_image)):
        grey = to_uint8(image)
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        ok, corners = cv2.findChessboardCorners(grey, pattern, flags=flags)
        if not ok or corners is None:
            return _fail(
                f"no {pattern[0]}×{pattern[1]} checkerboard found in the {name}; check pattern_size (inner corners) "
                "and that the whole board is visible",
                "checkerboard",
                raise_on_failure=raise_on_failure,
            )
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
        corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), criteria)
        found.append(corners.reshape(-1, 2).astype(np.float64))
    src, dst = found
    best: HomographyEstimate | None = None
    for candidate in (dst, dst[::-1]):
        est = estimate_homography_from_points(src, candidate, max_rms_px=np.inf)
        if est.homography is not None and (best is None or est.rms_error_px < best.rms_error_px):
            best, dst_used = est, candidate
    if best is None:
        return _fail("OpenCV found no homography for the corners", "checkerboard", raise_on_failure=raise_on_failure)
    assert best.homography is not None
    return _judge(
        src,
        dst_used,
        best.homography,
        np.ones(len(src), dtype=bool),
        "checkerboard",
        max_rms_px=max_rms_px,
        min_inliers=MIN_POINTS,
        raise_on_failure=raise_on_failure,
    )


def _orb(n_features: int) -> tuple[cv2.Feature2D, int]:
    return cv2.ORB.create(nfeatures=n_features), cv2.NORM_HAMMING


def _sift(n_features: int) -> tuple[cv2.Feature2D, int]:
    return cv2.SIFT.create(nfeatures=n_features), cv2.NORM_L2


#: feature detector name → factory returning (detector, matcher norm)
DETECTORS: dict[str, Callable[[int], tuple[cv2.Feature2D, int]]] = {"orb": _orb, "sift": _sift}


def estimate_homography_from_features(
    band_image: ArrayLike,
    rgb_image: ArrayLike,
    *,
    detector: str = "sift",
    rgb_downscale: float = 1.0,
    n_features: int = 4000,
    ratio: float = 0.75,
    ransac_threshold_px: float = 3.0,
    min_inliers: int = 15,
    max_rms_px: float = 2.0,
    raise_on_failure: bool = False,
) -> HomographyEstimate:
    """Fit a homography from feature matches (ORB or SIFT, Lowe's ratio test, RANSAC).

    Parameters
    ----------
    band_image : (rows, cols) array_like
        One band of a hyperspectral cube (contrast-stretched internally; NaN allowed).
    rgb_image : (rgb_rows, rgb_cols[, 3]) array_like
        RGB image.
    detector : {"sift", "orb"}
        Feature detector (see :data:`DETECTORS`).
    rgb_downscale : float
        Shrink the RGB image by this factor before detection, to bring its scale close to the band
        image's (the HYPER DRIVE RGB frame is ~5–8× finer); the homography is returned for the
        full-size RGB image [dimensionless].
    n_features : int
        Features per image.
    ratio : float
        Lowe ratio-test threshold.
    ransac_threshold_px : float
        RANSAC inlier threshold, in pixels of the (downscaled) RGB image [px].
    min_inliers : int
        Refuse a fit with fewer RANSAC inliers.
    max_rms_px : float
        Refuse a fit whose inlier RMS error exceeds this [full-size RGB px].
    raise_on_failure : bool
        Raise :class:`RegistrationError` instead of returning a falsy estimate.

    Returns
    -------
    HomographyEstimate
    """
    if detector not in DETECTORS:
        raise ConfigurationError(f"unknown feature detector {detector!r}; use one of {sorted(DETECTORS)}")
    if not np.isfinite(rgb_downscale) or rgb_downscale <= 0:
        raise InputError(f"rgb_downscale must be a positive factor, got {rgb_downscale}")
    method = f"features:{detector}"
    band = to_uint8(band_image)
    grey = to_uint8(rgb_image)
    full_rows, full_cols = grey.shape
    if rgb_downscale != 1.0:
        size = (max(1, round(full_cols / rgb_downscale)), max(1, round(full_rows / rgb_downscale)))
        grey = np.asarray(cv2.resize(grey, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
    sx, sy = full_cols / grey.shape[1], full_rows / grey.shape[0]
    # cv2.resize maps destination pixel centres by x_src = (x_dst + 0.5)·s − 0.5
    up = np.array([[sx, 0, (sx - 1) / 2], [0, sy, (sy - 1) / 2], [0, 0, 1]])
    feat, norm = DETECTORS[detector](n_features)
    kp1, des1 = feat.detectAndCompute(band, None)
    kp2, des2 = feat.detectAndCompute(grey, None)
    if des1 is None or des2 is None or len(kp1) < 2 or len(kp2) < 2:
        return _fail(
            "too few features detected (textureless or empty image)", method, raise_on_failure=raise_on_failure
        )
    pairs = cv2.BFMatcher(norm).knnMatch(des1, des2, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < ratio * p[1].distance]
    if len(good) < max(min_inliers, MIN_POINTS):
        return _fail(
            f"only {len(good)} feature matches passed the ratio test, need at least {max(min_inliers, MIN_POINTS)}; "
            "try another band, the other detector, or set rgb_downscale to match the image scales",
            method,
            raise_on_failure=raise_on_failure,
            n_points=len(good),
        )
    src = np.array([kp1[m.queryIdx].pt for m in good], dtype=np.float64)
    dst_small = np.array([kp2[m.trainIdx].pt for m in good], dtype=np.float64)
    h, m = cv2.findHomography(src, dst_small, cv2.RANSAC, float(ransac_threshold_px))
    inliers = np.zeros(len(good), dtype=bool) if m is None else m.ravel().astype(bool)
    h_full = None if h is None else up @ np.asarray(h, dtype=np.float64)
    dst = transform_points(up, dst_small)
    return _judge(
        src,
        dst,
        h_full,
        inliers,
        method,
        max_rms_px=max_rms_px,
        min_inliers=max(min_inliers, MIN_POINTS),
        raise_on_failure=raise_on_failure,
    )
