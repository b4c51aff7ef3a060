"""Where Dask work runs: a client for a scheduler, local processes or local threads (:func:`dask_client`),
and :func:`map_tasks` to run tasks on it or in this process."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from hyperdrive.errors import ConfigurationError, InputError

__all__ = ["dask_client", "map_tasks"]


@contextlib.contextmanager
def dask_client(
    *, workers: int | None = None, scheduler: str | None = None, threads: int | None = None
) -> Iterator[Any]:
    """A ``distributed.Client`` for ``scheduler`` or a fresh local cluster of processes or threads.

    Parameters
    ----------
    workers : int, optional
        Start ``LocalCluster(processes=True, n_workers=workers, threads_per_worker=1)`` [worker
        processes]; it is closed when the block ends. Each worker imports hyperdrive and loads the
        model itself: seconds to tens of seconds of start-up on a loaded machine.
    scheduler : str, optional
        Address of a running scheduler, e.g. ``"tcp://10.0.0.5:8786"`` (not closed on exit).
    threads : int, optional
        Start ``LocalCluster(processes=False, n_workers=1, threads_per_worker=threads)`` [worker
        threads] in this process; it is closed when the block ends. Starts in well under a second
        and shares this process's modules and loaded model; one machine only.

    Yields
    ------
    distributed.Client, or None when none is given (run in this process).
    """
    given = [
        name for name, v in (("workers", workers), ("threads", threads), ("scheduler", scheduler)) if v is not None
    ]
    if len(given) > 1:
        raise ConfigurationError(
            "give only one of workers=N (local processes), threads=N (local threads) or scheduler=ADDRESS, "
            f"not {' and '.join(given)}"
        )
    if not given:
        yield None
        return
    from hyperdrive._extras import require_extra

    require_extra("dask")
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ConfigurationError(
                f"cannot reach the Dask scheduler at {scheduler!r} ({exc}); start one with 'dask scheduler' "
                "or use --workers N for a local cluster"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers if workers is not None else threads
    assert n is not None
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InputError(f"{given[0]} must be an integer ≥ 1, got {n!r}")
    import dask

    # set before the workers spawn: OpenBLAS reads its thread count when the worker imports NumPy
    blas = {f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in _driver_blas_env().items()}
    with dask.config.set(blas if workers is not None else {}):
        cluster = LocalCluster(
            n_workers=n if workers is not None else 1,
            threads_per_worker=1 if workers is not None else n,
            processes=workers is not None,
            dashboard_address=":0",  # a free port: never collides with another cluster on 8787
            silence_logs=logging.CRITICAL,  # a failed task re-raises here; the workers' own report is noise
        )
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def _driver_blas_env() -> dict[str, str]:
    """BLAS thread counts of this process, for local worker processes (Dask's ``pre-spawn-environ``).

    Dask starts its workers with ``OPENBLAS_NUM_THREADS=1``; OpenBLAS partitions a matrix product
    by its thread count, and a few elements of the MLR white (≈ 1 in 10⁵ at full VNIR size) then
    differ by one ulp from this process's. Giving the workers this process's count keeps a local
    cluster's output identical to the single-process run. Empty when threadpoolctl is absent.
    """
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return {}
    counts = [int(i["num_threads"]) for i in threadpool_info() if i.get("user_api") == "blas"]
    if not counts:
        return {}
    n = str(max(counts))
    return {"OMP_NUM_THREADS": n, "OPENBLAS_NUM_THREADS": n, "MKL_NUM_THREADS": n}


def map_tasks(fn: Callable[..., Any], args: Sequence[tuple[Any, ...]], *, client: Any = None) -> list[Any]:
    """Run ``fn(*a)`` for every ``a`` in ``args`` on ``client`` (or here), results in input order."""
    if client is None:
        return [fn(*a) for a in args]
    futures = [client.submit(fn, *a, pure=False) for a in args]
    return list(client.gather(futures))
