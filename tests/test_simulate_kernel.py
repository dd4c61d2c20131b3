"""The kernel's build paths: on-disk cached module, in-memory compilation, plain Python."""

from __future__ import annotations

import numpy as np
import pytest

import simulate.kernel as kernel
import simulate.ring as ring
from simulate import RingConfig, simulate
from simulate.kernel import split_lag
from stability import Arrangement, PlatoonModel


@pytest.mark.parametrize("lag, dt, expected", [(0.0, 0.1, (0, 0.0)), (0.8, 0.1, (8, 0.0)),
                                               (1.6, 0.1, (16, 0.0)), (0.3, 0.1, (3, 0.0)),
                                               (0.25, 0.1, (2, 0.5)), (0.1, 0.03, (3, 1 / 3))])
def test_split_lag(lag, dt, expected):
    n, frac = split_lag(lag, dt)
    assert n == expected[0] and frac == pytest.approx(expected[1], abs=1e-9)
    assert 0 <= frac < 1


def test_in_memory_kernel_equals_cached_kernel(monkeypatch):
    cfg = RingConfig(PlatoonModel("twoway", delay=0.35), Arrangement.uniform(4), T=60.0, seed=3)
    cached = simulate(cfg)
    inline = kernel._in_memory(cfg.model.base.scalar, True)
    monkeypatch.setattr(ring, "make_kernel", lambda base, jit=True: inline)
    again = simulate(cfg)
    np.testing.assert_array_equal(cached.x, again.x)
    assert cached.summary() == again.summary()


def test_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("RINGSIM_CACHE_DIR", str(tmp_path / "k"))
    assert kernel.cache_dir() == tmp_path / "k"


def test_law_without_standalone_source_falls_back():
    def law(h, dv, v, a):  # refers to a name the generated module would not have
        return a * (np.tanh(h) - v)

    assert kernel._law_source(law) is None
