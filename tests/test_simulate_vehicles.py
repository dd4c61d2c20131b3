"""Heterogeneous rings in the simulator (``RingConfig.vehicle_ring``, ``ringsim --hdv-param ...``).

Independent checks: a ring of equal vehicles given vehicle by vehicle (two equal law objects,
so the per-vehicle kernel runs) reproduces the homogeneous run bit for bit; the heterogeneous
equilibrium is a steady state of the kernel to round-off; one step of the kernel equals every
vehicle's own law evaluated by NumPy (``CarFollowingModel.numeric``); compiled and plain-Python
kernels agree; measured growth rates match the engine's roots of the same definition
(``platoon-crossval``); bad input is one line with exit status 2.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from simulate import DelayNoise, Perturbation, RingConfig, simulate
from simulate.cli import build_parser as ringsim_parser, config_from_args
from simulate.crossval import growth_rate_comparison, heterogeneous_cases, ring_file_case_ring
from stability import Arrangement, PlatoonModel, parse_arrangement
from stability.vehicles import VehicleClass, VehicleRing, parse_value


def _mixed_ring(seed=2):
    return VehicleRing(parse_arrangement("4,1,1"),
                       hdv=VehicleClass("ovm", {"a": parse_value("U(0.5,0.7)"), "v_f": parse_value("U(18,22)")}),
                       cav=VehicleClass("fvdm", {"a": 1.0, "lambda_dv": 0.3}), seed=seed)


@pytest.mark.parametrize("model", [PlatoonModel("none"), PlatoonModel("twoway", delay=0.35, reaction_delay=0.2)])
def test_equal_vehicles_given_one_by_one_reproduce_the_homogeneous_run_exactly(model):
    arr = Arrangement.uniform(4)
    # v_f = 20 given for one vehicle: an equal but distinct law, so the per-vehicle kernel runs
    ring = VehicleRing(arr, cav=VehicleClass(), rows=({"v_f": 20.0}, {}, {}, {}))
    base = RingConfig(model, arr, vehicles=40, L=880.0, T=60.0)
    het = base.replace(vehicle_ring=ring)
    assert len(het.vehicle_laws()[0]) == 2 and het.heterogeneous  # two law objects: per-vehicle kernel
    r0, r1 = simulate(base), simulate(het)
    assert np.array_equal(r0.x, r1.x) and np.array_equal(r0.v, r1.v)
    assert r0.metrics == r1.metrics
    # the uniform ring given by classes takes the homogeneous kernel itself
    r2 = simulate(base.replace(vehicle_ring=VehicleRing(arr, cav=VehicleClass(values={"a": 0.6}))))
    assert np.array_equal(r0.x, r2.x)


def test_heterogeneous_equilibrium_stays_put():
    ring = _mixed_ring()
    cfg = RingConfig(PlatoonModel("none"), ring.arrangement, vehicles=42, L=42 * 22.0, T=200.0,
                     perturbation=Perturbation(0.0, 0.0), vehicle_ring=ring).linear()
    assert cfg.heterogeneous
    eq = ring.equilibrium(cfg.model, cfg.headway)
    assert np.ptp(eq.headways) > 1.0  # the vehicles really differ
    res = simulate(cfg)
    # the equilibrium solve stops at |acc| < 1e-11 (1 + |v|) m/s^2 (VehicleRing.equilibrium):
    # that residual, not the kernel, sets the drift (1e-11 m/s in 200 s, against 10 m/s)
    assert np.max(np.abs(res.headway - res.eq_headway)) < 1e-9
    assert np.max(np.abs(res.v - eq.speed)) < 1e-9
    np.testing.assert_array_equal(res.eq_headway, np.tile(eq.headways, 7))


def test_one_step_is_every_vehicles_own_law():
    """OVM-type HDVs follow the vehicle ahead: one step of the kernel against each law by NumPy."""
    hdv = VehicleClass("ovm", {"a": parse_value("U(0.5,1.5)"), "v_f": parse_value("U(15,25)")})
    ring = VehicleRing(parse_arrangement("1x30"), hdv=hdv, seed=7)  # the whole ring, 30 drawn
    model = PlatoonModel("ovm")
    cfg = RingConfig(model, ring.arrangement, vehicles=30, L=660.0, T=0.1, dt=0.1, vehicle_ring=ring,
                     perturbation=Perturbation(1.0, 1.0)).linear()
    res = simulate(cfg)
    x0, v0 = res.x[0], res.v[0]
    h = np.roll(x0, -1) - x0
    h[-1] += cfg.L
    dv = np.roll(v0, -1) - v0
    acc = np.array([ring.law_at(i).numeric(h[i], dv[i], v0[i], ring.given_a[i]) for i in range(30)])
    assert len(ring.laws) == 30
    np.testing.assert_allclose(res.final_v, v0 + 0.1 * acc, rtol=0, atol=1e-12)


def test_compiled_and_python_kernels_agree():
    ring = _mixed_ring(seed=5)
    cfg = RingConfig(PlatoonModel("front", delay=0.3), ring.arrangement, vehicles=12, L=264.0, T=20.0,
                     vehicle_ring=ring)
    a, b = simulate(cfg), simulate(cfg, backend="python")
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
    assert a.metrics.braking_events == b.metrics.braking_events
    # every link and driver with its own delay (and a noisy link delay on top)
    own = VehicleRing(parse_arrangement("3,2,1,1"),
                      hdv=VehicleClass(values={"reaction_delay": parse_value("U(0.1,0.5)")}),
                      cav=VehicleClass("fvdm", {"delay": parse_value("U(0.2,0.6)"), "reaction_delay": 0.15}), seed=3)
    cfg = RingConfig(PlatoonModel("twoway"), own.arrangement, vehicles=14, L=308.0, T=20.0, vehicle_ring=own,
                     delay_noise=DelayNoise("uniform", 0.1))
    d = own.delays(cfg.model)
    assert cfg.max_lag == pytest.approx(d[:, :2].max() + d[:, 2].max() + 0.1, rel=1e-15)
    a, b = simulate(cfg), simulate(cfg, backend="python")
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)


def test_drawn_values_follow_the_seed_and_the_cell_repeats():
    ring = _mixed_ring(seed=2)
    cfg = RingConfig(PlatoonModel("none"), ring.arrangement, vehicles=42, L=924.0, T=1.0, vehicle_ring=ring)
    laws, law_of, a = cfg.vehicle_laws()
    np.testing.assert_array_equal(a, np.tile(ring.given_a, 7))
    assert a[0] != a[1]  # the two HDVs (rear of the cell) drew their own a
    assert cfg.to_dict()["vehicle_ring"]["classes"] == {"hdv": 14, "cav": 28}
    # a class without its own a gets the run's a
    other = RingConfig(PlatoonModel("none"), ring.arrangement, vehicles=42, L=924.0, a=0.8,
                       vehicle_ring=VehicleRing(ring.arrangement, cav=VehicleClass("fvdm")))
    assert set(other.vehicle_laws()[2]) == {0.8}


def test_heterogeneous_crossval_subset_agrees():
    table = growth_rate_comparison(heterogeneous_cases(40, quick=True))
    bad = [(r.name, r.predicted.real, r.measured) for r in table.rows if not r.agrees]
    assert not bad
    assert len(table.rows) == 4
    assert any(r.predicted.real > 0 for r in table.rows)


@pytest.mark.slow
def test_heterogeneous_crossval_table_agrees():
    cases = heterogeneous_cases(40)
    assert len(cases) >= 6
    table = growth_rate_comparison(cases)
    bad = [(r.name, r.predicted.real, r.measured) for r in table.rows if not r.agrees]
    assert not bad
    assert {r.predicted.real > 0 for r in table.rows} == {True, False}  # growth and decay


def test_ring_file_case_reads_the_file():
    ring = ring_file_case_ring()
    assert ring.size == 12 and ring.rows is not None
    assert ring.given_a[ring.classes == "hdv"].tolist() == [0.62, 0.5, 0.7, 0.6, 0.65, 0.55]


def _ringsim(argv, capsys):
    from simulate.cli import main

    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def test_ringsim_json_names_the_classes(capsys):
    code, out, _ = _ringsim(["--arrangement", "4,1", "--hdv-param", "a=U(0.5,0.7)", "--cav-base", "fvdm",
                             "--cav-param", "lambda_dv=0.3", "--vehicles", "20", "--L", "440", "--T", "10",
                             "--seed", "4", "--quiet", "--format", "json"], capsys)
    assert code == 0
    d = json.loads(out)
    assert d["vehicles"]["hdv"] == "ovm (a=U(0.5,0.7))" and d["vehicles"]["cav"].startswith("fvdm")
    assert d["vehicles"]["classes"] == {"hdv": 4, "cav": 16} and d["vehicles"]["seed"] == 4
    lo, hi = d["vehicles"]["a"]["hdv"]
    assert 0.5 <= lo < hi <= 0.7
    assert "settled" in d and "parameters" in d  # the existing keys


@pytest.mark.parametrize("args, match", [
    (["--hdv-param", "foo=1", "--arrangement", "4,1"], "has no parameter foo"),
    (["--hdv-param", "a=U(1,0)", "--arrangement", "4,1"], "malformed distribution"),
    (["--hdv-param", "a=X(1,2)", "--arrangement", "4,1"], "malformed value"),
    (["--arrangement", "4,1", "--cav-param", "h_s=40", "--cav-param", "h_f=60"], "no common steady state"),
    (["--N", "4", "--hdv-param", "a=0.7"], "has no HDVs"),
])
def test_bad_vehicle_options_are_one_line_and_exit_2(args, match, capsys):
    code, out, err = _ringsim([*args, "--T", "10", "--quiet"], capsys)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and match in err and "Traceback" not in err


def test_bad_ring_files_are_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("class,platoon,a,bogus\nhdv,,0.6,1\n")
    code, _, err = _ringsim(["--ring", str(bad), "--T", "10", "--quiet"], capsys)
    assert code == 2 and "unknown column 'bogus'" in err and len(err.strip().splitlines()) == 1
    rows = tmp_path / "rows.csv"
    rows.write_text("class,platoon,a\n" + "hdv,,0.6\n" * 7)
    code, _, err = _ringsim(["--ring", str(rows), "--T", "10", "--quiet"], capsys)  # 7 does not divide 120
    assert code == 2 and "7 vehicles" in err and len(err.strip().splitlines()) == 1
    code, _, err = _ringsim(["--ring", str(rows), "--vehicles", "14", "--T", "10", "--quiet"], capsys)
    assert code == 2 and "one by one" in err
    code, out, err = _ringsim(["--ring", str(rows), "--vehicles", "7", "--L", "154", "--T", "10", "--quiet",
                               "--format", "json"], capsys)
    assert code == 0, err
    assert json.loads(out)["vehicles"]["classes"] == {"hdv": 7, "cav": 0}


def test_sweep_points_equal_ringsim_runs_with_their_seed():
    """The seed draws the vehicles too: a sweep point is ringsim's run with that --seed."""
    from simulate.sweep import SimulationTask, VehicleSpec
    from stability.sweeps import Grid

    spec = VehicleSpec(hdv_params=("a=U(0.5,0.7)",), cav_base="fvdm")
    task = SimulationTask(vehicle_spec=spec)
    g = task.prepare(Grid.of(arrangement="4,1", seed=[1, 2], vehicles=20, h=22.0, T=30.0))
    for s, pt in zip((1, 2), g.points([0, 1])):
        args = ringsim_parser().parse_args(["--arrangement", "4,1", "--hdv-param", "a=U(0.5,0.7)",
                                            "--cav-base", "fvdm", "--seed", str(s), "--vehicles", "20",
                                            "--L", "440", "--T", "30"])
        mine, theirs = config_from_args(args).replace(save_interval=None), task.config(pt)
        np.testing.assert_array_equal(mine.vehicle_laws()[2], theirs.vehicle_laws()[2])
        a, b = simulate(mine), simulate(theirs)
        assert a.metrics.final_spread == b.metrics.final_spread
    assert task.identity()["vehicles"] == "hdv_params=('a=U(0.5,0.7)',); cav_base=fvdm"


def test_sweep_cli_accepts_the_vehicle_options(tmp_path, capsys):
    from simulate.sweep_cli import main

    out = tmp_path / "het.nc"
    code = main(["simulate", "--arrangement", "4,1", "--hdv-param", "a=U(0.5,0.7)", "--seed", "0:1",
                 "--vehicles", "20", "--T", "20", "--out", str(out), "--quiet"])
    assert code == 0 and out.exists()
    code = main(["simulate", "--arrangement", "4,1", "--hdv-param", "foo=1", "--vehicles", "20", "--T", "20",
                 "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "no parameter foo" in err and len(err.strip().splitlines()) == 1
