"""Head-to-tail string stability and the state-space exports.

Independent checks: closed forms of the OVM (transfer function, string-stability boundary
``a = 2 V'(h)``, peak and its frequency, low-frequency curvature); a unidirectional string is
the product of its vehicles' transfers along the chain read off the model's Terms; three
separate constructions of the same ``G`` (matrix solve of the engine's mode matrix, polynomial
elimination, state space) agree; the ring's state space is the Jacobian of
:func:`stability.mixed.ring_jacobian` and has the engine's per-mode roots; Pade responses
converge to the exact one; a dense brute-force grid never beats the peak search.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.optimize import linear_sum_assignment

from stability import CarFollowingModel, CosineOVF, DelaySystem, LinearRing, PlatoonModel, parse_arrangement
from stability.delays import DelayMethod
from stability.mixed import ring_jacobian
from stability.plot import plot_peak_gain
from stability.roots import mode_roots
from stability.spectral import spectral_eigenvalues
from stability.state_space import pade_realization, ring_state_space, string_state_space
from stability.string_stability import (
    OpenString,
    head_to_tail_response,
    head_to_tail_transfer,
    leader_response,
    leader_transfer,
    peak_gain,
)
from stability.symbols import a as a_sym, dv, v

OVF = CosineOVF()  # the paper's, the default of every model here
W = np.array([1e-3, 0.05, 0.2, 0.5, 1.0, 2.0, 5.0])


#: A base law with a relative-speed term (full velocity difference model): ``f_dv = 0.4``.
FVD = CarFollowingModel(a_sym * (OVF.expression - v) + 0.4 * dv, name="FVD", ovf=OVF)


# -- the per-vehicle transfer ------------------------------------------------------------------
@pytest.mark.parametrize("h, a", [(22.0, 0.6), (12.0, 1.3), (31.0, 0.25)])
def test_ovm_vehicle_transfer_is_the_closed_form(h, a):
    # OVM partials by hand: f_h = a V'(h), f_dv = 0, f_v = -a
    fh, fdv, fv = a * float(OVF.derivative(h)), 0.0, -a
    G = leader_transfer("ovm", "1", h, a)
    num, den = G.num[0][0], G.den[0][0]
    np.testing.assert_allclose(np.polyval(num, 1j * W) / np.polyval(den, 1j * W),
                               (fdv * 1j * W + fh) / ((1j * W) ** 2 + (fdv - fv) * 1j * W + fh), rtol=1e-13)
    np.testing.assert_allclose(den, [1.0, fdv - fv, fh], rtol=1e-13)
    np.testing.assert_allclose(num, [fh], rtol=1e-13)
    exact = leader_response("ovm", "1", h, a, W)
    np.testing.assert_allclose(exact, (fh) / ((1j * W) ** 2 + a * 1j * W + fh), rtol=1e-13)


@pytest.mark.parametrize("vehicle, gaps", [(0, 3), (1, 2), (2, 1)])
def test_follower_transfer_reads_its_leader_over_k_gaps(vehicle, gaps):
    # a follower k gaps behind its leader reads H = (x_L - x)/k: every partial divided by k but f_v
    model = PlatoonModel("none", base=FVD)
    h, a = 20.0, 0.7
    fh, fdv, fv = (float(x) for x in model.base.partials(h, a))
    assert fdv == pytest.approx(0.4) and fv == pytest.approx(-a)
    s = 1j * W
    want = (fdv * s + fh) / gaps / (s**2 + (fdv / gaps - fv) * s + fh / gaps)
    np.testing.assert_allclose(leader_response(model, 4, h, a, W, vehicle=vehicle), want, rtol=1e-12)
    G = leader_transfer(model, 4, h, a, vehicle=vehicle)
    np.testing.assert_allclose(G(s), want, rtol=1e-12)


def test_delayed_leader_transfer_matches_the_exact_delay_factor():
    # front connection: the leader reads the whole headway to the leader ahead, 0.35 s late
    tau, h, a, n_ahead = 0.35, 22.0, 0.6, 4
    model = PlatoonModel("front", delay=tau)
    fh, fv = a * float(OVF.derivative(h)), -a
    s = 1j * W
    E = np.exp(-s * tau)
    want = E * fh / n_ahead / (s**2 - fv * s + E * fh / n_ahead)
    np.testing.assert_allclose(leader_response(model, 4, h, a, W, vehicle=3), want, rtol=1e-12)


# -- the classical OVM boundary ------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(h=st.floats(8.0, 36.0), rel=st.floats(1e-6, 0.5), cells=st.sampled_from([1, 2]))
def test_hdv_string_stability_flips_at_twice_the_ovf_slope(h, rel, cells):
    a_c = 2 * float(OVF.derivative(h))
    above = peak_gain("ovm", "1", h, a_c * (1 + rel), cells=cells)
    below = peak_gain("ovm", "1", h, a_c * (1 - rel), cells=cells)
    assert above.string_stable and above.peak == pytest.approx(1.0, abs=1e-9)
    assert not below.string_stable
    assert above.curvature < 0 < below.curvature


@pytest.mark.parametrize("h, a", [(22.0, 0.6), (22.0, 1.9), (15.0, 0.3), (33.0, 0.1)])
def test_ovm_peak_and_curvature_are_the_closed_forms(h, a):
    # |G|^2 = (aV')^2 / ((aV' - w^2)^2 + a^2 w^2): peak at w^2 = aV' - a^2/2
    Vp = float(OVF.derivative(h))
    assert a < 2 * Vp
    r = peak_gain("ovm", "1", h, a)
    assert r.peak == pytest.approx(Vp / np.sqrt(a * Vp - a**2 / 4), rel=1e-10)
    assert r.frequency == pytest.approx(np.sqrt(a * Vp - a**2 / 2), rel=1e-5)
    assert r.curvature == pytest.approx((2 * Vp - a) / (a * Vp**2), rel=1e-10)
    assert r.static_gain == pytest.approx(1.0, abs=1e-13) and r.internally_stable


def test_low_frequency_expansion_of_a_delayed_two_way_string():
    # against Richardson extrapolation of the exact response near w = 0
    s = OpenString(PlatoonModel("twoway", delay=0.35, delay_bwd=0.6), "4", 22.0, 0.6, cells=3)
    g0, c2, c4 = s.gain_expansion()
    w = np.array([2e-3, 1e-3])
    q = (np.abs(s.response(w)) ** 2 - 1) / w**2  # = c2 + c4 w^2 + ...
    assert g0 == pytest.approx(1.0, abs=1e-13)
    assert c2 == pytest.approx((4 * q[1] - q[0]) / 3, rel=1e-6)
    assert c4 == pytest.approx((q[0] - q[1]) / (w[0] ** 2 - w[1] ** 2), rel=1e-3)


@pytest.mark.parametrize("model", [PlatoonModel("none"), PlatoonModel("front", delay=0.35),
                                   PlatoonModel("twoway", delay=0.35),
                                   PlatoonModel("ovm", reaction_delay=0.3)],
                         ids=lambda m: m.connection)
@pytest.mark.parametrize("cells", [1, 3])
def test_peak_search_is_never_beaten_by_a_dense_grid(model, cells):
    r = peak_gain(model, 4, 22.0, 0.6, cells=cells)
    w = np.linspace(1e-4, 6.0, 20001)
    g = np.concatenate([np.abs(head_to_tail_response(model, 4, 22.0, 0.6, part, cells=cells))
                        for part in np.array_split(w, 10)])
    assert r.peak >= g.max() - 1e-12
    assert r.peak - g.max() < 1e-6 * r.peak  # the grid's spacing, not a looser search
    at = abs(complex(head_to_tail_response(model, 4, 22.0, 0.6, r.frequency, cells=cells)))
    assert at == pytest.approx(r.peak, rel=1e-12)
    assert r.string_stable == (r.internally_stable and r.peak <= 1 + 1e-9 and r.curvature <= 0)


def test_internal_instability_is_not_string_stability():
    # a long reaction time destabilises a single OVM driver behind a steady leader
    tau, h, a = 1.0, 22.0, 0.6
    r = peak_gain(PlatoonModel("ovm", reaction_delay=tau), "1", h, a)
    fh = a * float(OVF.derivative(h))
    # u = (xi, xi'):  xi''(t) = -fh xi(t - tau) - a xi'(t - tau)
    ref = spectral_eigenvalues(DelaySystem((0.0, tau), (np.array([[0.0, 1.0], [0.0, 0.0]]),
                                                        np.array([[0.0, 0.0], [-fh, -a]]))), 40)
    assert r.growth_rate == pytest.approx(ref[0].real, abs=1e-8)
    assert r.growth_rate > 0 and not r.internally_stable and not r.string_stable


# -- head-to-tail ----------------------------------------------------------------------------------
def chain(model, cell, cells):
    """String indices from the rearmost vehicle to the front, each the single target of the
    previous, read off the model's Terms (unidirectional laws)."""
    laws = model.laws(parse_arrangement(cell)) * cells
    i, out = 0, []
    while i < len(laws):
        (term,) = [t for t in laws[i].terms]
        out.append(i)
        i += term.offset
    return out


@pytest.mark.parametrize("model", [PlatoonModel("ovm"), PlatoonModel("none"),
                                   PlatoonModel("front", delay=0.35),
                                   PlatoonModel("front", delay=0.2, reaction_delay=0.15)],
                         ids=["ovm", "none", "front", "front-reaction"])
@pytest.mark.parametrize("cell", ["4", "3,1", "2,1c,1"])
@pytest.mark.parametrize("cells", [1, 3])
def test_head_to_tail_is_the_product_of_vehicle_transfers(model, cell, cells):
    n = parse_arrangement(cell).size
    path = chain(model, cell, cells)
    h, a = 22.0, 0.6
    product = np.prod([leader_response(model, cell, h, a, W, vehicle=i % n) for i in path], axis=0)
    np.testing.assert_allclose(head_to_tail_response(model, cell, h, a, W, cells=cells), product, rtol=1e-10)
    G = head_to_tail_transfer(model, cell, h, a, cells=cells, method="pade:3")
    factors = [leader_transfer(model, cell, h, a, vehicle=i % n, method="pade:3") for i in path]
    np.testing.assert_allclose(G(1j * W), np.prod([F(1j * W) for F in factors], axis=0), rtol=1e-10)


@pytest.mark.parametrize("model", [PlatoonModel("twoway", p=0.3, delay=0.35, delay_bwd=0.6),
                                   PlatoonModel("twoway", p=0.5, reaction_delay=0.2),
                                   PlatoonModel("front", delay=0.5)],
                         ids=["twoway", "twoway-reaction", "front"])
@pytest.mark.parametrize("cell, cells", [("4", 1), ("4", 3), ("3,1c,2", 2), ("2,1,3", 2)])
def test_transfer_function_state_space_and_response_agree(model, cell, cells):
    # three constructions: polynomial elimination, state space, solve of the mode matrix
    s = OpenString(model, cell, 22.0, 0.6, cells)
    w = W[1:]
    for output in (0, s.size // 2):
        G = s.response(w, output, "pade:3")
        tf = head_to_tail_transfer(model, cell, 22.0, 0.6, cells=cells, output=output, method="pade:3")
        ss = string_state_space(model, cell, 22.0, 0.6, cells=cells, output=output, method="pade:3")
        np.testing.assert_allclose(tf(1j * w), G, rtol=1e-9)
        np.testing.assert_allclose([ss(1j * x) for x in w], G, rtol=1e-10)


def test_the_rear_platoon_has_no_platoon_behind():
    # one platoon of a two-way model has nobody to look back at: it is the front-connected model
    twoway, front = PlatoonModel("twoway", p=0.3, delay=0.35), PlatoonModel("front", delay=0.35)
    one = [head_to_tail_response(m, 4, 22.0, 0.6, W, cells=1) for m in (twoway, front)]
    np.testing.assert_allclose(one[0], one[1], rtol=1e-13)
    two = [head_to_tail_response(m, 4, 22.0, 0.6, W, cells=2) for m in (twoway, front)]
    assert np.max(np.abs(two[0] - two[1])) > 1e-3
    assert OpenString(twoway, 4, 22.0, 0.6, 2).input_gaps == 4  # the leader of the platoon ahead
    assert OpenString(PlatoonModel("none"), 4, 22.0, 0.6, 2).input_gaps == 1


@pytest.mark.parametrize("model", [PlatoonModel("front", delay=0.35),
                                   PlatoonModel("twoway", delay=0.35, delay_bwd=0.6),
                                   PlatoonModel("ovm", reaction_delay=0.4)], ids=lambda m: m.connection)
def test_pade_responses_converge_to_the_exact_delay(model):
    w = np.linspace(0.01, 4.0, 200)
    exact = head_to_tail_response(model, 4, 22.0, 0.6, w, cells=2)
    err = [np.max(np.abs(head_to_tail_response(model, 4, 22.0, 0.6, w, cells=2, method=f"pade:{K}") - exact))
           for K in range(1, 6)]
    assert all(e1 < e0 / 10 for e0, e1 in zip(err, err[1:])), err
    assert err[-1] < 1e-9


# -- state spaces ------------------------------------------------------------------------------------
@pytest.mark.parametrize("conn", ["ovm", "none", "front", "twoway"])
def test_undelayed_ring_state_space_is_the_ring_jacobian(conn):
    model, cell, m = PlatoonModel(conn), parse_arrangement("3,1,2"), 3
    sys = ring_state_space(model, cell, 20.0, 0.7, cells=m)
    M = m * cell.size
    np.testing.assert_allclose(sys.A, ring_jacobian(model, cell, 20.0, 0.7, cells=m), atol=1e-14)
    np.testing.assert_array_equal(sys.B[M:], np.eye(M))
    # outputs: headway deviations x_{i+1} - x_i around the ring, then the speeds
    x = np.random.default_rng(0).normal(size=2 * M)
    y = sys.C @ x
    np.testing.assert_allclose(y[:M], np.roll(x[:M], -1) - x[:M])
    np.testing.assert_allclose(y[M:], x[M:])


def _match(engine: np.ndarray, ev: np.ndarray) -> tuple[float, np.ndarray]:
    """Largest relative distance after pairing every engine root with its own eigenvalue, and
    the eigenvalues left over."""
    cost = np.abs(engine[:, None] - ev[None, :]) / np.maximum(1.0, np.abs(engine))[:, None]
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max()), np.delete(ev, c)


def _engine_roots(model, cell, m, method, h=22.0, a=0.6):
    ring = LinearRing(model, parse_arrangement(cell))
    roots = [mode_roots(ring, 2 * np.pi * k / m, h, a, method, count=10**4).roots for k in range(m)]
    return np.concatenate([[0.0]] + roots)  # the translation root, which the engine removes


@pytest.mark.parametrize("conn, cell", [("twoway", "4"), ("front", "4,1,1c"), ("none", "2,1,1")])
def test_undelayed_ring_state_space_has_the_engine_roots(conn, cell):
    # (cells without two identical followers: the engine lists a root of one mode once)
    m = 4
    ev = np.linalg.eigvals(ring_state_space(PlatoonModel(conn), cell, 22.0, 0.6, cells=m).A)
    err, left = _match(_engine_roots(PlatoonModel(conn), cell, m, "exact"), ev)
    assert left.size == 0 and err < 1e-9


@pytest.mark.parametrize("model, groups", [(PlatoonModel("twoway", delay=0.5), 1),
                                           (PlatoonModel("twoway", delay=0.5, delay_bwd=0.8), 2)],
                         ids=["one delay", "two delays"])
@pytest.mark.parametrize("K", [2, 3])
def test_pade_ring_state_space_has_the_engine_roots(model, groups, K):
    m, method = 5, f"pade:{K}"
    ev = np.linalg.eigvals(ring_state_space(model, "4", 22.0, 0.6, cells=m, method=method).A)
    err, left = _match(_engine_roots(model, "4", m, method), ev)
    assert err < 1e-9
    # left over: the delay blocks of mode 0, where no headway changes (nothing enters them), so
    # their own poles, the Pade poles, stay; one block per leader and delay value in a cell
    assert left.size == K * groups
    poles = np.concatenate([np.roots(DelayMethod.parse(method).polynomials(t)[1])
                            for t in {model.tau_f, model.tau_b}])
    assert max(np.min(np.abs(poles - x)) for x in left) < 1e-9


def test_ring_state_space_with_reaction_time_has_the_rightmost_engine_roots():
    # reaction blocks of identical vehicles put near-multiple roots far left (Re < -10); the
    # rightmost ones, which decide stability, match
    model, m, method = PlatoonModel("front", delay=0.4, reaction_delay=0.2), 3, "pade:3"
    ev = np.linalg.eigvals(ring_state_space(model, "4", 22.0, 0.6, cells=m, method=method).A)
    engine = _engine_roots(model, "4", m, method)
    err, _ = _match(engine[engine.real > -5], ev[ev.real > -5])
    assert err < 1e-9 and np.sum(engine.real > -5) == np.sum(ev.real > -5)


def test_pade_realization_is_the_pade_approximant():
    for K in (1, 3, 6):
        A, B, C, D = pade_realization(0.7, f"pade:{K}")
        num, den = control.pade(0.7, K)
        for s in (0.3j, 2.0 + 1.0j, 9j):
            got = (C @ np.linalg.solve(s * np.eye(K) - A, B) + D)[0, 0]
            assert got == pytest.approx(np.polyval(num, s) / np.polyval(den, s), rel=1e-12)


# -- bad input ---------------------------------------------------------------------------------------
BAD = [
    (lambda: head_to_tail_transfer(PlatoonModel("front", delay=0.3), 4, 22.0, 0.6, method="pade:-1"),
     r"Pade order K must be an integer from 1 to 20, got -1"),
    (lambda: peak_gain("unicycle", 4, 22.0, 0.6), r"unknown model 'unicycle': expected one of ovm, none"),
    (lambda: head_to_tail_response("none", 4, 22.0, 0.6, W, cells=0),
     r"number of cells K must be an integer >= 1, got 0"),
    (lambda: leader_transfer("none", 4, 22.0, 0.6, vehicle=4),
     r"vehicle must be an integer in 0\.\.3.*got 4"),
    (lambda: peak_gain("none", 4, 22.0, 0.6, cells=2, output=8),
     r"output vehicle must be an integer in 0\.\.7.*got 8"),
    (lambda: leader_transfer(PlatoonModel("twoway", p=0.3), 4, 22.0, 0.6, vehicle=3),
     r"vehicle 3 is a two-way leader"),
    (lambda: head_to_tail_transfer(PlatoonModel("front", delay=0.3), 4, 22.0, 0.6, method="exact"),
     r"exact delays have no rational transfer function: expected method 'pade:K'"),
    (lambda: ring_state_space(PlatoonModel("front", delay=0.3), 4, 22.0, 0.6, method="taylor"),
     r"expected method 'pade:K' \(K >= 1\), got 'taylor'"),
    (lambda: peak_gain("ovm", 1, 40.0, 0.6), r"degenerate equilibrium at h=40 m"),
    (lambda: peak_gain("ovm", 1, 22.0, -0.6), r"sensitivity a must be a finite number > 0 1/s, got -0.6"),
    (lambda: OpenString(PlatoonModel("front", delay=0.3, delay_target="remote"), 4, 22.0, 0.6),
     r"delays on whole headways.*'remote'"),
    (lambda: peak_gain("none", 4, 22.0, 0.6, points_per_decade=0),
     r"points_per_decade must be an integer >= 1, got 0"),
    (lambda: pade_realization(0.0, "pade:2"), r"delay tau must be a finite number > 0 s, got 0.0"),
    (lambda: head_to_tail_response("none", "4,x", 22.0, 0.6, W), r"malformed arrangement '4,x'"),
]


@pytest.mark.parametrize("call, message", BAD, ids=[m.split(":")[0][:30] for _, m in BAD])
def test_bad_input_names_the_value_and_what_was_expected(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_plot_peak_gain_draws_the_bode_magnitude():
    import matplotlib

    matplotlib.use("Agg")
    r = peak_gain("none", 4, 22.0, 0.6)
    ax = plot_peak_gain(r)
    line = ax.get_lines()[0]
    np.testing.assert_allclose(line.get_ydata(), 20 * np.log10(r.gain))
    assert max(line.get_ydata()) == pytest.approx(20 * np.log10(r.peak))
    import matplotlib.pyplot as plt

    plt.close(ax.figure)
