"""Tests of the per-pixel MLP white model (hyperdrive.calibration.models.mlp, mlp_numpy, mlp_core and mlp_train).

Reference values come from plain NumPy loops over pixels, ``torch.nn.Sequential`` built per pixel
from the stored weights, and an independent NumPy spectral angle. Training needs the ``[mlp]`` extra,
the torch references the ``[gpu]`` extra (torch); tests skip with the reason where one is absent.
"""

from __future__ import annotations

import itertools
import math
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from conftest import ADAM_REFERENCE_ATOL, ADAM_REFERENCE_RTOL, FLOAT32_ATOL, missing_extra_reason
from hyperdrive.calibration.models import mlp_numpy, mlp_train
from hyperdrive.calibration.models.base import Preprocessing
from hyperdrive.calibration.models.mlp import DEFAULT_CONFIG, MLPWhiteModel, bounded_tile_pixels, resolve_config
from hyperdrive.calibration.models.mlp_numpy import TorchCompatibleGenerator
from hyperdrive.errors import ConfigurationError, InputError, ModelFileError

needs_mlp = pytest.mark.extra("mlp")


ROWS, COLS, BANDS = 6, 8, 24
N_TRAIN, N_VAL, N_TEST = 48, 12, 40
#: fast settings for the small problems here (the paper's lr=1e-3, batch 200 need far more data)
FAST = {"lr": 1e-2, "batch_size": 16, "tile_pixels": 16, "seed": 0}
#: learned mappings must beat the per-pixel mean by this factor in MSE
BEATS_CONSTANT = 0.1


def _preprocessing(rows: int = ROWS, cols: int = COLS, bands: int = BANDS) -> Preprocessing:
    n_spec = 2 * bands
    return Preprocessing(
        camera="test-cam",
        spectrometer="test-spec",
        band_wavelength_nm=np.linspace(500.0, 900.0, bands),
        spectrometer_wavelength_nm=np.linspace(480.0, 920.0, n_spec),
        mapping_index=np.arange(0, n_spec, 2, dtype=np.int64),
        camera_saturation_count=4095.0,
        spectrometer_saturation_count=65535.0,
        camera_base_integration_time_ms=1.0,
        spectrometer_base_integration_time_ms=1.0,
        camera_dark_norm=np.zeros((rows, cols, bands), np.float32),
        spectrometer_dark_norm=np.zeros(n_spec, np.float32),
    )


class FakeData:
    """Stands in for TrainingData: fixed train/val/test arrays, streamed as pixel tiles."""

    def __init__(self, subsets: dict[str, tuple[NDArray[np.float32], NDArray[np.float32]]]) -> None:
        self.subsets = subsets
        self.cube_shape = subsets["train"][1].shape[1:]
        self.preprocessing = _preprocessing(*self.cube_shape)

    def features(self, subset: str) -> NDArray[np.float32]:
        return self.subsets[subset][0].copy()

    def n_samples(self, subset: str) -> int:
        return int(self.subsets[subset][0].shape[0])

    def pixel_tiles(
        self, subset: str, tile_rows: int, tile_cols: int
    ) -> Iterator[tuple[slice, slice, NDArray[np.float32], NDArray[np.float32]]]:
        x, y = self.subsets[subset]
        if x.shape[0] == 0:
            return
        rows, cols, _ = self.cube_shape
        for r0 in range(0, rows, tile_rows):
            for c0 in range(0, cols, tile_cols):
                rs, cs = slice(r0, min(rows, r0 + tile_rows)), slice(c0, min(cols, c0 + tile_cols))
                yield rs, cs, x.copy(), y[:, rs, cs].copy()


def _power_law_data(seed: int = 0) -> tuple[FakeData, NDArray[np.float64]]:
    """White = gain(r, c, λ) · level^γ(r, c), γ = 0.5 on even and 2.5 on odd pixels (a non-linear map).

    The spectrometer sees ``level · shape(λ)`` with 2% noise; returns the data and γ (rows, cols).
    """
    rng = np.random.default_rng(seed)
    n = N_TRAIN + N_VAL + N_TEST
    level = rng.uniform(0.2, 1.0, n)
    shape = np.linspace(0.5, 1.0, BANDS)
    x = (level[:, None] * shape[None] * (1 + 0.02 * rng.standard_normal((n, BANDS)))).astype(np.float32)
    gamma = np.where(np.arange(ROWS * COLS).reshape(ROWS, COLS) % 2 == 0, 0.5, 2.5)
    gain = rng.uniform(0.5, 1.0, (ROWS, COLS, BANDS))
    y = (gain[None] * level[:, None, None, None] ** gamma[None, :, :, None]).astype(np.float32)
    cuts = {"train": (0, N_TRAIN), "val": (N_TRAIN, N_TRAIN + N_VAL), "test": (N_TRAIN + N_VAL, n)}
    return FakeData({k: (x[a:b], y[a:b]) for k, (a, b) in cuts.items()}), gamma


@pytest.fixture(scope="module")
def fitted() -> tuple[MLPWhiteModel, FakeData, NDArray[np.float64]]:
    reason = missing_extra_reason("mlp")
    if reason:
        pytest.skip(reason)
    data, gamma = _power_law_data()
    model = MLPWhiteModel.fit(data, config={**FAST, "max_epochs": 300, "patience": 20}, show_progress=False)  # type: ignore[arg-type]
    return model, data, gamma


def _pixel_mse(pred: NDArray[np.float32], y: NDArray[np.float32]) -> NDArray[np.float64]:
    return ((pred.astype(np.float64) - y) ** 2).mean(axis=(0, 3))


def _numpy_forward_pixel(model: MLPWhiteModel, r: int, c: int, x: NDArray[np.float32]) -> NDArray[np.float64]:
    """One pixel's network in float64, one layer at a time: (n, n_bands) → (n, n_bands)."""
    h = (x.astype(np.float64) - model.input_mean) / model.input_scale
    for w, b in zip(model.weights, model.biases, strict=True):
        h = np.maximum(h @ w[r, c].T.astype(np.float64) + b[r, c], 0.0)
    return h


# -- learning -------------------------------------------------------------------------------------
def test_learns_nonlinear_mapping_better_than_constant(fitted) -> None:
    model, data, _ = fitted
    x_test, y_test = data.subsets["test"]
    pred = model.predict_features(x_test)
    assert pred.shape == (N_TEST, ROWS, COLS, BANDS)
    assert pred.dtype == np.float32
    const = data.subsets["train"][1].mean(axis=0, keepdims=True)
    ratio = _pixel_mse(pred, y_test) / _pixel_mse(np.broadcast_to(const, y_test.shape), y_test)
    assert ratio.mean() < 0.1 * BEATS_CONSTANT
    assert ratio.max() < BEATS_CONSTANT


def test_every_pixel_has_its_own_weights(fitted) -> None:
    model, data, gamma = fitted
    x_test, y_test = data.subsets["test"]
    pred = model.predict_features(x_test)
    mse = _pixel_mse(pred, y_test)
    # both mappings (γ = 0.5 and γ = 2.5) are fitted ...
    const = _pixel_mse(np.broadcast_to(data.subsets["train"][1].mean(axis=0, keepdims=True), y_test.shape), y_test)
    assert (mse / const)[gamma == 0.5].max() < BEATS_CONSTANT
    assert (mse / const)[gamma == 2.5].max() < BEATS_CONSTANT
    # ... by different networks: pixel (0, 1)'s network on pixel (0, 0)'s data is far off
    own = _numpy_forward_pixel(model, 0, 0, x_test)
    other = _numpy_forward_pixel(model, 0, 1, x_test)
    assert ((other - y_test[:, 0, 0]) ** 2).mean() > 20 * ((own - y_test[:, 0, 0]) ** 2).mean()
    assert not np.array_equal(model.weights[0][0, 0], model.weights[0][0, 1])


def test_relu_output_is_never_negative(fitted, rng) -> None:
    model, _, _ = fitted
    x = rng.uniform(-5.0, 5.0, (16, BANDS)).astype(np.float32)  # far outside the training range
    assert model.predict_features(x).min() >= 0.0


@needs_mlp
def test_same_seed_gives_identical_weights_and_other_seed_differs() -> None:
    data, _ = _power_law_data()
    config = {**FAST, "max_epochs": 5}
    a = MLPWhiteModel.fit(data, config=config, show_progress=False)  # type: ignore[arg-type]
    b = MLPWhiteModel.fit(data, config=config, show_progress=False)  # type: ignore[arg-type]
    c = MLPWhiteModel.fit(data, config={**config, "seed": 1}, show_progress=False)  # type: ignore[arg-type]
    for name, arr in a.to_arrays().items():
        assert arr.tobytes() == b.to_arrays()[name].tobytes(), name
    assert a.weights[0].tobytes() != c.weights[0].tobytes()


@needs_mlp
def test_without_validation_monitors_training_loss() -> None:
    data, _ = _power_law_data()
    data.subsets["val"] = (data.subsets["val"][0][:0], data.subsets["val"][1][:0])
    model = MLPWhiteModel.fit(data, config={**FAST, "max_epochs": 3}, show_progress=False)  # type: ignore[arg-type]
    assert model.metrics["monitored_loss"] == "train"
    assert model.metrics["epochs_max"] == 3


@needs_mlp
def test_empty_training_subset_raises() -> None:
    data, _ = _power_law_data()
    data.subsets["train"] = (data.subsets["train"][0][:0], data.subsets["train"][1][:0])
    with pytest.raises(InputError, match="training subset is empty"):
        MLPWhiteModel.fit(data, config=FAST, show_progress=False)  # type: ignore[arg-type]


@needs_mlp
def test_non_finite_targets_raise() -> None:
    data, _ = _power_law_data()
    data.subsets["train"][1][3, 0, 0, 0] = np.nan
    with pytest.raises(InputError, match="NaN or inf"):
        MLPWhiteModel.fit(data, config=FAST, show_progress=False)  # type: ignore[arg-type]


# -- early stopping -------------------------------------------------------------------------------
def _one_pixel_problem() -> tuple[NDArray[np.float32], ...]:
    data, _ = _power_law_data()
    (x, y), (xv, yv) = data.subsets["train"], data.subsets["val"]
    mean, std = x.mean(axis=0), x.std(axis=0)

    def prep(a: NDArray[np.float32]) -> NDArray[np.float32]:
        return ((a - mean) / std).astype(np.float32)

    def target(b: NDArray[np.float32]) -> NDArray[np.float32]:
        return np.ascontiguousarray(b[:, 0, 1, :].T[None])  # (1, bands, n)

    return prep(x), target(y), prep(xv), target(yv)


@needs_mlp
def test_early_stopping_triggers_and_keeps_the_best_weights() -> None:
    x, y, xv, yv = _one_pixel_problem()
    opts = {"hidden": (24, 10, 10), "alpha": 0.1, "lr": 0.05, "patience": 5, "min_delta": 1e-3, "batch_size": 16}
    fit = mlp_train.train_tile(x, y, xv, yv, max_epochs=1000, generator=TorchCompatibleGenerator(3), **opts)
    n_epochs = int(fit.epochs[0])
    assert fit.stopped_early[0]
    assert opts["patience"] <= n_epochs < 1000
    # replay the same run epoch by epoch without early stopping: the validation loss history
    history = []
    for e in range(1, n_epochs + 1):
        run = mlp_train.train_tile(
            x, y, xv, yv, max_epochs=e, generator=TorchCompatibleGenerator(3), early_stopping=False, **opts
        )
        history.append(float(_numpy_loss(mlp_numpy.forward_numpy(run.weights, run.biases, xv), yv, 0.1)[0]))
    kept = float(_numpy_loss(mlp_numpy.forward_numpy(fit.weights, fit.biases, xv), yv, 0.1)[0])
    assert kept == pytest.approx(min(history), rel=1e-6)
    # the CPU engine accumulates its loss in float64 from float32 activations
    assert fit.best_loss[0] == pytest.approx(min(history), rel=2e-5)
    assert kept < history[-1]  # the last epoch was worse: the best weights were restored
    # the stopping rule: the last `patience` epochs brought no improvement ≥ min_delta over the earlier best
    assert min(history[-opts["patience"] :]) > min(history[: -opts["patience"]]) - opts["min_delta"]


def test_per_pixel_stopping_lets_pixels_stop_at_different_epochs(fitted) -> None:
    model, _, _ = fitted
    assert model.metrics["stopped_early_fraction"] == 1.0
    assert model.metrics["epochs_min"] < model.metrics["epochs_max"] < 300


# -- forward passes -------------------------------------------------------------------------------
def test_predict_features_matches_numpy_loop_over_pixels(fitted, rng) -> None:
    model, _, _ = fitted
    x = rng.uniform(0.1, 1.0, (3, BANDS)).astype(np.float32)
    pred = model.predict_features(x)
    expected = np.stack(
        [[_numpy_forward_pixel(model, r, c, x) for c in range(COLS)] for r in range(ROWS)]
    )  # (rows, cols, n, bands)
    np.testing.assert_allclose(pred, expected.transpose(2, 0, 1, 3), atol=FLOAT32_ATOL, rtol=1e-5)


def test_one_sample_path_matches_numpy_loop_and_batched_path(fitted, rng) -> None:
    model, _, _ = fitted
    x = rng.uniform(0.1, 1.0, (1, BANDS)).astype(np.float32)
    one = model.predict_features(x)  # the pixel-last single-sample path
    expected = np.stack([[_numpy_forward_pixel(model, r, c, x) for c in range(COLS)] for r in range(ROWS)])
    np.testing.assert_allclose(one, expected.transpose(2, 0, 1, 3), atol=FLOAT32_ATOL, rtol=1e-5)
    two = model.predict_features(np.concatenate([x, x]))  # the batched bmm path
    np.testing.assert_allclose(one[0], two[0], atol=FLOAT32_ATOL, rtol=1e-5)


@pytest.mark.parametrize(("chunk", "workers"), [(7, 1), (5, 2), (1000, 2)])
def test_predict_one_equals_predict_chunked_for_any_chunking(rng, chunk: int, workers: int) -> None:
    sizes = (6, 5, 4, 6)
    n_pixels = 23  # ragged last chunk
    weights = [rng.standard_normal((n_pixels, o, i)).astype(np.float32) for i, o in itertools.pairwise(sizes)]
    biases = [rng.standard_normal((n_pixels, o)).astype(np.float32) for o in sizes[1:]]
    x = rng.standard_normal(6).astype(np.float32)
    ref = mlp_numpy.predict_chunked(weights, biases, x[None], chunk_pixels=4, workers=1)
    got = mlp_numpy.predict_one(
        weights, biases, mlp_numpy.pixel_last(weights, biases), x, chunk_pixels=chunk, workers=workers
    )
    assert got.shape == ref.shape == (1, n_pixels, 6)
    assert got.dtype == ref.dtype == np.float32
    np.testing.assert_allclose(got, ref, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(ref[0], mlp_numpy.forward_numpy(weights, biases, x[None])[:, :, 0], atol=1e-5, rtol=1e-5)
    # one layer only: nothing in the pixel-last part
    single = mlp_numpy.predict_one(weights[:1], biases[:1], mlp_numpy.pixel_last(weights[:1], biases[:1]), x)
    np.testing.assert_allclose(single, mlp_numpy.predict_chunked(weights[:1], biases[:1], x[None]), atol=1e-6)


def test_chunked_inference_does_not_depend_on_threads(rng) -> None:
    sizes = (BANDS, 24, 10, 10, BANDS)
    weights, biases = mlp_numpy.init_params(5, sizes, generator=TorchCompatibleGenerator(0))
    x = rng.standard_normal((7, BANDS)).astype(np.float32)
    chunked = mlp_numpy.predict_chunked(weights, biases, x, chunk_pixels=2)  # (n, pixels, bands)
    threaded = mlp_numpy.predict_chunked(weights, biases, x, chunk_pixels=2, workers=2)
    np.testing.assert_array_equal(threaded, chunked)
    np.testing.assert_allclose(
        chunked.transpose(1, 2, 0), mlp_numpy.forward_numpy(weights, biases, x), atol=FLOAT32_ATOL, rtol=1e-5
    )


def test_batched_forward_equals_torch_sequential_per_pixel(rng, torch, mlp_core) -> None:
    sizes = (BANDS, 24, 10, 10, BANDS)
    w_np, b_np = mlp_numpy.init_params(5, sizes, generator=TorchCompatibleGenerator(0))
    weights, biases = [torch.from_numpy(w) for w in w_np], [torch.from_numpy(b) for b in b_np]
    x_np = rng.standard_normal((7, BANDS)).astype(np.float32)
    x = torch.from_numpy(x_np)
    batched = mlp_core.forward(weights, biases, x)  # (pixels, bands, n)
    chunked = torch.from_numpy(mlp_numpy.predict_chunked(w_np, b_np, x_np, chunk_pixels=2))  # (n, pixels, bands)
    for p in range(5):
        layers: list[torch.nn.Module] = []
        for w, b in zip(weights, biases, strict=True):
            lin = torch.nn.Linear(w.shape[2], w.shape[1])
            with torch.no_grad():
                lin.weight.copy_(w[p])
                lin.bias.copy_(b[p])
            layers += [lin, torch.nn.ReLU()]
        with torch.no_grad():
            reference = torch.nn.Sequential(*layers)(x)  # (n, bands)
        torch.testing.assert_close(batched[p].T, reference, atol=FLOAT32_ATOL, rtol=1e-5)
        torch.testing.assert_close(chunked[:, p], reference, atol=FLOAT32_ATOL, rtol=1e-5)
    np.testing.assert_allclose(
        mlp_numpy.forward_numpy(w_np, b_np, x_np),
        batched.numpy(),
        atol=FLOAT32_ATOL,
        rtol=1e-5,
    )


def test_init_params_follow_glorot_bounds_and_output_options() -> None:
    sizes = (BANDS, 24, 10, 10, BANDS)
    bias = np.full((4, BANDS), 0.3, np.float32)
    w, b = mlp_numpy.init_params(4, sizes, generator=TorchCompatibleGenerator(0), output_bias=bias)
    assert [t.shape for t in w] == [(4, 24, 24), (4, 10, 24), (4, 10, 10), (4, 24, 10)]
    assert all(t.dtype == np.float32 for t in (*w, *b))
    for t, (i, o) in zip(w, itertools.pairwise(sizes), strict=True):
        assert float(np.abs(t).max()) <= math.sqrt(6.0 / (i + o))
    np.testing.assert_array_equal(b[-1], bias)
    w_small, _ = mlp_numpy.init_params(4, sizes, generator=TorchCompatibleGenerator(0), output_weight_scale=0.1)
    np.testing.assert_allclose(w_small[-1], 0.1 * w[-1], rtol=1e-6)


@pytest.mark.parametrize("seed", [0, 3, 12345, 2**40 + 7])
def test_numpy_generator_draws_what_torchs_cpu_generator_draws(torch, seed: int) -> None:
    """Seeded fits stay bit-identical to those trained when torch drew the numbers."""
    g, m = torch.Generator().manual_seed(seed), TorchCompatibleGenerator(seed)
    for _ in range(2):
        np.testing.assert_array_equal(m.rand_float32((37, 5, 7)), torch.rand((37, 5, 7), generator=g).numpy())
        assert m.randint64(2**62) == int(torch.randint(0, 2**62, (1,), generator=g))
        for n in (0, 1, 2, 50, 1001):
            np.testing.assert_array_equal(m.randperm(n), torch.randperm(n, generator=g).numpy())


@pytest.mark.parametrize(("n", "pixels"), [(1, 3), (7, 30), (48, 16), (200, 23), (333, 64)])
def test_mean_target_sums_in_torchs_order(torch, rng, n: int, pixels: int) -> None:
    """The initial output bias equals torch's float32 mean over the (n, P, B) tile that fit passes."""
    tile = rng.uniform(0.2, 1.5, (n, pixels, BANDS)).astype(np.float32)
    y = tile.transpose(1, 2, 0)  # (P, B, n) view, as MLPWhiteModel.fit hands it to train_tile
    expected = torch.from_numpy(tile).permute(1, 2, 0).mean(dim=2).numpy()
    if torch.backends.cpu.get_cpu_capability() == "AVX2" or pixels * BANDS % 64 == 0:
        np.testing.assert_array_equal(mlp_numpy.mean_target(y), expected)
    np.testing.assert_allclose(mlp_numpy.mean_target(y), y.mean(axis=2, dtype=np.float64), rtol=1e-6)


# -- loss -----------------------------------------------------------------------------------------
def _numpy_loss(pred: NDArray[np.float64], target: NDArray[np.float64], alpha: float) -> NDArray[np.float64]:
    """MSE + α·SAM per pixel for (pixels, bands, n) arrays, written independently of torch."""
    out = np.empty(pred.shape[0])
    for p in range(pred.shape[0]):
        angles = []
        for s in range(pred.shape[2]):
            a, t = pred[p, :, s], target[p, :, s]
            denom = np.linalg.norm(a) * np.linalg.norm(t)
            angles.append(np.pi / 2 if denom == 0 else np.arccos(np.clip(a @ t / denom, -1.0, 1.0)))
        out[p] = np.mean((a := pred[p] - target[p]) * a) + alpha * np.mean(angles)
    return out


def test_pixel_loss_matches_numpy_mse_plus_sam(rng, torch, mlp_core) -> None:
    pred = rng.uniform(0.0, 1.0, (4, BANDS, 9))
    target = rng.uniform(0.0, 1.0, (4, BANDS, 9))
    pred[1, :, 2] = 0.0  # an all-zero (dead) prediction: angle π/2
    got = mlp_core.pixel_loss(torch.from_numpy(pred), torch.from_numpy(target), alpha=0.1)
    np.testing.assert_allclose(got.numpy(), _numpy_loss(pred, target, 0.1), rtol=1e-10)
    np.testing.assert_allclose(
        mlp_core.pixel_loss(torch.from_numpy(pred), torch.from_numpy(target), alpha=0.0).numpy(),
        _numpy_loss(pred, target, 0.0),
        rtol=1e-10,
    )


def test_sam_of_identical_and_scaled_spectra_is_zero_and_gradients_stay_finite(rng, torch, mlp_core) -> None:
    target = torch.from_numpy(rng.uniform(0.1, 1.0, (2, BANDS, 3)).astype(np.float32))
    pred = (2.0 * target).clone()
    pred[1, :, 0] = 0.0
    pred.requires_grad_(True)
    angle = mlp_core.spectral_angle(pred, target).detach()
    assert float(angle[0].max()) < 2e-3  # cosine clamped at 1 − 1e-6: arccos ≈ 1.4e-3
    assert float(angle[1, 0]) == pytest.approx(math.pi / 2)
    mlp_core.pixel_loss(pred, target, alpha=0.1).sum().backward()
    assert pred.grad is not None
    assert torch.isfinite(pred.grad).all()


def test_hand_written_gradients_match_autograd(rng, torch, mlp_core) -> None:
    from hyperdrive.calibration.models import mlp_step

    sizes = (BANDS, 24, 10, 10, BANDS)
    weights, biases = mlp_numpy.init_params(3, sizes, generator=TorchCompatibleGenerator(1))
    params = [torch.from_numpy(t).double().requires_grad_(True) for t in (*weights, *biases)]
    x = torch.from_numpy(rng.standard_normal((11, BANDS)))
    target = torch.from_numpy(rng.uniform(0.0, 1.0, (3, BANDS, 11)))
    loss = mlp_core.pixel_loss(mlp_core.forward(params[:4], params[4:], x), target, alpha=0.1)
    expected = torch.autograd.grad(loss.sum(), params)
    with torch.no_grad():
        detached = [p.detach() for p in params]
        acts = mlp_step.forward_cached(detached[:4], detached[4:], x)
        grad_out, manual_loss = mlp_step.loss_gradient(
            acts[-1], target, target.square().sum(dim=1), alpha=0.1, want_loss=True
        )
        got = mlp_step.backward(detached[:4], acts, x, grad_out)
    assert manual_loss is not None
    torch.testing.assert_close(manual_loss, loss.detach())
    for g, e in zip(got, expected, strict=True):
        torch.testing.assert_close(g, e, rtol=1e-9, atol=1e-12)


@needs_mlp
@pytest.mark.parametrize(("engine", "chunk_pixels"), [("torch", 2), ("torch", 5), ("lanes", None)])
def test_fused_training_steps_equal_autograd_with_torch_adam(
    rng, torch, mlp_core, mlp_torch, engine: str, chunk_pixels: int | None
) -> None:
    """Three full-batch steps of train_tile equal autograd + torch.optim.Adam on the summed pixel losses."""
    n_pixels, n, lr = 5, 30, 1e-2
    sizes = (BANDS, 24, 10, 10, BANDS)
    x = torch.from_numpy(rng.standard_normal((n, BANDS)).astype(np.float32))
    y = torch.from_numpy(rng.uniform(0.2, 1.0, (n_pixels, BANDS, n)).astype(np.float32))
    fit = mlp_train.train_tile(
        x, y, None, None, hidden=(24, 10, 10), alpha=0.1, lr=lr, max_epochs=3, patience=10, min_delta=0.0,
        batch_size=n, generator=TorchCompatibleGenerator(7), early_stopping=False, chunk_pixels=chunk_pixels,
        engine=engine,
    )  # fmt: skip
    # the same initial weights as train_tile draws them
    weights, biases = mlp_numpy.init_params(
        n_pixels,
        sizes,
        generator=TorchCompatibleGenerator(7),
        output_bias=mlp_numpy.mean_target(y.numpy()),
        output_weight_scale=mlp_numpy.OUTPUT_WEIGHT_SCALE,
    )
    params = [torch.nn.Parameter(torch.from_numpy(t.copy())) for t in (*weights, *biases)]
    optimiser = torch.optim.Adam(params, lr=lr, betas=(mlp_torch.ADAM_BETA1, mlp_torch.ADAM_BETA2), eps=1e-8)
    for _ in range(3):  # one full batch per epoch: the shuffle order does not change the gradient
        optimiser.zero_grad()
        mlp_core.pixel_loss(mlp_core.forward(params[:4], params[4:], x), y, alpha=0.1).sum().backward()
        optimiser.step()
    for got, expected in zip((*fit.weights, *fit.biases), params, strict=True):
        # float32 Adam amplifies rounding where |g| is tiny; wrong arithmetic would be off by ~lr = 1e-2
        np.testing.assert_allclose(got, expected.detach().numpy(), rtol=ADAM_REFERENCE_RTOL, atol=ADAM_REFERENCE_ATOL)
    assert not np.allclose(fit.weights[0], weights[0], atol=1e-4)  # the steps moved the weights


# -- storage --------------------------------------------------------------------------------------
def test_save_load_round_trip(fitted, tmp_path: Path, rng) -> None:
    from hyperdrive.calibration.models import load_white_model

    model, _, _ = fitted
    path = model.save(tmp_path / "mlp.npz")
    loaded = load_white_model(path)
    assert isinstance(loaded, MLPWhiteModel)
    assert loaded.kind == "mlp"
    assert loaded.layer_sizes == (BANDS, 24, 10, 10, BANDS)
    for name, arr in model.to_arrays().items():
        assert arr.dtype == np.float32
        np.testing.assert_array_equal(loaded.to_arrays()[name], arr)
    assert loaded.metrics == model.metrics
    assert loaded.config["hidden"] == [24, 10, 10]
    x = rng.uniform(0.1, 1.0, (2, BANDS)).astype(np.float32)
    np.testing.assert_array_equal(loaded.predict_features(x), model.predict_features(x))
    spectrum = rng.uniform(0.0, 60000.0, model.preprocessing.n_pixels)
    np.testing.assert_array_equal(loaded.predict(spectrum, 1.0), model.predict(spectrum, 1.0))


def test_size_per_pixel_is_the_float32_parameter_count(fitted) -> None:
    model, _, _ = fitted
    n_params = 24 * 24 + 24 + 24 * 10 + 10 + 10 * 10 + 10 + 10 * 24 + 24
    assert model.size_bytes_per_pixel() == pytest.approx(4 * n_params + 2 * BANDS * 4 / (ROWS * COLS))


def test_from_arrays_rejects_missing_and_inconsistent_arrays(fitted) -> None:
    model, _, _ = fitted
    arrays = model.to_arrays()
    with pytest.raises(KeyError, match="weight_0"):
        MLPWhiteModel.from_arrays(model.preprocessing, {"input_mean": arrays["input_mean"]}, {})
    with pytest.raises(KeyError, match="bias_1"):
        MLPWhiteModel.from_arrays(model.preprocessing, {k: v for k, v in arrays.items() if k != "bias_1"}, {})
    bad = {**arrays, "weight_1": arrays["weight_1"][:, :, :, :5]}
    with pytest.raises(ValueError, match=r"weight_1 must be \(6, 8, out, 24\)"):
        MLPWhiteModel.from_arrays(model.preprocessing, bad, {})
    bad = {**arrays, "bias_0": arrays["bias_0"][:, :, :3]}
    with pytest.raises(ValueError, match="bias_0 must be"):
        MLPWhiteModel.from_arrays(model.preprocessing, bad, {})
    bad = {**arrays, "input_scale": np.zeros(BANDS, np.float32)}
    with pytest.raises(ValueError, match="input_scale must be > 0"):
        MLPWhiteModel.from_arrays(model.preprocessing, bad, {})
    bad = {**arrays, "input_mean": np.zeros(3, np.float32)}
    with pytest.raises(ValueError, match=r"input_mean must be \(24,\)"):
        MLPWhiteModel.from_arrays(model.preprocessing, bad, {})
    short = {k: v for k, v in arrays.items() if k not in ("weight_3", "bias_3")}
    with pytest.raises(ValueError, match="last layer must output 24 bands"):
        MLPWhiteModel.from_arrays(model.preprocessing, short, {})


def test_corrupt_model_file_is_rejected(fitted, tmp_path: Path) -> None:
    from hyperdrive.calibration.models import load_white_model

    model, _, _ = fitted
    path = model.save(tmp_path / "mlp.npz")
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ModelFileError, match=r"mlp\.npz: (corrupt|not a hyperdrive)"):
        load_white_model(path)


# -- inputs and configuration ---------------------------------------------------------------------
def test_predict_features_rejects_bad_inputs(fitted) -> None:
    model, _, _ = fitted
    with pytest.raises(InputError, match=r"features must have shape \(n, 24\)"):
        model.predict_features(np.zeros((2, 5), np.float32))
    with pytest.raises(InputError, match=r"features must have shape \(n, 24\)"):
        model.predict_features(np.zeros(BANDS, np.float32))
    x = np.zeros((1, BANDS), np.float32)
    x[0, 3] = np.inf
    with pytest.raises(InputError, match="NaN or inf"):
        model.predict_features(x)


def test_cuda_without_cuda_raises(monkeypatch: pytest.MonkeyPatch, torch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigurationError, match="device 'cuda' was requested but torch sees no CUDA device"):
        resolve_config({"device": "cuda"})
    data, _ = _power_law_data()
    with pytest.raises(ConfigurationError, match="use device='cpu'"):
        MLPWhiteModel.fit(data, config={"device": "cuda"}, show_progress=False)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("device", "tpu", "'device' must be one of 'cpu', 'cuda'"),
        ("hidden", [], "'hidden' must be a non-empty list"),
        ("hidden", [24, 0], "'hidden' must be an integer ≥ 1"),
        ("lr", 0.0, r"'lr' must be finite and > 0"),
        ("lr", "fast", "'lr' must be a number"),
        ("alpha_sam", -0.1, "'alpha_sam' must be finite and ≥ 0"),
        ("min_delta", math.nan, "'min_delta' must be finite"),
        ("max_epochs", 0, "'max_epochs' must be an integer ≥ 1"),
        ("patience", 2.5, "'patience' must be an integer ≥ 1"),
        ("batch_size", True, "'batch_size' must be an integer ≥ 1"),
        ("tile_pixels", -4, "'tile_pixels' must be an integer ≥ 1"),
        ("num_threads", 0, "'num_threads' must be an integer ≥ 1"),
        ("seed", -1, "'seed' must be an integer ≥ 0"),
    ],
)
def test_invalid_options_raise(option: str, value: object, message: str) -> None:
    with pytest.raises(ConfigurationError, match=message):
        resolve_config({option: value})


def test_resolve_config_fills_defaults_and_keeps_other_keys() -> None:
    cfg = resolve_config({"hidden": 8, "split": "by-day"})
    assert cfg["hidden"] == [8]
    assert cfg["split"] == "by-day"
    assert {k: cfg[k] for k in DEFAULT_CONFIG if k != "hidden"} == {
        k: v for k, v in DEFAULT_CONFIG.items() if k != "hidden"
    }


@needs_mlp
def test_cpu_training_and_inference_run_without_torch(monkeypatch: pytest.MonkeyPatch) -> None:
    """With torch unimportable, a seeded CPU fit and its predictions equal those made where torch exists."""
    data, _ = _power_law_data()
    config = {**FAST, "max_epochs": 4}
    x = data.subsets["test"][0]
    reference = MLPWhiteModel.fit(data, config=config, show_progress=False)  # type: ignore[arg-type]
    monkeypatch.setitem(sys.modules, "torch", None)  # `import torch` now raises ImportError
    # re-import the MLP modules (the compiled kernels stay): none may import torch, at import or at run time
    for name in [m for m in sys.modules if m.startswith("hyperdrive.calibration.models.mlp") and "kernels" not in m]:
        monkeypatch.delitem(sys.modules, name)
    from hyperdrive.calibration.models.mlp import MLPWhiteModel as FreshModel

    without = FreshModel.fit(data, config=config, show_progress=False)  # type: ignore[arg-type]
    for name, arr in reference.to_arrays().items():
        np.testing.assert_array_equal(without.to_arrays()[name], arr, err_msg=name)
    np.testing.assert_array_equal(without.predict_features(x), reference.predict_features(x))
    np.testing.assert_array_equal(without.predict_features(x[:1]), reference.predict_features(x[:1]))


def test_training_without_the_mlp_extra_names_it(monkeypatch: pytest.MonkeyPatch) -> None:
    from hyperdrive.errors import MissingExtraError

    monkeypatch.setitem(sys.modules, "numba", None)
    monkeypatch.delitem(sys.modules, "hyperdrive.calibration.models.mlp_kernels", raising=False)
    monkeypatch.delitem(sys.modules, "hyperdrive.calibration.models.mlp_cpu", raising=False)
    data, _ = _power_law_data()
    with pytest.raises(MissingExtraError, match=r'pip install "hyperdrive-hsi\[mlp\]"'):
        MLPWhiteModel.fit(data, config={**FAST, "max_epochs": 1}, show_progress=False)  # type: ignore[arg-type]


# -- through a real campaign store ----------------------------------------------------------------
def _write_campaign(path: Path, *, rows: int = 4, cols: int = 5, bands: int = 6, n: int = 40):
    """A tiny campaign whose white is gain(r, c, λ) · level² in counts (+ constant dark)."""
    from hyperdrive.io.campaign import CampaignWriter, open_campaign

    rng = np.random.default_rng(7)
    band_nm = np.linspace(520.0, 980.0, bands)
    spec_nm = np.linspace(500.0, 1000.0, 3 * bands)
    gain = rng.uniform(0.6, 1.0, (rows, cols, bands))
    writer = CampaignWriter(
        path,
        camera_dark_counts=np.full((2, rows, cols, bands), 10, np.uint16),
        spectrometer_dark_counts=np.full((2, spec_nm.size), 100.0),
        band_wavelength_nm=band_nm,
        spectrometer_wavelength_nm=spec_nm,
        attrs={
            "camera": "test-cam",
            "spectrometer": "test-spec",
            "camera_saturation_count": 4095.0,
            "spectrometer_saturation_count": 65535.0,
        },
        sample_chunk=8,
    )
    level = rng.uniform(0.3, 1.0, n)
    spec = 100.0 + level[:, None] * 40000.0 * np.ones((n, spec_nm.size))
    white = 10 + 3000.0 * gain[None] * level[:, None, None, None] ** 2
    writer.append(
        camera_counts=np.round(white).astype(np.uint16),
        spectrometer_counts=spec,
        camera_integration_time_ms=np.full(n, 0.5),
        spectrometer_integration_time_ms=np.full(n, 0.5),
        time_ns=1_700_000_000 * 10**9 + np.arange(n, dtype=np.int64) * 60 * 10**9,
    )
    writer.close()
    return open_campaign(path)


@needs_mlp
def test_fit_and_predict_through_training_data(tmp_path: Path) -> None:
    from hyperdrive.calibration.training import TrainingData

    campaign = _write_campaign(tmp_path / "c.zarr")
    data = TrainingData(campaign, Preprocessing.from_campaign(campaign), split="random", seed=0)
    model = MLPWhiteModel.fit(data, config={**FAST, "tile_pixels": 7, "max_epochs": 40}, show_progress=False)
    assert model.cube_shape == (4, 5, 6)
    assert model.metrics["n_tiles"] == 5  # 7 pixels → tiles of 4 rows × 1 col
    x_test = data.features("test")
    (_, _, _, y_test), *_ = data.pixel_tiles("test", 4, 5)
    pred = model.predict_features(x_test)
    y_train_mean = np.mean([y.mean(axis=0) for *_, y in data.pixel_tiles("train", 4, 5)], axis=0)
    constant = _pixel_mse(np.broadcast_to(y_train_mean, y_test.shape), y_test)
    assert _pixel_mse(pred, y_test).mean() < 0.5 * constant.mean()
    white = model.predict(campaign.load_small("spectrometer_counts")[0], 0.5)
    assert white.shape == (4, 5, 6)
    assert white.dtype == np.float32


def test_tile_pixels_shrink_to_the_target_memory_on_large_campaigns() -> None:
    budget = 512 * 2**20
    assert bounded_tile_pixels(2048, 300, 24, budget) == 2048  # small campaign: the configured tile
    # paper scale: 2000 training samples × 3 replicas + 250 validation → 447 pixels fit, 16-pixel groups
    assert bounded_tile_pixels(2048, 6250, 24, budget) == 432
    assert budget >= 432 * 6250 * 24 * 8
    assert bounded_tile_pixels(2048, 10**8, 24, budget) == 16  # never below one lane group
    assert bounded_tile_pixels(7, 10**8, 24, budget) == 7  # nor above what was asked for


@needs_mlp
def test_memory_bounded_tiles_train_the_same_models_as_asking_for_that_tile(monkeypatch) -> None:
    data, _ = _power_law_data()
    config = {**FAST, "tile_pixels": 48, "max_epochs": 5}
    n_rows = data.n_samples("train") + data.n_samples("val")
    # a budget that fits 16 pixels: the fit runs in 16-pixel tiles, as if tile_pixels were 16
    # the module that defines the class (a test above re-imports mlp under another module object)
    module = sys.modules[MLPWhiteModel.__module__]
    monkeypatch.setattr(module, "TILE_TARGET_BYTES", 16 * n_rows * BANDS * 8 + 1)
    bounded = MLPWhiteModel.fit(data, config=config, show_progress=False)  # type: ignore[arg-type]
    monkeypatch.undo()
    asked = MLPWhiteModel.fit(data, config={**config, "tile_pixels": 16}, show_progress=False)  # type: ignore[arg-type]
    assert bounded.metrics["tile_pixels"] == asked.metrics["tile_pixels"] == 6 * 2
    assert bounded.metrics["n_tiles"] == asked.metrics["n_tiles"] == 4
    for a, b in zip(bounded.weights, asked.weights, strict=True):
        np.testing.assert_array_equal(a, b)
