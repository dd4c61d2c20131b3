"""Figures are produced (Agg backend) with the paper's windows."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from simulate import RingConfig, simulate  # noqa: E402
from simulate.plot import headway_window, plot_headways, plot_summary, save_figures  # noqa: E402
from stability import Arrangement, PlatoonModel  # noqa: E402


@pytest.fixture(scope="module")
def settled():
    return simulate(RingConfig(PlatoonModel("front"), Arrangement.uniform(4), T=1000.0))


@pytest.fixture(scope="module")
def unsettled():
    return simulate(RingConfig(PlatoonModel("none"), Arrangement.uniform(2), T=1000.0))


def test_headway_window_follows_the_paper(settled, unsettled):
    assert settled.metrics.settled
    assert headway_window(settled) == (0.0, pytest.approx(settled.metrics.settling_time))
    assert not unsettled.metrics.settled
    assert headway_window(unsettled) == (800.0, 1000.0)


def test_headway_plot_shows_every_sixth_vehicle(unsettled):
    ax = plot_headways(unsettled)
    assert len(ax.lines) == 20
    x = ax.lines[0].get_xdata()
    assert x.min() == 800.0 and x.max() == 1000.0
    np.testing.assert_allclose(ax.lines[1].get_ydata(), unsettled.headway[800:, 6])
    plt.close(ax.figure)


def test_figures_are_written(tmp_path, unsettled):
    paths = save_figures(unsettled, tmp_path / "run")
    assert [p.name for p in paths] == ["run-headways.png", "run-speeds.png", "run-spacetime.png"]
    assert all(p.stat().st_size > 1000 for p in paths)
    fig = plot_summary(unsettled)
    assert len(fig.axes) >= 3
    plt.close(fig)
