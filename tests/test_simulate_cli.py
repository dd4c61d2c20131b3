"""The ``ringsim`` command, run as a subprocess."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from simulate import load_npz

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
    data = load_npz(out)
    assert data["t"].shape == (401,) and data["t"][-1] == pytest.approx(200.0)
    for key in ("x", "v", "headway"):
        assert data[key].shape == (401, 120), key
    assert np.all(np.diff(data["x"], axis=0) >= 0)
    np.testing.assert_allclose(data["headway"][:, :-1], np.diff(data["x"], axis=1))
    np.testing.assert_allclose(data["headway"][:, -1], data["x"][:, 0] + 2640.0 - data["x"][:, -1])
    assert data["parameters"]["connection"] == "twoway" and data["parameters"]["T"] == 200.0
    assert data["summary"]["collisions"] == summary["collisions"]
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
