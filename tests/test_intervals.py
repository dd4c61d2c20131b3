"""StableIntervals: set operations against brute force on points, the JSON form, list compatibility."""

import json
import pickle

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from stability.intervals import StableIntervals

A_MAX = (1.0, 2.5, 5.0)


@st.composite
def interval_sets(draw, a_max=None):
    """Random valid sets: ends on a coarse grid (ties, touching intervals, ends at a_max) or
    arbitrary floats; the last interval sometimes open-ended."""
    top = draw(st.sampled_from(A_MAX)) if a_max is None else a_max
    if draw(st.booleans()):
        ends = draw(st.lists(st.integers(0, 20).map(lambda k: k * top / 20), max_size=8))
    else:
        ends = draw(st.lists(st.floats(0.0, top, allow_nan=False), max_size=8))
    ends = sorted(set(ends))
    pairs, i = [], 0
    while i + 1 < len(ends):
        pairs.append((ends[i], ends[i + 1]))
        i += draw(st.sampled_from([1, 2]))  # 1: the next interval starts where this one ends
    if pairs and draw(st.booleans()):
        pairs[-1] = (pairs[-1][0], None)
    return StableIntervals(pairs, top)


def brute(pairs, a_max, x):
    """Stability of ``a = x`` straight from the definition (open intervals; None: up to a_max)."""
    return any(lo < x < hi if hi is not None else lo < x <= a_max for lo, hi in pairs)


def probe_points(sets, extra=()):
    """Every end, its neighbours, a grid beyond a_max, and the given points."""
    pts = [0.0, *extra]
    for s in sets:
        for lo, hi in s:
            for e in (lo, s.a_max if hi is None else hi):
                pts += [e, np.nextafter(e, -np.inf), np.nextafter(e, np.inf)]
        pts += list(np.linspace(0, 1.2 * s.a_max, 61))
    return np.array(pts)


@settings(max_examples=300, deadline=None)
@given(s=interval_sets(), xs=st.lists(st.floats(-1.0, 7.0, allow_nan=False), max_size=20))
def test_contains_equals_brute_force(s, xs):
    pts = probe_points([s], xs)
    got = s.contains(pts)
    assert got.dtype == bool and got.shape == pts.shape
    assert got.tolist() == [brute(list(s), s.a_max, x) for x in pts]
    assert all(s.contains(float(x)) == g for x, g in zip(pts[:10], got[:10]))  # scalar form


@settings(max_examples=300, deadline=None)
@given(data=st.data(), xs=st.lists(st.floats(-1.0, 7.0, allow_nan=False), max_size=20))
def test_intersection_is_commutative_and_the_set_intersection(data, xs):
    top = data.draw(st.sampled_from(A_MAX))
    a, b = data.draw(interval_sets(top)), data.draw(interval_sets(top))
    ab, ba = a.intersect(b), b.intersect(a)
    assert ab == ba and ab.a_max == top
    pts = probe_points([a, b], xs)
    assert ab.contains(pts).tolist() == (a.contains(pts) & b.contains(pts)).tolist()
    # a plain list of pairs is read with the set's range
    assert a.intersect(list(b)) == ab
    assert a.intersect(a) == a and a.intersect(StableIntervals([], top)).empty


@settings(max_examples=200, deadline=None)
@given(a=interval_sets(), b=interval_sets(), xs=st.lists(st.floats(-1.0, 7.0, allow_nan=False), max_size=20))
def test_intersection_over_two_ranges_is_within_the_smaller(a, b, xs):
    ab = a.intersect(b)
    top = min(a.a_max, b.a_max)
    assert ab == b.intersect(a) and ab.a_max == top
    # the top itself is where "up to a_max" is not told from an end at a_max (documented)
    pts = [x for x in probe_points([a, b], xs) if x != top]
    assert ab.contains(pts).tolist() == (a.contains(pts) & b.contains(pts)).tolist()


@settings(max_examples=300, deadline=None)
@given(data=st.data(), xs=st.lists(st.floats(-1.0, 7.0, allow_nan=False), max_size=20))
def test_union_is_commutative_and_the_set_union(data, xs):
    top = data.draw(st.sampled_from(A_MAX))
    a, b = data.draw(interval_sets(top)), data.draw(interval_sets(top))
    u = a.union(b)
    assert u == b.union(a) and u.a_max == top
    pts = probe_points([a, b], xs)
    assert u.contains(pts).tolist() == (a.contains(pts) | b.contains(pts)).tolist()
    with pytest.raises(ValueError, match="one range"):
        a.union(StableIntervals([], top * 2))


@settings(max_examples=300, deadline=None)
@given(s=interval_sets())
def test_json_round_trip_and_the_printed_form(s):
    data = s.to_json()
    assert isinstance(data, list) and all(isinstance(x, list) and len(x) == 2 for x in data)
    assert StableIntervals.from_json(data, s.a_max) == s
    text = json.dumps(data)
    assert StableIntervals.from_json(text, s.a_max) == s
    assert json.loads(text) == [[lo, hi] for lo, hi in s]  # what stabmap prints: null for a_max
    assert pickle.loads(pickle.dumps(s)) == s and hash(pickle.loads(pickle.dumps(s))) == hash(s)


@settings(max_examples=300, deadline=None)
@given(s=interval_sets(), xs=st.lists(st.floats(0.0, 5.0, allow_nan=False), max_size=30))
def test_critical_a_is_the_lowest_a_stable_up_to_a_max(s, xs):
    crit = s.critical_a
    if crit is None:
        assert not s.contains(s.a_max)
        return
    assert s.contains(s.a_max) and not s.contains(crit)
    above = [x for x in [*xs, *np.linspace(crit, s.a_max, 50)] if crit < x <= s.a_max]
    # everything above crit is stable, crit itself is not (asserted above): no lower a works
    assert s.contains(np.array(above)).all()


@settings(max_examples=200, deadline=None)
@given(s=interval_sets())
def test_behaves_like_the_list_of_tuples(s):
    pairs = list(s)
    assert s == pairs and s == tuple(pairs) and len(s) == len(pairs)
    assert all(s[k] == pairs[k] for k in range(len(pairs)))
    assert bool(s) == bool(pairs) and s.empty == (not pairs)
    assert s[1:] == pairs[1:] and isinstance(s[1:], StableIntervals)
    if pairs:
        assert s[-1] == pairs[-1]
        lo, hi = s[-1]
        assert (s.critical_a == lo) == (hi is None)
    arr = s.to_array()
    assert arr.shape == (len(pairs), 2)
    assert arr.tolist() == [[lo, s.a_max if hi is None else hi] for lo, hi in pairs]
    assert list(s.boundaries) == [x for p in pairs for x in p if x not in (0.0, None)]


def test_normalisation_and_validation():
    s = StableIntervals([(0.5, 1.0), (np.float64(2.0), 5.0)], a_max=5.0)
    assert s == [(0.5, 1.0), (2.0, None)] and s.critical_a == 2.0
    assert all(type(x) is float for p in s for x in p if x is not None)
    assert StableIntervals([(1.0, 7.0)], 5.0) == [(1.0, None)]       # beyond the top: to a_max
    assert StableIntervals([(1.0, 1.0), (6.0, None)], 5.0).empty      # empty within (0, a_max]
    assert StableIntervals([(0.0, 1.0), (1.0, 2.0)], 5.0) == [(0.0, 1.0), (1.0, 2.0)]  # touching
    assert not StableIntervals([(0.0, 1.0), (1.0, 2.0)], 5.0).contains(1.0)
    assert StableIntervals([(0.0, None)]).contains(1e9)              # top unknown: unbounded
    assert StableIntervals.everything(2.0) == [(0.0, None)]
    assert StableIntervals([(1.0, None)], 5.0) != StableIntervals([(1.0, None)], 4.0)
    assert StableIntervals([(1.0, 2.0)], 5.0) != [(1.0, 3.0)] and StableIntervals([], 5.0) != 3
    for bad, match in [([(2.0, 1.0)], "lo > hi"), ([(-1.0, 1.0)], ">= 0"),
                       ([(0.0, float("nan"))], "finite"), ([(0.0, 2.0), (1.0, 3.0)], "disjoint"),
                       ([(0.0, None), (1.0, 2.0)], "last"), ([(1.0,)], "pair")]:
        with pytest.raises(ValueError, match=match):
            StableIntervals(bad, 5.0)
    with pytest.raises(ValueError, match="a_max"):
        StableIntervals([], 0.0)
    assert repr(s) == "StableIntervals([(0.5, 1.0), (2.0, None)], a_max=5.0)"


def test_engine_results_carry_stable_intervals():
    """The solver, the map and the mixed-ring scan return the type, with their range's top."""
    from stability import Arrangement, LinearRing, PlatoonModel, stability_map
    from stability.mixed import stable_intervals
    from stability.neutral import NeutralSolver, StableSet
    from stability.roots import ring_modes

    ring = LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1))
    st_ = NeutralSolver(ring, ring_modes(40), a_max=4.0).solve([22.0])[0]
    assert isinstance(st_.intervals, StableIntervals) and st_.intervals.a_max == 4.0
    assert st_.critical_a == st_.intervals.critical_a is not None
    pt = stability_map(PlatoonModel("ovm"), Arrangement.uniform(1), headways=[22.0],
                       ring_vehicles=40, a_max=4.0).curves[0].points[0]
    assert isinstance(pt.stable_a, StableIntervals) and pt.stable_a == st_.intervals
    assert pt.to_dict()["stable_a"] == [[st_.critical_a, None]]
    iv = stable_intervals(PlatoonModel("ovm"), Arrangement.uniform(1), 22.0, a_max=4.0, cells=40, samples=10)
    assert isinstance(iv, StableIntervals) and iv.critical_a == pytest.approx(st_.critical_a, rel=1e-7)
    # a plain list still builds a StableSet (range top unknown)
    old = StableSet(22.0, [(1.0, None)])
    assert isinstance(old.intervals, StableIntervals) and old.critical_a == 1.0
