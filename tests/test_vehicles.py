"""Rings given vehicle by vehicle (stability.vehicles): values and distributions, classes, ring
files, the common-speed equilibrium, what a scan sets, and the command line's refusals.

Independent checks: the equilibrium against the nonlinear ring's own equations solved by
SciPy (``tests/reference.py``), drawn values against their distributions' moments, a ring of
equal vehicles given one by one against the homogeneous ring.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from reference import RingDDE
from stability import Arrangement, LinearRing, PlatoonModel, parse_arrangement
from stability.maps import stability_map
from stability.vehicles import (
    Distribution,
    VehicleClass,
    VehicleRing,
    load_ring,
    parse_class_params,
    parse_value,
    vehicle_ring,
)


def test_values_and_distributions_are_read_as_data():
    assert parse_value("0.7") == 0.7 and parse_value(1) == 1.0
    assert parse_value(" N( 20 , 1.5 ) ") == Distribution("N", 20.0, 1.5)
    assert parse_value("ln(-0.5,0.2)") == Distribution("LN", -0.5, 0.2)
    for bad in ("U(0.7,0.5)", "N(1,0)", "U(1)", "__import__('os')", "1e400", "nan", "U(a,b)"):
        with pytest.raises(ValueError, match="malformed|expected"):
            parse_value(bad)
    with pytest.raises(ValueError, match="bad --cav-param 'a'"):
        parse_class_params(["a"], "--cav-param")


@pytest.mark.parametrize("dist,mean,sd", [(Distribution("U", 0.5, 0.7), 0.6, 0.2 / 12**0.5),
                                          (Distribution("N", 20.0, 1.5), 20.0, 1.5),
                                          (Distribution("LN", 0.0, 0.25), np.exp(0.25**2 / 2),
                                           np.sqrt((np.exp(0.25**2) - 1) * np.exp(0.25**2)))])
def test_draws_have_their_distributions_moments(dist, mean, sd):
    x = dist.draw(np.random.default_rng(0), 200_000)
    assert dist.mean == pytest.approx(mean)
    assert x.mean() == pytest.approx(mean, abs=5 * sd / 200_000**0.5)
    assert x.std() == pytest.approx(sd, rel=0.02)


def test_a_normal_sensitivity_is_truncated_to_positive_values():
    x = Distribution("N", 0.1, 0.5).draw(np.random.default_rng(1), 10_000, positive=True)
    assert x.min() > 0 and x.size == 10_000


def test_draws_are_reproducible_per_seed_and_per_vehicle():
    arr = parse_arrangement("4,1x6")
    cls = VehicleClass(values={"a": parse_value("U(0.5,0.7)")})
    one, again, other = (VehicleRing(arr, hdv=cls, seed=s).given_a for s in (4, 4, 5))
    assert np.array_equal(one, again) and not np.array_equal(one, other)
    assert np.all(one[:6] >= 0.5) and np.all(one[:6] <= 0.7) and np.all(one[6:] == 0.6)  # CAVs: default a
    assert len(set(one[:6].tolist())) == 6


def test_a_class_refuses_a_parameter_its_law_lacks():
    with pytest.raises(ValueError, match="'ovm' has no parameter T .*its parameters: a, h_s, h_f, v_f"):
        VehicleClass("ovm", {"T": 1.2})
    with pytest.raises(ValueError, match="a must be > 0"):
        VehicleClass("fvdm", {"a": -1.0})
    assert "lambda_dv" in VehicleClass("fvdm", {"lambda_dv": 0.2}).describe()


def test_each_vehicles_own_delays():
    """Reaction times for either class, link delays for CAVs only; unset values are the model's,
    and a ring whose delays are all equal is analysed as the model with those delays."""
    arr = parse_arrangement("3,1,2")
    ring = VehicleRing(arr, hdv=VehicleClass(values={"reaction_delay": 0.4}),
                       cav=VehicleClass(values={"delay": parse_value("U(0.1,0.3)")}), seed=1)
    d = ring.delays(PlatoonModel("twoway", delay=0.9, reaction_delay=0.1))
    assert d.shape == (6, 3) and ring.own_delays
    assert np.all(d[:2, 0] > 0.1) and np.all(d[:2, 0] < 0.3) and np.all(d[2, :2] == 0.9)  # the HDV: the model's
    assert np.array_equal(d[:, 1], d[:, 0])  # the backward delay follows the vehicle's forward one
    assert d[:, 2].tolist() == [0.1, 0.1, 0.4, 0.1, 0.1, 0.1]
    with pytest.raises(ValueError, match="HDVs have no communication link: delay is a CAV parameter"):
        VehicleRing(arr, hdv=VehicleClass(values={"delay": 0.2}))
    with pytest.raises(ValueError, match="reaction_delay must be >= 0 s, got -0.1"):
        VehicleClass(values={"reaction_delay": -0.1})
    same = VehicleRing(arr, hdv=VehicleClass(values={"reaction_delay": 0.3}),
                       cav=VehicleClass(values={"reaction_delay": 0.3, "delay": 0.5}))
    model = PlatoonModel("twoway")
    assert same.uniform_delays(model) == {"delay": 0.5, "delay_bwd": 0.5, "reaction_delay": 0.3}
    a = stability_map(model, arr, headways=[22.0], ring_vehicles=12, vehicles=same).curves[0].points[0]
    b = stability_map(PlatoonModel("twoway", delay=0.5, reaction_delay=0.3), arr, headways=[22.0],
                      ring_vehicles=12).curves[0].points[0]
    assert LinearRing(model, arr, same).common_point and a.stable_a == b.stable_a


def test_scans_set_the_sensitivities():
    ring = VehicleRing(parse_arrangement("2,1,1"), hdv=VehicleClass(values={"a": 0.5}),
                       cav=VehicleClass(values={"a": 1.5}))
    assert ring.classes.tolist() == ["hdv", "hdv", "cav", "cav"]
    assert ring.sensitivities("a", 2.0).tolist() == pytest.approx([1.0, 1.0, 3.0, 3.0])  # mean 2, in proportion
    assert ring.sensitivities("cav.a", 2.0).tolist() == [0.5, 0.5, 2.0, 2.0]
    assert ring.sensitivities("hdv.a", 0.1).tolist() == pytest.approx([0.1, 0.1, 1.5, 1.5])
    with pytest.raises(ValueError, match="has no HDVs"):
        VehicleRing(parse_arrangement("3,2,2")).sensitivities("hdv.a", 1.0)


@pytest.mark.parametrize("conn,delay,target", [("twoway", 0.0, "headway"), ("front", 0.5, "remote"),
                                               ("none", 0.0, "headway")])
def test_equilibrium_solves_the_nonlinear_ring(conn, delay, target):
    """Per-vehicle headways and one speed: every law vanishes and the gaps sum to M h; the
    reference solves the nonlinear ring's own equations by SciPy (headway delays)."""
    arr = parse_arrangement("3,1,1,4,1")
    ring = VehicleRing(arr, hdv=VehicleClass(values={"a": parse_value("U(0.5,0.9)"), "v_f": parse_value("U(17,23)")}),
                       cav=VehicleClass("fvdm", {"a": 1.1, "lambda_dv": 0.4}), seed=2)
    model = PlatoonModel(conn, delay=delay, delay_target=target)
    eq = ring.equilibrium(model, 21.0)
    assert eq.headways.sum() == pytest.approx(21.0 * arr.size, rel=1e-13)
    assert np.ptp(eq.headways) > 0.1  # really heterogeneous
    if target == "headway":
        gaps, v = RingDDE(model, arr, arr.size, 21.0, ring).steady_state(1.0)
        assert np.allclose(gaps, eq.headways, atol=1e-8) and v == pytest.approx(eq.speed, abs=1e-9)


def test_equal_vehicles_given_one_by_one_are_the_homogeneous_ring():
    arr = parse_arrangement("4,1,1")
    ring = VehicleRing(arr, hdv=VehicleClass(values={"a": 0.6}), cav=VehicleClass(values={"a": 0.6}))
    model = PlatoonModel("twoway", delay=0.3)
    assert LinearRing(model, arr, ring).common_point  # recognised as homogeneous
    a = stability_map(model, arr, headways=[22.0], ring_vehicles=24, vehicles=ring).curves[0].points[0]
    b = stability_map(model, arr, headways=[22.0], ring_vehicles=24).curves[0].points[0]
    assert a.stable_a == b.stable_a


def test_no_common_equilibrium_is_refused_in_one_line():
    ring = VehicleRing(parse_arrangement("3,1,1,1"), hdv=VehicleClass(values={"v_f": 5.0}))
    with pytest.raises(ValueError, match="steady state at mean headway h=35 m") as exc:
        ring.equilibrium(PlatoonModel("none"), 35.0)
    assert "\n" not in str(exc.value)


def test_ring_files(tmp_path):
    toml = tmp_path / "ring.toml"
    toml.write_text('arrangement = "3,1,1"\n[hdv]\na = "U(0.5,0.7)"\n[cav]\nbase = "fvdm"\nlambda_dv = 0.3\na = 1.0\n')
    ring = load_ring(toml, seed=1)
    assert ring.arrangement == parse_arrangement("3,1,1") and ring.cav.base == "fvdm"
    assert np.all(ring.given_a[2:] == 1.0) and np.all((ring.given_a[:2] > 0.5) & (ring.given_a[:2] < 0.7))
    rows = tmp_path / "rows.toml"
    rows.write_text('[cav]\nbase = "fvdm"\n' + "".join(
        f'[[vehicle]]\nclass = "{c}"\nplatoon = {p}\n' + (f"a = {a}\n" if a else "")
        for c, p, a in [("cav", 1, 0.9), ("cav", 1, None), ("hdv", 0, 0.55), ("cav", 2, None), ("hdv", 0, None)]))
    ring = load_ring(rows)
    assert ring.arrangement == parse_arrangement("2,1,1c,1")
    assert ring.given_a[::-1].tolist() == [0.9, 0.6, 0.55, 0.6, 0.6]  # rows front to back
    csv = tmp_path / "ring.csv"
    csv.write_text("class,platoon,a,lambda_dv\ncav,1,1.0,0.2\ncav,1,,\nhdv,,0.5,\nhdv,,,\n")
    ring = load_ring(csv, cav=VehicleClass("fvdm"))  # an FVDM column stays empty on HDV rows
    assert ring.arrangement == parse_arrangement("2,1,1") and ring.given_a[::-1].tolist() == [1.0, 0.6, 0.5, 0.6]
    for text, match in [("class,platoon,speed\nhdv,,1\n", "unknown column 'speed'"),
                        ("class,platoon,lambda_dv\nhdv,,0.3\n", "has no parameter 'lambda_dv'"),
                        ("class,a\ntruck,1\n", "class must be 'hdv' or 'cav'"),
                        ('class,a\nhdv,"U(2,1)"\n', "malformed distribution")]:
        csv.write_text(text)
        with pytest.raises(ValueError, match=match):
            load_ring(csv, cav=VehicleClass("fvdm"))
    csv.write_text("class,platoon,delay,reaction_delay\ncav,1,0.3,0.1\ncav,1,,\nhdv,,,0.5\ncav,2,0.7,\nhdv,,,\n")
    d = load_ring(csv).delays(PlatoonModel("twoway", delay=0.2))
    assert d[::-1].tolist() == [[0.3, 0.3, 0.1], [0.2, 0.2, 0.0], [0.2, 0.2, 0.5], [0.7, 0.7, 0.0], [0.2, 0.2, 0.0]]
    csv.write_text("class,delay\nhdv,0.3\n")
    with pytest.raises(ValueError, match="has no parameter 'delay'"):
        load_ring(csv)
    csv.write_text("class\nhdv\nhdv\nhdv\n")
    with pytest.raises(ValueError, match="has 3 vehicles, expected 4"):
        load_ring(csv, vehicles=4)
    (tmp_path / "x.toml").write_text('arrangement = "3"\ncolour = "red"\n')
    with pytest.raises(ValueError, match="unknown key 'colour'"):
        load_ring(tmp_path / "x.toml")


def test_vehicle_ring_from_options():
    assert vehicle_ring(Arrangement.uniform(4)) is None
    ring = vehicle_ring(parse_arrangement("2,1"), hdv_params=["a=0.5"], cav_base="fvdm", cav_params=["lambda_dv=0.1"])
    assert ring.cav.base == "fvdm" and ring.given_a.tolist() == [0.5, 0.6, 0.6]


def _stabmap(*args):
    return subprocess.run([sys.executable, "-m", "stability", "--no-plot", "--quiet", *args],
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("args,match", [
    (["--hdv-param", "T=1.2"], "'ovm' has no parameter T"),
    (["--cav-param", "a=N(1,-1)", "--ring-vehicles", "8"], "malformed distribution"),
    (["--hdv-param", "a=U(0.5,0.7)"], "needs a finite ring"),
    (["--arrangement", "3,1", "--hdv-param", "v_f=5", "--h", "35"], "steady state at mean headway h=35 m"),
    (["--scan", "cav.a"], "--scan cav.a needs CAV and HDV classes"),
    (["--ring", "missing.csv"], "ring file missing.csv: cannot read it"),
    (["--ring", "x.toml", "--N", "4"], "either --ring or --N/--arrangement"),
    (["--scan", "bus.a"], "invalid choice: 'bus.a'"),
])
def test_stabmap_refuses_bad_heterogeneous_input(args, match):
    out = _stabmap("--h", "22", *args) if "--h" not in args else _stabmap(*args)
    assert out.returncode == 2, out.stderr
    assert match in out.stderr and len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_stabmap_json_of_a_heterogeneous_ring(tmp_path):
    out = _stabmap("--model", "twoway", "--arrangement", "3,1,1", "--ring-vehicles", "15", "--h", "22",
                   "--hdv-param", "a=U(0.5,0.7)", "--cav-base", "fvdm", "--cav-param", "a=1.0",
                   "--scan", "cav.a", "--seed", "2", "--format", "json")
    assert out.returncode in (0, 3), out.stderr
    d = json.loads(out.stdout)
    assert d["scan"] == "cav.a" and d["vehicles"]["count"] == 15 and d["vehicles"]["seed"] == 2
    assert d["vehicles"]["cav"].startswith("fvdm") and d["curves"][0]["points"][0]["theorem"] is None


def test_stability_sweep_of_a_heterogeneous_ring_equals_direct_calls(tmp_path):
    """``platoon-sweep stability`` with class options: each point is stabmap's ring (drawn with
    --seed, taken whole) and rightmost_root on it."""
    import xarray as xr

    from simulate.sweep_cli import main as sweep_main
    from stability.roots import rightmost_root
    from stability.vehicles import vehicle_ring

    out = tmp_path / "s.nc"
    args = ["stability", "--model", "twoway", "--arrangement", "3,2,1,1", "--delay", "0,0.5", "--h", "22",
            "--a", "0.8", "--ring-vehicles", "14", "--hdv-param", "a=U(0.5,0.7)", "--cav-param",
            "delay=U(0.2,0.6)", "--scan", "cav.a", "--seed", "3", "--workers", "1", "--out", str(out), "--quiet"]
    assert sweep_main(args) == 0
    ds = xr.open_dataset(out)
    assert ds.attrs["scan"] == "cav.a" and "delay=U(0.2,0.6)" in ds.attrs["vehicles"]
    ring = vehicle_ring(parse_arrangement("3,2,1,1"), hdv_params=["a=U(0.5,0.7)"], cav_params=["delay=U(0.2,0.6)"],
                        seed=3).repeated(2)
    for d in (0.0, 0.5):
        model = PlatoonModel("twoway", delay=d)
        pt = stability_map(model, ring.arrangement, headways=[22.0], ring_vehicles=14, vehicles=ring,
                           scan="cav.a").curves[0].points[0]
        got = ds.sel(delay=d)
        assert float(got["critical_a"]) == pt.critical_a and bool(got["stable"]) == pt.stable_a.contains(0.8)
        rr = rightmost_root(LinearRing(model, ring.arrangement, ring, "cav.a"), 22.0, 0.8, [0.0])
        assert float(got["growth_rate"]) == rr.growth_rate
        assert (rr.growth_rate < 0) == bool(got["stable"])
    # a ring file replaces --N/--arrangement; a class scan needs classes
    assert sweep_main(["stability", "--ring", "x.csv", "--N", "4", "--h", "22", "--out", str(out)]) == 2
    assert sweep_main(["stability", "--scan", "cav.a", "--h", "22", "--out", str(out)]) == 2
