"""Workload estimates and the commands' limits (``simulate.limits``)."""

from __future__ import annotations

import pytest

from simulate import DelayNoise, RingConfig
from simulate.limits import MAX_BYTES, MAX_VEHICLE_STEPS, check_workload, estimate_workload
from stability import Arrangement, PlatoonModel


def test_estimates_count_steps_frames_and_history():
    w = estimate_workload(RingConfig())
    assert (w.runs, w.vehicles, w.steps, w.frames) == (1, 120, 40000, 4001)
    assert w.vehicle_steps == 120 * 40000 and w.frame_bytes == 24 * 120 * 4001
    assert w.history_bytes == 16 * 120 * 1  # no delay: the current state only
    delayed = estimate_workload(RingConfig(PlatoonModel("twoway", delay=1.6), Arrangement.uniform(4)))
    assert delayed.history_bytes == 16 * 120 * 17  # 16 steps of lag, plus the current one
    rk4 = estimate_workload(RingConfig(PlatoonModel("twoway", delay=1.6), Arrangement.uniform(4), integrator="rk4"))
    assert rk4.history_bytes == 24 * 120 * 17 and rk4.bytes - delayed.bytes == 8 * 120 * 17  # accelerations too
    noisy = estimate_workload(RingConfig(PlatoonModel("twoway", delay=0.6), Arrangement.uniform(4),
                                         delay_noise=DelayNoise()))
    assert noisy.bytes > delayed.bytes
    both = estimate_workload([RingConfig(), RingConfig(vehicles=60, L=1320.0)])
    assert both.runs == 2 and both.vehicle_steps == 180 * 40000 and both.vehicles == 120
    assert estimate_workload(RingConfig(save_interval=None)).frames == 1


def test_absurd_values_give_absurd_estimates_not_errors():
    w = estimate_workload(RingConfig(T=1e300, save_interval=None))
    assert w.vehicle_steps > 1e300 and w.seconds > 1e290


def test_limits_name_themselves_and_force_lifts_them():
    with pytest.raises(ValueError, match=r"above the limit of 1e\+10: .*--force"):
        check_workload(RingConfig(T=1e12))
    with pytest.raises(ValueError, match=r"memory .*above the limit of 4 GiB: use a coarser --save-interval"):
        check_workload(RingConfig(vehicles=12000, L=264000.0, save_interval=0.1))
    with pytest.raises(ValueError, match=r"the 2 runs are .* \(in total\)"):
        check_workload([RingConfig(T=1e8)] * 2)
    assert check_workload(RingConfig(T=1e12), force=True).vehicle_steps == 120 * 10**13
    assert check_workload(RingConfig()).bytes < MAX_BYTES
    with pytest.raises(ValueError, match="limit of 1e"):
        check_workload(RingConfig(), max_vehicle_steps=10)
    assert MAX_VEHICLE_STEPS == 10**10
