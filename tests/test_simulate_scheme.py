"""The explicit time step's stability limit (``simulate.scheme``) against the scheme itself and
against the simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulate import RingConfig, simulate
from simulate.scheme import scheme_is_stable, step_limit
from stability import Arrangement, PlatoonModel


def _spectral_radius(c: float, k: float, dt: float) -> float:
    """One modified Euler step on x'' = -c x' - k x, as a matrix on (x, v)."""
    A = np.array([[1 - k * dt**2 / 2, dt * (1 - c * dt / 2)], [-k * dt, 1 - c * dt]])
    return float(max(abs(np.linalg.eigvals(A))))


@pytest.mark.parametrize("c", [0.05, 0.6, 1.0, 5.0, 15.0, 19.0, 21.0, 25.0])
@pytest.mark.parametrize("ratio", [0.01, 0.5, 1.0, 1.9, 2.1, 5.0, 40.0])  # k / c
def test_the_limit_is_the_scheme_s_own(c, ratio):
    k, dt = ratio * c, 0.1
    rho = _spectral_radius(c, k, dt)
    if abs(rho - 1) > 1e-9:  # on the boundary both answers are right
        assert scheme_is_stable(c, k, dt) == (rho < 1), (c, k, rho)


def test_the_bounds_of_the_ovm_ring():
    cfg = RingConfig(PlatoonModel("ovm"), Arrangement.uniform(1), a=0.6)
    lim = step_limit(cfg)
    Vp = math.pi / 3  # V'(22) of the paper's OVF
    assert lim.damping == pytest.approx(0.6) and lim.min_damping == pytest.approx(0.6)
    assert lim.stiffness == pytest.approx(2 * 0.6 * Vp)  # the alternating mode doubles it
    assert lim.stable and lim.max_dt == pytest.approx(min(2 / 0.6, 1 / Vp))
    bad = step_limit(cfg.replace(a=25.0))
    assert not bad.stable and bad.max_dt == pytest.approx(0.08)
    assert "c dt = 2.5 >= 2" in bad.message() and "dt < 0.08 s" in bad.message()
    stiff = step_limit(cfg.replace(dt=1.0, T=4000.0))  # V' dt > 1
    assert stiff.damping_ratio < 1 and not stiff.stable and "k dt" in stiff.message()


def test_two_way_leaders_and_other_laws():
    from stability import fvdm, idm

    for base in (idm(), fvdm()):
        lim = step_limit(RingConfig(PlatoonModel("twoway", base=base), Arrangement.uniform(4), a=1.5))
        assert lim.stable and lim.min_damping > 0 and lim.damping >= lim.min_damping


@pytest.mark.parametrize("a, grows", [(19.0, False), (21.0, True)])
def test_the_limit_separates_decay_from_growth_in_the_simulator(a, grows):
    """A string-stable OVM ring (a > 2 V'), linear, dt = 0.1 s: below a dt = 2 the
    perturbation decays, above it the scheme blows it up."""
    cfg = RingConfig(PlatoonModel("ovm"), Arrangement.uniform(1), a=a, vehicles=40, L=880.0,
                     T=50.0, save_interval=None).linear()
    assert step_limit(cfg).stable is not grows
    m = simulate(cfg).metrics
    assert m.finite
    assert (m.final_spread > 1e6) if grows else (m.final_spread < 0.1)
