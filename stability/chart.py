"""Stability charts in any two parameters: D-subdivision curves traced by pseudo-arclength continuation.

A chart is the plane of two parameters ``(x, y)`` (any two of the headway ``h``, the
sensitivity ``a``, the forward and backward communication delays, the smoothing factor ``p``,
the reaction time, or a parameter of the base law), the other parameters held. A root of mode
``theta`` is on the imaginary axis at ``lambda = i omega`` exactly where

    G(omega, x, y) = det P(i omega, theta; x, y) = 0,

two real equations in three unknowns: the crossings of each mode form curves, which are
traced here by pseudo-arclength continuation with Newton's method in ``(omega, x, y)`` (the
arclength includes ``omega``, so turning points and cusps of the projected curves are passed
smoothly), never read off a grid. The curves divide the chart into regions of constant
numbers of unstable roots (the D-subdivision of Neimark); each region is labelled by an
independent count (the argument principle of :class:`~stability.neutral.NeutralSolver`) at
points far from every curve, and the stable regions (no unstable root) are shaded.

Curves by domain:

* **finite ring** (``ring_vehicles=M``): one family per discrete mode ``theta = 2 pi k / m``
  (``kind="mode"``, ``theta`` fixed), and for the real modes ``theta = 0, pi`` the curves where
  a real root passes through 0 (``kind="real"``, ``omega = 0``).
* **continuum** (an infinitely long road, the default): every ``theta`` in ``(0, pi]`` has its
  curves, and together they sweep bands of the chart. What bounds a band is the *envelope* of
  the family (``kind="fold"``): the points where the crossing also solves
  ``Im(conj(G_omega) G_theta) = 0`` (the crossing is stationary in ``theta``), traced in
  ``(omega, theta, x, y)`` with ``theta`` varying along the curve; and the long-wave limit
  ``theta -> 0+`` (``kind="longwave"``): the curve ``lambda_2(x, y) = 0`` of the derived
  criterion (:func:`~stability.criteria.longwave_coefficients`), ``omega = 0``. As in
  :func:`~stability.maps.stability_map`, mode angles below the smallest nonzero angle of the
  continuum grid are left to the long-wave limit; an envelope whose continuation stalls as its
  crossing turns into a long wave ends there (its equations degenerate like ``theta^2``). The
  real modes ``theta = 0, pi`` have their own curves (``kind="mode"``): inside a band they
  are where a mode gains its second unstable root (a complex mode's pair meets its twin's).

Seeds: the crossings on a few one-dimensional slices through the chart, in both directions
(the chart's edges always among them, so that every curve that reaches an edge is found). A
slice along ``a`` uses the existing crossing search of :class:`~stability.neutral.NeutralSolver`;
any other slice finds the zeros of ``G`` in the (frequency, parameter) plane by winding numbers
(the phase of ``G`` followed along the edges of a grid, each edge subdivided until the phase
steps are resolved), refined by Newton's method. On the continuum each slice's crossings are
continued in ``(omega, theta)`` along the slice, and the stationary points of the free
parameter along them seed the envelope curves. A seed that lies on a curve already traced is
skipped (traced curves are deduplicated, so two curves that cross are each traced once and
neither is lost).

Regions: the curves are drawn into a raster; its connected components (four-connected) are the
regions. Each region's count is taken at the point farthest from every curve and, for a region
of at least 2 % of the chart, checked at the point farthest from that one: a region whose
counts disagree has a curve missing, and the chart is then not certified. On a finite ring the
count is the ring's number of unstable roots; on the continuum the largest number of one mode's
unstable roots over the grid of mode angles (2 where a band of waves is unstable at ``pi``,
where the pair of a real mode is).

The charts the paper's readers ask for (``stabchart`` runs the same)::

    from stability import Arrangement, PlatoonModel
    from stability.chart import plot_stable_boundaries, stability_chart

    # the critical delay against a at h = 22 m, platoons of N = 2..6 (continuum)
    charts = [stability_chart(PlatoonModel("twoway"), Arrangement.uniform(N), "delay", "a") for N in range(2, 7)]
    plot_stable_boundaries(charts, [f"N = {N}" for N in range(2, 7)])
    # the critical smoothing factor p against a (forward and backward delay 0.5 s)
    stability_chart(PlatoonModel("twoway", delay=0.5), Arrangement.uniform(4), "p", "a")
    # the forward against the backward delay at a = 0.6
    stability_chart(PlatoonModel("twoway"), Arrangement.uniform(4), "t_df", "t_db", a=0.6)
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import types
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from .arrangement import Arrangement
from .base import CarFollowingModel, V_function
from .command import version
from .delays import DelayMethod
from .linear import Couplings, LinearRing
from .options import default
from .platoon import PlatoonModel
from .roots import ring_modes

if TYPE_CHECKING:  # matplotlib is imported where it draws
    import matplotlib.axes

__all__ = ["CHART_PARAMETERS", "PARAMETER_ALIASES", "ChartAxis", "ChartCurve", "ChartRegion", "StabilityChart",
           "stability_chart", "plot_stability_chart", "plot_stable_boundaries", "parameter_name", "default_range",
           "law_parameters", "CHART_STYLE"]

#: The model's own chart parameters (a base-law parameter is the other kind: :func:`law_parameters`).
CHART_PARAMETERS = ("h", "a", "delay", "delay_bwd", "p", "reaction_delay")

#: Other spellings of the chart parameters (the paper's ``t_df``, ``t_db``; the symbols).
PARAMETER_ALIASES = {"t_df": "delay", "tau_f": "delay", "t_db": "delay_bwd", "tau_b": "delay_bwd",
                     "tau_r": "reaction_delay", "t_r": "reaction_delay"}

_UNITS = {"h": "m", "a": "1/s", "delay": "s", "delay_bwd": "s", "p": "", "reaction_delay": "s"}
_LABELS = {"h": "equilibrium headway $h$ (m)", "a": "sensitivity $a$ (1/s)",
           "delay": r"forward delay $t_{df}$ (s)", "delay_bwd": r"backward delay $t_{db}$ (s)",
           "p": "smoothing factor $p$", "reaction_delay": r"reaction time $\tau_r$ (s)"}
_WORDS = {"h": "headway h", "a": "sensitivity a", "delay": "forward delay t_df", "delay_bwd": "backward delay t_db",
          "p": "smoothing factor p", "reaction_delay": "reaction time tau_r"}
_DELAYS = ("delay", "delay_bwd", "reaction_delay")


# -- parameters ------------------------------------------------------------------------------------

class _FieldSymbol(sp.Symbol):
    """A positive symbol standing for one field of an optimal velocity function while its
    expression is built (it formats like its name, for the function's label)."""

    def __format__(self, spec: str) -> str:
        return str(self)


def _ovf_fields(base: CarFollowingModel) -> dict[str, float]:
    ovf = base.ovf
    if ovf is None or not dataclasses.is_dataclass(ovf):
        return {}
    return {f.name: float(getattr(ovf, f.name)) for f in dataclasses.fields(ovf)
            if f.init and isinstance(getattr(ovf, f.name), (int, float))}


def _ovf_expression(base: CarFollowingModel, name: str) -> tuple[sp.Expr, sp.Symbol] | None:
    """The OVF's expression with field ``name`` as a symbol, or ``None`` where the function
    cannot be built with that field symbolic (e.g. the cosine OVF's kinks ``h_s``, ``h_f``)."""
    ovf = base.ovf
    fields = _ovf_fields(base)
    if ovf is None or name not in fields or not hasattr(type(ovf), "_build"):
        return None
    sym = _FieldSymbol(name, positive=True)
    proxy = types.SimpleNamespace(**{**fields, name: sym})
    try:
        # the function's own construction, with the field as a symbol: its formula stays defined once
        expr = cast(Any, type(ovf))._build(proxy)[0]
    except (TypeError, ValueError, AttributeError):
        return None
    return (expr, sym) if sym in expr.free_symbols else None


def law_parameters(base: CarFollowingModel) -> tuple[str, ...]:
    """The base law's parameters a chart can scan: the law's own (e.g. ``lambda_dv`` of the
    FVDM, ``T`` of the IDM) and the fields of its optimal velocity function that enter it
    smoothly (``v_f`` of the cosine OVF; its kinks ``h_s`` and ``h_f`` are not).

    Examples
    --------
    >>> from stability.models import fvdm
    >>> law_parameters(fvdm())
    ('lambda_dv', 'v_f')
    """
    own = sorted(str(k) for k in base.parameters)
    ovf = [k for k in _ovf_fields(base) if k not in own and _ovf_expression(base, k) is not None]
    return tuple(own + ovf)


def parameter_name(name: str, base: CarFollowingModel) -> str:
    """The canonical name of chart parameter ``name`` (an alias such as ``t_df`` resolved).

    Raises
    ------
    ValueError
        For a name that is neither a chart parameter nor a parameter of the base law.

    Examples
    --------
    >>> from stability.base import ovm
    >>> parameter_name("t_df", ovm()), parameter_name("v_f", ovm())
    ('delay', 'v_f')
    """
    key = PARAMETER_ALIASES.get(name, name)
    if key in CHART_PARAMETERS or key in law_parameters(base):
        return key
    laws = law_parameters(base)
    raise ValueError(f"unknown chart parameter {name!r}: expected one of {', '.join(CHART_PARAMETERS)} "
                     f"(aliases {', '.join(PARAMETER_ALIASES)})"
                     + (f" or a parameter of the {base.name} law: {', '.join(laws)}" if laws else ""))


def _law_value(base: CarFollowingModel, name: str) -> float:
    for k, val in base.parameters.items():
        if str(k) == name:
            return float(val)
    return _ovf_fields(base)[name]


def default_range(name: str, base: CarFollowingModel, a_max: float = 5.0) -> tuple[float, float]:
    """The paper's range of a chart parameter: ``a`` in ``(0, a_max]``, delays in ``[0, 2]`` s,
    ``h`` in the open interval ``(h_s, h_f)`` of the law, ``p`` in ``[0, 1]``; a base-law
    parameter from half to one and a half times its value.

    Examples
    --------
    >>> from stability.base import ovm
    >>> default_range("a", ovm()), default_range("h", ovm()), default_range("v_f", ovm())
    ((0.0, 5.0), (7.0, 37.0), (10.0, 30.0))
    """
    key = parameter_name(name, base)
    if key == "a":
        return 0.0, float(a_max)
    if key in _DELAYS:
        return 0.0, 2.0
    if key == "h":
        lo, hi = base.default_headway_range
        return float(lo), float(hi)
    if key == "p":
        return 0.0, 1.0
    value = _law_value(base, key)
    return (0.5 * value, 1.5 * value) if value > 0 else (1.5 * value, 0.5 * value) if value < 0 else (-1.0, 1.0)


class _LawFamily:
    """The base law's partial derivatives at the steady state with one parameter ``q`` free:
    symbolic once (the law's own template, the OVF as stand-ins ``V(h)``, ``V'(h)``), compiled
    once, then evaluated at any ``(h, a, q)``."""

    def __init__(self, base: CarFollowingModel, name: str) -> None:
        from .symbols import a, dv, h, v

        self.name = name
        q = sp.Symbol("_q")
        own = {str(k): k for k in base.parameters}
        ovf_expr: sp.Expr | None = base.ovf.expression if base.ovf is not None else None
        if name in own:
            sym = own[name]
            others = {k: val for k, val in base.parameters.items() if k != sym}
            law = (base.template if base.template is not None and base.ovf is not None else base.acceleration)
            law = law.subs(others).subs(sym, q)
        else:
            built = _ovf_expression(base, name)
            if built is None or base.template is None:
                raise ValueError(f"{name!r} is not a parameter a chart can scan for the {base.name} law "
                                 f"(expected one of {', '.join(law_parameters(base)) or 'none'})")
            ovf_expr = built[0].subs(built[1], q)
            law = base.template.subs(dict(base.parameters))
        Vs, dVs = sp.symbols("_V _dV")
        templated = base.template is not None and base.ovf is not None
        expr = law.subs(V_function(h), Vs) if templated else law
        dfh = sp.diff(expr, h) + (sp.diff(expr, Vs) * dVs if templated else 0)
        parts = [dfh, sp.diff(expr, dv), sp.diff(expr, v)]
        args = (h, dv, v, a, q, Vs, dVs)
        self._partials = sp.lambdify(args, parts, "numpy")
        f0 = expr.subs(dv, 0)
        self._speed: Callable[..., Any] | None = None
        self._f0 = sp.lambdify((h, v, a, q, Vs), f0, "numpy")
        if f0.is_polynomial(v) and sp.degree(f0, v) == 1:
            self._speed = sp.lambdify((h, a, q, Vs), sp.solve(sp.Eq(f0, 0), v)[0], "numpy")
        modules = [{"Heaviside": lambda x, h0=0.5: np.heaviside(x, h0)}, "numpy"]
        if templated:
            assert ovf_expr is not None
            self._V = sp.lambdify((h, q), ovf_expr, modules)
            self._dV = sp.lambdify((h, q), sp.diff(ovf_expr, h), modules)
        else:
            self._V = self._dV = lambda hw, qq: np.zeros(np.shape(hw))

    def _equilibrium_speed(self, hw: np.ndarray, sens: np.ndarray, q: np.ndarray, V: np.ndarray) -> np.ndarray:
        if self._speed is not None:
            return np.broadcast_to(np.asarray(self._speed(hw, sens, q, V), dtype=float), hw.shape) + 0.0
        # bisection on f(h, 0, v) = 0, v in [0, 2^k]: decreasing in v for a sensible law
        with np.errstate(all="ignore"):
            g0 = np.asarray(self._f0(hw, 0.0 * hw, sens, q, V), dtype=float)
            hi = np.ones_like(hw)
            for _ in range(24):
                more = np.asarray(self._f0(hw, hi, sens, q, V), dtype=float) > 0
                if not more.any():
                    break
                hi = np.where(more, 2 * hi, hi)
            lo = np.zeros_like(hw)
            for _ in range(64):
                mid = 0.5 * (lo + hi)
                pos = np.asarray(self._f0(hw, mid, sens, q, V), dtype=float) > 0
                lo, hi = np.where(pos, mid, lo), np.where(pos, hi, mid)
        out = 0.5 * (lo + hi)
        return np.where(g0 > 0, out, np.where(g0 == 0, 0.0, np.nan))

    def partials(self, hw: np.ndarray, sens: np.ndarray, q: np.ndarray) -> np.ndarray:
        """``(f_h, f_dv, f_v)`` per point, shape ``(N, 3)``."""
        hw, sens, q = np.broadcast_arrays(np.asarray(hw, float), np.asarray(sens, float), np.asarray(q, float))
        with np.errstate(all="ignore"):
            V = np.broadcast_to(np.asarray(self._V(hw, q), dtype=float), hw.shape)
            dV = np.broadcast_to(np.asarray(self._dV(hw, q), dtype=float), hw.shape)
            speed = self._equilibrium_speed(hw, sens, q, V)
            out = self._partials(hw, 0.0 * hw, speed, sens, q, V, dV)
        return np.stack([np.broadcast_to(np.asarray(x, dtype=float), hw.shape) for x in out], axis=-1)


def _with_law_value(base: CarFollowingModel, name: str, value: float) -> CarFollowingModel:
    """The base law with parameter ``name`` set to ``value`` (a law of its own, for the
    one-dimensional solves and the region counts)."""
    from .symbols import h

    for k in base.parameters:
        if str(k) == name:
            return dataclasses.replace(base, parameters={**base.parameters, k: float(value)})
    if base.ovf is None or base.template is None:
        raise ValueError(f"the {base.name} law has no parameter {name!r}")
    V = dataclasses.replace(cast(Any, base.ovf), **{name: float(value)})
    return dataclasses.replace(base, ovf=V, acceleration=base.template.subs(V_function(h), V.expression))


# -- the characteristic function at any point of the chart ------------------------------------------

class _RingView:
    """The couplings of one chart point in the shape :func:`~stability.criteria.longwave_coefficients`
    reads from a :class:`~stability.linear.LinearRing` (``n``, ``reaction_delay``, ``couplings``)."""

    def __init__(self, n: int, couplings: Couplings) -> None:
        self.n = n
        self.reaction_delay = couplings.reaction_delay
        self._couplings = couplings

    def couplings(self, h: float | None = None, a: float | None = None) -> Couplings:
        return self._couplings


#: Points and radius of the circles on which the derivatives of ``det P`` in ``lambda`` and
#: ``theta`` are taken (:meth:`_System.fold`): the error falls like ``radius^points``.
_CAUCHY_POINTS, _CAUCHY_RADIUS = 6, 1e-4


class _System:
    """``det P(i omega, theta)`` at any point ``(x, y)`` of the chart, batched over points.

    The couplings come from the engine's own linearization (:meth:`.LinearRing.couplings`) of
    the model with distinct placeholder delays (so that each coupling's delay is known) at two
    smoothing factors (the weights ``1 + p`` and ``-p`` are affine in ``p``); each point then
    only fills in its partial derivatives, delays and ``p``.
    """

    def __init__(self, model: PlatoonModel, arrangement: Arrangement, names: tuple[str, str],
                 fixed: dict[str, float | None], method: DelayMethod) -> None:
        self.model, self.arrangement, self.names = model, arrangement, names
        self.fixed = fixed
        self.method = method
        base = model.base
        law = [nm for nm in names if nm not in CHART_PARAMETERS]
        self.law_name = law[0] if law else None
        self.law = _LawFamily(base, self.law_name) if self.law_name else None
        self.n = arrangement.size

        def template(p: float) -> list[Couplings]:
            m = dataclasses.replace(model, p=p, delay=1.0, delay_bwd=2.0, reaction_delay=0.0)
            ring = LinearRing(m, arrangement)
            if not ring.common_point:
                raise ValueError("a chart needs every term linearized at one point: delays on whole headways "
                                 "(--delay-target headway)")
            out = []
            for k in range(3):
                unit = np.zeros((1, 3))
                unit[0, k] = 1.0
                out.append(ring.couplings(partials=unit))
            return out

        c1, c2 = template(1.0), template(2.0)
        ref = c1[0]
        for c in (*c1, *c2):
            if not all(np.array_equal(getattr(c, f), getattr(ref, f)) for f in ("row", "col", "shift", "lag", "order")):
                raise RuntimeError("internal: the couplings' structure changes with p")
        self.row, self.col, self.shift, self.order = ref.row, ref.col, ref.shift, ref.order
        self.lag_class = np.rint(ref.lag).astype(int)  # 0: none, 1: forward, 2: backward
        if not np.array_equal(self.lag_class, ref.lag):
            raise RuntimeError("internal: unexpected coupling delays")
        k1 = np.stack([c.coefficient for c in c1])  # (3, E): one nonzero partial per coupling
        k2 = np.stack([c.coefficient for c in c2])
        self.pidx = np.argmax(np.abs(k1), axis=0)
        self.f1 = k1.sum(axis=0)
        self.df = k2.sum(axis=0) - self.f1
        E = self.row.size
        self.scatter = np.zeros((E, self.n * self.n))
        self.scatter[np.arange(E), self.row * self.n + self.col] = 1.0
        self._laws: dict[float, CarFollowingModel] = {}
        for nm in names:
            if nm == "p" and model.connection != "twoway":
                raise ValueError(f"p has no effect with --model {model.connection}: only the two-way connection "
                                 f"has a backward term")
            if nm == "delay" and not np.any(self.lag_class == 1):
                raise ValueError(f"the forward delay has no effect with --model {model.connection} (no "
                                 f"communication between CAV platoons)")
            if nm == "delay_bwd" and not np.any(self.lag_class == 2):
                raise ValueError(f"the backward delay has no effect with --model {model.connection} (no "
                                 f"backward term)")

    # -- values at points ----------------------------------------------------------------------
    def values(self, x: np.ndarray, y: np.ndarray) -> dict[str, np.ndarray]:
        """Every parameter's value at points ``(x, y)``."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        vals = {k: np.full(x.shape, float(v)) for k, v in self.fixed.items() if v is not None}
        vals[self.names[0]], vals[self.names[1]] = x, y
        if "delay_bwd" not in self.names and self.fixed.get("delay_bwd") is None:
            vals["delay_bwd"] = vals["delay"]
        return vals

    @cached_property
    def _sensitivity_polynomial(self) -> tuple[int, np.ndarray] | None:
        """With the headway and the law held: the partials as a polynomial in ``sigma = a^(1/k)``
        (:attr:`.CarFollowingModel.sensitivity_form`), coefficients of shape ``(d + 1, 3)``,
        interpolated exactly at ``sigma = 1, ..., d + 1``; ``None`` otherwise."""
        form = self.model.base.sensitivity_form
        if self.law is not None or "h" in self.names or form is None:
            return None
        k, d = form
        nodes = np.arange(1.0, d + 2)
        h = np.full(nodes.size, float(cast(float, self.fixed["h"])))
        vals = np.stack(self.model.base.partials(h, nodes**k), axis=-1)
        return k, np.linalg.solve(np.vander(nodes, increasing=True), vals)

    def partials(self, vals: dict[str, np.ndarray]) -> np.ndarray:
        """``(f_h, f_dv, f_v)`` per point, shape ``(N, 3)``."""
        if self.law is not None:
            assert self.law_name is not None
            return self.law.partials(vals["h"], vals["a"], vals[self.law_name])
        poly = self._sensitivity_polynomial
        if poly is not None:  # the common case: one headway, the law's own form in a
            k, C = poly
            sigma = vals["a"] ** (1.0 / k)
            return cast(np.ndarray, (sigma[:, None] ** np.arange(C.shape[0])[None, :]) @ C)
        return np.stack(self.model.base.partials(vals["h"], vals["a"]), axis=-1)

    def couplings(self, vals: dict[str, np.ndarray], pv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Coefficients and delays of every coupling per point, shapes ``(N, E)``."""
        p = vals["p"] if self.model.connection == "twoway" else np.zeros_like(vals["h"])
        coef = (self.f1[None, :] + (p[:, None] - 1.0) * self.df[None, :]) * pv[:, self.pidx]
        taus = np.stack([np.zeros_like(p), vals["delay"], vals["delay_bwd"]], axis=-1)
        return coef, taus[:, self.lag_class]

    def ring_view(self, x: float, y: float) -> _RingView:
        """The couplings at one point, for the long-wave expansion."""
        vals = self.values(np.array([x]), np.array([y]))
        coef, lag = self.couplings(vals, self.partials(vals))
        cp = Couplings(self.row.copy(), self.col.copy(), self.shift.copy(), lag[0], self.order.copy(), coef[0],
                       float(vals["reaction_delay"][0]))
        return _RingView(self.n, cp)

    @cached_property
    def _groups(self) -> list[tuple[int, int]]:
        """The (delay, order) classes of the couplings: each is one matrix times ``lambda^order E(lambda)``."""
        return sorted(set(zip(self.lag_class.tolist(), self.order.tolist())))

    @cached_property
    def _shifts(self) -> tuple[np.ndarray, np.ndarray]:
        """The distinct cell shifts of the couplings and each coupling's index among them."""
        shifts, index = np.unique(self.shift, return_inverse=True)
        return shifts.astype(float), index.ravel()

    @cached_property
    def _group_scatter(self) -> np.ndarray:
        """Coupling ``e`` into entry ``(row, col)`` of its group's matrix: shape ``(E, groups * n * n)``."""
        nn = self.n * self.n
        S = np.zeros((self.row.size, len(self._groups) * nn))
        index = {key: k for k, key in enumerate(self._groups)}
        for e in range(self.row.size):
            g = index[(int(self.lag_class[e]), int(self.order[e]))]
            S[e, g * nn + self.row[e] * self.n + self.col[e]] = 1.0
        return S

    def _matrices(self, theta: np.ndarray, vals: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Per point, the matrix of each coupling group (shape ``(N, groups, n, n)``) and the
        delays ``[0, tau_f, tau_b]`` (shape ``(N, 3)``)."""
        coef, _ = self.couplings(vals, self.partials(vals))
        # theta may be complex: the derivatives in theta are taken on a circle in the complex plane
        shifts, index = self._shifts
        coef = coef * np.exp(1j * np.asarray(theta).reshape(-1, 1) * shifts[None, :])[:, index]
        N = coef.shape[0]
        S = self._group_scatter
        M = coef.real @ S + 1j * (coef.imag @ S)  # (a complex-by-real product is no BLAS call)
        taus = np.stack([np.zeros(N), vals["delay"], vals["delay_bwd"]], axis=-1)
        return M.reshape(N, len(self._groups), self.n, self.n), taus

    @cached_property
    def _group_delay(self) -> tuple[np.ndarray, np.ndarray]:
        """Each coupling group's delay class and order."""
        return (np.array([c for c, _ in self._groups], dtype=int), np.array([o for _, o in self._groups], dtype=int))

    def _assemble(self, lam: np.ndarray, M: np.ndarray, taus: np.ndarray, tr: np.ndarray) -> np.ndarray:
        """``P = lambda^2 I - E_r sum_g lambda^o_g E_g M_g``; ``lam`` broadcast against the leading
        axes of ``M`` (without its group and matrix axes)."""
        lam = np.asarray(lam, dtype=complex)
        cls, order = self._group_delay
        # Pade and Taylor treatments of exp(-lambda tau) are functions of lambda tau (1 at tau = 0)
        E = self.method.factor(lam[..., None] * taus, 1.0)
        W = E[..., cls] * np.where(order == 1, lam[..., None], 1.0)
        W = W * self.method.factor(lam * tr, 1.0)[..., None]
        P = -(W[..., None, None] * M).sum(axis=-3)
        idx = np.arange(self.n)
        P[..., idx, idx] += (lam**2)[..., None]
        return cast(np.ndarray, P)

    def det(self, lam: ArrayLike, theta: ArrayLike, x: ArrayLike, y: ArrayLike) -> np.ndarray:
        """``det P(lam, theta)`` at points ``(x, y)``, all arrays broadcast to one shape."""
        lam, theta, x, y = np.broadcast_arrays(np.asarray(lam, dtype=complex), np.asarray(theta),
                                               np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = lam.shape
        vals = self.values(x.ravel(), y.ravel())
        M, taus = self._matrices(theta.ravel(), vals)
        P = self._assemble(lam.ravel(), M, taus, vals["reaction_delay"])
        return cast(np.ndarray, np.linalg.det(P).reshape(shape))

    def det_grid(self, lam: np.ndarray, theta: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``det P`` on the grid of points ``(x, y)`` (shape ``(T,)``) times values ``lam``
        (shape ``(W,)``): shape ``(T, W)``; the couplings are formed once per point."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        vals = self.values(x.ravel(), y.ravel())
        M, taus = self._matrices(np.full(x.size, float(theta)), vals)
        lam = np.asarray(lam, dtype=complex)[None, :]
        P = self._assemble(lam, M[:, None], taus[:, None, :], vals["reaction_delay"][:, None])
        return cast(np.ndarray, np.linalg.det(P))

    def g(self, omega: ArrayLike, theta: ArrayLike, x: ArrayLike, y: ArrayLike, deflate: bool = False) -> np.ndarray:
        """``det P(i omega)`` scaled by ``(1 + omega^2)^-n`` (its growth), deflated by ``lambda``
        at ``theta = 0`` when asked (the translation root)."""
        omega = np.asarray(omega, dtype=float)
        lam = 1j * omega
        out = self.det(lam, theta, x, y) / (1.0 + omega**2) ** self.n
        return cast(np.ndarray, out / lam if deflate else out)

    def real_root(self, theta: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Real mode ``theta``: ``det P(0)`` (``pi``) or its slope at 0 (``theta = 0``, whose
        ``det P(0)`` vanishes with the translation root); zero where a real root passes 0."""
        if theta == 0.0:
            eps = 1e-6
            d = (self.det(eps, 0.0, x, y) - self.det(-eps, 0.0, x, y)) / (2 * eps)
        else:
            d = self.det(0.0, theta, x, y)
        return cast(np.ndarray, d.real)

    def fold(self, omega: np.ndarray, theta: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``G`` and the envelope condition ``Im(conj(G_omega) G_theta) / (|G_omega| |G_theta|)``
        (zero where the crossing is stationary in ``theta``) at each point.

        ``det P`` is analytic in ``lambda`` and in ``theta``: both derivatives come from values
        on small circles in the complex planes (Cauchy's formula, exact to rounding), so that
        the condition itself can be differentiated numerically."""
        omega, theta, x, y = (np.asarray(v, dtype=float).ravel() for v in np.broadcast_arrays(omega, theta, x, y))
        N = omega.size
        ring = np.exp(2j * np.pi * np.arange(_CAUCHY_POINTS) / _CAUCHY_POINTS)
        r_lam = _CAUCHY_RADIUS * (1.0 + np.abs(omega))
        lam = (1j * omega)[None, :] + r_lam[None, :] * ring[:, None]
        th = theta[None, :] + _CAUCHY_RADIUS * ring[:, None]
        K = _CAUCHY_POINTS
        d = self.det(np.concatenate((lam.ravel(), np.tile(1j * omega, K), 1j * omega)),
                     np.concatenate((np.tile(theta, K), th.ravel(), theta)),
                     np.tile(x, 2 * K + 1), np.tile(y, 2 * K + 1))
        dl = (d[:K * N].reshape(K, N) * ring.conj()[:, None]).mean(axis=0) / r_lam
        dt = (d[K * N:2 * K * N].reshape(K, N) * ring.conj()[:, None]).mean(axis=0) / _CAUCHY_RADIUS
        g = d[2 * K * N:] / (1.0 + omega**2) ** self.n
        gw = 1j * dl
        with np.errstate(all="ignore"):
            phi = (np.conj(gw) * dt).imag / (np.abs(gw) * np.abs(dt))
        return g, phi

    def longwave(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``lambda_2`` of the long-wave expansion per point (stable where positive)."""
        from .criteria import longwave_coefficients

        out = np.empty(np.size(x))
        for k, (xx, yy) in enumerate(zip(np.ravel(x), np.ravel(y))):
            vals = self.values(np.array([xx]), np.array([yy]))
            try:
                view = self.ring_view(float(xx), float(yy))
                out[k] = longwave_coefficients(cast(LinearRing, view), float(vals["h"][0]), float(vals["a"][0]),
                                               self.method)[1]
            except (np.linalg.LinAlgError, ValueError, ZeroDivisionError):
                out[k] = np.nan
        return out

    def frequency_bound(self, x: np.ndarray, y: np.ndarray) -> float:
        """A bound on the frequency of every crossing at points ``(x, y)``: beyond it ``P`` is
        diagonally dominant on the imaginary axis (each delay factor there has modulus 1, the
        first-order Taylor factor ``|1 - i omega tau|``)."""
        vals = self.values(x, y)
        coef, lag = self.couplings(vals, self.partials(vals))
        mag = np.abs(coef)
        tr = vals["reaction_delay"]
        worst = 0.0
        taylor = self.method.kind == "taylor"
        for i in range(self.n):
            sel = self.row == i
            for k in range(mag.shape[0]):
                # |omega|^2 > sum_e |c_e| |omega|^order (|E_e|) |E_r|: solve on a grid of |omega|
                w = np.geomspace(1e-3, 1e4, 400)
                E = np.sqrt(1 + (w[:, None] * lag[k, sel]) ** 2) if taylor else 1.0
                Er = np.sqrt(1 + (w * tr[k]) ** 2) if taylor else 1.0
                rhs = (mag[k, sel] * np.where(self.order[sel] == 1, w[:, None], 1.0) * E).sum(axis=1) * Er
                dominated = w**2 > rhs
                if not dominated[-1]:
                    raise ValueError("with the first-order Taylor treatment the characteristic roots escape to "
                                     "infinity here; use --delay-method exact or pade:K")
                last_bad = np.flatnonzero(~dominated)
                worst = max(worst, float(w[last_bad[-1] + 1]) if last_bad.size else 1e-3)
        return 1.05 * worst + 0.05

    def law_at(self, value: float) -> CarFollowingModel:
        """The base law with the scanned law parameter at ``value`` (cached)."""
        assert self.law_name is not None
        key = float(value)
        if key not in self._laws:
            if len(self._laws) > 64:
                self._laws.clear()
            self._laws[key] = _with_law_value(self.model.base, self.law_name, key)
        return self._laws[key]

    def model_at(self, x: float, y: float) -> tuple[PlatoonModel, float, float]:
        """The model, headway and sensitivity at one point of the chart."""
        vals = {k: float(v[0]) for k, v in self.values(np.array([x]), np.array([y])).items()}
        base = self.model.base if self.law_name is None else self.law_at(vals[self.law_name])
        delay_bwd = vals["delay_bwd"]
        m = dataclasses.replace(self.model, base=base, p=vals["p"], delay=vals["delay"], delay_bwd=delay_bwd,
                                reaction_delay=vals["reaction_delay"])
        return m, vals["h"], vals["a"]


# -- pseudo-arclength continuation ----------------------------------------------------------------

#: Continuum: below this mode angle (and frequency) a crossing is the long-wave limit's, left to
#: the curve ``lambda_2 = 0``; the frequency below which a branch counts as a long wave.
_LONGWAVE_OMEGA = 0.05


@dataclass
class _Problem:
    """Curves ``residual(u) = 0`` (``m`` unknowns, ``m - 1`` equations) in scaled coordinates
    ``z = (u - offset) / scale``: the chart's axes span ``[0, 1]`` (``box``), the frequency
    stays ``>= 0`` for a real mode (``nonneg``), and on the continuum a long wave stops at the
    smallest mode angle (``theta_index``, ``omega_index``)."""

    residual: Callable[[np.ndarray], np.ndarray]
    offset: np.ndarray
    scale: np.ndarray
    box: tuple[int, ...] = ()
    nonneg: tuple[int, ...] = ()
    theta_index: int | None = None
    omega_index: int | None = None
    theta_min: float = 0.0
    #: fourth-order differences for the Jacobian: the envelope's equations turn ill-conditioned
    #: towards long waves (like theta^2), where second-order differences are too coarse
    fourth_order: bool = False

    def physical(self, z: np.ndarray) -> np.ndarray:
        return cast(np.ndarray, self.offset + self.scale * z)

    def scaled(self, u: np.ndarray) -> np.ndarray:
        return cast(np.ndarray, (np.asarray(u, dtype=float) - self.offset) / self.scale)

    def evaluate(self, Z: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            return np.asarray(self.residual(self.physical(np.atleast_2d(Z))), dtype=float)

    def jacobian(self, z: np.ndarray, step: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Residual and its Jacobian at ``z`` by central differences (second order, or fourth
        with ``fourth_order``), in one batched evaluation."""
        m = z.size
        if not self.fourth_order:
            h = 1e-6 if step is None else step
            eye = np.eye(m) * h
            R = self.evaluate(np.vstack((z[None, :], z + eye, z - eye)))
            return R[0], (R[1:m + 1] - R[m + 1:]).T / (2 * h)
        h = 3e-4 if step is None else step
        eye = np.eye(m) * h
        R = self.evaluate(np.vstack((z[None, :], z + eye, z - eye, z + 2 * eye, z - 2 * eye)))
        p1, m1, p2, m2 = R[1:m + 1], R[m + 1:2 * m + 1], R[2 * m + 1:3 * m + 1], R[3 * m + 1:]
        return R[0], (8 * (p1 - m1) - (p2 - m2)).T / (12 * h)

    def limits(self, z: np.ndarray) -> np.ndarray:
        """Values that are ``>= 0`` inside the domain."""
        vals = [z[i] for i in self.box] + [1.0 - z[i] for i in self.box]
        vals += [self.physical(z)[i] for i in self.nonneg]
        return np.array(vals)

    def limit_function(self, j: int) -> Callable[[np.ndarray], float]:
        nb = len(self.box)
        if j < nb:
            return lambda z: float(z[self.box[j]])
        if j < 2 * nb:
            return lambda z: float(1.0 - z[self.box[j - nb]])
        i = self.nonneg[j - 2 * nb]
        return lambda z: float(self.physical(z)[i])

    def angle(self, z: np.ndarray) -> float:
        """The mode angle wrapped to ``(-pi, pi]``."""
        assert self.theta_index is not None
        th = float(self.physical(z)[self.theta_index])
        return th - 2 * np.pi * np.round(th / (2 * np.pi))

    def is_long_wave(self, z: np.ndarray) -> bool:
        return self.omega_index is not None and abs(float(self.physical(z)[self.omega_index])) < _LONGWAVE_OMEGA


def _null_vector(J: np.ndarray) -> np.ndarray:
    return cast(np.ndarray, np.linalg.svd(J)[2][-1])


def _newton(prob: _Problem, z0: np.ndarray, extra: Callable[[np.ndarray], tuple[float, np.ndarray]] | None,
            iterations: int = 12, tol: float = 1e-11,
            chord: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int] | None:
    """Newton's method on ``residual(z) = 0`` plus one scalar equation ``extra(z) = (value, gradient)``
    (or none, for a square system); returns the point, the Jacobian there and the iterations.

    With ``chord`` (a Jacobian near ``z0``, e.g. the last point's on a curve) it is the chord
    method: that matrix throughout, only residuals evaluated, and a fresh Jacobian at the end."""
    z = z0.copy()
    for it in range(iterations):
        if chord is None:
            F, J = prob.jacobian(z)
        else:
            F, J = prob.evaluate(z[None, :])[0], chord
        if not (np.all(np.isfinite(F)) and np.all(np.isfinite(J))):
            return None
        A, b = J, -F
        if extra is not None:
            val, grad = extra(z)
            A, b = np.vstack((J, grad)), np.append(b, -val)
        try:
            dz = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(dz)):
            return None
        z = z + dz
        if np.max(np.abs(dz)) < tol:
            if chord is not None:
                J = prob.jacobian(z)[1]
                if not np.all(np.isfinite(J)):
                    return None
            return z, J, it + 1
    return None


def _gradient(f: Callable[[np.ndarray], float], z: np.ndarray, step: float = 1e-7) -> np.ndarray:
    eye = np.eye(z.size) * step
    return np.array([(f(z + e) - f(z - e)) / (2 * step) for e in eye])


def _constraint(f: Callable[[np.ndarray], float]) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
    return lambda z: (f(z), _gradient(f, z))


def _hyperplane(zp: np.ndarray, t: np.ndarray) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
    """The arclength condition: the corrector stays on the hyperplane through ``zp`` normal to ``t``."""
    return lambda q: (float(t @ (q - zp)), t)


def _coordinate(i: int, target: float) -> Callable[[np.ndarray], float]:
    """The condition ``z[i] = target`` (a curve's end on an edge, or its point on a line)."""
    return lambda q: float(q[i] - target)


@dataclass
class _Trace:
    """One traced curve: its points (scaled coordinates) and why each end stopped
    (``edge``: the chart's edge, ``loop``: closed, ``omega0``: a real mode's pair meets on the
    real axis, ``longwave``: the smallest mode angle, ``failed``, ``steps``)."""

    z: np.ndarray
    ends: tuple[str, str]


def _near_long_wave(prob: _Problem, z: np.ndarray) -> bool:
    """A long wave: a small mode angle and a crossing frequency at most about the long waves'
    (twice the angle, rad/s per rad). Where an envelope of the long waves' crossings meets the
    long-wave curve its equations degenerate (their dependence on the chart's parameters falls
    like theta^2), so that its continuation stalls there: that end is the long-wave curve's."""
    if prob.theta_index is None or prob.omega_index is None:
        return False
    ang = abs(prob.angle(z))
    return ang < 0.3 and abs(float(prob.physical(z)[prob.omega_index])) < max(_LONGWAVE_OMEGA, 2 * ang)


def _march(prob: _Problem, z0: np.ndarray, t0: np.ndarray, ds0: float, ds_max: float,
           max_steps: int, tol: float = 1e-10) -> tuple[list[np.ndarray], str]:
    pts = [z0]
    z, t, ds = z0, t0, ds0
    J_last = prob.jacobian(z0)[1]
    far = 0.0
    side = 1.0
    if prob.theta_index is not None:
        side = float(np.sign(prob.angle(z0))) or 1.0
    for _ in range(max_steps):
        zp = z + ds * t
        got = _newton(prob, zp, _hyperplane(zp, t), iterations=10, tol=tol, chord=J_last)
        if got is None or np.linalg.norm(got[0] - z) > 2.5 * ds:
            ds *= 0.5
            if ds < 1e-4 and _near_long_wave(prob, z):
                # the envelope of long waves degenerates as theta -> 0 (its equations vanish like
                # theta^2): the long-wave curve takes over
                return pts, "longwave"
            if ds < 1e-7:
                return pts, "failed"
            continue
        zn, J, its = got
        tn = _null_vector(J)
        if tn @ t < 0:
            tn = -tn
        cos = float(np.clip(tn @ t, -1.0, 1.0))
        if cos < math.cos(0.3) and ds > 1e-5:
            ds *= 0.5
            continue
        # leaving the domain: the exact point on its boundary ends the curve
        lim, lim_new = prob.limits(z), prob.limits(zn)
        out = np.flatnonzero(lim_new < 0)
        if out.size:
            j = int(out[np.argmin(lim_new[out] / np.maximum(lim[out] - lim_new[out], 1e-300))])
            f = prob.limit_function(j)
            s = lim[j] / (lim[j] - lim_new[j])
            got = _newton(prob, z + s * (zn - z), _constraint(f))
            pts.append(got[0] if got is not None else z + s * (zn - z))
            return pts, "edge" if j < 2 * len(prob.box) else "omega0"
        if prob.theta_index is not None and (prob.is_long_wave(zn) or prob.is_long_wave(z)):
            ang = prob.angle(zn)
            if abs(ang) < prob.theta_min or (abs(ang) < np.pi / 2 and np.sign(ang) != side):
                k = np.round(float(prob.physical(z)[prob.theta_index]) / (2 * np.pi))
                target = (2 * np.pi * k + side * prob.theta_min - prob.offset[prob.theta_index]) \
                    / prob.scale[prob.theta_index]
                i = prob.theta_index
                got = _newton(prob, zn, _constraint(_coordinate(i, target)))
                if got is not None:
                    pts.append(got[0])
                return pts, "longwave"
        if prob.theta_index is not None:
            ang = prob.angle(zn)
            if abs(ang) < np.pi / 2:
                side = float(np.sign(ang)) or side
        pts.append(zn)
        far = max(far, float(np.linalg.norm(zn - z0)))
        if far > 4 * ds_max and np.linalg.norm(zn - z0) < 1.2 * ds and len(pts) > 6:
            pts.append(z0)
            return pts, "loop"
        z, t, J_last = zn, tn, J
        if its <= 8 and cos > math.cos(0.1):
            ds = min(1.5 * ds, ds_max)
    return pts, "steps"


def _trace(prob: _Problem, u0: np.ndarray, ds0: float = 0.004, ds_max: float = 0.025,
           max_steps: int = 2000, tol: float = 1e-10) -> _Trace | None:
    """Trace the curve through ``u0`` (physical coordinates) both ways; ``None`` if ``u0`` does
    not converge onto a curve."""
    z0 = prob.scaled(u0)
    F, J = prob.jacobian(z0)
    t0 = _null_vector(J)
    got = _newton(prob, z0, lambda q: (float(t0 @ (q - z0)), t0))
    if got is None:
        return None
    z0, J, _ = got
    if np.any(prob.limits(z0) < -1e-9):
        return None
    t0 = _null_vector(J)
    fwd, end_f = _march(prob, z0, t0, ds0, ds_max, max_steps, tol)
    if end_f == "loop":
        return _Trace(np.array(fwd), ("loop", "loop"))
    bwd, end_b = _march(prob, z0, -t0, ds0, ds_max, max_steps, tol)
    return _Trace(np.array(bwd[::-1] + fwd[1:]), (end_b, end_f))


def _segment_distance(points: np.ndarray, z: np.ndarray) -> float:
    """Distance from ``z`` to the polyline ``points`` (rows), in scaled coordinates."""
    if len(points) == 1:
        return float(np.linalg.norm(points[0] - z))
    a, b = points[:-1], points[1:]
    d = b - a
    s = np.clip(np.einsum("ij,ij->i", z - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + s[:, None] * d - z, axis=1)))


# -- seeds: crossings on one-dimensional slices ----------------------------------------------------

def _wrap(x: np.ndarray) -> np.ndarray:
    out: np.ndarray = x - 2 * np.pi * np.rint(x / (2 * np.pi))
    return out


def _resolved_steps(f: Callable[[np.ndarray], np.ndarray], a: np.ndarray, b: np.ndarray, fa: np.ndarray,
                    fb: np.ndarray, depth: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Change of ``arg f`` along straight edges ``a -> b`` (points as complex ``omega + i t``),
    subdivided where a step turns by more than ``pi/3``; returns the changes and whether each
    edge resolved."""
    total = _wrap(np.angle(fb) - np.angle(fa))
    ok = np.ones(a.size, dtype=bool)
    todo = np.flatnonzero(~(np.abs(total) < np.pi / 3))
    s = np.linspace(0.0, 1.0, 9)
    seg_a, seg_b, owner = a[todo], b[todo], todo
    seg_fa, seg_fb = fa[todo], fb[todo]
    total[todo] = 0.0
    for level in range(depth + 1):
        if owner.size == 0:
            break
        pts = seg_a[:, None] + s[None, :] * (seg_b - seg_a)[:, None]
        val = f(pts[:, 1:-1].ravel()).reshape(pts.shape[0], -1)
        val = np.concatenate((seg_fa[:, None], val, seg_fb[:, None]), axis=1)
        steps = _wrap(np.diff(np.angle(val), axis=1))
        bad = ~(np.abs(steps) < np.pi / 3)
        np.add.at(total, owner, np.where(bad, 0.0, steps).sum(axis=1))
        r, c = np.nonzero(bad)
        if level == depth:
            ok[np.unique(owner[r])] = False
            break
        seg_a, seg_b, owner = pts[r, c], pts[r, c + 1], owner[r]
        seg_fa, seg_fb = val[r, c], val[r, c + 1]
    return total, ok


def _zeros_in_plane(g: Callable[[np.ndarray, np.ndarray], np.ndarray], omega: np.ndarray, t: np.ndarray,
                    newton: Callable[[float, float], tuple[float, float] | None],
                    grid: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                    ) -> tuple[list[tuple[float, float]], bool]:
    """Zeros of the complex function ``g(omega, t)`` of two real variables on the grid
    ``omega x t``, refined where the phase turns by more than ``pi/4`` between neighbouring
    rows or columns: cells around which the phase winds, each refined by ``newton`` from its
    centre (or from the centres of its quarters, when the centre does not converge onto a zero
    in the cell). ``grid(omega, t)``, when given, evaluates a whole grid at once (shape
    ``(omega.size, t.size)``). Returns the zeros and whether every edge's phase was resolved
    and every winding cell gave its zero."""
    def evaluate(w: np.ndarray, tt: np.ndarray) -> np.ndarray:
        if grid is not None:
            return grid(w, tt)
        Wg, Tg = np.meshgrid(w, tt, indexing="ij")
        return g(Wg.ravel(), Tg.ravel()).reshape(Wg.shape)

    # refine the grid where the phase turns fast between neighbouring rows or columns (a turn
    # of 2 pi between two grid points would hide a zero, or show one that is not there)
    G = evaluate(omega, t)
    for _ in range(6):
        turn_t = np.abs(_wrap(np.diff(np.angle(G), axis=1))).max(axis=0) > np.pi / 4
        turn_w = np.abs(_wrap(np.diff(np.angle(G), axis=0))).max(axis=1) > np.pi / 4
        if not (turn_t.any() or turn_w.any()) or t.size + omega.size > 4000:
            break
        if turn_t.any():
            new_t = 0.5 * (t[:-1] + t[1:])[turn_t]
            order = np.argsort(np.concatenate((t, new_t)), kind="stable")
            G = np.concatenate((G, evaluate(omega, new_t)), axis=1)[:, order]
            t = np.concatenate((t, new_t))[order]
        if turn_w.any():
            new_w = 0.5 * (omega[:-1] + omega[1:])[turn_w]
            order = np.argsort(np.concatenate((omega, new_w)), kind="stable")
            G = np.concatenate((G, evaluate(new_w, t)), axis=0)[order]
            omega = np.concatenate((omega, new_w))[order]
    W, T = np.meshgrid(omega, t, indexing="ij")
    Z = W + 1j * T

    def f(z: np.ndarray) -> np.ndarray:
        return g(z.real, z.imag)

    ew, ok_w = _resolved_steps(f, Z[:-1, :].ravel(), Z[1:, :].ravel(), G[:-1, :].ravel(), G[1:, :].ravel())
    et, ok_t = _resolved_steps(f, Z[:, :-1].ravel(), Z[:, 1:].ravel(), G[:, :-1].ravel(), G[:, 1:].ravel())
    ew, et = ew.reshape(omega.size - 1, t.size), et.reshape(omega.size, t.size - 1)
    wind = np.rint((ew[:, :-1] + et[1:, :] - ew[:, 1:] - et[:-1, :]) / (2 * np.pi))
    out: list[tuple[float, float]] = []
    missed = False
    for i, k in zip(*np.nonzero(wind)):
        cell = (omega[i], omega[i + 1], t[k], t[k + 1])
        found = None
        for depth in range(2):
            n = 2 ** depth
            for a_ in range(n):
                for b_ in range(n):
                    w0 = cell[0] + (cell[1] - cell[0]) * (a_ + 0.5) / n
                    t0 = cell[2] + (cell[3] - cell[2]) * (b_ + 0.5) / n
                    got = newton(w0, t0)
                    if got is None:
                        continue
                    dw, dt = cell[1] - cell[0], cell[3] - cell[2]
                    if cell[0] - dw <= got[0] <= cell[1] + dw and cell[2] - dt <= got[1] <= cell[3] + dt:
                        found = got
                        break
                if found:
                    break
            if found:
                break
        missed |= found is None  # the phase winds around the cell, yet no zero converged in it
        if found is not None and not any(abs(found[0] - w) < 1e-8 * (1 + abs(w))
                                         and abs(found[1] - s) < 1e-8 * (1 + abs(s)) for w, s in out):
            out.append(found)
    return out, bool(ok_w.all() and ok_t.all() and not missed)


def _frequency_grid(R: float, low: float, tau: float, real: bool) -> np.ndarray:
    """Frequencies in ``[low, R]``: geometric (10 % apart) merged with a uniform grid fine for the
    delays (the phase steps between them are subdivided where they turn fast); both signs for a
    complex mode."""
    geo = np.geomspace(low, R, int(np.ceil(np.log(R / low) / np.log(1.1))) + 1)
    step = min(R / 80, 0.2 / tau if tau > 0 else np.inf)
    uni = np.linspace(0.0, R, int(np.ceil(R / step)) + 1)[1:]
    pos = np.union1d(geo, uni)
    return pos if real else np.concatenate((-pos[::-1], pos))


# -- results --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ChartAxis:
    """One axis of a chart: parameter ``name`` over ``[lo, hi]`` (an open end, e.g. ``a > 0``
    or the headway where the OVF turns flat, is approached to a hundredth of the range:
    ``[start, stop]`` is what was computed)."""

    name: str
    lo: float
    hi: float
    start: float
    stop: float
    units: str = ""

    @property
    def label(self) -> str:
        """Axis label for figures."""
        return _LABELS.get(self.name, f"${self.name}$")

    @property
    def words(self) -> str:
        """The parameter in words, for reports."""
        return _WORDS.get(self.name, f"base-law parameter {self.name}")

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the JSON output of ``stabchart``)."""
        return {"name": self.name, "range": [self.lo, self.hi], "computed": [self.start, self.stop],
                "units": self.units}


@dataclass(frozen=True)
class ChartCurve:
    """One crossing curve of a chart.

    Attributes
    ----------
    kind : {"mode", "real", "fold", "longwave"}
        ``mode``: roots of mode ``theta`` cross at ``+-i omega`` (finite ring); ``real``: a real
        root of a real mode passes 0 (``omega = 0``); ``fold``: the envelope of the crossings of
        the continuum's modes (``theta`` varies along the curve); ``longwave``: the long-wave
        limit ``theta -> 0+``, ``lambda_2 = 0`` (``omega = 0``).
    theta : float or None
        The mode angle (per cell) of a ``mode`` or ``real`` curve; ``None`` where it varies.
    x, y, omega, thetas : ndarray
        The points: chart coordinates, the crossing frequency (rad/s) and mode angle at each.
    ends : (str, str)
        Why each end stops: ``edge`` (the chart's edge), ``loop`` (a closed curve), ``omega0``
        (a real mode's root pair meets on the real axis), ``longwave`` (the smallest mode angle:
        the long-wave curve takes over), ``failed`` or ``steps`` (the continuation stopped).
    extra : dict
        More keys for the JSON object of the curve (e.g. ``"hopf"``, added by another analysis).
    """

    kind: str
    theta: float | None
    x: np.ndarray
    y: np.ndarray
    omega: np.ndarray
    thetas: np.ndarray
    ends: tuple[str, str]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def closed(self) -> bool:
        """Whether the curve is a closed loop."""
        return self.ends == ("loop", "loop")

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the JSON output of ``stabchart``); ``extra`` keys are merged in."""
        return {"kind": self.kind, "theta": self.theta, "closed": self.closed, "ends": list(self.ends),
                "points": [{"x": float(a), "y": float(b), "omega": float(w), "theta": float(t)}
                           for a, b, w, t in zip(self.x, self.y, self.omega, self.thetas)],
                **self.extra}


@dataclass(frozen=True)
class ChartRegion:
    """One region of the D-subdivision.

    Attributes
    ----------
    point : (float, float)
        Where its count was taken: the point of the region farthest from every curve.
    unstable_roots : int or None
        Roots with ``Re lambda > 0`` there (argument principle, :meth:`.NeutralSolver.unstable_roots`):
        a finite ring's total over its modes; on the continuum the largest over the grid of mode
        angles of the count of modes ``theta`` and ``-theta`` together (2 for a band of
        unstable waves, as for a real mode's pair). ``None``: the count did not resolve.
    area : float
        Fraction of the chart it covers.
    checks : tuple of (float, float, int or None)
        Further points of the region and their counts; a region is consistent when all agree.
    """

    point: tuple[float, float]
    unstable_roots: int | None
    area: float
    checks: tuple[tuple[float, float, int | None], ...] = ()

    @property
    def stable(self) -> bool:
        """No unstable root."""
        return self.unstable_roots == 0

    @property
    def consistent(self) -> bool:
        """Every count taken in the region agrees (a missed curve would split it)."""
        return self.unstable_roots is not None and all(c == self.unstable_roots for _, _, c in self.checks)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the JSON output of ``stabchart``)."""
        return {"point": [float(self.point[0]), float(self.point[1])], "unstable_roots": self.unstable_roots,
                "stable": self.stable, "area": self.area, "consistent": self.consistent,
                "checks": [{"point": [float(a), float(b)], "unstable_roots": c} for a, b, c in self.checks]}


@dataclass(frozen=True, eq=False)
class StabilityChart:
    """The result of :func:`stability_chart`; draw it with :func:`plot_stability_chart`.

    Attributes
    ----------
    model, arrangement
        The model (its parameters other than the axes held) and the repeating cell.
    x, y : ChartAxis
    fixed : dict
        Every parameter's held value (``delay_bwd`` ``None``: equal to the forward delay).
    ring_vehicles : int or None
        ``M`` of a finite ring; ``None`` for the continuum.
    method : DelayMethod
    curves : list of ChartCurve
    regions : list of ChartRegion
    raster : ndarray of int
        Region index of each pixel of the chart (rows along ``y``, ``-1`` on a curve or in a
        region too small to count); ``raster[j, i]`` is at ``x = start + (i + 0.5) dx``.
    certified : bool
        Every slice resolved, every curve traced to its ends, and every region's counts agree.
    notes : list of str
    """

    model: PlatoonModel
    arrangement: Arrangement
    x: ChartAxis
    y: ChartAxis
    fixed: dict[str, float | None]
    ring_vehicles: int | None
    method: DelayMethod
    curves: list[ChartCurve]
    regions: list[ChartRegion]
    raster: np.ndarray
    certified: bool
    notes: list[str] = field(default_factory=list)
    _builder: Any = field(default=None, repr=False, compare=False)

    @property
    def domain(self) -> str:
        """``"continuum"`` or the ring's size, for reports."""
        return "continuum" if self.ring_vehicles is None else f"ring of {self.ring_vehicles} vehicles"

    def title(self) -> str:
        """The chart in words: the connection, the cell, the domain and the values held."""
        from .plot import arrangement_words

        m = self.model
        words = {"ovm": "OVM (all HDV)", "none": "no connection", "front": "front connection",
                 "twoway": "two-way connection"}[m.connection]
        axes = (self.x.name, self.y.name)
        held = []
        symbols = {"h": ("h", "m"), "a": ("a", "1/s"), "delay": ("t_df", "s"), "delay_bwd": ("t_db", "s"),
                   "p": ("p", ""), "reaction_delay": ("tau_r", "s")}
        for k, v in self.fixed.items():
            if k in axes or v is None or (k == "p" and m.connection != "twoway"):
                continue
            if k in _DELAYS and (v == 0 or (m.connection in ("ovm", "none") and k != "reaction_delay")):
                continue
            name, unit = symbols.get(k, (k, ""))
            held.append(f"{name} = {v:g}{' ' + unit if unit else ''}")
        return f"{words}, {arrangement_words(self.arrangement)}, {self.domain}" + (
            f"\n{', '.join(held)}" if held else "")

    def stable_fraction(self) -> float:
        """Fraction of the chart that is stable."""
        return float(sum(r.area for r in self.regions if r.stable))

    def locate(self, curve: int | ChartCurve, x: float | None = None, y: float | None = None) -> list[dict[str, float]]:
        """The exact points where a curve crosses the line ``x = const`` (or ``y = const``):
        Newton's method on the curve's own equations from each crossing of its polyline.

        Examples
        --------
        A chart's curve against the one-dimensional solve at one delay::

            chart.locate(0, x=0.8)   # [{"x": 0.8, "y": ..., "omega": ..., "theta": ...}]
        """
        if (x is None) == (y is None):
            raise ValueError("give exactly one of x and y")
        c = self.curves[curve] if isinstance(curve, int) else curve
        if self._builder is None:
            raise ValueError("this chart has no system attached (it was not computed here)")
        return cast(list[dict[str, float]], self._builder.locate(c, 0 if x is not None else 1,
                                                                   float(cast(float, x if x is not None else y))))

    def region_at(self, x: float, y: float) -> ChartRegion | None:
        """The region containing ``(x, y)`` (``None`` on a curve, outside, or in a region too
        small to count), looked up in ``raster``."""
        n = self.raster.shape[0]
        i = int(np.floor((x - self.x.start) / (self.x.stop - self.x.start) * n))
        j = int(np.floor((y - self.y.start) / (self.y.stop - self.y.start) * n))
        if not (0 <= i < n and 0 <= j < n) or self.raster[j, i] < 0:
            return None
        return self.regions[int(self.raster[j, i])]

    def stable_boundary(self, factor: int = 4) -> list[np.ndarray]:
        """The pieces of the curves that bound a stable region (stable on one side only): the
        stability boundary, e.g. the critical delay against ``a``. Each piece is an array of
        points ``(x, y)``, shape ``(K, 2)``. The sides are read from a raster ``factor`` times
        finer than ``raster`` (where two curves come closer than its pixels, e.g. where an
        envelope leaves the long-wave curve, a short piece may be misread)."""
        fine = _fine_regions(self, factor)
        n = fine.shape[0]
        off = np.array([self.x.start, self.y.start])
        sc = np.array([self.x.stop - self.x.start, self.y.stop - self.y.start])
        stable = np.array([r.stable for r in self.regions] + [False])  # index -1: a curve

        def side(q: np.ndarray, normal: np.ndarray) -> bool | None:
            for step in (1.0, 2.0, 3.0):  # the first pixel off every curve
                i, j = np.floor(q + step * normal).astype(int)
                if 0 <= i < n and 0 <= j < n and fine[j, i] >= 0:
                    return bool(stable[fine[j, i]])
            return None

        pieces: list[np.ndarray] = []
        for c in self.curves:
            z = (np.stack((c.x, c.y), axis=-1) - off) / sc * n  # in fine pixels
            keep = np.zeros(len(z) - 1, dtype=bool)
            for k, (a, b) in enumerate(zip(z[:-1], z[1:])):
                d = b - a
                normal = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-12)
                left, right = side(0.5 * (a + b), normal), side(0.5 * (a + b), -normal)
                keep[k] = left is not None and right is not None and left != right
            for run in np.split(np.arange(keep.size), np.flatnonzero(np.diff(keep.astype(int))) + 1):
                if run.size and keep[run[0]]:
                    pieces.append(np.stack((c.x[run[0]:run[-1] + 2], c.y[run[0]:run[-1] + 2]), axis=-1))
        return pieces

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the JSON output of ``stabchart``)."""
        m = self.model
        return {"model": m.connection, "version": version(), "base": m.base.name, "arrangement": self.arrangement.label,
                "ring_vehicles": self.ring_vehicles, "continuum": self.ring_vehicles is None,
                "delay_method": self.method.label, "delay_target": m.delay_target,
                "fixed": {k: v for k, v in self.fixed.items() if k not in (self.x.name, self.y.name)},
                "x": self.x.to_dict(), "y": self.y.to_dict(),
                "curves": [c.to_dict() for c in self.curves],
                "regions": [r.to_dict() for r in self.regions],
                "stable_fraction": self.stable_fraction(), "certified": self.certified, "notes": self.notes}

    def to_json(self, **kw: Any) -> str:
        """The :meth:`to_dict` data as JSON."""
        return json.dumps(self.to_dict(), **kw)

    def to_csv(self) -> str:
        """Every curve point as a row: ``curve, kind, x, y, omega, theta``."""
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(["curve", "kind", self.x.name, self.y.name, "omega", "theta"])
        for k, c in enumerate(self.curves):
            for a, b, om, th in zip(c.x, c.y, c.omega, c.thetas):
                w.writerow([k, c.kind, repr(float(a)), repr(float(b)), repr(float(om)), repr(float(th))])
        return out.getvalue()

    def table(self) -> str:
        """A text summary: the curves and the regions."""
        out = io.StringIO()
        fx = ", ".join(f"{k} = {v:g}" for k, v in self.fixed.items()
                       if v is not None and k not in (self.x.name, self.y.name))
        out.write(f"{self.model.label}; cell {self.arrangement.label}; {self.domain}; delays {self.method.label}\n")
        out.write(f"chart: {self.x.words} in [{self.x.lo:g}, {self.x.hi:g}] against {self.y.words} in "
                  f"[{self.y.lo:g}, {self.y.hi:g}]; {fx}\n\n")
        out.write(f"{len(self.curves)} curves\n")
        out.write(f"{'#':>3} {'kind':<9} {'theta':>8} {'points':>6}  {'from (x, y)':<24} {'to (x, y)':<24} "
                  f"{'omega range':<18} ends\n")
        for k, c in enumerate(self.curves):
            th = "varies" if c.theta is None else f"{c.theta:.4g}"
            a = f"({c.x[0]:.4g}, {c.y[0]:.4g})"
            b = f"({c.x[-1]:.4g}, {c.y[-1]:.4g})"
            om = f"[{np.min(c.omega):.3g}, {np.max(c.omega):.3g}]"
            out.write(f"{k:>3} {c.kind:<9} {th:>8} {c.x.size:>6}  {a:<24} {b:<24} {om:<18} {'/'.join(c.ends)}\n")
        out.write(f"\n{len(self.regions)} regions (unstable roots at the point farthest from every curve)\n")
        for r in sorted(self.regions, key=lambda r: -r.area):
            cnt = "?" if r.unstable_roots is None else str(r.unstable_roots)
            out.write(f"  ({r.point[0]:.4g}, {r.point[1]:.4g}): {cnt:>3} unstable roots"
                      f"{' (stable)' if r.stable else ''}, {100 * r.area:.1f} % of the chart"
                      f"{'' if r.consistent else '  (counts disagree inside: a curve may be missing)'}\n")
        out.write(f"\nstable: {100 * self.stable_fraction():.1f} % of the chart; "
                  f"{'certified' if self.certified else 'NOT certified'}\n")
        for note in self.notes:
            out.write(f"note: {note}\n")
        return out.getvalue()


# -- the computation --------------------------------------------------------------------------------

def _is_real_mode(theta: float) -> bool:
    return bool(np.isclose(theta, 0.0) or np.isclose(theta, np.pi))


def _curve_pixels(curves: Sequence[ChartCurve], offset: np.ndarray, scale: np.ndarray, n: int) -> np.ndarray:
    """The pixels of an ``n x n`` raster of the chart (rows along ``y``) that a curve passes
    through: each segment sampled every quarter pixel, so that a curve is an eight-connected
    wall the four-connected regions cannot cross."""
    wall = np.zeros((n, n), dtype=bool)
    for c in curves:
        z = (np.stack((c.x, c.y), axis=-1) - offset) / scale * n
        for a, b in zip(z[:-1], z[1:]):
            k = int(np.ceil(np.max(np.abs(b - a)) / 0.25)) + 1
            i = np.clip(np.floor(a[None, :] + np.linspace(0.0, 1.0, k)[:, None] * (b - a)[None, :]).astype(int),
                        0, n - 1)
            wall[i[:, 1], i[:, 0]] = True
    return wall


def _real_root_of(system: _System, theta: float) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    return lambda x, y: system.real_root(theta, x, y)


def _normalize_mode(omega: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mode angles to ``[0, pi]``: mode ``-theta`` has the conjugate roots of ``theta``."""
    w = _wrap(np.asarray(theta, dtype=float))
    flip = w < 0
    return np.where(flip, -omega, omega), np.abs(w)


class _Builder:
    """Seeds, traces, deduplicates and labels the curves of one chart."""

    #: Distance (scaled coordinates) below which a seed is taken to lie on a traced curve.
    DEDUPE = 3e-3

    def __init__(self, system: _System, x: ChartAxis, y: ChartAxis, ring_vehicles: int | None,
                 theta_points: int, slices: int, resolution: int,
                 progress: Callable[[str], None] | None) -> None:
        from .maps import continuum_modes

        self.system, self.axes = system, (x, y)
        self.ring_vehicles = ring_vehicles
        self.continuum = ring_vehicles is None
        n = system.n
        if self.continuum:
            # the long-wave limit takes over below the smallest angle of the map's grid; regions
            # are counted on a coarser grid, seeds taken on a coarser one still (their crossings
            # are continued in theta)
            self.theta_min = float(continuum_modes(theta_points)[1])
            self.label_modes = continuum_modes(max(8, min(theta_points, 16)))
            self.seed_modes = continuum_modes(max(8, min(theta_points, 16)))
        else:
            assert ring_vehicles is not None
            self.label_modes = self.seed_modes = ring_modes(ring_vehicles // n)
            self.theta_min = 0.0
        self.slices, self.resolution = slices, resolution
        self.progress = progress
        self.notes: list[str] = []
        self.resolved = True
        self.offset = np.array([x.start, y.start])
        self.scale = np.array([x.stop - x.start, y.stop - y.start])

    def say(self, text: str) -> None:
        if self.progress is not None:
            self.progress(text)

    # -- problems ------------------------------------------------------------------------------
    def _xy(self, U: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
        return U[:, i], U[:, i + 1]

    def mode_problem(self, theta: float) -> _Problem:
        s = self.system
        deflate = theta == 0.0

        def res(U: np.ndarray) -> np.ndarray:
            g = s.g(U[:, 0], theta, U[:, 1], U[:, 2], deflate)
            return np.stack((g.real, g.imag), axis=-1)

        return _Problem(res, np.concatenate(([0.0], self.offset)), np.concatenate(([1.0], self.scale)),
                        box=(1, 2), nonneg=(0,) if _is_real_mode(theta) else ())

    def real_problem(self, theta: float) -> _Problem:
        s = self.system

        def res(U: np.ndarray) -> np.ndarray:
            return s.real_root(theta, U[:, 0], U[:, 1])[:, None]

        return _Problem(res, self.offset.copy(), self.scale.copy(), box=(0, 1))

    def fold_problem(self) -> _Problem:
        s = self.system

        def res(U: np.ndarray) -> np.ndarray:
            g, phi = s.fold(U[:, 0], U[:, 1], U[:, 2], U[:, 3])
            return np.stack((g.real, g.imag, phi), axis=-1)

        return _Problem(res, np.concatenate(([0.0, 0.0], self.offset)), np.concatenate(([1.0, np.pi], self.scale)),
                        box=(2, 3), theta_index=1, omega_index=0, theta_min=self.theta_min, fourth_order=True)

    def longwave_problem(self) -> _Problem:
        s = self.system

        def res(U: np.ndarray) -> np.ndarray:
            return s.longwave(U[:, 0], U[:, 1])[:, None]

        return _Problem(res, self.offset.copy(), self.scale.copy(), box=(0, 1))

    def _slice_xy(self, free: int, value: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        other = np.full(t.shape, float(value))
        return (t, other) if free == 0 else (other, t)

    def slice_problem(self, free: int, value: float, fold: bool = False) -> _Problem:
        """Continuum: the crossings along one slice in ``(omega, theta, t)``; with ``fold``, the
        square system that adds the envelope condition."""
        s = self.system

        def res(U: np.ndarray) -> np.ndarray:
            x, y = self._slice_xy(free, value, U[:, 2])
            if fold:
                g, phi = s.fold(U[:, 0], U[:, 1], x, y)
                return np.stack((g.real, g.imag, phi), axis=-1)
            g = s.g(U[:, 0], U[:, 1], x, y)
            return np.stack((g.real, g.imag), axis=-1)

        return _Problem(res, np.array([0.0, 0.0, self.offset[free]]), np.array([1.0, np.pi, self.scale[free]]),
                        box=(2,), theta_index=1, omega_index=0, theta_min=self.theta_min)

    # -- slices --------------------------------------------------------------------------------
    def slice_values(self, axis: int) -> np.ndarray:
        ax = self.axes[axis]
        return np.linspace(ax.start, ax.stop, self.slices)

    def crossings(self, free: int, value: float) -> list[tuple[float, float, float, float]]:
        """Crossings ``(theta, omega, x, y)`` of the seed modes on the slice where axis ``free``
        varies and the other is ``value``."""
        if self.axes[free].name == "a" and self.system.model.base.sensitivity_form is not None:
            return self._neutral_slice(free, value)
        return self._winding_slice(free, value)

    def _neutral_slice(self, free: int, value: float) -> list[tuple[float, float, float, float]]:
        """Along ``a``: the crossings of :class:`~stability.neutral.NeutralSolver` (its own
        certificate is replaced by the chart's region counts)."""
        from .neutral import NeutralSolver

        ax = self.axes[free]
        x, y = self._slice_xy(free, value, np.array([ax.stop]))
        model, h, _ = self.system.model_at(float(x[0]), float(y[0]))
        solver = NeutralSolver(LinearRing(model, self.system.arrangement), self.seed_modes, ax.stop,
                               self.system.method, certify=False)
        out = []
        for c in solver.solve([h])[0].crossings:
            if ax.start <= c.a <= ax.stop:
                xx, yy = self._slice_xy(free, value, np.array([c.a]))
                out.append((c.theta, c.omega, float(xx[0]), float(yy[0])))
        return out

    def _winding_slice(self, free: int, value: float, points: int = 13) -> list[tuple[float, float, float, float]]:
        """Along any other parameter: the zeros of ``G`` in the (frequency, parameter) plane."""
        s = self.system
        ax = self.axes[free]
        t = np.linspace(ax.start, ax.stop, points)
        X, Y = self._slice_xy(free, value, t)
        R = s.frequency_bound(X, Y)
        vals = s.values(X, Y)
        tau = float(np.max(np.maximum(vals["delay"], vals["delay_bwd"]) + vals["reaction_delay"]))
        out: list[tuple[float, float, float, float]] = []
        for theta in self.seed_modes:
            real = _is_real_mode(theta)
            omega = _frequency_grid(R, 1e-4 * R, tau, real)
            deflate = theta == 0.0

            def grid(w: np.ndarray, tt: np.ndarray, theta: float = float(theta), deflate: bool = deflate) -> np.ndarray:
                xx, yy = self._slice_xy(free, value, tt)
                d = s.det_grid(1j * w, theta, xx, yy).T / ((1.0 + w**2) ** s.n)[:, None]
                return d / (1j * w)[:, None] if deflate else d

            def point(w: np.ndarray, tt: np.ndarray, theta: float = float(theta),
                      deflate: bool = deflate) -> np.ndarray:
                xx, yy = self._slice_xy(free, value, tt)
                return s.g(w, theta, xx, yy, deflate)

            def res(U: np.ndarray, point: Callable[..., np.ndarray] = point) -> np.ndarray:
                g = point(U[:, 0], U[:, 1])
                return np.stack((g.real, g.imag), axis=-1)

            prob = _Problem(res, np.array([0.0, ax.start]), np.array([1.0, ax.stop - ax.start]))

            def newton(w0: float, t0: float, prob: _Problem = prob) -> tuple[float, float] | None:
                got = _newton(prob, prob.scaled(np.array([w0, t0])), None)
                if got is None:
                    return None
                u = prob.physical(got[0])
                return float(u[0]), float(u[1])

            zeros, ok = _zeros_in_plane(point, omega, t, newton, grid)
            self.resolved &= ok
            for w, tt in zeros:
                if ax.start <= tt <= ax.stop and (not real or w > 1e-9):
                    xx, yy = self._slice_xy(free, value, np.array([tt]))
                    out.append((float(theta), w, float(xx[0]), float(yy[0])))
        return out

    def _sign_changes(self, f: Callable[[np.ndarray, np.ndarray], np.ndarray], free: int, value: float,
                      points: int) -> list[tuple[float, float]]:
        """Points ``(x, y)`` of the slice where the real function ``f`` changes sign (Brent)."""
        from scipy.optimize import brentq

        ax = self.axes[free]
        t = np.linspace(ax.start, ax.stop, points)
        v = f(*self._slice_xy(free, value, t))
        out = []
        for k in np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0):
            r = brentq(lambda s: float(f(*self._slice_xy(free, value, np.array([s])))[0]), t[k], t[k + 1],
                       xtol=1e-14, rtol=1e-15)
            xx, yy = self._slice_xy(free, value, np.array([r]))
            out.append((float(xx[0]), float(yy[0])))
        return out

    # -- tracing -------------------------------------------------------------------------------
    def _polylines(self, z: np.ndarray, normalize: bool) -> list[np.ndarray]:
        """A trace's points for deduplication: mode angles normalized to ``[0, pi]`` (the
        polyline split where that makes it jump)."""
        if not normalize:
            return [z]
        z = z.copy()
        w, th = _normalize_mode(z[:, 0], z[:, 1] * np.pi)
        z[:, 0], z[:, 1] = w, th / np.pi
        jumps = np.flatnonzero(np.linalg.norm(np.diff(z, axis=0), axis=1) > 0.2) + 1
        return [piece for piece in np.split(z, jumps) if len(piece)]

    def _known(self, lines: list[np.ndarray], z: np.ndarray, normalize: bool) -> bool:
        pts = self._polylines(z[None, :], normalize)[0][0] if normalize else z
        return any(_segment_distance(line, pts) < self.DEDUPE for line in lines)

    def trace_seeds(self, prob: _Problem, seeds: Sequence[np.ndarray], lines: list[np.ndarray],
                    normalize: bool = False, ds_max: float = 0.025, tol: float = 1e-10) -> list[_Trace]:
        """Trace every seed (physical coordinates) not on a curve already in ``lines``."""
        out = []
        for u in seeds:
            if self._known(lines, prob.scaled(u), normalize):
                continue
            tr = _trace(prob, np.asarray(u, dtype=float), ds_max=ds_max, tol=tol)
            if tr is None:
                continue
            if self._known(lines, tr.z[len(tr.z) // 2], normalize):  # converged onto a known curve
                continue
            lines.extend(self._polylines(tr.z, normalize))
            out.append(tr)
        return out

    def _folds_on_slice(self, free: int, value: float,
                        seeds: list[tuple[float, float, float, float]]) -> list[np.ndarray]:
        """Continuum: continue a slice's crossings in ``(omega, theta, t)``; where ``t`` is
        stationary along them the crossing is on an envelope (a fold in ``theta``)."""
        prob = self.slice_problem(free, value)
        square = self.slice_problem(free, value, fold=True)
        lines: list[np.ndarray] = []
        starts = [np.array([w, th, (x, y)[free]]) for th, w, x, y in seeds]
        folds = []
        # the crossings along a slice only locate its envelope points (each then solved exactly):
        # long steps, loose tolerance
        for tr in self.trace_seeds(prob, starts, lines, normalize=True, ds_max=0.08, tol=1e-8):
            t = tr.z[:, 2]
            for k in range(1, len(t) - 1):
                if (t[k] - t[k - 1]) * (t[k + 1] - t[k]) < 0:
                    got = _newton(square, tr.z[k], None)
                    if got is not None and 0.0 <= got[0][2] <= 1.0:
                        u = square.physical(got[0])
                        x, y = self._slice_xy(free, value, np.array([u[2]]))
                        folds.append(np.array([u[0], u[1], x[0], y[0]]))
        return folds

    def curves(self) -> list[ChartCurve]:
        """Every curve of the chart, from seeds on slices in both directions."""
        s = self.system
        out: list[ChartCurve] = []
        mode_seeds: dict[float, list[np.ndarray]] = {}
        real_seeds: dict[float, list[np.ndarray]] = {}
        fold_seeds: list[np.ndarray] = []
        lw_seeds: list[np.ndarray] = []
        for fixed_axis in (0, 1):
            free = 1 - fixed_axis
            for value in self.slice_values(fixed_axis):
                cross = self.crossings(free, float(value))
                for theta in self.seed_modes:
                    if _is_real_mode(theta):
                        for x, y in self._sign_changes(_real_root_of(s, float(theta)), free, float(value), 201):
                            if self.continuum and np.isclose(theta, np.pi):
                                fold_seeds.append(np.array([0.0, np.pi, x, y]))
                            elif not self.continuum:
                                real_seeds.setdefault(float(theta), []).append(np.array([x, y]))
                if self.continuum:
                    fold_seeds.extend(self._folds_on_slice(free, float(value), cross))
                    lw_seeds.extend(np.array(p) for p in self._sign_changes(s.longwave, free, float(value), 41))
                for th, w, x, y in cross:
                    # the continuum's real modes 0 and pi bound the bands where a mode has two
                    # unstable roots (a complex mode's pair meets its twin's there)
                    if not self.continuum or _is_real_mode(th):
                        mode_seeds.setdefault(float(th), []).append(np.array([w, x, y]))
                self.say(f"slice {self.axes[fixed_axis].name} = {value:g}: {len(cross)} crossings")
        if self.continuum:
            prob = self.fold_problem()
            lines: list[np.ndarray] = []
            for tr in self.trace_seeds(prob, fold_seeds, lines, normalize=True):
                u = prob.physical(tr.z)
                freq, angle = _normalize_mode(u[:, 0], u[:, 1])
                out.append(ChartCurve("fold", None, u[:, 2], u[:, 3], freq, angle, tr.ends))
            prob = self.longwave_problem()
            lines = []
            for tr in self.trace_seeds(prob, lw_seeds, lines):
                u = prob.physical(tr.z)
                zeros = np.zeros(len(u))
                out.append(ChartCurve("longwave", 0.0, u[:, 0], u[:, 1], zeros, zeros, tr.ends))
        for theta, seeds in sorted(mode_seeds.items()):
            prob = self.mode_problem(theta)
            lines = []
            for tr in self.trace_seeds(prob, seeds, lines):
                u = prob.physical(tr.z)
                out.append(ChartCurve("mode", theta, u[:, 1], u[:, 2], u[:, 0], np.full(len(u), theta), tr.ends))
        if not self.continuum:
            for theta, seeds in sorted(real_seeds.items()):
                prob = self.real_problem(theta)
                lines = []
                for tr in self.trace_seeds(prob, seeds, lines):
                    u = prob.physical(tr.z)
                    out.append(ChartCurve("real", theta, u[:, 0], u[:, 1], np.zeros(len(u)),
                                          np.full(len(u), theta), tr.ends))
        bad = [c for c in out if {"failed", "steps"} & set(c.ends)]
        if bad:
            self.notes.append(f"{len(bad)} curves stopped before reaching an edge or closing (continuation failed)")
        return out

    # -- regions -------------------------------------------------------------------------------
    def count(self, x: float, y: float) -> int | None:
        """Unstable roots at ``(x, y)`` by the argument principle: a finite ring's total; on the
        continuum the largest count of one mode ``theta`` on the grid (a real mode's roots, or
        one of a complex mode's: its twin ``-theta`` has their conjugates)."""
        from .neutral import NeutralSolver

        model, h, a = self.system.model_at(x, y)
        ring = LinearRing(model, self.system.arrangement)
        a_max = max(default("a_max"), 2.0 * a)
        if not self.continuum:
            return NeutralSolver(ring, self.label_modes, a_max, self.system.method).unstable_roots(h, a)
        counts = []
        for th in self.label_modes:
            c = NeutralSolver(ring, [th], a_max, self.system.method).unstable_roots(h, a)
            if c is None:
                return None
            counts.append(c if _is_real_mode(th) else c // 2)  # a complex mode's count includes -theta's
        return int(max(counts))

    def regions(self, curves: list[ChartCurve], checks: int = 1) -> tuple[list[ChartRegion], np.ndarray]:
        """The D-subdivision: the curves drawn into a raster, its four-connected components
        labelled by counts at their points farthest from every curve (and ``checks`` more)."""
        from scipy import ndimage

        n = self.resolution
        wall = _curve_pixels(curves, self.offset, self.scale, n)
        labels, count = ndimage.label(~wall)
        # distance to the nearest curve or edge of the chart (the edges are no region's centre)
        dist = ndimage.distance_transform_edt(np.pad(~wall, 1, constant_values=False))[1:-1, 1:-1]
        raster = np.full((n, n), -1, dtype=int)
        regions: list[ChartRegion] = []
        min_pixels = max(4, n * n // 5000)
        centre = lambda j, i: (float(self.offset[0] + (i + 0.5) / n * self.scale[0]),
                               float(self.offset[1] + (j + 0.5) / n * self.scale[1]))
        for lab in range(1, count + 1):
            mask = labels == lab
            size = int(mask.sum())
            if size < min_pixels:
                continue
            d = np.where(mask, dist, -1.0)
            j, i = np.unravel_index(int(np.argmax(d)), d.shape)
            x0, y0 = centre(j, i)
            # further points far apart within the region, away from its curves
            cand = np.argwhere(mask & (dist >= min(2.0, float(d.max()))))
            chosen = [np.array([j, i])]
            extra = []
            for _ in range(checks):
                dd = np.min([np.hypot(*(cand - c).T) for c in chosen], axis=0)
                k = int(np.argmax(dd))
                if dd[k] < 3:
                    break
                chosen.append(cand[k])
                extra.append(centre(*cand[k]))
            cnt = self.count(x0, y0)
            # a region of less than 2 % of the chart is not checked again (its counts are few pixels apart)
            checked = tuple((px, py, self.count(px, py)) for px, py in extra) if size >= 0.02 * n * n else ()
            raster[mask] = len(regions)
            regions.append(ChartRegion((x0, y0), cnt, size / (n * n), checked))
        self.say(f"{len(regions)} regions counted")
        return regions, raster

    # -- exact points --------------------------------------------------------------------------
    def problem_of(self, curve: ChartCurve) -> tuple[_Problem, Callable[[ChartCurve], np.ndarray], int]:
        """The curve's equations, its points in their unknowns, and the index of ``x`` there."""
        if curve.kind == "mode":
            assert curve.theta is not None
            return self.mode_problem(curve.theta), lambda c: np.stack((c.omega, c.x, c.y), axis=-1), 1
        if curve.kind == "real":
            assert curve.theta is not None
            return self.real_problem(curve.theta), lambda c: np.stack((c.x, c.y), axis=-1), 0
        if curve.kind == "fold":
            return self.fold_problem(), lambda c: np.stack((c.omega, c.thetas, c.x, c.y), axis=-1), 2
        return self.longwave_problem(), lambda c: np.stack((c.x, c.y), axis=-1), 0

    def locate(self, curve: ChartCurve, axis: int, value: float) -> list[dict[str, float]]:
        prob, points, ix = self.problem_of(curve)
        U = points(curve)
        i = ix + axis
        target = (value - prob.offset[i]) / prob.scale[i]
        Z = prob.scaled(U)
        out: list[dict[str, float]] = []
        side = Z[:, i] - target
        for k in np.flatnonzero((side[:-1] * side[1:] <= 0) & ((side[:-1] != 0) | (side[1:] != 0))):
            s = side[k] / (side[k] - side[k + 1]) if side[k] != side[k + 1] else 0.0
            z0 = Z[k] + s * (Z[k + 1] - Z[k])
            got = _newton(prob, z0, _constraint(_coordinate(i, target)))
            if got is None:
                continue
            u = prob.physical(got[0])
            pt = {"x": float(u[ix]), "y": float(u[ix + 1]), "omega": 0.0, "theta": float(curve.theta or 0.0)}
            if curve.kind in ("mode", "fold"):
                pt["omega"] = float(u[0])
            if curve.kind == "fold":
                w, th = _normalize_mode(np.array([u[0]]), np.array([u[1]]))
                pt["omega"], pt["theta"] = float(w[0]), float(th[0])
            if not any(abs(p["x"] - pt["x"]) + abs(p["y"] - pt["y"]) < 1e-12 for p in out):
                out.append(pt)
        return out


def _axis(name: str, rng: tuple[float, float] | None, base: CarFollowingModel, a_max: float,
          which: str) -> ChartAxis:
    lo, hi = default_range(name, base, a_max) if rng is None else (float(rng[0]), float(rng[1]))
    if not (math.isfinite(lo) and math.isfinite(hi)) or not hi > lo:
        raise ValueError(f"--{which}-range {lo:g} {hi:g} is empty: expected LO < HI (finite)")
    if name in (*_DELAYS, "p", "a") and lo < 0:
        raise ValueError(f"--{which}-range {lo:g} {hi:g}: {_WORDS[name]} must be >= 0")
    inset = 1e-2 * (hi - lo)
    start, stop = lo, hi
    if name == "a" and lo == 0:
        start = lo + inset  # a = 0: no restoring force
    if name == "h" and base.ovf is not None:
        if not base.slope(np.array([lo]))[0] > 1e-9:
            start = lo + inset  # V'(h) = 0 at the OVF's ends: a degenerate steady state
        if not base.slope(np.array([hi]))[0] > 1e-9:
            stop = hi - inset
        from .maps import check_headways

        check_headways(base, np.array([start, stop]))
    return ChartAxis(name, lo, hi, start, stop, _UNITS.get(name, ""))


def stability_chart(model: PlatoonModel, arrangement: Arrangement, x: str, y: str,
                    x_range: tuple[float, float] | None = None, y_range: tuple[float, float] | None = None, *,
                    h: float = 22.0, a: float = 0.6, ring_vehicles: int | None = None,
                    a_max: float = 5.0, method: DelayMethod | str = "exact", theta_points: int = 64,
                    slices: int = 4, resolution: int = 200, checks: int = 1, regions: bool = True,
                    progress: Callable[[str], None] | None = None) -> StabilityChart:
    """The stability chart of ``model`` in parameters ``x`` and ``y``: every crossing curve,
    traced by continuation, and the D-subdivision's regions with their counts of unstable roots.

    Parameters
    ----------
    model : PlatoonModel
        Its delays, ``p``, reaction time and base law hold every parameter that is not an axis
        (``delay_bwd=None``: the backward delay equals the forward one, also along a
        ``delay`` axis).
    arrangement : Arrangement
        The repeating cell.
    x, y : str
        Parameters of the axes (:data:`CHART_PARAMETERS`, an alias of :data:`PARAMETER_ALIASES`,
        or a base-law parameter of :func:`law_parameters`); not the same, and at most one of the
        base law.
    x_range, y_range : (float, float), optional
        Default :func:`default_range` (the paper's ranges).
    h, a : float
        Headway (m) and sensitivity (1/s) when they are not axes.
    ring_vehicles : int, optional
        ``M`` of a finite ring (a multiple of the cell size); default the continuum.
    a_max : float
        Top of the default range of ``a``.
    method : DelayMethod or str
        ``"exact"``, ``"pade:K"`` or ``"taylor"``.
    theta_points : int
        Continuum: mode angles in ``(0, pi]`` for the region counts (as ``stabmap``); the
        smallest of them is where the long-wave limit takes over.
    slices : int
        Slices per direction (the chart's edges included) whose crossings seed the curves.
    resolution : int
        Pixels per side of the raster that finds the regions.
    checks : int
        Counts per region besides the first (a disagreement marks a missed curve).
    regions : bool
        Count the regions (default). Without, only the curves: no regions, and the chart is not
        certified (nothing checked that no curve is missing).
    progress : callable, optional
        Receives one line of text per step.

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement
    >>> ch = stability_chart(PlatoonModel("none"), Arrangement.uniform(3), "h", "a",
    ...                      y_range=(0.0, 3.0), ring_vehicles=6, slices=3, resolution=40)
    >>> [(c.kind, round(c.theta, 6)) for c in ch.curves], ch.certified   # 2 cells: modes 0 and pi
    ([('mode', 3.141593)], True)
    >>> [round(p["y"], 6) for p in ch.locate(0, x=22.0)]      # the critical a at h = 22 m
    [0.610865]
    >>> [r.unstable_roots for r in sorted(ch.regions, key=lambda r: r.point[1])]   # below it, a pair
    [2, 0]
    """
    method = DelayMethod.parse(method)
    base = model.base
    xn, yn = parameter_name(x, base), parameter_name(y, base)
    if xn == yn:
        raise ValueError(f"the same parameter {xn!r} on both axes (--x {x} --y {y}): expected two different ones")
    if xn not in CHART_PARAMETERS and yn not in CHART_PARAMETERS:
        raise ValueError(f"two base-law parameters ({xn}, {yn}): a chart scans at most one of them")
    if not (isinstance(slices, int) and slices >= 2):
        raise ValueError(f"slices must be an integer >= 2 (the chart's edges), got {slices!r}")
    if not (isinstance(resolution, int) and resolution >= 16):
        raise ValueError(f"resolution must be an integer >= 16, got {resolution!r}")
    if not (math.isfinite(a) and a > 0):
        raise ValueError(f"sensitivity a must be > 0, got {a:g}")
    if ring_vehicles is not None:
        from .maps import ring_cells

        ring_cells(ring_vehicles, arrangement)
    if "h" not in (xn, yn):
        from .maps import check_headways

        check_headways(base, np.array([float(h)]))
    ax_x, ax_y = _axis(xn, x_range, base, a_max, "x"), _axis(yn, y_range, base, a_max, "y")
    fixed: dict[str, float | None] = {"h": float(h), "a": float(a), "delay": model.tau_f,
                                      "delay_bwd": None if model.delay_bwd is None else model.tau_b,
                                      "p": float(model.p), "reaction_delay": float(model.reaction_delay)}
    for nm in (xn, yn):
        if nm not in CHART_PARAMETERS:
            fixed[nm] = _law_value(base, nm)
    system = _System(model, arrangement, (xn, yn), fixed, method)
    builder = _Builder(system, ax_x, ax_y, ring_vehicles, theta_points, slices, resolution, progress)
    curves = builder.curves()
    notes = builder.notes
    if regions:
        found, raster = builder.regions(curves, checks)
    else:
        found, raster = [], np.full((resolution, resolution), -1, dtype=int)
        notes.append("regions not counted: nothing checked that no curve is missing")
    if not builder.resolved:
        notes.append("the phase of det P could not be resolved along some slice: a crossing may be missed")
    bad = [r for r in found if not r.consistent]
    if bad:
        notes.append(f"{len(bad)} regions have counts that disagree (or did not resolve) inside: a curve may be "
                     f"missing there (first at ({bad[0].point[0]:.4g}, {bad[0].point[1]:.4g}))")
    certified = (regions and builder.resolved and not bad
                 and not any({"failed", "steps"} & set(c.ends) for c in curves))
    return StabilityChart(model, arrangement, ax_x, ax_y, fixed, ring_vehicles, method, curves, found, raster,
                          certified, notes, builder)


# -- figure ---------------------------------------------------------------------------------------

#: Colours of the chart's figure: the stable region's shading, the long-wave and real-root curves.
CHART_STYLE = {"stable": "#cfe6c6", "longwave": "#000000", "real": "#555555", "cmap": "viridis"}


def _fine_regions(chart: StabilityChart, factor: int) -> np.ndarray:
    """The region index of each pixel of a raster ``factor`` times finer than the chart's (for
    shading with smooth edges): the curves drawn again, each component taking the region that
    covers most of it in the chart's raster."""
    from scipy import ndimage

    coarse = chart.raster
    n = coarse.shape[0] * factor
    off = np.array([chart.x.start, chart.y.start])
    sc = np.array([chart.x.stop - chart.x.start, chart.y.stop - chart.y.start])
    wall = _curve_pixels(chart.curves, off, sc, n)
    labels, count = ndimage.label(~wall)
    up = np.repeat(np.repeat(coarse, factor, axis=0), factor, axis=1)
    out = np.full((n, n), -1, dtype=int)
    for lab in range(1, count + 1):
        mask = labels == lab
        votes = up[mask]
        votes = votes[votes >= 0]
        if votes.size:
            out[mask] = np.bincount(votes).argmax()
    return out


def plot_stability_chart(chart: StabilityChart, ax: matplotlib.axes.Axes | None = None, title: str | None = None,
                         *, counts: bool = True, colorbar: bool = True) -> matplotlib.axes.Axes:
    """Draw a chart: the stable region shaded, every curve (a mode's in the colour of its angle,
    the continuum's envelope coloured along it by the angle of its crossing, the long-wave limit
    dashed, real roots through 0 dotted), and each region's number of unstable roots.

    Returns the axes (``ax.figure`` to save it).
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.colors import ListedColormap, Normalize
    from matplotlib.lines import Line2D

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.8), layout="constrained")
    extent = (chart.x.start, chart.x.stop, chart.y.start, chart.y.stop)
    fine = _fine_regions(chart, 3)
    stable_ids = [i for i, r in enumerate(chart.regions) if r.stable]
    mask = np.where(np.isin(fine, stable_ids), 1.0, np.nan)
    ax.imshow(mask, origin="lower", extent=extent, aspect="auto", interpolation="nearest",
              cmap=ListedColormap([CHART_STYLE["stable"]]), vmin=0, vmax=1, zorder=0)
    cmap = plt.get_cmap(CHART_STYLE["cmap"])
    norm = Normalize(0.0, 1.0)
    handles: list[Any] = []
    used = set()
    for c in chart.curves:
        if c.kind == "mode":
            ax.plot(c.x, c.y, color=cmap(norm(c.theta / np.pi if c.theta is not None else 0.0)), lw=1.3, zorder=3)
            used.add("mode")
        elif c.kind == "fold":
            pts = np.stack((c.x, c.y), axis=-1)
            seg = np.stack((pts[:-1], pts[1:]), axis=1)
            lc = LineCollection(list(seg), cmap=cmap, norm=norm, lw=2.0, zorder=4)
            lc.set_array(0.5 * (c.thetas[:-1] + c.thetas[1:]) / np.pi)
            ax.add_collection(lc)
            used.add("fold")
        elif c.kind == "longwave":
            ax.plot(c.x, c.y, color=CHART_STYLE["longwave"], lw=1.6, ls="--", zorder=4)
            used.add("longwave")
        else:
            ax.plot(c.x, c.y, color=CHART_STYLE["real"], lw=1.3, ls=":", zorder=3)
            used.add("real")
    words = {"mode": "crossing of mode $\\theta$", "fold": "envelope of the modes (continuum)",
             "longwave": "long-wave limit $\\lambda_2 = 0$", "real": "real root through 0"}
    styles = {"mode": dict(color=cmap(0.5), lw=1.3), "fold": dict(color=cmap(0.5), lw=2.0),
              "longwave": dict(color=CHART_STYLE["longwave"], lw=1.6, ls="--"),
              "real": dict(color=CHART_STYLE["real"], lw=1.3, ls=":")}
    for k in ("fold", "mode", "longwave", "real"):
        if k in used:
            handles.append(Line2D([], [], label=words[k], **styles[k]))  # type: ignore[arg-type]
    from matplotlib.patches import Patch

    if stable_ids:
        handles.append(Patch(color=CHART_STYLE["stable"], label="stable (0 unstable roots)"))
    if counts:
        for r in chart.regions:
            if r.area >= 0.01 and r.unstable_roots is not None:
                ax.text(r.point[0], r.point[1], str(r.unstable_roots), ha="center", va="center", fontsize=8,
                        color="#222222", zorder=5,
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.7))
    if colorbar and ({"mode", "fold"} & used):
        sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
        cb = ax.figure.colorbar(sm, ax=ax, pad=0.02)
        cb.set_label(r"mode angle $\theta/\pi$ of the crossing")
    ax.set_xlim(chart.x.start, chart.x.stop)
    ax.set_ylim(chart.y.start, chart.y.stop)
    ax.set_xlabel(chart.x.label)
    ax.set_ylabel(chart.y.label)
    if title is None:
        title = chart.title()
    ax.set_title(title, fontsize=10)
    if handles:
        ax.legend(handles=handles, fontsize=7, loc="best", framealpha=0.85)
    return ax


def plot_stable_boundaries(charts: Sequence[StabilityChart], labels: Sequence[str] | None = None,
                           ax: matplotlib.axes.Axes | None = None,
                           title: str | None = None) -> matplotlib.axes.Axes:
    """Overlay the stability boundaries (:meth:`StabilityChart.stable_boundary`) of several
    charts of the same two parameters, e.g. the critical delay against ``a`` for platoon sizes
    N = 2..6, each in its own colour (the stable side is where the chart says; the first chart's
    stable region is lightly shaded)."""
    import matplotlib.pyplot as plt

    from .plot import MAP_COLORS

    if not charts:
        raise ValueError("no charts to draw")
    if any((c.x.name, c.y.name) != (charts[0].x.name, charts[0].y.name) for c in charts):
        raise ValueError("the charts have different axes")
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.8), layout="constrained")
    labels = list(labels) if labels is not None else [f"chart {k + 1}" for k in range(len(charts))]
    for k, (ch, label) in enumerate(zip(charts, labels)):
        color = MAP_COLORS[k % len(MAP_COLORS)]
        for j, piece in enumerate(ch.stable_boundary()):
            ax.plot(piece[:, 0], piece[:, 1], color=color, lw=1.8, label=label if j == 0 else None)
    first = charts[0]
    ax.set_xlim(first.x.start, first.x.stop)
    ax.set_ylim(first.y.start, first.y.stop)
    ax.set_xlabel(first.x.label)
    ax.set_ylabel(first.y.label)
    if title is not None:
        ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, title="stability boundary", title_fontsize=8)
    return ax
