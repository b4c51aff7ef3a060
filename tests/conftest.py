"""Shared fixtures and tolerances (named constants, not magic numbers in tests)."""

from __future__ import annotations

import os
from types import ModuleType

import numpy as np
import pytest

from hyperdrive._extras import DISTRIBUTION, missing_modules

os.environ.setdefault("HYPERDRIVE_NO_PROGRESS", "1")


# -- extras -----------------------------------------------------------------------------------------
# A test that needs an optional dependency group says so: ``@pytest.mark.extra("sim")`` (or a module's
# ``pytestmark``), or ``skip_without("gpu")`` at the top of a module that imports one. Where the extra is
# absent it is skipped with a reason; a test without the mark that hits a MissingExtraError fails, so the
# core-only CI job catches a core path that needs an extra.
def missing_extra_reason(*extras: str) -> str | None:
    """Why a test needing ``extras`` cannot run here, or None when all are installed."""
    for extra in extras:
        missing = missing_modules(extra)
        if missing:
            return (
                f'needs the [{extra}] extra ({", ".join(missing)} not installed): pip install "{DISTRIBUTION}[{extra}]"'
            )
    return None


def skip_without(*extras: str) -> None:
    """At module level: skip the whole module unless every extra in ``extras`` is installed."""
    reason = missing_extra_reason(*extras)
    if reason:
        pytest.skip(reason, allow_module_level=True)


@pytest.fixture
def torch() -> ModuleType:
    """torch (the ``[gpu]`` extra), or a skip with the reason."""
    reason = missing_extra_reason("gpu")
    if reason:
        pytest.skip(reason)
    import torch

    return torch


@pytest.fixture
def mlp_core(torch: ModuleType) -> ModuleType:
    """The torch module of the MLP (forward pass and loss)."""
    from hyperdrive.calibration.models import mlp_core

    return mlp_core


@pytest.fixture
def mlp_torch(torch: ModuleType) -> ModuleType:
    """The torch training engine of the MLP."""
    from hyperdrive.calibration.models import mlp_torch

    return mlp_torch


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    for mark in item.iter_markers("extra"):
        reason = missing_extra_reason(*mark.args)
        if reason:
            pytest.skip(reason)


#: float32 round-off on values of order 1
FLOAT32_ATOL = 1e-5
#: agreement with scikit-learn reference fits (float32 inputs)
SKLEARN_RTOL = 1e-4
SKLEARN_ATOL = 1e-5

# -- MLP engine comparisons (lanes vs torch, CPU vs CUDA) --------------------------------------------
# The engines run the same arithmetic in a different float32 order, and that order changes with the
# numba/llvmlite/torch release. Training amplifies the rounding: trajectories drift apart, and a pixel's
# early-stopping decision (a threshold on a noisy loss) can flip to another epoch. The tests compare
# what must agree whatever the release, never bit-equality of a threshold decision:
#: best monitored losses while no pixel can have stopped yet (the first `patience` epochs)
ENGINE_EARLY_LOSS_RTOL = 1e-3
#: after a full early-stopped run: best losses agree within this relative tolerance ...
ENGINE_BEST_LOSS_RTOL = 0.05
#: ... for at least this share of the pixels,
ENGINE_BEST_LOSS_SHARE = 0.8
#: the median relative difference of the best losses stays below this,
ENGINE_BEST_LOSS_MEDIAN_RTOL = 0.02
#: and at least this share of the pixels stops at the same epoch in both engines
ENGINE_SAME_STOP_SHARE = 0.7
#: after a few epochs without stopping, weights differ by at most this many Adam steps (step ≈ lr) ...
ENGINE_WEIGHT_MAX_STEPS = 10
#: ... and differ by more than 1e-4 in at most this share of the weights (where a tiny gradient's ±lr step flipped)
ENGINE_WEIGHT_FLIP_SHARE = 0.03
#: a few full-batch steps of an engine against autograd + torch.optim.Adam (float32 Adam amplifies rounding
#: where |gradient| is tiny; wrong arithmetic is off by ≈ lr); measured at < 0.5 of these on torch 2.13
ADAM_REFERENCE_RTOL = 1e-4
ADAM_REFERENCE_ATOL = 3e-5


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator; tests that need randomness take it from here."""
    return np.random.default_rng(12345)


def assert_weights_agree(a, b, *, lr: float) -> None:
    """Two engines' fits (``TileFit``) after a few epochs without early stopping agree (see ENGINE_WEIGHT_*)."""
    pairs = zip((*a.weights, *a.biases), (*b.weights, *b.biases), strict=True)
    diff = np.concatenate([np.abs(x - y).ravel() for x, y in pairs])
    assert diff.max() < ENGINE_WEIGHT_MAX_STEPS * lr
    assert np.mean(diff > 1e-4) < ENGINE_WEIGHT_FLIP_SHARE


def assert_stopped_runs_agree(a, b) -> None:
    """Two engines' early-stopped fits (``TileFit``) of the same problem agree (see ENGINE_BEST_LOSS_*)."""
    rel = np.abs(a.best_loss / b.best_loss - 1)
    assert np.isfinite(rel).all()
    assert np.mean(rel < ENGINE_BEST_LOSS_RTOL) >= ENGINE_BEST_LOSS_SHARE, rel
    assert np.median(rel) < ENGINE_BEST_LOSS_MEDIAN_RTOL, rel
    assert np.mean(a.epochs == b.epochs) >= ENGINE_SAME_STOP_SHARE, (a.epochs, b.epochs)
