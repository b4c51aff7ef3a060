"""Tests of hyperdrive.registration.undistort."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io

from hyperdrive.errors import FileFormatError, InputError
from hyperdrive.registration.undistort import LensIntrinsics, Undistorter, load_intrinsics, undistort


def test_shipped_intrinsics_are_in_opencv_layout() -> None:
    vnir = load_intrinsics("vnir")
    k = vnir.camera_matrix
    assert k[2].tolist() == [0, 0, 1]
    # principal point near the centre of the 215×407 cube grid
    assert 150 < k[0, 2] < 260
    assert 60 < k[1, 2] < 160
    assert vnir.dist_coeffs.shape == (5,)
    rgb = load_intrinsics("rgb")
    assert rgb.image_size == (2052, 2464)
    assert load_intrinsics("imec").camera_matrix[0, 0] > 100


def test_matlab_transposed_layout_is_detected(tmp_path: Path) -> None:
    k = np.array([[500.0, 0, 100], [0, 510, 80], [0, 0, 1]])
    path = tmp_path / "cam_params.mat"
    scipy.io.savemat(path, {"intrinsicMatrix": k.T, "distortionCoefficients": np.zeros((1, 5))})
    np.testing.assert_array_equal(load_intrinsics(path).camera_matrix, k)


def test_undistort_inverts_known_distortion() -> None:
    k = np.array([[120.0, 0, 50], [0, 120, 40], [0, 0, 1]])
    dist = np.array([-0.3, 0.1, 0, 0, 0])
    intr = LensIntrinsics(k, dist, None, "test")
    yy, xx = np.mgrid[0:80, 0:100].astype(np.float32)
    ideal = np.sin(xx / 6.0) * np.cos(yy / 5.0)
    # distort: each distorted pixel samples the ideal image at its undistorted position
    pts = cv2.undistortPoints(np.c_[xx.ravel(), yy.ravel()].reshape(-1, 1, 2), k, dist, P=k).reshape(80, 100, 2)
    distorted = cv2.remap(ideal, pts[..., 0], pts[..., 1], cv2.INTER_LINEAR)
    cube = np.stack([distorted, 2 * distorted], axis=2)
    out = undistort(cube, intr)
    assert out.shape == cube.shape
    assert out.dtype == np.float32
    inner = (slice(20, 60), slice(25, 75))
    err = np.max(np.abs(out[inner][..., 0] - ideal[inner]))
    # two bilinear resamplings of a smooth pattern; skipping the correction errs far more
    assert err < 0.02
    assert np.max(np.abs(distorted[inner] - ideal[inner])) > 3 * err
    np.testing.assert_allclose(out[inner][..., 1], 2 * out[inner][..., 0], rtol=1e-6)
    single = Undistorter(intr, (80, 100))(distorted)
    # OpenCV resamples 1-channel images with 1/32-px fixed-point weights, multi-channel ones in float
    np.testing.assert_allclose(single, out[..., 0], atol=0.02)


@pytest.mark.parametrize("interpolation", ["nearest", "linear", "cubic"])
def test_outside_pixels_are_nan_in_every_band(interpolation: str) -> None:
    cube = np.random.default_rng(1).random((215, 407, 7)).astype(np.float32) + 1
    out = undistort(cube, "vnir", interpolation=interpolation)
    nan = np.isnan(out)
    assert nan[..., 0].any()  # the VNIR lens pulls the corners in
    assert (nan == nan[..., :1]).all()  # the same pixels in every band, not only the first of each chunk
    assert (out[~nan] > 0.5).all()  # no zero-filled border
    ints = undistort((cube * 100).astype(np.uint16), "vnir", interpolation=interpolation)
    assert ints.dtype == np.uint16
    assert ints.shape == cube.shape


def test_undistort_errors(tmp_path: Path) -> None:
    with pytest.raises(FileFormatError, match="no such intrinsics file"):
        load_intrinsics(tmp_path / "nope.mat")
    bad = tmp_path / "bad.mat"
    scipy.io.savemat(bad, {"somethingElse": np.eye(3)})
    with pytest.raises(FileFormatError, match="intrinsicMatrix"):
        load_intrinsics(bad)
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(FileFormatError, match=r"junk\.mat"):
        load_intrinsics(junk)
    intr = load_intrinsics("vnir")
    with pytest.raises(InputError, match="must have shape"):
        Undistorter(intr, (10, 10))(np.zeros((5, 5)))
    with pytest.raises(InputError, match="unknown interpolation"):
        Undistorter(intr, (10, 10), interpolation="spline")
    with pytest.raises(InputError, match="rows, cols"):
        undistort(np.zeros(5), intr)
