"""Cross-validation: simulated linear growth rates against the stability engine's roots.

Independent checks of the pieces: the predicted roots against the eigenvalues of the full
``2M x 2M`` Jacobian (finite differences of the nonlinear laws, ``tests/reference.py``), and the
mode-start selection against the exact solution ``expm(J t) u0`` of the linear ODE.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg

from reference import full_jacobian
from simulate import Perturbation, RingConfig
from simulate.crossval import (
    CrossvalCase,
    GrowthComparison,
    default_cases,
    fit_growth_rate,
    growth_rate_comparison,
    main,
    predicted_root,
    run_length,
)
from stability import Arrangement, PlatoonModel, parse_arrangement
from stability.command import version


@pytest.fixture(scope="module")
def quick_table():
    return growth_rate_comparison(default_cases(40, quick=True))


def test_quick_table_covers_the_required_kinds():
    cases = default_cases(40, quick=True)
    conns = {c.config.model.connection for c in cases}
    assert conns == {"none", "front", "twoway"}
    assert any(c.config.model.tau_f == 1.6 for c in cases)
    assert any(len(c.config.arrangement.platoons) > 1 for c in cases)
    assert any(c.mode is None for c in cases)
    full = default_cases(40)
    assert len(full) >= 10
    assert {c.config.arrangement.size for c in full} >= {1, 2, 3, 4, 6, 8}


def test_quick_table_agrees(quick_table):
    bad = [(r.name, r.predicted.real, r.measured) for r in quick_table.rows if not r.agrees]
    assert not bad, f"disagreeing rows: {bad}"
    assert len(quick_table.rows) == 8
    # both signs of the rate are exercised
    rates = [r.predicted.real for r in quick_table.rows]
    assert min(rates) < 0 < max(rates)


def test_richardson_improves_on_the_raw_rates(quick_table):
    """The scheme is first order in dt: the raw error halves with dt, extrapolation removes it."""
    for r in quick_table.rows:
        if r.mode is None:
            continue  # random starts carry a small transient bias on top
        e1, e2 = (abs(x - r.predicted.real) for x in r.raw)
        assert e2 == pytest.approx(e1 / 2, rel=0.1), r.name
        assert abs(r.error) < 0.05 * e2, r.name


@pytest.mark.parametrize("conn, spec, M, a", [
    ("none", "1c", 40, 0.6), ("none", "6,1,1", 40, 0.6), ("none", "3,1", 40, 0.6),
    ("front", "3,3,1", 42, 0.6), ("twoway", "2", 40, 0.6), ("twoway", "4,4,1", 36, 1.0),
])
def test_prediction_matches_full_jacobian(conn, spec, M, a):
    model, arr = PlatoonModel(conn), parse_arrangement(spec)
    cfg = RingConfig(model, arr, vehicles=M, L=22.0 * M, a=a)
    J = full_jacobian(model, arr, M, 22.0, a)
    ev = np.linalg.eigvals(J)
    ev = np.delete(ev, np.argmin(np.abs(ev)))
    root, theta, gap = predicted_root(cfg, None)
    assert root.real == pytest.approx(ev.real.max(), abs=1e-7)
    assert gap > 0


def test_mode_start_follows_that_modes_root_in_the_exact_linear_ode():
    """Vehicle mode k excites Bloch angle 2 pi k / m only: expm(J t) u0 grows at that root."""
    model, arr, M = PlatoonModel("none"), parse_arrangement("6,1,1"), 40
    J = full_jacobian(model, arr, M, 22.0, 0.6)
    cfg = RingConfig(model, arr, vehicles=M, L=22.0 * M)
    for k in (1, 2):
        dx, dv = Perturbation(1e-3, 1e-3, mode=k).draw(np.random.default_rng(0), M)
        u0 = np.concatenate([dx, dv])
        t = np.linspace(300.0, 900.0, 61)
        U = np.array([scipy.linalg.expm(J * s) @ u0 for s in t])
        x, v = U[:, :M], U[:, M:]
        dh = np.roll(x, -1, axis=1) - x
        norm = np.sqrt((dh ** 2).sum(1) + (v ** 2).sum(1))
        root, theta, _ = predicted_root(cfg, k)
        assert theta == pytest.approx(2 * np.pi * k / cfg.cells)
        assert fit_growth_rate(t, norm, (300.0, 900.0)) == pytest.approx(root.real, rel=1e-3)
    # modes 1 and 2 differ, so the check discriminates
    assert predicted_root(cfg, 1)[0].real != pytest.approx(predicted_root(cfg, 2)[0].real, rel=0.05)


def test_fit_and_guards():
    t = np.linspace(0.0, 10.0, 11)
    assert fit_growth_rate(t, np.exp(0.3 * t), (0.0, 10.0)) == pytest.approx(0.3)
    with pytest.raises(ValueError, match="fewer than 3"):
        fit_growth_rate(t, np.exp(t), (0.0, 1.0))
    with pytest.raises(ValueError, match="finite and positive"):
        fit_growth_rate(t, np.zeros(11), (0.0, 10.0))
    cfg = RingConfig(PlatoonModel("none"), Arrangement.uniform(4), vehicles=40, L=880.0)
    with pytest.raises(ValueError, match="theta = 0"):
        predicted_root(cfg, 10)
    assert run_length(0.0) == 1500.0
    assert run_length(0.1) == 60.0
    assert run_length(-0.01) == 600.0


def test_agreement_rule():
    row = GrowthComparison("x", 40, 1, 0.1, complex(0.01, 0.2), 0.0104, (0.0, 0.0), 0.05, 1.0,
                           (0.0, 1.0))
    assert row.agrees and row.relative_error == pytest.approx(0.04)
    assert not GrowthComparison("x", 40, 1, 0.1, complex(0.01, 0), 0.0106, (0, 0), 0.05, 1.0,
                                (0.0, 1.0)).agrees
    near_zero = GrowthComparison("x", 40, 1, 0.1, complex(1e-5, 0), 8e-5, (0, 0), 0.05, 1.0, (0.0, 1.0))
    assert near_zero.agrees and not near_zero.relative_error < 1


def test_case_with_fixed_T_and_explicit_mode():
    cfg = RingConfig(PlatoonModel("front"), Arrangement.uniform(2), vehicles=40, L=880.0, a=1.0)
    row = growth_rate_comparison([CrossvalCase("front", cfg, mode=3, T=400.0)]).rows[0]
    assert row.mode == 3 and row.T == 400.0 and row.window == pytest.approx((400.0 / 3, 400.0))
    assert row.agrees, (row.predicted, row.measured)


def test_cli_json(capsys):
    assert main(["--quick", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = out["rows"]
    assert out["version"] == version()
    assert len(rows) == 8 and all(r["agrees"] for r in rows)
