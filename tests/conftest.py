"""Shared fixtures and tolerances (named constants, not magic numbers in tests)."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("HYPERDRIVE_NO_PROGRESS", "1")

#: float32 round-off on values of order 1
FLOAT32_ATOL = 1e-5
#: agreement with scikit-learn reference fits (float32 inputs)
SKLEARN_RTOL = 1e-4
SKLEARN_ATOL = 1e-5


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator; tests that need randomness take it from here."""
    return np.random.default_rng(12345)
