"""The worker pool a warp engine runs its row chunks on (created on first use, one per engine)."""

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
    propagate)."""

    def __init__(self, threads: int) -> None:
        self.threads = max(1, int(threads))
        self._pool: ThreadPoolExecutor | None = None
        self._pid = os.getpid()
        self._lock = threading.Lock()

    def run(self, job: Callable[[Any], None], chunks: Sequence[Any], *, whole: Any = None) -> None:
        """``job`` over ``chunks``; with one thread or one chunk, ``job(whole)`` once when given."""
        if self.threads == 1 or len(chunks) == 1:
            job(whole if whole is not None else chunks[0])
            return
        with self._lock:
            if self._pool is None or self._pid != os.getpid():
                # a forked child inherits the executor without its threads: a new one, or map() would hang
                self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="hyperdrive-warp")
                self._pid = os.getpid()
        for _ in self._pool.map(job, chunks):
            pass
