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


@pytest.mark.parametrize("model, cell", [(PlatoonModel("twoway", p=0.4, delay=0.5), "3,1"),
                                         (PlatoonModel("front", delay=0.7, delay_target="remote"), "2,1")])
def test_public_couplings_rebuild_the_mode_matrix(model, cell):
    """``couplings`` (by ``h, a`` or by ``partials``) holds every number the mode matrix has."""
    ring = LinearRing(model, parse_arrangement(cell))
    h, a, th = 21.0, 0.7, 0.9
    cp = ring.couplings(h, a)
    same = ring.couplings(partials=ring.partial_values(h, a))
    for name in ("row", "col", "shift", "lag", "order", "coefficient"):
        np.testing.assert_array_equal(getattr(cp, name), getattr(same, name))
    lam = np.array([0.3 + 0.8j, -0.2 + 2.0j])
    n = ring.n
    P = np.zeros((lam.size, n, n), dtype=complex)
    for r, c, s, lag, order, k in zip(cp.row, cp.col, cp.shift, cp.lag, cp.order, cp.coefficient):
        P[:, r, c] -= k * lam**order * np.exp(-lam * (lag + cp.reaction_delay)) * np.exp(1j * th * s)
    P += lam[:, None, None] ** 2 * np.eye(n)
    np.testing.assert_allclose(P, ring.mode_matrix(lam, th, h, a), rtol=1e-13, atol=1e-13)
    # weights instead of partials: the bound the neutral solver's radius uses
    bound = np.abs(ring.partial_values(h, a))
    np.testing.assert_array_equal(np.abs(ring.couplings(partials=bound).coefficient), np.abs(cp.coefficient))
    with pytest.raises(TypeError, match="not both"):
        ring.couplings(h, a, partials=bound)
    with pytest.raises(TypeError, match="partials"):
        ring.couplings(h)


def test_linear_ring_is_used_only_through_its_public_api():
    """No module but stability/linear.py reads LinearRing's private arrays."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    private = {"_row", "_col", "_shift", "_lag", "_kind", "_point", "_partial", "_factor",
               "_term_points", "_linearize", "_check_structure"}
    offenders = []
    for path in sorted([*root.glob("stability/**/*.py"), *root.glob("simulate/**/*.py")]):
        if path.name == "linear.py" and path.parent.name == "stability":
            continue
        try:
            tree = ast.parse(path.read_text())
        except SyntaxError:  # a file being edited elsewhere: not this test's subject
            continue
        for node in ast.walk(tree):
            # classes of their own (e.g. OpenString) may keep arrays of the same names on self
            if (isinstance(node, ast.Attribute) and node.attr in private
                    and not (isinstance(node.value, ast.Name) and node.value.id == "self")):
                offenders.append(f"{path.relative_to(root)}:{node.lineno}: .{node.attr}")
    assert not offenders, offenders
