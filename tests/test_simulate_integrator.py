"""The RK4 integrator (``RingConfig(integrator="rk4")``) against the modified Euler scheme, the
engine's roots, and itself: convergence orders measured, growth rates and limit-cycle
amplitudes at ``dt = 0.1`` s without extrapolation, the step limit and the growth-rate shift.

The Euler default is pinned elsewhere (``tests/test_simulate_ring.py`` against a NumPy
reference); here it serves as the second method for RK4.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulate import DelayNoise, Perturbation, RingConfig, simulate, simulate_ensemble
from simulate.branches import wave_measures
from simulate.crossval import CrossvalCase, default_cases, growth_rate_comparison
from simulate.scheme import growth_bias, rk4_factor, rk4_shift, scheme_is_stable, step_limit
from stability import Arrangement, PlatoonModel, parse_arrangement


def _linear_run(integrator: str, dt: float, delay: float = 0.4, reaction: float = 0.2,
                T: float = 20.0):
    """A smooth linear-regime run with delays: two-way platoons of 4, a mode-1 start, no
    nonlinear modifications; frames every 0.1 s."""
    model = PlatoonModel("twoway", delay=delay, reaction_delay=reaction)
    cfg = RingConfig(model, Arrangement.uniform(4), vehicles=20, L=440.0, a=0.8, T=T, dt=dt,
                     perturbation=Perturbation(1.0, 0.5, mode=1), save_interval=0.1,
                     integrator=integrator).linear()
    return simulate(cfg)


def _error(run, ref) -> float:
    return float(np.max(np.abs(run.x - ref.x)) + np.max(np.abs(run.v - ref.v)))


def _orders(errors: list[float]) -> np.ndarray:
    return np.log2(np.array(errors[:-1]) / np.array(errors[1:]))


# --------------------------------------------------------------------------------------------
# convergence orders (measured)
# --------------------------------------------------------------------------------------------
def test_rk4_is_fourth_order_on_a_smooth_run_with_delays():
    """Lags 0.2 s (reaction) and 0.6 s (reaction + communication) are whole numbers of steps
    at every dt, so the start's breakpoints lie on the grid: the error against a run at
    dt / 64 falls 16-fold per halving (measured 4.00, 4.00, 3.99)."""
    ref = _linear_run("rk4", 0.1 / 64)
    errors = [_error(_linear_run("rk4", dt), ref) for dt in (0.1, 0.05, 0.025, 0.0125)]
    assert errors[0] < 1e-6
    orders = _orders(errors)
    assert np.all((orders > 3.8) & (orders < 4.2)), orders


def test_euler_is_first_order_against_the_rk4_reference():
    """The paper's scheme against the other scheme's fine run: order 1 (1.02, 1.02, 1.03) in
    positions and speeds, with errors five orders of magnitude above RK4's at dt = 0.1."""
    ref = _linear_run("rk4", 0.1 / 64)
    errors = [_error(_linear_run("euler", dt), ref) for dt in (0.1, 0.05, 0.025, 0.0125)]
    orders = _orders(errors)
    assert np.all((orders > 0.9) & (orders < 1.15)), orders
    assert errors[0] > 1e4 * _error(_linear_run("rk4", 0.1), ref)


def test_both_schemes_converge_to_the_same_solution():
    """Euler Richardson-extrapolated from 0.0125 / 0.00625 s against RK4 at 0.1 / 64 s: the two
    independent schemes (linear interpolation vs cubic Hermite history, one stage vs four)
    agree to second order, i.e. they solve the same delay equations."""
    ref = _linear_run("rk4", 0.1 / 64)
    e1, e2 = _linear_run("euler", 0.0125), _linear_run("euler", 0.00625)
    x = 2 * e2.x - e1.x
    v = 2 * e2.v - e1.v
    gap = float(np.max(np.abs(x - ref.x)) + np.max(np.abs(v - ref.v)))
    assert gap < 0.05 * _error(e2, ref), (gap, _error(e2, ref))


def test_lags_off_the_grid_still_converge():
    """A reaction time of 0.07 s is not a whole number of steps: the acceleration the start
    makes jump at t = 0 turns into a kink at t = 0.07 s inside a step, and the order drops to
    2 (measured 2.01, 1.98; ``docs/simulator-notes.md``); lags shorter than a step (0.07 s at
    dt = 0.1) are read by extrapolation."""
    ref = _linear_run("rk4", 0.1 / 64, delay=0.2, reaction=0.07)
    errors = [_error(_linear_run("rk4", dt, delay=0.2, reaction=0.07), ref) for dt in (0.1, 0.05, 0.025, 0.0125)]
    assert np.all(np.diff(errors) < 0), errors
    orders = _orders(errors)[1:]
    assert np.all((orders > 1.8) & (orders < 2.3)), orders
    assert errors[-1] < 1e-5


# --------------------------------------------------------------------------------------------
# growth rates and amplitudes at dt = 0.1 without extrapolation
# --------------------------------------------------------------------------------------------
#: Rows of the crossval table with the vehicle mode of their rightmost root (``"auto"`` would
#: scan every mode with the engine first): none without delay, two with delays.
CROSSVAL = {"none 3,1": 4, "twoway N=4 td=0.35": 1, "twoway N=6 td=0.5 a=1.5": 1}


def _crossval_cases(names: dict[str, int]) -> list[CrossvalCase]:
    cases = [CrossvalCase(c.name, c.config, names[c.name]) for c in default_cases(40) if c.name in names]
    assert len(cases) == len(names)
    return cases


def test_rk4_growth_rates_at_dt_0_1_need_no_extrapolation():
    """``platoon-crossval --integrator rk4 --dt 0.1 --no-extrapolation`` on three rows (one
    unstable without delay, two stable with delays): every measured rate within the 5 % rule of
    the engine's root, to 3e-4 relative; the Euler scheme at the same step misses the first by
    6 %."""
    cases = _crossval_cases(CROSSVAL)
    rk4 = growth_rate_comparison(cases, integrator="rk4", extrapolate=False, dt=0.1)
    assert rk4.all_agree and all(len(r.raw) == 1 and r.dt == 0.1 for r in rk4.rows)
    assert max(r.relative_error for r in rk4.rows) < 3e-4
    euler = growth_rate_comparison(cases[:1], integrator="euler", extrapolate=False, dt=0.1).rows[0]
    assert euler.name == "none 3,1" and not euler.agrees and euler.relative_error > 0.05


@pytest.mark.slow
def test_rk4_whole_crossval_table_at_dt_0_1_without_extrapolation():
    """The whole table (26 rows, heterogeneous rings and random starts included): every row
    within 5 % at dt = 0.1 s without extrapolation (worst 3.1e-3, a random start's
    transients); Euler under the same conditions: 8 of 26."""
    cases = default_cases(40)
    rk4 = growth_rate_comparison(cases, integrator="rk4", extrapolate=False, dt=0.1)
    assert len(rk4.rows) == 26 and rk4.all_agree
    assert max(r.relative_error for r in rk4.rows) < 5e-3
    euler = growth_rate_comparison(cases, integrator="euler", extrapolate=False, dt=0.1)
    assert sum(r.agrees for r in euler.rows) < 13


def test_richardson_weights_follow_the_order():
    """Extrapolated RK4 uses (16 s(dt/2) - s(dt)) / 15: it changes an already converged rate
    by less than its own discretisation error."""
    row = growth_rate_comparison(_crossval_cases({"none 3,1": 4}), integrator="rk4", dt=0.1).rows[0]
    coarse, fine = row.raw
    assert row.measured == pytest.approx((16 * fine - coarse) / 15, rel=1e-12)
    assert abs(row.measured - fine) < abs(fine - coarse) and row.agrees


@pytest.mark.parametrize("cap", [False, True])
def test_rk4_limit_cycle_amplitude_at_dt_0_1(cap):
    """The stop-and-go wave of a reaction-time OVM ring without emergency braking: RK4's speed
    amplitude at dt = 0.1 equals its dt = 0.025 value to 1e-4 (cap on: the kink of min(acc, a_m)
    included), the Euler scheme's misses it by more than 5 %."""
    cfg = RingConfig(PlatoonModel("ovm", reaction_delay=0.3), Arrangement.uniform(1), vehicles=10, L=180.0,
                     a=1.85, T=1500.0, save_interval=0.5, emergency_braking=False, cap_acceleration=cap)
    amp = {(i, dt): wave_measures(simulate(cfg.replace(dt=dt, integrator=i)), 200.0)["speed_amplitude"]
           for i in ("rk4", "euler") for dt in (0.1, 0.025)}
    assert amp["rk4", 0.1] > 5.0  # a developed wave
    assert amp["rk4", 0.1] == pytest.approx(amp["rk4", 0.025], rel=1e-4)
    assert abs(amp["euler", 0.1] / amp["rk4", 0.025] - 1) > 0.05


def test_with_emergency_braking_both_schemes_are_first_order():
    """A vehicle riding the safe distance switches the braking rule on and off from step to step
    (a sliding mode): the right-hand side jumps within steps and no fixed-step scheme keeps its
    order. RK4 still lands within 2 % of its fine-step amplitude at dt = 0.1, Euler 35 % off."""
    cfg = RingConfig(PlatoonModel("ovm", reaction_delay=0.3), Arrangement.uniform(1), vehicles=10, L=180.0,
                     a=1.85, T=1500.0, save_interval=0.5)
    amp = {(i, dt): wave_measures(simulate(cfg.replace(dt=dt, integrator=i)), 200.0)["speed_amplitude"]
           for i in ("rk4", "euler") for dt in (0.1, 0.0125)}
    fine = amp["rk4", 0.0125]
    assert amp["euler", 0.0125] == pytest.approx(fine, rel=0.01)  # the same limit
    assert abs(amp["rk4", 0.1] / fine - 1) < 0.02
    assert abs(amp["euler", 0.1] / fine - 1) > 0.3


# --------------------------------------------------------------------------------------------
# the kernel: both backends, ensembles, steady states, the nonlinear modifications
# --------------------------------------------------------------------------------------------
def test_python_backend_equals_compiled_rk4():
    """The one-source kernel: the same RK4 arithmetic uncompiled, with fractional lags, a lag
    shorter than a step, per-step random delays and a heterogeneous ring."""
    from stability.vehicles import Distribution, VehicleClass, VehicleRing

    cfgs = [
        RingConfig(PlatoonModel("twoway", delay=0.35, reaction_delay=0.05), Arrangement.uniform(4), vehicles=20,
                   L=440.0, T=6.0, a=1.5, integrator="rk4"),
        RingConfig(PlatoonModel("twoway", delay=0.6), Arrangement.uniform(4), vehicles=20, L=440.0, T=6.0, seed=4,
                   delay_noise=DelayNoise("uniform", 0.2), integrator="rk4"),
        RingConfig(PlatoonModel("twoway", delay=0.5, reaction_delay=0.2), parse_arrangement("4,1"), vehicles=10,
                   L=220.0, T=6.0, integrator="rk4",
                   vehicle_ring=VehicleRing(parse_arrangement("4,1"),
                                            VehicleClass("ovm", {"a": Distribution("U", 0.5, 0.7)}),
                                            VehicleClass("fvdm", {"a": 1.0, "lambda_dv": 0.3}), 2)),
    ]
    for cfg in cfgs:
        a, b = simulate(cfg), simulate(cfg, backend="python")
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.v, b.v)
        assert a.summary() == b.summary()


def test_ensemble_of_both_integrators_equals_separate_runs():
    cfg = RingConfig(PlatoonModel("twoway", delay=0.8), Arrangement.uniform(4), vehicles=40, L=880.0, T=60.0)
    cfgs = [cfg, cfg.replace(integrator="rk4"), cfg.replace(integrator="rk4", seed=3)]
    batch = simulate_ensemble(cfgs)
    for c, res in zip(cfgs, batch):
        alone = simulate(c)
        np.testing.assert_array_equal(res.x, alone.x)
        assert res.summary() == alone.summary()
    assert not np.array_equal(batch[0].x, batch[1].x)


@pytest.mark.parametrize("model, arr", [
    (PlatoonModel("twoway", delay=0.35, reaction_delay=0.2), Arrangement.uniform(4)),
    (PlatoonModel("front", delay=0.8), parse_arrangement("3,3,1")),
])
def test_equilibrium_start_stays_at_equilibrium_with_rk4(model, arr):
    cfg = RingConfig(model, arr, vehicles=42 if arr.size == 7 else 40, L=22.0 * (42 if arr.size == 7 else 40),
                     T=100.0, perturbation=Perturbation(0.0, 0.0), integrator="rk4")
    res = simulate(cfg)
    assert np.abs(res.headway - res.eq_headway).max() < 1e-9
    assert np.abs(res.v - res.eq_speed).max() < 1e-9
    assert res.metrics.settled and res.metrics.braking_events == 0


def test_rk4_keeps_the_paper_s_modifications():
    """The paper's unstable run (no connection, platoons of 2) with cap, braking and v >= 0:
    stop-and-go without collisions, speeds never negative, positions never going back, the
    cap respected between frames."""
    cfg = RingConfig(PlatoonModel("none"), Arrangement.uniform(2), T=600.0, save_interval=0.1, integrator="rk4")
    res = simulate(cfg)
    m = res.metrics
    assert m.finite and not m.settled and m.braking_events > 0 and m.collisions == 0
    assert m.min_speed >= 0 and np.all(np.diff(res.x, axis=0) >= 0)
    assert m.min_headway > cfg.vehicle_length
    # the mean acceleration over a frame never exceeds the cap a_m
    assert np.max(np.diff(res.v, axis=0)) / 0.1 <= cfg.a_max + 1e-9


# --------------------------------------------------------------------------------------------
# the step limit and the growth-rate shift
# --------------------------------------------------------------------------------------------
def _rk4_step_radius(c: float, k: float, dt: float) -> float:
    """Spectral radius of one RK4 step on x'' = -c x' - k x, the stages applied to the matrix."""
    A = np.array([[0.0, 1.0], [-k, -c]])
    I = np.eye(2)
    k1 = A
    k2 = A @ (I + dt / 2 * k1)
    k3 = A @ (I + dt / 2 * k2)
    k4 = A @ (I + dt * k3)
    step = I + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return float(max(abs(np.linalg.eigvals(step))))


@pytest.mark.parametrize("c", [0.05, 0.6, 5.0, 20.0, 27.0, 28.5])
@pytest.mark.parametrize("ratio", [0.01, 1.0, 5.0, 40.0, 400.0])  # k / c
def test_rk4_limit_is_the_scheme_s_own(c, ratio):
    k, dt = ratio * c, 0.1
    rho = _rk4_step_radius(c, k, dt)
    if abs(rho - 1) > 1e-9:
        assert scheme_is_stable(c, k, dt, "rk4") == (rho < 1), (c, k, rho)


@pytest.mark.parametrize("a, grows", [(27.0, False), (28.5, True)])
def test_rk4_limit_separates_decay_from_growth_in_the_simulator(a, grows):
    """The OVM ring past Euler's limit (a dt = 2): RK4 is stable up to a dt = 2.785."""
    cfg = RingConfig(PlatoonModel("ovm"), Arrangement.uniform(1), a=a, vehicles=40, L=880.0, T=50.0,
                     save_interval=None, integrator="rk4").linear()
    assert step_limit(cfg).stable is not grows
    assert not step_limit(cfg.replace(integrator="euler")).stable
    m = simulate(cfg).metrics
    assert m.finite
    assert (m.final_spread > 1e6) if grows else (m.final_spread < 0.1)


def test_rk4_shift_is_the_one_step_factor():
    """``rk4_shift`` against the factor of the stages applied to the oscillator (the mode
    theta = pi of the OVM ring) and its leading term ``-dt^4 lambda^5 / 120``."""
    c, k, dt = 0.6, 2 * 0.6 * math.pi / 3, 0.2
    lam = complex(np.roots([1.0, c, k])[0])
    assert abs(rk4_factor(lam * dt)) == pytest.approx(_rk4_step_radius(c, k, dt), rel=1e-12)
    assert rk4_shift(lam, dt).real == pytest.approx(math.log(_rk4_step_radius(c, k, dt)) / dt - lam.real, rel=1e-9)
    small = rk4_shift(lam, 0.01)
    assert small == pytest.approx(-(0.01 ** 4) * lam ** 5 / 120, rel=0.05)


def test_rk4_growth_bias_matches_the_simulated_mode_rates():
    """Without delays the shift is exact: at dt = 0.4 s (RK4's shift measurable) the decay rate
    of each mode of a linear OVM ring is the engine's root moved by ``rk4_shift`` (the modes
    that stay above what the OVF's curvature feeds them within the run: margin below 0.2 1/s)."""
    cfg = RingConfig(PlatoonModel("ovm"), Arrangement.uniform(1), vehicles=20, L=440.0, a=2.5, dt=0.4, T=80.0,
                     perturbation=Perturbation(1e-3, 1e-3), save_interval=0.4, integrator="rk4").linear()
    gb = growth_bias(cfg)
    res = simulate(cfg)
    amp = np.abs(np.fft.fft(res.headway - res.eq_headway, axis=1))
    late = res.t >= 10.0
    k = np.flatnonzero(gb.margin[: cfg.vehicles // 2] < 0.2)
    k = k[k > 0]
    assert np.allclose(gb.theta[k], 2 * np.pi * k / cfg.vehicles) and len(k) >= 4
    measured = np.array([np.polyfit(res.t[late], np.log(amp[late, kk]), 1)[0] for kk in k])
    shift = measured - gb.roots[k].real
    assert np.max(np.abs(gb.bias[k])) > 1e-4  # a shift to measure
    np.testing.assert_allclose(shift, gb.bias[k], rtol=0.03, atol=2e-6)


def test_rk4_moves_no_verdict_of_the_reaction_time_ovm():
    """The ring whose verdict the Euler scheme gets wrong up to dt = 0.021 s
    (``simulate.scheme``): with RK4 at dt = 0.1 every mode's shift is below 1e-3 of its margin,
    no warning, the simulated mode rates equal the engine's roots to 1e-5, and the run decays."""
    cfg = RingConfig(PlatoonModel("ovm", reaction_delay=0.3), Arrangement.uniform(1), vehicles=20, L=440.0,
                     a=2.25, dt=0.1, T=150.0, perturbation=Perturbation(1e-3, 1e-3), save_interval=1.0,
                     integrator="rk4").linear()
    gb = growth_bias(cfg)
    assert gb.linearly_stable and not gb.verdict_may_depend_on_dt
    assert np.max(np.abs(gb.bias) / gb.margin) < 1e-3
    assert growth_bias(cfg.replace(integrator="euler")).verdict_may_depend_on_dt
    res = simulate(cfg)
    amp = np.abs(np.fft.fft(res.headway - res.eq_headway, axis=1))
    late = res.t >= 30.0
    k = np.flatnonzero(gb.margin[: cfg.vehicles // 2] < 0.1)[1:]
    measured = np.array([np.polyfit(res.t[late], np.log(amp[late, kk]), 1)[0] for kk in k])
    np.testing.assert_allclose(measured, gb.roots[k].real, atol=1e-5)


# --------------------------------------------------------------------------------------------
# configuration and commands
# --------------------------------------------------------------------------------------------
def test_configuration_names_its_integrator():
    with pytest.raises(ValueError, match="unknown integrator 'rk5'"):
        RingConfig(integrator="rk5")  # type: ignore[arg-type]
    assert "integrator" not in RingConfig().to_dict()  # Euler runs (and their files) as before
    assert RingConfig(integrator="rk4").to_dict()["integrator"] == "rk4"


def test_ringsim_integrator_option(capsys):
    import json

    from simulate.cli import main

    assert main(["--vehicles", "20", "--L", "440", "--T", "20", "--integrator", "rk4", "--format", "json",
                 "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["parameters"]["integrator"] == "rk4"
    with pytest.raises(SystemExit) as exc:
        main(["--integrator", "rk5"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--integrator" in err[0] and "rk5" in err[0]


@pytest.mark.parametrize("argv, match", [
    (["--dt", "0.3", "--no-extrapolation"], "--dt 0.3"),
    (["--dt", "0.15"], "--dt 0.15: expected a step > 0 whose half divides"),
    (["--dt", "-0.1"], "--dt -0.1"),
])
def test_crossval_bad_step_is_one_line(argv, match, capsys):
    from simulate.crossval import main

    with pytest.raises(SystemExit) as exc:
        main(["--quick", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err
