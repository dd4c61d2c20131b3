"""Design queries (stability.design, ``stabmap --solve-for``): each answer against the
one-dimensional (h, a) map at its ends, and against independent counts in between."""

import dataclasses
import inspect
import json

import numpy as np
import pytest

from stability import Arrangement, LinearRing, PlatoonModel
from stability.cli import main
from stability.criteria import theorem1
from stability.design import default_solve_range, solve_for
from stability.maps import stability_map
from stability.ovf import CosineOVF
from stability.roots import rightmost_root, ring_modes

CELL = Arrangement.uniform(4)


def _map_point(model, cell=CELL, **kw):
    if "hopf" in inspect.signature(stability_map).parameters:
        kw["hopf"] = False
    return stability_map(model, cell, headways=[22.0], **kw).curves[0].points[0]


def _ends_are_map_boundaries(res, model_at, a, **kw):
    """At each returned end the map has a boundary at the given a, and a is stable just inside
    the interval and unstable just outside."""
    assert res.boundaries
    for b in res.boundaries:
        pt = _map_point(model_at(b.value), **kw)
        assert min(abs(e - a) for e in pt.stable_a.boundaries) < 1e-6, (b, pt.stable_a)
        step = 1e-4 * (res.range[1] - res.range[0])
        inside = [v for v in (b.value - step, b.value + step)
                  if any(lo < v < (res.range[1] if hi is None else hi) for lo, hi in res.intervals)]
        outside = [v for v in (b.value - step, b.value + step) if v not in inside and res.range[0] <= v]
        for v, stable in [(v, True) for v in inside] + [(v, False) for v in outside]:
            assert bool(_map_point(model_at(v), **kw).stable_a.contains([a])[0]) is stable, (b, v)


def test_largest_tolerable_delay_on_a_ring_is_where_the_map_turns_unstable():
    res = solve_for("delay", PlatoonModel("twoway"), CELL, h=22.0, a=0.6, ring_vehicles=20)
    assert res.certified and res.range == default_solve_range("delay") and len(res.intervals) == 1
    lo, hi = res.intervals[0]
    assert lo == 0.0 and res.critical == hi and 0.5 < hi < 1.5
    _ends_are_map_boundaries(res, lambda d: PlatoonModel("twoway", delay=d), 0.6, ring_vehicles=20)


def test_largest_tolerable_delay_on_the_continuum():
    res = solve_for("delay", PlatoonModel("twoway"), CELL, h=22.0, a=0.6)
    assert res.certified and res.boundaries[0].kind == "fold"  # a band of modes: its envelope
    _ends_are_map_boundaries(res, lambda d: PlatoonModel("twoway", delay=d), 0.6)


def test_smoothing_factor_stable_set_need_not_be_a_half_line():
    # at a = 0.25 the ring is stable for p in an interval only: too much smoothing destabilizes
    res = solve_for("p", PlatoonModel("twoway", delay=0.5), CELL, a=0.25, ring_vehicles=20, value_range=(0.0, 3.0))
    assert res.certified and len(res.intervals) == 1
    lo, hi = res.intervals[0]
    assert 0.5 < lo < hi < 1.5 and res.critical == lo and len(res.boundaries) == 2
    _ends_are_map_boundaries(res, lambda p: PlatoonModel("twoway", delay=0.5, p=p), 0.25, ring_vehicles=20)


def test_sensitivity_is_the_map_itself():
    model = PlatoonModel("twoway", delay=0.8)
    res = solve_for("a", model, CELL, ring_vehicles=40)
    pt = _map_point(model, ring_vehicles=40)
    assert res.intervals == pt.stable_a and res.critical == pt.critical_a and res.certified == pt.certified


def test_smallest_platoon_size_against_theorem_1_and_the_roots():
    # no connection, a = 1: Theorem 1 says N >= 4 (2 N V' / ((N - 1)^2 + 1) < 1); the ring of
    # 60 vehicles takes the sizes that divide it, each checked by its rightmost root
    res = solve_for("N", PlatoonModel("none"), h=22.0, a=1.0, ring_vehicles=60, value_range=(1, 8))
    assert res.certified and res.critical == 4
    assert res.stable_values == (4, 5, 6) and res.intervals == ((4, 6),)
    assert "7, 8" in res.notes[0]  # sizes that do not divide 60
    slope = float(CosineOVF().derivative(22.0))
    for N in (1, 2, 3, 4, 5, 6):
        growth = rightmost_root(LinearRing(PlatoonModel("none"), Arrangement.uniform(N)), 22.0, 1.0,
                                ring_modes(60 // N)).growth_rate
        assert (growth < 0) == (N in res.stable_values)
        assert (theorem1(N, slope) < 1.0) == (N in res.stable_values)


def test_bad_queries_are_refused():
    with pytest.raises(ValueError, match="is empty"):
        solve_for("delay", PlatoonModel("twoway"), a=0.6, value_range=(1.0, 1.0))
    with pytest.raises(ValueError, match="unknown parameter 'h'"):
        solve_for("h", PlatoonModel("twoway"))
    with pytest.raises(ValueError, match="forward delay has no effect"):
        solve_for("delay", PlatoonModel("none"), a=0.6)
    with pytest.raises(ValueError, match="p has no effect"):
        solve_for("p", PlatoonModel("front"), a=0.6)


# -- stabmap --solve-for ----------------------------------------------------------------------------

def test_stabmap_json_keeps_the_map_keys_and_adds_solve_for(capsys):
    argv = ["--model", "twoway", "--N", "4", "--h", "22", "--ring-vehicles", "20", "--format", "json", "--quiet"]
    assert main([*argv, "--solve-for", "delay", "--a", "0.6"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert main([*argv, "--no-plot"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert set(d) == set(plain) | {"solve_for"}  # every key of a map, and one more
    q = d["solve_for"]
    assert q["parameter"] == "delay" and q["given"]["a"] == 0.6 and q["given"]["h"] == 22.0
    (lo, hi), = q["stable"]
    assert lo == 0.0 and q["critical"] == hi and q["boundaries"][0]["value"] == hi and q["certified"]
    ref = solve_for("delay", PlatoonModel("twoway"), CELL, a=0.6, ring_vehicles=20)
    assert hi == pytest.approx(ref.critical, abs=1e-12)


def test_stabmap_text_and_csv(capsys):
    argv = ["--model", "none", "--h", "22", "--ring-vehicles", "60", "--solve-for", "N", "--a", "1", "--solve-range",
            "1", "6", "--quiet"]
    assert main(argv) == 0
    assert "smallest stable N: 4" in capsys.readouterr().out
    assert main([*argv, "--format", "csv"]) == 0
    assert capsys.readouterr().out.splitlines() == ["parameter,interval,lo,hi,certified", "N,0,4,6,True"]


@pytest.mark.parametrize("argv, match", [
    (["--solve-for", "delay", "--delay", "0.5"], "--solve-for delay with its own value given"),
    (["--solve-for", "p", "--p", "0.3"], "--solve-for p with its own value given"),
    (["--solve-for", "a", "--a", "0.5"], "--solve-for a with its own value given"),
    (["--solve-for", "N", "--N", "4"], "--solve-for N with its own value given"),
    (["--a", "0.6"], "--a goes with --solve-for"),
    (["--solve-for", "delay", "--h", "20", "22"], "takes one headway"),
    (["--solve-for", "delay", "--solve-range", "2", "1"], "is empty"),
    (["--solve-for", "p", "--model", "none"], "p has no effect"),
    (["--solve-for", "speed"], "invalid choice: 'speed'"),
])
def test_stabmap_refusals_are_one_line_and_exit_2(argv, match, capsys):
    try:
        code = main([*argv, "--quiet"])
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and match in err and "Traceback" not in err


def test_stabmap_map_unchanged_without_a_query(capsys):
    # the default delay is still 0 (one curve) when no --delay is given
    assert main(["--model", "twoway", "--N", "4", "--h", "22", "--ring-vehicles", "20", "--format", "json",
                 "--no-plot", "--quiet"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [c["delay"] for c in d["curves"]] == [0.0] and "solve_for" not in d


def test_result_json_round_trip():
    res = solve_for("N", PlatoonModel("none"), h=22.0, a=1.0, ring_vehicles=60, value_range=(3, 5))
    d = json.loads(res.to_json())
    assert d["stable_values"] == [4, 5] and d["stable"] == [[4, 5]] and d["critical"] == 4
    assert dataclasses.replace(res, certified=False).summary().count("not certified") == 1
    assert np.isfinite(d["range"]).all()
