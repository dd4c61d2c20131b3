"""Stop-and-go branches (``simulate.branches``, ``platoon-branches``): hysteresis at a subcritical
Hopf bifurcation, a continuous onset at a supercritical one, the linear boundary against the
closed form and the engine's map, the carried-over states, and the command's contract.

The rings are small (10 vehicles) so that a sweep takes seconds: the OVM at the OVF's inflection
point without delay (supercritical: ``sign l1 = sign(V' V''' - V''^2) < 0``, Gasser et al. 2004)
and the OVM with a reaction time of 0.3 s at ``h = 18`` m, whose boundary ``a_c = 1.9087`` is
subcritical (Orosz & Stepan 2006: subcritical over most of the range).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from simulate import Perturbation, RingConfig, simulate
from simulate.branches import (
    BRANCH_PARAMETERS,
    branch_values,
    carry_state,
    linear_boundaries,
    main,
    stop_and_go_branches,
    wave_measures,
    with_parameter,
)
from stability import Arrangement, PlatoonModel, stability_map

#: The supercritical ring: 10 OVM cars at h = 22 m, a_c = 2 V'(22) cos^2(pi / 10).
SUPER = RingConfig(PlatoonModel("ovm"), Arrangement.uniform(1), vehicles=10, L=220.0, a=1.86)
A_SUPER = 2 * (math.pi / 3) * math.cos(math.pi / 10) ** 2
#: The subcritical ring: reaction time 0.3 s, h = 18 m.
SUB = RingConfig(PlatoonModel("ovm", reaction_delay=0.3), Arrangement.uniform(1), vehicles=10, L=180.0, a=1.85)


@pytest.fixture(scope="module")
def sub_branches():
    return stop_and_go_branches(SUB, "a", [1.85, 1.95, 2.05], step_time=600.0, window=100.0, drift_tol=0.005)


@pytest.fixture(scope="module")
def super_branches():
    # near a_c the wave relaxes at about 2e-3 1/s and the down sweep grows from the kick at
    # 1e-3 1/s: a long window, a tight drift tolerance, up to 12000 s at a value
    return stop_and_go_branches(SUPER, "a", [1.86, 1.87, 1.88, 1.90, 1.92], step_time=600.0, window=300.0,
                                drift_tol=0.002, max_time=12000.0)


# --------------------------------------------------------------------------------------------
# the two kinds of Hopf bifurcation
# --------------------------------------------------------------------------------------------
def test_subcritical_boundary_shows_hysteresis(sub_branches):
    """Up the sweep the wave outlives the linear boundary; down the sweep the uniform flow stays
    until it: at a = 1.95 (linearly stable) the sweeps end on different attractors."""
    res = sub_branches
    (b,) = res.boundaries
    assert b.value == pytest.approx(1.9087312, abs=1e-6) and b.unstable_side == "below"
    up = {p.value: p for p in res.up}
    down = {p.value: p for p in res.down}
    assert up[1.95].wave and not down[1.95].wave and up[1.95].converged and down[1.95].converged
    assert up[1.95].speed_amplitude > 2.5 and down[1.95].speed_amplitude < 1e-2
    assert res.bistable.tolist() == [1.95] and res.bistable_range == (1.95, 1.95)
    # both ends agree: a wave where the uniform flow is unstable, nothing far on the stable side
    assert up[1.85].wave and down[1.85].wave
    assert up[1.85].speed_amplitude == pytest.approx(down[1.85].speed_amplitude, rel=0.01)
    assert not up[2.05].wave and not down[2.05].wave
    assert all(p.finite and p.collisions == 0 for p in res.up + res.down)


def test_subcritical_bistability_directly():
    """The same ring at a = 1.95, from the steady state displaced along mode 1: 1 m decays, 4 m
    ends in stop-and-go (the issue's check of a subcritical boundary; the threshold, the
    unstable wave, lies between 2 and 4 m)."""
    cfg = with_parameter(SUB, "a", 1.95).replace(T=1200.0, save_interval=0.5, integrator="rk4")
    small = simulate(cfg.replace(perturbation=Perturbation(1.0, 0.0, mode=1)))
    large = simulate(cfg.replace(perturbation=Perturbation(4.0, 0.0, mode=1)))
    assert small.metrics.settled
    assert wave_measures(large, 100.0)["speed_amplitude"] > 2.5


def test_subcritical_agrees_with_the_hopf_coefficient(sub_branches):
    """The engine's first Lyapunov coefficient at the boundary is positive, and the unstable
    small wave it predicts lies on the stable side (above a_c), where the sweeps differ."""
    pytest.importorskip("stability.hopf")
    (b,) = sub_branches.boundaries
    assert b.hopf is not None and b.hopf.criticality == "sub" and b.hopf.first_lyapunov > 0
    assert b.hopf.cycle_side > 0 and sub_branches.bistable.min() > b.value


def test_supercritical_amplitude_vanishes_continuously(super_branches):
    """Both sweeps agree (no bistable value); the amplitude falls towards a_c and is gone past it."""
    res = super_branches
    (b,) = res.boundaries
    assert b.value == pytest.approx(A_SUPER, rel=1e-9)  # the OVM ring's closed form
    assert res.bistable.size == 0
    up = sorted(res.up, key=lambda p: p.value)
    down = {p.value: p for p in res.down}
    amp = [p.speed_amplitude for p in up]
    assert amp[0] > amp[1] > amp[2] > 1.0  # 1.86, 1.87, 1.88 below a_c = 1.8944
    for p in up[:3]:
        assert p.converged and down[p.value].converged
        assert p.speed_amplitude == pytest.approx(down[p.value].speed_amplitude, rel=0.01)
    assert not any(p.wave for p in up[3:]) and not any(down[p.value].wave for p in up[3:])


def test_supercritical_amplitude_follows_the_hopf_prediction(super_branches):
    """Near a_c the simulated speed amplitude is the normal form's ``K sqrt(a_c - a)``
    (measured 2.99 and 2.32 m/s against 3.05 and 2.35 at a = 1.87, 1.88)."""
    pytest.importorskip("stability.hopf")
    (b,) = super_branches.boundaries
    assert b.hopf is not None and b.hopf.criticality == "super" and b.hopf.cycle_side < 0
    for p in super_branches.up:
        if p.value in (1.87, 1.88):
            assert p.speed_amplitude == pytest.approx(float(b.predicted_amplitude(p.value)), rel=0.04)
    assert np.isnan(b.predicted_amplitude(1.90))  # no small wave on the stable side


# --------------------------------------------------------------------------------------------
# the linear analysis
# --------------------------------------------------------------------------------------------
def test_boundaries_agree_with_the_engine_s_map():
    """Brent on the rightmost root against ``stability_map`` (the neutral-curve solver) of the
    same finite ring: both ends of the stable interval of the reaction-time ring."""
    found = linear_boundaries(SUB, "a", np.linspace(1.5, 3.5, 11), hopf=False)
    ends = stability_map(SUB.model, SUB.arrangement, headways=[18.0], ring_vehicles=10,
                         a_max=4.0).curves[0].points[0].stable_a.to_array().ravel()
    assert [b.unstable_side for b in found] == ["below", "above"]
    np.testing.assert_allclose([b.value for b in found], ends, rtol=1e-8)


@pytest.mark.parametrize("parameter, cfg, vals, side", [
    ("reaction_delay", SUB.replace(a=2.5), [0.3, 0.5, 0.7], "above"),
    ("delay", RingConfig(PlatoonModel("twoway", delay=0.0), Arrangement.uniform(4), vehicles=8, L=176.0, a=0.6),
     [0.5, 1.5, 2.5], "above"),
])
def test_boundary_in_a_delay(parameter, cfg, vals, side):
    """Ramping a delay: the boundary is where the engine's rightmost root is on the axis (its
    residual), between grid values of opposite growth."""
    from simulate.branches import _growth

    (b,) = linear_boundaries(cfg, parameter, vals, hopf=False)
    assert vals[0] < b.value < vals[-1] and b.unstable_side == side
    assert abs(_growth(with_parameter(cfg, parameter, b.value)).growth_rate) < 1e-9


# --------------------------------------------------------------------------------------------
# parameters and carried-over states
# --------------------------------------------------------------------------------------------
def test_with_parameter_sets_each_parameter():
    cfg = RingConfig(PlatoonModel("twoway", delay=0.3, delay_bwd=0.5), Arrangement.uniform(4), vehicles=40, L=880.0)
    assert with_parameter(cfg, "a", 0.9).a == 0.9
    assert with_parameter(cfg, "h", 25.0).L == 1000.0
    m = with_parameter(cfg, "delay", 0.7).model
    assert (m.tau_f, m.tau_b) == (0.7, 0.5)
    m = with_parameter(cfg.replace(model=PlatoonModel("twoway", delay=0.3)), "delay", 0.7).model
    assert (m.tau_f, m.tau_b) == (0.7, 0.3)  # an unset backward delay keeps the old value
    assert with_parameter(cfg, "delay_bwd", 0.9).model.tau_b == 0.9
    assert with_parameter(cfg, "p", 0.6).model.p == 0.6
    assert with_parameter(cfg, "reaction_delay", 0.2).model.reaction_delay == 0.2
    assert set(BRANCH_PARAMETERS) == {"a", "h", "delay", "delay_bwd", "p", "reaction_delay"}


@pytest.mark.parametrize("name, model, match", [
    ("v_f", PlatoonModel("ovm"), "unknown parameter 'v_f'"),
    ("delay", PlatoonModel("none"), "no communication delays"),
    ("p", PlatoonModel("front"), "smoothing factor"),
    ("delay_bwd", PlatoonModel("front"), "platoon behind"),
])
def test_with_parameter_refuses(name, model, match):
    with pytest.raises(ValueError, match=match):
        with_parameter(RingConfig(model), name, 0.5)


def test_branch_values():
    np.testing.assert_allclose(branch_values(1.8, 2.0, 0.05), [1.8, 1.85, 1.9, 1.95, 2.0])
    assert branch_values(1.0, 1.0, 0.1).tolist() == [1.0]
    for args, match in (((1.0, 2.0, 0.0), "step"), ((1.0, 2.0, -1.0), "step"), ((2.0, 1.0, 0.1), "empty range")):
        with pytest.raises(ValueError, match=match):
            branch_values(*args)


def test_carry_state_keeps_the_deviations():
    """A developed wave carried to a longer headway: every headway moves by the change of h,
    every speed by the change of the steady speed, and the ring closes."""
    run = simulate(SUB.replace(T=300.0, save_interval=10.0))
    new = with_parameter(SUB, "h", 20.0)
    x, v = carry_state(run, new)
    from simulate.metrics import ring_headways

    h_old = ring_headways(run.final_x, SUB.L)
    h_new = ring_headways(x, new.L)
    np.testing.assert_allclose(h_new - h_old, 2.0, atol=1e-9)
    from stability import equilibrium

    dV = equilibrium(new.model, new.arrangement, 20.0, new.a).speed - run.eq_speed
    np.testing.assert_allclose(v - run.final_v, dV, atol=1e-12)
    # a kick: bounded, and the headways still make up the ring
    xk, vk = carry_state(run, SUB, kick=0.01, rng=np.random.default_rng(1))
    assert ring_headways(xk, SUB.L).sum() == pytest.approx(SUB.L)
    assert 0 < np.max(np.abs(vk - run.final_v)) <= 0.01


def test_carry_state_never_overlaps():
    """A deep jam carried to a short headway: the deviations shrink until no headway is below
    1.01 vehicle lengths."""
    cfg = RingConfig(PlatoonModel("ovm"), Arrangement.uniform(1), vehicles=10, L=200.0, a=1.0, T=400.0)
    run = simulate(cfg)
    x, _ = carry_state(run, with_parameter(cfg, "h", 7.0))
    from simulate.metrics import ring_headways

    assert ring_headways(x, 70.0).min() >= 1.01 * cfg.vehicle_length - 1e-9


def test_start_state_is_checked():
    with pytest.raises(ValueError, match="10 positions"):
        simulate(SUB.replace(T=1.0), start=(np.zeros(3), np.zeros(3)))
    with pytest.raises(ValueError, match="overlapping"):
        simulate(SUB.replace(T=1.0), start=(np.arange(10) * 2.0, np.zeros(10)))
    run = simulate(SUB.replace(T=50.0))
    again = simulate(SUB.replace(T=50.0), start=(run.x[0], run.v[0]))
    np.testing.assert_array_equal(again.x, run.x)  # the configuration's own start, given explicitly


# --------------------------------------------------------------------------------------------
# the command
# --------------------------------------------------------------------------------------------
SMALL = ["--model", "ovm", "--vehicles", "10", "--h", "22", "--step-time", "100", "--window", "20"]


@pytest.mark.parametrize("argv, match", [
    (["--ramp", "v_f", "--from", "1", "--to", "2", "--step", "0.5"], "--ramp 'v_f': unknown parameter"),
    (["--ramp", "a", "--from", "2", "--to", "1", "--step", "0.5"], "empty range"),
    (["--ramp", "a", "--from", "1", "--to", "2", "--step", "0"], "--step 0: expected a step > 0"),
    (["--ramp", "a", "--from", "1", "--to", "2", "--step", "-0.5"], "--step -0.5: expected a step > 0"),
    (["--ramp", "delay", "--from", "0", "--to", "1", "--step", "0.5"], "no communication delays"),
    (["--ramp", "a", "--from", "0", "--to", "1", "--step", "0.5"], "--ramp a at 0: require a > 0"),
    (["--ramp", "a", "--from", "1", "--to", "2", "--step", "0.5", "--window", "200"], "--window 200"),
    (["--ramp", "a", "--from", "1", "--to", "2", "--step", "0.5", "--plot", "out.txt"], "out.txt"),
    (["--ramp", "a", "--from", "1", "--to", "2", "--step", "0.5", "--no-cap", "--acc-max", "2"], "--acc-max"),
])
def test_bad_input_is_one_line(argv, match, capsys):
    assert main([*SMALL, *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("platoon-branches: error:") and match in err[0], err


def test_json_and_figure(tmp_path, capsys):
    """``--format json`` prints the branch data; ``--plot`` writes the figure; the switches reach
    the runs (``--linear``: cap, braking and the speed clip off)."""
    fig = tmp_path / "branches.png"
    argv = ["--ramp", "a", "--from", "1.80", "--to", "1.98", "--step", "0.09", *SMALL, "--format", "json",
            "--plot", str(fig), "--linear", "--no-hopf", "--quiet"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    out = json.loads(captured.out)
    assert out["parameter"] == "a" and out["values"] == pytest.approx([1.80, 1.89, 1.98])
    assert [p["value"] for p in out["down"]] == pytest.approx([1.98, 1.89, 1.80])
    keys = {"headway_spread", "speed_min", "speed_max", "wave", "converged"}
    assert len(out["up"]) == 3 and keys <= set(out["up"][0])
    (b,) = out["linear"]["boundaries"]
    assert b["value"] == pytest.approx(A_SUPER, rel=1e-9) and b["hopf"] is None
    assert out["parameters"]["cap_acceleration"] is False and out["parameters"]["emergency_braking"] is False
    assert out["parameters"]["integrator"] == "rk4" and out["run"]["step_time"] == 100.0
    assert set(out["bistable"]) == {"values", "range", "unresolved"}
    assert fig.stat().st_size > 10_000 and not list(tmp_path.glob("*.tmp"))


def test_text_output_and_progress_line(capsys):
    assert main(["--ramp", "h", "--from", "20", "--to", "24", "--step", "2", *SMALL[:-4], "--a", "1.0",
                 "--step-time", "60", "--window", "20", "--no-hopf"]) == 0
    captured = capsys.readouterr()
    assert "linear boundary" in captured.out or "no linear boundary" in captured.out
    assert captured.err.strip().splitlines()[-1].startswith("platoon-branches: 3 values up and down")


def test_plot_branches_draws_both_sweeps(sub_branches):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from simulate.branches import plot_branches

    fig = plot_branches(sub_branches)
    try:
        ax1, ax2 = fig.axes[:2]
        labels = [ln.get_label() for ln in ax1.get_lines()]
        assert "up sweep" in labels and "down sweep" in labels
        assert len(ax2.get_lines()) >= 4  # max and min speed of both sweeps
    finally:
        plt.close(fig)
