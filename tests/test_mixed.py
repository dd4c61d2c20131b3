"""Mixed CAV/HDV rings: exact growth rates, critical sensitivities and order invariance.

Independent checks: the analytic Jacobian against finite differences of the nonlinear laws
(``tests/reference.py``), the growth rate against the stability engine's per-mode roots, the
per-platoon product formula against ``det(lambda I - J)``, and the all-HDV critical ``a``
against the closed form ``2 V' cos^2(pi / M)``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from reference import FullSystem, full_jacobian
from simulate.mixed import main, mixed_autonomy_table, paper_arrangements
from simulate.scenarios import evenly_mixed, segregated
from stability import LinearRing, PlatoonModel, parse_arrangement
from stability.command import version
from stability.mixed import (
    growth_rate,
    loop_characteristic,
    order_check,
    permuted,
    ring_eigenvalues,
    ring_jacobian,
    stable_intervals,
)
from stability.roots import rightmost_root

MIX = parse_arrangement("6x3,3,1x4,4,1x3")  # 32 vehicles, sizes {6, 4, 3, 1}


@pytest.mark.parametrize("conn", ["none", "front", "twoway"])
def test_jacobian_matches_finite_differences(conn):
    model = PlatoonModel(conn)
    J = ring_jacobian(model, MIX, 22.0, 0.6)
    assert np.allclose(J, full_jacobian(model, MIX, MIX.size, 22.0, 0.6), atol=1e-6)


def test_growth_rate_matches_engine_roots():
    model = PlatoonModel("none")
    engine = rightmost_root(LinearRing(model, MIX), 22.0, 0.6, [0.0]).growth_rate
    assert growth_rate(model, MIX, 22.0, 0.6) == pytest.approx(engine, abs=1e-9)


def test_product_formula_is_the_characteristic_polynomial():
    model = PlatoonModel("none")
    J = ring_jacobian(model, MIX, 22.0, 0.6)
    rng = np.random.default_rng(3)
    for lam in rng.normal(size=4) + 1j * rng.normal(size=4):
        sign, logdet = np.linalg.slogdet(lam * np.eye(J.shape[0]) - J)
        chi = complex(loop_characteristic(model, MIX, 22.0, 0.6, lam))
        assert chi == pytest.approx(sign * np.exp(logdet), rel=1e-9)


def test_order_does_not_matter_without_connection():
    chk = order_check(PlatoonModel("none"), MIX, 22.0, 0.6, permutations=6, seed=1)
    assert chk.max_spectrum_difference < 1e-8
    assert chk.growth_rate_range < 1e-12
    # the permutations really reorder the ring
    rng = np.random.default_rng(1)
    assert len({permuted(MIX, rng).label for _ in range(6)}) > 1


@pytest.mark.parametrize("conn", ["front", "twoway"])
def test_order_matters_with_connection(conn):
    chk = order_check(PlatoonModel(conn), MIX, 22.0, 0.6, permutations=4, seed=1)
    assert chk.max_spectrum_difference > 1e-2
    assert chk.growth_rate_range > 1e-5


def test_same_multiset_same_spectrum_in_the_paper_cases():
    """segregated(6, 30) and evenly_mixed(6, 2) are 15 platoons of 6 and 30 HDVs in different
    orders; evenly_mixed(8, 5) and (8, 6) both 9 platoons of 8 and 48 HDVs."""
    from stability.mixed import _match

    m = PlatoonModel("none")
    for a, b in ((segregated(6, 30), evenly_mixed(6, 2)), (evenly_mixed(8, 5), evenly_mixed(8, 6))):
        assert a.label != b.label
        assert sorted(p.size for p in a.platoons) == sorted(p.size for p in b.platoons)
        ea, eb = ring_eigenvalues(m, a, 22.0, 0.6), ring_eigenvalues(m, b, 22.0, 0.6)
        assert _match(ea, eb) < 1e-6
        assert ea[0].real == pytest.approx(eb[0].real, abs=1e-12)


def test_all_hdv_critical_a_closed_form():
    (iv,) = stable_intervals(PlatoonModel("ovm"), parse_arrangement("1x40"), 22.0, samples=10)
    assert iv[1] is None
    assert iv[0] == pytest.approx(2 * (math.pi / 3) * math.cos(math.pi / 40) ** 2, rel=1e-7)


def test_segregated_n6_critical_a_against_full_system():
    model, arr = PlatoonModel("none"), segregated(6, 30)
    (iv,) = stable_intervals(model, arr, 22.0, samples=10)
    ac = iv[0]
    assert iv[1] is None and 0.59 < ac < 0.60
    full = FullSystem(model, arr, 120, 22.0)  # finite-difference Jacobian, independent
    assert full.growth_rate(ac - 1e-4) > 0 > full.growth_rate(ac + 1e-4)
    assert full.growth_rate(0.6) == pytest.approx(growth_rate(model, arr, 22.0, 0.6), abs=1e-8)


def test_table_rows_and_cli(capsys):
    rows = mixed_autonomy_table(names=["segregated-N8-h32"], permutations=1, samples=8)
    (r,) = rows
    assert r.hdvs == 32 and r.multiset == "11x8 + 32x1"
    assert r.growth_rate < 0 and r.critical_a is not None and r.critical_a < 0.6
    assert r.order_spread < 1e-8
    assert main(["--only", "all-CAV-N8", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["version"] == version()
    (row,) = out["rows"]
    assert row["hdvs"] == 0 and row["critical_a"] < 0.6
    assert set(paper_arrangements()) >= {"segregated-N6-h30", "evenly-N8-k6"}
