"""White-reference model files: one ``.npz`` archive, never a pickle.

Layout of the archive (all members plain ``.npy`` arrays, read with ``allow_pickle=False``):

``metadata``
    uint8 bytes of a UTF-8 JSON object: ``format`` (``"hyperdrive-white-model"``),
    ``format_version`` (:data:`FORMAT_VERSION`), ``kind`` (registry name), ``preprocessing``
    (camera and spectrometer names, band and spectrometer wavelengths [nm], mapping indices,
    saturation counts, base integration times [ms]), ``config`` (training configuration including the
    split and its test indices), ``metrics`` and ``arrays`` (member names).
``pre__camera_dark_norm``, ``pre__spectrometer_dark_norm``
    The normalized dark references of the preprocessing.
``param__<name>``
    The model's own parameters (:meth:`WhiteModel.to_arrays`).
``checksum``
    uint8 bytes of the SHA-256 hex digest (:func:`array_checksum`) over every other member, the
    metadata bytes included, so that any edit or bit flip of anything that decides results (saturation
    counts, base integration times, ``mapping_index``, parameters, ...) is caught at load time.

Format 1 (hyperdrive 0.1 before this layout) kept its checksum inside the metadata and covered the
arrays only; such files are refused with a message naming :func:`~hyperdrive.calibration.models.registry.upgrade_white_model`.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path
from typing import Any, ClassVar, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from hyperdrive._util import atomic_path
from hyperdrive.calibration.preprocessing import Preprocessing
from hyperdrive.errors import ModelFileError
from hyperdrive.io._guard import READ_ERRORS, load_npz_member

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "ModelFile",
    "array_checksum",
    "build_model",
    "read_model_file",
    "save_white_model",
]

FORMAT = "hyperdrive-white-model"
FORMAT_VERSION = 2
_V1 = 1
#: most bytes a model file's members may declare uncompressed (a full-sensor per-pixel MLP is ≈ 100 MiB) [bytes]
MAX_MODEL_BYTES = 1 << 30
#: what reading a damaged zip, entry or metadata JSON raises (wrapped as ModelFileError)
_LOAD_ERRORS: tuple[type[BaseException], ...] = (*READ_ERRORS, KeyError, UnicodeDecodeError)
_META = "metadata"
_SUM = "checksum"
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


class _Model(Protocol):
    """What :func:`save_white_model` reads of a :class:`~hyperdrive.calibration.models.base.WhiteModel`."""

    kind: ClassVar[str]
    preprocessing: Preprocessing
    config: dict[str, Any]
    metrics: dict[str, Any]

    def to_arrays(self) -> dict[str, NDArray[Any]]: ...


class ModelFile(NamedTuple):
    """The checked contents of a model file: ``kind``, metadata, preprocessing and parameter arrays."""

    kind: Any
    meta: dict[str, Any]
    pre: dict[str, NDArray[Any]]
    params: dict[str, NDArray[Any]]


def save_white_model(model: _Model, path: str | Path) -> Path:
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
    }
    blob = np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    members: dict[str, Any] = {_META: blob, **arrays}
    members[_SUM] = np.frombuffer(array_checksum(members).encode("ascii"), dtype=np.uint8)
    target = Path(path)
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **members)
    return target


def _fail(path: Path, why: str) -> ModelFileError:
    return ModelFileError(f"{path}: {why}")


def read_model_file(p: Path, *, upgrade: bool = False) -> ModelFile:
    """Read and check a model file (format, version, checksum, member list); the model is not built.

    ``upgrade`` accepts format 1 (:func:`~hyperdrive.calibration.models.registry.upgrade_white_model`).

    Raises
    ------
    ModelFileError
        As :func:`~hyperdrive.calibration.models.registry.load_white_model`.
    """
    if not p.is_file():
        raise _fail(p, "no such model file; train one with 'hyperdrive train CAMPAIGN --method mlr --out MODEL'")
    if not zipfile.is_zipfile(p):
        raise _fail(p, "not a hyperdrive model file (not an npz archive)")
    try:
        with zipfile.ZipFile(p) as npz:
            members = [info.filename for info in npz.infolist()]
            foreign = [m for m in members if not m.endswith(".npy")]
            if foreign:
                raise _fail(p, f"not a hyperdrive model file (member {foreign[0]!r} is not an array)")
            names = [m.removesuffix(".npy") for m in members]
            if _META not in names:
                raise _fail(p, f"not a hyperdrive model file (npz without '{_META}'; holds {names[:5]})")
            declared = sum(info.file_size for info in npz.infolist())
            if declared > MAX_MODEL_BYTES:  # checked before anything is inflated (a zip bomb)
                raise _fail(
                    p,
                    f"members declare {declared} bytes uncompressed, more than a model file may hold "
                    f"({MAX_MODEL_BYTES}); the file is corrupt or not a model",
                )

            def member(name: str) -> NDArray[Any]:
                return load_npz_member(npz, name, str(p), ModelFileError, budget=MAX_MODEL_BYTES)

            blob = member(_META)
            meta = json.loads(bytes(blob).decode("utf-8"))
            if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                fmt = meta.get("format") if isinstance(meta, dict) else None
                raise _fail(p, f"not a hyperdrive model file (format {fmt!r}, expected {FORMAT!r})")
            version = meta.get("format_version")
            if version == _V1 and not upgrade:
                raise _fail(
                    p,
                    "written by an older hyperdrive (model format 1, whose checksum does not cover the metadata); "
                    "retrain the model, or resave it with "
                    "hyperdrive.calibration.models.upgrade_white_model(path) if you trust the file",
                )
            if version not in (FORMAT_VERSION, _V1):
                raise _fail(
                    p,
                    f"model format version {version!r} is not supported (this hyperdrive reads {FORMAT_VERSION}); "
                    "retrain the model or use a matching hyperdrive version",
                )
            stored = bytes(member(_SUM)).decode("ascii") if _SUM in names and version == FORMAT_VERSION else None
            arrays = {name: member(name) for name in names if name not in (_META, _SUM)}
    except ModelFileError:
        raise
    except _LOAD_ERRORS as exc:  # a damaged zip, entry or JSON
        raise _fail(p, f"corrupt or truncated model file ({type(exc).__name__}: {exc})") from None
    if version == FORMAT_VERSION:
        if stored is None:
            raise _fail(p, f"no '{_SUM}' member: the file is damaged; re-copy it from its source or retrain the model")
        if array_checksum({_META: blob, **arrays}) != stored:
            raise _fail(
                p,
                "checksum mismatch: the file (its metadata or parameters) was modified or damaged after it was "
                "written; re-copy it from its source or retrain the model",
            )
    elif array_checksum(arrays) != meta.get("sha256"):
        raise _fail(p, "checksum mismatch: the parameters were modified or damaged; re-copy or retrain the model")
    if sorted(arrays) != meta.get("arrays"):
        raise _fail(p, f"arrays {sorted(arrays)} do not match the metadata list {meta.get('arrays')}")
    pre = {k[len(_PRE) :]: v for k, v in arrays.items() if k.startswith(_PRE)}
    params = {k[len(_PARAM) :]: v for k, v in arrays.items() if k.startswith(_PARAM)}
    return ModelFile(meta.get("kind"), meta, pre, params)


def build_model(p: Path, contents: ModelFile, cls: Any) -> Any:
    """An instance of ``cls`` (the class registered under ``contents.kind``) from a checked file's contents."""
    meta = contents.meta
    try:
        preprocessing = Preprocessing.from_metadata(meta["preprocessing"], contents.pre)
        model = cls.from_arrays(preprocessing, contents.params, dict(meta.get("config") or {}))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise _fail(p, f"inconsistent model contents ({type(exc).__name__}: {exc})") from None
    metrics = meta.get("metrics") or {}
    if not isinstance(metrics, dict):
        raise _fail(p, f"inconsistent model contents (metrics is a {type(metrics).__name__}, not an object)")
    model.metrics = dict(metrics)
    return model
