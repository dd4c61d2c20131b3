"""The observables ring-road studies report, measured on simulated runs: braking episodes across
time steps, the wave speed against an independent estimate and against the stability engine.

Synthetic fields with known answers are in ``tests/test_simulate_metrics.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from simulate import Perturbation, simulate, simulate_ensemble
from simulate.metrics import braking_episodes, ring_headways, wave_speed
from simulate.scenarios import paper_scenarios
from stability import LinearRing, mode_roots

DTS = (0.1, 0.05, 0.02)
SCENARIOS = paper_scenarios()


def _braking_state(result) -> np.ndarray:
    """The braking rule re-evaluated on frames stored at every step (steps 0 .. N-1)."""
    cfg = result.config
    h = ring_headways(result.x, cfg.L)
    dv = np.maximum(result.v - np.roll(result.v, -1, axis=1), 0.0)
    h_m = dv ** 2 / (2 * abs(cfg.a_brake)) + cfg.tau_safe * dv + cfg.vehicle_length
    return (h < h_m)[:-1]


def test_chattering_onsets_depend_on_dt_but_episodes_do_not():
    """evenly-N6-k2: vehicles brake at the start, release and brake again a few steps later;
    the onsets of the braking state (the old count) grow as dt shrinks, the episodes do not."""
    onsets, episodes = [], []
    for dt in DTS:
        res = simulate(SCENARIOS["evenly-N6-k2"].config(T=10.0, dt=dt, save_interval=dt))
        b = _braking_state(res)
        onsets.append(int(b[0].sum() + (b[1:] & ~b[:-1]).sum()))
        episodes.append(res.metrics.braking_events)
        assert res.metrics.braking_events == braking_episodes(b, dt)[0]  # the kernel's count
    assert len(set(onsets)) == 3 and onsets == sorted(onsets)  # more onsets at smaller dt
    assert len(set(episodes)) == 1 and episodes[0] > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["evenly-N6-k3", "evenly-N6-k2", "twoway-N4-td0.8"])
def test_braking_events_within_one_percent_across_dt(name):
    """The paper's runs (T = 4000 s, seed 0) at dt = 0.1, 0.05, 0.02 s. Where the motion itself
    depends on dt, so does the count: see the next test and docs/simulator-notes.md."""
    runs = simulate_ensemble([SCENARIOS[name].config(dt=dt, save_interval=None) for dt in DTS])
    events = np.array([r.metrics.braking_events for r in runs])
    assert events.min() > 0
    assert (events.max() - events.min()) / events.mean() < 0.01, events
    # the same vehicles brake at every dt
    assert max(r.metrics.vehicles_braked for r in runs) - min(r.metrics.vehicles_braked for r in runs) <= 1


@pytest.mark.slow
@pytest.mark.parametrize("name", ["none-N2", "none-N3", "twoway-N4-td1.6"])
def test_braking_episodes_are_jam_encounters_at_every_dt(name):
    """In a developed stop-and-go state every vehicle brakes once per jam it drives into: the
    episodes of the last 200 s equal vehicles x jams x (vbar - c) / L x 200 s, with the jams,
    the mean speed and the wave speed measured independently of the braking rule. This holds
    at each dt, while the whole-run counts differ by a few per cent between time steps because
    the motion does (the first-order scheme): the wave speed and the time to form the jams
    change with dt."""
    cfgs = [SCENARIOS[name].config(T=T, dt=dt, save_interval=None) for dt in DTS for T in (3800.0, 4000.0)]
    runs = simulate_ensemble(cfgs)
    for k, dt in enumerate(DTS):
        before, end = runs[2 * k].metrics, runs[2 * k + 1].metrics
        cfg = cfgs[2 * k + 1]
        assert end.vehicles_braked == cfg.vehicles and end.jams >= 2
        episodes = end.braking_events - before.braking_events
        c = end.wave_speed_kmh / 3.6
        encounters = cfg.vehicles * end.jams * (end.mean_speed - c) / cfg.L * (cfg.T - end.window_start)
        assert episodes == pytest.approx(encounters, rel=0.01), (dt, episodes, encounters)


def _xcorr_lag(lead: np.ndarray, follow: np.ndarray, dt: float, lo: float, hi: float) -> float:
    """The lag (s) at which ``follow`` best repeats ``lead`` (cross-correlation peak, parabolic
    refinement), searched in ``[lo, hi]``."""
    a, b = lead - lead.mean(), follow - follow.mean()
    n = len(a)
    ks = np.arange(int(np.floor(lo / dt)), int(np.ceil(hi / dt)) + 1)
    r = np.array([np.dot(a[max(0, -k):n - max(0, k)], b[max(0, k):n - max(0, -k)]) for k in ks])
    i = int(np.argmax(r))
    shift = 0.5 * (r[i - 1] - r[i + 1]) / (r[i - 1] - 2 * r[i] + r[i + 1]) if 0 < i < len(r) - 1 else 0.0
    return float((ks[i] + shift) * dt)


def _group_and_phase_velocity(cfg, waves: int) -> tuple[float, float, float]:
    """From the engine: the group velocity ``V - n h d omega/d theta`` (km/h) at the fastest-
    growing mode of the continuum, the phase velocity ``V - n h omega/theta`` there and at
    ``theta = 2 pi waves / cells`` (a mode ``exp(i theta j + lambda t)`` of cell ``j`` moves
    back through the cells at ``omega / theta`` cells per second)."""
    from scipy.optimize import minimize_scalar

    ring = LinearRing(cfg.model, cfg.arrangement)
    h, a, V, n = cfg.headway, cfg.a, 10.0, cfg.arrangement.size

    def lam(theta: float) -> complex:
        return mode_roots(ring, theta, h, a, count=1).rightmost

    best = minimize_scalar(lambda th: -lam(th).real, bounds=(0.05, np.pi), method="bounded",
                           options={"xatol": 1e-6})
    th, d = float(best.x), 1e-3
    slope = (lam(th + d).imag - lam(th - d).imag) / (2 * d)
    group = 3.6 * (V - n * h * slope)
    phase_fastest = 3.6 * (V - n * h * lam(th).imag / th)
    th_k = 2 * np.pi * waves / cfg.cells
    phase_k = 3.6 * (V - n * h * lam(th_k).imag / th_k)
    return group, phase_fastest, phase_k


def test_wave_speed_of_twoway_td16_against_cross_correlation_and_the_engine():
    """twoway-N4-td1.6 (the paper's run, dt = 0.1 s): the wave speed of the summary (Fourier
    phase of the dominant mode, samples every 1 s) against the lag of each vehicle's speed
    behind the same vehicle of the platoon ahead (cross-correlation of series stored every
    0.1 s), and against the stability engine. The developed waves move at about the linear
    phase velocity of their own wavenumber (10 jams); the group velocity of the unstable band
    (the speed of a linear packet's envelope) is a different, much smaller number: a periodic
    wave train that fills the ring has no envelope to carry."""
    cfg = SCENARIOS["twoway-N4-td1.6"].config(save_interval=0.1)
    res = simulate(cfg)
    m = res.metrics
    assert m.jams == 10 and m.window_start == 3800.0
    # independent estimate: lag between vehicles i and i + n (the same place in the next platoon)
    tail = res.t >= m.window_start - 1e-9
    v, n, M = res.v[tail], cfg.arrangement.size, cfg.vehicles
    lags = [_xcorr_lag(v[:, (i + n) % M], v[:, i], 0.1, 0.0, 10.0) for i in range(M)]
    xcorr = 3.6 * (v.mean() - n * cfg.L / M / np.mean(lags))
    assert m.wave_speed_kmh == pytest.approx(xcorr, rel=0.02)
    assert m.wave_speed_kmh == pytest.approx(wave_speed(v, 0.1, cfg.L, cfg.cells), rel=1e-3)
    group, phase_fastest, phase_k = _group_and_phase_velocity(cfg, m.jams)
    assert m.wave_speed_kmh < 0 and group < 0
    assert m.wave_speed_kmh == pytest.approx(phase_k, rel=0.1)   # about the phase velocity ...
    assert abs(m.wave_speed_kmh - group) > 5 * abs(group)        # ... far from the group velocity


@pytest.mark.parametrize("k", [10, 12])
def test_linear_wave_speed_is_the_engines_phase_velocity(k):
    """A linear run started in Fourier mode k: its speeds travel at the phase velocity
    ``V - n h omega / theta`` of that mode's rightmost root (the scheme shifts omega by O(dt))."""
    cfg = SCENARIOS["twoway-N4-td1.6"].config(T=200.0, perturbation=Perturbation(1e-6, 1e-6, mode=k),
                                              save_interval=1.0).linear()
    res = simulate(cfg)
    theta = 2 * np.pi * k / cfg.cells
    lam = mode_roots(LinearRing(cfg.model, cfg.arrangement), theta, cfg.headway, cfg.a).rightmost
    phase = 3.6 * (res.eq_speed - cfg.arrangement.size * cfg.headway * lam.imag / theta)
    measured = wave_speed(res.v[100:], 1.0, cfg.L, cfg.cells, min_std=0.0)
    assert measured == pytest.approx(phase, rel=5e-3)
