"""Stability-map figures (Agg backend): their structure, not their pixels.

Maps are built by hand (:class:`stability.maps.StabilityMap` of chosen points) so that every
case is exact and instant: one hatched, unfilled region per curve in distinct hatches and
colours, legends in words, an upward triangle on the top edge where a curve has no stable
``a <= a_max``; one real map through :func:`stability.maps.stability_map` as well.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402

from stability import Arrangement, DelayMethod, PlatoonModel, parse_arrangement  # noqa: E402
from stability.maps import NeutralCurve, StabilityMap, StabilityPoint, stability_map  # noqa: E402
from stability.plot import (  # noqa: E402
    MAP_COLORS,
    MAP_HATCHES,
    arrangement_words,
    plot_peak_gain,
    plot_stability_map,
    plot_stability_maps,
)

H = [10.0, 16.0, 22.0, 28.0, 34.0]


def _curve(delay, lows, theorem=None, delay_bwd=None):
    """A curve stable above ``lows`` (``None``: no stable a at that headway)."""
    pts = [StabilityPoint(h, 0.5, [] if lo is None else [(lo, None)],
                          None if theorem is None else theorem * lo if lo else None, None)
           for h, lo in zip(H, lows)]
    return NeutralCurve(delay, delay if delay_bwd is None else delay_bwd, pts)


def _map(connection, arrangement, curves, a_max=5.0, theorem_label=None):
    return StabilityMap(PlatoonModel(connection), arrangement, None, a_max, DelayMethod("exact"), curves,
                        theorem_label)


@pytest.fixture
def delays_map():
    """Two-way platoons of 4 at three delays; the longest has no stable a at h = 22."""
    return _map("twoway", Arrangement.uniform(4),
                [_curve(0.0, [0.1, 0.2, 0.3, 0.2, 0.1], 1.1),
                 _curve(0.8, [0.1, 0.3, 0.45, 0.3, 0.1], 1.1),
                 _curve(1.6, [0.2, 1.5, None, 1.5, 0.2], 1.1)],
                theorem_label="Theorem 2")


def _legend(ax):
    leg = ax.get_legend()
    return leg.get_title().get_text(), [t.get_text() for t in leg.get_texts()]


def _drawn(ax):
    """The lines with data (not the legend's empty entries)."""
    return [ln for ln in ax.get_lines() if len(ln.get_xdata())]


def _markers(ax):
    return [ln for ln in _drawn(ax) if ln.get_marker() == "^"]


def test_one_hatched_unfilled_region_per_curve(delays_map):
    ax = plot_stability_map(delays_map)
    regions = [c for c in ax.collections if c.get_hatch()]
    assert len(regions) == len(ax.collections) == 3
    assert [c.get_hatch() for c in regions] == list(MAP_HATCHES[:3])
    # no fill at all (translucent fills stacked into brown): the faces are transparent
    assert all(np.all(c.get_facecolor()[:, 3] == 0) for c in regions)
    # the hatch takes the curve's colour (a lighter shade), one colour per curve
    hatch_rgb = [tuple(np.round(c.get_edgecolor()[0][:3], 6)) for c in regions]
    assert hatch_rgb == [tuple(np.round(to_rgba(col)[:3], 6)) for col in MAP_COLORS[:3]]
    # each region spans from its boundary to the top of the range
    verts = regions[0].get_paths()[0].vertices
    assert verts[:, 1].max() == 5.0 and verts[:, 1].min() == pytest.approx(0.1)
    plt.close(ax.figure)


def test_boundaries_solid_and_printed_criterion_dashed(delays_map):
    ax = plot_stability_map(delays_map)
    solid = [ln for ln in _drawn(ax) if ln.get_linestyle() == "-" and ln.get_marker() != "^"]
    dashed = [ln for ln in _drawn(ax) if ln.get_linestyle() == "--"]
    assert len(solid) == 3 and len(dashed) == 3
    assert [to_rgba(ln.get_color()) for ln in solid] == [to_rgba(c) for c in MAP_COLORS[:3]]
    plt.close(ax.figure)


def test_legend_is_in_words(delays_map):
    ax = plot_stability_map(delays_map)
    title, texts = _legend(ax)
    assert title == "platoons of 4"  # what the three curves share
    assert texts[:3] == ["no delay", "delay 0.8 s", "delay 1.6 s"]
    assert texts[3] == "Theorem 2 (printed)"
    assert texts[4] == "boundary above a = 5 1/s"
    assert not any("cell" in t or "$" in t for t in texts)
    handles = ax.get_legend().legend_handles
    assert [h.get_hatch() for h in handles[:3]] == [2 * p for p in MAP_HATCHES[:3]]
    plt.close(ax.figure)


def test_a_curve_that_reaches_a_max_is_marked_on_the_top_edge(delays_map):
    ax = plot_stability_map(delays_map)
    marks = _markers(ax)
    assert len(marks) == 1  # the 1.6 s curve, at its one headway without a stable a
    (mark,) = marks
    np.testing.assert_array_equal(mark.get_xdata(), [22.0])
    np.testing.assert_array_equal(mark.get_ydata(), [5.0])
    assert to_rgba(mark.get_color()) == to_rgba(MAP_COLORS[2])
    assert not mark.get_clip_on()
    assert ax.get_ylim() == (0.0, 5.0)  # the top edge is a_max, not a zoom below it
    plt.close(ax.figure)


def test_no_marker_and_zoom_when_every_curve_stays_in_range():
    sm = _map("front", Arrangement.uniform(3), [_curve(0.0, [0.1, 0.2, 0.4, 0.2, 0.1])])
    ax = plot_stability_map(sm)
    assert _markers(ax) == []
    assert ax.get_ylim() == (0.0, pytest.approx(1.3 * 0.4))
    title, texts = _legend(ax)
    assert title == "" and texts == ["platoons of 3, no delay"]  # one curve: the full words
    plt.close(ax.figure)


def test_markers_of_several_curves_at_one_headway_sit_side_by_side():
    sm = _map("none", Arrangement.uniform(2), [_curve(0.0, [0.1, None, 0.3, None, 0.1])])
    other = _map("none", Arrangement.uniform(3), [_curve(0.0, [0.1, None, 0.2, 0.2, 0.1])])
    ax = plot_stability_maps([sm, other])
    marks = _markers(ax)
    assert len(marks) == 2
    np.testing.assert_array_equal(marks[0].get_xdata(), [16.0, 28.0])
    np.testing.assert_array_equal(marks[1].get_xdata(), [16.0])
    ax.figure.canvas.draw()
    x0 = marks[0].get_transform().transform([(16.0, 5.0)])[0, 0]
    x1 = marks[1].get_transform().transform([(16.0, 5.0)])[0, 0]
    assert x1 - x0 == pytest.approx(7 / 72 * ax.figure.dpi)
    assert _legend(ax)[1][:2] == ["platoons of 2", "platoons of 3"]
    plt.close(ax.figure)


def test_several_stable_bands_make_one_region():
    pts = [StabilityPoint(h, 0.5, [(0.2, 1.0), (2.0, None)], None, None) for h in H]
    sm = _map("front", Arrangement.uniform(4), [NeutralCurve(0.35, 0.35, pts)])
    ax = plot_stability_map(sm)
    assert len(ax.collections) == 1 and len(ax.collections[0].get_paths()) == 2
    # lower boundaries of both bands and the upper one of the first
    assert len([ln for ln in _drawn(ax) if ln.get_linestyle() == "-"]) == 3
    plt.close(ax.figure)


def test_labels_given_per_map_name_each_curve_delay():
    sm = _map("twoway", Arrangement.uniform(4), [_curve(0.0, [0.1] * 5), _curve(0.8, [0.2] * 5)])
    ax = plot_stability_maps([sm], labels=["N = 4"])
    assert _legend(ax)[1] == ["N = 4, no delay", "N = 4, delay 0.8 s"]
    plt.close(ax.figure)


def test_different_backward_delay_and_models_in_words():
    a = _map("twoway", Arrangement.uniform(4), [_curve(0.8, [0.1] * 5, delay_bwd=0.4)])
    b = _map("front", Arrangement.uniform(4), [_curve(0.8, [0.1] * 5)])
    ax = plot_stability_maps([a, b])
    title, texts = _legend(ax)
    assert title == "platoons of 4"
    assert texts == [f"{a.model.label}, delays 0.8 s forward, 0.4 s backward",
                     f"{b.model.label}, delay 0.8 s"]
    plt.close(ax.figure)


@pytest.mark.parametrize("spec, words", [("4", "platoons of 4"), ("6,1,1", "platoon of 6, then 2 HDVs"),
                                         ("1,6", "HDV, then a platoon of 6"), ("1c", "connected CAVs"),
                                         ("6x15,1x30", "15 platoons of 6, then 30 HDVs"), ("1", "HDVs only")])
def test_arrangement_words(spec, words):
    assert arrangement_words(parse_arrangement(spec) if spec != "4" else Arrangement.uniform(4)) == words


def test_a_computed_map_draws_like_a_built_one():
    sm = stability_map(PlatoonModel("none"), Arrangement.uniform(3), headways=[15.0, 22.0, 29.0])
    ax = plot_stability_map(sm)
    assert len([c for c in ax.collections if c.get_hatch()]) == 1
    assert _legend(ax)[1][0] == "platoons of 3"
    assert "hatched" in ax.get_title()
    plt.close(ax.figure)


def test_plot_peak_gain_is_still_importable_from_the_string_stability_package():
    import stability.string_stability as ss

    assert ss.plot_peak_gain is plot_peak_gain
    with pytest.raises(AttributeError):
        ss.no_such_name  # noqa: B018


def test_a_legend_redrawn_by_the_caller_keeps_the_entries(delays_map):
    # as the quickstart notebook does: add a point, then call ax.legend() again
    ax = plot_stability_map(delays_map)
    ax.plot([22.0], [0.6], "k*", label="h = 22 m, a = 0.6")
    texts = [t.get_text() for t in ax.legend().get_texts()]
    assert texts == ["no delay", "delay 0.8 s", "delay 1.6 s", "Theorem 2 (printed)", "boundary above a = 5 1/s",
                     "h = 22 m, a = 0.6"]
    assert [h.get_hatch() for h in ax.get_legend().legend_handles[:3]] == list(MAP_HATCHES[:3])
    plt.close(ax.figure)
