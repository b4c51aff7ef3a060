"""Tests of hyperdrive.io.pairing: device classification and nearest-time pairing."""

from __future__ import annotations

import numpy as np
import pytest

from hyperdrive.errors import InputError
from hyperdrive.io.pairing import (
    TopicHints,
    classify_cube,
    classify_spectrum,
    pair_nearest,
    seconds_to_ns,
    split_combined,
)
from hyperdrive.sensors.camera import load_camera


def test_classify_cube_by_content():
    vnir, swir = load_camera("vnir"), load_camera("swir")
    assert classify_cube(24, vnir.wavelength_nm) == "vnir"
    assert classify_cube(9, swir.wavelength_nm[::-1]) == "swir"
    assert classify_cube(24) == "vnir"
    # right band count, wrong wavelengths: not that camera, even on its topic
    assert classify_cube(9, swir.wavelength_nm + 100, topic="/imec/cube") is None
    # unknown band count without wavelengths: the topic hint decides
    assert classify_cube(25, topic="/ximea/raw") == "vnir"
    assert classify_cube(25, topic="/other") is None
    hints = TopicHints(cameras={"swir": ("/my_swir",)})
    assert classify_cube(7, topic="/my_swir/cube", hints=hints) == "swir"


def test_classify_spectrum():
    assert classify_spectrum(256) == "vis-nir"
    assert classify_spectrum(128, np.linspace(950, 1700, 128)) == "nir"
    assert classify_spectrum(384) == "combined"
    assert classify_spectrum(128, np.linspace(200, 400, 128)) is None
    assert classify_spectrum(100, topic="/ibsen_nir/spectral_data") is None
    parts = split_combined(np.arange(384))
    assert parts["vis-nir"][-1] == 255
    assert parts["nir"][0] == 256
    with pytest.raises(InputError, match="384 values"):
        split_combined(np.zeros(10))


def test_pair_nearest_reference():
    cam = np.array([0, 1_000, 2_600_000_000, 5_000_000_000, 10_000_000_000])
    spec = np.array([2_000_000_000, 100, 4_900_000_000])  # unsorted on purpose
    p = pair_nearest(cam, spec, max_skew_ns=1_000_000_000)
    # by hand: 0→100 (idx 1), 1000→100, 2.6 s→2.0 s (0.6 s), 5.0→4.9, 10 s: nearest 4.9 s is 5.1 s away → dropped
    assert p.index.tolist() == [1, 1, 0, 2, -1]
    assert p.skew_ns.tolist() == [100, 900, 600_000_000, 100_000_000, -1]
    assert p.n_dropped == 1
    tight = pair_nearest(cam, spec, max_skew_ns=seconds_to_ns(0.5))
    assert tight.index.tolist() == [1, 1, -1, 2, -1]
    assert pair_nearest(cam, [], max_skew_ns=1_000_000_000).n_dropped == cam.size


def test_pair_nearest_ties_go_to_the_earlier_spectrum():
    # 5 is 5 ns from both 0 and 10; duplicates of one time pair with the first of them
    assert pair_nearest([5, 10, 11], [10, 0, 10], max_skew_ns=100).index.tolist() == [1, 0, 0]


def test_pair_nearest_validates():
    with pytest.raises(InputError, match="max_skew_ns"):
        pair_nearest([0], [0], max_skew_ns=-1)
    with pytest.raises(InputError, match="max_skew_ns"):
        pair_nearest([0], [0], max_skew_ns=0.5)  # type: ignore[arg-type]  # seconds passed as ns
    for bad in (-1.0, float("nan"), float("inf"), "one"):
        with pytest.raises(InputError, match="max_skew_s"):
            seconds_to_ns(bad)  # type: ignore[arg-type]
    assert seconds_to_ns(1.5) == 1_500_000_000
