"""The worker pool a kernel's callers run its chunks on (created on first use; one per owner).

The kernels release the GIL, so threads of one process overlap them: the registration engines'
row chunks (:mod:`hyperdrive.registration`) and the Otsu split's two halves
(:mod:`hyperdrive.terrain.segmentation`).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

__all__ = ["ChunkPool"]


class ChunkPool:
    """Run ``job(chunk)`` for every chunk: in the calling thread for one thread or one chunk, else on a
    lazily created :class:`~concurrent.futures.ThreadPoolExecutor` of ``threads`` workers (exceptions
    propagate). A child forked after the pool started gets a pool of its own: it inherits the
    executor without its threads, on which ``map`` would hang."""

    def __init__(self, threads: int, name: str = "hyperdrive-warp") -> None:
        self.threads = max(1, int(threads))
        self._name = name
        self._pool: ThreadPoolExecutor | None = None
        self._pid = os.getpid()
        self._lock = threading.Lock()

    def map(self, job: Callable[[Any], Any], chunks: Sequence[Any]) -> list[Any]:
        """``[job(chunk) for chunk in chunks]``, the chunks on the pool's threads (one: in this thread)."""
        if self.threads == 1 or len(chunks) == 1:
            return [job(chunk) for chunk in chunks]
        with self._lock:
            if self._pool is None or self._pid != os.getpid():
                self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix=self._name)
                self._pid = os.getpid()
            pool = self._pool
        return list(pool.map(job, chunks))

    def run(self, job: Callable[[Any], None], chunks: Sequence[Any], *, whole: Any = None) -> None:
        """``job`` over ``chunks``; with one thread or one chunk, ``job(whole)`` once when given."""
        if self.threads == 1 or len(chunks) == 1:
            job(whole if whole is not None else chunks[0])
            return
        self.map(job, chunks)
