"""The chunk store of a sweep, under a content-hash key, so that a sweep can resume.

The store lives next to the output, ``<out>.parts/<key>/``, where ``key`` (:func:`sweep_key`)
is a hash of the task's identity (kind, options), the axes with their values, the fixed
parameters, the variables and the package version. Each finished chunk is one ``chunk-*.npz``
file holding its point indices and values (and the coordinates of its points), written to a
temporary name and renamed (:mod:`stability.io`), so a sweep killed at any moment leaves only
whole chunks. A chunk is trusted only if its arrays match its index (shapes, variables,
coordinates); any other is computed again. Rerunning the same sweep skips the stored points
(with any chunk size); a changed sweep has another key and never sees them. Deleting the
``.parts`` folder after the output is written loses nothing but the ability to skip.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..io import atomic_write
from .grid import Grid, Variable
from .task import SweepTask

__all__ = ["ChunkStore", "MemoryStore", "sweep_key", "describe_sweep", "software", "STORE_SUFFIX"]

#: Suffix of the store folder beside an output file (``sweep.nc`` -> ``sweep.nc.parts``).
STORE_SUFFIX = ".parts"


def software() -> str:
    """``"platoon-stability 0.1.0"``: the package version, part of every sweep's key."""
    try:
        from importlib.metadata import version

        return f"platoon-stability {version('platoon-stability')}"
    except Exception:  # not installed (running from a checkout)
        return "platoon-stability (uninstalled)"


def describe_sweep(task: SweepTask, grid: Grid) -> dict[str, Any]:
    """What determines a prepared sweep's results, as JSON-able data (hashed by :func:`sweep_key`,
    written to the store's ``sweep.json``)."""
    return {"kind": task.kind, "task": task.identity(),
            "axes": [[ax.name, list(ax.values)] for ax in grid.axes],
            "fixed": {k: v for k, v in grid.fixed},
            "variables": [v.name for v in task.variables(grid)],
            "software": software()}


def sweep_key(task: SweepTask, grid: Grid) -> str:
    """Hash (16 hex digits) of a prepared sweep: task identity, axes with values, fixed values,
    variables and package version. Equal sweeps get equal keys in any process.

    Examples
    --------
    >>> from stability.sweeps import Parameter
    >>> class Echo(SweepTask):
    ...     kind = "echo"
    ...     parameters = {"p": Parameter("p", float, 0.3, "1", "a number")}
    ...     def variables(self, grid):
    ...         return [Variable("q", "f8", "1", "p again")]
    >>> t = Echo()
    >>> k1 = sweep_key(t, t.prepare(Grid.of(p=[0.1, 0.3])))
    >>> k1 == sweep_key(t, t.prepare(Grid.of(p=[0.1, 0.3]))), k1 == sweep_key(t, t.prepare(Grid.of(p=[0.1, 0.4])))
    (True, False)
    """
    text = json.dumps(describe_sweep(task, grid), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class ChunkStore:
    """Finished chunks of one sweep: ``<root>/<key>/chunk-FIRST-COUNT.npz`` plus ``sweep.json``.

    Every file holds ``index`` (flat point indices), one array per variable and, when the store
    knows its grid, the coordinate values of its points (``coord.<axis>``, as ``repr`` strings).
    Files are written atomically (:func:`stability.io.atomic_write`), so a crash leaves whole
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

    def __init__(self, root: str | os.PathLike[str], key: str, description: Mapping[str, Any] | None = None,
                 *, grid: Grid | None = None, variables: Sequence[Variable] | None = None) -> None:
        self.root = Path(root)
        self.key = key
        self.path = self.root / key
        self.description = dict(description or {})
        self.grid = grid
        self.variables = list(variables) if variables is not None else None
        self._created: list[Path] = []

    def open(self, fresh: bool = False) -> ChunkStore:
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

    @staticmethod
    def _read(f: Path) -> dict[str, np.ndarray] | None:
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


class MemoryStore:
    """The same interface in memory (a sweep without an output file): nothing is resumable.

    Examples
    --------
    >>> s = MemoryStore().open()
    >>> s.write(np.array([2, 3]), {"y": np.array([4.0, 9.0])})
    >>> s.done(4).tolist(), [c["y"].tolist() for c in s.chunks()]
    ([False, False, False, False], [[4.0, 9.0]])
    """

    def __init__(self) -> None:
        self.path: Path | None = None
        self._data: list[dict[str, np.ndarray]] = []

    def open(self, fresh: bool = False) -> MemoryStore:
        """This store (``fresh``: emptied)."""
        if fresh:
            self._data = []
        return self

    def chunks(self) -> Iterator[dict[str, np.ndarray]]:
        """The chunks written so far."""
        return iter(self._data)

    def done(self, size: int) -> np.ndarray:
        """Nothing counts as done: a sweep in memory starts from scratch."""
        return np.zeros(size, dtype=bool)

    def write(self, indices: np.ndarray, values: Mapping[str, np.ndarray]) -> None:
        """Keep one finished chunk."""
        self._data.append({"index": np.asarray(indices, dtype=np.int64), **values})

    def discard_if_empty(self) -> None:
        """Nothing to remove."""


def _strip(d: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k != "key"}


def _npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    bio = io.BytesIO()
    np.savez(bio, **arrays)  # type: ignore[arg-type]  # (names are str, numpy's stubs disagree)
    return bio.getvalue()
