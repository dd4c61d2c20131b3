"""Printed theorems and the derived long-wave criterion against exact continuum numerics."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from stability import Arrangement, CosineOVF, LinearRing, PlatoonModel
from stability.criteria import LongWaveCriterion, longwave_coefficients, printed_criterion, theorem1, theorem2
from stability.maps import stability_map
from stability.symbols import Vp, a

V = CosineOVF()
H = [9.0, 15.0, 22.0, 28.0, 35.0]


def continuum_critical(connection, N, p=0.3, delay=0.0, headways=H):
    sm = stability_map(PlatoonModel(connection, p=p, delay=delay), Arrangement.uniform(N),
                       headways=headways, theta_points=32)
    return np.array([pt.critical_a for pt in sm.curves[0].points])


@pytest.mark.parametrize("N", [2, 3, 4, 5, 6])
def test_theorem1_agrees_with_continuum_numerics(N):
    got = continuum_critical("none", N)
    np.testing.assert_allclose(got, theorem1(N, V.derivative(H)), rtol=1e-9)


def test_ovm_limits():
    slope = V.derivative(H)
    np.testing.assert_allclose(continuum_critical("none", 1), 2 * slope, rtol=1e-9)
    np.testing.assert_allclose(continuum_critical("none", 2), 2 * slope, rtol=1e-9)
    np.testing.assert_allclose(continuum_critical("ovm", 3), 2 * slope, rtol=1e-9)


@pytest.mark.parametrize("p", [0.1, 0.3, 0.7])
def test_zhu_limit_single_connected_cav(p):
    """N = 1, two-way, no delay: Zhu et al. 2018's a > 2 V' / (1 + 2p)."""
    got = continuum_critical("twoway", 1, p=p)
    np.testing.assert_allclose(got, 2 * V.derivative(H) / (1 + 2 * p), rtol=1e-9)


def test_theorem2_without_delay_and_with_delay():
    slope = V.derivative(H)
    np.testing.assert_allclose(continuum_critical("twoway", 4), theorem2(4, slope, 0.3, 0.0), rtol=1e-9)
    # with a delay the printed formula is not what the model gives: the exact long-wave limit is
    # 2 V' / (N (1 + 2p) - 2 V' tau)  (derived), not 2 V' / ((1 + 2p)(N - 2 tau V'))  (printed)
    lw = LongWaveCriterion(PlatoonModel("twoway", delay=0.35), Arrangement.uniform(4))
    crit = lw.critical_values(float(slope[2]))
    derived = 2 * slope[2] / (4 * 1.6 - 2 * slope[2] * 0.35)
    assert crit == [pytest.approx(derived, rel=1e-12)]
    assert abs(theorem2(4, slope[2], 0.3, 0.35) - derived) > 1e-3


@settings(max_examples=20, deadline=None)
@given(conn=st.sampled_from(["none", "front", "twoway"]), N=st.integers(1, 5),
       p=st.floats(0.0, 1.0), tf=st.floats(0.0, 1.5), tb=st.floats(0.0, 1.5),
       slope=st.floats(0.05, 1.0), sens=st.floats(0.05, 3.0))
def test_symbolic_and_numeric_expansions_agree(conn, N, p, tf, tb, slope, sens):
    """lambda_1, lambda_2 from SymPy equal the independent numeric perturbation expansion."""
    model = PlatoonModel(conn, p=p, delay=tf, delay_bwd=tb)
    arr = Arrangement.uniform(N)
    lw = LongWaveCriterion(model, arr)
    h = 7 + 30 / np.pi * np.arcsin(slope / (np.pi / 3))  # V'(h) = slope on the rising branch
    subs = {**lw.values(), Vp: float(V.derivative(h)), a: sens}
    l1n, l2n = longwave_coefficients(LinearRing(model, arr), h, sens)
    assert complex(lw.lambda1.subs(subs)).real == pytest.approx(l1n, rel=1e-9, abs=1e-12)
    assert complex(lw.lambda2.subs(subs)).real == pytest.approx(l2n, rel=1e-8, abs=1e-11)


@pytest.mark.parametrize("conn, N, delay", [("none", 3, 0.0), ("twoway", 4, 0.8), ("front", 2, 0.5)])
def test_lambda2_changes_sign_at_the_derived_criterion(conn, N, delay):
    model = PlatoonModel(conn, delay=delay)
    arr = Arrangement.uniform(N)
    ring = LinearRing(model, arr)
    lw = LongWaveCriterion(model, arr)
    for h in (12.0, 22.0):
        (ac,) = lw.critical_values(float(V.derivative(h)))
        below = longwave_coefficients(ring, h, ac * (1 - 1e-7))[1]
        above = longwave_coefficients(ring, h, ac * (1 + 1e-7))[1]
        assert below < 0 < above
        assert abs(longwave_coefficients(ring, h, ac)[1]) < 1e-12


def test_printed_criterion_applicability():
    assert printed_criterion(PlatoonModel("none"), Arrangement.uniform(3)).label == "Theorem 1"
    assert printed_criterion(PlatoonModel("twoway", delay=0.2, delay_bwd=0.4), Arrangement.uniform(3)) is None
    assert printed_criterion(PlatoonModel("twoway", reaction_delay=0.2), Arrangement.uniform(3)) is None
    assert printed_criterion(PlatoonModel("front"), Arrangement.uniform(3)).label == "Theorem 2 (p = 0)"
    assert np.isinf(theorem2(4, 1.0, 0.3, 2.5))


def test_latex_output():
    txt = LongWaveCriterion(PlatoonModel("none"), Arrangement.uniform(3)).latex()
    assert r"\lambda_2" in txt and "V'" in txt
