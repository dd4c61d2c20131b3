"""The task of a sweep: what one point computes, and how a grid is validated for it.

A :class:`SweepTask` subclass declares its parameters and variables and evaluates chunks of
points; :meth:`SweepTask.prepare` validates a grid once (bad values fail before any work
starts) and fills in every default as a fixed parameter. The tasks of this toolkit are
:class:`stability.sweep_stability.StabilityTask` (the stability engine) and
:class:`simulate.sweep.SimulationTask` (a ring-road run).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, ClassVar

import numpy as np

from .grid import Axis, Grid, Parameter, Variable

__all__ = ["SweepTask"]


class SweepTask:
    """What one point of a sweep computes. Subclasses set the class attributes and implement
    :meth:`variables` and :meth:`evaluate`; :meth:`check`, :meth:`defaults`,
    :meth:`identity` and :meth:`attrs` are optional hooks.

    A task object is sent to the workers (with ``cloudpickle``): keep its state small and put
    caches in attributes whose names start with ``_`` (dropped when pickled).

    Attributes
    ----------
    kind : str
        Name of the sweep (``"stability"``, ``"simulate"``): in the key, messages and attributes.
    parameters : mapping of str to Parameter
        Every parameter the task accepts, by name.
    chunk_cap : int
        Largest default chunk (points); small for expensive points.
    unit : str
        What a point is called in summaries (``"runs"``, ``"points"``).

    Examples
    --------
    >>> class Square(SweepTask):
    ...     kind = "square"
    ...     parameters = {"x": Parameter("x", float, 1.0, "1", "input", minimum=0)}
    ...     def variables(self, grid):
    ...         return [Variable("y", "f8", "1", "x squared")]
    ...     def evaluate(self, grid, indices):
    ...         return {"y": np.array([pt["x"] ** 2 for pt in grid.points(indices)])}
    >>> task = Square()
    >>> g = task.prepare(Grid.of(x=[1, 2, 3]))
    >>> g.values_of("x"), task.evaluate(g, [1, 2])["y"].tolist()
    ([1.0, 2.0, 3.0], [4.0, 9.0])
    >>> task.prepare(Grid.of(x=-1.0))
    Traceback (most recent call last):
    ...
    ValueError: x -1.0: expected >= 0
    """

    kind: ClassVar[str] = "task"
    parameters: ClassVar[Mapping[str, Parameter]] = {}
    chunk_cap: ClassVar[int] = 64
    unit: ClassVar[str] = "points"

    # hooks ------------------------------------------------------------------------------------
    def defaults(self, given: set[str]) -> dict[str, Any]:
        """Fixed values of the parameters the grid does not give (default: every default)."""
        return {name: p.default for name, p in self.parameters.items() if name not in given}

    def check(self, grid: Grid) -> None:
        """Cross-parameter checks of a normalized grid; raise ``ValueError`` (one line)."""

    def identity(self) -> dict[str, Any]:
        """JSON-able description of everything besides the grid that determines the results."""
        return {}

    def attrs(self, grid: Grid) -> dict[str, Any]:
        """Extra Dataset attributes."""
        return {}

    def variables(self, grid: Grid) -> list[Variable]:
        """The result variables of a prepared grid (they may depend on its axes)."""
        raise NotImplementedError

    def evaluate(self, grid: Grid, indices: Iterable[int]) -> dict[str, np.ndarray]:
        """The variables at the points ``indices`` of ``grid``: arrays with ``len(indices)`` rows."""
        raise NotImplementedError

    # machinery --------------------------------------------------------------------------------
    def prepare(self, grid: Grid) -> Grid:
        """The grid validated, its values coerced, and every default filled in as fixed."""
        axes, fixed = [], []
        for ax in grid.axes:
            p = self._parameter(ax.name)
            if not p.sweepable:
                raise ValueError(f"{ax.name} cannot be swept: give one value")
            axes.append(Axis(ax.name, tuple(p.coerce(v) for v in ax.values)))
        for name, val in grid.fixed:
            fixed.append((name, self._parameter(name).coerce(val)))
        for name, val in self.defaults(grid.given()).items():
            fixed.append((name, val))
        out = Grid(tuple(axes), tuple(sorted(fixed)))
        self.check(out)
        return out

    def _parameter(self, name: str) -> Parameter:
        try:
            return self.parameters[name]
        except KeyError:
            raise ValueError(f"unknown {self.kind} sweep parameter {name!r}: expected one of "
                             f"{', '.join(self.parameters)}") from None

    def __getstate__(self) -> dict[str, Any]:
        # caches stay behind: a worker builds its own (they may hold compiled functions that do
        # not pickle, or whose source a worker needs for its own compilation cache)
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._cache: dict[Any, Any] = {}
