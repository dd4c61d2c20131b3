"""Figures are produced (Agg backend) with the paper's windows."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import PathCollection, QuadMesh  # noqa: E402

from simulate import RingConfig, simulate  # noqa: E402
from simulate.plot import (  # noqa: E402
    headway_window,
    plot_comparison,
    plot_headways,
    plot_space_time,
    plot_speed_range,
    plot_summary,
    save_figures,
    speed_scale,
)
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


# -- the figure structure: scales, the speed field ---------------------------------------------
def test_panels_use_physical_scales_from_zero(settled, unsettled):
    for r in (settled, unsettled):
        ax = plot_headways(r)
        lo, hi = ax.get_ylim()
        assert lo == 0.0 and hi >= 2 * r.eq_headway.max()
        assert hi >= ax.lines[0].get_ydata().max()
        plt.close(ax.figure)
        ax = plot_speed_range(r)
        lo, hi = ax.get_ylim()
        assert lo == 0.0 and hi >= max(2 * r.eq_speed, r.v.max())
        plt.close(ax.figure)


def test_comparison_rows_share_their_y_scale(settled, unsettled):
    fig = plot_comparison([settled, unsettled], kinds=("headways", "speeds", "spacetime"))
    axes = np.array(fig.axes[:6]).reshape(3, 2)  # the colour bar is the last axes
    for row in axes:
        assert row[0].get_ylim() == row[1].get_ylim()
        assert row[0].get_shared_y_axes().joined(row[0], row[1])
    # on the shared scale the settled ring is a thin band, the unsettled one fills the panel
    span = lambda ax: np.ptp(np.concatenate([ln.get_ydata()[-50:] for ln in ax.lines]))  # noqa: E731
    top = np.ptp(axes[0, 0].get_ylim())
    assert span(axes[0, 0]) < 0.02 * top and span(axes[0, 1]) > 0.5 * top
    # the space-time row: one colour scale and one colour bar for both runs
    meshes = [ax.collections[0] for ax in axes[2]]
    assert all(isinstance(m, QuadMesh) for m in meshes)
    assert meshes[0].get_clim() == meshes[1].get_clim()
    assert len(fig.axes) == 7 and fig.axes[-1].get_ylabel() == "speed (m/s)"
    titles = [ax.get_title() for ax in axes[0]]
    assert "platoons of 4" in titles[0] and "not settled" in titles[1]
    plt.close(fig)


def test_comparison_scale_is_the_union_whatever_the_order(settled, unsettled):
    # the shared axis is reset by every panel drawn: the row must still hold the widest run
    for runs in ([settled, unsettled], [unsettled, settled]):
        fig = plot_comparison(runs, kinds=("headways",))
        top = max(ln.get_ydata().max() for ax in fig.axes for ln in ax.lines)
        assert all(ax.get_ylim()[1] >= top for ax in fig.axes)
        assert fig.axes[0].get_ylim() == fig.axes[1].get_ylim()
        plt.close(fig)


def test_comparison_refuses_unknown_panels(settled):
    with pytest.raises(ValueError, match="expected some of headways, speeds, spacetime"):
        plot_comparison([settled], kinds=("headways", "scatter"))


def test_space_time_is_a_speed_mesh_with_a_colour_bar(unsettled):
    ax = plot_space_time(unsettled)
    assert not [c for c in ax.collections if isinstance(c, PathCollection)]  # no scatter
    (mesh,) = ax.collections
    assert isinstance(mesh, QuadMesh)
    M = unsettled.v.shape[1]
    C = mesh.get_array()
    assert C.shape == (2 * M, len(unsettled.t[::2]))  # positions around the ring by frames (1001 > 1000)
    assert ax.get_xlabel() == "time (s)" and ax.get_ylim() == (0.0, unsettled.config.L)
    # linear between neighbouring vehicles: within the speeds of the frame
    assert C.min() >= unsettled.v.min() - 1e-12 and C.max() <= unsettled.v.max() + 1e-12
    assert mesh.get_clim() == speed_scale(unsettled)
    (bar,) = [a for a in ax.figure.axes if a is not ax]
    assert bar.get_ylabel() == "speed (m/s)"
    # stop-and-go waves: the late field spans from near standstill to near the top speed
    assert np.ptp(C[:, -1]) > 0.8 * np.ptp(unsettled.v[-1])
    plt.close(ax.figure)


def test_space_time_by_vehicle_is_the_stored_speeds(settled):
    ax = plot_space_time(settled, y="vehicle", max_frames=100, colorbar=False)
    (mesh,) = ax.collections
    step = int(np.ceil(len(settled.t) / 100))
    np.testing.assert_array_equal(mesh.get_array(), settled.v[::step].T)
    assert len(ax.figure.axes) == 1
    with pytest.raises(ValueError, match="expected 'position' or 'vehicle'"):
        plot_space_time(settled, ax=ax, y="lane")
    plt.close(ax.figure)


def test_speed_field_interpolates_around_the_ring():
    # two vehicles half a ring apart: speeds 0 and 10, the field is linear in between, periodic
    from types import SimpleNamespace

    from simulate.plot import _speed_field

    r = SimpleNamespace(config=SimpleNamespace(L=100.0), x=np.array([[125.0, 175.0]]), v=np.array([[0.0, 10.0]]))
    grid, field = _speed_field(r, slice(None), 4)  # cells centred at 12.5, 37.5, 62.5, 87.5
    np.testing.assert_allclose(grid, [12.5, 37.5, 62.5, 87.5])
    np.testing.assert_allclose(field[:, 0], [2.5, 2.5, 7.5, 7.5])


def test_summary_speed_panel_and_space_time_share_the_speed_scale(unsettled):
    fig = plot_summary(unsettled)
    speed_ax, st_ax = fig.axes[1], fig.axes[2]
    lo, hi = st_ax.collections[0].get_clim()
    assert speed_ax.get_ylim()[0] == lo and speed_ax.get_ylim()[1] >= hi
    assert "platoons of 2" in fig.get_suptitle()
    plt.close(fig)
