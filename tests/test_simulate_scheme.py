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


# --------------------------------------------------------------------------------------------
# the scheme's growth-rate bias (growth_bias): against the exact step and against the simulator
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("a", [0.1, 0.6, 2.0])
def test_first_order_shift_matches_the_exact_step(a):
    """Mode theta = pi of the OVM ring is the oscillator x'' = -a x' - 2 a V' x: the shift the
    engine-based formula predicts against the growth rate of the exact one-step matrix; the
    difference is of second order (it falls four-fold when dt halves)."""
    from simulate.scheme import scheme_shift
    from stability import LinearRing, mode_roots

    ring = LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1))
    lam = mode_roots(ring, math.pi, 22.0, a).rightmost
    c, k = a, 2 * a * math.pi / 3
    errors = []
    for dt in (0.04, 0.02, 0.01):
        exact = math.log(_spectral_radius(c, k, dt)) / dt - lam.real
        predicted = scheme_shift(ring, lam, math.pi, 22.0, a, dt).real
        assert predicted == pytest.approx(dt * (k - c**2) / 4, rel=1e-6)  # the oscillator's first order
        errors.append(abs(predicted - exact))
    assert 3.5 < errors[0] / errors[1] < 4.5 and 3.5 < errors[1] / errors[2] < 4.5, errors


def _mode_decay_rates(cfg: RingConfig, t0: float) -> np.ndarray:
    """Decay rate (1/s) of every Fourier mode k = 1 .. M/2 - 1 of the headways, fitted after t0."""
    res = simulate(cfg)
    amp = np.abs(np.fft.fft(res.headway - res.eq_headway, axis=1))
    late = res.t >= t0
    return np.array([np.polyfit(res.t[late], np.log(amp[late, k]), 1)[0] for k in range(1, cfg.vehicles // 2)])


@pytest.mark.parametrize("dt", [0.02, 0.01])
def test_growth_bias_matches_the_simulated_mode_rates(dt):
    """The reaction-time OVM of the module docstring in the linear regime: each mode's measured
    rate is the engine's root shifted by the predicted bias (not by dt omega^2 / 4, which misses
    up to half of it for the fast modes); mode 0 is the translation."""
    from simulate import Perturbation
    from simulate.scheme import growth_bias

    cfg = RingConfig(PlatoonModel("ovm", reaction_delay=0.3), Arrangement.uniform(1), vehicles=20, L=440.0,
                     a=2.25, dt=dt, T=300.0, perturbation=Perturbation(1e-6, 1e-6), save_interval=1.0).linear()
    gb = growth_bias(cfg)
    # the modes whose verdict is at stake; faster-decaying ones sink, within the run, below
    # what the OVF's curvature feeds them from the slower modes
    k = np.flatnonzero(gb.margin[: cfg.vehicles // 2] < 0.1)[1:]
    assert np.allclose(gb.theta[k], 2 * np.pi * k / cfg.vehicles) and len(k) >= 7
    measured = _mode_decay_rates(cfg, 100.0)[k - 1] - gb.roots[k].real  # the scheme's shift, measured
    np.testing.assert_allclose(measured, gb.bias[k], rtol=0.1, atol=3e-4)
    naive = dt * gb.roots[k].imag ** 2 / 4
    assert np.max(np.abs(measured - naive)) > 5 * np.max(np.abs(measured - gb.bias[k]))


def test_growth_bias_verdict_and_step():
    from simulate.scheme import growth_bias

    cfg = RingConfig(PlatoonModel("ovm", reaction_delay=0.3), Arrangement.uniform(1), vehicles=20, L=440.0, a=2.25)
    gb = growth_bias(cfg.replace(dt=0.05))
    assert gb.linearly_stable and gb.verdict_may_depend_on_dt
    assert 0.015 < gb.max_dt < 0.025
    assert "may depend on dt" in gb.message() and "\n" not in gb.message()
    # the bias is first order: at max_dt the worst mode's bias equals its margin
    at = growth_bias(cfg.replace(dt=gb.max_dt, T=1000 * gb.max_dt, save_interval=None))
    assert np.max(at.bias / at.margin) == pytest.approx(1.0, rel=1e-3)
    assert not growth_bias(cfg.replace(dt=0.01)).verdict_may_depend_on_dt
    # an unstable ring: no warning (the bias only adds growth)
    unstable = growth_bias(RingConfig(PlatoonModel("none"), Arrangement.uniform(2), dt=0.1))
    assert not unstable.linearly_stable and not unstable.verdict_may_depend_on_dt
