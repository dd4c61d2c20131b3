"""Hopf criticality of the nonlinear ring (stability.hopf), each result against a second method.

* the characteristic matrix the normal form uses equals the engine's linearization;
* the law's symbolic derivatives equal finite differences of the law itself;
* the block-circulant reduction (cell-sized solves in modes theta, 2 theta, 0) equals the same
  computation on the whole ring as one cell (ring-sized solves, theta = 0);
* Bando's OVM without delay: a closed form derived here by hand, ``Re c1 ~ V' V''' - V''^2``
  (Gasser, Sirito & Werner 2004's model and OVF);
* Orosz & Stepan (2006): the OVM with a reaction time on the headway, subcritical over most of
  the boundary;
* harmonic balance: the travelling wave itself, computed from the nonlinear law as a
  Fourier-collocation boundary-value problem near the bifurcation, gives
  ``(a - a_c) / A^2 -> -Re c1 / Re lambda'``, the frequency and the mean-speed shifts;
* the simulator (slow): ``sqrt`` growth of the supercritical wave, bistability at a subcritical
  boundary.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import sympy as sp

from stability import Arrangement, LinearRing, PlatoonModel
from stability.arrangement import parse_arrangement
from stability.base import ovm
from stability.equilibrium import equilibrium
from stability.hopf import HOPF_PARAMETERS, HopfAnalysis, HopfPoint, _law_derivatives, hopf_point
from stability.maps import stability_map
from stability.models import fvdm, idm
from stability.neutral import NeutralSolver
from stability.ovf import OptimalVelocity, TanhOVF
from stability.roots import refine_root, rightmost_root, ring_modes
from stability.symbols import h as h_sym

#: Bando's OVF in Gasser, Sirito & Werner's units: V(h) = tanh(h - 2) + tanh 2.
GASSER = ovm(TanhOVF(V1=float(np.tanh(2.0)), V2=1.0, C1=1.0, C2=2.0, l_c=0.0))
#: Orosz & Stepan's OVF (scaled units): 0 up to h = 1, then (h - 1)^3 / (1 + (h - 1)^3).
OROSZ = ovm(OptimalVelocity(sp.Piecewise((0, h_sym <= 1), ((h_sym - 1) ** 3 / (1 + (h_sym - 1) ** 3), True)),
                            "Orosz-Stepan OVF"))


def _boundary(model, cell, M, h, a_max, end=0):
    """The crossing at an end (``end``-th, ascending) of the ring's stable intervals at ``h``."""
    cells = M // cell.size
    st = NeutralSolver(LinearRing(model, cell), ring_modes(cells), a_max).solve([h])[0]
    ends = [e for e in np.ravel(st.intervals.to_array()) if 0 < e < a_max]
    c = min(st.crossings, key=lambda c: abs(c.a - ends[end]))
    return c, cells


# -- the linear part and the derivatives --------------------------------------------------------------
MODELS = {
    "ovm": (PlatoonModel("ovm"), "1"),
    "none 3,1": (PlatoonModel("none"), "3,1"),
    "front 3 delay": (PlatoonModel("front", delay=0.4), "3"),
    "twoway remote delays": (PlatoonModel("twoway", delay=0.8, delay_bwd=0.3, delay_target="remote"), "4"),
    "twoway 6,1,1 reaction": (PlatoonModel("twoway", delay=0.5, reaction_delay=0.2), "6,1,1"),
    "fvdm front": (PlatoonModel("front", base=fvdm(), delay=0.3), "2"),
    "idm twoway": (PlatoonModel("twoway", base=idm(), delay=0.6), "3"),
}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_characteristic_matrix_is_the_engines(name):
    model, cell = MODELS[name]
    arr = parse_arrangement(cell)
    ha, ring = HopfAnalysis(model, arr), LinearRing(model, arr)
    rng = np.random.default_rng(1)
    for lam, theta in zip(rng.normal(size=4) + 1j * rng.normal(size=4), rng.uniform(0, 2 * np.pi, 4)):
        mine = ha.mode_matrix(lam, theta, 24.0, 0.7)
        theirs = ring.mode_matrix(np.array([lam]), theta, 24.0, 0.7)[0]
        assert np.abs(mine - theirs).max() <= 1e-12 * np.abs(theirs).max()
        # P' (used for the normalisation and Newton's method) against central differences
        d = 1e-6
        dP = (ring.mode_matrix(np.array([lam + d]), theta, 24.0, 0.7)[0]
              - ring.mode_matrix(np.array([lam - d]), theta, 24.0, 0.7)[0]) / (2 * d)
        st = ha._state(24.0, 0.7)
        assert np.abs(ha._matrices(lam, theta, st)[1] - dP).max() <= 1e-7 * np.abs(dP).max()


@pytest.mark.parametrize("base", [ovm(), fvdm(TanhOVF()), idm(), GASSER, OROSZ], ids=lambda b: b.name)
def test_law_derivatives_equal_finite_differences_of_the_law(base):
    H = np.array([2.6, 3.0]) if base is OROSZ or base is GASSER else np.array([17.0, 24.5])
    a, speed = 0.8, 0.9 * float(base.equilibrium_speed(H[0], 0.8))
    grad, hess, cube = _law_derivatives(base)(H, speed, a)
    assert np.allclose(grad[:, 0], base.partials(H, a, speed=speed)[0], rtol=1e-12)
    f = base.numeric
    x0 = np.stack([H, np.zeros_like(H), np.full_like(H, speed)], axis=-1)
    step = 1e-3 * np.array([1.0, 1.0, 1.0])

    def F(x):
        return f(x[..., 0], x[..., 1], x[..., 2], a)

    eye = np.eye(3)
    for i in range(3):  # second derivatives from the law's values
        for j in range(3):
            di, dj = step[i] * eye[i], step[j] * eye[j]
            fd = (F(x0 + di + dj) - F(x0 + di - dj) - F(x0 - di + dj) + F(x0 - di - dj)) / (4 * step[i] * step[j])
            assert np.allclose(hess[:, i, j], fd, rtol=1e-5, atol=1e-7)
    for i in range(3):  # third derivatives along each axis and one mixed direction
        d = 2e-3 * eye[i]
        fd = (F(x0 + 2 * d) - 2 * F(x0 + d) + 2 * F(x0 - d) - F(x0 - 2 * d)) / (2 * 2e-3 ** 3)
        assert np.allclose(cube[:, i, i, i], fd, rtol=1e-3, atol=1e-6)
    u = np.array([1.0, 0.5, -0.7])
    d = 2e-3 * u
    fd = (F(x0 + 2 * d) - 2 * F(x0 + d) + 2 * F(x0 - d) - F(x0 - 2 * d)) / (2 * 2e-3 ** 3)
    assert np.allclose(np.einsum("tabc,a,b,c->t", cube, u, u, u), fd, rtol=1e-3, atol=1e-6)


# -- the ring's structure: reduced against whole -----------------------------------------------------
@pytest.mark.parametrize("connection, cell, delay, cells", [
    ("twoway", "4", 0.5, 10),
    ("front", "3,1", 0.4, 8),
    ("ovm", "1", 0.0, 24),
])
def test_cell_sized_solves_equal_the_whole_ring_as_one_cell(connection, cell, delay, cells):
    """The critical mode of the ring of cells is mode 0 of the ring taken as one cell: every
    solve is then ring-sized and the modes 2 theta and 0 are inside it."""
    model = PlatoonModel(connection, delay=delay, reaction_delay=0.2 if connection == "ovm" else 0.0)
    arr = parse_arrangement(cell)
    h = 25.0
    c, _ = _boundary(model, arr, arr.size * cells, h, 5.0)
    reduced = HopfAnalysis(model, arr).point(h, c.a, c.theta, c.omega, cells=cells, refine=False)
    whole = HopfAnalysis(model, parse_arrangement(",".join([cell] * cells))).point(
        h, c.a, 0.0, c.omega, cells=1, refine=False)
    assert whole.simple and reduced.simple
    assert whole.c1 == pytest.approx(reduced.c1, rel=1e-8)
    assert whole.transversality == pytest.approx(reduced.transversality, rel=1e-6)
    assert whole.mean_speed_shift == pytest.approx(reduced.mean_speed_shift, rel=1e-8, abs=1e-12)


# -- literature: Bando's OVM on a ring (Gasser, Sirito & Werner 2004) --------------------------------
def _ovm_closed_form(V1, V2, V3, theta):
    """``c1`` of the OVM ring, derived by hand from the normal-form formulas.

    ``P_theta(l) = l^2 + a l - a V' E`` with ``E = e^{i theta} - 1``; at the crossing
    ``a = V'(1 + cos theta)``, ``omega = V' sin theta``; ``q = 1 / (2 omega)`` (this module's
    normalisation), ``p = 1 / P'(i omega)``; only ``f_hh = a V''``, ``f_hhh = a V'''`` are
    nonzero and ``h11`` is a pure drift (no headway sees it), so
    ``c1 = a |E|^2 E / (2 (a + 2 i omega)) [V''' + a V''^2 (e^{2 i theta} - 1) / P_{2 theta}(2 i omega)]
    / (4 omega^2)``.
    Its real part reduces to ``a |E|^2 S^2 (V''' - V''^2 / V') / (8 omega^2 V' (C^2 + 4 S^2))``
    with ``S, C = sin, cos(theta / 2)``: the criticality is the sign of ``(log V')''``.
    """
    a, w = V1 * (1 + np.cos(theta)), V1 * np.sin(theta)
    E = np.exp(1j * theta) - 1
    P2 = -4 * w**2 + 2j * a * w - a * V1 * (np.exp(2j * theta) - 1)
    c1 = a * abs(E) ** 2 * E / (2 * (a + 2j * w)) * (V3 + a * V2**2 * (np.exp(2j * theta) - 1) / P2) / (4 * w**2)
    S, C = np.sin(theta / 2), np.cos(theta / 2)
    re = a * abs(E) ** 2 * S**2 * (V3 - V2**2 / V1) / (8 * w**2 * V1 * (C**2 + 4 * S**2))
    return c1, re, a, w


def test_ovm_ring_against_the_closed_form_gasser_sirito_werner():
    """Bando's OVM ``x'' = a (V(dx) - x')``, ``V = tanh(h - 2) + tanh 2``, N cars on a ring:
    the coefficient of every mode at every headway equals the hand-derived closed form, and
    ``(log V')'' = -2 sech^2(h - 2) < 0`` makes every Hopf bifurcation supercritical."""
    ha = HopfAnalysis(PlatoonModel("ovm", base=GASSER), Arrangement.uniform(1))
    for N in (3, 5, 10, 33):
        for k in range(1, (N - 1) // 2 + 1):
            theta = 2 * np.pi * k / N
            for b in (0.8, 1.6, 2.0, 2.7, 3.5):
                t = np.tanh(b - 2)
                V1, V2, V3 = 1 - t**2, -2 * t * (1 - t**2), 2 * (1 - t**2) * (3 * t**2 - 1)
                c1, re, a, w = _ovm_closed_form(V1, V2, V3, theta)
                pt = ha.point(b, a, theta, w, cells=N, refine=False)
                assert pt.c1 == pytest.approx(c1, rel=1e-9)
                assert pt.c1.real == pytest.approx(re, rel=1e-9)
                assert pt.criticality == "super" and np.sign(re) == np.sign(V1 * V3 - V2**2) == -1


def test_ovm_ring_sign_follows_log_concavity_of_the_ovf():
    """An OVF whose ``V'`` is not log-concave everywhere gives a headway-dependent sign: with
    Orosz & Stepan's OVF and no delay, ``(log V')''`` changes sign where
    ``2 u^6 - 8 u^3 - 1 = 0`` (``u = h - 1``): supercritical below ``h = 2.6027``, subcritical above."""
    u_star = ((8 + np.sqrt(72)) / 4) ** (1 / 3)
    ha = HopfAnalysis(PlatoonModel("ovm", base=OROSZ), Arrangement.uniform(1))
    theta = 2 * np.pi / 7
    for h in (1.5, 2.0, 1 + u_star - 0.02, 1 + u_star + 0.02, 3.0, 4.0):
        V1 = float(OROSZ.ovf.derivative(h))
        pt = ha.point(h, V1 * (1 + np.cos(theta)), theta, V1 * np.sin(theta), cells=7, refine=False)
        assert pt.criticality == ("super" if h < 1 + u_star else "sub")


def _ode_normal_form(model, cell, M, h, a):
    """``c1`` of the undelayed ring as an ODE in headway coordinates ``(h_0 .. h_{M-2}, v_0 ..
    v_{M-1})`` (the last headway is the ring length minus the others: no translation root),
    by Kuznetsov's formulas with the Jacobian and the multilinear forms taken by finite
    differences of the nonlinear laws, ``<q, q> = 1``; and the largest speed amplitude per
    ``|z|``, ``2 max |q_v|``."""
    laws = model.laws(cell)
    n, L = cell.size, M * h
    f = model.base.numeric
    terms = [(i, i + t.offset, float(t.weight.subs(model.values)), t.offset) for i in range(M)
             for t in laws[i % n].terms]

    def F(u):
        gaps = np.append(u[:M - 1], L - np.sum(u[:M - 1]))
        x, v = np.concatenate(([0.0], np.cumsum(gaps)[:-1])), u[M - 1:]
        acc = np.zeros(M)
        for i, j, w, o in terms:
            xj, vj = x[j % M] + L * (j // M), v[j % M]
            acc[i] += w * f(np.sign(o) * (xj - x[i]) / abs(o), np.sign(o) * (vj - v[i]) / abs(o), v[i], a)
        return np.concatenate([(np.roll(v, -1) - v)[:M - 1], acc])

    u0 = np.concatenate([np.full(M - 1, h), np.full(M, float(model.base.equilibrium_speed(h, a)))])
    dim = u0.size
    J = np.array([(F(u0 + 1e-6 * e) - F(u0 - 1e-6 * e)) / 2e-6 for e in np.eye(dim)]).T
    w, V = np.linalg.eig(J)
    k = int(np.argmin(np.abs(w.real) + 10.0 * (w.imag <= 0)))
    om, q = w[k].imag, V[:, k] / np.linalg.norm(V[:, k])
    wl, Vl = np.linalg.eig(J.T)
    p = Vl[:, int(np.argmin(np.abs(wl + 1j * om)))]
    p = p / np.conj(np.vdot(p, q))  # <p, q> = conj(p) . q = 1

    def B(x, y, d=1e-4):  # symmetric bilinear by polarisation, extended to complex vectors
        def r(x, y):
            return (F(u0 + d * (x + y)) - F(u0 + d * (x - y)) - F(u0 - d * (x - y)) + F(u0 - d * (x + y))) / (4 * d * d)
        return r(x.real, y.real) - r(x.imag, y.imag) + 1j * (r(x.real, y.imag) + r(x.imag, y.real))

    def C(x, y, z, d=2e-3):
        def cube(s):
            return (F(u0 + 2 * d * s) - 2 * F(u0 + d * s) + 2 * F(u0 - d * s) - F(u0 - 2 * d * s)) / (2 * d**3)

        def real(x, y, z):
            return sum(e1 * e2 * cube(x + e1 * y + e2 * z) for e1 in (1, -1) for e2 in (1, -1)) / 24
        parts = (lambda s: (s.real, s.imag))
        return sum(1j ** (i + j + k) * real(a_, b_, c_) for i, a_ in enumerate(parts(x))
                   for j, b_ in enumerate(parts(y)) for k, c_ in enumerate(parts(z)))

    h20 = np.linalg.solve(2j * om * np.eye(dim) - J, B(q, q))
    h11 = np.linalg.solve(-J, B(q, q.conj()))
    c1 = np.vdot(p, C(q, q, q.conj()) + B(q.conj(), h20) + 2 * B(q, h11)) / 2
    return complex(c1), float(om), 2 * float(np.max(np.abs(q[M - 1:])))


@pytest.mark.parametrize("model, cell, M, h", [
    (PlatoonModel("ovm", base=GASSER), "1", 10, 3.0),
    (PlatoonModel("front", base=GASSER), "3", 15, 2.5),
    (PlatoonModel("twoway", base=GASSER), "2,1", 15, 1.6),
], ids=["ovm-b3", "front-3", "twoway-2,1"])
def test_undelayed_ring_against_a_finite_difference_ode_normal_form(model, cell, M, h):
    """Independent of the functionals, the mode bookkeeping and the bordered solve: the ring as
    an ODE in headway coordinates (the translation quotiented out by the ring length), the
    textbook ODE formulas, every derivative a finite difference of the nonlinear law. (In
    Gasser's scaled units: with the cosine OVF in m and m/s the finite-difference third
    derivatives are poorly conditioned, and ``Re c1``, a near-cancellation there, comes out a
    few percent off.)"""
    arr = parse_arrangement(cell)
    c, cells = _boundary(model, arr, M, h, 5.0)
    pt = HopfAnalysis(model, arr).point(h, c.a, c.theta, c.omega, cells=cells, refine=False)
    c1, om, speed_per_z = _ode_normal_form(model, arr, M, h, c.a)
    assert om == pytest.approx(pt.omega, rel=1e-7)
    # the same wave, |z| rescaled: here |z| = 1 is a speed amplitude of speed_per_z
    assert c1 / speed_per_z**2 == pytest.approx(pt.c1, rel=1e-4)


# -- literature: the OVM with a reaction time (Orosz, Wilson & Krauskopf 2004; Orosz & Stepan 2006) --
@pytest.mark.parametrize("tau, N", [(0.5, 5), (1.0, 10)])
def test_orosz_stepan_reaction_time_is_subcritical_over_most_of_the_boundary(tau, N):
    """``h_i' = v_{i+1} - v_i``, ``v_i' = alpha (V(h_i(t - tau)) - v_i(t))`` on a ring of N cars:
    in this toolkit the front connection of single connected CAVs (headway delayed, own speed
    not). Along the stability boundary over the headways, the Hopf bifurcation is subcritical
    at more than 80 % of them (the supercritical ones sit at the ends of the range and, for
    short delays, around the inflection point)."""
    model = PlatoonModel("front", base=OROSZ, delay=tau)
    cell = Arrangement.uniform(1)
    ha = HopfAnalysis(model, cell)
    solver = NeutralSolver(LinearRing(model, cell), ring_modes(N), 20.0)
    signs = []
    for st in solver.solve(np.linspace(1.1, 5.0, 27)):
        lo = st.intervals.critical_a
        if lo is None or lo <= 0:
            continue
        c = min(st.crossings, key=lambda c: abs(c.a - lo))
        signs.append(ha.point(st.h, c.a, c.theta, c.omega, cells=N, refine=False).criticality)
    assert len(signs) >= 15
    assert signs.count("sub") / len(signs) > 0.8
    assert all(s == "sub" for s in signs[-10:])  # long headways: robustly subcritical


# -- transversality and refinement -------------------------------------------------------------------
def test_transversality_equals_the_roots_derivative():
    model, cell = PlatoonModel("twoway", delay=0.5), Arrangement.uniform(4)
    c, cells = _boundary(model, cell, 40, 18.0, 5.0)
    pt = HopfAnalysis(model, cell).point(18.0, c.a, c.theta, c.omega, cells=cells)
    ring = LinearRing(model, cell)

    def root(a):  # Newton's method on det P (stability.roots), from the crossing
        return complex(refine_root(ring, [1j * pt.omega], pt.theta, 18.0, a)[0])

    d = 1e-5
    assert (root(c.a + d) - root(c.a - d)) / (2 * d) == pytest.approx(pt.transversality, rel=1e-5)
    assert abs(root(c.a).real) < 1e-10 and root(c.a).imag == pytest.approx(pt.omega, rel=1e-9)


def test_refinement_in_the_delay_finds_the_critical_delay():
    """Followed in the delay (a chart's other axis): the crossing moves onto ``Re lambda = 0``
    at the critical delay, which the rightmost root confirms."""
    cell = Arrangement.uniform(4)
    pt = hopf_point(PlatoonModel("twoway", delay=1.05), cell, 22.0, 0.6, 2 * np.pi * 9 / 30, 0.33,
                    ring_vehicles=120, parameter="delay")
    assert pt.parameter == "delay" and 1.0 < pt.value < 1.1 and pt.a == 0.6
    # the map at the critical delay has a boundary at a = 0.6 in this mode
    st = NeutralSolver(LinearRing(PlatoonModel("twoway", delay=pt.value), cell), ring_modes(30), 5.0).solve([22.0])[0]
    assert min(abs(c.a - 0.6) for c in st.crossings if abs(c.theta - pt.theta) < 1e-9) < 1e-8
    d = 1e-5
    roots = [complex(refine_root(LinearRing(PlatoonModel("twoway", delay=pt.value + s * d), cell),
                                 [1j * pt.omega], pt.theta, 22.0, 0.6)[0]) for s in (-1, 1)]
    assert (roots[1] - roots[0]) / (2 * d) == pytest.approx(pt.transversality, rel=1e-5)


def test_refusals():
    ha = HopfAnalysis(PlatoonModel("ovm"), Arrangement.uniform(1))
    with pytest.raises(ValueError, match="omega = 0"):
        ha.point(22.0, 1.9, 0.6, 0.0)
    with pytest.raises(ValueError, match="not a mode"):
        ha.point(22.0, 1.9, 0.6, 0.6, cells=10)
    with pytest.raises(ValueError, match="no crossing"):
        ha.point(22.0, 1.5, 2 * np.pi / 10, 0.6, cells=10, refine=False)
    with pytest.raises(ValueError, match="unknown parameter"):
        ha.point(22.0, 1.9, 0.6, 0.6, parameter="L")
    with pytest.raises(ValueError, match="either cells or ring_vehicles"):
        hopf_point(PlatoonModel("ovm"), Arrangement.uniform(1), 22.0, 1.9, 0.6, 0.6, cells=10, ring_vehicles=10)
    assert set(HOPF_PARAMETERS) >= {"a", "delay"}


def test_conjugate_crossing_is_the_same_point():
    model, cell = PlatoonModel("ovm", reaction_delay=0.3), Arrangement.uniform(1)
    c, cells = _boundary(model, cell, 10, 30.0, 8.0, end=1)  # the short-wave end: omega < 0
    assert c.omega < 0
    ha = HopfAnalysis(model, cell)
    one = ha.point(30.0, c.a, c.theta, c.omega, cells=cells)
    other = ha.point(30.0, c.a, 2 * np.pi - c.theta, -c.omega, cells=cells)
    assert one.omega > 0 and one.theta == pytest.approx(other.theta)
    assert one.c1 == pytest.approx(other.c1, rel=1e-10)


# -- harmonic balance: the travelling wave itself ---------------------------------------------------
class TravellingWave:
    """The ring's travelling wave ``x_{c,j}(t) = j h + c n h + V t + Y_j(Omega t + theta c)`` of
    one cell, ``Y_j`` a trigonometric polynomial of degree ``K``, solved by collocation on
    ``4 K`` phases with Newton's method: the nonlinear law itself, no derivative of it.

    Unknowns: the coefficients of every ``Y_j`` (vehicle 0: mean 0, ``cos`` fixed to ``eps``,
    ``sin`` 0: translation, amplitude and phase), ``Omega``, ``a`` and the mean speed ``V``.
    """

    def __init__(self, model, arrangement, h, theta, K=6):
        self.n, self.h, self.theta, self.K = arrangement.size, h, theta, K
        self.phi = 2 * np.pi * np.arange(4 * K) / (4 * K)
        self.f = model.base.numeric
        vals, tr = model.values, float(model.reaction_delay)
        whole = model.delay_target == "headway"
        self.terms = []
        for q, law in enumerate(model.laws(arrangement)):
            for t in law.terms:
                tau, o = float(t.delay.subs(vals)), t.offset
                self.terms.append((q, (q + o) % self.n, (q + o) // self.n, float(t.weight.subs(vals)),
                                   np.sign(o) / abs(o), tr + tau, tr + (tau if whole else 0.0), tr))
        self.free = np.ones((self.n, 2 * K + 1), dtype=bool)
        self.free[0, [0, 1, K + 1]] = False

    def coefficients(self, x, eps):
        K = self.K
        full = np.zeros((self.n, 2 * K + 1))
        full[self.free], full[0, 1] = x[:-3], eps
        c = np.zeros((self.n, K + 1), dtype=complex)
        c[:, 0] = full[:, 0]
        c[:, 1:] = (full[:, 1:K + 1] - 1j * full[:, K + 1:]) / 2
        return c, x[-3], x[-2], x[-1]

    def _ev(self, c, shift, d=0):
        k = np.arange(self.K + 1)
        cc = c * (1j * k) ** d * np.exp(1j * k * shift)
        out = 2 * np.real(np.exp(1j * np.outer(self.phi, k)) @ cc)
        return out - (cc[0].real if d == 0 else 0.0)

    def residual(self, x, eps):
        c, Om, a, V = self.coefficients(x, eps)
        acc = np.zeros((self.n, self.phi.size))
        for q, col, shift, w, sg, T_other, T_self, T_v in self.terms:
            d_o, d_s = -Om * T_other + self.theta * shift, -Om * T_self
            H = self.h + sg * (V * (T_self - T_other) + self._ev(c[col], d_o) - self._ev(c[q], d_s))
            DV = sg * Om * (self._ev(c[col], d_o, 1) - self._ev(c[q], d_s, 1))
            acc[q] += w * self.f(H, DV, V + Om * self._ev(c[q], -Om * T_v, 1), a)
        r = np.array([Om**2 * self._ev(c[j], 0.0, 2) for j in range(self.n)]) - acc
        R = np.fft.rfft(r, axis=1) / self.phi.size
        return np.concatenate([R[:, :1].real, 2 * R[:, 1:self.K + 1].real, -2 * R[:, 1:self.K + 1].imag],
                              axis=1).ravel()

    def start(self, pt: HopfPoint, eps: float, speed: float):
        """The linear wave ``2 Re(z q e^{i phi})`` with vehicle 0's cosine amplitude ``eps``."""
        zq = eps / (2 * pt.eigenvector[0]) * pt.eigenvector
        full = np.zeros((self.n, 2 * self.K + 1))
        full[:, 1], full[:, self.K + 1] = 2 * zq.real, -2 * zq.imag
        return np.concatenate([full[self.free], [pt.omega, pt.a, speed]])

    def solve(self, x, eps):
        x = np.array(x, dtype=float)
        r = self.residual(x, eps)
        for _ in range(25):
            J = np.empty((r.size, x.size))
            for i in range(x.size):  # forward differences: Newton converges all the same
                d = 1e-7 * max(1.0, abs(x[i]))
                e = np.zeros_like(x)
                e[i] = d
                J[:, i] = (self.residual(x + e, eps) - r) / d
            step = np.linalg.solve(J, r)
            x = x - step
            r = self.residual(x, eps)
            if np.abs(step).max() < 1e-14 * max(1.0, np.abs(x).max()):
                break
        assert np.abs(r).max() < 1e-12, np.abs(r).max()
        return x

    def speed_amplitude(self, x, eps):
        c, Om, _, _ = self.coefficients(x, eps)
        return float(np.max(2 * np.abs(c[:, 1]) * Om))


def wave_coefficients(model, cell, h, pt, rel=1e-4):
    """``(a - a_c) / A^2``, ``(Omega - omega) / A^2`` and ``(V - v*(a)) / A^2`` of the wave, ``A``
    its largest speed amplitude, extrapolated to ``A -> 0`` from three waves with
    ``|a - a_c| ~ rel a_c``, ``rel / 2``, ``rel / 4`` (a quadratic in ``A^2``)."""
    wave = TravellingWave(model, cell, h, pt.theta)
    A0 = pt.amplitude_coefficient * np.sqrt(rel * pt.a)
    rows, x = [], None
    for A in A0 / np.sqrt([1.0, 2.0, 4.0]):
        eps = 2 * A * abs(pt.eigenvector[0])
        x = wave.solve(wave.start(pt, eps, equilibrium(model, cell, h, pt.a).speed) if x is None else x, eps)
        _, Om, a, V = wave.coefficients(x, eps)
        Am = wave.speed_amplitude(x, eps)
        rows.append((Am**2, (a - pt.a) / Am**2, (Om - pt.omega) / Am**2,
                     (V - equilibrium(model, cell, h, a).speed) / Am**2))
    r = np.array(rows)
    return [np.polyfit(r[:, 0], r[:, k], 2)[-1] for k in (1, 2, 3)]


WAVE_CASES = {
    # name: (model, cell, ring vehicles, h, a_max, end)
    "Gasser OVM b=3 N=10 (super, weak)": (PlatoonModel("ovm", base=GASSER), "1", 10, 3.0, 5.0, 0),
    "Orosz tau=1 N=10 h=2.6 (sub)": (PlatoonModel("front", base=OROSZ, delay=1.0), "1c", 10, 2.6, 20.0, 0),
    "two-way N=4 delay 0.5 M=40 h=18 (sub)": (PlatoonModel("twoway", delay=0.5), "4", 40, 18.0, 5.0, 0),
    "OVM reaction 0.3 M=10 h=30 lower end (sub)": (PlatoonModel("ovm", reaction_delay=0.3), "1", 10, 30.0, 8.0, 0),
    "OVM reaction 0.3 M=10 h=30 upper end (super)": (PlatoonModel("ovm", reaction_delay=0.3), "1", 10, 30.0, 8.0, 1),
    "two-way remote delays M=40 h=24": (PlatoonModel("twoway", delay=0.8, delay_target="remote"), "4", 40, 24.0,
                                        5.0, 0),
    "no connection 3,1 M=40 h=25": (PlatoonModel("none"), "3,1", 40, 25.0, 5.0, 0),
    "FVDM front N=3 M=30 h=27": (PlatoonModel("front", base=fvdm(), delay=0.4), "3", 30, 27.0, 5.0, 0),
    "IDM two-way N=2 M=20 h=30": (PlatoonModel("twoway", base=idm(), delay=0.6), "2", 20, 30.0, 5.0, 0),
}


@pytest.mark.parametrize("name", list(WAVE_CASES))
def test_normal_form_predicts_the_travelling_wave(name):
    """The normal form against the wave itself: the branch ``a(A)``, the frequency and the mean
    speed of the periodic orbit of the full nonlinear ring near the bifurcation."""
    model, cell, M, h, a_max, end = WAVE_CASES[name]
    arr = parse_arrangement(cell)
    c, cells = _boundary(model, arr, M, h, a_max, end)
    pt = HopfAnalysis(model, arr).point(h, c.a, c.theta, c.omega, cells=cells, refine=False)
    kappa, shift, drift = wave_coefficients(model, arr, h, pt)
    assert kappa == pytest.approx(-pt.c1.real / pt.transversality.real, rel=2e-4)
    assert np.sign(kappa) == pt.cycle_side
    assert shift == pytest.approx(pt.frequency_shift, rel=2e-4)
    assert drift == pytest.approx(pt.mean_speed_shift, rel=2e-4)


# -- maps and the command -------------------------------------------------------------------------------
def test_map_boundaries_are_the_hopf_points_at_the_interval_ends():
    model, cell = PlatoonModel("ovm", reaction_delay=0.3), Arrangement.uniform(1)
    sm = stability_map(model, cell, headways=[16.0, 30.0], ring_vehicles=10, a_max=8.0, hopf=True)
    ha = HopfAnalysis(model, cell)
    for pt in sm.curves[0].points:
        ends = [e for e in np.ravel(pt.stable_a.to_array()) if 0 < e < 8.0]
        assert [b.a for b in pt.boundaries] == ends and len(ends) == 2
        for b in pt.boundaries:
            ref = ha.point(pt.h, b.a, b.theta, b.omega, cells=10)
            assert b.hopf.c1 == pytest.approx(ref.c1, rel=1e-9) and b.note is None
        assert [b.hopf.criticality for b in pt.boundaries] == ["sub", "super"]
        d = pt.to_dict()
        assert set(d["boundaries"][0]) == {"a", "theta", "omega", "direction", "hopf"}
        assert d["boundaries"][0]["hopf"]["criticality"] == "sub"
        assert d["boundaries"][0]["hopf"]["first_lyapunov"] == pytest.approx(pt.boundaries[0].hopf.first_lyapunov)
    plain = stability_map(model, cell, headways=[16.0], ring_vehicles=10, a_max=8.0)
    assert plain.curves[0].points[0].boundaries is None
    assert "boundaries" not in plain.to_dict()["curves"][0]["points"][0]


def test_continuum_ends_are_located_between_the_grid_angles():
    """The continuum's ends lie between grid angles: each is a crossing (``Re lambda = 0`` at
    the end's ``a``) at an extreme of its branch over theta; a long-wave end says so."""
    model, cell = PlatoonModel("twoway", delay=1.6), Arrangement.uniform(4)
    sm = stability_map(model, cell, headways=[22.0], a_max=10.0, hopf=True, theta_points=32)
    pt = sm.curves[0].points[0]
    assert pt.boundaries, pt.stable_a
    ring = LinearRing(model, cell)
    for b in pt.boundaries:
        assert b.hopf is not None and b.hopf.a == b.a
        root = complex(refine_root(ring, [1j * b.hopf.omega], b.hopf.theta, 22.0, b.a)[0])
        assert abs(root - 1j * b.hopf.omega) < 1e-8
        for dth in (-1e-3, 1e-3):  # the extreme over theta: no neighbouring angle is unstable
            r = complex(refine_root(ring, [1j * b.hopf.omega], b.hopf.theta + dth, 22.0, b.a)[0])
            assert abs(r - 1j * b.hopf.omega) < 0.1 and r.real < 1e-9
    lw = stability_map(PlatoonModel("ovm"), Arrangement.uniform(1), headways=[24.0], hopf=True)
    (b,) = lw.curves[0].points[0].boundaries
    assert b.hopf is not None and b.hopf.criticality == "super" and "long-wave end" in b.note


def test_hopf_is_not_computed_for_approximate_delays():
    sm = stability_map(PlatoonModel("twoway", delay=0.5), Arrangement.uniform(4), headways=[22.0],
                       ring_vehicles=40, method="pade:4", hopf=True)
    assert sm.curves[0].points[0].boundaries is None and any("exact only" in n for n in sm.notes)


def _stabmap(capsys, *args):
    from stability import cli

    code = cli.main([*args, "--no-plot", "--quiet"])
    out = capsys.readouterr()
    assert code == 0, out.err
    return out.out


def test_stabmap_reports_hopf_in_json_csv_and_text(capsys):
    args = ("--model", "twoway", "--N", "4", "--delay", "0.5", "--ring-vehicles", "40", "--h", "18", "22")
    pts = json.loads(_stabmap(capsys, *args, "--format", "json"))["curves"][0]["points"]
    assert [p["boundaries"][0]["hopf"]["criticality"] for p in pts] == ["sub", "super"]
    assert pts[0]["boundaries"][0]["a"] == pts[0]["stable_a"][0][0]
    out = _stabmap(capsys, *args, "--format", "json", "--no-hopf")
    assert "boundaries" not in json.loads(out)["curves"][0]["points"][0]
    head, row = _stabmap(capsys, *args, "--format", "csv").splitlines()[:2]
    assert head.endswith(",hopf_lo,hopf_hi") and row.endswith(",sub,")
    out = _stabmap(capsys, *args)
    assert "Hopf" in out and " sub " in out and " super " in out


def test_plot_marks_the_boundaries():
    import matplotlib

    matplotlib.use("Agg")
    from stability.hopf import plot_hopf_boundaries

    sm = stability_map(PlatoonModel("twoway", delay=0.5), Arrangement.uniform(4), headways=[18.0, 22.0],
                       ring_vehicles=40, hopf=True)
    ax = plot_hopf_boundaries(sm)
    labels = sorted(line.get_label() for line in ax.get_lines())
    assert labels == ["subcritical Hopf", "supercritical Hopf"]
    assert [list(line.get_xdata()) for line in sorted(ax.get_lines(), key=lambda x: x.get_label())] == [[18.0], [22.0]]


# -- the simulator ----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_simulated_supercritical_wave_grows_like_the_square_root():
    """Gasser's OVM ring of 10 cars at the inflection point ``b = 2``: the simulated wave's speed
    amplitude against the distance to the boundary has exponent 1/2 and the normal form's
    prefactor. The modified Euler step moves the boundary by ``Re delta / |Re lambda'|``
    (``simulate.scheme.scheme_shift``, first order in ``dt``), which is taken into account."""
    from simulate import Perturbation, RingConfig, simulate
    from simulate.scheme import scheme_shift

    model, cell, N, b, dt = PlatoonModel("ovm", base=GASSER), Arrangement.uniform(1), 10, 2.0, 0.005
    th = 2 * np.pi / N
    pt = hopf_point(model, cell, b, 2 * np.cos(th / 2) ** 2, th, np.sin(th), cells=N)
    assert pt.criticality == "super" and pt.cycle_side == -1
    shift = scheme_shift(LinearRing(model, cell), 1j * pt.omega, th, b, pt.a, dt)
    a_c = pt.a - shift.real / pt.transversality.real  # the scheme's boundary
    distance = a_c * np.array([0.002, 0.004, 0.008, 0.016])
    amps = []
    for d in distance:
        start = pt.amplitude_coefficient * np.sqrt(d) / pt.omega
        cfg = RingConfig(model, cell, vehicles=N, L=N * b, T=8000.0, dt=dt, a=float(a_c - d), vehicle_length=0.5,
                         perturbation=Perturbation(position=float(start), speed=0.0, mode=1),
                         save_interval=0.5, seed=0).linear()
        res = simulate(cfg)
        late = res.t > cfg.T - 200
        amps.append((res.v[late, 0].max() - res.v[late, 0].min()) / 2)
    slope, intercept = np.polyfit(np.log(distance), np.log(amps), 1)
    assert slope == pytest.approx(0.5, abs=0.02)
    assert np.array(amps) == pytest.approx(pt.amplitude_coefficient * np.sqrt(distance), rel=0.02)


@pytest.mark.slow
def test_simulated_subcritical_boundary_is_bistable():
    """Orosz & Stepan's model (reaction time 0.5, 5 cars, h = 2.6) at 10 % above its subcritical
    boundary: the uniform flow is linearly stable; a perturbation smaller than the unstable
    wave decays, a larger one ends in stop-and-go (speeds down to near 0), without collisions."""
    from simulate import Perturbation, RingConfig, simulate

    model, cell, N, h = PlatoonModel("front", base=OROSZ, delay=0.5), Arrangement.uniform(1), 5, 2.6
    c, cells = _boundary(model, cell, N, h, 20.0)
    pt = HopfAnalysis(model, cell).point(h, c.a, c.theta, c.omega, cells=cells)
    assert pt.criticality == "sub" and pt.cycle_side == 1
    a = 1.1 * pt.a
    assert rightmost_root(LinearRing(model, cell), h, a, ring_modes(N)).root.real < -1e-3
    # the unstable wave at this a, from the travelling-wave solver continued from the Hopf point
    wave, x = TravellingWave(model, cell, h, pt.theta), None
    for A in np.linspace(0.01, 0.2, 40):
        eps = 2 * A * abs(pt.eigenvector[0])
        x = wave.solve(wave.start(pt, eps, equilibrium(model, cell, h, pt.a).speed) if x is None else x, eps)
        if wave.coefficients(x, eps)[2] >= a:
            break
    unstable = wave.speed_amplitude(x, eps)
    assert pt.amplitude(a) > unstable > 0.3 * pt.amplitude(a)  # the branch bends back early
    v_star = equilibrium(model, cell, h, a).speed
    outcome = {}
    for size in (0.5, 2.0):  # the wave part of a standing-wave start is half of it
        p = 2 * size * unstable / pt.omega
        cfg = RingConfig(model, cell, vehicles=N, L=N * h, T=2000.0, dt=0.01, a=a, vehicle_length=0.1,
                         cap_acceleration=False, emergency_braking=False,
                         perturbation=Perturbation(position=float(p), speed=0.0, mode=1), save_interval=0.5, seed=0)
        res = simulate(cfg)
        late = res.t > cfg.T - 200
        outcome[size] = (res.v[late].min(), res.v[late].max(), res.metrics.collisions)
    lo, hi, hits = outcome[0.5]
    assert hi - lo < 1e-3 * v_star and hits == 0  # decayed
    lo, hi, hits = outcome[2.0]
    assert lo < 0.1 * v_star and hi > 1.1 * v_star and hits == 0  # stop-and-go


@pytest.mark.slow
def test_simulated_platoon_ring_with_delay_is_bistable_past_its_boundary():
    """The paper's own setting, with the simulator's nonlinear modifications on: two-way
    platoons of four, delay 0.5 s, 40 vehicles at h = 18 m, 0.3 % above the (subcritical)
    boundary, which the modified Euler step moves (``scheme_shift``). A start well below the
    unstable wave's amplitude decays; one above it ends in a large wave. (The window is narrow:
    the travelling-wave branch folds back at about +0.5 %.)"""
    from simulate import Perturbation, RingConfig, simulate
    from simulate.scheme import scheme_shift

    model, cell, M, h, dt = PlatoonModel("twoway", delay=0.5), Arrangement.uniform(4), 40, 18.0, 0.02
    c, cells = _boundary(model, cell, M, h, 5.0)
    pt = HopfAnalysis(model, cell).point(h, c.a, c.theta, c.omega, cells=cells)
    assert pt.criticality == "sub" and round(pt.theta * cells / (2 * np.pi)) == 1
    shift = scheme_shift(LinearRing(model, cell), 1j * pt.omega, pt.theta, h, pt.a, dt)
    a_c = pt.a - shift.real / pt.transversality.real  # the scheme's boundary
    a = 1.003 * a_c
    unstable = float(pt.amplitude(pt.a + a - a_c))  # ~1.6 m/s of speed
    v_star = equilibrium(model, cell, h, a).speed
    swings = {}
    for p in (4.0, 60.0):  # m; the wave part has speed amplitude ~ omega p / 2: 0.3 and 4.4 m/s
        cfg = RingConfig(model, cell, vehicles=M, L=M * h, T=12000.0, dt=dt, a=a,
                         perturbation=Perturbation(position=p, speed=0.0, mode=1), save_interval=1.0, seed=0)
        res = simulate(cfg)
        window = [(res.t >= t0) & (res.t < t0 + 400) for t0 in (0.0, cfg.T / 2, cfg.T - 400)]
        swings[p] = [np.ptp(res.v[w]) for w in window] + [res.v[window[-1]].min(), res.metrics.collisions]
        assert (pt.omega * p / 2 < unstable) == (p == 4.0)
    first, mid, last, _, hits = swings[4.0]
    assert last < mid < first and last < 0.5 * first and hits == 0  # decaying
    first, mid, last, lo, hits = swings[60.0]
    assert last > 1.2 * v_star and lo < 0.6 * v_star and abs(last - mid) < 0.05 * last and hits == 0  # a large wave
