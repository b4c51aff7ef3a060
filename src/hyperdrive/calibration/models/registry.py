"""Registry of white-reference models: name → :class:`~hyperdrive.calibration.models.base.WhiteModel` subclass.

``mlp`` is resolved on first access; its inference is plain NumPy, its training needs the ``[mlp]``
extra (numba) or, on a GPU, ``[gpu]`` (torch); ``mlr``, ``lowrank`` and ``physical`` are plain NumPy. Register another model with ``WHITE_MODELS["name"] = cls``.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator

from hyperdrive.calibration.models.base import WhiteModel
from hyperdrive.calibration.models.lowrank import LowRankWhiteModel
from hyperdrive.calibration.models.mlr import MLRWhiteModel
from hyperdrive.calibration.models.physical import PhysicalWhiteModel
from hyperdrive.errors import ConfigurationError, MissingExtraError

__all__ = ["WHITE_MODELS", "UnknownModelError"]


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
