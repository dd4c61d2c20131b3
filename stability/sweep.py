"""Parameter sweeps: a grid of parameters evaluated in chunks, stored as it goes, resumable, and
runnable in this process, in local worker processes or on a Dask cluster.

A sweep is a :class:`SweepTask` (what one point computes: the stability engine in
:mod:`stability.sweep_stability`, a ring-road run in :mod:`simulate.sweep`) over a :class:`Grid`
(the swept axes and the fixed parameters). :func:`run_sweep`

1. validates the grid once (:meth:`SweepTask.prepare`: bad values fail before any work starts),
2. numbers the grid's points in C order (the last axis varies fastest) and cuts the points not
   yet stored into chunks of ``chunk`` points,
3. evaluates the chunks serially, in a :class:`~concurrent.futures.ProcessPoolExecutor`, or on a
   Dask cluster (``distributed.Client(scheduler)``), at most a few chunks per worker in flight,
4. writes every finished chunk to a :class:`ChunkStore` at once (atomically), and
5. assembles the stored chunks into an :class:`xarray.Dataset`: one dimension per axis,
   coordinates and variables with ``units`` and ``long_name``, the fixed parameters in ``attrs``;
   written to NetCDF with ``engine="h5netcdf"``.

Determinism
-----------
A point's values depend on its parameters only: a task evaluates each point on its own (never
batched arithmetic that could mix points; the simulator's batches keep every run's arithmetic
separate), any random numbers come from the point's own ``seed`` parameter, and every chunk is
evaluated with one BLAS thread (``threadpoolctl``; multithreaded LAPACK changes the last bits of
eigenvalues with the thread count). So results are identical, bit for bit, whatever the chunk
size, the number of workers, the executor (serial, processes, Dask) and the order chunks finish
in; the tests check this.

Resuming
--------
The store lives next to the output, ``<out>.parts/<key>/``, where ``key`` is a hash of the task's
identity (kind, base law, options), the axes with their values, the fixed parameters and the
package version. Each finished chunk is one ``chunk-*.npz`` file holding its point indices and
values (and the coordinates of its points), written to a temporary name and renamed
(:mod:`stability.io`), so a sweep killed at any moment leaves only whole chunks. A chunk is
trusted only if its arrays match its index (shapes, variables, coordinates); any other is
computed again. Rerunning the same sweep skips the stored points (with any chunk size); a
changed sweep has another key and never sees them. Deleting the ``.parts`` folder after the
output is written loses nothing but the ability to skip.

Examples
--------
>>> g = Grid.of(p=[0.1, 0.3], delay=[0.0, 0.35, 0.8], h=22.0)
>>> g.shape, g.size, g.names
((2, 3), 6, ('p', 'delay'))
>>> g.points([4])
[{'h': 22.0, 'p': 0.3, 'delay': 0.35}]
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, ClassVar, Iterable, Iterator, Mapping, Sequence

import numpy as np

from .io import atomic_output, atomic_write, check_output_path
from .sweep_executors import Dask, Processes, Serial

__all__ = ["Parameter", "Variable", "Axis", "Grid", "SweepTask", "ChunkReport", "SweepRun",
           "ChunkStore", "run_sweep", "parse_values", "default_chunk", "sweep_key", "NETCDF_SUFFIXES"]

_STORE_SUFFIX = ".parts"

#: File names a sweep's NetCDF output may have.
NETCDF_SUFFIXES = (".nc", ".nc4", ".h5")


# -- parameters, variables, grids ---------------------------------------------------------------
@dataclass(frozen=True)
class Parameter:
    """A parameter a task accepts, as an axis or a fixed value.

    Parameters
    ----------
    name : str
        Its name in the grid and in the Dataset (a dimension or an attribute).
    kind : {float, int, str, bool}
        Values are coerced to this type.
    default : object
        Value when the grid does not give one; ``None`` where absence has a meaning (``none``).
    units : str, optional
        ``units`` attribute of its coordinate (``"1"`` for dimensionless numbers).
    long_name : str
        ``long_name`` attribute.
    sweepable : bool
        Whether it may be an axis.
    minimum : float, optional
        Smallest allowed value (numbers); ``exclusive`` makes it a strict bound.
    choices : tuple of str, optional
        Allowed values (strings).
    finite : bool
        Reject infinite numbers.
    none : str, optional
        What ``None`` means, written to the Dataset's attributes (e.g. ``"same as delay"``).

    Examples
    --------
    >>> Parameter("delay", float, 0.0, "s", "forward communication delay", minimum=0).coerce("0.35")
    Traceback (most recent call last):
    ...
    ValueError: delay '0.35': expected a number
    >>> Parameter("N", int, 4, "1", "platoon size", minimum=1).coerce(6.0)
    6
    """

    name: str
    kind: type
    default: Any
    units: str | None = None
    long_name: str = ""
    sweepable: bool = True
    minimum: float | None = None
    exclusive: bool = False
    choices: tuple[str, ...] | None = None
    finite: bool = True
    none: str | None = None

    def coerce(self, value: Any) -> Any:
        """The value as this parameter's type; ``ValueError`` naming the value otherwise."""
        if value is None:
            if self.default is None:
                return None
            raise ValueError(f"{self.name}: a value is required")
        if self.kind is bool:
            if isinstance(value, (bool, np.bool_)):
                return bool(value)
            raise ValueError(f"{self.name} {value!r}: expected true or false")
        if self.kind is str:
            if not isinstance(value, str):
                raise ValueError(f"{self.name} {value!r}: expected a string")
            value = value.strip()
            if self.choices is not None and value not in self.choices:
                raise ValueError(f"{self.name} {value!r}: expected one of {', '.join(self.choices)}")
            return value
        if isinstance(value, (bool, np.bool_, str)) or not isinstance(value, (int, float, np.number)):
            raise ValueError(f"{self.name} {value!r}: expected a number")
        if self.kind is int:
            if not (math.isfinite(float(value)) and float(value) == int(value)):
                raise ValueError(f"{self.name} {value!r}: expected an integer")
            value = int(value)
        else:
            value = float(value)
            if math.isnan(value) or (self.finite and not math.isfinite(value)):
                raise ValueError(f"{self.name} {value!r}: expected a finite number")
        if self.minimum is not None:
            bad = value <= self.minimum if self.exclusive else value < self.minimum
            if bad:
                op = ">" if self.exclusive else ">="
                raise ValueError(f"{self.name} {value!r}: expected {op} {self.minimum:g}"
                                 + (f" {self.units}" if self.units not in (None, "1") else ""))
        return value


@dataclass(frozen=True)
class Variable:
    """A result variable of a task: one value per point (``extra`` adds a trailing dimension of
    varying length, padded with NaN, e.g. the stable intervals of one point)."""

    name: str
    dtype: str
    units: str | None
    long_name: str
    extra: str | None = None


@dataclass(frozen=True)
class Axis:
    """A swept parameter and its values, in order."""

    name: str
    values: tuple

    def __post_init__(self) -> None:
        if not self.values:
            raise ValueError(f"axis {self.name!r} has no values")
        seen = set()
        for val in self.values:
            if val in seen:
                raise ValueError(f"{self.name}: value {val!r} appears twice (axis values must differ)")
            seen.add(val)


@dataclass(frozen=True)
class Grid:
    """The axes of a sweep (in dimension order) and its fixed parameters.

    Build it with :meth:`of`: a list, tuple, range or array is an axis (even of length one), any
    other value (a number, a string, ``None``) is fixed.

    Examples
    --------
    >>> g = Grid.of(N=[2, 4], seed=range(3), T=40.0)
    >>> g.shape, dict(g.fixed)
    ((2, 3), {'T': 40.0})
    >>> [(p["N"], p["seed"]) for p in g.points(range(4))]
    [(2, 0), (2, 1), (2, 2), (4, 0)]
    """

    axes: tuple[Axis, ...] = ()
    fixed: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        names = [ax.name for ax in self.axes] + [k for k, _ in self.fixed]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"parameter {dup[0]!r} is given twice (as an axis and a fixed value?)")

    @classmethod
    def of(cls, **params: Any) -> "Grid":
        """Axes from sequences, fixed parameters from scalars, in keyword order."""
        axes, fixed = [], []
        for name, val in params.items():
            if isinstance(val, (list, tuple, range, np.ndarray)):
                axes.append(Axis(name, tuple(np.asarray(val).tolist()) if isinstance(val, np.ndarray)
                                 else tuple(val)))
            else:
                fixed.append((name, val))
        return cls(tuple(axes), tuple(fixed))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(ax.name for ax in self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(ax.values) for ax in self.axes)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    @property
    def fixed_dict(self) -> dict[str, Any]:
        return dict(self.fixed)

    def given(self) -> set[str]:
        """Names of every parameter the grid sets."""
        return set(self.names) | {k for k, _ in self.fixed}

    def points(self, indices: Iterable[int]) -> list[dict[str, Any]]:
        """The parameters of the points with these flat (C-order) indices."""
        idx = np.asarray(list(indices) if not isinstance(indices, np.ndarray) else indices, dtype=np.int64)
        fixed = dict(self.fixed)
        if not self.axes:
            return [dict(fixed) for _ in idx]
        if idx.size and (idx.min() < 0 or idx.max() >= self.size):
            raise IndexError(f"point index out of range 0..{self.size - 1}")
        multi = np.unravel_index(idx, self.shape)
        out = []
        for k in range(idx.size):
            pt = dict(fixed)
            for ax, m in zip(self.axes, multi):
                pt[ax.name] = ax.values[int(m[k])]
            out.append(pt)
        return out

    def describe(self) -> str:
        """``"connection 2 x p 2 x seed 250"`` (or ``"one point"``)."""
        if not self.axes:
            return "one point"
        return " x ".join(f"{ax.name} {len(ax.values)}" for ax in self.axes)


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?inf"


def parse_values(tokens: str | Sequence[str], kind: type = float, name: str = "value",
                 sep: str = ",") -> list:
    """The values of one sweep parameter, from command-line text.

    Each token (several may be given, and each may hold several values separated by ``sep``) is

    * a value: ``0.35``, ``twoway``, ``6,1,1`` (with ``sep=";"``);
    * ``START:STOP:COUNT``: ``COUNT >= 2`` evenly spaced numbers from ``START`` to ``STOP``, both
      included (``numpy.linspace``), rounded to 12 significant digits so that ``0.4:1.0:7``
      gives ``0.6`` and not ``0.6000000000000001``; for integers they must come out whole;
    * integers only: ``START:STOP``, every integer from ``START`` to ``STOP`` included.

    Raises
    ------
    ValueError
        Naming ``name`` and the bad token, with what was expected.

    Examples
    --------
    >>> parse_values("0.4:1.0:7")
    [0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
    >>> parse_values(["0", "0.35,0.8"])
    [0.0, 0.35, 0.8]
    >>> parse_values("0:4", int), parse_values("2,4:8:3", int)
    ([0, 1, 2, 3, 4], [2, 4, 6, 8])
    >>> parse_values("6,1,1;4", str, sep=";")
    ['6,1,1', '4']
    >>> parse_values("0.4:1.0", name="--a")
    Traceback (most recent call last):
    ...
    ValueError: --a '0.4:1.0': expected a number, a list like 0.1,0.3 or a range START:STOP:COUNT (e.g. 0.4:1.0:7)
    """
    if isinstance(tokens, str):
        tokens = [tokens]
    out: list = []
    for token in tokens:
        parts = [t.strip() for t in str(token).split(sep)]
        for part in parts:
            if not part:
                raise ValueError(f"{name} {str(token)!r}: empty value (expected values separated by {sep!r})")
            out.extend(_parse_one(part, kind, name))
    return out


def _parse_one(text: str, kind: type, name: str) -> list:
    if kind is str:
        return [text]
    if kind is int:
        expected = "an integer, a list like 2,4,6 or a range START:STOP (every integer) or START:STOP:COUNT"
    else:
        expected = "a number, a list like 0.1,0.3 or a range START:STOP:COUNT (e.g. 0.4:1.0:7)"
    parts = text.split(":")
    numeric = kind is int and r"[-+]?\d+" or _NUMBER
    if not all(re.fullmatch(numeric, p.strip()) for p in parts) or len(parts) > 3 \
            or (len(parts) == 2 and kind is not int):
        raise ValueError(f"{name} {text!r}: expected {expected}")
    nums = [kind(p) if kind is int else float(p) for p in parts]
    if len(parts) == 1:
        return nums
    if len(parts) == 2:
        lo, hi = nums
        if hi < lo:
            raise ValueError(f"{name} {text!r}: START:STOP needs START <= STOP")
        return list(range(lo, hi + 1))
    lo, hi, count = nums
    if not (float(count) == int(count) and count >= 2):
        raise ValueError(f"{name} {text!r}: COUNT in START:STOP:COUNT must be an integer >= 2")
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} {text!r}: START and STOP must be finite")
    vals = np.linspace(lo, hi, int(count))
    if kind is int:
        if not np.all(vals == np.round(vals)):
            raise ValueError(f"{name} {text!r}: {int(count)} evenly spaced values from {lo} to {hi} "
                             "are not all integers")
        return [int(v) for v in np.round(vals)]
    return [float(f"{v:.12g}") for v in vals]


# -- tasks ----------------------------------------------------------------------------------------
class SweepTask:
    """What one point of a sweep computes. Subclasses set the class attributes and implement
    :meth:`variables` and :meth:`evaluate`; :meth:`check` and :meth:`defaults` are optional hooks.

    A task object is sent to the workers (with ``cloudpickle``): keep its state small and put
    caches in attributes whose names start with ``_`` (dropped when pickled).
    """

    kind: ClassVar[str] = "task"
    parameters: ClassVar[Mapping[str, Parameter]] = {}
    #: Largest default chunk (points); small for expensive points.
    chunk_cap: ClassVar[int] = 64
    #: What a point is called in summaries ("runs", "points").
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
        raise NotImplementedError

    def evaluate(self, grid: Grid, indices: np.ndarray) -> dict[str, np.ndarray]:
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

    def __getstate__(self) -> dict:
        # the base law pickles without its compiled caches (CarFollowingModel.__reduce__): a
        # worker builds them itself, as the simulator needs their source for its kernel cache
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._cache = {}


@dataclass(frozen=True)
class ChunkReport:
    """Passed to ``on_chunk`` after each chunk is stored."""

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


# -- identity and store ---------------------------------------------------------------------------
def _software() -> str:
    try:
        from importlib.metadata import version

        return f"platoon-stability {version('platoon-stability')}"
    except Exception:  # not installed (running from a checkout)
        return "platoon-stability (uninstalled)"


def _describe(task: SweepTask, grid: Grid) -> dict[str, Any]:
    return {"kind": task.kind, "task": task.identity(),
            "axes": [[ax.name, list(ax.values)] for ax in grid.axes],
            "fixed": {k: v for k, v in grid.fixed},
            "variables": [v.name for v in task.variables(grid)],
            "software": _software()}


def sweep_key(task: SweepTask, grid: Grid) -> str:
    """Hash (16 hex digits) of a prepared sweep: task identity, axes with values, fixed values,
    variables and package version. Equal sweeps get equal keys in any process.

    Examples
    --------
    >>> from stability.sweep_stability import StabilityTask
    >>> t = StabilityTask()
    >>> k1 = sweep_key(t, t.prepare(Grid.of(p=[0.1, 0.3])))
    >>> k1 == sweep_key(t, t.prepare(Grid.of(p=[0.1, 0.3]))), k1 == sweep_key(t, t.prepare(Grid.of(p=[0.1, 0.4])))
    (True, False)
    """
    text = json.dumps(_describe(task, grid), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class ChunkStore:
    """Finished chunks of one sweep: ``<root>/<key>/chunk-FIRST-COUNT.npz`` plus ``sweep.json``.

    Every file holds ``index`` (flat point indices), one array per variable and, when the store
    knows its grid, the coordinate values of its points (``coord.<axis>``, as ``repr`` strings).
    Files are written atomically (:func:`stability.io.atomic_output`), so a crash leaves whole
    chunks only. A stored chunk is trusted only if it matches its index: readable, ``index``
    one-dimensional, distinct and in range, every variable present with one row per point (and
    the right number of dimensions and kind of values), and the coordinates equal to the grid's
    at those points. Any other chunk is deleted, so its points are computed again. One sweep at
    a time per store (two processes filling the same store could compute a point twice; the
    values would agree).

    Parameters
    ----------
    root : path
        Folder of stores (``<out>.parts``).
    key : str
        :func:`sweep_key` of the sweep.
    description : dict, optional
        Written to ``sweep.json`` for people (and checked against an existing one).
    grid : Grid, optional
        The prepared grid: chunks are validated against it and record their coordinates.
    variables : list of Variable, optional
        The task's variables (validated when given).
    """

    def __init__(self, root: str | os.PathLike, key: str, description: Mapping | None = None,
                 *, grid: "Grid | None" = None, variables: Sequence[Variable] | None = None) -> None:
        self.root = Path(root)
        self.key = key
        self.path = self.root / key
        self.description = dict(description or {})
        self.grid = grid
        self.variables = list(variables) if variables is not None else None
        self._created: list[Path] = []

    def open(self, fresh: bool = False) -> "ChunkStore":
        """Create the store, or check an existing one (``fresh``: empty it first).

        Raises
        ------
        ValueError
            ``sweep.json`` is damaged (unreadable): rerun with ``fresh=True``.
        RuntimeError
            ``sweep.json`` describes another sweep.
        """
        self._created = [p for p in (self.root, self.path) if not p.exists()]
        self.path.mkdir(parents=True, exist_ok=True)
        for tmp in self.path.glob("*.tmp"):  # leftovers of a killed writer
            tmp.unlink(missing_ok=True)
        if fresh:
            for f in self._files():
                f.unlink(missing_ok=True)
        meta = self.path / "sweep.json"
        text = json.dumps({"key": self.key, **self.description}, indent=1, sort_keys=True)
        if fresh or not meta.exists():
            atomic_write(meta, text)  # under fresh, a damaged one is replaced too
            return self
        try:
            stored = json.loads(meta.read_text())
            if not isinstance(stored, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            raise ValueError(f"store {self.path}: sweep.json is damaged "
                             f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}): "
                             "rerun with --fresh to recompute the sweep") from None
        if self.description and _strip(stored) != _strip(json.loads(text)):
            raise RuntimeError(f"store {self.path} holds another sweep under the same key")
        return self

    def _files(self) -> list[Path]:
        return sorted(self.path.glob("chunk-*.npz")) if self.path.exists() else []

    def _read(self, f: Path) -> dict[str, np.ndarray] | None:
        try:
            with np.load(f, allow_pickle=False) as data:
                return {k: data[k] for k in data.files}
        except Exception:  # unreadable (not ours, or damaged outside our atomic writes)
            return None

    def _problem(self, d: Mapping[str, np.ndarray]) -> str | None:
        """Why a chunk's arrays do not match its index (``None``: they do)."""
        idx = d.get("index")
        if idx is None or idx.ndim != 1 or idx.size == 0 or idx.dtype.kind not in "iu":
            return "no one-dimensional integer index"
        if np.unique(idx).size != idx.size:
            return "repeated point indices"
        if self.grid is not None:
            if idx.min() < 0 or idx.max() >= self.grid.size:
                return "point indices out of range"
            for name, want in _coordinates(self.grid, idx).items():
                got = d.get(f"coord.{name}")
                if got is None or got.shape != want.shape or not np.array_equal(got, want):
                    return f"coordinates of {name!r} differ from the grid's"
        for v in self.variables or ():
            arr = d.get(v.name)
            if arr is None:
                return f"no variable {v.name!r}"
            if arr.ndim != (2 if v.extra else 1) or arr.shape[0] != idx.size:
                return f"variable {v.name!r} has shape {arr.shape} for {idx.size} points"
            if arr.dtype.kind not in _KINDS[np.dtype(v.dtype).kind]:
                return f"variable {v.name!r} has values of type {arr.dtype}, expected {v.dtype}"
        return None

    def chunks(self) -> Iterator[dict[str, np.ndarray]]:
        """Every stored chunk's arrays (``index`` and the variables) that can be trusted; the
        others are deleted (their points count as not done)."""
        for f in self._files():
            d = self._read(f)
            if d is None or self._problem(d) is not None:
                f.unlink(missing_ok=True)
                continue
            yield d

    def done(self, size: int) -> np.ndarray:
        """Boolean mask of the stored points among ``size``."""
        mask = np.zeros(size, dtype=bool)
        for d in self.chunks():
            idx = d["index"]
            mask[idx[(idx >= 0) & (idx < size)]] = True
        return mask

    def write(self, indices: np.ndarray, values: Mapping[str, np.ndarray]) -> Path:
        """Store one finished chunk (atomically)."""
        idx = np.asarray(indices, dtype=np.int64)
        f = self.path / f"chunk-{int(idx[0]):010d}-{idx.size:06d}.npz"
        arrays = {"index": idx, **values}
        if self.grid is not None:
            arrays.update({f"coord.{k}": v for k, v in _coordinates(self.grid, idx).items()})
        atomic_write(f, _npz_bytes(arrays))
        return f

    def discard_if_empty(self) -> None:
        """Remove what :meth:`open` created if no chunk was stored (a run that failed first)."""
        if not self._created or self._files():
            return
        for f in (self.path / "sweep.json", *self.path.glob("*.tmp")):
            f.unlink(missing_ok=True)
        for folder in (self.path, self.root):
            if folder in self._created:
                with contextlib.suppress(OSError):  # not empty: someone else's files stay
                    folder.rmdir()
        self._created = []


#: Kinds of stored values accepted for a variable of each declared kind.
_KINDS = {"f": "f", "i": "iu", "u": "iu", "b": "b", "U": "U", "S": "S"}


def _coordinates(grid: Grid, indices: np.ndarray) -> dict[str, np.ndarray]:
    """The axis values of the points ``indices`` as ``repr`` strings (exact, pickle-free)."""
    if not grid.axes:
        return {}
    multi = np.unravel_index(np.asarray(indices, dtype=np.int64), grid.shape)
    return {ax.name: np.array([repr(ax.values[int(m)]) for m in pos], dtype=str)
            for ax, pos in zip(grid.axes, multi)}


class _MemoryStore:
    """The same interface in memory (a sweep without an output file)."""

    def __init__(self) -> None:
        self.path = None
        self._data: list[dict[str, np.ndarray]] = []

    def open(self, fresh: bool = False) -> "_MemoryStore":
        return self

    def chunks(self):
        return iter(self._data)

    def done(self, size: int) -> np.ndarray:
        return np.zeros(size, dtype=bool)

    def write(self, indices, values):
        self._data.append({"index": np.asarray(indices, dtype=np.int64), **values})

    def discard_if_empty(self) -> None:
        pass


def _strip(d: Mapping) -> dict:
    return {k: v for k, v in d.items() if k != "key"}


def _npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    import io

    bio = io.BytesIO()
    np.savez(bio, **arrays)
    return bio.getvalue()


def default_chunk(points: int, slots: int, cap: int) -> int:
    """About four chunks per worker, at most ``cap`` points each.

    Examples
    --------
    >>> default_chunk(1000, 2, 500), default_chunk(10, 2, 4), default_chunk(1, 8, 4)
    (125, 2, 1)
    """
    return int(max(1, min(cap, math.ceil(points / (4 * max(1, slots))))))


# -- the runner -----------------------------------------------------------------------------------
def run_sweep(
    task: SweepTask,
    grid: Grid,
    out: str | os.PathLike | None = None,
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

    Examples
    --------
    >>> from stability.sweep_stability import StabilityTask
    >>> run = run_sweep(StabilityTask(), Grid.of(connection="none", N=[2, 3], h=22.0,
    ...                 ring_vehicles=60), workers=1)
    >>> run.dataset["critical_a"].dims, run.computed
    (('N',), 2)
    """
    if scheduler is not None and workers is not None:
        raise ValueError("give either a Dask scheduler or a number of local workers, not both")
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers or workers < 1):
        raise ValueError(f"workers {workers!r}: expected an integer >= 1")
    if chunk is not None and (isinstance(chunk, bool) or int(chunk) != chunk or chunk < 1):
        raise ValueError(f"chunk {chunk!r}: expected an integer >= 1 (points per chunk)")
    path = None if out is None else check_output_path(out, NETCDF_SUFFIXES)
    grid = task.prepare(grid)
    variables = task.variables(grid)
    key = sweep_key(task, grid)
    if path is not None:
        store: ChunkStore | _MemoryStore = ChunkStore(
            path.with_name(path.name + _STORE_SUFFIX), key, _describe(task, grid),
            grid=grid, variables=variables)
    else:
        store = _MemoryStore()
    store.open(fresh=fresh)
    try:
        return _run(task, grid, variables, key, store, path, chunk, workers, scheduler, progress,
                    on_chunk)
    except BaseException:
        with contextlib.suppress(OSError):  # never hide the failure itself
            store.discard_if_empty()  # a run that stored nothing leaves no empty store behind
        raise


def _run(task, grid, variables, key, store, path, chunk, workers, scheduler, progress,
         on_chunk) -> SweepRun:
    """:func:`run_sweep` once the store is open."""
    total = grid.size
    done = store.done(total)
    skipped = int(done.sum())
    todo = np.flatnonzero(~done)

    n_workers = 1 if scheduler is not None else int(workers or os.cpu_count() or 1)
    executor: Serial | Processes | Dask = Serial(task, grid)
    if todo.size and (scheduler is not None or n_workers > 1):
        import cloudpickle

        blob = cloudpickle.dumps((task, grid))
        blob_key = hashlib.sha1(blob).hexdigest()
        executor = (Dask(blob_key, blob, scheduler) if scheduler is not None
                    else Processes(blob_key, blob, n_workers))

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
    ds = _assemble(task, grid, variables, store, key)
    if path is not None:
        with atomic_output(path, suffix_check=NETCDF_SUFFIXES) as tmp:
            ds.to_netcdf(tmp, engine="h5netcdf")
    return SweepRun(ds, path, getattr(store, "path", None), key, total, computed, skipped,
                    chunks_done, elapsed, label, task.unit)


def _attr_value(p: Parameter | None, val: Any) -> Any:
    if val is None:
        return p.none if p is not None and p.none else "none"
    if isinstance(val, bool):
        return "true" if val else "false"
    return val


def _assemble(task: SweepTask, grid: Grid, variables: list[Variable], store, key: str):
    """The Dataset from the stored chunks (every point must be stored)."""
    import xarray as xr

    total, shape = grid.size, grid.shape
    have = np.zeros(total, dtype=bool)
    parts = list(store.chunks())
    widths = {v.extra: 1 for v in variables if v.extra}
    for d in parts:
        for v in variables:
            if v.extra and v.name in d:
                widths[v.extra] = max(widths[v.extra], d[v.name].shape[1] if d[v.name].ndim == 2 else 1)
    arrays: dict[str, np.ndarray] = {}
    for v in variables:
        extra = (widths[v.extra],) if v.extra else ()
        fill = np.nan if np.dtype(v.dtype).kind == "f" else 0
        arrays[v.name] = np.full((total, *extra), fill, dtype=v.dtype)
    for d in parts:
        idx = d["index"]
        have[idx] = True
        for v in variables:
            val = d[v.name]
            if v.extra:
                arrays[v.name][idx, : val.shape[1]] = val
            else:
                arrays[v.name][idx] = val
    if not have.all():
        raise RuntimeError(f"{int((~have).sum())} of {total} points are missing from the store")
    coords: dict[str, Any] = {}
    for ax in grid.axes:
        p = task.parameters[ax.name]
        vals = np.array(ax.values, dtype=object) if p.kind is str else np.array(ax.values)
        coords[ax.name] = (ax.name, vals, _cf_attrs(p.units, p.long_name))
    for dim, width in widths.items():
        coords[dim] = (dim, np.arange(width), {"long_name": f"{dim} number"})
    data_vars = {}
    for v in variables:
        dims = grid.names + ((v.extra,) if v.extra else ())
        arr = arrays[v.name].reshape(shape + arrays[v.name].shape[1:])
        data_vars[v.name] = (dims, arr, _cf_attrs(v.units, v.long_name))
    attrs: dict[str, Any] = {
        "title": f"platoon-sweep {task.kind}",
        "sweep_kind": task.kind,
        "sweep_key": key,
        "software": _software(),
        "point_order": "C order over the dimensions (the last varies fastest)",
    }
    units = []
    for name, val in grid.fixed:
        p = task.parameters.get(name)
        attrs[name] = _attr_value(p, val)
        if p is not None and p.units and p.units != "1" and val is not None:
            units.append(f"{name}: {p.units}")
    attrs["fixed_units"] = "; ".join(units)
    attrs.update(task.attrs(grid))
    return xr.Dataset(data_vars, coords, attrs)


def _cf_attrs(units: str | None, long_name: str) -> dict[str, str]:
    out = {"long_name": long_name} if long_name else {}
    if units is not None:
        out["units"] = units
    return out
