"""Optional dependency groups ("extras") and the one place that imports them.

The core install (``pip install hyperdrive-hsi``) covers calibration with the ``mlr``, ``lowrank`` and
``physical`` white models, registration, the terrain maps and the streaming ``Calibrator``. Heavier
features need an extra; each is imported here, on first use, so that a missing one is a
:class:`~hyperdrive.errors.MissingExtraError` that names the extra to install, not a traceback.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from hyperdrive.errors import MissingExtraError

__all__ = ["DISTRIBUTION", "EXTRAS", "import_extra", "missing_modules", "require_extra"]

#: the name this package is installed under
DISTRIBUTION = "hyperdrive-hsi"

#: extra → (what it enables, top-level modules it must make importable)
EXTRAS: dict[str, tuple[str, tuple[str, ...]]] = {
    "mlp": ("the MLP white model on the CPU (fused numba kernels)", ("numba", "llvmlite")),
    "gpu": ("the torch engine of the MLP white model (training on a CUDA GPU)", ("torch",)),
    "dask": ("calibration on a Dask cluster (distributed)", ("distributed", "dask")),
    "sim": ("the simulator (solar spectra from pvlib)", ("pvlib",)),
    "report": ("figures and HTML reports (matplotlib)", ("matplotlib",)),
    "demo": ("`hyperdrive demo` (simulator, every white model, report)", ("numba", "llvmlite", "pvlib", "matplotlib")),
}


def _install_hint(extra: str) -> str:
    return f'pip install "{DISTRIBUTION}[{extra}]"'


def import_extra(module: str, extra: str) -> ModuleType:
    """Import ``module`` (a module of ``extra``), or raise MissingExtraError naming the extra.

    Raises
    ------
    MissingExtraError
        ``module`` (or a library it needs) cannot be imported.
    """
    if extra not in EXTRAS:
        raise KeyError(f"unknown extra {extra!r}; choose one of {', '.join(EXTRAS)}")
    try:
        return importlib.import_module(module)
    except MissingExtraError:
        raise
    except ImportError as exc:
        what = EXTRAS[extra][0]
        detail = "" if getattr(exc, "name", None) == module.partition(".")[0] else f" ({exc})"
        raise MissingExtraError(
            f"{what} needs the optional {module!r} package, which is not installed{detail}; "
            f"install the extra: {_install_hint(extra)}"
        ) from None


def missing_modules(extra: str) -> list[str]:
    """Modules of ``extra`` that cannot be imported here (empty when the extra is installed)."""
    missing = []
    for module in EXTRAS[extra][1]:
        try:
            importlib.import_module(module)
        except ImportError:
            missing.append(module)
    return missing


def require_extra(extra: str) -> None:
    """Raise MissingExtraError unless every module of ``extra`` imports."""
    for module in EXTRAS[extra][1]:
        import_extra(module, extra)
