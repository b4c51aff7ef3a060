"""The GPU path of the MLP white model (torch engine on CUDA), against the CPU lanes engine.

Skipped where torch sees no CUDA device (this project's CI machines have none); run on a GPU machine
with ``python -m pytest tests/test_cuda.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import ENGINE_BEST_LOSS_MEDIAN_RTOL, assert_weights_agree, skip_without

skip_without("gpu", "mlp")

import torch  # noqa: E402

from hyperdrive.calibration.models import mlp_core, mlp_train  # noqa: E402
from hyperdrive.calibration.models.mlp_numpy import TorchCompatibleGenerator  # noqa: E402

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="torch sees no CUDA device")

OPTS = {"hidden": (24, 10, 10), "alpha": 0.1, "lr": 1e-3, "patience": 10, "min_delta": 1e-4, "batch_size": 64}


def _problem(n: int, n_pixels: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    rng = np.random.default_rng(seed)
    level = rng.uniform(0.2, 1.0, n)
    x = level[:, None] * np.linspace(0.5, 1.0, 24) * (1 + 0.02 * rng.standard_normal((n, 24)))
    x = (x - x.mean(axis=0)) / x.std(axis=0)
    y = rng.uniform(0.5, 1.0, (n_pixels, 24))[:, :, None] * level ** rng.uniform(0.5, 2.5, n_pixels)[:, None, None]
    return torch.from_numpy(x.astype(np.float32)), torch.from_numpy(y.astype(np.float32))


def test_cuda_training_agrees_with_the_cpu_lanes_engine() -> None:
    x, y = _problem(300, 70, seed=0)
    cpu = mlp_train.train_tile(x, y, None, None, max_epochs=3, early_stopping=False,
                               generator=TorchCompatibleGenerator(0), engine="lanes", **OPTS)  # fmt: skip
    gpu = mlp_train.train_tile(x.cuda(), y.cuda(), None, None, max_epochs=3, early_stopping=False,
                               generator=TorchCompatibleGenerator(0), **OPTS)  # fmt: skip
    # as between the CPU engines: Adam's ≈ ±lr first steps may flip where a gradient is tiny
    assert_weights_agree(cpu, gpu, lr=OPTS["lr"])
    np.testing.assert_array_equal(gpu.epochs, 3)


def test_cuda_early_stopping_keeps_the_best_weights() -> None:
    x, y = _problem(300, 40, seed=1)
    xv, yv = _problem(60, 40, seed=1)
    fit = mlp_train.train_tile(x.cuda(), y.cuda(), xv.cuda(), yv.cuda(), max_epochs=300,
                               generator=TorchCompatibleGenerator(0), **OPTS)  # fmt: skip
    assert fit.stopped_early.all()
    assert int(fit.epochs.max()) < 300
    pred = mlp_core.forward([torch.from_numpy(w) for w in fit.weights], [torch.from_numpy(b) for b in fit.biases], xv)
    np.testing.assert_allclose(mlp_core.pixel_loss(pred, yv, alpha=0.1).numpy(), fit.best_loss, rtol=1e-4)
    ref = mlp_train.train_tile(x, y, xv, yv, max_epochs=300, generator=TorchCompatibleGenerator(0),
                               engine="lanes", **OPTS)  # fmt: skip
    assert np.median(np.abs(fit.best_loss / ref.best_loss - 1)) < ENGINE_BEST_LOSS_MEDIAN_RTOL
