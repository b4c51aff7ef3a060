"""White-reference model files: one ``.npz`` archive, never a pickle.

Layout of the archive (all members plain ``.npy`` arrays, read with ``allow_pickle=False``):

``metadata``
    uint8 bytes of a UTF-8 JSON object: ``format`` (``"hyperdrive-white-model"``),
    ``format_version`` (:data:`FORMAT_VERSION`), ``kind`` (registry name), ``preprocessing``
    (camera and spectrometer names, band and spectrometer wavelengths [nm], mapping indices,
    saturation counts, base integration times [ms]), ``config`` (training configuration including the
    split and its test indices), ``metrics``, ``arrays`` (member names) and ``sha256``.
``pre__camera_dark_norm``, ``pre__spectrometer_dark_norm``
    The normalized dark references of the preprocessing.
``param__<name>``
    The model's own parameters (:meth:`WhiteModel.to_arrays`).

``sha256`` is computed over the members in sorted name order, each contributing its name, dtype,
shape and C-order bytes, so any bit flip in the parameters is caught at load time.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import atomic_path
from hyperdrive.calibration.models.base import Preprocessing, WhiteModel
from hyperdrive.errors import ConfigurationError, ModelFileError

__all__ = ["FORMAT", "FORMAT_VERSION", "array_checksum", "load_white_model", "save_white_model"]

FORMAT = "hyperdrive-white-model"
FORMAT_VERSION = 1
_META = "metadata"
_PRE = "pre__"
_PARAM = "param__"


def array_checksum(arrays: dict[str, NDArray[Any]]) -> str:
    """SHA-256 hex digest over ``arrays`` (sorted names; name, dtype, shape and bytes of each)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(a.dtype.str.encode())
        h.update(repr(tuple(a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_white_model(model: WhiteModel, path: str | Path) -> Path:
    """Write ``model`` to ``path`` atomically (an interrupted save never leaves a partial file).

    Parameters
    ----------
    model : WhiteModel
        Any registered model.
    path : str or Path
        Target file (conventionally ``*.npz``; the name is kept as given).

    Returns
    -------
    Path
        ``path``.
    """
    arrays: dict[str, NDArray[Any]] = {}
    for name, a in model.preprocessing.to_arrays().items():
        arrays[_PRE + name] = np.asarray(a)
    for name, a in model.to_arrays().items():
        arrays[_PARAM + name] = np.asarray(a)
    from hyperdrive import __version__

    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": model.kind,
        "hyperdrive_version": __version__,
        "preprocessing": model.preprocessing.to_metadata(),
        "config": model.config,
        "metrics": model.metrics,
        "arrays": sorted(arrays),
        "sha256": array_checksum(arrays),
    }
    blob = np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    target = Path(path)
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        members: dict[str, Any] = {_META: blob, **arrays}
        np.savez(fh, **members)
    return target


def _fail(path: Path, why: str) -> ModelFileError:
    return ModelFileError(f"{path}: {why}")


def load_white_model(path: str | Path) -> WhiteModel:
    """Load a model written by :func:`save_white_model` (or :meth:`WhiteModel.save`).

    Parameters
    ----------
    path : str or Path
        Model file.

    Returns
    -------
    WhiteModel
        An instance of the class registered under the file's ``kind``.

    Raises
    ------
    ModelFileError
        Missing, truncated or corrupt file; an npz that is not a hyperdrive model; an unsupported
        format version; a checksum mismatch; an unknown model kind or inconsistent parameters.

    Examples
    --------
    >>> model = load_white_model("vnir_mlr.npz")  # doctest: +SKIP
    >>> white = model.predict(spectrum, 0.5)  # doctest: +SKIP
    """
    from hyperdrive.calibration.models.registry import WHITE_MODELS

    p = Path(path)
    if not p.is_file():
        raise _fail(p, "no such model file; train one with 'hyperdrive train CAMPAIGN --method mlr --out MODEL'")
    if not zipfile.is_zipfile(p):
        raise _fail(p, "not a hyperdrive model file (not an npz archive)")
    try:
        with np.load(p, allow_pickle=False) as npz:
            names = list(npz.files)
            if _META not in names:
                raise _fail(p, f"not a hyperdrive model file (npz without '{_META}'; holds {names[:5]})")
            meta = json.loads(bytes(npz[_META]).decode("utf-8"))
            if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                raise _fail(p, f"not a hyperdrive model file (format {meta.get('format')!r}, expected {FORMAT!r})")
            version = meta.get("format_version")
            if version != FORMAT_VERSION:
                raise _fail(
                    p,
                    f"model format version {version!r} is not supported (this hyperdrive reads {FORMAT_VERSION}); "
                    "retrain the model or use a matching hyperdrive version",
                )
            arrays = {name: npz[name] for name in names if name != _META}
    except ModelFileError:
        raise
    except (OSError, ValueError, EOFError, KeyError, UnicodeDecodeError, zipfile.BadZipFile) as exc:
        raise _fail(p, f"corrupt or truncated model file ({type(exc).__name__}: {exc})") from None
    if sorted(arrays) != meta.get("arrays"):
        raise _fail(p, f"arrays {sorted(arrays)} do not match the metadata list {meta.get('arrays')}")
    if array_checksum(arrays) != meta.get("sha256"):
        raise _fail(p, "checksum mismatch: the parameters were modified or damaged; re-copy or retrain the model")
    kind = meta.get("kind")
    try:
        cls = WHITE_MODELS[str(kind)]
    except ConfigurationError as exc:
        raise _fail(p, f"model kind {kind!r} cannot be loaded ({exc})") from None
    pre = {k[len(_PRE) :]: v for k, v in arrays.items() if k.startswith(_PRE)}
    params = {k[len(_PARAM) :]: v for k, v in arrays.items() if k.startswith(_PARAM)}
    try:
        preprocessing = Preprocessing.from_metadata(meta["preprocessing"], pre)
        model = cls.from_arrays(preprocessing, params, dict(meta.get("config") or {}))
    except (KeyError, TypeError, ValueError) as exc:
        raise _fail(p, f"inconsistent model contents ({type(exc).__name__}: {exc})") from None
    model.metrics = dict(meta.get("metrics") or {})
    return model
