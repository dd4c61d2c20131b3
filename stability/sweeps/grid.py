"""The grid of a sweep: its parameters, result variables, axes and fixed values.

A :class:`Grid` holds the swept axes (in dimension order) and the fixed parameters; its points
are numbered in C order (the last axis varies fastest). A task declares the parameters it
accepts as :class:`Parameter` objects (type, default, units, bounds) and its results as
:class:`Variable` objects. :func:`parse_values` reads one parameter's values from
command-line text.

Examples
--------
>>> g = Grid.of(p=[0.1, 0.3], delay=[0.0, 0.35, 0.8], h=22.0)
>>> g.shape, g.size, g.names
((2, 3), 6, ('p', 'delay'))
>>> g.points([4])
[{'h': 22.0, 'p': 0.3, 'delay': 0.35}]
>>> g.values_of("delay"), g.values_of("h"), g.values_of("a")
([0.0, 0.35, 0.8], [22.0], [None])
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Parameter", "Variable", "Axis", "Grid", "parse_values"]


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
    values: tuple[Any, ...]

    def __post_init__(self) -> None:
        if not self.values:
            raise ValueError(f"axis {self.name!r} has no values")
        seen: set[Any] = set()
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
    def of(cls, **params: Any) -> Grid:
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
        """The axes' names, in dimension order."""
        return tuple(ax.name for ax in self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        """The number of values of each axis."""
        return tuple(len(ax.values) for ax in self.axes)

    @property
    def size(self) -> int:
        """The number of points (1 without axes)."""
        return int(np.prod(self.shape, dtype=np.int64))

    @property
    def fixed_dict(self) -> dict[str, Any]:
        """The fixed parameters as a dict."""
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

    def values_of(self, name: str) -> list[Any]:
        """The values ``name`` takes: its axis's values, else ``[fixed value]`` (``[None]`` when
        the grid does not set it)."""
        for ax in self.axes:
            if ax.name == name:
                return list(ax.values)
        return [self.fixed_dict.get(name)]


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?inf"


def parse_values(tokens: str | Sequence[str], kind: type = float, name: str = "value",
                 sep: str = ",") -> list[Any]:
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
    out: list[Any] = []
    for token in tokens:
        parts = [t.strip() for t in str(token).split(sep)]
        for part in parts:
            if not part:
                raise ValueError(f"{name} {str(token)!r}: empty value (expected values separated by {sep!r})")
            out.extend(_parse_one(part, kind, name))
    return out


def _parse_one(text: str, kind: type, name: str) -> list[Any]:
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
        return list(range(int(lo), int(hi) + 1))  # (integers: checked above)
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
