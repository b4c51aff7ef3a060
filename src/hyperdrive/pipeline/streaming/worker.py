"""A bounded background worker that finishes captures (registration + maps) in submission order.

At most ``max_in_flight`` captures wait for the worker; :meth:`ResultWorker.submit` blocks the
caller beyond that (backpressure instead of an unbounded queue) and hands out finished results
while it waits. OpenCV and NumPy release the GIL, so the worker's registration overlaps the
caller's pairing and reflectance of the next frames on a second core. An exception in the worker
is raised in the caller at its next call.
"""

from __future__ import annotations

import queue
import threading
from collections import deque
from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

__all__ = ["ResultWorker"]

J = TypeVar("J")
R = TypeVar("R")


class ResultWorker(Generic[J, R]):
    """Run ``fn(job)`` on one daemon thread, started on the first job.

    Parameters
    ----------
    fn : callable
        Job → result.
    max_in_flight : int
        Jobs waiting for the worker at most [jobs].
    """

    def __init__(self, fn: Callable[[J], R], *, max_in_flight: int = 2) -> None:
        self._fn = fn
        self._jobs: queue.Queue[tuple[J] | None] = queue.Queue(maxsize=max(1, int(max_in_flight)))
        self._done: deque[R] = deque()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def submit(self, job: J) -> Iterator[R]:
        """Queue ``job`` (waiting while the queue is full) and yield the results finished so far."""
        self.raise_error()
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="hyperdrive-calibrator", daemon=True)
            self._thread.start()
        while True:
            try:
                self._jobs.put((job,), timeout=0.05)
                break
            except queue.Full:
                self.raise_error()
                yield from self.drain()
        yield from self.drain()

    def drain(self) -> Iterator[R]:
        """Yield the finished results, oldest first (non-blocking)."""
        while self._done:
            yield self._done.popleft()

    def join(self) -> None:
        """Wait until every submitted job is finished, then raise a worker error if one occurred."""
        if self._thread is not None:
            self._jobs.join()
        self.raise_error()

    def raise_error(self) -> None:
        """Raise (once) the exception a job raised in the worker."""
        if self._error is not None:
            exc, self._error = self._error, None
            raise exc

    def close(self) -> None:
        """Finish the queued jobs and stop the thread; idempotent."""
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join()
            self._thread = None

    def _run(self) -> None:
        while True:
            item = self._jobs.get()
            try:
                if item is None:
                    return
                if self._error is None:  # after an error the remaining jobs are skipped
                    self._done.append(self._fn(item[0]))
            except BaseException as exc:  # handed to the caller's next call
                self._error = exc
            finally:
                self._jobs.task_done()
