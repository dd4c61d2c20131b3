"""Optimal velocity functions ``V(h)``: the paper's cosine OVF and Bando's tanh OVF.

Each function is a SymPy expression in the headway symbol :data:`stability.symbols.h`
(the single definition), with NumPy evaluation and the derivative derived from it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from .symbols import h as _h

__all__ = ["OptimalVelocity", "CosineOVF", "TanhOVF"]


@dataclass(frozen=True)
class OptimalVelocity:
    """An optimal velocity function given by a SymPy expression in ``h``.

    Parameters
    ----------
    expression : sympy.Expr
        ``V(h)`` in m/s as a function of the symbol :data:`stability.symbols.h` (m).
    name : str
        Short label used in reports.
    """

    expression: sp.Expr
    name: str = "V"
    _V: Callable[[np.ndarray], Any] = field(init=False, repr=False, compare=False)
    _dV: Callable[[np.ndarray], Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_V", sp.lambdify(_h, self.expression, "numpy"))
        # Heaviside as NumPy's: SymPy's own printing rewrites it through a Piecewise and
        # simplify, which costs half a second per function
        modules = [{"Heaviside": lambda x, h0=0.5: np.heaviside(x, h0)}, "numpy"]
        object.__setattr__(self, "_dV", sp.lambdify(_h, sp.diff(self.expression, _h), modules))

    def __reduce__(self) -> tuple[type, tuple[Any, ...]]:
        # rebuilt from the constructor's fields: the lambdified functions do not pickle
        return (type(self), tuple(getattr(self, f.name) for f in fields(self) if f.init))

    def __call__(self, headway: ArrayLike) -> np.ndarray:
        """``V(h)`` in m/s (NumPy broadcasting)."""
        return np.asarray(self._V(np.asarray(headway, dtype=float)), dtype=float) + 0.0

    def derivative(self, headway: ArrayLike) -> np.ndarray:
        """``V'(h)`` in 1/s (NumPy broadcasting)."""
        hw = np.asarray(headway, dtype=float)
        return np.broadcast_to(np.asarray(self._dV(hw), dtype=float), hw.shape) + 0.0

    @property
    def sensitive_range(self) -> tuple[float, float]:
        """Headways between which ``V'(h) > 0`` (the non-degenerate range)."""
        return (-np.inf, np.inf)


@dataclass(frozen=True)
class _ParametricOVF(OptimalVelocity):
    """An OVF given by its parameters: a subclass's ``_build()`` returns ``(expression, name)``."""

    expression: sp.Expr = field(init=False)
    name: str = field(init=False)

    def _build(self) -> tuple[sp.Expr, str]:
        raise NotImplementedError

    def __post_init__(self) -> None:
        expression, name = self._build()
        object.__setattr__(self, "expression", expression)
        object.__setattr__(self, "name", name)
        super().__post_init__()


@dataclass(frozen=True)
class CosineOVF(_ParametricOVF):
    """The paper's optimal velocity function (equation ``ch3_ovf1``).

    ``V(h) = v_f/2 (1 - cos(pi (h - h_s)/(h_f - h_s)))`` for ``h_s <= h <= h_f``,
    0 below ``h_s`` and ``v_f`` above ``h_f``.

    Examples
    --------
    >>> V = CosineOVF()
    >>> round(float(V(22.0)), 12), round(float(V.derivative(22.0)), 6)
    (10.0, 1.047198)
    """

    h_s: float = 7.0
    h_f: float = 37.0
    v_f: float = 20.0

    def _build(self) -> tuple[sp.Expr, str]:
        if not self.h_f > self.h_s:
            raise ValueError(f"require h_f > h_s, got h_s={self.h_s}, h_f={self.h_f}")
        if not self.v_f > 0:
            raise ValueError(f"require v_f > 0, got v_f={self.v_f}")
        clipped = sp.Min(sp.Max(_h, sp.Float(self.h_s)), sp.Float(self.h_f))
        expr = self.v_f / 2 * (1 - sp.cos(sp.pi * (clipped - self.h_s) / (self.h_f - self.h_s)))
        return expr, f"cosine OVF (h_s={self.h_s:g}, h_f={self.h_f:g}, v_f={self.v_f:g})"

    @property
    def sensitive_range(self) -> tuple[float, float]:
        return (self.h_s, self.h_f)


@dataclass(frozen=True)
class TanhOVF(_ParametricOVF):
    """Bando et al.'s OVF ``V(h) = V1 + V2 tanh(C1 (h - l_c) - C2)``.

    Defaults are the values fitted by Bando et al. (1998): ``V1 = 6.75`` m/s,
    ``V2 = 7.91`` m/s, ``C1 = 0.13`` 1/m, ``C2 = 1.57``, ``l_c = 5`` m.

    Examples
    --------
    >>> V = TanhOVF()
    >>> round(float(V(25.0)), 3)
    12.872
    """

    V1: float = 6.75
    V2: float = 7.91
    C1: float = 0.13
    C2: float = 1.57
    l_c: float = 5.0

    def _build(self) -> tuple[sp.Expr, str]:
        return self.V1 + self.V2 * sp.tanh(self.C1 * (_h - self.l_c) - self.C2), "tanh OVF (Bando et al. 1998)"
