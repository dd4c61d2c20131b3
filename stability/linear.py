"""Symbolic linearization of a platoon ring and its block-circulant reduction per Fourier mode.

Around the steady state, write ``x_j(t) = x*_j(t) + xi_j e^{lambda t}``. Each vehicle's law
(:mod:`stability.platoon`) is linearized with SymPy: every effective headway ``H_k`` is a
linear expression in delayed positions, and the chain rule gives::

    delta x_i'' = sum_k w_k [f_h dH_k + f_dv d(dH_k/dt)] + f_v delta v_i       (at t - tau_r).

The ring is ``m`` copies of a cell of ``n`` vehicles, so the linear system is block-circulant;
the Fourier mode ``xi_{c+1} = e^{i theta} xi_c`` of the cells reduces it to one ``n x n``
matrix function per mode, ::

    P(lambda, theta) = lambda^2 I - E(tau_r) [ F_v lambda + sum_e c_e lambda^{s_e} E(tau_e) e^{i theta m_e} ],

(``E(tau_r)`` a diagonal matrix when the vehicles have their own reaction times) whose
determinant is the mode's characteristic function (``E`` is the delay factor of
:mod:`stability.delays`). When all terms are linearized at one point (delays on whole headways,
the paper's reading) this is ``lambda^2 I - E(tau_r)[f_v lambda + (f_h + f_dv lambda) K(lambda, theta)]``
with a coupling matrix ``K`` that depends on neither the headway nor the sensitivity.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, cached_property
from typing import Any, cast

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from .arrangement import Arrangement
from .chain import ChainDeterminant
from .delays import DelayMethod
from .equilibrium import Equilibrium, equilibrium, term_headways
from .platoon import PlatoonModel, VehicleLaw
from .symbols import lam as lam_sym, p as p_sym, tau_b, tau_f, tau_r, theta as theta_sym
from .vehicles import VehicleRing, vehicle_values

__all__ = ["LinearRing", "DelaySystem", "Couplings", "F_h", "F_dv", "F_v"]

#: Partial derivatives of the base law at the equilibrium, as symbols.
F_h, F_dv, F_v = sp.symbols("f_h f_Delta_v f_v")

_VALUE_SYMBOLS = (p_sym, tau_f, tau_b, tau_r)

#: From this many vehicles per cell the chain determinant (O(n)) replaces dense ones (O(n^3)):
#: dense pencils (heterogeneous cells, remote delays) and, from the second number on, the
#: per-frequency eigenvalues of the common-point case (measured: ``benchmarks/bench_chain.py``).
CHAIN_MIN_VEHICLES, CHAIN_MIN_VEHICLES_COMMON = 16, 64


@cache
def _state(kind: str, offset: int, lag: sp.Expr) -> sp.Symbol:
    """The symbol of a delayed state ``x_{i+offset}(t - lag)`` or ``v_{i+offset}(t - lag)``."""
    lagtxt = "t" if lag == 0 else f"t - {sp.sstr(lag)}"
    return sp.Symbol(f"{kind}_{{i{offset:+d}}}({lagtxt})")


@dataclass(frozen=True)
class _LinearLaw:
    expression: sp.Expr
    #: (kind, offset, lag, term index, partial index, factor) per linear coupling
    entries: tuple[tuple[Any, ...], ...]
    numeric: Callable[..., Any]


@cache
def _linearize_law(law: VehicleLaw, remote_only: bool, common_point: bool) -> _LinearLaw:
    """Linearize one vehicle law symbolically (cached: laws repeat around a ring)."""
    expr = sp.S.Zero
    partials = []
    for k, term in enumerate(law.terms):
        fh, fdv, fv = (F_h, F_dv, F_v) if common_point else sp.symbols(
            f"f_h^({k}) f_Delta_v^({k}) f_v^({k})")
        partials.append((fh, fdv, fv))
        sign = 1 if term.offset > 0 else -1
        self_lag = sp.S.Zero if remote_only else term.delay
        X_rem, X_self = _state("x", term.offset, term.delay), _state("x", 0, self_lag)
        V_rem, V_self = _state("v", term.offset, term.delay), _state("v", 0, self_lag)
        H = sign * (X_rem - X_self) / term.gaps
        DV = sign * (V_rem - V_self) / term.gaps
        states = (X_rem, X_self, V_rem, V_self)
        # chain rule: the base law's partials times the headway's own derivatives
        dH = sum(sp.diff(H, s) * s for s in states)
        dDV = sum(sp.diff(DV, s) * s for s in states)
        expr += term.weight * (fh * dH + fdv * dDV + fv * _state("v", 0, sp.S.Zero))
    expr = sp.expand(expr)
    keys = {}
    for term in law.terms:
        for lag in (term.delay, sp.S.Zero):
            for off in (term.offset, 0):
                for kind in ("x", "v"):
                    keys[_state(kind, off, lag)] = (kind, off, lag)
    entries = []
    for s in sorted(expr.free_symbols & set(keys), key=str):
        kind, offset, lag = keys[s]
        coeff = sp.expand(expr.coeff(s))
        for k, syms in enumerate(partials if not common_point else partials[:1]):
            for pi, F in enumerate(syms):
                factor = coeff.coeff(F)
                if factor != 0:
                    entries.append((kind, offset, lag, k, pi, factor))
    numeric = sp.lambdify(_VALUE_SYMBOLS, ([e[5] for e in entries], [e[2] for e in entries]), "math")
    collected = sp.collect(expr, [x for syms in partials for x in syms])
    return _LinearLaw(collected, tuple(entries), numeric)


@dataclass(frozen=True)
class DelaySystem:
    """A linear delay system ``u'(t) = sum_j B_j u(t - lags_j)`` (``lags[0] == 0``).

    ``u = (xi, xi')`` of one Fourier mode; matrices are complex ``2n x 2n``.
    """

    lags: tuple[float, ...]
    matrices: tuple[np.ndarray, ...]

    @property
    def dimension(self) -> int:
        """Size of the state ``u`` (``2n``)."""
        return int(self.matrices[0].shape[0])

    def characteristic_matrix(self, lam: ArrayLike) -> np.ndarray:
        """``lam I - sum_j B_j exp(-lam lags_j)``, batched over ``lam``."""
        lam = np.asarray(lam, dtype=complex)
        eye = np.eye(self.dimension)
        out: np.ndarray = lam[..., None, None] * eye
        for lag, B in zip(self.lags, self.matrices):
            out = out - np.exp(-lam * lag)[..., None, None] * B
        return out


@dataclass(frozen=True, eq=False)
class Couplings:
    """The linearized laws of one cell as a flat list of couplings (numbers, not symbols).

    Coupling ``e`` contributes to the acceleration of cell vehicle ``row[e]`` of cell ``c``:

        delta x''_{row, c}(t) += coefficient[e] * (d/dt)^order[e] delta x_{col, c + shift}(t - lag[e] - tau_r),

    so ``order`` 0 reads a position and 1 a speed, and ``shift`` counts cells ahead (``+``) or
    behind (``-``). Self-couplings (``col == row``, ``shift == 0``) include the ``f_v`` term.
    Couplings whose partial derivative vanishes at this point are kept, with coefficient 0.

    Attributes
    ----------
    row, col, shift, order : ndarray of int
    lag : ndarray of float
        Communication delay of the coupling, s (the reaction time comes on top).
    coefficient : ndarray of float
        Weight times the base law's partial derivative at the linearization point.
    reaction_delay : float
        ``tau_r``, s: delays every coupling of every vehicle (``nan`` when the vehicles have
        reaction times of their own: see ``reaction``).
    reaction : ndarray of float, optional
        The reaction time of each coupling's vehicle (its row), s; ``None``: ``reaction_delay``.
    """

    row: np.ndarray
    col: np.ndarray
    shift: np.ndarray
    lag: np.ndarray
    order: np.ndarray
    coefficient: np.ndarray
    reaction_delay: float
    reaction: np.ndarray | None = None

    @property
    def total_lag(self) -> np.ndarray:
        """Each coupling's whole delay, communication plus reaction time, s."""
        return self.lag + (self.reaction_delay if self.reaction is None else self.reaction)


class LinearRing:
    """The linearization of a :class:`~stability.platoon.PlatoonModel` on a ring of cells.

    Parameters
    ----------
    model : PlatoonModel
    arrangement : Arrangement
        The repeating cell.

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement, LinearRing
    >>> ring = LinearRing(PlatoonModel("none"), Arrangement.uniform(2))
    >>> ring.linearized_laws[1]
    f_Delta_v*(-v_{i+0}(t) + v_{i+1}(t)) + f_h*(-x_{i+0}(t) + x_{i+1}(t)) + f_v*v_{i+0}(t)
    """

    def __init__(self, model: PlatoonModel, arrangement: Arrangement, vehicles: VehicleRing | None = None,
                 scan: str = "a") -> None:
        if vehicles is not None:
            if vehicles.arrangement != arrangement:
                raise ValueError(f"the vehicles are for the arrangement {vehicles.arrangement.label}, "
                                 f"not {arrangement.label}")
            vehicles.sensitivities(scan, 1.0)  # refuses an unknown scan, or one with no such class
            common = vehicles.uniform_delays(model)
            if common is not None and vehicles.own_delays:  # one set of delays: the model's
                model = dataclasses.replace(model, delay=common["delay"], delay_bwd=common["delay_bwd"],
                                            reaction_delay=common["reaction_delay"])
            if vehicles.is_uniform(scan) and common is not None:  # one law, one a: the homogeneous ring
                model = dataclasses.replace(model, base=vehicles.laws[0])
                vehicles = None
        self.model = model
        self.arrangement = arrangement
        #: The vehicles' own laws and parameters (``None``: every vehicle has the model's base law).
        self.vehicles = vehicles
        #: What the sensitivity argument ``a`` of :meth:`partial_values` sets
        #: (:meth:`.VehicleRing.sensitivities`).
        self.scan = scan
        self.laws = model.laws(arrangement)
        self.n = arrangement.size
        #: All terms linearized at one point: the fast coupling-matrix path applies.
        self.common_point = vehicles is None and (
            model.delay_target == "headway" or (model.tau_f == 0 and model.tau_b == 0))
        self._equilibria: dict[float, Any] = {}
        #: the values of the model's symbols per vehicle (its own delays)
        self._values = vehicle_values(model, vehicles, self.n)
        self._linearize()

    # -- symbolic linearization -------------------------------------------------------------
    def _linearize(self) -> None:
        remote_only = self.model.delay_target == "remote"
        rows: list[tuple[Any, ...]] = []
        self._term_points: list[tuple[int, int]] = []
        for q, law in enumerate(self.laws):
            lin = _linearize_law(law, remote_only, self.common_point)
            if not self.common_point:
                first = len(self._term_points)
                self._term_points.extend((q, k) for k in range(len(law.terms)))
            factors, lags = lin.numeric(*(self._values[q][s] for s in _VALUE_SYMBOLS))
            for (kind, offset, _lag, k, pi, _f), factor, lag in zip(lin.entries, factors, lags):
                if factor == 0.0:
                    continue
                point = 0 if self.common_point else first + k
                rows.append((q, (q + offset) % self.n, (q + offset) // self.n, float(lag),
                             0 if kind == "x" else 1, point, pi, float(factor)))
        if self.common_point:
            self._term_points = [(0, 0)]
        arr = list(zip(*rows))
        self._row, self._col, self._shift = (np.array(x, dtype=int) for x in arr[:3])
        self._lag = np.array(arr[3], dtype=float)
        self._kind, self._point, self._partial = (np.array(x, dtype=int) for x in arr[4:7])
        self._factor = np.array(arr[7], dtype=float)
        self._reaction = self.reaction_delays[self._row]
        self._check_structure()

    @cached_property
    def linearized_laws(self) -> list[sp.Expr]:
        """Linearized acceleration of each cell vehicle (rear to front), in delayed states.

        Every state is further delayed by the reaction time ``tau_r``.
        """
        remote_only = self.model.delay_target == "remote"
        out = []
        for q, law in enumerate(self.laws):
            expr = _linearize_law(law, remote_only, self.common_point).expression
            if not self.common_point:
                expr = expr.subs({s: sp.Symbol(str(s).replace("(", f"({q};"))
                                  for s in expr.free_symbols if str(s).startswith("f_")})
            out.append(expr)
        return out

    def _check_structure(self) -> None:
        """In the common-point case the dv-couplings mirror the headway couplings exactly."""
        if not self.common_point:
            return
        x = self._kind == 0
        dvm = (self._kind == 1) & (self._partial == 1)
        key: Callable[[np.ndarray], list[Any]] = lambda m: sorted(
            zip(self._row[m], self._col[m], self._shift[m], self._lag[m], self._factor[m]))
        if key(x) != key(dvm) or np.any(self._partial[x] != 0):
            raise RuntimeError("internal: headway and relative-speed couplings differ")

    @cached_property
    def reaction_delays(self) -> np.ndarray:
        """Each cell vehicle's reaction time, s (rear to front)."""
        return np.array([float(v[tau_r]) for v in self._values]) if self._values else np.zeros(0)

    @property
    def uniform_reaction(self) -> bool:
        """Whether every vehicle has the same reaction time (:attr:`reaction_delay`)."""
        r = self.reaction_delays
        return bool(np.all(r == r[0]))

    @property
    def reaction_delay(self) -> float:
        """The reaction time ``tau_r`` of every vehicle, s.

        Raises
        ------
        ValueError
            When the vehicles have reaction times of their own (:attr:`reaction_delays`).
        """
        if not self.uniform_reaction:
            raise ValueError("the vehicles have reaction times of their own: see reaction_delays")
        return float(self.reaction_delays[0])

    @property
    def delayed(self) -> bool:
        """Whether some coupling is delayed (a communication delay or a reaction time)."""
        return bool(len(self.lags) > 1 or np.any(self.reaction_delays > 0))

    @property
    def max_delay(self) -> float:
        """The longest delay of any coupling, communication and reaction time together, s."""
        return float(np.max(self._lag + self._reaction, initial=0.0))

    @cached_property
    def lags(self) -> tuple[float, ...]:
        """Distinct communication lags of the couplings (0 first)."""
        return tuple(sorted(set(self._lag.tolist()) | {0.0}))

    # -- numeric evaluation -----------------------------------------------------------------
    def partial_values(self, h: float, a: float) -> np.ndarray:
        """``(f_h, f_dv, f_v)`` at every linearization point, shape ``(points, 3)``."""
        base = self.model.base
        if self.common_point:
            return np.array(base.partials(float(h), float(a)), dtype=float)[None, :]
        if self.vehicles is None:
            eq = equilibrium(self.model, self.arrangement, float(h), float(a))
            hs = term_headways(self.model, self.laws, eq.headways, eq.speed)
            return np.array([base.partials(hs[q][k], float(a), speed=eq.speed) for q, k in self._term_points])
        eq = self.equilibrium(h)
        hs = term_headways(self.model, self.laws, eq.headways, eq.speed, self._values)
        q = np.array([q for q, _ in self._term_points])
        H = np.array([hs[q_][k] for q_, k in self._term_points])
        sens = self.vehicles.sensitivities(self.scan, float(a))[q]
        out = np.empty((q.size, 3))
        law_of = self.vehicles.law_of[q]
        for L, law in enumerate(self.vehicles.laws):  # one call per distinct law
            sel = law_of == L
            out[sel] = np.stack(law.partials(H[sel], sens[sel], speed=np.full(int(sel.sum()), eq.speed)), axis=-1)
        return out

    def equilibrium(self, h: float) -> Equilibrium:
        """The steady state at mean headway ``h`` (m): each vehicle's headway and the common speed."""
        h = float(h)
        if h not in self._equilibria:
            if len(self._equilibria) > 512:
                self._equilibria.clear()
            self._equilibria[h] = (self.vehicles.equilibrium(self.model, h) if self.vehicles is not None
                                   else equilibrium(self.model, self.arrangement, h))
        out: Equilibrium = self._equilibria[h]
        return out

    @cached_property
    def sensitivity_form(self) -> tuple[int, int] | None:
        """``(k, d)``: the partials are polynomials of degree ``d`` in ``a^(1/k)`` for every
        vehicle (:attr:`.CarFollowingModel.sensitivity_form`), or ``None``."""
        laws = [self.model.base] if self.vehicles is None else list(self.vehicles.laws)
        forms = [law.sensitivity_form for law in laws]
        if any(f is None for f in forms):
            return None
        ks = [f[0] for f in forms if f is not None]
        ds = [f[1] * (2 if f[0] == 1 and max(ks) == 2 else 1) for f in forms if f is not None]
        return max(ks), max(ds)

    def couplings(self, h: float | None = None, a: float | None = None,
                  partials: np.ndarray | None = None) -> Couplings:
        """The couplings of :meth:`mode_matrix` at headway ``h`` and sensitivity ``a``.

        The same numbers the mode matrix is assembled from, for consumers that need the
        vehicles' equations one coupling at a time (transfer functions, state-space models,
        bounds and expansions of the characteristic function).

        Parameters
        ----------
        h, a : float, optional
            Headway (m) and sensitivity (1/s) of the linearization point.
        partials : ndarray, shape (points, 3), optional
            Instead of ``h`` and ``a``: the values ``(f_h, f_dv, f_v)`` at each linearization
            point (:meth:`partial_values`), or any other numbers to weight the couplings with
            (e.g. bounds on their moduli); ``coefficient[e]`` is then the coupling's weight
            times its entry of ``partials``.

        Examples
        --------
        >>> from stability import PlatoonModel, Arrangement, LinearRing
        >>> ring = LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1))
        >>> c = ring.couplings(22.0, 0.6)
        >>> [(int(s), int(o), round(float(k), 6))       # the OVM has f_dv = 0: skip those
        ...  for s, o, k in zip(c.shift, c.order, c.coefficient) if k != 0]
        [(0, 1, -0.6), (0, 0, -0.628319), (1, 0, 0.628319)]
        >>> bool(np.all(ring.couplings(partials=ring.partial_values(22.0, 0.6)).coefficient
        ...             == c.coefficient))
        True
        """
        if partials is None:
            if h is None or a is None:
                raise TypeError("couplings needs the headway h and sensitivity a, or partials")
            partials = self.partial_values(h, a)
        elif h is not None or a is not None:
            raise TypeError("give either h and a, or partials, not both")
        pv = np.asarray(partials)
        uniform = self.uniform_reaction
        return Couplings(self._row.copy(), self._col.copy(), self._shift.copy(), self._lag.copy(),
                         self._kind.copy(), self._factor * pv[self._point, self._partial],
                         self.reaction_delay if uniform else np.nan,
                         None if uniform else self._reaction.copy())

    def coupling_matrix(self, lam: ArrayLike, theta: ArrayLike, method: DelayMethod | str = "exact") -> np.ndarray:
        """The coupling matrix ``K(lambda, theta)`` (common-point case).

        ``lam`` and ``theta`` broadcast together; the result has their shape plus ``(n, n)``.

        Examples
        --------
        >>> from stability import PlatoonModel, Arrangement, LinearRing
        >>> K = LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1)).coupling_matrix(0.0, np.pi)
        >>> np.round(complex(K[0, 0]), 12)
        np.complex128(-2+0j)
        """
        if not self.common_point:
            raise ValueError("the coupling matrix needs all terms linearized at one point")
        method = DelayMethod.parse(method)
        lam, theta = np.broadcast_arrays(np.asarray(lam, dtype=complex), np.asarray(theta, dtype=float))
        K = np.zeros(lam.shape + (self.n, self.n), dtype=complex)
        delay = {lag: method.factor(lam, lag) for lag in self.lags}
        for e in np.flatnonzero(self._kind == 0):
            w = self._factor[e] * delay[self._lag[e]]
            if self._shift[e]:
                w = w * np.exp(1j * self._shift[e] * theta)
            K[..., self._row[e], self._col[e]] += w
        return K

    def mode_matrix(self, lam: ArrayLike, theta: float, h: float, a: float,
                    method: DelayMethod | str = "exact", partials: np.ndarray | None = None,
                    absolute: bool = False) -> np.ndarray:
        """``P(lambda, theta)`` at headway ``h`` and sensitivity ``a``, batched over ``lam``.

        With ``absolute=True``, the sum of the absolute values of its terms instead: the scale
        against which a residual ``sigma_min(P)`` is judged (normwise backward error).
        """
        mag = np.abs if absolute else (lambda x: x)
        method = DelayMethod.parse(method)
        lam = np.asarray(lam, dtype=complex)
        pv = self.partial_values(h, a) if partials is None else partials
        coeff = self._factor * pv[self._point, self._partial]
        phase = np.exp(1j * theta * self._shift)
        P = np.zeros(lam.shape + (self.n, self.n), dtype=complex)
        for lag in self.lags:
            for kind in (0, 1):
                sel = (self._lag == lag) & (self._kind == kind)
                if not np.any(sel):
                    continue
                M = np.zeros((self.n, self.n), dtype=complex)
                np.add.at(M, (self._row[sel], self._col[sel]), coeff[sel] * phase[sel])
                w = method.factor(lam, lag) * (lam if kind else 1.0)
                P = P - mag(w)[..., None, None] * mag(M)
        if self.uniform_reaction:
            P = mag(method.factor(lam, self.reaction_delay))[..., None, None] * P
        else:  # each row delayed by its vehicle's reaction time
            P = mag(np.stack([method.factor(lam, r) for r in self.reaction_delays], axis=-1))[..., None] * P
        if absolute:
            # numpy types arithmetic on untyped arrays as Any
            return cast(np.ndarray, (np.abs(lam) ** 2)[..., None, None] * np.eye(self.n) - P)
        return cast(np.ndarray, P + (lam**2)[..., None, None] * np.eye(self.n))

    def characteristic(self, lam: ArrayLike, theta: float, h: float, a: float,
                       method: DelayMethod | str = "exact") -> np.ndarray:
        """The characteristic function ``det P(lambda, theta)``, batched over ``lam``.

        Evaluated through the chain of platoons (:mod:`stability.chain`, O(n)) where the cell
        has one and that is cheaper, else as a dense determinant.
        """
        if self.prefers_chain:
            lam = np.asarray(lam, dtype=complex)
            out = np.exp(self.log_characteristic(lam.ravel(), theta, method, self.partial_values(h, a)))
            return cast(np.ndarray, out.reshape(lam.shape))
        return cast(np.ndarray, np.linalg.det(self.mode_matrix(lam, theta, h, a, method)))  # numpy: Any

    @cached_property
    def chain(self) -> ChainDeterminant | None:
        """The cell as a cyclic chain of platoons (``None`` with fewer than three platoons)."""
        return ChainDeterminant.build(self.laws)

    @cached_property
    def _chain_slots(self) -> np.ndarray:
        assert self.chain is not None
        return self.chain.slots(self._row, self._col)

    @property
    def prefers_chain(self) -> bool:
        """Whether the O(n) chain determinant is cheaper than a dense one for this cell."""
        if self.vehicles is not None:  # heterogeneous: rows free of the scanned a make dense pencils singular
            return self.chain is not None
        limit = CHAIN_MIN_VEHICLES_COMMON if self.common_point else CHAIN_MIN_VEHICLES
        return self.n >= limit and self.chain is not None

    def log_characteristic(self, lam: ArrayLike, theta: ArrayLike, method: DelayMethod | str,
                           partials: np.ndarray, row_of: ArrayLike | None = None) -> np.ndarray:
        """``log det P(lambda, theta)`` at points ``lam`` (1-D), any branch of the phase.

        Parameters
        ----------
        lam : array_like of complex, shape (N,)
        theta : float or array_like, shape (R,)
            Mode angle, one per row of ``partials``.
        method : DelayMethod or str
        partials : ndarray, shape (points, 3) or (R, points, 3)
            ``(f_h, f_dv, f_v)`` at each linearization point (:meth:`partial_values`), one set
            per row.
        row_of : array_like of int, shape (N,), optional
            The row each point uses (default: row 0).

        Uses the chain of platoons where there is one (:attr:`chain`), else dense determinants.
        """
        method = DelayMethod.parse(method)
        lam = np.ascontiguousarray(np.asarray(lam, dtype=complex).ravel())
        pv = np.asarray(partials, dtype=float)
        pv = pv[None] if pv.ndim == 2 else pv
        th = np.broadcast_to(np.asarray(theta, dtype=float), (pv.shape[0],))
        rows = np.zeros(lam.size, dtype=np.int64) if row_of is None else np.asarray(row_of, dtype=np.int64)
        if self.chain is None:
            out = np.empty(lam.size, dtype=complex)
            for r in np.unique(rows):
                sel = rows == r
                sign, logabs = np.linalg.slogdet(self.mode_matrix(lam[sel], float(th[r]), 0.0, 0.0, method,
                                                                  partials=pv[r]))
                with np.errstate(divide="ignore"):
                    out[sel] = logabs + np.log(sign)
            return out
        return self.chain_factors(lam, th, method, pv, rows)[0]

    def chain_factors(self, lam: ArrayLike, theta: ArrayLike, method: DelayMethod | str, partials: np.ndarray,
                      row_of: ArrayLike | None = None, sigma: ArrayLike | None = None,
                      deflate: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``log det P`` and the phases of its factors through the chain of platoons
        (:meth:`.ChainDeterminant.evaluate`); arguments as :meth:`log_characteristic`, or, with
        ``sigma`` (one value per point), ``partials`` of shape ``(R, points, 3, D)``: their
        coefficients as polynomials in ``sigma``, lowest power first. ``deflate``: of
        ``det P / lambda`` (the translation root of mode 0 removed)."""
        if self.chain is None:
            raise ValueError("this cell has no chain of platoons (fewer than three platoons)")
        method = DelayMethod.parse(method)
        lam = np.ascontiguousarray(np.asarray(lam, dtype=complex).ravel())
        pv = np.asarray(partials, dtype=float)
        if sigma is None:
            pv = (pv[None] if pv.ndim == 2 else pv)[..., None]
        th = np.broadcast_to(np.asarray(theta, dtype=float), (pv.shape[0],))
        rows = np.zeros(lam.size, dtype=np.int64) if row_of is None else np.asarray(row_of, dtype=np.int64)
        coef = (self._factor[None, None, :] * np.moveaxis(pv[:, self._point, self._partial, :], -1, 1)
                * np.exp(1j * th[:, None, None] * self._shift[None, None, :]))
        if self.uniform_reaction:
            lag_index = np.searchsorted(np.array(self.lags), self._lag)
            delay = np.stack([method.factor(lam, lag) for lag in self.lags], axis=-1)
            reaction = method.factor(lam, self.reaction_delay) * np.ones(lam.size)
        else:  # one delay factor per distinct (communication lag, reaction time) pair
            pairs, lag_index = np.unique(np.column_stack((self._lag, self._reaction)), axis=0, return_inverse=True)
            delay = np.stack([method.factor(lam, c) * method.factor(lam, r) for c, r in pairs], axis=-1)
            reaction = np.ones(lam.size, dtype=complex)
        return self.chain.evaluate(lam, rows, coef, self._chain_slots, np.ravel(lag_index).astype(np.int64),
                                   self._kind.astype(np.int64), delay, reaction,
                                   None if sigma is None else np.asarray(sigma, dtype=float).ravel(), deflate)

    def delay_system(self, theta: float, h: float, a: float) -> DelaySystem:
        """Mode ``theta`` as a first-order delay system in ``u = (xi, xi')`` (exact delays)."""
        pv = self.partial_values(h, a)
        coeff = self._factor * pv[self._point, self._partial] * np.exp(1j * theta * self._shift)
        n = self.n
        total = self._lag + self._reaction
        lags = sorted(set(total.tolist()) | {0.0})
        mats = []
        for lag in lags:
            B = np.zeros((2 * n, 2 * n), dtype=complex)
            if lag == 0.0:
                B[:n, n:] = np.eye(n)
            sel = total == lag
            np.add.at(B, (n + self._row[sel], self._col[sel] + n * self._kind[sel]), coeff[sel])
            mats.append(B)
        return DelaySystem(tuple(lags), tuple(mats))

    def matrix_polynomial(self, theta: float, h: float, a: float, method: DelayMethod | str,
                          partials: np.ndarray | None = None) -> np.ndarray:
        """Coefficients ``C_j`` (lowest power first) of ``Q(lambda) P(lambda, theta)``.

        ``Q`` is the product of the rational treatment's denominators (one per distinct
        communication delay and one per distinct reaction time), so the result is a matrix
        polynomial whose eigenvalues are the characteristic roots plus, possibly, zeros of ``Q``
        (Pade poles, all in the left half-plane). Shape ``(d+1, n, n)``.
        """
        method = DelayMethod.parse(method)
        if method.is_exact and self.delayed:
            raise ValueError("exact delays do not give a matrix polynomial")
        pv = self.partial_values(h, a) if partials is None else partials
        coeff = self._factor * pv[self._point, self._partial] * np.exp(1j * theta * self._shift)
        P = np.polynomial.polynomial
        one = np.ones(1)

        def rational(lag: float) -> tuple[np.ndarray, np.ndarray]:  # lowest power first
            if not lag:
                return one, one
            num, den = method.polynomials(lag)
            return num[::-1], den[::-1]

        # the factors of Q: ("c", lag) per communication delay, ("r", tau) per reaction time
        factors = [("c", lag) for lag in self.lags if lag]
        factors += [("r", float(r)) for r in np.unique(self.reaction_delays) if r]
        Q = one
        for _, lag in factors:
            Q = P.polymul(Q, rational(lag)[1])
        terms: list[tuple[np.ndarray, np.ndarray]] = [(P.polymul(Q, [0, 0, 1]), np.eye(self.n, dtype=complex))]
        groups = np.column_stack((self._lag, self._reaction, self._kind))
        for lag, react, kind in np.unique(groups, axis=0):
            sel = (self._lag == lag) & (self._reaction == react) & (self._kind == kind)
            scal = P.polymul(rational(lag)[0], rational(react)[0])
            for f in factors:  # Q without this coupling's own denominators
                if f != ("c", lag) and f != ("r", react):
                    scal = P.polymul(scal, rational(f[1])[1])
            M = np.zeros((self.n, self.n), dtype=complex)
            np.add.at(M, (self._row[sel], self._col[sel]), coeff[sel])
            terms.append((-P.polymul(scal, [0, 1]) if kind else -scal, M))
        deg = max(len(s) for s, _ in terms) - 1
        C = np.zeros((deg + 1, self.n, self.n), dtype=complex)
        for s, M in terms:
            C[: len(s)] += s[:, None, None] * M
        return C

    # -- symbolic characteristic function ---------------------------------------------------
    def symbolic_mode_matrix(self, theta: sp.Expr | float | None = None,
                             method: DelayMethod | str = "exact") -> sp.Matrix:
        """``P(lambda, theta)`` as a SymPy matrix in ``lambda``, ``theta``, ``a``, ``V'``, ``p``, delays.

        The base law's partials come from :attr:`.CarFollowingModel.symbolic_partials`.
        """
        if not self.common_point:
            raise ValueError("symbolic mode matrices are available for delays on whole headways")
        method = DelayMethod.parse(method)
        th = theta_sym if theta is None else sp.sympify(theta)
        partial = self.model.base.symbolic_partials
        lam = lam_sym
        P = sp.zeros(self.n, self.n)
        for q, law in enumerate(self.laws):
            for kind, offset, lag, _k, pi, factor in _linearize_law(law, False, True).entries:
                col, shift = (q + offset) % self.n, (q + offset) // self.n
                P[q, col] -= (factor * partial[pi] * method.symbolic(lam, lag)
                              * sp.exp(sp.I * th * shift) * (lam if kind == "v" else 1))
        if self.model.reaction_delay:
            P = P * method.symbolic(lam, tau_r)
        return P + lam**2 * sp.eye(self.n)

    def symbolic_characteristic(self, theta: sp.Expr | float | None = None,
                                method: DelayMethod | str = "exact") -> sp.Expr:
        """The mode's characteristic function ``det P(lambda, theta)`` as a SymPy expression.

        Examples
        --------
        >>> from stability import PlatoonModel, Arrangement, LinearRing
        >>> LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1)).symbolic_characteristic()
        -V'*a*exp(I*theta) + V'*a + a*lambda + lambda**2
        """
        return sp.expand(self.symbolic_mode_matrix(theta, method).det(method="berkowitz"))
