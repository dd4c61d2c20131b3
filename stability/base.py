"""Base car-following laws ``x'' = f(h, dv, v)``: the model class and Bando's OVM.

A base law is one SymPy expression in the package's symbols :data:`~stability.symbols.h`
(headway), :data:`~stability.symbols.dv` (relative speed) and :data:`~stability.symbols.v`
(own speed), plus the sensitivity :data:`~stability.symbols.a` and any parameters. Both the
stability engine (which differentiates it) and the simulator (which evaluates it) use this one
expression.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property, lru_cache
from typing import Any, cast

import numpy as np
import numpy.typing as npt
import sympy as sp

from .ovf import CosineOVF, OptimalVelocity
from .symbols import Vp, a, dv, h, v

__all__ = ["CarFollowingModel", "ovm", "V_function"]

#: The undefined optimal velocity function used in symbolic templates.
V_function = sp.Function("V")


@dataclass(frozen=True, eq=False)
class CarFollowingModel:
    """A base car-following law ``x'' = f(h, dv, v)``.

    Parameters
    ----------
    acceleration : sympy.Expr
        ``f`` in the symbols ``h``, ``dv``, ``v``, the sensitivity ``a`` and the keys of
        ``parameters``.
    parameters : mapping of sympy.Symbol to float
        Values of every other parameter in ``acceleration``.
    name : str
        Short label.
    ovf : OptimalVelocity, optional
        The optimal velocity function, for models built on one (used for ``V'(h)`` reports and
        the degenerate-headway check).
    template : sympy.Expr, optional
        The same law with the OVF left as the undefined function :data:`V_function`, so that
        symbolic results read ``V'(h)`` instead of the OVF's formula.
    headway_range : (float, float), optional
        Open interval of headways (m) where the model has a non-degenerate steady state; the
        default headway scan of a stability map spans it. Default: the OVF's sensitive range,
        else ``(5, 50)``.

    Examples
    --------
    >>> m = ovm()
    >>> round(float(m.equilibrium_speed(22.0)), 12)
    10.0
    >>> [round(float(x), 6) for x in m.partials(22.0, 0.6)]
    [0.628319, 0.0, -0.6]
    """

    acceleration: sp.Expr
    parameters: Mapping[sp.Symbol, float] = field(default_factory=dict)
    name: str = "custom"
    ovf: OptimalVelocity | None = None
    template: sp.Expr | None = None
    headway_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        allowed = {h, dv, v, a, *self.parameters}
        unknown = self.acceleration.free_symbols - allowed
        if unknown:
            names = ", ".join(sorted(map(str, unknown)))
            raise ValueError(f"acceleration law has symbols without values: {names} "
                             f"(expected h, Delta_v, v, a and the model's parameters)")
        for key, val in self.parameters.items():
            if not np.isfinite(float(val)):
                raise ValueError(f"parameter {key} must be a finite number, got {val}")
        if self.headway_range is not None and not self.headway_range[1] > self.headway_range[0]:
            raise ValueError(f"headway_range needs min < max, got {self.headway_range}")

    def __reduce__(self) -> tuple[type[CarFollowingModel], tuple[Any, ...]]:
        # rebuilt from the fields: the compiled caches (lambdified functions) do not pickle
        return (type(self), tuple(getattr(self, f.name) for f in fields(self)))

    @property
    def default_headway_range(self) -> tuple[float, float]:
        """Headways (m) a stability map scans by default (see ``headway_range``)."""
        if self.headway_range is not None:
            return cast("tuple[float, float]", tuple(map(float, self.headway_range)))
        lo, hi = self.ovf.sensitive_range if self.ovf is not None else (-np.inf, np.inf)
        return (float(lo), float(hi)) if np.isfinite(lo) and np.isfinite(hi) else (5.0, 50.0)

    @cached_property
    def law(self) -> sp.Expr:
        """``f(h, dv, v; a)`` with every parameter but ``a`` substituted."""
        return self.acceleration.subs(dict(self.parameters))

    @cached_property
    def numeric(self) -> Callable[..., Any]:
        """``f(h, dv, v, a)`` as a NumPy function."""
        fn: Callable[..., Any] = sp.lambdify((h, dv, v, a), self.law, "numpy")
        return fn

    @cached_property
    def scalar(self) -> Callable[..., Any]:
        """``f(h, dv, v, a)`` as a plain-float function (``math`` module; numba-compilable)."""
        fn: Callable[..., Any] = sp.lambdify((h, dv, v, a), self.law, "math")
        return fn

    @cached_property
    def _reduced(self) -> tuple[sp.Expr, tuple[sp.Symbol, ...], Callable[[Any], tuple[Any, ...]]]:
        """The law in the fewest symbols: with a template, ``V(h)`` and ``V'(h)`` are stand-in
        symbols filled numerically from the OVF (much cheaper to differentiate and compile)."""
        if self.template is None or self.ovf is None:
            return self.law, (), lambda hw: ()
        Vs, dVs = sp.symbols("_V _dV")
        expr = self.template.subs(dict(self.parameters)).subs(V_function(h), Vs)
        ovf = self.ovf
        return expr, (Vs, dVs), lambda hw: (ovf(hw), ovf.derivative(hw))

    @cached_property
    def _equilibrium(self) -> Callable[..., Any]:
        """``v(h, a, *extra)`` solving ``f(h, 0, v) = 0``: symbolic when the law is linear in
        ``v`` there, else a bracketed numeric root per headway (:func:`_speed_root`)."""
        expr, extra, _ = self._reduced
        f0 = expr.subs(dv, 0)
        if f0.is_polynomial(v) and sp.degree(f0, v) == 1:
            fn: Callable[..., Any] = sp.lambdify((h, a, *extra), sp.solve(sp.Eq(f0, 0), v)[0], "numpy")
            return fn
        g = sp.lambdify((h, v, a, *extra), f0, "math")
        return np.vectorize(lambda x, s, *e: _speed_root(lambda u: g(x, u, s, *e)), otypes=[float])

    def equilibrium_speed(self, headway: npt.ArrayLike, sensitivity: npt.ArrayLike = 1.0) -> npt.NDArray[np.float64]:
        """Speed ``v`` with ``f(h, 0, v) = 0``, m/s (``nan`` where there is none)."""
        hw = np.asarray(headway, dtype=float)
        out = self._equilibrium(hw, sensitivity, *self._reduced[2](hw))
        return np.broadcast_to(np.asarray(out, float), hw.shape) + 0.0

    @cached_property
    def _partials(self) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
        expr, extra, _ = self._reduced
        out = []
        for s in (h, dv, v):
            d = sp.diff(expr, s)
            if extra and s == h:  # chain rule through the stand-in: dV/dh = V'(h)
                d = d + sp.diff(expr, extra[0]) * extra[1]
            out.append(d)
        return tuple(out)

    @cached_property
    def _partials_numeric(self) -> Callable[..., Any]:
        fn: Callable[..., Any] = sp.lambdify((h, dv, v, a, *self._reduced[1]), list(self._partials), "numpy")
        return fn

    def partials(self, headway: npt.ArrayLike, sensitivity: npt.ArrayLike, speed: npt.ArrayLike | None = None,
                 rel_speed: npt.ArrayLike = 0.0) -> tuple[npt.NDArray[np.float64], ...]:
        """``(f_h, f_dv, f_v)`` at headway ``h``, relative speed 0 and the equilibrium speed.

        Parameters
        ----------
        headway, sensitivity : float or array_like
            Broadcast together.
        speed : float or array_like, optional
            Own speed; default the equilibrium speed at ``headway``.
        """
        hw, sens = np.broadcast_arrays(np.asarray(headway, float), np.asarray(sensitivity, float))
        if speed is None:
            speed = self.equilibrium_speed(hw, sens)
        out = self._partials_numeric(hw, rel_speed, speed, sens, *self._reduced[2](hw))
        return tuple(np.broadcast_to(np.asarray(x, dtype=float), hw.shape) + 0.0 for x in out)

    @cached_property
    def symbolic_partials(self) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
        """``(f_h, f_dv, f_v)`` at equilibrium as SymPy expressions (``V'`` as the symbol ``V'``)."""
        law = self.law if self.template is None else self.template.subs(dict(self.parameters))
        out = []
        for s in (h, dv, v):
            d = sp.diff(law, s).subs(sp.Derivative(V_function(h), h), Vp)
            out.append(sp.simplify(d.subs(dv, 0)))
        return tuple(out)

    @cached_property
    def sensitivity_form(self) -> tuple[int, int] | None:
        """``(k, d)`` when the partials at every steady state are polynomials of degree ``d``
        in ``a^(1/k)`` (``k = 1`` or ``2``), else ``None``.

        The OVM and FVDM give ``(1, 1)`` (affine in ``a``); the IDM, whose relative-speed term
        carries ``sqrt(a b)``, gives ``(2, 2)``. It requires a steady state independent of
        ``a``: ``f(h, 0, v) = a^m g(h, v)``-like laws. The neutral-stability solver needs it.
        """
        f0 = self._reduced[0].subs(dv, 0)
        ratio = sp.simplify(f0 / f0.subs(a, 1))
        if f0 == 0 or not ratio.free_symbols <= {a}:
            return None  # the steady state moves with a
        s = sp.Symbol("sigma", positive=True)
        for k in (1, 2):
            parts = [sp.expand(d.subs(a, s**k)) for d in self._partials]
            if all(d.is_polynomial(s) for d in parts):
                return k, int(max(1, *(sp.degree(d, s) if d.has(s) else 0 for d in parts)))
        return None

    @cached_property
    def is_ovm(self) -> bool:
        """Whether the law is Bando's OVM ``a [V(h) - v]`` (the paper's theorems apply)."""
        return self.template is not None and sp.simplify(self.template - a * (V_function(h) - v)) == 0

    @property
    def affine_in_sensitivity(self) -> bool:
        """Whether every partial derivative at the steady state is affine in ``a``."""
        return self.sensitivity_form == (1, 1)

    def slope(self, headway: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """``V'(h)`` of the model's OVF, 1/s (``nan`` for a model without one)."""
        if self.ovf is None:
            return np.full(np.shape(headway), np.nan)
        return self.ovf.derivative(headway)


def _speed_root(g: Callable[[float], float]) -> float:
    """The steady speed: a root of ``g(v) = f(h, 0, v)`` in ``[0, 2^j]``, the first power of two
    where ``g`` is no longer positive (``nan`` if ``g(0) < 0``: no steady motion there)."""
    from scipy.optimize import brentq

    try:
        if not g(0.0) > 0:
            return 0.0 if g(0.0) == 0 else np.nan
        hi = 1.0
        while g(hi) > 0:
            hi *= 2.0
            if hi > 1e6:
                return np.nan
    except (ValueError, ZeroDivisionError, OverflowError):
        return np.nan
    root: float = brentq(g, 0.0, hi, xtol=1e-14, rtol=4 * np.finfo(float).eps)
    return root


@lru_cache(maxsize=64)
def ovm(V: OptimalVelocity | None = None) -> CarFollowingModel:
    """Bando's optimal velocity model ``x'' = a [V(h) - v]`` (paper equation ``ch3_OVM1``).

    Parameters
    ----------
    V : OptimalVelocity, optional
        Default: the paper's :class:`~stability.ovf.CosineOVF` ``(7, 37, 20)``.

    Examples
    --------
    >>> ovm().template
    a*(-v + V(h))
    """
    V = CosineOVF() if V is None else V
    return CarFollowingModel(
        a * (V.expression - v), {}, name="OVM", ovf=V, template=a * (V_function(h) - v)
    )
