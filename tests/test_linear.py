"""Linearization: symbolic and numeric forms agree; the delay system, the matrix polynomial and
the mode matrix describe the same characteristic function."""

import numpy as np
import pytest
import sympy as sp

from stability import Arrangement, LinearRing, PlatoonModel, equilibrium, parse_arrangement
from stability.symbols import Vp, a, lam, theta

MODELS = [PlatoonModel("ovm"), PlatoonModel("none"), PlatoonModel("front", delay=0.4),
          PlatoonModel("twoway", p=0.3, delay=0.5, delay_bwd=0.9),
          PlatoonModel("twoway", p=0.2, reaction_delay=0.25, delay=0.3)]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.connection)
@pytest.mark.parametrize("cell", ["3", "2,1", "1c"])
def test_symbolic_characteristic_equals_numeric_det(model, cell):
    arr = parse_arrangement(cell)
    ring = LinearRing(model, arr)
    h, sens, th = 19.0, 0.7, 0.9
    expr = ring.symbolic_characteristic()
    vals = {**{k: v for k, v in model.values.items()}, Vp: float(model.base.slope(h)), a: sens, theta: th}
    f = sp.lambdify(lam, expr.subs(vals), "numpy")
    z = np.array([0.3 + 0.4j, -0.2 + 1.1j, 0.05j])
    np.testing.assert_allclose(f(z), ring.characteristic(z, th, h, sens), rtol=1e-11, atol=1e-13)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.connection)
def test_delay_system_matches_mode_matrix(model):
    ring = LinearRing(model, Arrangement.uniform(3))
    z = np.array([0.2 + 0.7j, -0.4 + 0.1j])
    sys_ = ring.delay_system(1.1, 20.0, 0.8)
    det_first = np.linalg.det(sys_.characteristic_matrix(z))
    det_second = ring.characteristic(z, 1.1, 20.0, 0.8)
    # u = (xi, xi'): det(lam I - B) = det(lam^2 I - ...) exactly
    np.testing.assert_allclose(det_first, det_second, rtol=1e-11)


def test_matrix_polynomial_matches_rational_mode_matrix():
    ring = LinearRing(PlatoonModel("twoway", delay=0.6, delay_bwd=0.2), Arrangement.uniform(2))
    C = ring.matrix_polynomial(0.5, 22.0, 0.9, "pade:3")
    z = 0.3 + 0.8j
    P = ring.mode_matrix(np.array([z]), 0.5, 22.0, 0.9, "pade:3")[0]
    poly = sum(Cj * z**j for j, Cj in enumerate(C))
    from stability.delays import DelayMethod

    m = DelayMethod.parse("pade:3")
    Q = np.prod([np.polyval(m.polynomials(t)[1], z) for t in (0.6, 0.2)])
    np.testing.assert_allclose(poly, Q * P, rtol=1e-11)


def test_linearized_law_reads_like_the_paper():
    ring = LinearRing(PlatoonModel("twoway", delay=0.5), Arrangement.uniform(4))
    leader = ring.linearized_laws[-1]
    assert sp.Symbol("x_{i+4}(t - tau_f)") in leader.free_symbols
    assert sp.Symbol("x_{i-4}(t - tau_b)") in leader.free_symbols


def test_remote_delay_equilibrium_is_a_steady_state():
    model = PlatoonModel("twoway", delay=0.8, delay_target="remote")
    arr = Arrangement.uniform(4)
    eq = equilibrium(model, arr, 22.0)
    assert eq.mean_headway == pytest.approx(22.0)
    assert eq.headways[-1] != pytest.approx(22.0)  # the leader keeps a different gap
    # a remote-delay ring still analyses: the linearization has per-term partials
    ring = LinearRing(model, arr)
    assert not ring.common_point and ring.partial_values(22.0, 0.6).shape == (5, 3)
