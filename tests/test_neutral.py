"""Neutral stability against independent computations."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from reference import stable_intervals_full
from stability import Arrangement, CosineOVF, LinearRing, PlatoonModel, parse_arrangement
from stability.neutral import NeutralSolver
from stability.roots import rightmost_root, ring_modes


def solve(model, arrangement, M, h, a_max=4.0, **kw):
    ring = LinearRing(model, arrangement)
    return NeutralSolver(ring, ring_modes(M // arrangement.size), a_max, **kw).solve([h])[0]


@pytest.mark.parametrize(
    "connection, cell, M, h, p",
    [
        ("ovm", "1", 60, 22.0, 0.3),
        ("none", "3", 60, 18.0, 0.3),
        ("none", "5", 60, 27.0, 0.3),
        ("front", "2", 60, 15.0, 0.3),
        ("twoway", "4", 60, 22.0, 0.3),
        ("twoway", "4", 64, 12.0, 0.8),
        ("twoway", "1c", 60, 30.0, 0.2),
        ("none", "6,1,1", 64, 22.0, 0.3),
        ("twoway", "3,1", 60, 20.0, 0.5),
        ("none", "6x8,1x16", 64, 22.0, 0.3),  # one 64-vehicle cell: the argument principle must
                                               # sample finely enough for 2n pi of phase
    ],
)
def test_finite_ring_matches_full_unreduced_system(connection, cell, M, h, p):
    """Every boundary of the reduced per-mode computation equals the full 2M x 2M system's."""
    model = PlatoonModel(connection, p=p)
    arr = parse_arrangement(cell)
    st_ = solve(model, arr, M, h)
    grid, g, edges = stable_intervals_full(model, arr, M, h, 4.0)
    ends = [x for iv in st_.intervals for x in iv if x not in (0.0, None)]
    assert len(ends) == len(edges)
    np.testing.assert_allclose(ends, edges, rtol=1e-6)
    # stability on the scan grid agrees point by point
    for a, rate in zip(grid, g):
        inside = any(lo < a and (hi is None or a < hi) for lo, hi in st_.intervals)
        if min(abs(a - e) for e in edges or [np.inf]) > 1e-6:
            assert inside == (rate < 0)


@settings(max_examples=25, deadline=None)
@given(h=st.floats(8.0, 36.0), M=st.integers(3, 200))
def test_ovm_ring_closed_form(h, M):
    """OVM ring of M cars: mode k is stable iff a > 2 V' cos^2(pi k / M); the longest wave decides."""
    V = CosineOVF()
    s = solve(PlatoonModel("ovm"), Arrangement.uniform(1), M, h, a_max=5.0)
    expected = 2 * float(V.derivative(h)) * np.cos(np.pi / M) ** 2
    assert s.critical_a == pytest.approx(expected, rel=1e-10)
    assert s.intervals == [(s.critical_a, None)]


@pytest.mark.parametrize("delay, h", [(0.35, 12.0), (0.8, 22.0), (1.2, 18.0), (1.6, 22.0), (2.0, 26.0)])
def test_delayed_boundaries_against_rightmost_roots(delay, h):
    """With exact delays, each boundary separates rightmost roots of opposite sign (spectral
    discretization + Newton, an independent route to the spectrum)."""
    model = PlatoonModel("twoway", delay=delay)
    arr = Arrangement.uniform(4)
    ring = LinearRing(model, arr)
    modes = ring_modes(10)
    s = NeutralSolver(ring, modes, 5.0).solve([h])[0]
    ends = sorted({x for iv in s.intervals for x in iv if x not in (0.0, None)})
    for e in ends:
        below = rightmost_root(ring, h, e * (1 - 1e-5), modes, nodes=24).growth_rate
        above = rightmost_root(ring, h, e * (1 + 1e-5), modes, nodes=24).growth_rate
        assert below * above < 0
    probes = np.linspace(0.1, 5.0, 6)
    for a in probes:
        inside = any(lo < a and (hi is None or a < hi) for lo, hi in s.intervals)
        rate = rightmost_root(ring, h, a, modes, nodes=24).growth_rate
        if abs(rate) > 1e-7:
            assert inside == (rate < 0), (h, a, rate)


@pytest.mark.parametrize("cell, M", [("2", 20), ("3,1", 24)])
def test_remote_only_delay(cell, M):
    """Delay on the remote vehicle's position only: non-uniform steady state, per-term
    linearization, the generic branch computation; checked against rightmost-root signs."""
    model = PlatoonModel("twoway", delay=0.5, delay_target="remote")
    arr = parse_arrangement(cell)
    ring = LinearRing(model, arr)
    modes = ring_modes(M // arr.size)
    s = NeutralSolver(ring, modes, 3.0).solve([22.0])[0]
    assert s.intervals
    for a in np.linspace(0.1, 3.0, 8):
        inside = any(lo < a and (hi is None or a < hi) for lo, hi in s.intervals)
        rate = rightmost_root(ring, 22.0, a, modes, nodes=24).growth_rate
        if abs(rate) > 1e-7:
            assert inside == (rate < 0), (a, rate)
    for e in (x for iv in s.intervals for x in iv if x not in (0.0, None)):
        assert rightmost_root(ring, 22.0, e * (1 - 1e-5), modes).growth_rate * \
            rightmost_root(ring, 22.0, e * (1 + 1e-5), modes).growth_rate < 0


def test_reaction_time_ovm_has_a_closed_stable_window():
    """Bando et al. 1998: with a reaction time the OVM is stable only on a bounded window of a."""
    model = PlatoonModel("ovm", reaction_delay=0.3)
    arr = Arrangement.uniform(1)
    ring = LinearRing(model, arr)
    modes = ring_modes(60)
    s = NeutralSolver(ring, modes, 8.0).solve([30.0])[0]
    assert len(s.intervals) == 1
    lo, hi = s.intervals[0]
    assert hi is not None and 0 < lo < hi < 8.0
    for a, sign in ((lo * 0.999, 1), ((lo + hi) / 2, -1), (hi * 1.001, 1)):
        assert np.sign(rightmost_root(ring, 30.0, a, modes).growth_rate) == sign


def test_pade_and_exact_agree_and_taylor_differs():
    model = PlatoonModel("twoway", delay=0.8)
    arr = Arrangement.uniform(4)
    exact = solve(model, arr, 120, 22.0, a_max=5.0).critical_a
    errs = [abs(solve(model, arr, 120, 22.0, a_max=5.0, method=f"pade:{K}").critical_a - exact) for K in (1, 2, 4, 6)]
    assert errs[-1] < 1e-8 * exact
    assert all(e2 <= e1 * 1.01 + 1e-13 for e1, e2 in zip(errs, errs[1:]))
    taylor = solve(model, arr, 120, 22.0, a_max=5.0, method="taylor").critical_a
    assert abs(taylor - exact) > 1e-3


def test_bad_inputs():
    ring = LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1))
    with pytest.raises(ValueError, match="a_max"):
        NeutralSolver(ring, ring_modes(10), -1.0)
    with pytest.raises(ValueError, match="modes"):
        NeutralSolver(ring, [4.0], 1.0)


# -- completeness and certification (issue 9) ---------------------------------------------------

def _full_growth(model, arr, M, h):
    from reference import FullSystem

    return FullSystem(model, arr, M, h).growth_rate


@pytest.mark.parametrize("a_max", [5.0, 1000.0, 3000.0, 1e4])
def test_boundary_does_not_depend_on_a_max(a_max):
    """Two-way N = 4 on 120 vehicles: the crossing search's grid no longer scales with a_max;
    the boundary separates growth and decay of the full unreduced 240 x 240 system."""
    model, arr = PlatoonModel("twoway"), Arrangement.uniform(4)
    s = solve(model, arr, 120, 22.0, a_max=a_max)
    assert s.certified and len(s.intervals) == 1 and s.intervals[0][1] is None
    lo = s.intervals[0][0]
    growth = _full_growth(model, arr, 120, 22.0)
    assert growth(lo * (1 - 1e-5)) > 0 > growth(lo * (1 + 1e-5))
    for a in np.geomspace(lo * 1.01, a_max, 5):
        assert growth(a) < 0


@pytest.mark.parametrize("connection, cell, M, h", [
    ("none", "2", 120, 22.0),        # the ring's longest wave was missed at the defaults
    ("none", "5,5", 20, 9.699),      # repeated branches (identical platoons) cross together
    ("front", "6,3,4", 52, 25.52),   # two branches crossing between the same grid points
    ("twoway", "4,2", 24, 22.0),     # mixed two-way cells used to hang (symbolic long-wave)
    ("none", "1", 120, 7.001),       # V' ~ 1e-4 near the end of the headway range
    ("none", "3", 60, 36.999),       # V' ~ 3e-4 at the other end
    ("none", "8x10,1x40", 120, 22.0),  # a whole ring as one 120-vehicle cell
])  # V' ~ 1e-7 is below the finite-difference Jacobian's resolution: closed form below
def test_reported_boundaries_against_full_system(connection, cell, M, h):
    model, arr = PlatoonModel(connection), parse_arrangement(cell)
    s = solve(model, arr, M, h, a_max=5.0)
    assert s.certified
    growth = _full_growth(model, arr, M, h)
    ends = [x for iv in s.intervals for x in iv if x not in (0.0, None)]
    assert ends
    for e in ends:
        assert growth(e * (1 - 1e-5)) * growth(e * (1 + 1e-5)) < 0
    assert growth(0.5 * (s.intervals[-1][0] + 5.0)) < 0


def test_ovm_ring_edge_of_headway_range_closed_form():
    """V'(h) ~ 1e-7: the boundary 2 V' cos^2(pi/M) is found, scaled with V', not with a_max."""
    V = CosineOVF()
    for h in (7.000001, 7.001, 36.999):
        s = solve(PlatoonModel("ovm"), Arrangement.uniform(1), 120, h, a_max=1e4)
        expected = 2 * float(V.derivative(h)) * np.cos(np.pi / 120) ** 2
        assert s.certified and s.critical_a == pytest.approx(expected, rel=1e-9)


def test_unstable_roots_at_a_max_counts_both_twin_modes():
    """The count is over the ring's every mode: theta and -theta (conjugate roots) both."""
    model, arr = PlatoonModel("none"), Arrangement.uniform(3)
    ring = LinearRing(model, arr)
    a_max = 0.5   # below Theorem 1's boundary at h = 22: unstable
    s = NeutralSolver(ring, ring_modes(10), a_max).solve([22.0])[0]
    full = np.linalg.eigvals(__import__("reference").full_jacobian(model, arr, 30, 22.0, a_max))
    full = np.delete(full, np.argmin(np.abs(full)))
    assert s.unstable_at_a_max == int(np.sum(full.real > 1e-9)) > 0


def test_a_missed_crossing_is_reported_uncertified(monkeypatch):
    """Certification is independent of the crossing search: with crossings withheld from one
    mode, the counts disagree and the point is marked uncertified (never silently wrong)."""
    model, arr = PlatoonModel("none"), Arrangement.uniform(2)
    ring = LinearRing(model, arr)
    solver = NeutralSolver(ring, ring_modes(60), 5.0)
    scan = solver._scan

    def drop_mode_one(mi, *args):
        out = scan(mi, *args)
        return tuple(x[:0] for x in out) if mi == 1 else out

    monkeypatch.setattr(solver, "_scan", drop_mode_one)
    s = solver.solve([22.0])[0]
    assert not s.certified


def test_stabmap_exit_status_3_when_uncertified(monkeypatch, capsys):
    import json

    from stability import cli

    monkeypatch.setattr(NeutralSolver, "_scan", lambda self, mi, *a: tuple(np.zeros(0) for _ in range(6)))
    code = cli.main(["--model", "none", "--N", "2", "--h", "22", "--ring-vehicles", "120",
                     "--format", "json", "--no-plot", "--quiet"])
    out = json.loads(capsys.readouterr().out)
    assert code == 3
    assert out["certified"] is False and out["curves"][0]["points"][0]["certified"] is False


def test_delay_without_connection_has_no_effect_on_a_whole_ring():
    """No connection: a communication delay acts on nothing, so the whole ring given as one
    cell (4x30) equals the ring of cells of 4, with or without the delay."""
    whole = solve(PlatoonModel("none", delay=0.5), parse_arrangement("4x30"), 120, 22.0, a_max=5.0)
    cells = solve(PlatoonModel("none"), Arrangement.uniform(4), 120, 22.0, a_max=5.0)
    assert whole.certified and cells.certified
    assert whole.intervals[0][1] is None and len(whole.intervals) == 1
    assert whole.critical_a == pytest.approx(cells.critical_a, rel=1e-9)


def test_stability_map_to_xarray_against_its_points_and_the_full_system(tmp_path):
    """The Dataset is the map laid out over (delay, h); its boundaries are the full system's."""
    import xarray as xr

    from stability import stability_map
    from stability.intervals import StableIntervals

    model, arr, M = PlatoonModel("twoway", p=0.3), parse_arrangement("4"), 40
    hs, a_max = [12.0, 20.0, 30.0], 4.0
    sm = stability_map(model, arr, delays=[0.0, 0.4], headways=hs, ring_vehicles=M, a_max=a_max)
    ds = sm.to_xarray()
    assert ds["critical_a"].dims == ("delay", "h") and ds["stable_lo"].dims == ("delay", "h", "interval")
    assert ds["delay"].values.tolist() == [0.0, 0.4] and ds["h"].values.tolist() == hs
    assert ds["delay_bwd"].values.tolist() == [0.0, 0.4] and ds["V_prime"].dims == ("h",)
    assert ds.attrs["a_max"] == a_max and ds.attrs["ring_vehicles"] == M and ds.attrs["continuum"] == "false"
    assert np.isfinite(ds["theorem"]).all() and np.isnan(ds["wilson_ward"]).all()  # Theorem 2 applies
    for d, curve in enumerate(sm.curves):
        for k, pt in enumerate(curve.points):
            at = ds.isel(delay=d, h=k)
            crit = float(at["critical_a"])
            assert (np.isnan(crit) and pt.critical_a is None) or crit == pt.critical_a
            n = int(at["n_intervals"])
            back = StableIntervals(zip(at["stable_lo"].values[:n], at["stable_hi"].values[:n]), a_max)
            assert back == pt.stable_a and np.isnan(at["stable_lo"].values[n:]).all()
            assert bool(at["certified"]) == pt.certified
            assert int(at["unstable_roots_at_a_max"]) == pt.unstable_at_a_max
            for name, val in (("theorem", pt.theorem), ("longwave", pt.longwave), ("wilson_ward", pt.wilson_ward)):
                assert (np.isnan(float(at[name])) and val is None) or float(at[name]) == val
    # independently: the lowest boundary without delay is the first sign change of the full
    # 2M x 2M system's growth rate
    for h in hs:
        _, _, edges = stable_intervals_full(model, arr, M, h, a_max)
        low = float(ds["lowest_boundary"].sel(delay=0.0, h=h))
        if edges:
            assert low == pytest.approx(edges[0], rel=1e-6)
        else:
            assert np.isnan(low)
    # netCDF-ready as it is
    ds.to_netcdf(tmp_path / "map.nc", engine="h5netcdf")
    with xr.open_dataset(tmp_path / "map.nc", engine="h5netcdf") as back:
        xr.testing.assert_identical(back.load(), ds)
