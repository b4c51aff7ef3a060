"""Run fuzz inputs in a reused worker process, each under a time limit and a memory bound.

One worker is forked (from a parent that imported everything) per batch of inputs and serves them
one after the other over a pipe, instead of one fork per input: a fork of the warmed interpreter
costs ≈ 50 ms and the child's first calls re-import and re-cache what the parent did not, which was
most of the harness's time for the fast readers. Each input still gets

- a time limit: the parent waits ``timeout_s`` for the answer, then SIGKILLs the worker (a hang)
  and forks a new one for the next input;
- an address-space cap (``RLIMIT_AS`` = the worker's current size + :data:`ADDRESS_HEADROOM`, set
  before every input), so a blow-up fails fast with ``MemoryError`` instead of swapping;
- a measured peak, compared with the reader's bound for the input's size: ``"rss"`` (default) resets
  the kernel's resident high-water mark before the input (``/proc/self/clear_refs``) and counts
  what the input added to it (every allocation that was touched: Python, NumPy, C libraries);
  ``"tracemalloc"`` counts Python and NumPy allocations, touched or not (several times slower).

A worker also serves at most ``recycle`` inputs, then a fresh one is forked, so state an input
leaves behind (caches, leaked descriptors) cannot pile up; descriptors still open after an input
are reported in the outcome's ``detail`` of accepted and refused inputs as ``fd+N``.
"""

from __future__ import annotations

import contextlib
import gc
import json
import os
import resource
import select
import signal
import sys
import time
import tracemalloc
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: hard address-space headroom of an input over the worker's current size, so a blow-up fails fast [bytes]
ADDRESS_HEADROOM = 3 << 30
MEMORY_MODES = ("rss", "tracemalloc")


@dataclass
class Outcome:
    """What one input did: ``status`` is accepted, refused, undocumented, hang, memory or silent.

    ``silent``: the reader accepted a modified file and returned something else than for the
    pristine one (a modified model file or manifest that changes results without a word).
    """

    reader: str
    mutation: str
    status: str
    detail: str = ""
    peak_bytes: int = 0
    seconds: float = 0.0


def _status_kib(key: str) -> int:
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith(key):
                return int(line.split()[1]) * 1024
    return 0


def _reset_hwm() -> bool:
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def _fds() -> int:
    try:
        return len(os.listdir("/proc/self/fd"))
    except OSError:
        return 0


def _serve(reader: Any, requests: int, answers: int, memory: str, warm: Path | None) -> None:
    """The worker loop: one JSON line per input in, one JSON line per result out."""
    warnings.simplefilter("ignore")  # warnings are not findings; exceptions are
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    use_rss = memory == "rss" and _reset_hwm()
    pristine, seed_error = None, ""
    if warm is not None:  # lazy imports and caches of the normal path, not charged to the first input
        try:
            result = reader.read(warm)
            if reader.fingerprint is not None:
                pristine = reader.fingerprint(warm, result)
        except BaseException as exc:
            seed_error = f"the pristine seed fails: {type(exc).__name__}: {exc}"
    if not use_rss:
        tracemalloc.start()
    inbox = os.fdopen(requests, "r", encoding="utf-8")
    for served, line in enumerate(inbox):
        job = json.loads(line)
        if served % 64 == 63:
            gc.collect()
        cap = _status_kib("VmSize:") + ADDRESS_HEADROOM
        if hard == resource.RLIM_INFINITY or cap < hard:
            resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
        fds = _fds()
        if use_rss:
            _reset_hwm()
            base = _status_kib("VmRSS:")
        else:
            tracemalloc.reset_peak()
            base = tracemalloc.get_traced_memory()[0]
        status, detail = "accepted", ""
        path = Path(job["path"])
        try:
            if seed_error:
                raise RuntimeError(seed_error)
            result = reader.read(path)
            if pristine is not None:
                got = reader.fingerprint(path, result)
                if got != pristine:
                    status, detail = "silent", f"accepted with a different result: {got[:300]} != {pristine[:300]}"
        except reader.documented as exc:
            status, detail = "refused", f"{type(exc).__name__}: {exc}"
        except MemoryError as exc:
            status, detail = "memory", f"MemoryError: {exc}"
        except BaseException as exc:  # every other exception is the finding
            status, detail = "undocumented", f"{type(exc).__module__}.{type(exc).__name__}: {exc}"
        peak = (_status_kib("VmHWM:") if use_rss else tracemalloc.get_traced_memory()[1]) - base
        if status != "memory" and peak > job["bound"]:
            status, detail = "memory", f"peak {peak} bytes > bound {job['bound']} ({detail[:500]})"
        leaked = _fds() - fds
        if leaked > 0 and status in {"accepted", "refused"}:
            detail = f"fd+{leaked} {detail}"
        os.write(answers, (json.dumps([status, detail[:2000], max(peak, 0)]) + "\n").encode())


class Worker:
    """A forked process that runs ``reader`` on one input after the other (see the module docstring)."""

    def __init__(self, reader: Any, *, memory: str = "rss", warm: Path | None = None) -> None:
        if memory not in MEMORY_MODES:
            raise ValueError(f"memory must be one of {MEMORY_MODES}, got {memory!r}")
        req_r, self._req = os.pipe()
        self._ans, ans_w = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        self.pid = os.fork()
        if self.pid == 0:  # pragma: no cover - the worker
            os.close(self._req)
            os.close(self._ans)
            code = 0
            try:
                _serve(reader, req_r, ans_w, memory, warm)
            except BaseException:
                code = 1
            finally:
                os._exit(code)
        os.close(req_r)
        os.close(ans_w)
        self.served = 0
        self._buffer = b""

    def run(self, path: Path, bound: int, timeout_s: float) -> tuple[str, str, int] | None:
        """Result of one input; None when the worker hung or died (it is then closed)."""
        self.served += 1
        try:
            os.write(self._req, (json.dumps({"path": str(path), "bound": bound}) + "\n").encode())
        except BrokenPipeError:
            self.close()
            return None
        deadline = time.perf_counter() + timeout_s
        while b"\n" not in self._buffer:
            left = deadline - time.perf_counter()
            if left <= 0:
                self.close()
                return None
            ready, _, _ = select.select([self._ans], [], [], left)
            if not ready:
                continue
            chunk = os.read(self._ans, 1 << 16)
            if not chunk:  # died (killed by the kernel, or a crash in C)
                self.close()
                return None
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        status, detail, peak = json.loads(line)
        return status, detail, peak

    def close(self) -> int:
        """Stop the worker; returns its wait status."""
        if self.pid <= 0:
            return 0
        for fd in (self._req, self._ans):
            with contextlib.suppress(OSError):
                os.close(fd)
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, signal.SIGKILL)
        _, status = os.waitpid(self.pid, 0)
        self.pid = -1
        return status


class Pool:
    """Hands inputs to a :class:`Worker`, forking a new one after a hang, a death or ``recycle`` inputs."""

    def __init__(self, reader: Any, *, memory: str = "rss", warm: Path | None = None, recycle: int = 500) -> None:
        self.reader, self.memory, self.warm, self.recycle = reader, memory, warm, recycle
        self._worker: Worker | None = None
        self.forks = 0

    def run(self, path: Path, mutation: str, timeout_s: float, input_bytes: int) -> Outcome:
        if self._worker is None or self._worker.served >= self.recycle:
            self.close()
            self._worker = Worker(self.reader, memory=self.memory, warm=self.warm)
            self.forks += 1
        start = time.perf_counter()
        answer = self._worker.run(path, self.reader.memory_bound(input_bytes), timeout_s)
        seconds = time.perf_counter() - start
        name = self.reader.name
        if answer is None:
            wait_status = self._worker.close()
            self._worker = None
            if seconds >= timeout_s:
                return Outcome(name, mutation, "hang", f"no result after {timeout_s} s", seconds=seconds)
            return Outcome(name, mutation, "memory", f"worker died (wait status {wait_status})", seconds=seconds)
        status, detail, peak = answer
        return Outcome(name, mutation, status, detail, peak, seconds)

    def close(self) -> None:
        if self._worker is not None:
            self._worker.close()
            self._worker = None
