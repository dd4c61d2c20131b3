"""The ``ringsim`` command, run as a subprocess."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from simulate import SimulationResult

RINGSIM = [sys.executable, "-m", "simulate.cli"]
ROOT = Path(__file__).resolve().parents[1]  # this checkout, whatever is installed


def run(*args, timeout=120):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([*RINGSIM, *args], capture_output=True, text=True, timeout=timeout, env=env)


def test_default_run_prints_a_summary():
    proc = run("--model", "none", "--N", "5")
    assert proc.returncode == 0, proc.stderr
    assert "settled" in proc.stdout and "collisions" in proc.stdout
    assert "T = 4000 s" in proc.stdout and "120 vehicles" in proc.stdout
    assert proc.stderr == ""  # no progress line when stderr is not a terminal


def test_json_output_and_npz_file(tmp_path):
    out = tmp_path / "run.npz"
    proc = run("--model", "twoway", "--N", "4", "--delay", "0.35", "--T", "200", "--seed", "3",
               "--format", "json", "--out", str(out), "--save-interval", "0.5",
               "--plot", str(tmp_path / "fig"))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    for key, kind in [("settled", bool), ("final_headway_std", float), ("min_speed", float),
                      ("max_speed", float), ("braking_events", int), ("collisions", int)]:
        assert isinstance(summary[key], kind), key
    assert summary["settling_time"] is None or isinstance(summary["settling_time"], float)
    assert summary["parameters"]["delay"] == 0.35 and summary["parameters"]["seed"] == 3
    res = SimulationResult.load(out)
    assert res.t.shape == (401,) and res.t[-1] == pytest.approx(200.0)
    for key in ("x", "v", "headway"):
        assert getattr(res, key).shape == (401, 120), key
    assert np.all(np.diff(res.x, axis=0) >= 0)
    np.testing.assert_allclose(res.headway[:, :-1], np.diff(res.x, axis=1))
    np.testing.assert_allclose(res.headway[:, -1], res.x[:, 0] + 2640.0 - res.x[:, -1])
    assert res.parameters()["connection"] == "twoway" and res.parameters()["T"] == 200.0
    assert res.summary()["collisions"] == summary["collisions"]
    for name in ("headways", "speeds", "spacetime"):
        assert (tmp_path / f"fig-{name}.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "args, match",
    [
        (["--arrangement", "6,1,1,1"], "does not divide"),
        (["--L", "500"], "ring too short"),
        (["--dt", "0"], "dt > 0"),
        (["--T", "-5"], "T > 0"),
        (["--delay", "-0.2", "--model", "twoway"], "delay must be >= 0"),
        (["--delay", "5000", "--model", "twoway"], "longer than the run"),
        (["--arrangement", "6,,1"], "malformed arrangement"),
        (["--model", "nope"], "invalid choice"),
        (["--scenario", "nope"], "unknown scenario"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(args, match):
    proc = run(*args)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in proc.stderr


def test_list_scenarios():
    proc = run("--list-scenarios")
    assert proc.returncode == 0 and "segregated-N6-h30" in proc.stdout


# -- bad input, limits and options without effect: one line, exit status 2, nothing run --------
def _main(argv, capsys):
    from simulate.cli import main

    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors, as the console script sees them
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    "args, match",
    [
        (["--T", "1e12"], r"1\.2e\+15 vehicle-steps .* above the limit of 1e\+10.*--force"),
        (["--dt", "1e-9"], r"vehicle-steps \(120 vehicles x 4e\+12 steps\).*limit"),
        (["--dt", "0"], "dt > 0"),
        (["--dt", "1e-320", "--T", "10"], "not a finite number of steps"),
        (["--T", "nan"], "argument --T: expected a finite number, got 'nan'"),
        (["--a", "inf"], "argument --a: expected a finite number, got 'inf'"),
        (["--L=-inf"], "argument --L: expected a finite number"),
        (["--save-interval", "inf"], "argument --save-interval: expected a finite number"),
        (["--delay-noise-hold", "nan"], "argument --delay-noise-hold: expected a number, got 'nan'"),
        (["--ovf", "7,37,inf"], "--ovf '7,37,inf': expected three finite numbers"),
        (["--N", "1000"], "arrangement '1000' has 1000 vehicles per cell, more than the 120 vehicles"),
        (["--vehicles", "12000", "--L", "264000", "--save-interval", "0.1"],
         r"about 10.8 GiB of memory \(4e\+04 stored frames of 12000 vehicles: 10.7 GiB\), above the limit of 4 GiB: "
         r"use a coarser --save-interval.*--force"),
        (["--vehicles", "10000000", "--L", "1e9", "--T", "10"], r"GiB of memory .* use fewer --vehicles"),
        (["--vehicles", "1000000000000", "--L", "1e20"], "vehicle-steps"),
        (["--p", "0.5", "--model", "none"], "--p has no effect: only the two-way connection uses p"),
        (["--p", "0.5", "--model", "front"], "--p has no effect"),
        (["--delay", "0.3", "--model", "ovm"], "--delay has no effect: the 'ovm' model has no communication"),
        (["--delay", "0.3"], "--delay has no effect"),
        (["--delay-bwd", "0.3", "--model", "front"], "--delay-bwd has no effect"),
        (["--delay-noise", "uniform", "--model", "none"], "--delay-noise has no effect"),
        (["--delay-noise-scale", "0.5"], "--delay-noise-scale has no effect without --delay-noise"),
        (["--delay-target", "remote", "--model", "twoway"], "--delay-target has no effect"),
        (["--N", "4", "--arrangement", "4,1"], "either --N or --arrangement"),
        (["--acc-max", "2", "--no-cap"], "--acc-max has no effect with --no-cap"),
        (["--a-brake=-9", "--linear"], "--a-brake has no effect with --linear"),
        (["--plot-format", "pdf"], "--plot-format has no effect without --plot"),
        (["--plot", "x", "--plot-every", "0"], "--plot-every 0: expected an integer >= 1"),
        (["--scenario", "none-N2", "--N", "3"], "--scenario none-N2 sets .*--N cannot be given with it"),
        (["--scenario", "twoway-N4-td0.8", "--delay", "0.5"], "--scenario twoway-N4-td0.8 .*--delay"),
        (["--scenario", "twoway-N2", "--p", "0.5"], "--scenario twoway-N2 .*--p"),
        (["--scenario", "twoway-N4-td0.6+rd", "--delay-noise", "none"], "--delay-noise cannot"),
        (["--perturbation", "9"], "overlapping vehicles in the initial state: .* vehicle length 5 m"),
        (["--vehicles", "120", "--L", "700"], "overlapping vehicles"),
        (["--a", "25", "--linear"], r"beyond the explicit scheme's stability limit: c dt = 2\.5 >= 2.*--force"),
        (["--out", "run.txt"], "output 'run.txt': expected a file name ending in .npz"),
    ],
)
def test_bad_values_are_refused_before_any_work(args, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = _main([*args, "--quiet"], capsys)
    assert code == 2 and out == "", (code, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ringsim: error: "), err
    assert re.search(match, lines[0]), lines[0]
    assert list(tmp_path.iterdir()) == []


def test_output_paths_are_checked_before_the_run(tmp_path, capsys):
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    (tmp_path / "fig-speeds.png").mkdir()
    cases = [(["--out", str(tmp_path)], "is a folder"), (["--out", str(fifo)], "is a FIFO"),
             (["--out", str(tmp_path / "no" / "r.npz")], "does not exist"),
             (["--plot", str(tmp_path / "fig")], "fig-speeds.png' is a folder"),
             (["--plot", str(tmp_path / "no" / "fig")], "does not exist")]
    for args, match in cases:
        # --T 1e9 would be refused as too long: the path is refused first, before anything else
        code, out, err = _main([*args, "--T", "4000"], capsys)
        assert code == 2 and match in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig-speeds.png", "pipe.npz"]


def test_a_failed_output_leaves_every_target_as_it_was(tmp_path, capsys, monkeypatch):
    """The --out file and the figures are written all or nothing."""
    import errno

    import simulate.plot as plot

    out = tmp_path / "run.npz"
    out.write_bytes(b"an earlier run")

    def full_disk(result, ax):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(plot, "plot_speed_range", full_disk)
    code, _, err = _main(["--T", "20", "--out", str(out), "--plot", str(tmp_path / "fig")], capsys)
    assert code == 2 and "cannot write output" in err and "No space left" in err
    assert out.read_bytes() == b"an earlier run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]  # no figure, no *.tmp
    monkeypatch.undo()
    code, _, err = _main(["--T", "20", "--out", str(out), "--plot", str(tmp_path / "fig")], capsys)
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "fig-headways.png", "fig-spacetime.png", "fig-speeds.png", "run.npz"]
    assert SimulationResult.load(out).t[-1] == 20.0


def test_limits_are_lifted_by_force(capsys, monkeypatch):
    import simulate.limits as limits

    monkeypatch.setattr(limits, "MAX_VEHICLE_STEPS", 1000)
    code, _, err = _main(["--T", "20", "--vehicles", "30", "--L", "660"], capsys)
    assert code == 2 and "above the limit of 1e+03" in err
    code, out, err = _main(["--T", "20", "--vehicles", "30", "--L", "660", "--force"], capsys)
    assert code == 0 and err == "" and "settled" in out


def test_time_step_beyond_the_stability_limit_warns_or_is_refused(capsys):
    # nonlinear (the default): one warning line, then the run
    code, out, err = _main(["--a", "25", "--T", "100", "--format", "json"], capsys)
    lines = err.strip().splitlines()
    assert code == 0 and len(lines) == 1, err
    assert lines[0].startswith("ringsim: warning: time step dt = 0.1 s is beyond") and "dt < 0.08 s" in lines[0]
    assert json.loads(out)["finite"] is True
    # below the limit: nothing
    code, out, err = _main(["--a", "19", "--T", "20", "--linear"], capsys)
    assert code == 0 and err == ""


def test_a_non_finite_state_ends_the_run(capsys):
    code, out, err = _main(["--a", "25", "--linear", "--force", "--T", "400", "--format", "json"], capsys)
    assert code == 1, err
    summary = json.loads(out)
    assert summary["finite"] is False and summary["settled"] is False
    assert summary["settling_time"] is None and 0 < summary["nonfinite_time"] < 400
    for key in ("final_headway_std", "final_spread", "min_speed", "braking_events", "collisions"):
        assert key in summary  # the existing keys stay
    lines = err.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("ringsim: warning: ")
    assert lines[1].startswith("ringsim: error: the state became non-finite") and "Traceback" not in err
    code, out, _ = _main(["--a", "25", "--linear", "--force", "--T", "400"], capsys)
    assert code == 1 and "the state became non-finite at t = " in out


def test_ctrl_c_is_one_line_and_exit_status_130():
    import signal
    import time

    code = ("import sys, simulate.cli; print('ready', flush=True); "
            "sys.exit(simulate.cli.main(['--T', '40000', '--vehicles', '1200', '--L', '26400']))")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(1.0)
        for _ in range(5):  # as a terminal does: to the process group, and more than once
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.02)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["ringsim: interrupted"], err


@pytest.mark.parametrize("law, match", [
    ("1", "no steady state at h = 22 m"),
    ("a*(V(h) - v) + Abs(dv)", r"Abs\(Delta_v\) switches at the steady state"),
])
def test_laws_without_a_usable_steady_state_are_refused(law, match, tmp_path):
    """ringsim and platoon-sweep refuse, like stabmap, a law that has no steady state or is not
    differentiable there (its linear analysis and its 'settled' verdict would mean nothing)."""
    f = tmp_path / "law.toml"
    f.write_text(f'acceleration = "{law}"\n')
    for cmd in (["simulate.cli", "--base", str(f), "--T", "10"],
                ["simulate.sweep_cli", "stability", "--base", str(f), "--h", "22", "--a", "0.5",
                 "--out", str(tmp_path / "sweep")]):
        r = subprocess.run([sys.executable, "-m", *cmd], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and re.search(match, r.stderr), r.stderr
        assert "Traceback" not in r.stderr and r.stderr.strip().count("\n") == 0


def test_old_max_acceleration_flag_still_works_for_one_release(capsys):
    from simulate.cli import build_parser, config_from_args

    cfg = config_from_args(build_parser().parse_args(["--a-max", "2.5"]))
    assert cfg.a_max == 2.5
    assert "--a-max is deprecated" in capsys.readouterr().err
    assert config_from_args(build_parser().parse_args(["--acc-max", "2.5"])).a_max == 2.5


@pytest.mark.parametrize("dt, warns, settles", [("0.05", True, False), ("0.025", True, False), ("0.01", False, True)])
def test_time_step_warning_for_a_linearly_stable_ring(dt, warns, settles):
    """The issue's example: a reaction-time OVM that is linearly stable settles at dt = 0.01 s
    but not at 0.05 s; the warning comes before the run, exactly where the verdict changes."""
    proc = run("--model", "ovm", "--N", "1", "--vehicles", "20", "--L", "440", "--a", "2.25",
               "--reaction-delay", "0.3", "--linear", "--dt", dt, "--format", "json")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert (len(lines) == 1 and "may depend on dt" in lines[0] and "bias" in lines[0]) == warns, proc.stderr
    assert (proc.stderr == "") == (not warns)
    assert json.loads(proc.stdout)["settled"] == settles


def test_json_summary_has_the_observables():
    proc = run("--model", "none", "--N", "2", "--vehicles", "40", "--L", "880", "--T", "600", "--format", "json")
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    for key, kind in [("braking_events", int), ("braking_time", float), ("vehicles_braked", int),
                      ("stopped_fraction", float), ("jams", int), ("wave_speed_kmh", float),
                      ("mean_speed", float), ("mean_flow", float), ("speed_std", float), ("window_start", float)]:
        assert isinstance(s[key], kind), key
    assert s["window_start"] == 400.0 and s["jams"] >= 1 and s["wave_speed_kmh"] < 0
    assert s["mean_flow"] == pytest.approx(3600 * 40 / 880 * s["mean_speed"])
    settled = json.loads(run("--model", "front", "--N", "4", "--format", "json").stdout)
    assert settled["settled"] and settled["wave_speed_kmh"] is None and settled["jams"] == 0  # no wave
    text = run("--model", "none", "--N", "2", "--vehicles", "40", "--L", "880", "--T", "600").stdout
    assert "emergency-braking episodes" in text and "km/h" in text and "veh/h" in text
