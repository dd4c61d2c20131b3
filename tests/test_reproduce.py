"""The reproduction command: figure list, linear predictions, scenario summary, full run (slow)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from reference import FullSystem
from simulate import paper_scenarios, simulate
from simulate.reproduce import (
    FIGURES,
    PAPER_STATEMENTS,
    figure_ch3_f1,
    linear_prediction,
    main,
    reproduce,
    scenario_summary,
)
from stability import Arrangement, PlatoonModel
from stability.command import version

PAPER_FIGURES = {"sim1-1-1h", "sim1-1-1v", "sim1-1-2h", "sim1-2-1h", "sim1-2-1v", "sim1-2-2",
                 "sim2-1-1h", "sim2-2-1h"}


def test_figures_cover_the_paper():
    assert set(FIGURES) == PAPER_FIGURES
    known = paper_scenarios()
    names = {n for ns, _ in FIGURES.values() for n in ns}
    assert names <= set(known) and names <= set(PAPER_STATEMENTS)
    assert names == set(known)  # every scenario appears in some figure


@pytest.mark.parametrize("name, model, arr", [
    ("none-N2", PlatoonModel("ovm"), Arrangement.uniform(1)),  # N = 2 without connection is the OVM
    ("front-N4", PlatoonModel("front"), Arrangement.uniform(4)),
    ("segregated-N8-h32", PlatoonModel("none"), None),
])
def test_linear_prediction_against_full_system(name, model, arr):
    sc = paper_scenarios()[name]
    full = FullSystem(sc.model if arr is None else model, sc.arrangement if arr is None else arr, 120, 22.0)
    assert linear_prediction(sc) == pytest.approx(full.growth_rate(0.6), abs=1e-8)


def test_summary_matches_separate_runs():
    rows = scenario_summary(["front-N4", "none-N3"], seeds=(0, 1), T=60.0)
    assert [r.name for r in rows] == ["front-N4", "none-N3"]
    for r in rows:
        sc = paper_scenarios()[r.name]
        ms = [simulate(sc.config(T=60.0, seed=s, save_interval=None)).metrics for s in (0, 1)]
        assert r.settled == sum(m.settled for m in ms)
        assert r.final_spread_max == pytest.approx(max(m.final_spread for m in ms))
        assert r.paper == PAPER_STATEMENTS[r.name] and r.seeds == 2 and r.T == 60.0
    assert rows[1].growth_rate > 0 and rows[0].growth_rate < 0


def test_ch3_f1(tmp_path):
    path = figure_ch3_f1(tmp_path / "ch3_f1.png")
    assert path.stat().st_size > 10_000


@pytest.mark.slow
def test_reproduce_quick(tmp_path):
    done = reproduce(tmp_path, quick=True, seeds=(0,))
    names = {p.stem for p in done["figures"]}
    assert names == PAPER_FIGURES | {"ch3_f1", "stabplot1", "stabplot2", "stabplot3"}
    assert all(p.stat().st_size > 10_000 for p in done["figures"])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["version"] == version()
    rows = summary["rows"]
    assert len(rows) == len(paper_scenarios())
    # the clearest cases agree with the linear prediction even in a short run
    by = {r["name"]: r for r in rows}
    assert by["none-N2"]["growth_rate"] > 0 and by["none-N2"]["settled"] == 0
    assert by["twoway-N4-td0.35"]["growth_rate"] < 0 and by["twoway-N4-td0.35"]["settled"] == 1
    assert np.isfinite([r["final_spread_max"] for r in rows]).all()


@pytest.mark.slow
def test_cli_summary_only(capsys):
    assert main(["unused", "--summary-only", "--quick", "--seeds", "1"]) == 0
    out = capsys.readouterr().out
    assert "twoway-N4-td1.6" in out and "paper" in out
