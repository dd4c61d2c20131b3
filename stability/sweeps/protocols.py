"""What the runner needs of the pieces it drives: a task's evaluation, an executor, a store.

:func:`stability.sweeps.runner.run_sweep` is written against these protocols, not against the
classes that implement them (:mod:`stability.sweeps.executors`,
:mod:`stability.sweeps.store`), so that the executors need nothing of the runner and a store
or an executor can be replaced by anything of the same shape.

Examples
--------
>>> from stability.sweeps.executors import Serial
>>> from stability.sweeps.store import MemoryStore
>>> isinstance(MemoryStore(), Store), isinstance(Serial(None, None), Executor)
(True, True)
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Evaluator", "Executor", "Store"]


@runtime_checkable
class Evaluator(Protocol):
    """What a worker calls on a task (:class:`stability.sweeps.task.SweepTask` is one)."""

    def variables(self, grid: Any) -> list[Any]:
        """The variables of ``grid`` (objects with a ``name``)."""
        ...

    def evaluate(self, grid: Any, indices: Iterable[int]) -> Mapping[str, Any]:
        """One array per variable, one row per point of ``indices``."""
        ...


@runtime_checkable
class Executor(Protocol):
    """Where chunks run: a context manager whose :meth:`Executor.run` yields finished chunks.

    ``label`` (for summaries, e.g. ``"2 processes"``) and ``slots`` (chunks that can run at
    once) are read after entering.
    """

    @property
    def label(self) -> str:
        """What the summary calls it."""
        ...

    @property
    def slots(self) -> int:
        """Chunks that can run at once."""
        ...

    def __enter__(self) -> Executor:
        """Start the workers."""
        ...

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> bool | None:
        """Stop the workers (at once after an exception)."""
        ...

    def run(self, chunks: Iterator[np.ndarray]) -> Iterator[tuple[np.ndarray, dict[str, np.ndarray]]]:
        """Evaluate the chunks (arrays of point indices); yield ``(indices, values)`` as they
        finish, in any order, with a bounded number in flight."""
        ...


@runtime_checkable
class Store(Protocol):
    """Where finished chunks are kept: each is ``index`` (flat point indices) and one array per
    variable. ``path`` is its folder (``None`` in memory)."""

    @property
    def path(self) -> Path | None:
        """The store's folder (``None`` in memory)."""
        ...

    def open(self, fresh: bool = False) -> Store:
        """Create or check the store (``fresh``: empty it first)."""
        ...

    def chunks(self) -> Iterator[dict[str, np.ndarray]]:
        """Every stored chunk that can be trusted."""
        ...

    def done(self, size: int) -> np.ndarray:
        """Boolean mask of the stored points among ``size``."""
        ...

    def write(self, indices: np.ndarray, values: Mapping[str, np.ndarray]) -> Any:
        """Keep one finished chunk."""
        ...

    def discard_if_empty(self) -> None:
        """Remove what :meth:`open` created if nothing was stored."""
        ...
