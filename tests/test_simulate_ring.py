"""Tests of the ring-road engine against an independent NumPy reference implementation.

The reference keeps an explicit history (a dict from step number to the state of that step),
loops over steps in Python, is vectorized over vehicles, and evaluates the shared model's law
through :attr:`stability.CarFollowingModel.numeric` -- a different code path from the kernel's
ring buffer, precomputed lag table and compiled scalar law.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulate import DelayNoise, Perturbation, RingConfig, simulate, simulate_ensemble
from simulate.metrics import BRAKE_GAP, braking_episodes, headway_spread, ring_headways, settling_time
from stability import (
    Arrangement,
    CarFollowingModel,
    CosineOVF,
    PlatoonModel,
    TanhOVF,
    equilibrium,
    ovm,
    parse_arrangement,
)
from stability.symbols import a as a_sym, dv as dv_sym, h as h_sym, v as v_sym

#: A base law with a relative-speed term (full velocity difference model), to check the sign
#: and gap scaling of ``DV`` on every kind of term.
FVDM = CarFollowingModel(a_sym * (CosineOVF().expression - v_sym) + 0.4 * dv_sym, name="FVDM")
assert h_sym in FVDM.law.free_symbols


# --------------------------------------------------------------------------------------------
# the reference implementation
# --------------------------------------------------------------------------------------------
def reference_run(cfg: RingConfig, x0: np.ndarray, v0: np.ndarray):
    """Plain NumPy simulation of ``cfg`` from ``(x0, v0)``; returns x, v at every step and counts."""
    model, M, L, dt, N = cfg.model, cfg.vehicles, cfg.L, cfg.dt, cfg.steps
    laws = model.laws(cfg.arrangement)
    n = len(laws)
    vals = model.values
    tau_r = float(model.reaction_delay)
    f = model.base.numeric
    # term slots: slot k holds the k-th term of every vehicle that has one
    slots = []
    for k in range(max(len(l.terms) for l in laws)):
        rows = []
        for i in range(M):
            terms = laws[i % n].terms
            if k < len(terms):
                t = terms[k]
                tau = float(t.delay.subs(vals))
                own = tau_r + tau if model.delay_target == "headway" else tau_r
                rows.append((i, i + t.offset, t.offset, float(t.weight.subs(vals)), tau_r + tau, own))
        arr = np.array(rows, dtype=float)
        slots.append(dict(i=arr[:, 0].astype(int), j=arr[:, 1].astype(int), off=arr[:, 2],
                          w=arr[:, 3], lag_o=arr[:, 4], lag_s=arr[:, 5]))

    X: dict[int, np.ndarray] = {}
    V: dict[int, np.ndarray] = {}

    def past(g):  # explicit history, with constant-speed motion before t = 0
        if g < 0:
            return x0 + v0 * g * dt, v0
        return X[g], V[g]

    def delayed(g, lag):
        """State at t_g - lag for an array of lags (linear interpolation between steps)."""
        out_x, out_v = np.empty((len(lag), M)), np.empty((len(lag), M))
        for q, d in enumerate(lag):
            s = d / dt
            r = round(s)
            whole, frac = (r, 0.0) if abs(s - r) < 1e-9 else (math.floor(s), s - math.floor(s))
            xa, va = past(g - whole)
            if frac:
                xb, vb = past(g - whole - 1)
                xa, va = (1 - frac) * xa + frac * xb, (1 - frac) * va + frac * vb
            out_x[q], out_v[q] = xa, va
        return out_x, out_v

    X[0], V[0] = x0.copy(), v0.copy()
    braking_states = []
    for g in range(N):
        x, v = X[g], V[g]
        acc = np.zeros(M)
        xr, vr = delayed(g, [tau_r])
        for sl in slots:
            i, j, off = sl["i"], sl["j"], sl["off"]
            lo = np.unique(sl["lag_o"])
            ls = np.unique(sl["lag_s"])
            dxo, dvo = delayed(g, lo)
            dxs, dvs = delayed(g, ls)
            io = np.searchsorted(lo, sl["lag_o"])
            is_ = np.searchsorted(ls, sl["lag_s"])
            xo = dxo[io, j % M] + np.floor_divide(j, M) * L
            H = (xo - dxs[is_, i]) / off
            DV = (dvo[io, j % M] - dvs[is_, i]) / off
            acc[i] += sl["w"] * f(H, DV, vr[0, i], cfg.a)
        h = np.roll(x, -1) - x
        h[-1] += L
        if cfg.emergency_braking:
            dvp = np.maximum(v - np.roll(v, -1), 0.0)
            brake = h < dvp**2 / abs(2 * cfg.a_brake) + cfg.tau_safe * dvp + cfg.vehicle_length
        else:
            brake = np.zeros(M, bool)
        if cfg.cap_acceleration:
            acc = np.minimum(acc, cfg.a_max)
        acc = np.where(brake, cfg.a_brake, acc)
        braking_states.append(brake)
        vn = v + acc * dt
        if cfg.nonnegative_speed:
            vn = np.maximum(vn, 0.0)
        X[g + 1] = x + (v + vn) / 2 * dt
        V[g + 1] = vn
    xs = np.array([X[g] for g in range(N + 1)])
    vs = np.array([V[g] for g in range(N + 1)])
    return xs, vs, braking_episodes(np.array(braking_states), dt, BRAKE_GAP)


def initial_state(cfg: RingConfig):
    res = simulate(cfg.replace(T=cfg.dt, save_interval=None))
    return res.x[0], res.v[0]


MODELS = {
    "ovm": (PlatoonModel("ovm"), Arrangement.uniform(1)),
    "none-N5": (PlatoonModel("none"), Arrangement.uniform(5)),
    "front-N3": (PlatoonModel("front"), Arrangement.uniform(3)),
    "twoway-N4": (PlatoonModel("twoway"), Arrangement.uniform(4)),
    "twoway-N4-d0.8": (PlatoonModel("twoway", delay=0.8), Arrangement.uniform(4)),
    "twoway-N4-d0.35": (PlatoonModel("twoway", delay=0.35, delay_bwd=0.62), Arrangement.uniform(4)),
    "twoway-remote": (PlatoonModel("twoway", delay=0.5, delay_target="remote"), Arrangement.uniform(3)),
    "reaction": (PlatoonModel("front", delay=0.3, reaction_delay=0.25), Arrangement.uniform(2)),
    "mixed-twoway": (PlatoonModel("twoway", delay=0.4), parse_arrangement("6,1,1,2")),
    "segregated": (PlatoonModel("none"), parse_arrangement("6x15,1x30")),
    "connected-single-cavs": (PlatoonModel("twoway", delay=0.2), parse_arrangement("1c")),
    "tanh-ovf": (PlatoonModel("front", base=ovm(TanhOVF())), Arrangement.uniform(3)),
    "fvdm-twoway": (PlatoonModel("twoway", base=FVDM, delay=0.3, delay_bwd=0.5), parse_arrangement("4,1,3")),
    "fvdm-remote": (PlatoonModel("twoway", base=FVDM, delay=0.4, delay_target="remote",
                                 reaction_delay=0.15), Arrangement.uniform(4)),
}


# --------------------------------------------------------------------------------------------
# the engine against the reference
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(MODELS))
def test_engine_matches_numpy_reference(name):
    model, arr = MODELS[name]
    cfg = RingConfig(model, arr, T=30.0, save_interval=0.1, seed=3)
    res = simulate(cfg)
    xs, vs, (events, braking_time, braked) = reference_run(cfg, res.x[0], res.v[0])
    np.testing.assert_allclose(res.x, xs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.v, vs, rtol=0, atol=1e-9)
    assert res.metrics.braking_events == events
    assert res.metrics.braking_time == pytest.approx(braking_time, rel=1e-12)
    assert res.metrics.vehicles_braked == braked


def test_engine_matches_reference_in_the_braking_regime():
    """An unstable run with many braking events and capped accelerations, longer horizon."""
    cfg = RingConfig(PlatoonModel("none"), Arrangement.uniform(2), T=300.0, save_interval=1.0, seed=1,
                     vehicles=40, L=880.0)
    res = simulate(cfg)
    xs, vs, (events, braking_time, braked) = reference_run(cfg, res.x[0], res.v[0])
    assert events > 10 and braking_time > events * cfg.dt  # episodes of several braking steps
    np.testing.assert_allclose(res.x, xs[::10], rtol=0, atol=1e-7)
    assert res.metrics.braking_events == events
    assert res.metrics.braking_time == pytest.approx(braking_time, rel=1e-12)
    assert res.metrics.vehicles_braked == braked
    # stopped vehicle-time over the steps advanced (0 .. N-1), from the reference's speeds
    assert res.metrics.stopped_fraction == pytest.approx(float(np.mean(vs[:-1] < 1.0)), abs=1e-15)


def test_linear_switches_match_reference():
    model, arr = MODELS["twoway-N4-d0.35"]
    cfg = RingConfig(model, arr, T=20.0, save_interval=0.1, seed=5).linear()
    res = simulate(cfg)
    xs, vs, _ = reference_run(cfg, res.x[0], res.v[0])
    np.testing.assert_allclose(res.x, xs, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["none-N5", "twoway-N4-d0.35", "twoway-remote", "mixed-twoway"])
def test_python_backend_equals_numba_backend(name):
    model, arr = MODELS[name]
    cfg = RingConfig(model, arr, T=2.0, save_interval=0.1, seed=2, vehicles=60, L=1320.0)
    a = simulate(cfg, backend="numba")
    b = simulate(cfg, backend="python")
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.v, b.v, rtol=0, atol=1e-12)
    assert a.summary() == b.summary()


# --------------------------------------------------------------------------------------------
# delays
# --------------------------------------------------------------------------------------------
def test_whole_step_delay_equals_explicit_history_buffer():
    """A delay of exactly 8 steps reads the stored state 8 steps back, no interpolation."""
    cfg = RingConfig(PlatoonModel("twoway", delay=0.8, delay_bwd=0.3), Arrangement.uniform(4),
                     T=40.0, save_interval=0.1, seed=11)
    res = simulate(cfg)
    xs, vs, _ = reference_run(cfg, res.x[0], res.v[0])
    np.testing.assert_array_equal(res.x.shape, xs.shape)
    assert np.max(np.abs(res.x - xs)) < 1e-10


def test_fractional_delay_converges_as_dt_shrinks():
    """Linear regime, mode-1 start: positions at common times converge at first order."""
    model = PlatoonModel("twoway", delay=0.35, delay_bwd=0.35)
    base = RingConfig(model, Arrangement.uniform(4), T=20.0, perturbation=Perturbation(1.0, 0.0, mode=1),
                      vehicles=40, L=880.0).linear()
    dts = [0.1, 0.05, 0.025, 0.0125, 0.00625]
    runs = {dt: simulate(base.replace(dt=dt, save_interval=0.1)) for dt in dts}
    ref = runs[dts[-1]].x
    err = [np.max(np.abs(runs[dt].x - ref)) for dt in dts[:-1]]
    assert err[0] > 0
    ratios = [err[k] / err[k + 1] for k in range(len(err) - 1)]
    # first order scheme with a Richardson reference: ratios 3, 2.33, 2.14 -> about 2
    assert all(r > 1.7 for r in ratios), ratios
    # the interpolated delay lies between the two whole-step delays around it
    lo = simulate(base.replace(model=PlatoonModel("twoway", delay=0.3), save_interval=0.1))
    hi = simulate(base.replace(model=PlatoonModel("twoway", delay=0.4), save_interval=0.1))
    mid = runs[0.1]
    d_lo = np.abs(mid.x - lo.x).max()
    d_hi = np.abs(mid.x - hi.x).max()
    assert 0 < d_lo < np.abs(hi.x - lo.x).max() and 0 < d_hi < np.abs(hi.x - lo.x).max()


def test_zero_noise_equals_constant_delay_and_noise_is_seeded():
    model = PlatoonModel("twoway", delay=0.6)
    cfg = RingConfig(model, Arrangement.uniform(4), T=50.0, seed=4)
    const = simulate(cfg)
    zero = simulate(cfg.replace(delay_noise=DelayNoise("uniform", 0.0)))
    np.testing.assert_array_equal(const.x, zero.x)
    noisy = cfg.replace(delay_noise=DelayNoise("uniform", 0.2))
    a, b = simulate(noisy), simulate(noisy)
    np.testing.assert_array_equal(a.x, b.x)
    assert np.abs(a.x - const.x).max() > 1e-6
    c = simulate(noisy.replace(seed=5))
    assert np.abs(c.x - a.x).max() > 1e-6


def test_noise_draws_are_bounded_and_held():
    rng = np.random.default_rng(0)
    u = DelayNoise("uniform", 0.3).sample(rng, 10000)
    assert u.min() >= 0 and u.max() <= 0.3 and abs(u.mean() - 0.15) < 0.01
    e = DelayNoise("exponential", 0.1).sample(rng, 10000)
    assert e.min() >= 0 and e.max() <= 1.0 and abs(e.mean() - 0.1) < 0.01
    cfg = RingConfig(PlatoonModel("twoway", delay=0.6), Arrangement.uniform(4), T=20.0, seed=1)
    # a draw held for the whole run is a fixed random delay per link: same as a long hold
    once = simulate(cfg.replace(delay_noise=DelayNoise("uniform", 0.2, hold=math.inf)))
    long = simulate(cfg.replace(delay_noise=DelayNoise("uniform", 0.2, hold=1000.0)))
    np.testing.assert_array_equal(once.x, long.x)
    every = simulate(cfg.replace(delay_noise=DelayNoise("uniform", 0.2, hold=0.0)))
    assert np.abs(every.x - once.x).max() > 1e-6


# --------------------------------------------------------------------------------------------
# determinism, ensembles, equilibrium
# --------------------------------------------------------------------------------------------
def test_same_seed_gives_identical_results():
    cfg = RingConfig(PlatoonModel("front"), Arrangement.uniform(3), T=60.0, seed=7)
    a, b = simulate(cfg), simulate(cfg)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.v, b.v)
    assert a.summary() == b.summary()
    c = simulate(cfg.replace(seed=8))
    assert not np.array_equal(a.x[0], c.x[0])


def test_unseeded_run_records_its_seed():
    a = simulate(RingConfig(T=5.0, seed=None))
    b = simulate(RingConfig(T=5.0, seed=a.seed))
    np.testing.assert_array_equal(a.x, b.x)


def test_ensemble_equals_separate_runs():
    cfgs = [RingConfig(m, arr, T=100.0, seed=s, save_interval=1.0)
            for s, (m, arr) in enumerate(MODELS.values())]
    cfgs.append(RingConfig(PlatoonModel("twoway", delay=1.0), Arrangement.uniform(4), T=100.0, seed=9,
                           delay_noise=DelayNoise("exponential", 0.1)))
    cfgs.append(cfgs[0].replace(a=0.9, L=2400.0, emergency_braking=False))
    batch = simulate_ensemble(cfgs)
    for cfg, res in zip(cfgs, batch):
        alone = simulate(cfg)
        np.testing.assert_array_equal(res.x, alone.x)
        np.testing.assert_array_equal(res.v, alone.v)
        assert res.summary() == alone.summary()


@pytest.mark.parametrize("name", list(MODELS))
def test_equilibrium_start_stays_at_equilibrium(name):
    model, arr = MODELS[name]
    cfg = RingConfig(model, arr, T=100.0, perturbation=Perturbation(0.0, 0.0))
    res = simulate(cfg)
    eq = equilibrium(model, arr, cfg.headway, cfg.a)
    dev = res.headway - np.tile(eq.headways, cfg.cells)
    assert np.abs(dev).max() < 1e-9
    assert np.abs(res.v - eq.speed).max() < 1e-9
    assert res.metrics.settled and res.metrics.settling_time == 0.0
    assert res.metrics.braking_events == 0


# --------------------------------------------------------------------------------------------
# metrics and robustness
# --------------------------------------------------------------------------------------------
def test_metrics_agree_with_stored_frames():
    cfg = RingConfig(PlatoonModel("front"), Arrangement.uniform(4), T=1000.0, save_interval=0.1, seed=2)
    res = simulate(cfg)
    spread = headway_spread(res.headway, res.eq_headway)
    ts = settling_time(res.t, spread, cfg.settle_tol)
    assert res.metrics.settled and ts == pytest.approx(res.metrics.settling_time, abs=1e-9)
    assert res.metrics.min_speed == res.v.min() and res.metrics.max_speed == res.v.max()
    assert res.metrics.min_headway == res.headway.min()
    assert res.metrics.final_headway_std == pytest.approx(np.std(res.headway[-1]), abs=1e-12)
    np.testing.assert_allclose(ring_headways(res.final_x, cfg.L), res.headway[-1])
    assert np.all(np.diff(res.x, axis=0) >= 0)


def test_collisions_are_counted_not_fatal():
    """Linear dynamics without braking on an unstable ring: vehicles overlap and pass through."""
    cfg = RingConfig(PlatoonModel("ovm"), Arrangement.uniform(1), T=400.0, seed=1, vehicles=40,
                     L=880.0).linear()
    res = simulate(cfg)
    assert res.metrics.collisions > 0
    assert res.metrics.min_headway < cfg.vehicle_length
    assert res.metrics.finite and not res.metrics.settled


def test_paper_scenarios_run_without_nan_or_collision():
    from simulate import paper_scenarios

    scen = paper_scenarios()
    runs = simulate_ensemble([s.config(save_interval=10.0) for s in scen.values()])
    for name, res in zip(scen, runs):
        m = res.metrics
        assert m.finite and np.all(np.isfinite(res.x)), name
        assert m.collisions == 0 and m.min_headway > res.config.vehicle_length, name
        assert np.all(np.diff(res.x, axis=0) >= 0), name
        assert m.min_speed >= 0, name


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(vehicles=100, arrangement=parse_arrangement("6,1,1")), "does not divide"),
        (dict(L=500.0), "ring too short"),
        (dict(dt=0.0), "dt > 0"),
        (dict(dt=-0.1), "dt > 0"),
        (dict(T=0.0), "T > 0"),
        (dict(T=10.05), "whole number of steps"),
        (dict(model=PlatoonModel("twoway", delay=20.0), T=10.0), "longer than the run"),
        (dict(save_interval=0.15), "multiple of dt"),
        (dict(a_brake=3.0), "a_brake < 0"),
        (dict(perturbation=Perturbation(mode=120)), "mode"),
    ],
)
def test_bad_configurations_raise(changes, match):
    with pytest.raises(ValueError, match=match):
        RingConfig(**changes)


def test_negative_delay_is_rejected_by_the_model():
    with pytest.raises(ValueError, match=">= 0"):
        PlatoonModel("twoway", delay=-0.1)


# --------------------------------------------------------------------------------------------
# property: any arrangement, any connection
# --------------------------------------------------------------------------------------------
from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=25, deadline=None)
@given(
    sizes=st.lists(st.integers(1, 6), min_size=1, max_size=5),
    connection=st.sampled_from(["ovm", "none", "front", "twoway"]),
    delay=st.sampled_from([0.0, 0.3, 0.45]),
    target=st.sampled_from(["headway", "remote"]),
    cells=st.integers(1, 4),
)
def test_any_arrangement_matches_reference_and_keeps_equilibrium(sizes, connection, delay, target, cells):
    arr = parse_arrangement(",".join(map(str, sizes)))
    M = arr.size * cells
    if M < 2:
        cells, M = 2, 2 * arr.size
    model = PlatoonModel(connection, delay=delay, delay_target=target)
    cfg = RingConfig(model, arr, vehicles=M, L=22.0 * M, T=5.0, save_interval=0.1, seed=1)
    res = simulate(cfg)
    xs, vs, _ = reference_run(cfg, res.x[0], res.v[0])
    np.testing.assert_allclose(res.x, xs, rtol=0, atol=1e-9)
    still = simulate(cfg.replace(perturbation=Perturbation(0.0, 0.0)))
    assert np.abs(still.headway - still.eq_headway).max() < 1e-9
