"""Per-vehicle base laws for the kernel: one compiled branch per distinct law *structure*.

A heterogeneous ring (:class:`stability.vehicles.VehicleRing`) gives every vehicle its own base
law object (:attr:`~stability.vehicles.VehicleRing.laws`, e.g. one per drawn ``v_f``). Laws that
differ only in their numbers (an OVF's ``v_f``, the FVDM's ``lambda_dv``, the IDM's ``T``) share
one structure: the source of the law's own :attr:`stability.CarFollowingModel.scalar` with every
decimal literal replaced by an argument ``_c0, _c1, ...``. The kernel then compiles one function
per structure, and each vehicle carries its structure's index and the literal values of its own
law, parsed from the same text as the scalar function's source (so a vehicle evaluates exactly
the arithmetic of its own ``scalar``). Exponents (``**4.0``) stay part of the structure.

The table is read by :mod:`simulate.kernel` (the compiled dispatcher) and :mod:`simulate.ring`
(the per-vehicle arrays).
"""

from __future__ import annotations

import hashlib
import inspect
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from stability.base import CarFollowingModel

__all__ = ["LawTable", "law_table", "structure"]

# a decimal literal (not part of a name, not an exponent of **)
_FLOAT = re.compile(r"(?<![\w.])(?<!\*\*)(?<!\*\*\()((?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)")
_HEADER = re.compile(r"^def\s+(\w+)\s*\(([^)]*)\):")


def structure(law: CarFollowingModel) -> tuple[str, tuple[float, ...]] | None:
    """The law's structure (its ``scalar`` source with literals as arguments) and the literals.

    Returns ``None`` when the law's source cannot be read or is not one ``def`` of
    ``(h, Delta_v, v, a)``.

    Examples
    --------
    >>> from stability.models import resolve_base
    >>> src, consts = structure(resolve_base("fvdm", ["lambda_dv=0.3"]))
    >>> src.splitlines()[0], consts[0]
    ('def _law(h, Delta_v, v, a, _c0, _c1, _c2, _c3, _c4, _c5, _c6):', 0.3)
    """
    try:
        src = inspect.getsource(law.scalar)
    except (OSError, TypeError):
        return None
    lines = src.strip("\n").splitlines()
    head = _HEADER.match(lines[0]) if lines else None
    if head is None or [s.strip() for s in head.group(2).split(",")] != ["h", "Delta_v", "v", "a"]:
        return None
    body = "\n".join(lines[1:])
    consts: list[float] = []

    def sub(m: re.Match[str]) -> str:
        consts.append(float(m.group(1)))
        return f"_c{len(consts) - 1}"

    body = _FLOAT.sub(sub, body)
    args = ", ".join(["h", "Delta_v", "v", "a", *(f"_c{k}" for k in range(len(consts)))])
    return f"def _law({args}):\n{body}\n", tuple(consts)


@dataclass(frozen=True, eq=False)
class LawTable:
    """The distinct law structures of a set of laws, and each law's structure and literals.

    Attributes
    ----------
    sources : tuple of str
        Source of each structure, a function ``_law{k}(h, Delta_v, v, a, _c0, ...)``.
    functions : tuple of callable
        The same functions, executed (for the uncompiled backend and the in-memory build).
    kind : ndarray of int
        Structure index of each law of the input.
    consts : ndarray, shape (laws, max literals)
        Each law's literals (zero-padded).
    """

    sources: tuple[str, ...]
    functions: tuple[Callable[..., float], ...]
    kind: np.ndarray
    consts: np.ndarray

    @property
    def key(self) -> str:
        """Identifies the compiled dispatcher (the structures' sources)."""
        return hashlib.sha1("\0".join(self.sources).encode()).hexdigest()[:20]

    def dispatcher_source(self) -> str:
        """Source of ``f(h, dv, v, a, i, kind, consts)``: vehicle ``i``'s law, one branch per
        structure."""
        lines = ["def f(h, dv, v, a, i, kind, consts):", "    k = kind[i]"]
        last = len(self.sources) - 1
        for s, src in enumerate(self.sources):
            n = len(_HEADER.match(src).group(2).split(",")) - 4  # type: ignore[union-attr]
            call = f"_law{s}(" + ", ".join(["h", "dv", "v", "a", *(f"consts[i, {c}]" for c in range(n))]) + ")"
            if s < last:
                lines += [f"    if k == {s}:", f"        return {call}"]
            else:
                lines.append(f"    return {call}")
        return "\n".join(lines) + "\n"


def law_table(laws: Sequence[CarFollowingModel]) -> LawTable | None:
    """Group laws by structure (see the module docstring); ``None`` if a law's source cannot be
    read, or its structure does not evaluate exactly as its own ``scalar`` at test points."""
    import math

    sources: list[str] = []
    functions: list[Callable[..., float]] = []
    kind = np.empty(len(laws), dtype=np.int64)
    rows: list[tuple[float, ...]] = []
    for j, law in enumerate(laws):
        st = structure(law)
        if st is None:
            return None
        src, consts = st
        if src not in sources:
            ns: dict = {}
            try:
                exec("from math import *\n" + src, ns)
            except Exception:
                return None
            sources.append(src)
            functions.append(ns["_law"])
        k = sources.index(src)
        g = functions[k]
        for args in ((22.0, 0.0, 10.0, 0.6), (3.0, 1.5, 4.0, 1.1), (60.0, -2.0, 25.0, 0.3)):
            try:
                x, y = g(*args, *consts), law.scalar(*args)
            except Exception:
                return None
            if not (x == y or (math.isnan(x) and math.isnan(y))):
                return None
        kind[j] = k
        rows.append(consts)
    width = max([1, *(len(r) for r in rows)])
    table = np.zeros((len(laws), width))
    for j, r in enumerate(rows):
        table[j, : len(r)] = r
    named = tuple(src.replace("def _law(", f"def _law{k}(", 1) for k, src in enumerate(sources))
    return LawTable(named, tuple(functions), kind, table)
