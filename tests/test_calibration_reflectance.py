"""Reflectance (eqs. 1, 11): hand-computed values, masks, errors and hypothesis properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hyperdrive.calibration.reflectance import (
    INVALID_DENOMINATOR,
    INVALID_INPUT,
    INVALID_SATURATED,
    minmax_reflectance,
    reflectance,
)
from hyperdrive.errors import InputError

D = 4095.0
KW = {"saturation_count": D, "integration_time_ms": 1.0, "base_integration_time_ms": 0.5}


def test_hand_computed_eq11() -> None:
    raw = np.array([[[2000.0, 4095.0, 100.0]]])
    dark = np.array([[[[50.0, 60.0, 100.0]]], [[[40.0, 70.0, 120.0]]]])  # (2, 1, 1, 3) → min [40, 60, 100]
    white = np.array([[[0.6, 0.5, 100.0 / D * 0.5]]])
    r, mask = reflectance(raw, dark, white, return_mask=True, **KW)
    ts = 0.5
    expected0 = (2000 / D * ts - 40 / D * ts) / (0.6 - 40 / D * ts)
    assert r.dtype == np.float32
    assert r[0, 0, 0] == pytest.approx(expected0, rel=1e-6)
    assert np.isnan(r[0, 0, 1])
    assert mask[0, 0, 1] == INVALID_SATURATED
    assert np.isnan(r[0, 0, 2])
    assert mask[0, 0, 2] == INVALID_DENOMINATOR  # white equals the scaled dark


def test_nan_input_mask_and_never_inf() -> None:
    raw = np.array([[[np.nan, 10.0]]])
    r, mask = reflectance(raw, np.zeros((1, 1, 2)), np.array([[[0.5, np.inf]]]), return_mask=True, **KW)
    assert mask.tolist() == [[[INVALID_INPUT, INVALID_INPUT]]]
    assert np.all(np.isnan(r))
    r = reflectance(np.array([[[4000.0]]]), np.zeros((1, 1, 1)), np.array([[[1e-300]]]), **KW)
    assert np.isnan(r[0, 0, 0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"camera_counts": np.zeros((2, 2))}, "rows, cols, bands"),
        ({"white": np.zeros((1, 1, 2))}, "white must have"),
        ({"camera_dark_counts": np.zeros((1, 1, 2))}, "camera_dark_counts must be"),
        ({"camera_dark_counts": np.zeros((0, 1, 1, 3))}, "empty"),
        ({"saturation_count": 0.0}, "saturation_count"),
        ({"integration_time_ms": -1.0}, "integration_time_ms"),
        ({"base_integration_time_ms": np.nan}, "base_integration_time_ms"),
        ({"integration_time_ms": None}, "integration_time_ms must be a number"),
        ({"saturation_count": "abc"}, "saturation_count must be a number"),
    ],
)
def test_errors(kwargs: dict, match: str) -> None:
    args = {
        "camera_counts": np.ones((1, 1, 3)),
        "camera_dark_counts": np.zeros((1, 1, 3)),
        "white": np.ones((1, 1, 3)),
        **KW,
    }
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        reflectance(**args)


def test_minmax_eq1() -> None:
    r, mask = minmax_reflectance(
        np.array([[[60.0, 5.0]]]), np.array([[[10.0, 5.0]]]), np.array([[[110.0, 5.0]]]), return_mask=True
    )
    assert r[0, 0, 0] == pytest.approx(0.5)
    assert np.isnan(r[0, 0, 1])
    assert mask[0, 0, 1] == INVALID_DENOMINATOR
    with pytest.raises(InputError, match="white_counts"):
        minmax_reflectance(np.ones((1, 1, 2)), np.zeros((1, 1, 2)), np.ones((1, 1, 3)))


def test_minmax_eq1_with_white_dark_scale_reflectance_and_saturation() -> None:
    """ρ · (I − D) / ((W − D_W) · s) by hand; a dark stack is reduced to its minimum; a (bands,) white broadcasts."""
    counts = np.array([[[60.0, 210.0, 4095.0]]])
    darks = np.array([[[[10.0, 10.0, 10.0]]], [[[12.0, 30.0, 10.0]]]])  # stack → minimum 10
    r, mask = minmax_reflectance(
        counts,
        darks,
        np.array([120.0, 120.0, 120.0]),
        white_dark=20.0,
        white_scale=np.array([0.5, 2.0, 1.0]),
        white_reflectance=np.array([0.99, 0.5, 1.0]),
        saturation_count=4095.0,
        return_mask=True,
    )
    np.testing.assert_allclose(r[0, 0, :2], [0.99 * 50 / 50, 0.5 * 200 / 200], rtol=1e-7)
    assert np.isnan(r[0, 0, 2])
    assert mask[0, 0].tolist() == [0, 0, INVALID_SATURATED]
    with pytest.raises(InputError, match="white_dark"):
        minmax_reflectance(counts, 0.0, 100.0, white_dark=np.zeros(2))


_values = st.floats(min_value=0.0, max_value=1000.0, allow_nan=False)
_signal = st.floats(min_value=1.0, max_value=3000.0, allow_nan=False)
_times = st.floats(min_value=0.1, max_value=10.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(dark=_values, signal=_signal, t_new=_times, t_base=_times, frac=st.floats(0.0, 1.0))
def test_properties(dark: float, signal: float, t_new: float, t_base: float, frac: float) -> None:
    ts = t_base / t_new
    white_raw = dark + signal  # raw counts of the white at t_new
    dk = np.array([[[dark]]])
    d = 1e4  # above every raw value drawn here, so nothing saturates
    kw = {"saturation_count": d, "integration_time_ms": t_new, "base_integration_time_ms": t_base}
    white = np.array([[[white_raw / d * ts]]])
    at_white = reflectance(np.array([[[white_raw]]]), dk, white, **kw)
    at_dark = reflectance(np.array([[[dark]]]), dk, white, **kw)
    assert at_white[0, 0, 0] == pytest.approx(1.0, abs=1e-4)
    assert at_dark[0, 0, 0] == pytest.approx(0.0, abs=1e-4)
    raws = dark + signal * np.array([0.0, frac * 0.5, frac, 1.0, 1.5])
    r = reflectance(raws[None, None, :], np.full((1, 1, 5), dark), np.full((1, 1, 5), white[0, 0, 0]), **kw)
    assert np.all(np.diff(r[0, 0]) >= -1e-6)
    assert not np.any(np.isinf(r))


@settings(max_examples=60, deadline=None)
@given(
    raw=st.floats(min_value=-1e30, max_value=1e30, allow_nan=False),
    white=st.floats(min_value=-1e30, max_value=1e30, allow_nan=False),
    dark=st.floats(min_value=0.0, max_value=1e30, allow_nan=False),
)
def test_never_inf(raw: float, white: float, dark: float) -> None:
    r = reflectance(np.array([[[raw]]]), np.array([[[dark]]]), np.array([[[white]]]), **KW)
    assert not np.isinf(r[0, 0, 0])


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint16])
def test_float32_overflow_is_nan_with_a_reason(dtype: type) -> None:
    """t_s = 1e40: (I − dark)·g exceeds float32; the NaN must carry INVALID_DENOMINATOR."""
    raw = np.array([[[100, 200, 5000]]], dtype=dtype)
    white = np.full((1, 1, 3), 0.5)
    r, mask = reflectance(
        raw,
        np.zeros((1, 1, 3)),
        white,
        saturation_count=D,
        integration_time_ms=1e-40,
        base_integration_time_ms=1.0,
        return_mask=True,
    )
    assert np.all(np.isnan(r[0, 0, :2]))
    assert mask[0, 0, :2].tolist() == [INVALID_DENOMINATOR, INVALID_DENOMINATOR]
    assert mask[0, 0, 2] == INVALID_SATURATED
    assert np.all(mask[np.isnan(r)] != 0)
    out, m = minmax_reflectance(np.array([[[1e308]]]), np.zeros((1, 1, 1)), np.array([[[1e-300]]]), return_mask=True)
    assert np.isnan(out[0, 0, 0])
    assert m[0, 0, 0] == INVALID_DENOMINATOR
