"""The paper's per-pixel MLP white-reference model (Section IV-B, eqs. 12–14), trained in batches.

Every camera pixel ``(r, c)`` owns a network ``n_bands → 24 → 10 → 10 → n_bands`` with a ReLU after
every layer, trained with Adam on ``MSE + α·SAM`` (α = 0.1) for at most 1000 epochs and stopped early
when the validation loss has not improved by 1e-4 for 10 epochs (the best weights are kept). The
paper fits one scikit-learn ``MLPRegressor`` per pixel; here all pixels of a tile are trained together
as stacked arrays (:mod:`~hyperdrive.calibration.models.mlp_train`), which gives the same independent
per-pixel models at a fraction of the cost.

Dependencies: inference is plain NumPy (any install can apply a trained model); training on the CPU
needs the ``[mlp]`` extra (numba kernels), training with ``device="cuda"`` the ``[gpu]`` extra (torch).

Differences from scikit-learn, on purpose:

* early stopping is per pixel, on the validation subset (on the training loss when there is none);
* inputs are standardised with the training features' mean and standard deviation (stored with the
  model; the inputs are shared by all pixels, so this costs nothing per pixel);
* the output bias starts at each pixel's mean training target and the output weights at 0.1× their
  Glorot range, so no output band starts (or is pushed) into the dead zone of the output ReLU;
* no L2 penalty (scikit-learn's ``alpha=1e-4``), since the paper does not mention one.

Examples
--------
>>> model = MLPWhiteModel.fit(data, config={"seed": 0})   # doctest: +SKIP
>>> white = model.predict(spectrum, 0.5)                  # doctest: +SKIP
"""

from __future__ import annotations

import itertools
import math
import os
import time
from typing import TYPE_CHECKING, Any, ClassVar, Self

import numpy as np
from numpy.typing import NDArray

from hyperdrive._extras import import_extra, require_extra
from hyperdrive._util import progress
from hyperdrive.calibration.models import mlp_numpy, mlp_train
from hyperdrive.calibration.models.base import Preprocessing, WhiteModel
from hyperdrive.errors import ConfigurationError, InputError

if TYPE_CHECKING:
    from hyperdrive.calibration.training import TrainingData

__all__ = ["DEFAULT_CONFIG", "MLPWhiteModel", "require_cuda", "resolve_config"]

#: training options read by :meth:`MLPWhiteModel.fit` and their defaults
DEFAULT_CONFIG: dict[str, Any] = {
    "hidden": (24, 10, 10),
    "alpha_sam": 0.1,
    "lr": 1e-3,
    "max_epochs": 1000,
    "patience": 10,
    "min_delta": 1e-4,
    # scikit-learn's default mini-batch, min(200, n_samples) — what the paper's models used
    "batch_size": 200,
    # pixels trained together (at most: fewer when the targets would exceed TILE_TARGET_BYTES)
    "tile_pixels": 2048,
    "device": "cpu",
    "seed": 0,
    # chunks trained concurrently on the CPU, one thread each (None: one per CPU core this process may use)
    "num_threads": None,
}

#: below this many weights × samples, inference runs on one thread: splitting small products across
#: threads costs more than it saves
_SINGLE_THREAD_WORK = 4_000_000
#: row height of the campaign store's chunks (``CampaignWriter`` writes 64 × 128 pixel chunks)
STORE_TILE_ROWS = 64
#: pixels per inference work item
_PREDICT_CHUNK_PIXELS = 2048
#: pixels per task of the one-sample path (pixel-last layers: longer rows stream better) [pixels]
_PREDICT_ONE_CHUNK_PIXELS = 8192
#: a feature whose training standard deviation is below this is only centred, not scaled
_MIN_SCALE = 1e-8
#: memory for one tile's training and validation targets [bytes]: a tile holds every sample of its
#: pixels, so on a large campaign the tile gets fewer pixels and training memory stays flat
TILE_TARGET_BYTES = 512 * 2**20
#: bytes a tile holds per target value while it trains: the float32 tile and the engine's float32 copy
_BYTES_PER_TARGET = 8
#: fewest pixels of a memory-bounded tile (one SIMD group of the lanes engine)
_MIN_TILE_PIXELS = 16


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ConfigurationError(f"mlp option {name!r} must be an integer ≥ 1, got {value!r}")
    return int(value)


def _non_negative_float(name: str, value: Any, *, strictly: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"mlp option {name!r} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (strictly and v == 0):
        bound = "> 0" if strictly else "≥ 0"
        raise ConfigurationError(f"mlp option {name!r} must be finite and {bound}, got {value!r}")
    return v


def resolve_config(config: dict[str, Any] | None) -> dict[str, Any]:
    """Defaults filled in and every MLP option validated (other keys pass through unchanged).

    Raises
    ------
    ConfigurationError
        An option of the wrong type or range, or ``device="cuda"`` without a CUDA device.
    """
    cfg = {**DEFAULT_CONFIG, **(config or {})}
    hidden = cfg["hidden"]
    if isinstance(hidden, int | np.integer):
        hidden = (hidden,)
    if not isinstance(hidden, list | tuple) or not hidden:
        raise ConfigurationError(f"mlp option 'hidden' must be a non-empty list of layer widths, got {hidden!r}")
    cfg["hidden"] = [_positive_int("hidden", h) for h in hidden]
    cfg["alpha_sam"] = _non_negative_float("alpha_sam", cfg["alpha_sam"])
    cfg["lr"] = _non_negative_float("lr", cfg["lr"], strictly=True)
    cfg["min_delta"] = _non_negative_float("min_delta", cfg["min_delta"])
    for name in ("max_epochs", "patience", "batch_size", "tile_pixels"):
        cfg[name] = _positive_int(name, cfg[name])
    if cfg["num_threads"] is not None:
        cfg["num_threads"] = _positive_int("num_threads", cfg["num_threads"])
    seed = cfg["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigurationError(f"mlp option 'seed' must be an integer ≥ 0, got {seed!r}")
    cfg["seed"] = int(seed)
    from hyperdrive.calibration.models.registry import DEVICES

    device = cfg["device"]
    if device not in DEVICES:
        raise ConfigurationError(f"mlp option 'device' must be one of {', '.join(map(repr, DEVICES))}, got {device!r}")
    if device == "cuda":
        require_cuda()
    return cfg


def require_cuda() -> None:
    """Raise ConfigurationError unless torch sees a CUDA device (MissingExtraError without torch)."""
    torch = import_extra("torch", "gpu")
    if not torch.cuda.is_available():
        raise ConfigurationError(
            "device 'cuda' was requested but torch sees no CUDA device (CPU-only build or no GPU); "
            "use device='cpu' (--device cpu)"
        )


def _cpu_workers() -> int:
    """CPU cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def bounded_tile_pixels(tile_pixels: int, n_rows: int, bands: int, budget: int | None = None) -> int:
    """``tile_pixels``, or fewer so that a tile's targets of ``n_rows`` samples fit ``budget`` bytes
    (default :data:`TILE_TARGET_BYTES`).

    Never below :data:`_MIN_TILE_PIXELS` (unless asked for fewer); a multiple of it when bounded.
    """
    fit = (TILE_TARGET_BYTES if budget is None else budget) // max(1, n_rows * bands * _BYTES_PER_TARGET)
    if fit >= tile_pixels:
        return tile_pixels
    return min(tile_pixels, max(_MIN_TILE_PIXELS, fit // _MIN_TILE_PIXELS * _MIN_TILE_PIXELS))


def _tile_shape(rows: int, cols: int, tile_pixels: int) -> tuple[int, int]:
    """Tiles of up to ``STORE_TILE_ROWS`` rows, the campaign store's chunk height, so that a tile
    decodes few chunks it does not use; as many columns as ``tile_pixels`` allows."""
    tile_rows = min(rows, STORE_TILE_ROWS, tile_pixels)
    return tile_rows, max(1, min(cols, tile_pixels // tile_rows))


class MLPWhiteModel(WhiteModel):
    """Per-pixel MLP white-reference model (registry name ``"mlp"``).

    Parameters
    ----------
    preprocessing : Preprocessing
        Feature constants of the campaign the model was trained on.
    weights : list of (rows, cols, out_k, in_k) float32 arrays
        Per-pixel layer weights (``(out, in)`` as ``torch.nn.Linear``), layers ``n_bands → hidden… → n_bands``.
    biases : list of (rows, cols, out_k) float32 arrays
        Per-pixel layer biases.
    input_mean, input_scale : (n_bands,) float32 arrays
        Feature standardisation ``(x − mean) / scale`` applied before the first layer.
    config, metrics : dict, optional
        Training configuration and training metrics (JSON-able).
    """

    kind: ClassVar[str] = "mlp"
    options: ClassVar[frozenset[str]] = frozenset(DEFAULT_CONFIG) - {"device", "seed"}

    def __init__(
        self,
        preprocessing: Preprocessing,
        weights: list[NDArray[np.float32]],
        biases: list[NDArray[np.float32]],
        input_mean: NDArray[np.float32],
        input_scale: NDArray[np.float32],
        *,
        config: dict[str, Any] | None = None,
        metrics: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(preprocessing, config=config, metrics=metrics)
        rows, cols, bands = preprocessing.cube_shape
        if not weights or len(weights) != len(biases):
            raise InputError(f"need as many bias as weight arrays (≥ 1), got {len(weights)} and {len(biases)}")
        n_in = bands
        for k, (w, b) in enumerate(zip(weights, biases, strict=True)):
            if w.ndim != 4 or w.shape[:2] != (rows, cols) or w.shape[3] != n_in:
                raise InputError(f"weight_{k} must be ({rows}, {cols}, out, {n_in}), got {w.shape}")
            if b.shape != w.shape[:3]:
                raise InputError(f"bias_{k} must be {w.shape[:3]}, got {b.shape}")
            n_in = w.shape[2]
        if n_in != bands:
            raise InputError(f"the last layer must output {bands} bands, got {n_in}")
        for name, v in (("input_mean", input_mean), ("input_scale", input_scale)):
            if v.shape != (bands,):
                raise InputError(f"{name} must be ({bands},), got {v.shape}")
        if not np.all(input_scale > 0):
            raise InputError("input_scale must be > 0 everywhere")
        self.weights = [_float32(w) for w in weights]
        self.biases = [_float32(b) for b in biases]
        self.input_mean = _float32(input_mean)
        self.input_scale = _float32(input_scale)
        n_pix = rows * cols
        # zero-copy views in the stacked (n_pixels, out, in) layout of mlp_numpy
        self._tw = [w.reshape(n_pix, w.shape[2], w.shape[3]) for w in self.weights]
        self._tb = [b.reshape(n_pix, b.shape[2]) for b in self.biases]
        self._n_params = sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True))
        # layers 2… in the pixel-last layout, built on the first one-sample predict
        self._later: tuple[list[NDArray[np.float32]], list[NDArray[np.float32]]] | None = None

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """Widths ``(n_bands, h₁, …, n_bands)`` of every pixel's network."""
        return (self.weights[0].shape[3], *(w.shape[2] for w in self.weights))

    # -- inference ----------------------------------------------------------------------------------
    def predict_features(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """White references for ``n`` feature vectors, all pixels in batched matrix products.

        Parameters
        ----------
        x : (n, n_bands) array
            Features from :meth:`Preprocessing.features` [unitless].

        Returns
        -------
        (n, rows, cols, bands) ndarray of float32
            Normalised white counts including dark, at the base camera integration time (eq. 11) [unitless].

        Raises
        ------
        InputError
            Wrong shape, or NaN/inf features.
        """
        rows, cols, bands = self.cube_shape
        arr = np.asarray(x)
        if arr.ndim != 2 or arr.shape[1] != bands:
            raise InputError(f"features must have shape (n, {bands}), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise InputError("features contain NaN or inf; compute them with Preprocessing.features")
        xs = ((arr.astype(np.float32) - self.input_mean) / self.input_scale).astype(np.float32)
        # worker threads over pixel chunks: they never wait for each other, which on a loaded machine
        # is the difference between 0.1 s and 0.7 s
        workers = 1 if self._n_params * arr.shape[0] < _SINGLE_THREAD_WORK else _cpu_workers()
        if arr.shape[0] == 1:
            # one white reference (the robot's case): layers 2… in the pixel-last layout
            if self._later is None:
                self._later = mlp_numpy.pixel_last(self._tw, self._tb)
            out = mlp_numpy.predict_one(
                self._tw, self._tb, self._later, xs[0], chunk_pixels=_PREDICT_ONE_CHUNK_PIXELS, workers=workers
            )
        else:
            out = mlp_numpy.predict_chunked(self._tw, self._tb, xs, chunk_pixels=_PREDICT_CHUNK_PIXELS, workers=workers)
        return out.reshape(arr.shape[0], rows, cols, bands)

    # -- storage ------------------------------------------------------------------------------------
    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """``input_mean``, ``input_scale`` (n_bands,), ``weight_k`` (rows, cols, out, in), ``bias_k`` (rows, cols, out)."""
        arrays: dict[str, NDArray[Any]] = {"input_mean": self.input_mean, "input_scale": self.input_scale}
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"weight_{k}"] = w
            arrays[f"bias_{k}"] = b
        return arrays

    @classmethod
    def from_arrays(cls, preprocessing: Preprocessing, arrays: dict[str, NDArray[Any]], config: dict[str, Any]) -> Self:
        """Rebuild from :meth:`to_arrays` output; raises KeyError/ValueError on missing or inconsistent arrays."""
        n_layers = sum(1 for name in arrays if name.startswith("weight_"))
        if n_layers == 0:
            raise KeyError("weight_0")
        try:
            return cls(
                preprocessing,
                [np.asarray(arrays[f"weight_{k}"]) for k in range(n_layers)],
                [np.asarray(arrays[f"bias_{k}"]) for k in range(n_layers)],
                np.asarray(arrays["input_mean"]),
                np.asarray(arrays["input_scale"]),
                config=config,
            )
        except InputError as exc:
            raise ValueError(f"inconsistent mlp arrays: {exc}") from exc

    # -- training -----------------------------------------------------------------------------------
    @classmethod
    def fit(cls, data: TrainingData, *, config: dict[str, Any], show_progress: bool = True) -> Self:
        """Train one network per pixel, tile by tile (options: :data:`DEFAULT_CONFIG`).

        Parameters
        ----------
        data : TrainingData
            Streamed campaign data; ``"train"`` (augmented) is fitted, ``"val"`` drives early stopping.
        config : dict
            Options of :data:`DEFAULT_CONFIG` (missing ones take the defaults); stored with the model.
        show_progress : bool
            Show a progress bar over tiles on stderr.

        Raises
        ------
        ConfigurationError
            Invalid options, or ``device="cuda"`` without CUDA.
        InputError
            No training samples, or non-finite training data.
        MissingExtraError
            ``[mlp]`` (numba) is not installed for the CPU, or ``[gpu]`` (torch) for ``device="cuda"``.
        """
        cfg = resolve_config(config)
        device = cfg["device"]
        on_cpu = device == "cpu"
        require_extra("mlp" if on_cpu else "gpu")  # before any work
        rows, cols, bands = data.cube_shape
        x_train = data.features("train")
        if x_train.shape[0] == 0:
            raise InputError("the training subset is empty; use a larger campaign or another split")
        if not np.all(np.isfinite(x_train)):
            raise InputError("training features contain NaN or inf; check the campaign's spectrometer counts")
        mean = x_train.astype(np.float64).mean(axis=0)
        std = x_train.astype(np.float64).std(axis=0)
        scale = np.where(std > _MIN_SCALE, std, 1.0)
        has_val = data.n_samples("val") > 0

        def standardise(x: NDArray[np.float32]) -> Any:
            return _on_device(((x - mean) / scale).astype(np.float32), device)

        sizes = (bands, *cfg["hidden"], bands)
        weights = [np.empty((rows, cols, o, i), np.float32) for i, o in itertools.pairwise(sizes)]
        biases = [np.empty((rows, cols, o), np.float32) for o in sizes[1:]]
        epochs = np.empty((rows, cols), np.int64)
        best_loss = np.empty((rows, cols), np.float64)
        stopped = np.empty((rows, cols), np.bool_)
        n_rows = int(x_train.shape[0]) + data.n_samples("val")
        tile_pixels = bounded_tile_pixels(cfg["tile_pixels"], n_rows, bands)
        tile_rows, tile_cols = _tile_shape(rows, cols, tile_pixels)
        n_tiles = math.ceil(rows / tile_rows) * math.ceil(cols / tile_cols)
        # the numbers torch.Generator().manual_seed(seed) gave before torch became optional
        generator = mlp_numpy.TorchCompatibleGenerator(cfg["seed"])
        tiles = data.pixel_tiles("train", tile_rows, tile_cols)
        val_tiles = data.pixel_tiles("val", tile_rows, tile_cols) if has_val else None
        started = time.perf_counter()
        # pixel groups are far too small to split across threads (on a loaded machine that costs up
        # to 10×): kernels run single-threaded and `num_threads` groups train concurrently
        workers = cfg["num_threads"] or _cpu_workers()
        for rs, cs, x, y in progress(tiles, total=n_tiles, description="mlp tiles", enabled=show_progress):
            xv = yv = None
            if val_tiles is not None:
                vrs, vcs, xv_np, yv_np = next(val_tiles)
                assert (vrs, vcs) == (rs, cs), "train and validation tiles out of step"
                xv, yv = standardise(xv_np), _pixels_first(yv_np, device)
                del yv_np
            if not np.all(np.isfinite(y)):
                raise InputError(
                    f"training targets of pixels rows {rs.start}:{rs.stop}, cols {cs.start}:{cs.stop} contain "
                    "NaN or inf; check the campaign's camera counts"
                )
            y_t = _pixels_first(y, device)
            del y  # the view keeps the tile; dropped with it after training
            fit = mlp_train.train_tile(
                standardise(x),
                y_t,
                xv,
                yv,
                hidden=tuple(cfg["hidden"]),
                alpha=cfg["alpha_sam"],
                lr=cfg["lr"],
                max_epochs=cfg["max_epochs"],
                patience=cfg["patience"],
                min_delta=cfg["min_delta"],
                batch_size=cfg["batch_size"],
                generator=generator,
                workers=workers if on_cpu else 1,
            )
            del y_t, xv, yv  # before the next tile is read
            tr, tc = rs.stop - rs.start, cs.stop - cs.start
            for full, part in zip((*weights, *biases), (*fit.weights, *fit.biases), strict=True):
                full[rs, cs] = part.reshape(tr, tc, *part.shape[1:])
            epochs[rs, cs] = fit.epochs.reshape(tr, tc)
            best_loss[rs, cs] = fit.best_loss.reshape(tr, tc)
            stopped[rs, cs] = fit.stopped_early.reshape(tr, tc)
        metrics = {
            "fit_seconds": time.perf_counter() - started,
            "n_tiles": n_tiles,
            "tile_pixels": tile_rows * tile_cols,
            "n_train_rows": int(x_train.shape[0]),
            "epochs_mean": float(epochs.mean()),
            "epochs_min": int(epochs.min()),
            "epochs_max": int(epochs.max()),
            "stopped_early_fraction": float(stopped.mean()),
            "best_loss_mean": float(best_loss.mean()),
            "monitored_loss": "val" if has_val else "train",
        }
        return cls(
            data.preprocessing,
            weights,
            biases,
            mean.astype(np.float32),
            scale.astype(np.float32),
            config=cfg,
            metrics=metrics,
        )


def _float32(a: NDArray[Any]) -> NDArray[np.float32]:
    """C-contiguous, writable float32."""
    out = np.ascontiguousarray(a, dtype=np.float32)
    return out if out.flags.writeable else out.copy()


def _on_device(a: NDArray[np.float32], device: str) -> Any:
    """``a`` itself on the CPU; a torch tensor on ``device`` otherwise (the torch engine's input)."""
    if device == "cpu":
        return a
    torch = import_extra("torch", "gpu")
    return torch.from_numpy(a).to(device)


def _pixels_first(y: NDArray[np.float32], device: str) -> Any:
    """(n, tr, tc, bands) targets → (tr·tc, bands, n), the layout of :mod:`mlp_train`.

    A strided view on the CPU (no copy of a tile that may hold gigabytes); ``train_tile`` copies one
    cache-sized chunk of pixels at a time.
    """
    n, tr, tc, bands = y.shape
    if device == "cpu":
        return y.reshape(n, tr * tc, bands).transpose(1, 2, 0)
    torch = import_extra("torch", "gpu")
    return torch.from_numpy(y.reshape(n, tr * tc, bands)).permute(1, 2, 0).to(device)
