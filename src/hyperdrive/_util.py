"""Small shared helpers: progress display, atomic file writes and their temporary files.

Temporary files and folders beside an output are named ``.<name>.<host>-<pid>.<random>.hdtmp[<suffix>]``
(:func:`temp_prefix`, :data:`TEMP_MARK`), so that a rerun recognises what an interrupted (even
SIGKILLed) process left behind and removes it (:func:`remove_stale_temps`). The host name keeps a
rerun from removing what a live process on another machine (or container) sharing the folder is
writing: only this host's temporaries whose process is gone are stale. Every writer of
temporaries (:func:`atomic_path`, the staging folders of ``--bag-out``, ENVI and
``calibrate-distributed``) first sweeps its folder of dead processes' leftovers, once per process
and folder (:func:`sweep_stale_temps`), so any command's rerun cleans up after a killed run.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import socket
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TypeVar

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from hyperdrive.errors import DiskFullError

T = TypeVar("T")

__all__ = [
    "TEMP_MARK",
    "atomic_path",
    "host_tag",
    "naming_disk_full",
    "progress",
    "remove_stale_temps",
    "sweep_stale_temps",
    "temp_prefix",
]

#: marks the temporary files and folders hyperdrive writes beside its outputs
TEMP_MARK = ".hdtmp"
_TEMP_RE = re.compile(
    r"^\..+\.(?:(?P<host>[A-Za-z0-9-]+)-)?(?P<pid>\d+)\.[A-Za-z0-9_]+" + re.escape(TEMP_MARK) + r"(\.[^/]*)?$"
)
_DISK_FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


def progress(
    items: Iterable[T], *, total: int | None = None, description: str = "", enabled: bool = True
) -> Iterator[T]:
    """Iterate over ``items`` with a rich progress bar on stderr.

    The bar is drawn only when ``enabled`` and stderr is a terminal (and the environment variable
    ``HYPERDRIVE_NO_PROGRESS`` is unset), so logs, CI and piped output stay clean; it never writes
    to stdout, which carries the commands' results.
    """
    console = Console(stderr=True)
    show = enabled and not os.environ.get("HYPERDRIVE_NO_PROGRESS") and console.is_terminal
    if not show:
        yield from items
        return
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, transient=True, console=console) as bar:
        if total is None and hasattr(items, "__len__"):
            total = len(items)  # type: ignore[arg-type]
        task = bar.add_task(description, total=total)
        for item in items:
            yield item
            bar.advance(task)
            del item  # not held while the next item is made (a training tile can be large)


def host_tag() -> str:
    """This machine's name as it goes into temporary names (letters, digits and ``-`` only)."""
    name = re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname().split(".")[0]).strip("-")
    return name or "host"


def temp_prefix(name: str) -> str:
    """Prefix of this process's temporary file or folder for output ``name`` (suffix :data:`TEMP_MARK`)."""
    return f".{name}.{host_tag()}-{os.getpid()}."


def _umask() -> int:
    try:  # Linux: read it without changing it (os.umask is process-wide, so setting it races threads)
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def pid_alive(pid: int) -> bool:
    """True when process ``pid`` runs (this one included); owners of stale temporaries are dead ones."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temps(folder: str | Path, *, recursive: bool = False) -> list[Path]:
    """Remove the temporary files and folders that killed hyperdrive processes left in ``folder``.

    Only names of the :func:`temp_prefix` + :data:`TEMP_MARK` pattern made on this host (or with no
    host, as older versions wrote them) whose process is gone are removed: another live process's
    temporaries (a parallel run) and other machines' stay.

    Parameters
    ----------
    folder : str or Path
        Output folder (absent: nothing to do).
    recursive : bool
        Also look in its subfolders.

    Returns
    -------
    list of Path
        What was removed.
    """
    root = Path(folder)
    if not root.is_dir():
        return []
    removed = []
    for path in sorted(root.rglob(f"*{TEMP_MARK}*") if recursive else root.glob(f"*{TEMP_MARK}*")):
        match = _TEMP_RE.match(path.name)
        if match is None or match["host"] not in (None, host_tag()) or pid_alive(int(match["pid"])):
            continue  # not ours, another machine's (its process may live), or a live process's
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
    return removed


_SWEPT: set[Path] = set()


def sweep_stale_temps(folder: str | Path) -> list[Path]:
    """:func:`remove_stale_temps` of ``folder`` the first time this process writes a temporary there.

    Called by every writer of temporaries before it creates one, so that the rerun of any command
    removes what a killed run of it left beside its outputs; later writes into the same folder cost
    nothing. Returns what was removed (empty after the first call for a folder).
    """
    root = Path(folder)
    try:
        key = root.resolve()
    except OSError:
        return []
    if key in _SWEPT:
        return []
    _SWEPT.add(key)
    try:
        return remove_stale_temps(root)
    except OSError:  # an unreadable folder: the write that follows reports it
        return []


def _disk_full(target: Path, exc: OSError) -> DiskFullError:
    return DiskFullError(
        f"{target}: {exc.strerror or 'no space left on the device'} while writing it; free space on that "
        "disk (or write to another folder) and rerun — outputs finished before it are kept"
    )


@contextlib.contextmanager
def naming_disk_full(target: str | Path) -> Iterator[None]:
    """Turn a full-disk ``OSError`` inside the block into :class:`DiskFullError` naming ``target``."""
    try:
        yield
    except OSError as exc:
        if exc.errno in _DISK_FULL and not isinstance(exc, DiskFullError):
            raise _disk_full(Path(target), exc) from exc
        raise


@contextlib.contextmanager
def atomic_path(target: str | Path, *, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    A crash or exception leaves ``target`` untouched (old content or absent) and removes the
    temporary file, so an interrupted run never leaves a half-written output; a temporary left by a
    killed process is recognisable by name (:func:`remove_stale_temps`). The written file gets the
    mode a plain ``open()`` would give it (0666 less the umask). A full disk raises
    :class:`~hyperdrive.errors.DiskFullError` naming ``target``.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_temps(target.parent)
    with naming_disk_full(target):
        fd, tmp = tempfile.mkstemp(
            prefix=temp_prefix(target.name), suffix=TEMP_MARK + (suffix or target.suffix), dir=target.parent
        )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        with naming_disk_full(target):
            yield tmp_path
        if tmp_path.exists():  # mkstemp makes it 0600; outputs are meant to be shared like any file
            os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
