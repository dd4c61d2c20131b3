"""The stable set of the sensitivity ``a``: disjoint open intervals within ``(0, a_max]``.

Every stability answer of the toolkit is a subset of the scanned range ``(0, a_max]`` of ``a``
(:class:`~stability.neutral.StableSet`, :class:`~stability.maps.StabilityPoint`,
:func:`stability.mixed.stable_intervals`). :class:`StableIntervals` is that set as one value:
sorted, disjoint intervals ``(lo, hi)`` and the top of the range ``a_max``. An upper end
``None`` means "stable up to ``a_max``" (the interval ``(lo, a_max]``); an upper end given as a
number at or above ``a_max`` is stored as ``None``, so there is one spelling of "up to the top".

Ends are boundaries of stability (a root on the imaginary axis there), so the intervals are
open: ``lo < a < hi``, and ``lo < a <= a_max`` for an upper end ``None`` (an interval ending at
``a_max`` is taken to reach it: the one point ``a_max`` is not told apart).

The value behaves like the list of ``(lo, hi)`` tuples it replaces (iteration, ``len``,
indexing, ``==`` with such a list), and its JSON form is the one the command lines print: a
list of ``[lo, hi]`` with ``null`` for "up to ``a_max``".

Examples
--------
>>> iv = StableIntervals([(0.5, 1.0), (2.0, None)], a_max=5.0)
>>> iv.critical_a, len(iv), iv == [(0.5, 1.0), (2.0, None)]
(2.0, 2, True)
>>> iv.contains([0.7, 1.5, 5.0]).tolist()
[True, False, True]
>>> iv.intersect(StableIntervals([(0.8, 3.0)], a_max=5.0)).to_json()
[[0.8, 1.0], [2.0, 3.0]]
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator, Sequence
from typing import Any, overload

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["StableIntervals"]


class StableIntervals(Sequence):
    """Sorted, disjoint open intervals of ``a`` within ``(0, a_max]``; immutable.

    Parameters
    ----------
    intervals : iterable of (float, float or None)
        ``(lo, hi)`` pairs in ascending order, ``0 <= lo < hi``, not overlapping (an interval
        may start where the previous one ends: that one point is a boundary, not stable).
        ``hi = None``, or any ``hi >= a_max``, means stable up to ``a_max``; only the last
        interval may reach it. Intervals that are empty (``lo == hi``) or lie above
        ``a_max`` are dropped.
    a_max : float, optional
        Top of the scanned range, 1/s. ``None``: unknown, and an upper end ``None`` then reaches
        without bound.

    Raises
    ------
    ValueError
        An interval with ``lo > hi``, a negative or non-finite end, intervals out of order
        or overlapping, an open-ended interval that is not the last, a bad ``a_max``.

    See Also
    --------
    stability.neutral.StableSet, stability.maps.StabilityPoint, stability.mixed.stable_intervals

    Examples
    --------
    >>> iv = StableIntervals([(1.2, 5.0)], a_max=5.0)   # an upper end at a_max reads as None
    >>> iv
    StableIntervals([(1.2, None)], a_max=5.0)
    >>> lo, hi = iv[0]
    >>> (lo, hi), iv.critical_a, iv.boundaries
    ((1.2, None), 1.2, (1.2,))
    >>> StableIntervals.from_json(iv.to_json(), a_max=5.0) == iv
    True
    """

    __slots__ = ("_iv", "_a_max")

    def __init__(self, intervals: Iterable[Sequence[Any]] = (), a_max: float | None = None) -> None:
        if a_max is not None:
            a_max = float(a_max)
            if not (math.isfinite(a_max) and a_max > 0):
                raise ValueError(f"a_max must be a finite number > 0, got {a_max}")
        out: list[tuple[float, float | None]] = []
        for item in intervals:
            if len(item) != 2:
                raise ValueError(f"an interval is a pair (lo, hi), got {item!r}")
            lo, hi = float(item[0]), None if item[1] is None else float(item[1])
            if not (math.isfinite(lo) and lo >= 0) or (hi is not None and not math.isfinite(hi)):
                raise ValueError(f"interval ends must be finite and >= 0, got ({item[0]}, {item[1]})")
            if hi is not None and a_max is not None and hi >= a_max:
                hi = None  # one spelling of "up to the top of the range"
            if hi is not None and lo > hi:
                raise ValueError(f"interval ({lo}, {hi}) has lo > hi")
            if hi == lo or (hi is None and a_max is not None and lo >= a_max):
                continue  # empty within (0, a_max]
            if out:
                prev_hi = out[-1][1]
                if prev_hi is None:
                    raise ValueError("only the last interval may reach a_max (upper end None)")
                if lo < prev_hi:
                    raise ValueError(f"intervals must be sorted and disjoint: ({lo}, {hi}) starts "
                                     f"below the end {prev_hi} of the previous one")
            out.append((lo, hi))
        self._iv: tuple[tuple[float, float | None], ...] = tuple(out)
        self._a_max = a_max

    # -- construction ----------------------------------------------------------------------
    @classmethod
    def from_json(cls, data: str | Sequence[Sequence[Any]], a_max: float | None = None) -> StableIntervals:
        """Read the JSON form (:meth:`to_json`): a list of ``[lo, hi]`` with ``null`` for
        "up to ``a_max``", or that list as a JSON string.

        Examples
        --------
        >>> StableIntervals.from_json("[[0.5, 1.0], [2.0, null]]", a_max=4.0)
        StableIntervals([(0.5, 1.0), (2.0, None)], a_max=4.0)
        """
        if isinstance(data, (str, bytes)):
            data = json.loads(data)
        return cls(data, a_max)

    @classmethod
    def everything(cls, a_max: float) -> StableIntervals:
        """The whole range ``(0, a_max]``.

        Examples
        --------
        >>> StableIntervals.everything(3.0).contains(3.0)
        True
        """
        return cls([(0.0, None)], a_max)

    def __reduce__(self) -> tuple:
        # the slots are rebuilt through the constructor (which validates)
        return (type(self), (list(self._iv), self._a_max))

    # -- the sequence of (lo, hi) tuples -------------------------------------------------------
    def __len__(self) -> int:
        return len(self._iv)

    def __iter__(self) -> Iterator[tuple[float, float | None]]:
        return iter(self._iv)

    @overload
    def __getitem__(self, index: int) -> tuple[float, float | None]: ...

    @overload
    def __getitem__(self, index: slice) -> StableIntervals: ...

    def __getitem__(self, index):
        if isinstance(index, slice):
            return type(self)(self._iv[index], self._a_max)
        return self._iv[index]

    def __eq__(self, other: object) -> bool:
        if isinstance(other, StableIntervals):
            return self._iv == other._iv and self._a_max == other._a_max
        if isinstance(other, (list, tuple)):
            # the list of tuples this type replaces compares equal to it
            try:
                return self._iv == tuple((x[0], x[1]) for x in other)
            except (TypeError, IndexError):
                return False
        return NotImplemented

    def __hash__(self) -> int:
        return hash((self._iv, self._a_max))

    def __repr__(self) -> str:
        return f"StableIntervals({list(self._iv)!r}, a_max={self._a_max!r})"

    # -- properties ------------------------------------------------------------------------
    @property
    def a_max(self) -> float | None:
        """Top of the scanned range, 1/s (``None``: unknown)."""
        return self._a_max

    @property
    def empty(self) -> bool:
        """Whether no ``a`` in the range is stable."""
        return not self._iv

    @property
    def critical_a(self) -> float | None:
        """The lowest ``a`` from which every ``a`` up to ``a_max`` is stable: the lower end of
        the interval that reaches ``a_max``; ``None`` if there is none.

        Examples
        --------
        >>> StableIntervals([(0.2, 0.9), (1.4, None)], 5.0).critical_a
        1.4
        >>> StableIntervals([(0.2, 0.9)], 5.0).critical_a is None
        True
        """
        if self._iv and self._iv[-1][1] is None:
            return self._iv[-1][0]
        return None

    @property
    def boundaries(self) -> tuple[float, ...]:
        """Every end where stability changes, ascending (an end at ``a = 0`` or at ``a_max``
        is the range's, not a boundary)."""
        return tuple(x for iv in self._iv for x in iv if x is not None and x != 0.0)

    def to_array(self) -> np.ndarray:
        """The intervals as a float array of shape ``(len, 2)``; an upper end ``None`` is
        ``a_max`` (``inf`` when ``a_max`` is unknown).

        Examples
        --------
        >>> StableIntervals([(0.5, 1.0), (2.0, None)], 4.0).to_array().tolist()
        [[0.5, 1.0], [2.0, 4.0]]
        """
        top = math.inf if self._a_max is None else self._a_max
        return np.array([(lo, top if hi is None else hi) for lo, hi in self._iv], dtype=float).reshape(-1, 2)

    def to_json(self) -> list[list[float | None]]:
        """The JSON form the command lines print: ``[[lo, hi], ...]``, ``hi`` ``None``
        (``null``) for "up to ``a_max``". ``a_max`` is not part of it.

        Examples
        --------
        >>> import json
        >>> json.dumps(StableIntervals([(0.5, 1.0), (2.0, None)], 4.0).to_json())
        '[[0.5, 1.0], [2.0, null]]'
        """
        return [[lo, hi] for lo, hi in self._iv]

    # -- set operations ----------------------------------------------------------------------
    def contains(self, a: ArrayLike) -> bool | np.ndarray:
        """Whether ``a`` is stable: ``lo < a < hi`` for some interval (``lo < a <= a_max`` for
        the one reaching ``a_max``). Vectorised over ``a``.

        Examples
        --------
        >>> iv = StableIntervals([(1.0, 2.0), (3.0, None)], a_max=4.0)
        >>> iv.contains(1.5), iv.contains(np.array([1.0, 2.5, 4.0, 4.5])).tolist()
        (True, [False, False, True, False])
        """
        x = np.asarray(a, dtype=float)
        out = np.zeros(x.shape, dtype=bool)
        for lo, hi in self._iv:
            if hi is None:
                out |= (x > lo) & (x <= self._a_max if self._a_max is not None else True)
            else:
                out |= (x > lo) & (x < hi)
        return bool(out) if out.ndim == 0 else out

    def _top(self, other: StableIntervals) -> float | None:
        if self._a_max is None:
            return other._a_max
        if other._a_max is None:
            return self._a_max
        return min(self._a_max, other._a_max)

    def _closed(self) -> list[tuple[float, float]]:
        """Upper ends with ``None`` as ``a_max`` (``inf`` if unknown)."""
        top = math.inf if self._a_max is None else self._a_max
        return [(lo, top if hi is None else hi) for lo, hi in self._iv]

    def intersect(self, other: StableIntervals | Iterable[Sequence[Any]]) -> StableIntervals:
        """The ``a`` stable in both, within the smaller of the two ranges.

        ``other`` may be a plain list of ``(lo, hi)`` pairs, read with this set's ``a_max``.

        Examples
        --------
        >>> a = StableIntervals([(0.5, 2.0), (3.0, None)], 5.0)
        >>> a.intersect([(1.0, 4.0)])
        StableIntervals([(1.0, 2.0), (3.0, 4.0)], a_max=5.0)
        """
        if not isinstance(other, StableIntervals):
            other = type(self)(other, self._a_max)
        a, b = self._closed(), other._closed()
        out, i, j = [], 0, 0
        while i < len(a) and j < len(b):
            lo, hi = max(a[i][0], b[j][0]), min(a[i][1], b[j][1])
            if hi > lo:
                out.append((lo, hi))
            if a[i][1] < b[j][1]:
                i += 1
            else:
                j += 1
        # with two ranges, the smaller one's top is the result's: ends at or above it read None
        return type(self)([(lo, None if math.isinf(hi) else hi) for lo, hi in out], self._top(other))

    def union(self, other: StableIntervals | Iterable[Sequence[Any]]) -> StableIntervals:
        """The ``a`` stable in either; both sets must cover the same range (``a_max``).

        Overlapping intervals merge; intervals that only touch stay apart (the common end is
        a boundary, stable in neither).

        Raises
        ------
        ValueError
            The two sets have different ``a_max``.

        Examples
        --------
        >>> a = StableIntervals([(0.5, 2.0)], 5.0)
        >>> a.union([(1.0, 3.0), (4.0, None)])
        StableIntervals([(0.5, 3.0), (4.0, None)], a_max=5.0)
        """
        if not isinstance(other, StableIntervals):
            other = type(self)(other, self._a_max)
        if self._a_max != other._a_max:
            raise ValueError(f"the union needs one range of a: a_max {self._a_max} and {other._a_max}")
        merged: list[list[float]] = []
        for lo, hi in sorted(self._closed() + other._closed()):
            if merged and lo < merged[-1][1]:
                merged[-1][1] = max(merged[-1][1], hi)
            else:
                merged.append([lo, hi])
        top = math.inf if self._a_max is None else self._a_max
        return type(self)([(lo, None if hi >= top else hi) for lo, hi in merged], self._a_max)
