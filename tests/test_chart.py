"""Stability charts (stability.chart) against the one-dimensional engine and independent root counts.

Every chart's curves are compared with the crossings or boundaries of today's one-dimensional
solves on grid lines through the chart (the neutral solver's crossings, the (h, a) map's
boundaries, or sign changes of the rightmost root refined by bisection): each must lie within
1e-6 of a traced curve, located exactly on that curve (``StabilityChart.locate``). Curve points
are checked against the engine's own characteristic matrix (a residual), region counts against
the spectral roots of every mode.
"""

import dataclasses
import inspect

import numpy as np
import pytest

from stability import Arrangement, LinearRing, PlatoonModel
from stability.base import ovm
from stability.chart import (
    ChartCurve,
    _LawFamily,
    _System,
    default_range,
    law_parameters,
    parameter_name,
    stability_chart,
)
from stability.delays import DelayMethod
from stability.maps import continuum_modes, stability_map
from stability.models import fvdm, idm
from stability.neutral import NeutralSolver
from stability.ovf import CosineOVF
from stability.roots import mode_roots, residual, ring_modes

CELL = Arrangement.uniform(4)
TOL = 1e-6


def _map(model, cell, **kw):
    """The (h, a) engine without the Hopf coefficients where the map offers them (only the
    boundaries are compared here)."""
    if "hopf" in inspect.signature(stability_map).parameters:
        kw["hopf"] = False
    return stability_map(model, cell, **kw)


def _near_curve(chart, x, y, theta=None, omega=None, along="y"):
    """Distance from the grid boundary (x, y) to the nearest curve crossing the line through it
    (``along="y"``: the line x = const, the distance in y; ``"x"``: the line y = const), of mode
    theta and frequency omega when given."""
    best = np.inf
    for c in chart.curves:
        if theta is not None and c.kind in ("mode", "real") and not np.isclose(c.theta, theta):
            continue
        for p in (chart.locate(c, x=x) if along == "y" else chart.locate(c, y=y)):
            if omega is not None and c.kind == "mode" and abs(p["omega"] - omega) > 1e-6:
                continue
            best = min(best, abs(p["y"] - y) if along == "y" else abs(p["x"] - x))
    return best


# -- the characteristic function ------------------------------------------------------------------

@pytest.mark.parametrize("method", ["exact", "pade:3", "taylor"])
@pytest.mark.parametrize("names, point", [(("delay", "a"), (0.7, 1.3)), (("p", "h"), (0.45, 19.0)),
                                          (("delay_bwd", "reaction_delay"), (0.9, 0.2)),
                                          (("v_f", "a"), (17.0, 0.8))])
def test_det_equals_the_engines_mode_matrix(method, names, point):
    model = PlatoonModel("twoway", p=0.3, delay=0.4, delay_bwd=None if "delay_bwd" not in names else 0.1,
                         reaction_delay=0.1)
    fixed = {"h": 22.0, "a": 0.6, "delay": 0.4, "delay_bwd": None if "delay_bwd" not in names else 0.1,
             "p": 0.3, "reaction_delay": 0.1}
    if "v_f" in names:
        fixed["v_f"] = 20.0
    s = _System(model, Arrangement.uniform(3), names, fixed, DelayMethod.parse(method))
    m, h, a = s.model_at(*point)  # the point's model, built the engine's way
    ring = LinearRing(m, Arrangement.uniform(3))
    lam = np.array([0.3 + 0.7j, 0.4j, -0.2 + 2j])
    for theta in (0.0, 0.9, np.pi):
        ref = np.linalg.det(ring.mode_matrix(lam, theta, h, a, method))
        got = s.det(lam, theta, *point)
        np.testing.assert_allclose(got, ref, rtol=1e-12)


@pytest.mark.parametrize("base, name, value", [(ovm(), "v_f", 23.0), (fvdm(), "lambda_dv", 0.2),
                                               (fvdm(), "v_f", 17.0), (idm(), "T", 1.1), (idm(), "s_0", 3.0)])
def test_law_family_partials_equal_the_law_with_that_value(base, name, value):
    fam = _LawFamily(base, name)
    from stability.chart import _with_law_value

    law = _with_law_value(base, name, value)
    h = np.array([15.0, 22.0, 30.0])
    a = np.array([0.5, 0.6, 1.4])
    np.testing.assert_allclose(fam.partials(h, a, np.full(3, value)), np.stack(law.partials(h, a), axis=-1),
                               rtol=1e-10, atol=1e-12)


def test_parameter_names_aliases_and_ranges():
    assert parameter_name("t_df", ovm()) == "delay" and parameter_name("t_db", ovm()) == "delay_bwd"
    assert "v_f" in law_parameters(ovm()) and "h_s" not in law_parameters(ovm())  # a kink is no axis
    assert set(law_parameters(idm())) >= {"T", "s_0", "v_0"}
    assert default_range("delay", ovm()) == (0.0, 2.0) and default_range("p", ovm()) == (0.0, 1.0)
    with pytest.raises(ValueError, match="unknown chart parameter 'q'"):
        parameter_name("q", ovm())


# -- bad input ------------------------------------------------------------------------------------

@pytest.mark.parametrize("kw, match", [
    (dict(x="delay", y="t_df"), "same parameter 'delay' on both axes"),
    (dict(x="delay", y="speed"), "unknown chart parameter 'speed'"),
    (dict(x="delay", y="a", x_range=(1.0, 1.0)), "is empty"),
    (dict(x="delay", y="a", y_range=(2.0, 1.0)), "is empty"),
    (dict(x="v_f", y="T"), "unknown chart parameter 'T'"),
    (dict(x="p", y="a", model=PlatoonModel("front")), "p has no effect"),
    (dict(x="delay", y="a", model=PlatoonModel("none")), "forward delay has no effect"),
    (dict(x="delay", y="a", ring_vehicles=10), "not a multiple of the cell size"),
])
def test_bad_input_is_refused(kw, match):
    model = kw.pop("model", PlatoonModel("twoway"))
    with pytest.raises(ValueError, match=match):
        stability_chart(model, CELL, **kw)


# -- finite rings against the neutral solver's crossings ------------------------------------------

@pytest.fixture(scope="module")
def ring_delay_chart():
    return stability_chart(PlatoonModel("twoway"), CELL, "delay", "a", y_range=(0.0, 3.0), ring_vehicles=20,
                           resolution=120)


def _every_crossing_on_a_curve(chart, models, values, a_max):
    """Every crossing of every mode the neutral solver finds at each grid value is on a curve of
    that mode, at that frequency, within 1e-6."""
    cells = chart.ring_vehicles // chart.arrangement.size
    worst, count = 0.0, 0
    for v, m in zip(values, models):
        st = NeutralSolver(LinearRing(m, chart.arrangement), ring_modes(cells), a_max).solve([22.0])[0]
        assert st.certified
        for c in st.crossings:
            if c.a < chart.y.start:
                continue
            d = _near_curve(chart, v, c.a, c.theta, c.omega)
            worst, count = max(worst, d), count + 1
    assert count > 0
    return worst


def test_ring_delay_chart_has_every_crossing_of_the_engine(ring_delay_chart):
    ch = ring_delay_chart
    assert ch.certified and {c.kind for c in ch.curves} == {"mode"}
    delays = np.linspace(0.05, 1.95, 9)
    worst = _every_crossing_on_a_curve(ch, [PlatoonModel("twoway", delay=d) for d in delays], delays, 3.0)
    assert worst < TOL


def test_ring_curve_points_are_roots_of_the_engines_matrix(ring_delay_chart):
    ch = ring_delay_chart
    arr = ch.arrangement
    for c in ch.curves:
        for k in np.linspace(0, len(c.x) - 1, 5).astype(int):
            ring = LinearRing(PlatoonModel("twoway", delay=float(c.x[k])), arr)
            assert residual(ring, 1j * c.omega[k], c.theta, 22.0, float(c.y[k])) < 1e-10


def test_ring_region_counts_equal_spectral_root_counts(ring_delay_chart):
    # an independent count: the rightmost roots of every mode (spectral discretization + Newton)
    ch = ring_delay_chart
    cells = ch.ring_vehicles // ch.arrangement.size
    stable = 0
    assert all(r.consistent for r in ch.regions)
    for r in sorted(ch.regions, key=lambda r: -r.area)[:3]:
        ring = LinearRing(PlatoonModel("twoway", delay=r.point[0]), ch.arrangement)
        total = 0
        for th in ring_modes(cells):
            roots = mode_roots(ring, th, 22.0, r.point[1], count=8).roots
            assert np.sum(roots.real > 0) < roots.size  # every unstable root among those found
            total += int(np.sum(roots.real > 0)) * (1 if th in (0.0, np.pi) or np.isclose(th, np.pi) else 2)
        assert total == r.unstable_roots, r
        stable += r.stable
    assert stable == 1 and 0.3 < ch.stable_fraction() < 0.9


def test_ring_delay_chart_passes_turning_points(ring_delay_chart):
    # a curve whose delay turns back along it (a turning point of the projection) is traced
    # through to the chart's edges
    turning = [c for c in ring_delay_chart.curves if np.ptp(np.sign(np.diff(c.x))) > 0]
    assert turning and all(c.ends == ("edge", "edge") for c in turning)


def test_ring_p_chart_has_every_crossing_of_the_engine():
    ch = stability_chart(PlatoonModel("twoway", delay=0.5), CELL, "p", "a", x_range=(0.0, 1.5),
                         y_range=(0.0, 3.0), ring_vehicles=20, resolution=100)
    assert ch.certified
    ps = np.linspace(0.05, 1.45, 8)
    worst = _every_crossing_on_a_curve(ch, [PlatoonModel("twoway", delay=0.5, p=p) for p in ps], ps, 3.0)
    assert worst < TOL


def test_ring_two_delays_chart_against_count_changes():
    # on lines t_df = 1 and t_db = 1 the count of unstable roots (argument principle) changes
    # exactly where a root crosses: each change, bisected to 1e-10, is on a traced curve
    ch = stability_chart(PlatoonModel("twoway"), CELL, "t_df", "t_db", a=0.6, ring_vehicles=20, resolution=100)
    assert ch.certified and ch.x.name == "delay" and ch.y.name == "delay_bwd"
    modes = ring_modes(5)

    def count(tf, tb):
        ring = LinearRing(PlatoonModel("twoway", delay=tf, delay_bwd=tb), CELL)
        return NeutralSolver(ring, modes, 5.0).unstable_roots(22.0, 0.6)

    checked = 0
    grid = np.linspace(0.0, 2.0, 11)
    for along, fixed in (("y", 1.0), ("x", 1.0)):  # the line t_df = 1, then t_db = 1
        line = (lambda t, f=fixed: count(f, t)) if along == "y" else (lambda t, f=fixed: count(t, f))
        c = [line(t) for t in grid]
        for k in np.flatnonzero(np.diff(c)):
            lo, hi, c_lo = grid[k], grid[k + 1], c[k]
            while hi - lo > 1e-10:  # the grid boundary, bisected
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if line(mid) == c_lo else (lo, mid)
            x, y = (fixed, 0.5 * (lo + hi)) if along == "y" else (0.5 * (lo + hi), fixed)
            assert _near_curve(ch, x, y, along=along) < TOL
            checked += 1
    assert checked >= 3


# -- the continuum against the (h, a) map ---------------------------------------------------------

@pytest.fixture(scope="module")
def continuum_h_chart():
    return stability_chart(PlatoonModel("twoway", delay=1.0), CELL, "h", "a", x_range=(12.0, 32.0), resolution=80,
                           slices=3)


def test_continuum_h_chart_with_delay_against_the_map(continuum_h_chart):
    ch = continuum_h_chart
    assert ch.certified
    assert {c.kind for c in ch.curves} >= {"fold", "longwave"}
    hs = np.linspace(13.0, 31.0, 7)
    sm = _map(PlatoonModel("twoway", delay=1.0), CELL, headways=hs)
    checked = 0
    for pt in sm.curves[0].points:
        assert pt.certified
        for b in pt.stable_a.boundaries:
            if b < ch.y.start or b >= ch.y.stop:
                continue
            assert _near_curve(ch, pt.h, b) < TOL, (pt.h, b)
            checked += 1
    assert checked >= 5


def test_continuum_delay_chart_against_the_map():
    model = PlatoonModel("twoway")
    ch = stability_chart(model, CELL, "delay", "a", resolution=100)
    assert ch.certified
    kinds = {c.kind for c in ch.curves}
    assert kinds >= {"fold", "longwave"} and ch.regions
    checked = 0
    for d in (0.3, 0.9, 1.3):
        pt = _map(dataclasses.replace(model, delay=d), CELL, headways=[22.0]).curves[0].points[0]
        for b in pt.stable_a.boundaries:
            assert _near_curve(ch, d, b) < TOL, (d, b)
            checked += 1
        # the chart's stable region is where the map is stable, on both sides of each boundary
        for a_ in (0.5 * pt.stable_a.boundaries[0], 0.5 * (pt.stable_a.boundaries[0] + ch.y.stop)):
            j = int((a_ - ch.y.start) / (ch.y.stop - ch.y.start) * ch.raster.shape[0])
            i = int((d - ch.x.start) / (ch.x.stop - ch.x.start) * ch.raster.shape[1])
            assert ch.regions[ch.raster[j, i]].stable == bool(pt.stable_a.contains([a_])[0])
    assert checked == 3


def test_continuum_fold_points_are_stationary_crossings(continuum_h_chart):
    # on an envelope curve the crossing is stationary in theta: neighbouring mode angles cross
    # on one side only (a is extremal there)
    fold = next(c for c in continuum_h_chart.curves if c.kind == "fold")
    k = len(fold.x) // 2
    h, a_c, th, om = fold.x[k], fold.y[k], fold.thetas[k], fold.omega[k]
    solver = NeutralSolver(LinearRing(PlatoonModel("twoway", delay=1.0), CELL), [th], 5.0)
    a_th = [solver.crossing_at(h, t, om, a_c) for t in (th - 1e-3, th, th + 1e-3)]
    assert abs(a_th[1][1] - a_c) < 1e-9
    assert np.sign(a_th[0][1] - a_c) == np.sign(a_th[2][1] - a_c)  # both below, or both above


@pytest.mark.slow
def test_continuum_law_parameter_chart_against_the_map():
    model = PlatoonModel("twoway", delay=0.5)
    ch = stability_chart(model, CELL, "v_f", "a", resolution=100)
    assert ch.certified
    for vf in (12.0, 20.0, 28.0):
        m = dataclasses.replace(model, base=ovm(CosineOVF(v_f=vf)))
        pt = _map(m, CELL, headways=[22.0]).curves[0].points[0]
        for b in pt.stable_a.boundaries:
            assert _near_curve(ch, vf, b) < TOL


@pytest.mark.slow
def test_ring_reaction_time_chart_has_every_crossing_of_the_engine():
    ch = stability_chart(PlatoonModel("ovm"), Arrangement.uniform(1), "reaction_delay", "a", x_range=(0.0, 1.0),
                         ring_vehicles=10, resolution=120)
    taus = np.linspace(0.05, 0.95, 5)
    worst = _every_crossing_on_a_curve(ch, [PlatoonModel("ovm", reaction_delay=t) for t in taus], taus, 5.0)
    assert worst < TOL and ch.certified


# -- output ---------------------------------------------------------------------------------------

def test_json_and_csv_contract(ring_delay_chart):
    import json

    d = json.loads(ring_delay_chart.to_json())
    assert set(d) >= {"model", "version", "x", "y", "curves", "regions", "certified"}
    assert d["x"]["name"] == "delay" and d["x"]["range"] == [0.0, 2.0] and d["y"]["name"] == "a"
    c = d["curves"][0]
    assert set(c) >= {"theta", "kind", "points"} and set(c["points"][0]) >= {"x", "y", "omega"}
    r = d["regions"][0]
    assert len(r["point"]) == 2 and isinstance(r["unstable_roots"], int)
    rows = ring_delay_chart.to_csv().splitlines()
    assert rows[0] == "curve,kind,delay,a,omega,theta"
    assert len(rows) == 1 + sum(len(c.x) for c in ring_delay_chart.curves)
    # a curve is open for more keys (the Hopf analysis adds its own)
    curve = dataclasses.replace(ring_delay_chart.curves[0], extra={"hopf": {"criticality": "sub"}})
    assert isinstance(curve, ChartCurve) and curve.to_dict()["hopf"] == {"criticality": "sub"}


def test_plot_shades_the_stable_region(ring_delay_chart, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from stability.chart import CHART_STYLE, plot_stability_chart

    ax = plot_stability_chart(ring_delay_chart)
    img = ax.get_images()[0].get_array()
    assert 0.3 < float(np.mean(~np.ma.getmaskarray(img) & (np.ma.filled(img, 0) == 1))) < 0.9
    assert len(ax.get_lines()) >= len(ring_delay_chart.curves)
    ax.figure.savefig(tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 5000 and CHART_STYLE["stable"]


def test_continuum_label_grid_is_the_maps(monkeypatch):
    # the long-wave limit takes over below the smallest angle of the map's grid of modes
    from stability.chart import _Builder

    seen = {}
    real = _Builder.__init__

    def spy(self, *a, **k):
        real(self, *a, **k)
        seen["theta_min"] = self.theta_min

    monkeypatch.setattr(_Builder, "__init__", spy)
    stability_chart(PlatoonModel("twoway"), CELL, "delay", "a", x_range=(0.0, 0.2), y_range=(2.0, 3.0),
                    slices=2, resolution=20)
    assert seen["theta_min"] == continuum_modes(64)[1]


# -- the continuation itself, on curves whose shape is known ----------------------------------------

def _synthetic(residual):
    from stability.chart import _Problem

    return _Problem(residual, np.zeros(3), np.ones(3), box=(1, 2))


def test_continuation_passes_a_cusp_of_the_projection():
    # (x, y) = (0.5 + w^2, 0.5 + w^3): a cusp at w = 0 in the chart, smooth in (w, x, y)
    from stability.chart import _trace

    prob = _synthetic(lambda U: np.stack((U[:, 1] - 0.5 - U[:, 0] ** 2, U[:, 2] - 0.5 - U[:, 0] ** 3), axis=-1))
    tr = _trace(prob, np.array([0.3, 0.59, 0.527]))
    w, x, y = tr.z.T
    assert tr.ends == ("edge", "edge") and w.min() < -0.5 and w.max() > 0.5  # through the cusp, both ways
    assert np.min(np.hypot(x - 0.5, y - 0.5)) < 1e-3  # it reaches the cusp point
    np.testing.assert_allclose(x, 0.5 + w**2, atol=1e-9)
    np.testing.assert_allclose(y, 0.5 + w**3, atol=1e-9)


def test_continuation_turns_back_and_closes_loops():
    from stability.chart import _trace

    # a turning point of x along the curve: x = 0.9 - (y - 0.5)^2, the frequency along for the ride
    prob = _synthetic(lambda U: np.stack((U[:, 1] - 0.9 + (U[:, 2] - 0.5) ** 2, U[:, 0] - U[:, 2]), axis=-1))
    tr = _trace(prob, np.array([0.1, 0.9 - 0.16, 0.1]))
    assert tr.ends == ("edge", "edge") and tr.z[:, 1].max() == pytest.approx(0.9, abs=1e-4)
    assert np.ptp(np.sign(np.diff(tr.z[:, 1]))) == 2  # x increases, then decreases
    # a closed curve: a circle, its frequency a function of x
    prob = _synthetic(lambda U: np.stack(((U[:, 1] - 0.5) ** 2 + (U[:, 2] - 0.5) ** 2 - 0.09,
                                          U[:, 0] - (U[:, 1] - 0.5)), axis=-1))
    tr = _trace(prob, np.array([0.3, 0.8, 0.5]))
    assert tr.ends == ("loop", "loop")
    r = np.hypot(tr.z[:, 1] - 0.5, tr.z[:, 2] - 0.5)
    np.testing.assert_allclose(r, 0.3, atol=1e-9)
    ang = np.unwrap(np.arctan2(tr.z[:, 2] - 0.5, tr.z[:, 1] - 0.5))
    assert abs(ang[-1] - ang[0]) == pytest.approx(2 * np.pi, abs=1e-6)  # once around


def test_crossing_curves_are_both_traced(ring_delay_chart):
    # curves of different modes cross in the chart: each is traced through the crossing
    from itertools import combinations

    crossings = 0
    for c1, c2 in combinations([c for c in ring_delay_chart.curves if c.kind == "mode"], 2):
        if c1.theta == c2.theta:
            continue
        xs = np.linspace(max(c1.x.min(), c2.x.min()), min(c1.x.max(), c2.x.max()), 41)[1:-1]
        y1 = [min((p["y"] for p in ring_delay_chart.locate(c1, x=x)), default=np.nan) for x in xs]
        y2 = [min((p["y"] for p in ring_delay_chart.locate(c2, x=x)), default=np.nan) for x in xs]
        d = np.array(y1) - np.array(y2)
        crossings += int(np.sum(np.sign(d[:-1]) * np.sign(d[1:]) < 0))
    assert crossings >= 1
    assert all(c.ends == ("edge", "edge") for c in ring_delay_chart.curves)
