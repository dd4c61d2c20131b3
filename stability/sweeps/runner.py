"""Running a sweep: a grid evaluated in chunks, stored as it goes, resumable, and runnable in
this process, in local worker processes or on a Dask cluster.

A sweep is a :class:`~stability.sweeps.task.SweepTask` (what one point computes: the
stability engine in :mod:`stability.sweep_stability`, a ring-road run in :mod:`simulate.sweep`)
over a :class:`~stability.sweeps.grid.Grid` (the swept axes and the fixed parameters).
:func:`run_sweep`

1. validates the grid once (:meth:`~stability.sweeps.task.SweepTask.prepare`: bad values fail
   before any work starts), and checks that the optional packages it will use are installed
   (:mod:`stability.sweeps.extras`),
2. numbers the grid's points in C order (the last axis varies fastest) and cuts the points not
   yet stored into chunks of ``chunk`` points,
3. evaluates the chunks on an :class:`~stability.sweeps.protocols.Executor`: serially, in a
   :class:`~concurrent.futures.ProcessPoolExecutor`, or on a Dask cluster
   (``distributed.Client(scheduler)``), at most a few chunks per worker in flight
   (:mod:`stability.sweeps.executors`),
4. writes every finished chunk to a :class:`~stability.sweeps.protocols.Store` at once
   (atomically; :mod:`stability.sweeps.store` says how a sweep resumes), and
5. assembles the stored chunks into an :class:`xarray.Dataset`, written to NetCDF
   (:mod:`stability.sweeps.dataset`).

Determinism
-----------
A point's values depend on its parameters only: a task evaluates each point on its own (never
batched arithmetic that could mix points; the simulator's batches keep every run's arithmetic
separate), any random numbers come from the point's own ``seed`` parameter, and every chunk is
evaluated with one BLAS thread (``threadpoolctl``; multithreaded LAPACK changes the last bits of
eigenvalues with the thread count). So results are identical, bit for bit, whatever the chunk
size, the number of workers, the executor (serial, processes, Dask) and the order chunks finish
in; the tests check this.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..io import check_output_path
from .dataset import NETCDF_SUFFIXES, assemble_dataset, write_netcdf
from .executors import Serial, make_executor
from .extras import check_extras
from .grid import Grid, Variable
from .protocols import Executor, Store
from .store import STORE_SUFFIX, ChunkStore, MemoryStore, describe_sweep, sweep_key
from .task import SweepTask

__all__ = ["run_sweep", "SweepRun", "ChunkReport", "default_chunk"]


@dataclass(frozen=True)
class ChunkReport:
    """Passed to ``on_chunk`` after each chunk is stored.

    Attributes
    ----------
    indices : numpy.ndarray
        The chunk's flat point indices.
    done, total : int
        Points stored so far (skipped ones included) and points of the grid.
    elapsed : float
        Seconds since the executor started.
    """

    indices: np.ndarray
    done: int
    total: int
    elapsed: float


@dataclass(frozen=True, eq=False)
class SweepRun:
    """The result of :func:`run_sweep`.

    Attributes
    ----------
    dataset : xarray.Dataset
    path : Path or None
        The NetCDF file written.
    store : Path or None
        The folder of stored chunks.
    key : str
        Hash of the sweep (its store's folder name).
    points, computed, skipped : int
        Points of the grid, computed in this call, and taken from the store.
    chunks : int
        Chunks computed in this call.
    elapsed : float
        Seconds spent computing (start of the executor to the last chunk).
    executor : str
        ``"serial"``, ``"2 processes"`` or ``"dask tcp://..."``.
    unit : str
        What a point is ("runs", "points").
    """

    dataset: Any
    path: Path | None
    store: Path | None
    key: str
    points: int
    computed: int
    skipped: int
    chunks: int
    elapsed: float
    executor: str
    unit: str = "points"

    @property
    def rate(self) -> float:
        """Points computed per second (``nan`` if none)."""
        return self.computed / self.elapsed if self.computed and self.elapsed > 0 else float("nan")

    def summary(self) -> str:
        """One line: what was computed, skipped, how fast, where it went."""
        rate = f", {self.rate:.1f} {self.unit}/s" if self.computed else ""
        where = f" -> {self.path}" if self.path is not None else ""
        return (f"{self.points} {self.unit}: {self.computed} computed in {self.chunks} chunks "
                f"({self.elapsed:.2f} s{rate}, {self.executor}), {self.skipped} skipped (stored){where}")


def default_chunk(points: int, slots: int, cap: int) -> int:
    """About four chunks per worker, at most ``cap`` points each.

    Examples
    --------
    >>> default_chunk(1000, 2, 500), default_chunk(10, 2, 4), default_chunk(1, 8, 4)
    (125, 2, 1)
    """
    return int(max(1, min(cap, math.ceil(points / (4 * max(1, slots))))))


def run_sweep(
    task: SweepTask,
    grid: Grid,
    out: str | os.PathLike[str] | None = None,
    *,
    chunk: int | None = None,
    workers: int | None = None,
    scheduler: Any = None,
    progress: Callable[[float], None] | None = None,
    on_chunk: Callable[[ChunkReport], None] | None = None,
    fresh: bool = False,
) -> SweepRun:
    """Evaluate ``task`` at every point of ``grid``, resumably, and assemble a Dataset.

    Parameters
    ----------
    task : SweepTask
    grid : Grid
        Axes and fixed parameters (validated and completed with defaults here).
    out : path, optional
        NetCDF file to write (``engine="h5netcdf"``; a name ending in ``.nc``, ``.nc4`` or
        ``.h5``), atomically: it appears whole or not at all. Its chunk store is
        ``<out>.parts/``. Without it, nothing is stored and nothing can be resumed.
    chunk : int, optional
        Points per chunk; default :func:`default_chunk` (about four chunks per worker).
    workers : int, optional
        Local worker processes (default ``os.cpu_count()``); ``1`` evaluates in this process.
    scheduler : str or distributed.Client, optional
        A Dask scheduler address (``"tcp://host:8786"``) or a client: evaluate on that cluster.
        Its workers need this package installed. Exclusive with ``workers``.
    progress : callable, optional
        Called with the fraction of points done (stored ones count as done).
    on_chunk : callable, optional
        Called with a :class:`ChunkReport` after each chunk is stored; an exception raised there
        stops the sweep (the chunks stored so far stay stored).
    fresh : bool
        Discard the stored chunks of this sweep first.

    Returns
    -------
    SweepRun

    Raises
    ------
    ValueError
        A bad parameter value or output path (before any work starts), or a damaged
        ``sweep.json`` in the store (``fresh=True`` replaces it).
    KeyboardInterrupt
        Passed on after the workers are stopped; the stored chunks remain. A run that stopped
        (for any reason) before storing its first chunk removes the store folder it created.

    MissingExtraError
        An optional package these options need is not installed (before any work starts;
        :func:`~stability.sweeps.extras.check_extras`).

    Examples
    --------
    >>> from stability.sweeps import Parameter, SweepTask, Variable
    >>> class Square(SweepTask):
    ...     kind = "square"
    ...     parameters = {"x": Parameter("x", float, 0.0, "m", "input")}
    ...     def variables(self, grid):
    ...         return [Variable("y", "f8", "m^2", "x squared")]
    ...     def evaluate(self, grid, indices):
    ...         return {"y": np.array([pt["x"] ** 2 for pt in grid.points(indices)])}
    >>> run = run_sweep(Square(), Grid.of(x=[1.0, 2.0, 3.0]), workers=1, chunk=2)
    >>> run.dataset["y"].values.tolist(), run.computed, run.chunks
    ([1.0, 4.0, 9.0], 3, 2)
    >>> run.summary()  # doctest: +ELLIPSIS
    '3 points: 3 computed in 2 chunks (... s, ... points/s, serial), 0 skipped (stored)'
    """
    if scheduler is not None and workers is not None:
        raise ValueError("give either a Dask scheduler or a number of local workers, not both")
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers or workers < 1):
        raise ValueError(f"workers {workers!r}: expected an integer >= 1")
    if chunk is not None and (isinstance(chunk, bool) or int(chunk) != chunk or chunk < 1):
        raise ValueError(f"chunk {chunk!r}: expected an integer >= 1 (points per chunk)")
    path = None if out is None else check_output_path(out, NETCDF_SUFFIXES)
    check_extras(out=path, workers=workers, scheduler=scheduler)
    grid = task.prepare(grid)
    variables = task.variables(grid)
    key = sweep_key(task, grid)
    store: Store
    if path is not None:
        store = ChunkStore(path.with_name(path.name + STORE_SUFFIX), key, describe_sweep(task, grid),
                           grid=grid, variables=variables)
    else:
        store = MemoryStore()
    store.open(fresh=fresh)
    try:
        return _run(task, grid, variables, key, store, path, chunk, workers, scheduler, progress,
                    on_chunk)
    except BaseException:
        with contextlib.suppress(OSError):  # never hide the failure itself
            store.discard_if_empty()  # a run that stored nothing leaves no empty store behind
        raise


def _run(task: SweepTask, grid: Grid, variables: list[Variable], key: str, store: Store,
         path: Path | None, chunk: int | None, workers: int | None, scheduler: Any,
         progress: Callable[[float], None] | None,
         on_chunk: Callable[[ChunkReport], None] | None) -> SweepRun:
    """:func:`run_sweep` once the store is open."""
    total = grid.size
    done = store.done(total)
    skipped = int(done.sum())
    todo = np.flatnonzero(~done)

    n_workers = 1 if scheduler is not None else int(workers or os.cpu_count() or 1)
    executor: Executor = Serial(task, grid)
    if todo.size:  # (pickling the task for workers is wasted when nothing is left to do)
        executor = make_executor(task, grid, workers=n_workers, scheduler=scheduler)

    computed = chunks_done = 0
    tic = time.perf_counter()
    elapsed = 0.0
    label = "nothing to compute"
    if progress is not None:
        progress(skipped / total if total else 1.0)
    if todo.size:
        with executor as ex:
            label = ex.label
            size = chunk or default_chunk(todo.size, ex.slots, task.chunk_cap)
            pieces = (todo[i:i + size] for i in range(0, todo.size, size))
            for idx, values in ex.run(pieces):
                store.write(idx, values)
                computed += idx.size
                chunks_done += 1
                if progress is not None:
                    progress((skipped + computed) / total)
                if on_chunk is not None:
                    on_chunk(ChunkReport(idx, skipped + computed, total, time.perf_counter() - tic))
        elapsed = time.perf_counter() - tic
    ds = assemble_dataset(task, grid, variables, store, key)
    if path is not None:
        write_netcdf(ds, path)
    return SweepRun(ds, path, store.path, key, total, computed, skipped, chunks_done, elapsed,
                    label, task.unit)
