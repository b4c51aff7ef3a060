"""The fast eq. 11 path (ReflectanceOperator, gain kernel) against the float64 formula written out."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hyperdrive.calibration import gain as refl_mod
from hyperdrive.calibration.reflectance import (
    DENOMINATOR_EPS,
    INVALID_DENOMINATOR,
    INVALID_INPUT,
    INVALID_SATURATED,
    ReflectanceOperator,
    apply_reflectance_gain,
    reflectance,
    reflectance_gain,
)
from hyperdrive.errors import InputError

#: the fast path rounds (raw − dark) and the gain to float32 before multiplying: ≤ ~2 ulp relative
FAST_RTOL = 4e-7


def reference(
    raw: np.ndarray, dark: np.ndarray, white: np.ndarray, d: float, t: float, t0: float
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 11 in float64, masks as documented (the implementation before the fast path)."""
    raw = raw.astype(np.float64)
    dark = (np.min(dark, axis=0) if dark.ndim == 4 else dark).astype(np.float64)
    white = white.astype(np.float64)
    ts = t0 / t
    mask = np.where(~(np.isfinite(raw) & np.isfinite(dark) & np.isfinite(white)), INVALID_INPUT, 0).astype(np.uint8)
    with np.errstate(invalid="ignore", over="ignore"):
        mask |= np.where(np.isfinite(raw) & (raw >= d), INVALID_SATURATED, 0).astype(np.uint8)
        num = raw / d * ts - dark / d * ts
        den = white - dark / d * ts
        mask |= np.where(np.isfinite(den) & (den <= DENOMINATOR_EPS), INVALID_DENOMINATOR, 0).astype(np.uint8)
        out = np.where(mask == 0, num / np.where(mask == 0, den, 1.0), np.nan).astype(np.float32)
    out[~np.isfinite(out)] = np.nan
    return out, mask


def _scene(rng: np.random.Generator, shape: tuple[int, int, int], d: float) -> tuple[np.ndarray, ...]:
    raw = rng.uniform(0, d * 1.05, shape)
    dark = rng.uniform(0.01 * d, 0.03 * d, (3, *shape))
    white = rng.uniform(0.3, 0.9, shape)
    white.flat[::17] = (np.min(dark, axis=0) / d * 0.5).flat[::17]  # white == scaled dark → invalid denominator
    return raw, dark, white


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.uint16])
def test_matches_float64_formula_and_masks(dtype: type, rng: np.random.Generator) -> None:
    d = 4095.0
    raw, dark, white = _scene(rng, (37, 23, 5), d)  # 37 rows: several chunks with a ragged end
    raw = raw.astype(dtype)
    if dtype is not np.uint16:
        raw[0, 0, 0] = np.nan
        raw[1, 0, 0] = -np.inf
    white[2, 0, 1] = np.inf
    dark[0, 3, 0, 2] = np.nan
    kw = {"saturation_count": d, "integration_time_ms": 2.0, "base_integration_time_ms": 1.0}
    old_chunk = refl_mod._CHUNK_ELEMENTS
    refl_mod._CHUNK_ELEMENTS = 7 * 23 * 5
    try:
        r, mask = reflectance(raw, dark, white, return_mask=True, **kw)
    finally:
        refl_mod._CHUNK_ELEMENTS = old_chunk
    expected, expected_mask = reference(raw, dark, white, d, 2.0, 1.0)
    assert r.dtype == np.float32
    assert mask.dtype == np.uint8
    np.testing.assert_array_equal(mask, expected_mask)
    np.testing.assert_array_equal(np.isnan(r), np.isnan(expected))
    np.testing.assert_allclose(r, expected, rtol=FAST_RTOL, atol=1e-7)
    assert not np.isinf(r).any()
    assert {INVALID_INPUT, INVALID_SATURATED, INVALID_DENOMINATOR} <= set(np.unique(mask).tolist())


def test_operator_equals_function_and_reuses_buffers(rng: np.random.Generator) -> None:
    d = 1023.0
    raw, dark, white = _scene(rng, (9, 11, 4), d)
    raw16 = raw.astype(np.uint16)
    white32 = white.astype(np.float32)
    op = ReflectanceOperator(dark, white32, saturation_count=d, base_integration_time_ms=0.5)
    out = np.empty(raw.shape, np.float32)
    for t in (1.0, 3.0, 1.0):  # the cached gain follows the integration time
        got = op(raw16, integration_time_ms=t, out=out)
        assert got is out
        want = reflectance(
            raw16, dark, white32, saturation_count=d, integration_time_ms=t, base_integration_time_ms=0.5
        )
        np.testing.assert_array_equal(got, want)
    _, m = op(raw16, integration_time_ms=1.0, return_mask=True)
    _, m_ref = reference(raw16, dark, white32, d, 1.0, 0.5)
    np.testing.assert_array_equal(m, m_ref)
    with pytest.raises(InputError, match="out must be"):
        op(raw16, integration_time_ms=1.0, out=np.empty((2, 2, 2), np.float32))
    with pytest.raises(InputError, match="white must have"):
        op(raw16[:2], integration_time_ms=1.0)
    with pytest.raises(InputError, match="integration_time_ms"):
        op(raw16, integration_time_ms=0.0)
    with pytest.raises(InputError, match="real numbers"):
        op(raw16.astype(complex), integration_time_ms=1.0)
    with pytest.raises(InputError, match="rows, cols, bands"):
        ReflectanceOperator(dark[0], white32[0], saturation_count=d, base_integration_time_ms=0.5)


def test_overflow_becomes_nan_not_inf() -> None:
    # a denominator just above eps and a huge raw value overflow float32 in the product
    dark = np.zeros((1, 1, 2))
    white = np.full((1, 1, 2), 2e-6)
    for raw in (np.array([[[1e30, 3e38]]]), np.array([[[60000, 65000]]], np.uint16)):
        r = reflectance(raw, dark, white, saturation_count=1e31, integration_time_ms=1e-60, base_integration_time_ms=1)
        assert np.isnan(r).all()
        np.testing.assert_array_equal(np.isnan(reference(raw, dark, white, 1e31, 1e-60, 1.0)[0]), True)


def test_gain_kernel_pieces(rng: np.random.Generator) -> None:
    dark = np.full((2, 2, 1), 10.0)
    white = np.array([[[0.5], [10.0 / 100 * 2]], [[np.nan], [0.3]]])
    g, mask = reflectance_gain(dark, white, saturation_count=100.0, scale=2.0, denominator_dark_scale=2.0)
    assert g[0, 0, 0] == pytest.approx((2 / 100) / (0.5 - 0.2))
    assert mask is not None
    assert mask[:, :, 0].tolist() == [[0, INVALID_DENOMINATOR], [INVALID_INPUT, 0]]
    assert np.isnan(g[0, 1, 0])
    assert np.isnan(g[1, 0, 0])
    g2, none = reflectance_gain(
        dark, white, saturation_count=100.0, scale=2.0, denominator_dark_scale=1.0, return_mask=False
    )
    assert none is None
    assert g2[0, 0, 0] == pytest.approx((2 / 100) / (0.5 - 0.1))
    raw = np.array([[[40]], [[100]]], np.uint16).repeat(2, axis=1)
    out, m = apply_reflectance_gain(raw, dark.astype(np.float32), g, saturation_count=100.0, return_mask=True)
    assert out[0, 0, 0] == pytest.approx(30 * g[0, 0, 0], rel=1e-6)
    assert m is not None
    assert m[1, 1, 0] == INVALID_SATURATED
    assert np.isnan(out[1]).all()


@settings(max_examples=40, deadline=None)
@given(
    raw=st.floats(min_value=-1e6, max_value=1e6, allow_nan=False),
    dark=st.floats(min_value=0.0, max_value=1e4, allow_nan=False),
    white=st.floats(min_value=-10.0, max_value=10.0, allow_nan=False),
    t=st.floats(min_value=0.01, max_value=100.0, allow_nan=False),
)
def test_property_fast_equals_reference(raw: float, dark: float, white: float, t: float) -> None:
    args = (np.array([[[raw]]]), np.array([[[dark]]]), np.array([[[white]]]))
    r, mask = reflectance(
        *args, saturation_count=4095.0, integration_time_ms=t, base_integration_time_ms=1.0, return_mask=True
    )
    want, want_mask = reference(*args, 4095.0, t, 1.0)
    np.testing.assert_array_equal(mask, want_mask)
    np.testing.assert_allclose(r, want, rtol=FAST_RTOL, atol=0)


@pytest.mark.parametrize("dtype", [np.uint16, np.float32])
def test_frame_dark_replaces_the_reference_dark_in_the_numerator(dtype: type, rng: np.random.Generator) -> None:
    """``dark_counts=``: a camera dark model's frame dark is subtracted; the gain keeps the reference dark."""
    d = 4095.0
    raw, dark, white = _scene(rng, (9, 7, 4), d)
    raw = raw.astype(dtype)
    op = ReflectanceOperator(dark[0], white, saturation_count=d, base_integration_time_ms=2.0, dark_scaling="fixed")
    frame_dark = (dark[1] * 1.5).astype(np.float32)
    g, _ = op.gain(4.0)
    want = (raw.astype(np.float32) - frame_dark) * g
    want[raw >= d] = np.nan
    np.testing.assert_array_equal(op(raw, integration_time_ms=4.0, dark_counts=frame_dark), want)
    np.testing.assert_array_equal(op(raw, integration_time_ms=4.0, dark_counts=frame_dark), want)  # bound reused
    with pytest.raises(InputError, match="dark_counts must have the cube's shape"):
        op(raw, integration_time_ms=4.0, dark_counts=frame_dark[:2])


def test_with_white_equals_a_fresh_operator(rng: np.random.Generator) -> None:
    d = 4095.0
    raw, dark, white = _scene(rng, (9, 7, 4), d)
    raw16 = raw.astype(np.uint16)
    op = ReflectanceOperator(dark, white, saturation_count=d, base_integration_time_ms=2.0)
    op(raw16, integration_time_ms=4.0)  # gain and bounds of the first white in place
    white2 = white * 1.1
    want = ReflectanceOperator(dark, white2, saturation_count=d, base_integration_time_ms=2.0)(
        raw16, integration_time_ms=4.0
    )
    np.testing.assert_array_equal(op.with_white(white2)(raw16, integration_time_ms=4.0), want)
    with pytest.raises(InputError, match="operator's shape"):
        op.with_white(white[:2])
