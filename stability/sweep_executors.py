"""Where the chunks of a sweep run: this process, local worker processes, or a Dask cluster.

Used by :func:`stability.sweep.run_sweep`. Each executor is a context manager whose ``run``
takes an iterator of chunks (arrays of point indices) and yields ``(indices, values)`` as chunks
finish, in any order; at most a few chunks per worker are in flight, so memory stays bounded
and an interruption loses little. Workers receive the task and grid once, pickled with
``cloudpickle`` (the process pool's initializer; ``Client.scatter`` on Dask), and keep them,
with their caches, for every later chunk.

Every chunk is evaluated with one BLAS thread (``threadpoolctl``): multithreaded LAPACK
changes the last bits of eigenvalues with the thread count, and one thread makes every executor
agree bit for bit. Worker processes also get one numba/OpenMP thread each: the parallelism is
across chunks.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import itertools
import multiprocessing
import os
import threading
from typing import TYPE_CHECKING, Any, Iterator

import numpy as np

if TYPE_CHECKING:
    from .sweep import Grid, SweepTask

__all__ = ["Serial", "Processes", "Dask", "evaluate_chunk"]

_LOADED: dict[str, tuple] = {}
_POOL_TASK: list[tuple[str, bytes]] = []


def _load(key: str, blob: bytes) -> tuple:
    hit = _LOADED.get(key)
    if hit is None:
        import cloudpickle

        if len(_LOADED) >= 8:
            _LOADED.clear()
        hit = _LOADED[key] = cloudpickle.loads(blob)
    return hit


def evaluate_chunk(task: "SweepTask", grid: "Grid", indices: np.ndarray) -> dict[str, np.ndarray]:
    """``task.evaluate`` with one BLAS thread, its output checked against the task's variables."""
    from threadpoolctl import threadpool_limits

    # One BLAS thread everywhere: multithreaded LAPACK changes the last bits of eigenvalues
    # (so of growth rates) with the thread count; with one thread every executor agrees.
    with threadpool_limits(limits=1, user_api="blas"):
        values = task.evaluate(grid, indices)
    for var in task.variables(grid):
        arr = values.get(var.name)
        if arr is None or len(arr) != len(indices):
            raise RuntimeError(f"{type(task).__name__}.evaluate returned no {len(indices)} values "
                               f"of {var.name!r}")
    return {k: np.asarray(v) for k, v in values.items()}


def _worker_setup() -> None:
    # The parallelism is across chunks: one numba thread per worker avoids oversubscription.
    try:
        import numba

        numba.set_num_threads(1)
    except Exception:
        pass


def _pool_init(key: str, blob: bytes) -> None:
    _POOL_TASK[:] = [(key, blob)]
    _worker_setup()


def _pool_chunk(indices: np.ndarray) -> dict[str, np.ndarray]:
    key, blob = _POOL_TASK[0]
    task, grid = _load(key, blob)
    return evaluate_chunk(task, grid, indices)


def _dask_chunk(key: str, blob: bytes, indices: np.ndarray) -> dict[str, np.ndarray]:
    _worker_setup()
    task, grid = _load(key, blob)
    return evaluate_chunk(task, grid, indices)


_ONE_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
_ENV_LOCK = threading.Lock()


@contextlib.contextmanager
def _single_threaded_children():
    """Spawned children inherit one-thread BLAS/OpenMP/numba settings (as Dask's nanny gives
    its workers); the parent's environment is restored afterwards."""
    with _ENV_LOCK:
        old = {k: os.environ.get(k) for k in _ONE_THREAD_ENV}
        os.environ.update({k: "1" for k in _ONE_THREAD_ENV})
        try:
            yield
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


class Serial:
    """Chunks evaluated one after another in this process."""

    label = "serial"
    slots = 1

    def __init__(self, task: "SweepTask", grid: "Grid") -> None:
        self.task, self.grid = task, grid

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def run(self, chunks: Iterator[np.ndarray]):
        for idx in chunks:
            yield idx, evaluate_chunk(self.task, self.grid, idx)


class Processes:
    """A ``ProcessPoolExecutor`` of spawned workers."""

    def __init__(self, key: str, blob: bytes, workers: int) -> None:
        self.key, self.blob, self.slots = key, blob, workers
        self.label = f"{workers} processes"
        self.pool: cf.ProcessPoolExecutor | None = None

    def __enter__(self):
        # spawn, not fork: numba's OpenMP layer and BLAS threads are not fork-safe
        self.pool = cf.ProcessPoolExecutor(self.slots, mp_context=multiprocessing.get_context("spawn"),
                                           initializer=_pool_init, initargs=(self.key, self.blob))
        return self

    def run(self, chunks: Iterator[np.ndarray]):
        pending: dict[cf.Future, np.ndarray] = {}
        limit = 2 * self.slots

        def submit(n: int) -> None:
            for idx in itertools.islice(chunks, n):
                pending[self.pool.submit(_pool_chunk, idx)] = idx

        with _single_threaded_children():  # workers are spawned by the first submissions
            submit(self.slots)
        submit(limit - len(pending))
        while pending:
            finished, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for fut in finished:
                idx = pending.pop(fut)
                values = fut.result()
                submit(1)
                yield idx, values

    def __exit__(self, exc_type, exc, tb):
        if self.pool is None:
            return False
        if exc_type is not None:  # interrupted or failed: do not wait for running chunks
            for proc in list(getattr(self.pool, "_processes", {}).values()):
                with contextlib.suppress(Exception):
                    proc.terminate()
            self.pool.shutdown(wait=False, cancel_futures=True)
        else:
            self.pool.shutdown(wait=True)
        return False


class Dask:
    """A Dask cluster: ``scheduler`` is an address or a ``distributed.Client``."""

    def __init__(self, key: str, blob: bytes, scheduler: Any) -> None:
        self.key, self.blob, self.scheduler = key, blob, scheduler
        self.client = None
        self.own = False
        self.futures: list = []

    def __enter__(self):
        from distributed import Client

        if isinstance(self.scheduler, Client):
            self.client = self.scheduler
        else:
            try:
                self.client = Client(self.scheduler, timeout=20, set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise ConnectionError(f"cannot connect to the Dask scheduler at {self.scheduler}: "
                                      f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
            self.own = True
        self.slots = max(1, sum(self.client.nthreads().values()))
        self.label = f"dask {self.client.scheduler.address} ({self.slots} threads)"
        self.data = self.client.scatter(self.blob, broadcast=True, hash=False)
        return self

    def run(self, chunks: Iterator[np.ndarray]):
        from distributed import as_completed

        pending: dict[str, np.ndarray] = {}
        ac = as_completed(loop=self.client.loop)

        def submit(n: int) -> None:
            for idx in itertools.islice(chunks, n):
                fut = self.client.submit(_dask_chunk, self.key, self.data, idx, pure=False)
                pending[fut.key] = idx
                self.futures.append(fut)
                ac.add(fut)

        submit(max(4, 2 * self.slots))
        for fut in ac:
            idx = pending.pop(fut.key)
            values = fut.result()
            fut.release()
            submit(1)
            yield idx, values

    def __exit__(self, exc_type, exc, tb):
        if self.client is None:
            return False
        with contextlib.suppress(Exception):
            if exc_type is not None:
                self.client.cancel([f for f in self.futures if not f.done()])
        if self.own:
            with contextlib.suppress(Exception):
                self.client.close()
        return False
