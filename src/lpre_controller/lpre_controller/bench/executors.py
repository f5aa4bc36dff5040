"""Where the runs of a campaign execute: in this process, a local process pool, a Dask cluster.

An executor only has to map a picklable function over items and hand back
(index, result) pairs as they finish (`RunExecutor`); `SerialExecutor`,
`ProcessExecutor` (concurrent.futures, "spawn") and `DaskExecutor`
(distributed.Client on a scheduler address) are chosen by `ExecutorKind`
through `make_executor`, and `local_cluster` starts a Dask cluster on
loopback. Every worker process runs with one BLAS thread
(`single_thread_numerics`), so a run gives the same numbers wherever it runs.

Dask is imported when first needed.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from enum import StrEnum
from typing import Any, Protocol

from lpre_controller.errors import ControllerError

__all__ = [
    "RunExecutor",
    "ExecutorKind",
    "SerialExecutor",
    "ProcessExecutor",
    "DaskExecutor",
    "make_executor",
    "local_cluster",
    "single_thread_numerics",
    "single_thread_environment",
]

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
_SINGLE_THREAD: dict[str, bool] = {}


def single_thread_numerics() -> None:
    """One BLAS/OpenMP thread in this process from now on (idempotent).

    A threaded BLAS may sum in another order, and the MPC's active set can turn
    a last-bit difference into a 1e-13 one in the trajectory: runs would then
    depend on where they ran. The variables cover libraries loaded later
    (scipy's own OpenBLAS, loaded with scipy.linalg); threadpoolctl limits the
    ones already loaded (numpy's).
    """
    if _SINGLE_THREAD.get("done"):
        return
    for name in _THREAD_VARS:
        os.environ[name] = "1"
    import scipy.linalg  # noqa: F401 - load its BLAS now, so the limit below reaches it

    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is in requirements.lock
        pass
    else:
        threadpool_limits(1)
    _SINGLE_THREAD["done"] = True


def single_thread_environment(env: Mapping[str, str]) -> dict[str, str]:
    """`env` with one BLAS/OpenMP thread for the processes started with it: each
    variable `single_thread_numerics` sets, unless `env` sets it already."""
    out = dict(env)
    for name in _THREAD_VARS:
        out.setdefault(name, "1")
    return out


class RunExecutor(Protocol):
    """Maps a picklable function over items, yielding (index, result) as each ends."""

    name: str
    workers: int

    def map_unordered(self, fn: Callable[[Any], Any], items: Sequence[Any]
                      ) -> Iterator[tuple[int, Any]]: ...

    def close(self) -> None: ...


class _ContextMixin:
    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()  # type: ignore[attr-defined]


class SerialExecutor(_ContextMixin):
    """Everything in this process, in order (debugging, tiny campaigns)."""

    name = "serial"
    workers = 1

    def map_unordered(self, fn, items):
        for i, item in enumerate(items):
            yield i, fn(item)

    def close(self) -> None:
        pass


def _init_pool_worker() -> None:
    single_thread_numerics()


class ProcessExecutor(_ContextMixin):
    """A local pool of worker processes (concurrent.futures), started fresh ("spawn")."""

    name = "process"

    def __init__(self, workers: int | None = None) -> None:
        import concurrent.futures
        import multiprocessing

        self.workers = (os.cpu_count() or 1) if workers is None else int(workers)
        if self.workers < 1:
            raise ControllerError(f"workers must be >= 1, got {workers}")
        self._futures = concurrent.futures
        self._pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_pool_worker)

    def map_unordered(self, fn, items):
        pending = {self._pool.submit(fn, item): i for i, item in enumerate(items)}
        try:
            for fut in self._futures.as_completed(pending):
                yield pending[fut], fut.result()
        finally:
            for fut in pending:
                fut.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(_ContextMixin):
    """Tasks on a Dask distributed cluster: `distributed.Client(address)`.

    The workers must be able to import lpre_controller, lpre_plant and
    lpre_preproc (the same venv, or the packages pip-installed there).
    """

    name = "dask"

    def __init__(self, address: str, timeout_s: float = 30.0) -> None:
        try:
            import distributed
        except ImportError as err:
            raise ControllerError(f"a scheduler address needs dask[distributed]: {err}") from err
        self._distributed = distributed
        try:
            self.client = distributed.Client(address, timeout=f"{timeout_s}s",
                                             set_as_default=False)
        except OSError as err:
            raise ControllerError(f"cannot reach the Dask scheduler at {address!r}: "
                                  f"{err}") from err
        self.address = address
        self.workers = max(1, sum(w.get("nthreads", 1) for w in
                                  self.client.scheduler_info()["workers"].values()))

    def map_unordered(self, fn, items):
        futures = [self.client.submit(fn, item, pure=False) for item in items]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in self._distributed.as_completed(futures, loop=self.client.loop):
                yield index[fut.key], fut.result()
        finally:
            self.client.cancel(futures)

    def close(self) -> None:
        self.client.close()


class ExecutorKind(StrEnum):
    SERIAL = "serial"
    PROCESS = "process"
    DASK = "dask"


_EXECUTORS: Mapping[ExecutorKind, Callable[..., Any]] = {
    ExecutorKind.SERIAL: lambda workers, address, timeout_s: SerialExecutor(),
    ExecutorKind.PROCESS: lambda workers, address, timeout_s: ProcessExecutor(workers),
    ExecutorKind.DASK: lambda workers, address, timeout_s: DaskExecutor(_need(address),
                                                                        timeout_s),
}


def _need(address: str | None) -> str:
    if not address:
        raise ControllerError("the dask executor needs a scheduler address (tcp://host:port)")
    return address


def make_executor(kind: str | ExecutorKind, workers: int | None = None,
                  address: str | None = None, timeout_s: float = 30.0):
    """An executor by kind: serial, process (local pool of `workers`) or dask (the
    scheduler at `address`, waited for up to timeout_s)."""
    try:
        k = ExecutorKind(kind)
    except ValueError:
        known = ", ".join(e.value for e in ExecutorKind)
        raise ControllerError(f"unknown executor {kind!r}; expected one of {known}") from None
    return _EXECUTORS[k](workers=workers, address=address, timeout_s=timeout_s)


@contextlib.contextmanager
def local_cluster(n_workers: int | None) -> Iterator[str | None]:
    """A Dask LocalCluster of n_workers processes on loopback (its scheduler address);
    None, and no cluster, when n_workers is None."""
    if n_workers is None:
        yield None
        return
    import distributed

    with distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        yield cluster.scheduler_address
