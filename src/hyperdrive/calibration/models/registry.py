"""Registry of white-reference models: name → :class:`~hyperdrive.calibration.models.base.WhiteModel` subclass.

``mlp`` is resolved on first access; its inference is plain NumPy, its training needs the ``[mlp]``
extra (numba) or, on a GPU, ``[gpu]`` (torch); ``mlr``, ``lowrank`` and ``physical`` are plain NumPy.
Register another model with one line here (``"name": Class`` or, for a module with heavy imports,
``"name": "module:Class"``; see ``docs/how-to/add-white-model.md``). :func:`load_white_model` builds the
class registered under a file's ``kind``; the CLI's ``--method`` choices are this registry's names and its
``--device`` choices :data:`DEVICES`.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from pathlib import Path

from hyperdrive.calibration.models.base import WhiteModel
from hyperdrive.calibration.models.fileformat import build_model, read_model_file, save_white_model
from hyperdrive.calibration.models.lowrank import LowRankWhiteModel
from hyperdrive.calibration.models.mlr import MLRWhiteModel
from hyperdrive.calibration.models.physical import PhysicalWhiteModel
from hyperdrive.errors import ConfigurationError, MissingExtraError, ModelFileError

__all__ = ["DEVICES", "WHITE_MODELS", "UnknownModelError", "load_white_model", "upgrade_white_model"]

#: devices a white model trains and predicts on (``train_white_model(device=...)``, the CLI's ``--device``)
DEVICES = ("cpu", "cuda")


class UnknownModelError(ConfigurationError, KeyError):
    """No model is registered under that name (or its module cannot be imported)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class _WhiteModelRegistry(dict[str, type[WhiteModel]]):
    """A dict whose lazy entries (name → "module:Class") are imported on first access."""

    def __init__(self, eager: dict[str, type[WhiteModel]], lazy: dict[str, str]) -> None:
        super().__init__(eager)
        self._lazy = dict(lazy)

    def _resolve(self, key: str) -> type[WhiteModel]:
        module_name, _, attr = self._lazy[key].partition(":")
        try:
            module = importlib.import_module(module_name)
        except MissingExtraError:
            raise
        except ImportError as exc:
            raise UnknownModelError(f"white model {key!r} is not available ({type(exc).__name__}: {exc})") from None
        cls = getattr(module, attr, None)
        if cls is None:  # tolerate another class name: take the subclass registered under this kind
            found = [
                v
                for v in vars(module).values()
                if isinstance(v, type) and issubclass(v, WhiteModel) and getattr(v, "kind", None) == key
            ]
            if not found:
                raise UnknownModelError(f"white model {key!r}: {module_name} defines no WhiteModel with kind {key!r}")
            cls = found[0]
        super().__setitem__(key, cls)
        del self._lazy[key]
        return cls

    def __getitem__(self, key: str) -> type[WhiteModel]:
        if dict.__contains__(self, key):
            return dict.__getitem__(self, key)
        if key in self._lazy:
            return self._resolve(key)
        raise UnknownModelError(f"unknown white model {key!r}; choose one of {', '.join(self)}")

    def __contains__(self, key: object) -> bool:
        return dict.__contains__(self, key) or key in self._lazy

    def __iter__(self) -> Iterator[str]:
        yield from dict.__iter__(self)
        yield from list(self._lazy)

    def __len__(self) -> int:
        return dict.__len__(self) + len(self._lazy)

    def keys(self) -> list[str]:  # type: ignore[override]
        return list(self)

    def get(self, key: str, default: type[WhiteModel] | None = None) -> type[WhiteModel] | None:  # type: ignore[override]
        try:
            return self[key]
        except UnknownModelError:
            return default


#: name → model class ("physical" is ours: gain × response-weighted irradiance; "mlp" imported lazily from hyperdrive.calibration.models.mlp)
WHITE_MODELS: dict[str, type[WhiteModel]] = _WhiteModelRegistry(
    {"mlr": MLRWhiteModel, "lowrank": LowRankWhiteModel, "physical": PhysicalWhiteModel},
    {"mlp": "hyperdrive.calibration.models.mlp:MLPWhiteModel"},
)


def load_white_model(path: str | Path) -> WhiteModel:
    """Load a model written by :meth:`WhiteModel.save <hyperdrive.calibration.models.base.WhiteModel.save>`.

    Parameters
    ----------
    path : str or Path
        Model file (:mod:`~hyperdrive.calibration.models.fileformat`).

    Returns
    -------
    WhiteModel
        An instance of the class registered in :data:`WHITE_MODELS` under the file's ``kind``.

    Raises
    ------
    ModelFileError
        Missing, truncated or corrupt file; an npz that is not a hyperdrive model; an unsupported
        format version (format 1: run :func:`upgrade_white_model`); a checksum mismatch (any member,
        the metadata included, was modified after the file was written); an unknown model kind or
        inconsistent parameters. The message names the file and the fix.

    Examples
    --------
    >>> model = load_white_model("vnir_mlr.npz")  # doctest: +SKIP
    >>> white = model.predict(spectrum, 0.5)  # doctest: +SKIP
    """
    return _load(Path(path), upgrade=False)


def upgrade_white_model(path: str | Path, out: str | Path | None = None) -> Path:
    """Rewrite a format-1 model file in the current format, whose checksum covers its metadata.

    Format 1 checksummed the parameters but not the metadata (saturation counts, base integration
    times, ``mapping_index``, ...): check that the file comes from where you trained it before
    upgrading, because an edit of its metadata cannot be detected.

    Parameters
    ----------
    path : str or Path
        A format-1 (or current) model file.
    out : str or Path, optional
        Where to write the upgraded file (default: replace ``path``, atomically).

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ModelFileError
        As :func:`load_white_model`.
    """
    model = _load(Path(path), upgrade=True)
    return save_white_model(model, Path(path) if out is None else Path(out))


def _load(p: Path, *, upgrade: bool) -> WhiteModel:
    contents = read_model_file(p, upgrade=upgrade)
    try:
        cls = WHITE_MODELS[str(contents.kind)]
    except ConfigurationError as exc:
        raise ModelFileError(f"{p}: model kind {contents.kind!r} cannot be loaded ({exc})") from None
    model: WhiteModel = build_model(p, contents, cls)
    return model
