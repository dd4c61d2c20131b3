"""Hopf criticality of the nonlinear ring: first Lyapunov coefficients at stability boundaries.

A stability boundary of a ring (:mod:`stability.neutral`, :mod:`stability.maps`) is a crossing
of a root pair of one Fourier mode ``theta`` through ``+-i omega`` at a critical parameter
value. For the full nonlinear ring this is a Hopf bifurcation: a travelling wave (stop-and-go)
of that mode is born there. It is *supercritical* when the wave is born small and stable on the
unstable side (the amplitude grows like ``sqrt(|a - a_c|)``), *subcritical* when it is born
unstable on the stable side: then the uniform flow is only locally stable there, a large enough
perturbation ends in stop-and-go, and crossing the boundary makes the amplitude jump.

The equations
-------------
Each vehicle's law (:mod:`stability.platoon`) is ``x_i'' = sum_k w_k f(H_k, DV_k, v_i)``, all
read ``tau_r`` in the past; the effective headway ``H_k`` and relative speed ``DV_k`` of term
``k`` read the other vehicle ``tau_k`` earlier still (and the own position ``tau_k`` earlier,
or not, by the delay target). With ``y_i = x_i - x*_i(t)`` the deviation from the uniform
flow, every argument of ``f`` is its steady value plus a linear functional of the delayed
history of ``y``::

    dH_k  = sign(o_k) (y_{i+o_k}(t - T_k) - y_i(t - S_k)) / |o_k|,   dDV_k = d(dH_k)/dt,
    dv    = y_i'(t - tau_r),          T_k = tau_r + tau_k,  S_k = tau_r + (tau_k or 0).

So the only nonlinearity is ``f`` itself: the second and third derivatives of the right-hand
side are ``sum_k w_k D^2 f[z_k, z_k]`` and ``sum_k w_k D^3 f[z_k, z_k, z_k]`` of the vectors
``z_k = (dH_k, dDV_k, dv)``, with ``D^j f`` the base law's derivatives in ``(h, Delta_v, v)`` at
the term's steady state (derived with SymPy once per law, then compiled). On an exponential
eigenfunction ``y_{c, j}(t) = e^{mu t} e^{i theta c} u_j`` (cell ``c``, cell vehicle ``j``) the
functionals are numbers: ``dH_k = sign (e^{-mu T_k} e^{i theta s_k} u_col - e^{-mu S_k} u_j)/|o_k|``,
``dDV_k = mu dH_k``, ``dv = mu e^{-mu tau_r} u_j``.

Normal form (delay equations in characteristic-matrix form)
------------------------------------------------------------
The second-order system ``y'' = G(y_t)`` has the characteristic matrix
``P(lambda) = lambda^2 I - DG(lambda)`` per mode (the one of :meth:`.LinearRing.mode_matrix`,
assembled here from the same functionals). As a first-order system in ``(y, y')`` its
eigenfunctions are ``e^{lambda s} (q, lambda q)`` and its normalised adjoint reduces to the left
null vector ``p`` of ``P(i omega)`` with ``p P'(i omega) q = 1``, so the standard formulas of
the Hopf normal form for delay equations (e.g. Kuznetsov's book; Janssens 2010) read::

    P_theta(i omega) q = 0,   p P_theta(i omega) = 0,   p P_theta'(i omega) q = 1,
    P_{2 theta}(2 i omega) h20 = B(phi, phi),                      (mode 2 theta)
    P_0(0) h11 + s P_0'(0) 1 = B(phi, phi_bar),  sum(h11) = 0      (mode 0, bordered)
    c1 = p [C(phi, phi, phi_bar) + B(phi_bar, e^{2 i omega s} h20) + 2 B(phi, h11 + s t 1)] / 2,

``phi = e^{i omega s} q`` in mode ``theta``. The ring is block-circulant: ``B(phi, phi)`` lives in
mode ``2 theta``, ``B(phi, phi_bar)`` in mode 0 and the cubic terms in mode ``theta``, so every
solve is cell-sized, for a ring of any length (the full ring's eigenvector is
``(e^{i theta c} q)_c`` and its adjoint ``(e^{i theta c} p)_c / m``; the ``m`` cancels).

**The translation root.** Mode 0 always has the eigenvalue 0 (every vehicle shifted by the same
distance is again the uniform flow: ``P_0(0) 1 = 0``), so ``P_0(0)`` is singular on positions.
The dynamics depend only on headways and speeds and the ring length is fixed, i.e. on the
quotient by the translation; there the second-order forcing ``B(phi, phi_bar)`` is answered by
a new steady state with shifted headway offsets ``h11`` *and a common speed change* ``s``: in
positions the response is ``h11 + s t 1``, which solves ``y'' = DG(y_t) + r`` exactly when
``P_0(0) h11 + s P_0'(0) 1 = r`` (``DG`` of ``s t 1`` is ``-s P_0'(0) 1``). With the
normalisation ``sum(h11) = 0`` (the translation itself, which no headway sees) this bordered
system is non-singular whenever 0 is a simple root of mode 0. ``s r^2`` is then the change of
the mean speed on the wave (``HopfPoint.mean_speed_shift``), and ``h11 + s t`` enters ``c1``
through the delayed arguments (a speed change shifts remotely-delayed headways by ``s tau``).
This is Orosz & Stepan's (2004) treatment of the "essential" zero eigenvalue in the form of the
zero-Hopf normal form: the translation coordinate drifts at ``s |z|^2`` and feeds nothing back.

**Normalisation.** ``c1`` scales with ``|q|^2``: ``q`` is scaled so that the vehicle of the cell
whose speed swings most swings by ``|z|`` m/s, i.e. ``max_j omega |q_j| = 1/2`` (the state is
``y = 2 Re(z q e^{i omega t})``). Then on the normal form ``z' = lambda(a) z + c1 z |z|^2`` the
wave's largest speed amplitude (half its peak-to-peak swing) is
``r = sqrt(-Re lambda'(a_c) (a - a_c) / Re c1)``, where ``lambda'`` is the transversality
``d lambda / d a`` at the crossing (``-p (dP/da) q``). The first Lyapunov coefficient is
``l1 = Re c1 / omega`` (Kuznetsov's), in ``s^2/m^2``; its sign is the criticality.

Everything is exact-delay (the nonlinear system has exact delays; Pade and Taylor are
approximations of its linearization only). Heterogeneous rings (vehicles with laws of their
own) are not covered.

Bando's OVM without delay has a closed form: ``sign l1 = sign(V' V''' - V''^2)`` at every mode of
every ring (supercritical where ``log V'`` is concave), derived and checked against this module
in ``tests/test_hopf.py``; for the tanh and the cosine OVF that is supercritical at every headway.

Examples
--------
The OVM ring of 10 cars at the inflection point of the paper's OVF (``V'' = 0``, ``V''' < 0``):
supercritical, a wave of speed amplitude 0.62 m/s at ``a = a_c - 0.001``:

>>> from stability import PlatoonModel, Arrangement
>>> import numpy as np
>>> th, V1 = 2 * np.pi / 10, float(np.pi / 3)     # mode k = 1; V'(22) of the cosine OVF
>>> pt = hopf_point(PlatoonModel("ovm"), Arrangement.uniform(1), 22.0,
...                 2 * V1 * np.cos(th / 2) ** 2, th, V1 * np.sin(th), cells=10)
>>> pt.criticality, round(pt.first_lyapunov, 6), round(float(pt.amplitude(pt.a - 0.001)), 3)
('super', -0.000316, 0.618)

With a reaction time (the whole law delayed, Bando et al. 1998) the long-wave boundary is
subcritical (here refined from a rough guess onto the crossing):

>>> pt = hopf_point(PlatoonModel("ovm", reaction_delay=0.3), Arrangement.uniform(1), 30.0, 1.4,
...                 2 * np.pi / 60, 0.07, cells=60)
>>> pt.criticality, round(pt.a, 6), pt.cycle_side    # the unstable wave lies on the stable side
('sub', 1.400471, 1)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
import sympy as sp

from .arrangement import Arrangement
from .base import CarFollowingModel, V_function
from .equilibrium import equilibrium, term_headways
from .platoon import PlatoonModel
from .symbols import a as a_sym, dv as dv_sym, h as h_sym, v as v_sym

if TYPE_CHECKING:
    import matplotlib.axes

    from .intervals import StableIntervals
    from .maps import StabilityMap
    from .neutral import StableSet

__all__ = ["HOPF_PARAMETERS", "HopfPoint", "HopfBoundary", "HopfAnalysis", "hopf_point",
           "hopf_boundaries", "plot_hopf_boundaries"]

#: Parameters a Hopf point can be followed in (its transversality ``d lambda / d parameter``):
#: the sensitivity, the headway, and the model's delays and smoothing factor.
HOPF_PARAMETERS = ("a", "h", "delay", "delay_bwd", "p", "reaction_delay")

_NONNEGATIVE = ("delay", "delay_bwd", "p", "reaction_delay")
#: Backward error of ``P(i omega) q`` above which a point is not a crossing.
_CROSSING_TOL = 1e-7
#: A second singular value this small (relative) makes the crossing non-simple.
_SIMPLE_TOL = 1e-6


# -- the base law's derivatives -------------------------------------------------------------------
@lru_cache(maxsize=64)
def _law_derivatives(base: CarFollowingModel) -> Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A function ``(H, speed, a) -> (grad, hess, third)`` of the base law ``f(h, Delta_v, v)``
    at ``(H, 0, speed)``: shapes ``(t, 3)``, ``(t, 3, 3)``, ``(t, 3, 3, 3)`` for ``t`` headways.

    With a template (a law built on an OVF), ``V(h)`` and its derivatives are stand-in symbols
    filled from the OVF's own derivatives (small expressions, and no ``DiracDelta`` of a clipped
    OVF inside the law); otherwise the law is differentiated as it is.
    """
    x = (h_sym, dv_sym, v_sym)
    stand = sp.symbols("_V0:4")
    if base.template is not None and base.ovf is not None:
        expr = base.template.subs(dict(base.parameters))
        Vh = V_function(h_sym)

        def close(e: sp.Expr) -> sp.Expr:  # V^(k)(h) -> stand-in symbols, highest order first
            for k in (3, 2, 1):
                e = e.subs(sp.Derivative(Vh, (h_sym, k)), stand[k])
            return e.subs(Vh, stand[0])

        ovf_modules = [{"Heaviside": lambda z, h0=0.5: np.heaviside(z, h0),
                        # the clipped OVF's corners: never at a steady state with V' > 0
                        "DiracDelta": lambda z, k=0: np.zeros_like(np.asarray(z, dtype=float))}, "numpy"]
        ovf_derivs = sp.lambdify(h_sym, [sp.diff(base.ovf.expression, h_sym, k) for k in range(4)],
                                 ovf_modules)

        def extra(H: np.ndarray) -> list[Any]:
            return list(ovf_derivs(H))
    else:
        expr = base.law

        def close(e: sp.Expr) -> sp.Expr:
            return e

        def extra(H: np.ndarray) -> list[Any]:
            return [H] * 4  # unused stand-ins
    first = [sp.diff(expr, s) for s in x]
    second = {(i, j): sp.diff(first[i], x[j]) for i in range(3) for j in range(i, 3)}
    third = {(i, j, k): sp.diff(second[(i, j)], x[k]) for i in range(3) for j in range(i, 3)
             for k in range(j, 3)}
    exprs = [close(e).subs(dv_sym, 0) for e in [*first, *second.values(), *third.values()]]
    fn = sp.lambdify((h_sym, v_sym, a_sym, *stand), exprs, "numpy")
    keys2, keys3 = list(second), list(third)

    def evaluate(H: np.ndarray, speed: float, a: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        H = np.asarray(H, dtype=float)
        vals = [np.asarray(e, dtype=float) for e in fn(H, float(speed), float(a), *extra(H))]
        vals = [e if e.shape == H.shape else np.full(H.shape, float(e)) for e in vals]
        t = H.size
        grad = np.stack(vals[:3], axis=-1).reshape(t, 3)
        hess = np.zeros((t, 3, 3))
        for (i, j), val in zip(keys2, vals[3:9]):
            hess[:, i, j] = hess[:, j, i] = val
        cube = np.zeros((t, 3, 3, 3))
        for (i, j, k), val in zip(keys3, vals[9:]):
            for perm in {(i, j, k), (i, k, j), (j, i, k), (j, k, i), (k, i, j), (k, j, i)}:
                cube[(slice(None), *perm)] = val
        return grad, hess, cube

    return evaluate


# -- results ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HopfPoint:
    """The Hopf bifurcation of the nonlinear ring at one crossing.

    Attributes
    ----------
    h, a : float
        Equilibrium headway (m) and sensitivity (1/s) at the point.
    theta : float
        Mode angle per cell of the root pair, in ``[0, 2 pi)``: the one whose root is
        ``+i omega`` with ``omega > 0`` (a crossing given with ``omega < 0`` is read as its
        conjugate, mode ``-theta``).
    omega : float
        Frequency of the crossing, rad/s, ``> 0``.
    cells : int or None
        Cells of the finite ring, ``None`` for the continuum (the wave of angle ``theta`` on
        any ring where it is a mode).
    parameter : str
        The parameter of ``transversality`` (:data:`HOPF_PARAMETERS`); ``value`` is its
        critical value.
    value : float
    c1 : complex
        The normal-form coefficient of ``z' = lambda z + c1 z |z|^2`` with ``|z|`` the largest
        speed amplitude of the wave (m/s); units ``s / m^2``.
    transversality : complex
        ``d lambda / d parameter`` of the critical root at the crossing.
    mean_speed_shift : float
        ``s``: the wave's mean speed is the steady speed plus ``s |z|^2`` (units 1/(m/s)).
    eigenvector : ndarray of complex, shape (n,)
        ``q``: position amplitudes of the cell's vehicles (rear to front), normalised so that
        ``max_j omega |q_j| = 1/2``.
    residual : float
        Backward error of ``P(i omega) q = 0`` (relative to the sum of the moduli of its terms).
    simple : bool
        Whether ``+i omega`` is a simple root of the mode (else ``c1`` describes one of several
        interacting waves and the criticality is not determined by it).
    headway_shape : ndarray of float, shape (n,)
        Each cell vehicle's headway amplitude per unit ``|z|`` (m per m/s).
    """

    h: float
    a: float
    theta: float
    omega: float
    cells: int | None
    parameter: str
    value: float
    c1: complex
    transversality: complex
    mean_speed_shift: float
    eigenvector: np.ndarray = field(repr=False, compare=False)
    residual: float
    simple: bool
    headway_shape: np.ndarray = field(repr=False, compare=False)

    @property
    def first_lyapunov(self) -> float:
        """``l1 = Re c1 / omega``, s^2/m^2: negative supercritical, positive subcritical."""
        return float(self.c1.real / self.omega)

    @property
    def criticality(self) -> str:
        """``"super"`` (``l1 < 0``: a small stable wave past the boundary) or ``"sub"``
        (``l1 > 0``: a small unstable wave on the stable side, bistability)."""
        return "super" if self.c1.real < 0 else "sub"

    @property
    def period(self) -> float:
        """Period of the wave at the crossing, s."""
        return float(2 * np.pi / self.omega)

    @property
    def cycle_side(self) -> int:
        """``+1`` if the small wave exists for parameter values above ``value``, ``-1`` below."""
        return 1 if -self.transversality.real / self.c1.real > 0 else -1

    @property
    def amplitude_coefficient(self) -> float:
        """``K`` of the predicted largest speed amplitude ``K sqrt(|value' - value|)`` (m/s per
        square root of the parameter's unit) on :attr:`cycle_side`."""
        return float(np.sqrt(abs(self.transversality.real / self.c1.real)))

    def amplitude(self, value: float | np.ndarray) -> np.ndarray:
        """Predicted largest speed amplitude (m/s, half the peak-to-peak swing) of the small wave
        at parameter ``value``; ``nan`` on the side where it does not exist."""
        d = np.asarray(value, dtype=float) - self.value
        r2 = -self.transversality.real * d / self.c1.real
        with np.errstate(invalid="ignore"):
            return np.where(r2 >= 0, np.sqrt(np.where(r2 >= 0, r2, 0.0)), np.nan)

    def headway_amplitude(self, value: float | np.ndarray) -> np.ndarray:
        """Predicted largest headway amplitude (m) of the small wave at ``value``."""
        return self.amplitude(value) * float(np.max(self.headway_shape))

    @property
    def frequency_shift(self) -> float:
        """``d Omega / d |z|^2`` along the family of waves (rad/s per (m/s)^2)."""
        tr = self.transversality
        return float(self.c1.imag - tr.imag * self.c1.real / tr.real)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the ``"hopf"`` entry of a boundary in ``stabmap`` JSON)."""
        return {"first_lyapunov": self.first_lyapunov, "criticality": self.criticality,
                "c1": [self.c1.real, self.c1.imag], "omega": self.omega, "theta": self.theta,
                "parameter": self.parameter,
                "transversality": [self.transversality.real, self.transversality.imag],
                "amplitude_coefficient": self.amplitude_coefficient,
                "cycle_side": "above" if self.cycle_side > 0 else "below",
                "mean_speed_shift": self.mean_speed_shift, "simple": self.simple,
                "residual": self.residual}


@dataclass(frozen=True)
class HopfBoundary:
    """One end of a stable interval of a map point, with the Hopf bifurcation there.

    ``a``: the end; ``theta``, ``omega``, ``direction``: its crossing (``direction`` as
    :class:`~stability.neutral.Crossing`); ``hopf``: ``None`` where none is computed, with
    ``note`` saying why (a long-wave end, a crossing at ``omega = 0``, ...).
    """

    a: float
    theta: float | None
    omega: float | None
    direction: int | None
    hopf: HopfPoint | None
    note: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain data: ``{"a", "theta", "omega", "direction", "hopf"}`` (+ ``"note"``)."""
        out: dict[str, Any] = {"a": self.a, "theta": self.theta, "omega": self.omega,
                               "direction": self.direction,
                               "hopf": None if self.hopf is None else self.hopf.to_dict()}
        if self.note is not None:
            out["note"] = self.note
        return out


# -- the computation ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class _State:
    grad: np.ndarray
    hess: np.ndarray
    cube: np.ndarray
    speed: float


class HopfAnalysis:
    """The nonlinear ring of a model and cell, for Hopf normal forms at any crossing.

    Parameters
    ----------
    model : PlatoonModel
    arrangement : Arrangement
        The repeating cell.

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement
    >>> ha = HopfAnalysis(PlatoonModel("twoway", delay=0.5), Arrangement.uniform(4))
    >>> ha.n, len(ha.weight)            # 3 followers with one term, a leader with two
    (4, 5)
    """

    def __init__(self, model: PlatoonModel, arrangement: Arrangement) -> None:
        self.model = model
        self.arrangement = arrangement
        self.laws = model.laws(arrangement)
        self.n = arrangement.size
        vals = model.values
        tau_r = float(model.reaction_delay)
        headway = model.delay_target == "headway"
        rows: list[tuple[float, ...]] = []
        for q, law in enumerate(self.laws):
            for t in law.terms:
                tau = float(t.delay.subs(vals))
                o = t.offset
                rows.append((q, (q + o) % self.n, (q + o) // self.n, float(t.weight.subs(vals)),
                             np.sign(o) / abs(o), tau_r + tau, tau_r + (tau if headway else 0.0)))
        arr = np.array(rows, dtype=float)
        #: per term (every vehicle's terms, rear vehicle first): its vehicle, the other
        #: vehicle's cell index and cell shift, weight, sign/gaps, and the lags of the other
        #: vehicle's and the own position (s)
        self.row, self.col, self.shift = (arr[:, k].astype(int) for k in range(3))
        self.weight, self.sign_gap, self.lag_other, self.lag_self = (arr[:, k] for k in range(3, 7))
        self.reaction_delay = tau_r
        self._derivatives = _law_derivatives(model.base)

    # -- steady state and matrices -------------------------------------------------------------
    def _state(self, h: float, a: float) -> _State:
        eq = equilibrium(self.model, self.arrangement, float(h), float(a))
        if not (np.isfinite(eq.speed) and np.all(np.isfinite(eq.headways))):
            raise ValueError(f"no steady state at h={h:g} m, a={a:g} 1/s")
        H = np.concatenate(term_headways(self.model, self.laws, eq.headways, eq.speed))
        grad, hess, cube = self._derivatives(H, eq.speed, float(a))
        if not (np.all(np.isfinite(grad)) and np.all(np.isfinite(hess)) and np.all(np.isfinite(cube))):
            raise ValueError(f"the base law {self.model.base.name} has non-finite derivatives at "
                             f"h={h:g} m, a={a:g} 1/s")
        return _State(grad, hess, cube, float(eq.speed))

    def functionals(self, mu: complex, theta: float, u: np.ndarray, drift: float = 0.0) -> np.ndarray:
        """``z = (dH, dDV, dv)`` of every term for ``y = e^{mu t} e^{i theta c} u`` (plus a common
        drift ``drift * t``) at ``t = 0``, shape ``(terms, 3)``."""
        u = np.asarray(u, dtype=complex)
        other = np.exp(-mu * self.lag_other + 1j * theta * self.shift) * u[self.col]
        own = np.exp(-mu * self.lag_self) * u[self.row]
        dH = self.sign_gap * (other - own)
        z = np.stack([dH, mu * dH, mu * np.exp(-mu * self.reaction_delay) * u[self.row]], axis=-1)
        if drift:
            z[:, 0] -= self.sign_gap * drift * (self.lag_other - self.lag_self)
            z[:, 2] += drift
        return z

    def _rows(self, per_term: np.ndarray) -> np.ndarray:
        out = np.zeros(self.n, dtype=complex)
        np.add.at(out, self.row, self.weight * per_term)
        return out

    def _matrices(self, mu: complex, theta: float, st: _State) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``P(mu)``, ``P'(mu)`` and the sum of the moduli of ``P``'s terms, ``n x n``."""
        fh, fdv, fv = (self.weight * st.grad[:, k] for k in range(3))
        e_o = np.exp(-mu * self.lag_other + 1j * theta * self.shift) * self.sign_gap
        e_s = -np.exp(-mu * self.lag_self) * self.sign_gap
        e_v = np.exp(-mu * self.reaction_delay)
        c_o, c_s, c_v = (fh + mu * fdv) * e_o, (fh + mu * fdv) * e_s, fv * mu * e_v
        d_o = fdv * e_o - self.lag_other * c_o
        d_s = fdv * e_s - self.lag_self * c_s
        d_v = fv * (1 - mu * self.reaction_delay) * e_v
        n = self.n
        G, dG, A = (np.zeros((n, n), dtype=complex) for _ in range(3))
        for M, o, s, v in ((G, c_o, c_s, c_v), (dG, d_o, d_s, d_v)):
            np.add.at(M, (self.row, self.col), o)
            np.add.at(M, (self.row, self.row), s + v)
        np.add.at(A, (self.row, self.col), np.abs(fh * e_o) + np.abs(mu * fdv * e_o))
        np.add.at(A, (self.row, self.row), np.abs(fh * e_s) + np.abs(mu * fdv * e_s) + np.abs(c_v))
        eye = np.eye(n)
        return mu**2 * eye - G, 2 * mu * eye - dG, abs(mu) ** 2 * eye + A

    def mode_matrix(self, lam: complex, theta: float, h: float, a: float) -> np.ndarray:
        """``P(lambda, theta)`` at ``h``, ``a`` (exact delays): equal to
        :meth:`.LinearRing.mode_matrix`, assembled from the same functionals as the
        nonlinear terms.

        Examples
        --------
        >>> from stability import PlatoonModel, Arrangement, LinearRing
        >>> m, cell = PlatoonModel("twoway", delay=0.5), Arrangement.uniform(4)
        >>> P = HopfAnalysis(m, cell).mode_matrix(0.1 + 0.3j, 0.7, 22.0, 0.6)
        >>> bool(np.allclose(P, LinearRing(m, cell).mode_matrix(0.1 + 0.3j, 0.7, 22.0, 0.6)))
        True
        """
        return self._matrices(complex(lam), float(theta), self._state(h, a))[0]

    # -- parameters ----------------------------------------------------------------------------
    def _at(self, parameter: str, value: float, h: float, a: float) -> tuple[HopfAnalysis, float, float]:
        """The analysis, headway and sensitivity with ``parameter`` set to ``value``."""
        if parameter == "a":
            return self, h, value
        if parameter == "h":
            return self, value, a
        changes: dict[str, Any] = {parameter: value}
        model = dataclasses.replace(self.model, **changes)
        return HopfAnalysis(model, self.arrangement), h, a

    def _value(self, parameter: str, h: float, a: float) -> float:
        if parameter == "a":
            return float(a)
        if parameter == "h":
            return float(h)
        if parameter == "delay_bwd":
            return float(self.model.tau_b)
        return float(getattr(self.model, parameter))

    def _derivative_in(self, parameter: str, value: float, lam: complex, theta: float, h: float,
                       a: float) -> np.ndarray:
        """``dP(lam)/d parameter`` by central differences (one-sided at a lower bound of 0)."""
        step = 1e-6 * max(1.0, abs(value))

        def P(x: float) -> np.ndarray:
            an, hh, aa = self._at(parameter, x, h, a)
            return an._matrices(lam, theta, an._state(hh, aa))[0]

        if parameter in _NONNEGATIVE and value - step < 0:
            return (-3 * P(value) + 4 * P(value + step) - P(value + 2 * step)) / (2 * step)
        return (P(value + step) - P(value - step)) / (2 * step)

    @staticmethod
    def _null_vectors(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        U, s, Vh = np.linalg.svd(P)
        return Vh[-1].conj(), U[:, -1].conj(), s

    def _root_near(self, lam: complex, theta: float, st: _State) -> complex:
        """Newton's method on the eigenvalue of ``P`` near ``lam``, ``lam - p P q / p P' q``."""
        last = np.inf
        for _ in range(40):
            P, dP, _ = self._matrices(lam, theta, st)
            q, p, _ = self._null_vectors(P)
            step = complex((p @ P @ q) / (p @ dP @ q))
            if not abs(step) < last:  # converged to rounding: steps no longer shrink
                break
            lam -= step
            last = abs(step)
            if last <= 1e-14 * max(1.0, abs(lam)):  # (quadratic convergence: the next is ~1e-28)
                break
        return lam

    def refine(self, h: float, a: float, theta: float, omega: float,
               parameter: str = "a") -> tuple[float, float]:
        """The crossing of mode ``theta`` nearest ``(omega, parameter)``: Newton's method on the
        root ``lambda(parameter)`` until ``Re lambda = 0``, the other parameters held.

        Returns
        -------
        value, omega : float
            The parameter's critical value and the crossing's frequency.
        """
        value = self._value(parameter, h, a)
        lam = complex(1j * omega)
        for _ in range(50):
            an, hh, aa = self._at(parameter, value, h, a)
            st = an._state(hh, aa)
            lam = an._root_near(lam, theta, st)
            P, dP, _ = an._matrices(lam, theta, st)
            q, p, _ = self._null_vectors(P)
            dlam = -complex(p @ self._derivative_in(parameter, value, lam, theta, h, a) @ q) / complex(p @ dP @ q)
            if not (np.isfinite(dlam) and dlam.real != 0):
                raise ValueError(f"mode theta={theta:g}: the root near {lam:.6g} does not cross the "
                                 f"imaginary axis as {parameter} varies (d Re lambda / d {parameter} = 0)")
            if abs(lam.real) <= 1e-15 * max(1.0, abs(lam)):
                break
            step = lam.real / dlam.real
            value -= step
            lam = complex(0.0, lam.imag - step * dlam.imag)
            if parameter in _NONNEGATIVE and value < 0:
                raise ValueError(f"mode theta={theta:g}: the crossing lies at {parameter} < 0")
            if abs(step) <= 1e-14 * max(1.0, abs(value)):
                break
        if not abs(lam.real) <= 1e-10 * max(1.0, abs(lam)):
            raise ValueError(f"mode theta={theta:g}: Newton's method found no crossing near "
                             f"omega={omega:g}")
        an, hh, aa = self._at(parameter, value, h, a)
        return value, float(an._root_near(lam, theta, an._state(hh, aa)).imag)

    def point(self, h: float, a: float, theta: float, omega: float, cells: int | None = None,
              parameter: str = "a", refine: bool = True) -> HopfPoint:
        """The Hopf normal form at the crossing of mode ``theta`` at ``+-i omega``.

        Parameters
        ----------
        h, a : float
            Headway (m) and sensitivity (1/s) at (or near) the crossing.
        theta : float
            Mode angle per cell.
        omega : float
            Frequency of the crossing (rad/s), nonzero; a negative one means the pair of mode
            ``-theta``.
        cells : int, optional
            Cells of the finite ring (``theta`` must be one of its modes); ``None``: continuum.
        parameter : str
            What ``HopfPoint.transversality`` differentiates by (:data:`HOPF_PARAMETERS`).
        refine : bool
            First move onto the crossing by Newton's method in ``(omega, parameter)``
            (:meth:`refine`); without, the point must already be a crossing to ``1e-7``.

        Raises
        ------
        ValueError
            A zero or non-finite frequency, an angle that is not a mode of the ring, an unknown
            parameter, or a point that is not a crossing.
        """
        if parameter not in HOPF_PARAMETERS:
            raise ValueError(f"unknown parameter {parameter!r}: expected one of {', '.join(HOPF_PARAMETERS)}")
        h, a, theta, omega = float(h), float(a), float(theta), float(omega)
        if not all(np.isfinite(x) for x in (h, a, theta, omega)):
            raise ValueError(f"h, a, theta, omega must be finite, got {h}, {a}, {theta}, {omega}")
        if omega == 0.0:
            raise ValueError("omega = 0 is a real root crossing (a fold of steady states), not a Hopf point")
        if omega < 0:  # the conjugate pair: mode -theta at +i|omega|
            theta, omega = -theta, -omega
        theta = float(np.mod(theta, 2 * np.pi))
        if cells is not None:
            if isinstance(cells, bool) or int(cells) != cells or cells < 1:
                raise ValueError(f"cells must be a positive integer, got {cells!r}")
            k = theta * cells / (2 * np.pi)
            if abs(k - round(k)) > 1e-8 * max(1.0, cells):
                raise ValueError(f"theta={theta:g} is not a mode 2 pi k / {cells} of a ring of {cells} cells")
            cells = int(cells)
        if refine:
            value, omega = self.refine(h, a, theta, omega, parameter)
            an, h, a = self._at(parameter, value, h, a)
            if an is not self:  # the model's own parameter moved
                return an.point(h, a, theta, omega, cells, parameter, refine=False)
        value = self._value(parameter, h, a)
        st = self._state(h, a)
        lam = 1j * omega
        P, dP, absP = self._matrices(lam, theta, st)
        q, p, s = self._null_vectors(P)
        scale = float(np.linalg.norm(absP, 2))
        residual = float(s[-1] / scale)
        if not residual <= _CROSSING_TOL:
            raise ValueError(f"no crossing at h={h:g}, a={a:g}, theta={theta:g}, omega={omega:g}: "
                             f"sigma_min(P(i omega)) is {residual:.2e} of |P| (refine=True finds a nearby one)")
        simple = bool(s.size < 2 or s[-2] / scale > _SIMPLE_TOL)
        j = int(np.argmax(np.abs(q)))
        q = q * (abs(q[j]) / q[j]) / (2 * omega * abs(q[j]))  # max_j omega |q_j| = 1/2, q_j real
        p = p / complex(p @ dP @ q)
        # mode 2 theta at 2 i omega: h20
        zq = self.functionals(lam, theta, q)
        zb = zq.conj()
        B = lambda z1, z2: np.einsum("tab,ta,tb->t", st.hess, z1, z2)  # noqa: E731
        P2 = self._matrices(2 * lam, 2 * theta, st)[0]
        h20 = np.linalg.solve(P2, self._rows(B(zq, zq)))
        # mode 0 at 0, bordered by the translation: h11 + drift t
        P0, dP0, _ = self._matrices(0j, 0.0, st)
        n = self.n
        K = np.zeros((n + 1, n + 1), dtype=complex)
        K[:n, :n], K[:n, n], K[n, :n] = P0, dP0 @ np.ones(n), 1.0
        rhs = np.append(self._rows(B(zq, zb)), 0.0)
        if np.linalg.cond(K) > 1e12:
            raise ValueError(f"h={h:g}, a={a:g}: the translation root of mode 0 is not simple (the "
                             f"bordered system is singular)")
        sol = np.linalg.solve(K, rhs).real  # B(phi, phi_bar) and P_0 are real
        h11, drift = sol[:n], float(sol[n])
        z20 = self.functionals(2 * lam, 2 * theta, h20)
        z11 = self.functionals(0j, 0.0, h11, drift=drift)
        cubic = np.einsum("tabc,ta,tb,tc->t", st.cube, zq, zq, zb)
        c1 = 0.5 * complex(p @ self._rows(cubic + B(zb, z20) + 2 * B(zq, z11)))
        dlam = -complex(p @ self._derivative_in(parameter, value, lam, theta, h, a) @ q)
        ahead = np.append(q[1:], np.exp(1j * theta) * q[0])  # the vehicle ahead of each
        return HopfPoint(h, a, theta, omega, cells, parameter, value, c1, dlam, drift, q, residual,
                         simple, 2 * np.abs(ahead - q))


def hopf_point(model: PlatoonModel, arrangement: Arrangement, h: float, a: float, theta: float,
               omega: float, cells: int | None = None, ring_vehicles: int | None = None,
               parameter: str = "a", refine: bool = True) -> HopfPoint:
    """The first Lyapunov coefficient of the ring's Hopf bifurcation at one crossing.

    Parameters
    ----------
    model : PlatoonModel
    arrangement : Arrangement
        The repeating cell.
    h, a : float
        Headway (m) and sensitivity (1/s) at (or, with ``refine``, near) the crossing.
    theta, omega : float
        Mode angle per cell and frequency (rad/s) of the crossing, e.g. a
        :class:`~stability.neutral.Crossing`'s.
    cells, ring_vehicles : int, optional
        The finite ring, as cells or as vehicles (a multiple of the cell size); neither: the
        continuum.
    parameter : str
        The parameter of the transversality and the amplitude prediction (:data:`HOPF_PARAMETERS`).
    refine : bool
        Newton-refine the crossing first (:meth:`HopfAnalysis.refine`).

    Returns
    -------
    HopfPoint

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement
    >>> pt = hopf_point(PlatoonModel("twoway", delay=0.5), Arrangement.uniform(4), 18.0, 0.35,
    ...                 2 * np.pi / 30, 0.05, ring_vehicles=120)
    >>> pt.criticality, round(pt.a, 6), pt.cells
    ('sub', 0.350051, 30)
    """
    if ring_vehicles is not None:
        if cells is not None:
            raise ValueError("give either cells or ring_vehicles, not both")
        from .maps import ring_cells

        cells = ring_cells(ring_vehicles, arrangement)
    return HopfAnalysis(model, arrangement).point(h, a, theta, omega, cells, parameter, refine)


# -- map boundaries -----------------------------------------------------------------------------------
def _envelope_crossing(analysis: HopfAnalysis, h: float, a: float, omega: float,
                       bracket: tuple[float, float]) -> tuple[float, float, float]:
    """``(theta, omega, max Re lambda)`` of the mode angle in ``bracket`` whose root near
    ``i omega`` is rightmost at sensitivity ``a``: at an end of the continuum's stable set that
    root touches the axis (the extreme of its crossing branch over ``theta``)."""
    from scipy.optimize import minimize_scalar

    st = analysis._state(h, a)
    state = {"lam": complex(1j * omega)}

    def f(th: float) -> float:
        lam = analysis._root_near(state["lam"], th, st)
        if np.isfinite(lam):
            state["lam"] = lam
        return -float(lam.real) if np.isfinite(lam) else np.inf

    res = minimize_scalar(f, bounds=bracket, method="bounded", options={"xatol": 1e-10})
    theta = float(res.x)
    lam = analysis._root_near(state["lam"], theta, st)
    return theta, float(lam.imag), float(lam.real)


def hopf_boundaries(analysis: HopfAnalysis, stable_set: StableSet, intervals: StableIntervals,
                    modes: np.ndarray, cells: int | None, a_max: float) -> list[HopfBoundary]:
    """The Hopf bifurcation at every finite end of a map point's stable intervals.

    Parameters
    ----------
    analysis : HopfAnalysis
    stable_set : StableSet
        The neutral solver's result at the point (:class:`~stability.neutral.NeutralSolver`):
        its crossings.
    intervals : StableIntervals
        The point's reported intervals (for the continuum: moved between grid angles and cut by
        the long-wave limit, :func:`stability.maps.stability_map`).
    modes : ndarray
        The solver's mode angles (``NeutralSolver.modes``).
    cells : int or None
        Cells of the finite ring; ``None``: the continuum.
    a_max : float

    Returns
    -------
    list of HopfBoundary
        One per end in ``(0, a_max)``, ascending. A finite ring's end is a crossing of the
        solver's list. A continuum end lies between the grid angles, at the extreme of a
        crossing branch over ``theta``: its angle is the one, between the neighbours of the
        nearest grid crossing, where the critical root is rightmost at the end's ``a`` (it must
        touch the axis there, to ``1e-9``). An end set by the long-wave limit ``theta -> 0`` has
        no Hopf point (``hopf=None``, with a note).
    """
    h = stable_set.h
    ends = sorted(float(e) for e in np.ravel(intervals.to_array()) if 0 < e < a_max)
    out: list[HopfBoundary] = []
    modes = np.asarray(modes, dtype=float)
    for end in ends:
        tol = 1e-9 * (1 + end)
        crossings = sorted(stable_set.crossings, key=lambda c: abs(c.a - end))
        located: tuple[float, float, float, int] | None = None
        if crossings and abs(crossings[0].a - end) <= tol:
            c = crossings[0]
            located = (c.theta, c.omega, c.a, c.direction)
        elif cells is None and crossings:
            c = crossings[0]
            k = int(np.argmin(np.abs(modes - c.theta)))
            bracket = (float(modes[max(k - 1, 1)]), float(modes[min(k + 1, len(modes) - 1)]))
            if c.theta != 0 and bracket[1] > bracket[0]:
                th, om, growth = _envelope_crossing(analysis, h, end, c.omega, bracket)
                if abs(growth) <= 1e-9 * max(1.0, abs(om)):
                    located = (th, om, end, c.direction)
        if located is None:
            out.append(HopfBoundary(end, None, None, None, None,
                                    "no crossing at a finite wavelength: the long-wave limit theta -> 0"
                                    if cells is None else "no crossing of the solver at this end"))
            continue
        th, om, aa, direction = located
        if om == 0.0:
            out.append(HopfBoundary(end, th, om, direction, None, "a real root crosses (omega = 0): not a Hopf point"))
            continue
        try:
            try:  # the solver's crossings are Newton-refined already
                pt = analysis.point(h, aa, th, om, cells, "a", refine=False)
            except ValueError:
                pt = analysis.point(h, aa, th, om, cells, "a", refine=True)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            out.append(HopfBoundary(end, th, om, direction, None, str(exc)))
            continue
        note = None if pt.simple else "the root pair is not simple: several waves cross together"
        if cells is None and pt.simple and th <= 1.01 * float(np.min(modes[modes > 0], initial=np.inf)):
            note = ("a long-wave end: the Hopf point of the longest wave of the angle grid (as theta -> 0, "
                    "l1 -> 0 while its sign and amplitude_coefficient tend to limits)")
        out.append(HopfBoundary(end, th, om, direction, pt, note))
    return out


def plot_hopf_boundaries(stability_map: StabilityMap, ax: matplotlib.axes.Axes | None = None,
                         curve: int | None = None) -> matplotlib.axes.Axes:
    """Mark every boundary of a map (computed with ``hopf=True``) as sub- or supercritical.

    Draws on ``ax`` (e.g. the axes of :func:`stability.plot.plot_stability_map`): filled circles
    at supercritical ends, crosses at subcritical ones, at ``(h, a)``.

    Returns
    -------
    matplotlib.axes.Axes
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 4.5))
    sub: list[tuple[float, float]] = []
    sup: list[tuple[float, float]] = []
    curves = stability_map.curves if curve is None else [stability_map.curves[curve]]
    for c in curves:
        for pt in c.points:
            for b in getattr(pt, "boundaries", None) or ():
                if b.hopf is not None:
                    (sub if b.hopf.criticality == "sub" else sup).append((pt.h, b.a))
    if sup:
        ax.plot(*zip(*sup), "o", ms=4, color="tab:blue", label="supercritical Hopf")
    if sub:
        ax.plot(*zip(*sub), "x", ms=5, color="tab:red", label="subcritical Hopf")
    if sub or sup:
        ax.legend(loc="best", fontsize="small")
    return ax
