"""Where the chunks of a sweep run: this process, local worker processes, or a Dask cluster.

Used by :func:`stability.sweeps.runner.run_sweep` through :func:`make_executor`; every executor
is an :class:`~stability.sweeps.protocols.Executor`. Each executor is a context manager whose ``run``
takes an iterator of chunks (arrays of point indices) and yields ``(indices, values)`` as chunks
finish, in any order; at most a few chunks per worker are in flight, so memory stays bounded
and an interruption loses little. Workers receive the task and grid once, pickled with
``cloudpickle`` (the process pool's initializer; ``Client.scatter`` on Dask), and keep them,
with their caches, for every later chunk.

Every chunk is evaluated with one BLAS thread (``threadpoolctl``): multithreaded LAPACK
changes the last bits of eigenvalues with the thread count, and one thread makes every executor
agree bit for bit. Worker processes also get one numba/OpenMP thread each: the parallelism is
across chunks.

Ctrl-C
------
Only the calling process handles Ctrl-C. Local workers are spawned with ``SIGINT`` blocked
and then ignore it (as the resource tracker of ``multiprocessing`` does), so a Ctrl-C sent to the
whole process group by a terminal does not print a traceback from every worker; the caller
stops them (``terminate``) and waits for the pool to wind down, with further Ctrl-C deferred
until it has, so that nothing is left for the interpreter's exit to wait on (a second Ctrl-C
there printed ``Exception ignored in: <module 'threading'> ... KeyboardInterrupt``). An
interruption that reaches compiled code surfaces as a ``SystemError`` caused by the
``KeyboardInterrupt`` (numba); :func:`evaluate_chunk` turns it back into a
``KeyboardInterrupt`` (:func:`caused_by_interrupt`).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import hashlib
import importlib
import itertools
import multiprocessing
import os
import signal
import threading
from collections.abc import Iterator
from typing import Any, Literal

import numpy as np

from .protocols import Evaluator, Executor

__all__ = ["Serial", "Processes", "Dask", "make_executor", "evaluate_chunk", "caused_by_interrupt"]

_LOADED: dict[str, tuple[Any, Any]] = {}
_POOL_TASK: list[tuple[str, bytes]] = []


def _optional(name: str) -> Any:
    """An optional package (``cloudpickle``, ``distributed``), imported on first use: it may be
    missing (:mod:`stability.sweeps.extras` says so before a sweep starts) and is slow to import."""
    return importlib.import_module(name)


def _load(key: str, blob: bytes) -> tuple[Any, Any]:
    hit = _LOADED.get(key)
    if hit is None:
        if len(_LOADED) >= 8:
            _LOADED.clear()
        hit = _LOADED[key] = _optional("cloudpickle").loads(blob)
    return hit


def caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is, or was caused by, a ``KeyboardInterrupt`` (Ctrl-C).

    Compiled code interrupted by Ctrl-C raises ``SystemError: ... returned a result with an
    exception set``, with the ``KeyboardInterrupt`` as its cause.

    Examples
    --------
    >>> try:
    ...     try:
    ...         raise KeyboardInterrupt
    ...     except KeyboardInterrupt as ki:
    ...         raise SystemError("returned a result with an exception set") from ki
    ... except SystemError as exc:
    ...     caused_by_interrupt(exc), caused_by_interrupt(ValueError("x"))
    (True, False)
    """
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


def evaluate_chunk(task: Evaluator, grid: Any, indices: np.ndarray) -> dict[str, np.ndarray]:
    """``task.evaluate`` with one BLAS thread, its output checked against the task's variables.

    An exception caused by Ctrl-C (see :func:`caused_by_interrupt`) is raised as the
    ``KeyboardInterrupt`` it is.
    """
    from threadpoolctl import threadpool_limits

    # One BLAS thread everywhere: multithreaded LAPACK changes the last bits of eigenvalues
    # (so of growth rates) with the thread count; with one thread every executor agrees.
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            values = task.evaluate(grid, indices)
    except Exception as exc:
        if caused_by_interrupt(exc):
            raise KeyboardInterrupt from exc
        raise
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
    # Ctrl-C is the caller's to handle: the worker started with SIGINT blocked (see
    # _single_threaded_children); ignore it from now on, dropping any pending one
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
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
def _single_threaded_children() -> Iterator[None]:
    """Spawned children inherit one-thread BLAS/OpenMP/numba settings (as Dask's nanny gives
    its workers) and a blocked ``SIGINT`` (so a Ctrl-C during their start-up is not theirs);
    the parent's environment and signal mask are restored afterwards (a Ctrl-C meanwhile is
    delivered then)."""
    with _ENV_LOCK:
        old = {k: os.environ.get(k) for k in _ONE_THREAD_ENV}
        os.environ.update({k: "1" for k in _ONE_THREAD_ENV})
        mask = None
        if hasattr(signal, "pthread_sigmask"):
            mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            yield
        finally:
            if mask is not None:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold Ctrl-C back while the workers wind down; raise it afterwards if one came.

    Only the main thread can set signal handlers; elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught and callable(previous):
        previous(signal.SIGINT, None)
    elif caught and previous == signal.SIG_DFL:
        raise KeyboardInterrupt


class Serial:
    """Chunks evaluated one after another in this process."""

    label = "serial"
    slots = 1

    def __init__(self, task: Evaluator, grid: Any) -> None:
        self.task, self.grid = task, grid

    def __enter__(self) -> Serial:
        return self

    def __exit__(self, *exc: Any) -> Literal[False]:
        return False

    def run(self, chunks: Iterator[np.ndarray]) -> Iterator[tuple[np.ndarray, dict[str, np.ndarray]]]:
        """Evaluate each chunk in turn."""
        for idx in chunks:
            yield idx, evaluate_chunk(self.task, self.grid, idx)


class Processes:
    """A ``ProcessPoolExecutor`` of ``workers`` spawned processes; ``blob`` is the pickled
    ``(task, grid)``, loaded once per worker and kept under ``key``."""

    def __init__(self, key: str, blob: bytes, workers: int) -> None:
        self.key, self.blob, self.slots = key, blob, workers
        self.label = f"{workers} processes"
        self.pool: cf.ProcessPoolExecutor | None = None

    def __enter__(self) -> Processes:
        # spawn, not fork: numba's OpenMP layer and BLAS threads are not fork-safe
        self.pool = cf.ProcessPoolExecutor(self.slots, mp_context=multiprocessing.get_context("spawn"),
                                           initializer=_pool_init, initargs=(self.key, self.blob))
        return self

    def run(self, chunks: Iterator[np.ndarray]) -> Iterator[tuple[np.ndarray, dict[str, np.ndarray]]]:
        """Submit chunks, at most two per worker in flight; yield them as they finish."""
        pool = self.pool
        if pool is None:
            raise RuntimeError("Processes.run outside its with-block")
        pending: dict[cf.Future[dict[str, np.ndarray]], np.ndarray] = {}
        limit = 2 * self.slots

        def submit(n: int) -> None:
            for idx in itertools.islice(chunks, n):
                pending[pool.submit(_pool_chunk, idx)] = idx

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

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> Literal[False]:
        if self.pool is None:
            return False
        if exc_type is None:
            self.pool.shutdown(wait=True)
            return False
        # interrupted or failed: stop the running chunks, then wait until the pool's threads
        # and processes are gone, so that the interpreter's exit has nothing left to join
        with _sigint_deferred():
            procs = list((getattr(self.pool, "_processes", None) or {}).values())
            for proc in procs:
                with contextlib.suppress(Exception):
                    proc.terminate()
            manager = getattr(self.pool, "_executor_manager_thread", None)
            self.pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:
                with contextlib.suppress(Exception):
                    proc.join(timeout=5)
                    if proc.is_alive():
                        proc.kill()
            if manager is not None:  # bounded: Ctrl-C is held back meanwhile
                manager.join(timeout=10)
        return False


class Dask:
    """A Dask cluster: ``scheduler`` is an address or a ``distributed.Client``; ``blob`` is
    the pickled ``(task, grid)``, scattered to every worker once.

    ``distributed`` is imported when the executor is entered (it is an optional dependency:
    :mod:`stability.sweeps.extras`).
    """

    label = "dask"
    slots = 1

    def __init__(self, key: str, blob: bytes, scheduler: Any) -> None:
        self.key, self.blob, self.scheduler = key, blob, scheduler
        self.client: Any = None  # a distributed.Client once entered
        self.data: Any = None  # the scattered blob
        self.own = False
        self.futures: list[Any] = []

    def __enter__(self) -> Dask:
        Client = _optional("distributed").Client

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

    def run(self, chunks: Iterator[np.ndarray]) -> Iterator[tuple[np.ndarray, dict[str, np.ndarray]]]:
        """Submit chunks, a few per worker thread in flight; yield them as they finish."""
        as_completed = _optional("distributed").as_completed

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

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> Literal[False]:
        if self.client is None:
            return False
        with _sigint_deferred():  # a second Ctrl-C must not leave the client half closed
            with contextlib.suppress(Exception):
                if exc_type is not None:
                    self.client.cancel([f for f in self.futures if not f.done()])
            if self.own:
                with contextlib.suppress(Exception):
                    self.client.close()
        return False


def make_executor(task: Evaluator, grid: Any, *, workers: int = 1, scheduler: Any = None) -> Executor:
    """The executor of a sweep: :class:`Dask` with a ``scheduler``, :class:`Processes` with
    more than one worker, else :class:`Serial`.

    The parallel ones get ``(task, grid)`` pickled once with ``cloudpickle`` (an optional
    dependency: :mod:`stability.sweeps.extras`).

    Examples
    --------
    >>> make_executor(None, None).label
    'serial'
    """
    if scheduler is None and workers <= 1:
        return Serial(task, grid)
    blob = _optional("cloudpickle").dumps((task, grid))
    key = hashlib.sha1(blob).hexdigest()
    return Dask(key, blob, scheduler) if scheduler is not None else Processes(key, blob, workers)
