"""Tests of the fused CPU training engine (mlp_kernels, mlp_cpu) against the torch engine and itself.

Needs the ``[mlp]`` extra; the comparisons with the torch engine also ``[gpu]`` (torch, any build).
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import (
    ENGINE_EARLY_LOSS_RTOL,
    assert_stopped_runs_agree,
    assert_weights_agree,
    skip_without,
)

skip_without("mlp")

from hyperdrive.calibration.models import mlp_cpu, mlp_kernels, mlp_numpy, mlp_train  # noqa: E402
from hyperdrive.calibration.models.mlp_numpy import TorchCompatibleGenerator  # noqa: E402


def _problem(n: int, n_pixels: int, n_in: int, n_out: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Shared standardised inputs (n, n_in) and per-pixel smooth non-linear targets (P, n_out, n)."""
    rng = np.random.default_rng(seed)
    level = rng.uniform(0.2, 1.0, n)
    x = level[:, None] * np.linspace(0.5, 1.0, n_in) * (1 + 0.02 * rng.standard_normal((n, n_in)))
    x = (x - x.mean(axis=0)) / x.std(axis=0)
    gamma = rng.uniform(0.5, 2.5, n_pixels)
    gain = rng.uniform(0.5, 1.0, (n_pixels, n_out))
    y = gain[:, :, None] * level[None, None, :] ** gamma[:, None, None]
    return x.astype(np.float32), y.astype(np.float32)


OPTS = {"alpha": 0.1, "lr": 1e-3, "patience": 10, "min_delta": 1e-4, "batch_size": 64}


@pytest.mark.parametrize(("hidden", "n_in", "n_out", "alpha"), [((24, 10, 10), 24, 24, 0.1), ((5, 3), 7, 4, 0.5)])
def test_batch_gradient_equals_autograd_of_the_summed_pixel_losses(
    torch, mlp_core, hidden: tuple[int, ...], n_in: int, n_out: int, alpha: float
) -> None:
    # 37 pixels: two full groups of 16 and a padded one; a mini-batch of 21 samples: two blocks of 8 and a padded one
    x_np, y_np = _problem(50, 37, n_in, n_out, seed=0)
    # spectra far from parallel to the initial prediction: near cos = 1 the SAM gradient loses its
    # float32 accuracy (1 − cos² cancels), in any float32 implementation
    y_np = y_np * np.random.default_rng(3).uniform(0.5, 1.5, y_np.shape).astype(np.float32)
    x, y = torch.from_numpy(x_np), torch.from_numpy(y_np)
    w, b = mlp_numpy.init_params(37, (n_in, *hidden, n_out), generator=TorchCompatibleGenerator(1),
                                 output_bias=mlp_numpy.mean_target(y_np),
                                 output_weight_scale=mlp_numpy.OUTPUT_WEIGHT_SCALE)  # fmt: skip
    order = TorchCompatibleGenerator(2).randperm(50)
    start, stop = 17, 38
    params = [torch.nn.Parameter(torch.from_numpy(t).double()) for t in (*w, *b)]
    rows = torch.from_numpy(order[start:stop])
    n_layers = len(w)
    pred = mlp_core.forward(params[:n_layers], params[n_layers:], x.double()[rows])
    losses = mlp_core.pixel_loss(pred, y.double()[:, :, rows], alpha=alpha)
    losses.sum().backward()
    expected = torch.cat(
        [torch.cat([params[k].grad.flatten(1), params[n_layers + k].grad], dim=1) for k in range(n_layers)], 1
    )

    pixels = np.minimum(np.arange(48), 36)
    theta = mlp_cpu.pack_params(w, b, pixels)
    y_lanes, t_sq = mlp_cpu._lane_targets(y.numpy(), pixels)
    sizes = np.array([n_in, *hidden, n_out], np.int64)
    grads = np.empty_like(theta)
    loss = np.zeros((3, mlp_kernels.LANES))
    for g in range(3):
        mlp_kernels.kernels()["batch_gradient"](
            theta[g], x.numpy(), y_lanes[g], t_sq[g], order, start, stop, sizes, alpha, True, loss[g], grads[g]
        )
    got = mlp_cpu.unpack_params(grads)[:37]
    scale = np.abs(expected.numpy()).max()
    np.testing.assert_allclose(got, expected.numpy(), rtol=1e-3, atol=1e-5 * scale)
    # the per-sample losses the kernel accumulates sum to the batch loss
    np.testing.assert_allclose(loss.reshape(-1)[:37] / (stop - start), losses.detach().numpy(), rtol=1e-5)


@pytest.mark.parametrize(("hidden", "n_in", "n_out"), [((24, 10, 10), 24, 24), ((5, 3), 7, 4)])
def test_lanes_engine_matches_torch_engine(torch, hidden: tuple[int, ...], n_in: int, n_out: int) -> None:
    # 300 samples: four batches of 64 and one of 44
    x, y = _problem(300, 37, n_in, n_out, seed=0)
    fits = {
        engine: mlp_train.train_tile(x, y, None, None, hidden=hidden, max_epochs=3, early_stopping=False,
                                     generator=TorchCompatibleGenerator(0), engine=engine, **OPTS)
        for engine in ("lanes", "torch")
    }  # fmt: skip
    init_w, _ = mlp_numpy.init_params(37, (n_in, *hidden, n_out), generator=TorchCompatibleGenerator(0))
    for got, want in zip(
        (*fits["lanes"].weights, *fits["lanes"].biases), (*fits["torch"].weights, *fits["torch"].biases), strict=True
    ):
        assert got.shape == want.shape
        assert got.dtype == np.float32
    # Adam's step is ≈ ±lr wherever a gradient is tiny, so float32 rounding can flip a few steps
    # (|Δ| up to a few lr); nearly everywhere else the engines agree far more closely
    assert_weights_agree(fits["lanes"], fits["torch"], lr=OPTS["lr"])
    assert np.abs(fits["lanes"].weights[0] - init_w[0]).max() > 1e-2  # training moved the weights
    np.testing.assert_array_equal(fits["lanes"].epochs, 3)
    assert np.isnan(fits["lanes"].best_loss).all()


def _both_engines(x, y, xv, yv, *, max_epochs: int, seed: int) -> tuple[mlp_train.TileFit, mlp_train.TileFit]:
    """(lanes, torch) fits of one problem from the same initial weights and shuffles."""
    lanes, ref = (
        mlp_train.train_tile(x, y, xv, yv, hidden=(24, 10, 10), max_epochs=max_epochs,
                             generator=TorchCompatibleGenerator(seed), engine=engine, **OPTS)
        for engine in ("lanes", "torch")
    )  # fmt: skip
    return lanes, ref


def test_lanes_early_stopping_agrees_with_torch_engine(torch, mlp_core) -> None:
    """Same data, initial weights and shuffles: the monitored losses agree closely while no pixel can have
    stopped; after that float32 rounding lets trajectories drift and a pixel may stop at another epoch,
    so the full runs agree in distribution (conftest.ENGINE_*), not bit for bit."""
    x, y = _problem(300, 37, 24, 24, seed=1)
    xv, yv = _problem(60, 37, 24, 24, seed=1)
    early = _both_engines(x, y, xv, yv, max_epochs=OPTS["patience"], seed=0)
    np.testing.assert_allclose(early[0].best_loss, early[1].best_loss, rtol=ENGINE_EARLY_LOSS_RTOL)
    lanes, ref = _both_engines(x, y, xv, yv, max_epochs=300, seed=0)
    assert lanes.stopped_early.all()
    assert ref.stopped_early.all()
    assert len(set(lanes.epochs.tolist())) > 1  # pixels stopped at different epochs
    assert_stopped_runs_agree(lanes, ref)
    # the kept weights reproduce the reported best validation loss
    pred = mlp_core.forward(
        [torch.from_numpy(w) for w in lanes.weights], [torch.from_numpy(b) for b in lanes.biases], torch.from_numpy(xv)
    )
    loss = mlp_core.pixel_loss(pred, torch.from_numpy(yv), alpha=0.1).numpy()
    np.testing.assert_allclose(loss, lanes.best_loss, rtol=2e-5)


def test_a_pixel_trains_identically_whatever_its_group_or_lane(monkeypatch: pytest.MonkeyPatch) -> None:
    """Packing, padding and repacking never change a pixel's arithmetic: results are bit-identical."""
    x, y = _problem(200, 40, 24, 24, seed=2)
    xv, yv = _problem(40, 40, 24, 24, seed=3)
    w, b = mlp_numpy.init_params(40, (24, 24, 10, 10, 24), generator=TorchCompatibleGenerator(5))
    repacks = []
    original = mlp_cpu._Groups.repack

    def spy(self: mlp_cpu._Groups) -> None:
        repacks.append(int(self.live.sum()))
        original(self)

    monkeypatch.setattr(mlp_cpu._Groups, "repack", spy)

    def fit(pixels: list[int] | slice) -> mlp_cpu.LaneFit:
        return mlp_cpu.train_tile_lanes(
            x, y[pixels], xv, yv[pixels], [t[pixels] for t in w], [t[pixels] for t in b],
            alpha=0.1, lr=3e-3, max_epochs=400, patience=5, min_delta=1e-4, batch_size=32,
            shuffle=TorchCompatibleGenerator(9), early_stopping=True, workers=2, compact_fraction=0.1,
        )  # fmt: skip

    whole = fit(slice(None))
    assert repacks  # stopped pixels were repacked out of the schedule
    some = [3, 17, 39]
    alone = fit(some)
    np.testing.assert_array_equal(alone.params, whole.params[some])
    np.testing.assert_array_equal(alone.epochs, whole.epochs[some])
    np.testing.assert_array_equal(alone.best_loss, whole.best_loss[some])


def test_training_loss_monitored_without_validation_data(torch) -> None:
    x, y = _problem(120, 20, 24, 24, seed=4)
    one = _both_engines(x, y, None, None, max_epochs=1, seed=1)
    # the first epoch's training loss, then the best of the first `patience` (no pixel can have stopped)
    np.testing.assert_allclose(one[0].best_loss, one[1].best_loss, rtol=ENGINE_EARLY_LOSS_RTOL)
    early = _both_engines(x, y, None, None, max_epochs=OPTS["patience"], seed=1)
    np.testing.assert_allclose(early[0].best_loss, early[1].best_loss, rtol=ENGINE_EARLY_LOSS_RTOL)
    assert (early[0].best_loss < one[0].best_loss).all()  # the monitored loss fell over the epochs
    # trajectories then drift apart by float32 rounding, and a pixel may stop at another epoch
    lanes, ref = _both_engines(x, y, None, None, max_epochs=60, seed=1)
    assert lanes.stopped_early.any()
    assert_stopped_runs_agree(lanes, ref)


def test_train_tile_refuses_an_unknown_engine() -> None:
    x, y = _problem(20, 2, 24, 24, seed=0)
    with pytest.raises(ValueError, match="engine must be one of"):
        mlp_train.train_tile(x, y, None, None, hidden=(4,), max_epochs=1, generator=TorchCompatibleGenerator(0), engine="fast",
                             **OPTS)  # fmt: skip


@pytest.mark.parametrize("validation", [True, False])
def test_results_do_not_depend_on_the_sweep_length(monkeypatch: pytest.MonkeyPatch, validation: bool) -> None:
    """Groups train several epochs in a row; the schedule must not change any pixel's result."""
    x, y = _problem(150, 21, 24, 24, seed=6)
    xv, yv = _problem(30, 21, 24, 24, seed=7) if validation else (None, None)
    fits = []
    for sweep in (1, 3, 7):
        monkeypatch.setattr(mlp_cpu, "SWEEP_EPOCHS", sweep)
        fits.append(mlp_train.train_tile(x, y, xv, yv, hidden=(24, 10, 10), max_epochs=200, workers=2,
                                         generator=TorchCompatibleGenerator(4), engine="lanes", **OPTS))  # fmt: skip
    assert fits[0].stopped_early.all()
    for other in fits[1:]:
        for a, b in zip((*fits[0].weights, *fits[0].biases), (*other.weights, *other.biases), strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(fits[0].epochs, other.epochs)
        np.testing.assert_array_equal(fits[0].best_loss, other.best_loss)
