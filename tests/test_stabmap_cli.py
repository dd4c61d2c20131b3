"""The stabmap command, run as a subprocess."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from stability.command import version

ROOT = Path(__file__).resolve().parents[1]


def stabmap(*args, cwd=None):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "stability.cli", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=300)


def test_default_command_prints_table_and_writes_png(tmp_path):
    r = stabmap("--model", "twoway", "--N", "4", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Theorem 2" in r.stdout and "stable a (exact)" in r.stdout
    png = tmp_path / "stabmap_twoway_4.png"
    assert png.exists() and png.stat().st_size > 10_000
    assert str(png) in r.stdout


def test_json_contract(tmp_path):
    r = stabmap("--model", "twoway", "--N", "4", "--delay", "0", "0.8", "--h", "15", "22",
                "--ring-vehicles", "120", "--format", "json", "--no-plot", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["model"] == "twoway" and len(d["curves"]) == 2
    assert d["version"] == version()
    c = d["curves"][1]
    assert c["delay"] == 0.8 and c["delay_bwd"] == 0.8
    pt = c["points"][1]
    assert set(pt) >= {"h", "stable_a", "theorem", "longwave"}
    lo, hi = pt["stable_a"][-1]
    assert hi is None and 0 < lo < 5 and pt["theorem"] > 0
    assert not list(tmp_path.iterdir())  # --no-plot


def test_csv_and_criterion_and_plot_formats(tmp_path):
    r = stabmap("--model", "none", "--N", "3", "--h", "22", "--format", "csv", "--plot", "m.svg", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    head, row = r.stdout.splitlines()[:2]
    assert head.startswith("delay,delay_bwd,h,V_prime")
    assert float(row.split(",")[5]) == pytest.approx(1.2566370614, rel=1e-8)  # Theorem 1, N = 3
    assert (tmp_path / "m.svg").exists()
    r = stabmap("--model", "none", "--N", "3", "--h", "22", "--criterion", "--latex", "--no-plot")
    assert r.returncode == 0 and r"\lambda" not in r.stdout and "frac" in r.stdout
    r = stabmap("--model", "twoway", "--N", "4", "--delay", "0.5", "--h", "22", "--criterion", "--no-plot")
    assert "derived criterion" in r.stdout and "printed theorem" in r.stdout


def test_arrangement_reaction_delay_and_pade(tmp_path):
    r = stabmap("--model", "none", "--arrangement", "6,1,1", "--ring-vehicles", "120", "--h", "22",
                "--no-plot", "--format", "json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["arrangement"] == "6,1,1"
    r = stabmap("--model", "ovm", "--N", "1", "--reaction-delay", "0.3", "--h", "30", "--a-max", "8",
                "--ring-vehicles", "60", "--delay-method", "pade:6", "--no-plot", "--format", "json")
    assert r.returncode == 0, r.stderr
    (lo, hi), = json.loads(r.stdout)["curves"][0]["points"][0]["stable_a"]
    assert hi is not None and lo < hi  # a closed window


@pytest.mark.parametrize(
    "args, message",
    [
        (["--N", "0"], "--N must be an integer >= 1, got 0"),
        (["--N", "2.5"], "invalid int value: '2.5'"),
        (["--p", "-0.1"], "--p must be between 0 and 100, got -0.1"),
        (["--p", "1e300"], "--p must be between 0 and 100, got 1e+300"),
        (["--model", "none", "--p", "0.5"], "--p has no effect with --model none"),
        (["--model", "front", "--p", "0.5"], "--p has no effect with --model front"),
        (["--model", "ovm", "--delay", "0.5"], "communication delays have no effect with --model ovm"),
        (["--delay", "-1"], "--delay must be between 0 and 60 s, got -1"),
        (["--delay", "1e12"], "--delay must be between 0 and 60 s, got 1e+12"),
        (["--delay-bwd", "-1"], "--delay-bwd must be between 0 and 60 s"),
        (["--h", "nan"], "--h must be a finite headway in m, got nan"),
        (["--N", "1000"], "1000 cell vehicles, above the limit 400"),
        (["--theta-points", "100000"], "100001 modes, above the limit 50000"),
        (["--a-max", "1e9"], "--a-max must be > 0 and <= 1e+06"),
        (["--delay-method", "pade:1000"], "Pade order K must be an integer from 1 to 20, got 1000"),
        (["--plot", "."], "expected a .png, .pdf or .svg"),
        (["--plot", "missing/x.png"], "folder 'missing' does not exist"),
        (["--h", "7"], "V'(h) = 0"),
        (["--h", "40"], "V'(h) = 0"),
        (["--N", "4", "--ring-vehicles", "122"], "not a multiple of the cell size 4"),
        (["--a-max", "0"], "--a-max must be > 0"),
        (["--model", "zigzag"], "invalid choice: 'zigzag'"),
        (["--arrangement", "6,,1"], "malformed arrangement '6,,1'"),
        (["--arrangement", "6x0"], "COUNT >= 1"),
        (["--delay-method", "pade:0"], "Pade order K must be an integer from 1 to 20, got 0"),
        (["--delay-method", "spline"], "unknown delay method 'spline'"),
        (["--plot", "out.gif"], "expected a .png, .pdf or .svg"),
        (["--N", "3", "--arrangement", "3"], "either --N or --arrangement"),
    ],
)
def test_bad_input_one_line_exit_2(args, message, tmp_path):
    r = stabmap(*args, "--h-points", "3", cwd=tmp_path)
    assert r.returncode == 2
    assert message in r.stderr
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") <= 1  # argparse adds its usage line; ours is one line


def test_size_limits_are_refused_before_work_and_force_lifts_them(tmp_path):
    r = stabmap("--h-points", "10000000", "--no-plot", cwd=tmp_path)
    assert r.returncode == 2 and "--h-points 10000000 is above the limit 100000" in r.stderr
    assert "--force" in r.stderr
    r = stabmap("--model", "none", "--N", "3", "--h", "22", "--h-points", "100001", "--force",
                "--no-plot", "--format", "json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
