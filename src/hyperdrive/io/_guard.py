"""Checks every reader runs before it believes a file: regular file, real size, declared sizes.

Hostile or damaged files declare sizes they do not hold (an ``.npy`` header of 10¹² elements, a
zip member that inflates to gigabytes, a FIFO that never ends). These helpers check the file type
(regular files only, symlinks followed) and compare every declared size with the bytes that are
really there, or with a stated bound, *before* anything is allocated or read.
"""

from __future__ import annotations

import lzma
import math
import os
import stat
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.lib import format as npy_format
from numpy.typing import NDArray

from hyperdrive.errors import HyperdriveError

__all__ = [
    "MAX_ARRAY_BYTES",
    "READ_ERRORS",
    "load_npy",
    "load_npz_member",
    "npy_header",
    "regular_file",
    "regular_tree",
]

#: low-level errors of reading a damaged file or zip entry (inflate, lzma, truncated header)
READ_ERRORS: tuple[type[BaseException], ...] = (
    OSError,
    EOFError,
    ValueError,
    TypeError,
    SyntaxError,
    NotImplementedError,
    RuntimeError,
    zipfile.BadZipFile,
    zlib.error,
    lzma.LZMAError,
    tokenize.TokenError,
    RecursionError,
    MemoryError,
)

#: largest array an ``.npz`` member may declare (uncompressed) unless the caller allows more [bytes]
MAX_ARRAY_BYTES = 1 << 30
#: largest ``.npy`` header accepted (NumPy writes ≤ 4 KiB for any sane shape) [bytes]
_MAX_HEADER_BYTES = 1 << 16


def regular_tree(root: Path, error: type[HyperdriveError], what: str) -> None:
    """Check that every entry under the folder ``root`` is a folder or a regular file (symlinks followed).

    A FIFO, socket, device or dangling/looping symlink anywhere in a store would block or fail
    deep inside a third-party reader; this walk finds it first (one ``stat`` per symlink).
    """
    stack = [root]
    while stack:
        folder = stack.pop()
        try:
            entries = list(os.scandir(folder))
        except OSError as exc:
            raise error(f"{folder}: cannot list {what} folder ({exc.strerror})") from None
        for entry in entries:
            try:
                if entry.is_dir(follow_symlinks=False):
                    stack.append(Path(entry.path))
                    continue
                ok = entry.is_file(follow_symlinks=True)
            except OSError:
                ok = False
            if not ok:
                regular_file(Path(entry.path), error, f"file of the {what}")


def regular_file(path: Path, error: type[HyperdriveError], what: str, *, max_bytes: int | None = None) -> int:
    """Size of ``path`` [bytes] after checking that it is a regular file (symlinks followed).

    Raises ``error`` for a missing path, a FIFO, socket, device or folder, or (with ``max_bytes``)
    a file larger than the stated bound; reading a FIFO or ``/dev/zero`` would block or never end.
    """
    try:
        st = os.stat(path)
    except OSError as exc:
        raise error(f"{path}: no such {what} ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "folder" if stat.S_ISDIR(st.st_mode) else "FIFO, socket or device"
        raise error(f"{path}: {what} is a {kind}, not a regular file; replace it with the real file")
    if max_bytes is not None and st.st_size > max_bytes:
        raise error(f"{path}: {what} is {st.st_size} bytes, more than the {max_bytes} bytes such a file can hold")
    return int(st.st_size)


def _open(path: Path, error: type[HyperdriveError]) -> IO[bytes]:
    try:
        return open(path, "rb")
    except OSError as exc:
        raise error(f"{path}: cannot open ({exc.strerror})") from None


def _read_header(
    fh: IO[bytes], where: str, error: type[HyperdriveError]
) -> tuple[tuple[int, ...], bool, np.dtype[Any]]:
    try:
        version = npy_format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = npy_format.read_array_header_1_0(fh, max_header_size=_MAX_HEADER_BYTES)
        elif version in {(2, 0), (3, 0)}:
            shape, fortran, dtype = npy_format.read_array_header_2_0(fh, max_header_size=_MAX_HEADER_BYTES)
        else:
            raise ValueError(f"unsupported .npy version {version}")
    except READ_ERRORS as exc:
        raise error(f"{where}: not a readable .npy array header ({exc}); the file is truncated or corrupt") from None
    if dtype.hasobject:
        raise error(f"{where}: array dtype {dtype} holds Python objects; hyperdrive never loads pickles")
    if dtype.itemsize == 0:
        raise error(f"{where}: array dtype {dtype} has no size; the header is corrupt")
    if any(int(s) < 0 for s in shape):
        raise error(f"{where}: array header declares a negative shape {shape}")
    return tuple(int(s) for s in shape), bool(fortran), dtype


def _declared_bytes(shape: tuple[int, ...], dtype: np.dtype[Any]) -> int:
    return math.prod(shape) * dtype.itemsize


def _read_body(
    fh: IO[bytes], shape: tuple[int, ...], fortran: bool, dtype: np.dtype[Any], where: str, error: type[HyperdriveError]
) -> NDArray[Any]:
    nbytes = _declared_bytes(shape, dtype)
    flat = np.empty(math.prod(shape), dtype=dtype)
    view = memoryview(flat.view(np.uint8)) if nbytes else memoryview(b"")  # type: ignore[arg-type]
    got = 0
    try:
        while got < nbytes:
            n = fh.readinto(view[got:])  # type: ignore[attr-defined]
            if not n:
                break
            got += n
    except READ_ERRORS as exc:
        raise error(f"{where}: cannot read array data at byte {got} ({exc}); the file is corrupt") from None
    if got != nbytes:
        raise error(f"{where}: array data ends after {got} of {nbytes} declared bytes; the file is truncated")
    return flat.reshape(shape[::-1]).T if fortran else flat.reshape(shape)


def npy_header(path: Path, error: type[HyperdriveError]) -> tuple[tuple[int, ...], bool, np.dtype[Any]]:
    """``(shape, fortran_order, dtype)`` of an ``.npy`` file, checked against the file's size.

    Reads only the header (≤ 64 KiB); raises ``error`` for a non-regular file, a bad header, an
    object dtype, or a declared shape × item size that is not the size of the data on disk.
    """
    size = regular_file(path, error, ".npy array")
    with _open(path, error) as fh:
        shape, fortran, dtype = _read_header(fh, str(path), error)
        _check_size(shape, dtype, fh.tell(), size, str(path), error)
    return shape, fortran, dtype


def _check_size(
    shape: tuple[int, ...], dtype: np.dtype[Any], offset: int, size: int, where: str, error: type[HyperdriveError]
) -> None:
    declared = _declared_bytes(shape, dtype)
    if offset + declared != size:
        raise error(
            f"{where}: header declares shape {shape} of {dtype} = {declared} bytes after a {offset}-byte header, "
            f"but the file is {size} bytes; the file is truncated or its header was edited"
        )


def load_npy(path: Path, error: type[HyperdriveError], *, expected_size: int | None = None) -> NDArray[Any]:
    """Read an ``.npy`` file whose header must match the file's real size (no pickles).

    Memory: at most the file's size, plus a header of ≤ 64 KiB; nothing is allocated before the
    declared shape × item size has been compared with the bytes on disk.

    Parameters
    ----------
    path : Path
    error : FileFormatError subclass
        Raised (naming the file) for every problem.
    expected_size : int, optional
        Element count the caller expects; a header declaring another count is refused before reading.
    """
    size = regular_file(path, error, ".npy array")
    with _open(path, error) as fh:
        shape, fortran, dtype = _read_header(fh, str(path), error)
        _check_size(shape, dtype, fh.tell(), size, str(path), error)
        if expected_size is not None and math.prod(shape) != expected_size:
            raise error(f"{path}: array has shape {shape} ({math.prod(shape)} values), expected {expected_size} values")
        return _read_body(fh, shape, fortran, dtype, str(path), error)


def load_npz_member(
    archive: zipfile.ZipFile, name: str, where: str, error: type[HyperdriveError], *, budget: int
) -> NDArray[Any]:
    """Read ``<name>.npy`` from an open ``.npz`` archive, refusing more than ``budget`` bytes.

    The member's declared (uncompressed) size in the zip directory must equal its ``.npy`` header
    plus shape × item size, and must fit ``budget``: a zip bomb is refused before inflating.
    """
    try:
        info = archive.getinfo(name + ".npy")
    except KeyError:
        raise error(f"{where}: no entry {name!r}") from None
    if info.file_size > budget:
        raise error(
            f"{where}: entry {name!r} declares {info.file_size} bytes uncompressed, more than the {budget} bytes "
            "allowed; pass a larger max_bytes if the file is genuine"
        )
    try:
        fh = archive.open(info)
    except READ_ERRORS as exc:
        raise error(f"{where}: cannot open entry {name!r} ({exc})") from None
    with fh:
        shape, fortran, dtype = _read_header(fh, f"{where}: entry {name!r}", error)
        offset = fh.tell()
        declared = _declared_bytes(shape, dtype)
        if offset + declared != info.file_size:
            raise error(
                f"{where}: entry {name!r} declares shape {shape} of {dtype} ({declared} bytes) but its zip entry "
                f"holds {info.file_size - offset} bytes of data; the file is corrupt or edited"
            )
        return _read_body(fh, shape, fortran, dtype, f"{where}: entry {name!r}", error)
