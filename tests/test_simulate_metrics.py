"""Metric functions on stored trajectories (hand-made inputs)."""

from __future__ import annotations

import numpy as np
import pytest

from simulate.metrics import (
    BRAKE_GAP,
    Summary,
    braking_episodes,
    count_jams,
    headway_spread,
    last_window,
    mean_flow,
    ring_headways,
    settling_time,
    speed_envelope,
    stopped_fraction,
    wave_speed,
)


def test_ring_headways_wrap_around():
    x = np.array([[0.0, 10.0, 30.0], [1.0, 12.0, 35.0]])
    np.testing.assert_allclose(ring_headways(x, 50.0), [[10, 20, 20], [11, 23, 16]])


def test_spread_and_settling_time():
    h = np.array([[20.0, 24.0], [21.9, 22.1], [22.0, 22.05], [22.3, 21.7], [22.0, 22.0]])
    s = headway_spread(h, [22.0, 22.0])
    np.testing.assert_allclose(s, [4.0, 0.2, 0.05, 0.6, 0.0], atol=1e-12)
    assert settling_time(np.arange(5.0), s, 0.1) == 4.0
    assert settling_time(np.arange(5.0), s, 1.0) == 1.0
    assert settling_time(np.arange(5.0), s, 5.0) == 0.0
    assert settling_time(np.arange(4.0), s[:4], 0.1) is None


def test_speed_envelope_and_summary_json():
    vmin, vmax = speed_envelope([[1.0, 3.0], [2.0, 0.5]])
    np.testing.assert_allclose(vmin, [1.0, 0.5])
    np.testing.assert_allclose(vmax, [3.0, 2.0])
    s = Summary(False, None, 1.0, 2.0, 0.0, 20.0, float("nan"), 3, 0, False)
    d = s.to_dict()
    assert d["min_headway"] is None and d["settling_time"] is None and d["braking_events"] == 3


def test_summary_table_of_a_sweep():
    from simulate import RingConfig, grid, simulate_ensemble, summary_table

    runs = simulate_ensemble(grid(RingConfig(T=20.0, save_interval=None), seed=range(4)))
    table = summary_table(runs)
    assert table["min_speed"].shape == (4,) and table["settled"].dtype == bool
    assert len(set(table["min_speed"].tolist())) == 4  # different seeds, different runs
    np.testing.assert_array_equal(table["collisions"], [r.metrics.collisions for r in runs])


# --------------------------------------------------------------------------------------------
# the observables of ring-road studies, on constructed fields with known answers
# --------------------------------------------------------------------------------------------
def steady_wave(M: int, L: float, jams: int, c: float, T: float, interval: float,
                u_free: float = 15.0, dip: float = 14.5):
    """A steady travelling wave built in its own frame: speed profile ``u(xi)`` with ``jams``
    dips around the ring, moving over the ground at ``c`` (m/s). Vehicles cross every point of
    the wave at the same rate ``Q`` (conservation in the wave frame), so vehicle ``j`` reaches
    wave-frame position ``xi`` at time ``tau(xi) - j / Q``, ``tau(xi) = int dxi / (u - c)``.

    Returns the sample times, positions, speeds (``(samples, M)``) and ``tau``'s grid."""
    xi = np.linspace(0.0, L, 400001)
    u = u_free - dip * (0.5 * (1 + np.cos(2 * np.pi * jams * xi / L))) ** 6
    assert np.all(u - c > 0)
    w = 1.0 / (u - c)
    tau = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(xi))])
    lap = tau[-1]
    Q = M / lap  # vehicles per second through any point of the wave
    t = np.arange(0.0, T + interval / 2, interval)
    when = t[:, None] + np.arange(M)[None, :] / Q  # vehicle j + 1 ahead of j
    laps, rest = np.divmod(when, lap)
    pos = np.interp(rest, tau, xi) + laps * L
    v = np.interp(rest, tau, u)
    return t, pos + c * t[:, None], v, (xi, u, w)


@pytest.mark.parametrize("c, jams", [(-4.0, 3), (-1.5, 1), (2.0, 5)])
def test_wave_speed_of_a_synthetic_travelling_wave(c, jams):
    """The estimate recovers the ground speed the field was built with, upstream and downstream."""
    M, L = 60, 1500.0
    t, x, v, _ = steady_wave(M, L, jams, c, 400.0, 1.0, dip=14.5 if c < 0 else 12.0)
    assert np.all(np.diff(x[:, :], axis=1) > 0)  # vehicles keep their order
    est = wave_speed(v[-201:], 1.0, L)
    assert est == pytest.approx(3.6 * c, rel=2e-3, abs=2e-3)


def test_wave_speed_needs_a_wave():
    v = np.full((50, 20), 10.0) + 1e-4 * np.random.default_rng(1).standard_normal((50, 20))
    assert np.isnan(wave_speed(v, 1.0, 440.0))                      # below WAVE_MIN_STD
    assert np.isnan(wave_speed(np.full((2, 20), 10.0), 1.0, 440.0))  # too few samples
    bad = np.full((50, 20), 10.0)
    bad[3, 4] = np.nan
    assert np.isnan(wave_speed(bad, 1.0, 440.0))


def test_wave_speed_ignores_the_pattern_within_a_cell():
    """A ring of 10 cells of 4: a standing pattern repeated in every cell (20 crests in vehicle
    number, stronger than the wave) is not a wave; the travelling 2-crest wave is found."""
    t = np.arange(100.0)[:, None]
    j = np.arange(40)[None, :]
    v = 10 + 0.5 * np.cos(2 * np.pi * 2 * (j + 0.6 * t) / 40) + 2.0 * np.cos(np.pi * j)
    L = 800.0
    assert wave_speed(v, 1.0, L, cells=10) == pytest.approx(3.6 * (10 - 0.6 * L / 40), rel=1e-9)
    assert wave_speed(v, 1.0, L, cells=1) == pytest.approx(3.6 * 10, rel=1e-9)  # the standing pattern


def test_flow_and_stopped_time_of_a_synthetic_wave():
    """Mean flow against a detector that counts vehicles passing a fixed point; the stopped
    fraction against the wave-frame integral of the time spent below 1 m/s."""
    M, L, c = 60, 1500.0, -4.0
    t, x, v, (xi, u, w) = steady_wave(M, L, 3, c, 2000.0, 0.5)
    counted = np.sum(np.floor(x[-1] / L) - np.floor(x[0] / L))  # passages of x = 0 (mod L)
    assert mean_flow(v, L) * (t[-1] - t[0]) / 3600 == pytest.approx(counted, abs=M / 60 + 1)
    assert mean_flow(v, L) == pytest.approx(3600 * M / L * v.mean())
    slow = u < 1.0
    expected = np.trapezoid(w * slow, xi) / np.trapezoid(w, xi)
    assert 0.01 < expected < 0.5
    assert stopped_fraction(v) == pytest.approx(expected, abs=2e-3)


@pytest.mark.parametrize("jams", [1, 3, 5])
def test_count_jams_of_a_synthetic_wave(jams):
    _, _, v, _ = steady_wave(60, 1500.0, jams, -4.0, 50.0, 5.0)
    assert [count_jams(row, 7.5) for row in v] == [jams] * len(v)


@pytest.mark.parametrize("speeds, clusters", [
    ([9, 9, 9, 9], 0),
    ([1, 9, 9, 9], 1),
    ([1, 9, 1, 9], 2),
    ([1, 1, 9, 1], 1),            # the last and the first vehicle: one cluster around the ring
    ([1, 9, 1, 1, 9, 9, 1, 9], 3),
    ([1, 1, 1], 1),               # slow everywhere: one jam
])
def test_count_jams_given_clusters(speeds, clusters):
    assert count_jams(np.array(speeds, float), 5.0) == clusters
    assert count_jams(np.roll(np.array(speeds, float), 3), 5.0) == clusters  # wherever the ring starts


def _braking_pattern(dt: float) -> np.ndarray:
    """Two vehicles braking in given intervals (s), chattering in and out every other step, as
    the braking rule does while a vehicle slides along the safe distance."""
    t = np.arange(0.0, 40.0, dt)
    b = np.zeros((t.size, 2), bool)
    chatter = (np.arange(t.size) % 2) == 0
    for j, spans in enumerate([[(1.0, 3.0), (4.0, 5.0), (20.0, 21.0)], [(30.0, 30.5)]]):
        for lo, hi in spans:
            b[:, j] |= (t >= lo) & (t < hi) & chatter
    return b


def test_braking_episodes_do_not_depend_on_the_sampling():
    """Episodes: vehicle 0 brakes 1-3 s and again 1 s later (one episode), then at 20 s (a
    second); vehicle 1 once. The onsets grow as 1/dt; the episodes and the braking time do not."""
    onsets = []
    for dt in (0.1, 0.05, 0.02):
        b = _braking_pattern(dt)
        episodes, seconds, vehicles = braking_episodes(b, dt, gap=BRAKE_GAP)
        assert (episodes, vehicles) == (3, 2)
        assert seconds == pytest.approx(0.5 * (2 + 1 + 1 + 0.5), rel=0.05)  # half of each span
        onsets.append(int(b[0].sum() + (b[1:] & ~b[:-1]).sum()))
    assert onsets[2] > 4 * onsets[0]
    assert braking_episodes(_braking_pattern(0.1), 0.1, gap=0.5)[0] == 4  # 1 s apart: separate


def test_last_window():
    w = last_window(4000.0, 0.1)
    assert (w.start, w.every, w.samples, w.start_time, w.interval) == (38000, 10, 201, 3800.0, 1.0)
    assert w.steps[-1] == 40000
    w = last_window(30.0, 0.03)  # 1 s is not a whole number of steps: rounded (33 steps)
    assert w.every == 33 and w.steps[-1] == 1000 and w.start_time >= 15.0 - 1e-9
    w = last_window(0.1, 0.1)  # a single step: the final state only
    assert (w.start, w.samples) == (1, 1)


def test_summary_observables_equal_those_of_the_stored_frames():
    """The kernel samples the last window itself (whatever the save interval); with frames
    stored every second the same states are at hand, and the functions above give the
    summary's values."""
    from simulate import RingConfig, simulate
    from stability import Arrangement, PlatoonModel

    cfg = RingConfig(PlatoonModel("none"), Arrangement.uniform(2), vehicles=40, L=880.0, T=600.0,
                     save_interval=1.0, seed=2)
    res = simulate(cfg)
    m = res.metrics
    tail = res.v[res.t >= m.window_start - 1e-9]
    assert tail.shape == (201, 40) and m.window_start == 400.0
    assert m.mean_speed == pytest.approx(tail.mean(), rel=1e-12)
    assert m.speed_std == pytest.approx(tail.std(), rel=1e-12)
    assert m.mean_flow == pytest.approx(mean_flow(tail, cfg.L), rel=1e-12)
    assert m.wave_speed_kmh == pytest.approx(wave_speed(tail, 1.0, cfg.L, cfg.cells), rel=1e-12)
    assert m.jams == count_jams(res.final_v, 0.5 * res.eq_speed) and m.jams > 0
    assert not m.settled and m.braking_events > 0 and 0 < m.stopped_fraction < 1
    # coarser frames, same run: the summary does not change
    other = simulate(cfg.replace(save_interval=None))
    assert other.summary() == res.summary()
