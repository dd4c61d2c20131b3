"""Metric functions on stored trajectories (hand-made inputs)."""

from __future__ import annotations

import numpy as np

from simulate.metrics import Summary, headway_spread, ring_headways, settling_time, speed_envelope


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
