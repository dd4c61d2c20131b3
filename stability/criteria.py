"""Closed-form stability criteria: the paper's Theorems 1-2 as printed, the long-wave criterion
the toolkit derives from the model itself, and the generic test of Wilson & Ward (2011).

**Wilson & Ward.** A string of identical vehicles ``x'' = f(h, dv, v)`` without delays is
stable to long waves iff ``f_v^2/2 - f_dv f_v - f_h > 0`` at the steady state. For the ring the
long-wave expansion below gives exactly ``lambda_2 = (f_h / (-f_v)^3) (f_v^2/2 - f_dv f_v - f_h)``.

**Long-wave expansion.** Along the translation branch, the root of mode ``theta`` is
``lambda(theta) = lambda_1 (i theta) + lambda_2 (i theta)^2 + ...``; writing ``eps = i theta``,
``P(lambda(eps), eps) x(eps) = 0`` with ``x(0) = (1, ..., 1)`` (a uniform shift) and ordinary
perturbation theory with the left null vector ``w`` of ``P(0, 0)`` give ::

    lambda_1 = -(w P_eps x0) / (w P_lam x0),
    lambda_2 = -w [(P_lam lambda_1 + P_eps) x1 + (P_lamlam lambda_1^2 / 2 + P_lameps lambda_1
               + P_epseps / 2) x0] / (w P_lam x0),

with ``P(0, 0) x1 = -(P_lam lambda_1 + P_eps) x0``. Since ``Re lambda = -lambda_2 theta^2 + ...``,
long waves are stable iff ``lambda_2 > 0``. Both a symbolic (SymPy) and a numeric version are
provided; they are computed independently and checked against each other in the tests.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any, cast

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from .arrangement import Arrangement
from .base import CarFollowingModel
from .delays import DelayMethod
from .intervals import StableIntervals
from .linear import LinearRing
from .platoon import Connection, DelayTarget, PlatoonModel
from .symbols import Vp, a, lam, p, tau_b, tau_f, tau_r

__all__ = [
    "theorem1", "theorem2", "printed_criterion", "PrintedCriterion",
    "LongWaveCriterion", "longwave_coefficients", "has_symbolic_longwave", "wilson_ward", "wilson_ward_expression",
    "wilson_ward_critical", "positive_intervals",
]


def theorem1(N: int, slope: ArrayLike) -> np.ndarray:
    """Theorem 1 as printed: no connection, identical platoons of size ``N``:
    stable if ``a > 2 N V'(h) / ((N - 1)^2 + 1)``.

    Examples
    --------
    >>> float(theorem1(1, 1.0)), float(theorem1(2, 1.0))   # both reduce to the OVM's a > 2 V'
    (2.0, 2.0)
    """
    return 2 * N * np.asarray(slope, dtype=float) / ((N - 1) ** 2 + 1)


def theorem2(N: int, slope: ArrayLike, p: float, delay: float) -> np.ndarray:
    """Theorem 2 as printed: two-way connection, ``t_df = t_db = t_d``:
    stable if ``a > 2 V' / ((1 + 2p)(N - 2 t_d V'))``; ``inf`` where ``N <= 2 t_d V'``
    (the printed formula then admits no stable ``a``).

    Examples
    --------
    >>> round(float(theorem2(1, 1.0, 0.3, 0.0)), 6)     # Zhu et al. 2018: 2 V' / (1 + 2p)
    1.25
    """
    slope = np.asarray(slope, dtype=float)
    den = (1 + 2 * p) * (N - 2 * delay * slope)
    with np.errstate(divide="ignore"):
        return np.where(den > 0, 2 * slope / np.where(den > 0, den, 1.0), np.inf)


@dataclass(frozen=True)
class PrintedCriterion:
    """Which printed criterion applies to a configuration, and its label."""

    label: str
    N: int
    p: float
    delay: float

    def __call__(self, slope: ArrayLike) -> np.ndarray:
        if self.label.startswith("Theorem 1"):
            return theorem1(self.N, slope)
        if self.label.startswith("Bando"):
            return 2 * np.asarray(slope, dtype=float)
        return theorem2(self.N, slope, self.p, self.delay)


def printed_criterion(model: PlatoonModel, arrangement: Arrangement) -> PrintedCriterion | None:
    """The paper's printed criterion for this configuration, or ``None`` where none exists.

    Theorem 1 covers no connection with identical platoons; Theorem 2 the two-way connection
    with identical platoons and equal delays (and, with ``p = 0``, the front connection, as the
    paper does for Fig. ``stabplot2``); the all-HDV ring gets the classical OVM criterion
    ``a > 2 V'`` (Bando et al. 1995). Reaction times, remote-only delays and mixed arrangements
    have no printed criterion, nor do base laws other than the OVM.
    """
    if model.reaction_delay or not (arrangement.is_uniform or model.connection == "ovm"):
        return None
    if not model.base.is_ovm:
        return None
    if model.connection == "ovm":
        return PrintedCriterion("Bando et al. 1995 (a > 2V')", 1, 0.0, 0.0)
    pl = arrangement.platoons[0]
    if not pl.cav:
        return PrintedCriterion("Bando et al. 1995 (a > 2V')", 1, 0.0, 0.0)
    if model.connection == "none":
        return PrintedCriterion("Theorem 1", pl.size, 0.0, 0.0)
    if model.delay_target != "headway":
        return None
    if model.connection == "front":
        return PrintedCriterion("Theorem 2 (p = 0)", pl.size, 0.0, model.tau_f)
    if model.tau_f != model.tau_b:
        return None
    return PrintedCriterion("Theorem 2", pl.size, model.p, model.tau_f)


# -- derived long-wave criterion ---------------------------------------------------------------
def _perturbation(P0: Any, Pl: Any, Pe: Any, Pll: Any, Ple: Any, Pee: Any,
                  solve: Callable[[Any, Any, Any], Any], nullvec: Callable[[Any], Any]) -> tuple[Any, Any]:
    """Second-order perturbation of the translation branch; works for SymPy or NumPy matrices."""
    n = P0.shape[0]
    x0 = np.ones(n) if isinstance(P0, np.ndarray) else sp.ones(n, 1)
    w = nullvec(P0)
    dot: Callable[[Any, Any, Any], Any] = ((lambda u, M, x: u @ M @ x) if isinstance(P0, np.ndarray)
                                           else (lambda u, M, x: (u.T * M * x)[0, 0]))
    denom = dot(w, Pl, x0)
    lam1 = -dot(w, Pe, x0) / denom
    rhs = -(Pl * lam1 + Pe) @ x0 if isinstance(P0, np.ndarray) else -(Pl * lam1 + Pe) * x0
    x1 = solve(P0, rhs, w)
    second = (Pl * lam1 + Pe)
    third = Pll * lam1**2 / 2 + Ple * lam1 + Pee / 2
    lam2 = -(dot(w, second, x1) + dot(w, third, x0)) / denom
    return lam1, lam2


def _sympy_solve(P0: Any, rhs: Any, w: Any) -> Any:
    """Solve the singular system ``P0 x = rhs`` with the gauge ``x[0] = 0``."""
    n = P0.shape[0]
    drop = next(i for i in range(n) if w[i] != 0)  # a dependent equation
    rows = [i for i in range(n) if i != drop]
    A = P0.extract(rows, list(range(1, n)))
    sol = A.LUsolve(rhs.extract(rows, [0]))
    return sp.Matrix([0] + list(sol))


def _sympy_nullvec(P0: Any) -> Any:
    ns = P0.T.nullspace()
    if len(ns) != 1:
        raise ValueError("the translation root is not simple (degenerate equilibrium)")
    return ns[0]


def _numpy_solve(P0: np.ndarray, rhs: np.ndarray, w: np.ndarray) -> np.ndarray:
    x = np.linalg.lstsq(P0[:, 1:], rhs, rcond=None)[0]
    return np.concatenate(([0.0], x))


def _numpy_nullvec(P0: np.ndarray) -> np.ndarray:
    u, s, vh = np.linalg.svd(P0.T)
    return cast(np.ndarray, vh[-1].conj())  # numpy types the SVD factors' rows as Any


class LongWaveCriterion:
    """The long-wave criterion derived symbolically from a model (common-point case).

    Parameters
    ----------
    model : PlatoonModel
    arrangement : Arrangement
    method : DelayMethod or str
        The delay treatment inside the expansion (``exact`` and ``pade:K`` agree here; the
        first-order ``taylor`` treatment drops the ``tau^2`` terms).

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement
    >>> lw = LongWaveCriterion(PlatoonModel("ovm"), Arrangement.uniform(1))
    >>> lw.lambda2
    -V'**2/a + V'/2
    >>> lw.critical
    [2*V']
    """

    def __init__(self, model: PlatoonModel, arrangement: Arrangement,
                 method: DelayMethod | str = "exact") -> None:
        self.model, self.arrangement = model, arrangement
        self.method = DelayMethod.parse(method)

    @cached_property
    def _coefficients(self) -> tuple[sp.Expr, sp.Expr]:
        m = self.model
        return _symbolic_expansion(m.connection, self.arrangement, m.base, m.delay_target,
                                   bool(m.reaction_delay), self.method)

    @property
    def lambda1(self) -> sp.Expr:
        """First-order coefficient: ``Im lambda = lambda_1 theta`` for long waves."""
        return self._coefficients[0]

    @property
    def lambda2(self) -> sp.Expr:
        """Second-order coefficient: long waves are stable iff ``lambda_2 > 0``."""
        return self._coefficients[1]

    @cached_property
    def critical(self) -> list[sp.Expr]:
        """The roots in ``a`` of ``lambda_2 = 0`` (the candidate boundaries), as SymPy expressions."""
        num = sp.numer(sp.together(self.lambda2))
        return [r for r in sp.solve(num, a) if r != 0]

    def values(self) -> dict[sp.Symbol, float]:
        """Numeric values of ``p`` and the delays of the model."""
        v = self.model.values
        return {p: v[p], tau_f: v[tau_f], tau_b: v[tau_b], tau_r: v[tau_r]}

    @cached_property
    def _numeric(self) -> tuple[Callable[[float, float], Any], list[Callable[[float], Any]]]:
        """``lambda_2(V', a)`` and the coefficients in ``a`` of its numerator and denominator
        (compiled once per model structure; the model's ``p`` and delays are arguments)."""
        m = self.model
        f, num, den = _compiled(m.connection, self.arrangement, m.base, m.delay_target,
                                bool(m.reaction_delay), self.method)
        args = [self.values()[s] for s in _PARAMS]
        return (lambda vp, x: f(vp, x, *args)), [lambda vp: num(vp, *args), lambda vp: den(vp, *args)]

    def _roots(self, slope: float, which: int, a_max: float = np.inf) -> list[float]:
        c = np.array(self._numeric[1][which](float(slope)), dtype=complex).ravel()
        c = np.trim_zeros(c, "f")
        if c.size < 2:
            return []
        return sorted(float(r.real) for r in np.roots(c)
                      if abs(r.imag) < 1e-9 * (1 + abs(r)) and 0 < r.real < a_max)

    def critical_values(self, slope: float) -> list[float]:
        """Positive real roots in ``a`` of ``lambda_2 = 0`` at ``V' = slope``."""
        return self._roots(slope, 0)

    def stable_set(self, slope: float, a_max: float) -> list[tuple[float, float]]:
        """Intervals of ``(0, a_max]`` where ``lambda_2 > 0`` at ``V' = slope``.

        Boundaries are the positive roots of the numerator and denominator of ``lambda_2``
        (as a rational function of ``a``); the sign is evaluated between them.
        """
        pts = [0.0, *sorted(set(self._roots(slope, 0, a_max) + self._roots(slope, 1, a_max))), float(a_max)]
        f = self._numeric[0]
        out: list[tuple[float, float]] = []
        for lo, hi in zip(pts[:-1], pts[1:]):
            if hi > lo and float(np.real(f(float(slope), 0.5 * (lo + hi)))) > 0:
                if out and out[-1][1] == lo:
                    lo = out.pop()[0]
                out.append((lo, hi))
        return out

    def latex(self) -> str:
        """``lambda_1``, ``lambda_2`` and the criterion as LaTeX."""
        return (rf"\lambda_1 = {sp.latex(self.lambda1)},\quad \lambda_2 = {sp.latex(self.lambda2)},"
                rf"\quad \text{{stable iff }} \lambda_2 > 0")


@lru_cache(maxsize=128)
def _symbolic_expansion(connection: Connection, arrangement: Arrangement, base: CarFollowingModel,
                        delay_target: DelayTarget, reaction: bool, method: DelayMethod) -> tuple[Any, Any]:
    """``(lambda_1, lambda_2)`` in the symbols ``a, V', p, tau_f, tau_b, tau_r``; cached, since
    the delay values only enter by substitution."""
    model = PlatoonModel(connection, base=base, delay_target=delay_target,
                         reaction_delay=1.0 if reaction else 0.0)
    ring = LinearRing(model, arrangement)
    eps = sp.Symbol("epsilon")
    M = ring.symbolic_mode_matrix(-sp.I * eps, method)
    at0 = {lam: 0, eps: 0}
    d: Callable[..., Any] = lambda *v: sp.diff(M, *v).subs(at0) if v else M.subs(at0)
    lam1, lam2 = _perturbation(d(), d(lam), d(eps), d(lam, lam), d(lam, eps), d(eps, eps),
                               _sympy_solve, _sympy_nullvec)
    return sp.simplify(lam1), sp.simplify(sp.expand(lam2))


_PARAMS = (p, tau_f, tau_b, tau_r)


@lru_cache(maxsize=128)
def _compiled(connection: Connection, arrangement: Arrangement, base: CarFollowingModel, delay_target: DelayTarget,
              reaction: bool, method: DelayMethod) -> tuple[Callable[..., Any], Callable[..., Any], Callable[..., Any]]:
    """NumPy functions of ``lambda_2`` and of its numerator/denominator coefficients in ``a``."""
    lam2 = sp.together(_symbolic_expansion(connection, arrangement, base, delay_target, reaction, method)[1])
    polys = [sp.Poly(sp.expand(part), a) for part in (sp.numer(lam2), sp.denom(lam2))]
    f = sp.lambdify((Vp, a, *_PARAMS), lam2, "numpy")
    num, den = (sp.lambdify((Vp, *_PARAMS), list(poly.all_coeffs()), "numpy") for poly in polys)
    return f, num, den


def longwave_coefficients(ring: LinearRing, h: float, sens: float,
                          method: DelayMethod | str = "exact") -> tuple[float, float]:
    """Numeric ``(lambda_1, lambda_2)`` at headway ``h`` and sensitivity ``sens``.

    The derivatives of ``P(lambda, eps)`` at the origin are formed analytically from the
    linearized couplings (delay factors: ``E'(0) = -tau``, ``E''(0) = tau^2``, or 0 for the
    first-order Taylor treatment), independently of the symbolic route.
    """
    method = DelayMethod.parse(method)
    cp = ring.couplings(h, sens)
    n = ring.n
    e2 = 0.0 if method.kind == "taylor" else 1.0
    mats = {k: np.zeros((n, n)) for k in ("0", "l", "e", "ll", "le", "ee")}
    reaction = cp.total_lag - cp.lag
    for r, c, s, lag, tr, kind, v in zip(cp.row, cp.col, cp.shift, cp.lag, reaction, cp.order, cp.coefficient):
        L = lag + tr  # E(tau_r) E(lag) = exp(-lambda (tau_r + lag)) to second order
        # g(lambda) = lambda^kind E(lambda, L); its Taylor coefficients at 0
        if kind == 0:
            g0, g1, g2 = 1.0, -L, e2 * L * L + (0.0 if e2 else 2 * lag * tr)
        else:
            g0, g1, g2 = 0.0, 1.0, -2 * L
        # h(eps) = exp(eps s): 1, s, s^2
        mats["0"][r, c] -= v * g0
        mats["l"][r, c] -= v * g1
        mats["e"][r, c] -= v * g0 * s
        mats["ll"][r, c] -= v * g2
        mats["le"][r, c] -= v * g1 * s
        mats["ee"][r, c] -= v * g0 * s * s
    mats["ll"] += 2 * np.eye(n)
    lam1, lam2 = _perturbation(mats["0"], mats["l"], mats["e"], mats["ll"], mats["le"], mats["ee"],
                               _numpy_solve, _numpy_nullvec)
    return float(np.real(lam1)), float(np.real(lam2))


def has_symbolic_longwave(base: CarFollowingModel) -> bool:
    """Whether :class:`LongWaveCriterion` applies: partials in ``a`` and ``V'`` only, polynomial
    in ``a`` (so ``lambda_2`` is rational in ``a``); otherwise use :func:`longwave_coefficients`.

    Examples
    --------
    >>> from stability import ovm, idm
    >>> has_symbolic_longwave(ovm()), has_symbolic_longwave(idm())
    (True, False)
    """
    form = base.sensitivity_form
    return (form is not None and form[0] == 1
            and all(d.free_symbols <= {a, Vp} for d in base.symbolic_partials))


# -- Wilson & Ward (2011) --------------------------------------------------------------------
def wilson_ward(base: CarFollowingModel, headway: ArrayLike, sensitivity: ArrayLike) -> np.ndarray:
    """``f_v^2/2 - f_dv f_v - f_h`` at the steady state (``> 0``: long waves stable).

    Parameters
    ----------
    base : CarFollowingModel
    headway, sensitivity : float or array_like
        Broadcast together.

    Examples
    --------
    >>> from stability import ovm
    >>> from stability.ovf import CosineOVF
    >>> x = wilson_ward(ovm(), 22.0, 2 * CosineOVF().derivative(22.0))   # OVM: a = 2 V'
    >>> abs(float(x)) < 1e-12
    True
    """
    fh, fdv, fv = base.partials(headway, sensitivity)
    return fv**2 / 2 - fdv * fv - fh


def wilson_ward_expression(base: CarFollowingModel) -> sp.Expr:
    """The Wilson & Ward expression from the symbolic partials (``V'`` kept as a symbol).

    Examples
    --------
    >>> from stability import ovm
    >>> wilson_ward_expression(ovm())
    -V'*a + a**2/2
    """
    fh, fdv, fv = base.symbolic_partials
    return fv**2 / 2 - fdv * fv - fh


def wilson_ward_critical(base: CarFollowingModel, headway: float, a_max: float = 5.0) -> float | None:
    """Lower end of the interval of ``a`` reaching ``a_max`` where the Wilson & Ward test holds.

    From :func:`positive_intervals`; ``None`` when the test fails at ``a_max``.

    Examples
    --------
    >>> from stability.models import fvdm
    >>> round(wilson_ward_critical(fvdm(), 22.0), 6)      # Jiang et al.: a > 2 (V' - lambda_dv)
    1.094395
    """
    iv = positive_intervals(lambda x: float(wilson_ward(base, float(headway), x)), a_max, 400)
    return StableIntervals(iv, a_max).critical_a


def positive_intervals(f: Callable[[float], float], a_max: float, points: int) -> list[tuple[float, float]]:
    """Intervals of ``(0, a_max]`` where the scalar function ``f(a) > 0``: sign changes on a
    geometric grid of ``points`` values from ``1e-6 a_max``, each refined by Brent's method.

    The pairs end at ``a_max`` itself (a number, not ``None``); ``StableIntervals(pairs, a_max)``
    (:class:`~stability.intervals.StableIntervals`) reads them as a stable set.

    Examples
    --------
    >>> [(round(lo, 12), hi) for lo, hi in positive_intervals(lambda x: x - 1.5, 5.0, 50)]
    [(1.5, 5.0)]
    """
    from scipy.optimize import brentq

    grid = np.geomspace(1e-6 * a_max, a_max, points)
    vals = np.array([f(x) for x in grid])
    edges = [brentq(f, grid[k], grid[k + 1], xtol=1e-14, rtol=4 * np.finfo(float).eps)
             for k in np.flatnonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0)]
    pts = [0.0, *edges, float(a_max)]
    return [(lo, hi) for lo, hi in zip(pts[:-1], pts[1:]) if f(0.5 * (lo + hi)) > 0]
