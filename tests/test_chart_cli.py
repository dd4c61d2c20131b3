"""The stabchart command: its output formats, figure and refusals (through ``main(argv)``, and
once as a subprocess)."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from stability.chart_cli import main
from stability.command import version

ROOT = Path(__file__).resolve().parents[1]
# a small finite-ring chart: fast, every kind of output
SMALL = ["--model", "twoway", "--N", "4", "--ring-vehicles", "12", "--x", "delay", "--y", "a",
         "--y-range", "0", "2", "--slices", "3", "--resolution", "48", "--quiet"]


def test_json_contract(capsys):
    assert main([*SMALL, "--format", "json", "--no-plot"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["version"] == version() and d["model"] == "twoway" and d["certified"] is True
    assert d["x"]["name"] == "delay" and d["y"] == {**d["y"], "name": "a", "range": [0.0, 2.0]}
    assert d["fixed"]["h"] == 22.0 and "delay" not in d["fixed"]
    for c in d["curves"]:
        assert c["kind"] == "mode" and 0 <= c["theta"] <= 3.15
        assert all(set(p) >= {"x", "y", "omega"} for p in c["points"])
    assert any(r["stable"] and r["unstable_roots"] == 0 for r in d["regions"])


def test_csv_text_and_figure(capsys, tmp_path):
    assert main([*SMALL, "--format", "csv", "--plot", str(tmp_path / "c.svg")]) == 0
    out = capsys.readouterr()
    rows = out.out.splitlines()
    assert rows[0] == "curve,kind,delay,a,omega,theta" and len(rows) > 20
    assert (tmp_path / "c.svg").read_text().lstrip().startswith("<?xml") and "figure written" in out.err
    assert main([*SMALL, "--no-plot"]) == 0
    text = capsys.readouterr().out
    assert "curves" in text and "regions" in text and "certified" in text


def test_default_figure_name(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(SMALL) == 0
    assert (tmp_path / "stabchart_twoway_4_delay_a.png").stat().st_size > 10_000


@pytest.mark.parametrize("argv, match", [
    (["--x", "delay", "--y", "t_df"], "same parameter 'delay' on both axes"),
    (["--x", "delay", "--y", "speed"], "unknown chart parameter 'speed'"),
    (["--x", "delay", "--y", "a", "--x-range", "1", "1"], "--x-range 1 1 is empty"),
    (["--x", "delay", "--y", "a", "--y-range", "3", "1"], "--y-range 3 1 is empty"),
    (["--x", "delay", "--y", "a", "--delay", "0.5"], "--x delay is an axis of the chart"),
    (["--x", "p", "--y", "a", "--model", "none"], "--p has no effect|p has no effect"),
    (["--x", "delay", "--y", "a", "--plot", "c.txt"], "expected a .png, .pdf or .svg"),
    (["--x", "delay", "--y", "a", "--slices", "1"], "--slices must be >= 2"),
    (["--x", "delay", "--y", "a", "--ring-vehicles", "10"], "not a multiple of the cell size"),
    (["--y", "a"], "the following arguments are required: --x"),
])
def test_bad_input_is_one_line_and_exit_2(argv, match, capsys):
    code = _exit_status([*argv, *([] if "--plot" in argv else ["--no-plot"]), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert err.startswith("stabchart: error:") and re.search(match, err), err


def _exit_status(argv):
    """``main``'s status; argparse's own refusals exit through SystemExit."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_uncertified_chart_exits_3(monkeypatch, capsys):
    import dataclasses

    import stability.chart as chart

    real = chart.stability_chart

    def uncertified(*a, **k):
        return dataclasses.replace(real(*a, **k), certified=False, notes=["a region's counts disagree"])

    monkeypatch.setattr(chart, "stability_chart", uncertified)
    assert main([*SMALL, "--no-plot"]) == 3
    err = capsys.readouterr().err
    assert "could not be certified (exit status 3)" in err and "counts disagree" in err


def test_runs_as_a_subprocess_and_shows_its_version():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "stability.chart_cli", "--version"], capture_output=True, text=True,
                       env=env, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == f"stabchart {version()}"
    r = subprocess.run([sys.executable, "-m", "stability.chart_cli", "--x", "a", "--y", "a"], capture_output=True,
                       text=True, env=env, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "same parameter 'a'" in r.stderr
