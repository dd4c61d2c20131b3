"""Penetration-rate studies (stability.penetration, platoon-penetration), each result checked
independently: the order-invariance theorem, full-system eigenvalues, closed forms, Burnside counts."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from reference import FullSystem, SpectralReference, ovm_ring_critical, stable_intervals_full
from stability import PlatoonModel
from stability.arrangement import Arrangement, Platoon, parse_arrangement
from stability.penetration import (
    analyse_ring,
    canonical_rotation,
    optimize_placement,
    parse_sizes,
    penetration_study,
    sample_arrangement,
    wilson_interval,
)

H = 22.0
SLOPE = math.pi / 3  # V'(22) of the paper's cosine OVF


def _placements(tokens, count, seed):
    """``count`` random placements of the multiset ``tokens``, distinct up to rotation."""
    rng = np.random.default_rng(seed)
    seen, out = set(), []
    for _ in range(50 * count):
        arr = canonical_rotation(Arrangement(tuple(tokens[i] for i in rng.permutation(len(tokens)))))
        if arr.label not in seen:
            seen.add(arr.label)
            out.append(arr)
        if len(out) == count:
            break
    return out


def test_order_invariance_without_connection_and_not_with_twoway():
    # platoons of 4, 3 and 2 among 11 HDVs on a 20-vehicle ring: 12 distinct placements
    tokens = [Platoon(4), Platoon(3), Platoon(2)] + [Platoon(1, cav=False)] * 11
    arrs = _placements(tokens, 12, seed=5)
    assert len({a.label for a in arrs}) == 12
    none = [analyse_ring(PlatoonModel("none"), arr, H, 1.0, growth=False) for arr in arrs]
    crit = np.array([v.critical_a for v in none])
    assert all(v.certified for v in none) and np.all(np.isfinite(crit))
    # the theorem: every placement of the same multiset has the same critical a
    assert np.ptp(crit) <= 1e-9 * crit.mean()
    # ... and it is not a constant of the engine: another multiset has another critical a
    other = analyse_ring(PlatoonModel("none"), "9,1x11", H, 1.0, growth=False).critical_a
    assert abs(other - crit[0]) > 1e-3
    # with two-way connection the placement matters
    twoway = np.array([analyse_ring(PlatoonModel("twoway"), arr, H, 1.0, growth=False).critical_a for arr in arrs])
    assert np.ptp(twoway) > 1e-3
    assert len(np.unique(np.round(twoway, 6))) >= 3


def test_stable_fraction_against_full_system_eigenvalues():
    model = PlatoonModel("twoway")
    kw = dict(vehicles=12, shares=[0.5], sizes="2,3", samples=10, h=H, seed=3, workers=1)
    first = penetration_study(model, a=1.0, **kw)
    crit = np.unique(np.round(first.shares[0].critical_a, 9))
    assert crit.size >= 3  # placements differ
    a = 0.5 * (crit[crit.size // 2 - 1] + crit[crit.size // 2])  # between two rings' critical a
    res = penetration_study(model, a=float(a), **kw).shares[0]
    assert res.unresolved == 0 and res.disagreements == 0
    full = [FullSystem(model, parse_arrangement(lab), 12, H) for lab in res.arrangements]
    g_full = np.array([f.growth_rate(a) for f in full])
    assert res.stable == int(np.sum(g_full < 0))
    assert 0 < res.stable < res.samples
    assert res.stable_fraction == pytest.approx(np.mean(g_full < 0))
    # the growth rates themselves (undelayed: every eigenvalue of the matrix polynomial)
    np.testing.assert_allclose(res.growth_rate, g_full, atol=1e-6)
    # critical a of one ring against the bisected full-system boundary
    _, _, edges = stable_intervals_full(model, parse_arrangement(res.arrangements[0]), 12, H, 5.0)
    assert res.critical_a[0] == pytest.approx(edges[-1], rel=1e-6)


def test_homogeneous_shares_match_the_closed_form():
    # share 0: a ring of HDVs, critical a = 2 V' cos^2(pi / M) whatever the placement
    res = penetration_study(PlatoonModel("none"), vehicles=30, shares=[0.0], samples=2, h=H, a=2.0, workers=1,
                            growth=False)
    r = res.shares[0]
    assert r.best.critical_a == pytest.approx(ovm_ring_critical(SLOPE, 30), rel=1e-9)
    assert r.stable == 0 and r.stable_fraction == 0.0  # 2.0 < 2 V' cos^2(pi/30) = 2.072


def test_growth_rate_against_the_collocated_whole_ring():
    """The growth rate of analyse_ring (rightmost_root) against the rightmost eigenvalue of a
    Chebyshev collocation of the whole nonlinear ring's linearization (tests/reference.py)."""
    model = PlatoonModel("twoway", delay=0.5)
    arr = parse_arrangement("3,2,1,1,2,1")  # the platoons of 3 and 2 are linked
    for a in (0.6, 1.5):
        ref, _ = SpectralReference(model, arr, arr.size, H, nodes=24).growth_rate(a)
        got = analyse_ring(model, arr, H, a, critical_a=False).growth_rate
        assert got == pytest.approx(ref, abs=1e-8)


def test_sampling_is_reproducible_and_has_the_right_composition():
    arr = sample_arrangement(50, 0.3, "2:1,4:1", seed=11, sample=4)
    assert arr.size == 50
    assert sum(p.size for p in arr.platoons if p.cav) == 15
    assert sample_arrangement(50, 0.3, "2:1,4:1", seed=11, sample=4) == arr
    assert sample_arrangement(50, 0.3, "2:1,4:1", seed=11, sample=5) != arr
    assert parse_sizes("2:1,6:3") == {2: 0.25, 6: 0.75}
    lo, hi = wilson_interval(5, 10)
    assert lo < 0.5 < hi and hi - 0.5 == pytest.approx(0.5 - lo)
    for k, n in [(0, 10), (3, 10), (57, 100), (1, 1)]:  # Wilson's closed form, z = 1.96
        z, p = 1.959963984540054, k / n
        mid, half = p + z**2 / (2 * n), z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
        want = (max(0.0, (mid - half) / (1 + z**2 / n)), min(1.0, (mid + half) / (1 + z**2 / n)))
        assert wilson_interval(k, n) == pytest.approx(want, rel=1e-12, abs=1e-15)


def test_optimize_exhaustive_counts_necklaces_and_finds_the_minimum():
    model = PlatoonModel("twoway")
    r = optimize_placement(model, 12, [1, 1, 1], h=H)
    # Burnside: necklaces of 12 beads with 3 marked = (C(12,3) + 2 C(4,1)) / 12 = 19
    assert r.method == "exhaustive" and r.evaluated == 19
    # no random placement beats the exhaustive best, and each one is among those evaluated
    tokens = [Platoon(1, cav=True)] * 3 + [Platoon(1, cav=False)] * 9
    found = {p.arrangement: p.critical_a for p in r.placements}
    for arr in _placements(tokens, 6, seed=2):
        c = analyse_ring(model, arr, H, 1.0, growth=False).critical_a
        assert c >= r.best.critical_a - 1e-12
        assert found[arr.label] == pytest.approx(c, rel=1e-12)
    # without connection every placement ties (order invariance)
    r0 = optimize_placement(PlatoonModel("none"), 12, [2, 1], h=H)
    assert r0.worst.critical_a - r0.best.critical_a <= 1e-9 * r0.best.critical_a


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "stability.penetration_cli", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("args, needle", [
    (["--shares", "0.2,1.5"], "--shares 1.5"),
    (["--samples", "0"], "--samples 0"),
    (["--cav-param", "a=U(1,0.5)"], "U(1,0.5)"),
    (["--cav-param", "a=U(1,"], "U(1,"),
    (["--hdv-param", "T=1.2"], "T"),
    (["--platoon-sizes", "4:x"], "4:x"),
    (["--scan", "cav.a"], "scan"),
])
def test_bad_input_one_line_exit_2(args, needle):
    p = _cli("--vehicles", "10", "--samples", "2", "--shares", "0.5", *args, "--quiet", timeout=120)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr
    assert lines[0].startswith("platoon-penetration: error:") and needle in lines[0]
    assert p.stdout == ""


def test_cli_json_contract_and_resume(tmp_path):
    out = tmp_path / "pen.nc"
    args = ["--model", "none", "twoway", "--vehicles", "12", "--shares", "0,0.5", "--samples", "3",
            "--a", "1.2", "--format", "json", "--out", str(out), "--workers", "1", "--figure",
            str(tmp_path / "pen.png")]
    p = _cli(*args)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert [s["share"] for s in d["shares"]] == [0.0, 0.5, 0.0, 0.5]
    for s in d["shares"]:
        assert {"share", "samples", "stable_fraction", "critical_a", "growth_rate", "best", "worst"} <= set(s)
        assert set(s["critical_a"]) == set(s["growth_rate"]) == {"min", "median", "max"}
        assert s["samples"] == 3 and 0.0 <= s["stable_fraction"] <= 1.0
        # the best placement is an arrangement stabmap reads, with its own critical a
        arr = parse_arrangement(s["best"]["arrangement"])
        assert arr.size == 12
        again = analyse_ring(PlatoonModel(s["connection"]), arr, H, 1.2, growth=False).critical_a
        assert s["best"]["critical_a"] == pytest.approx(again, rel=1e-12)
        assert s["best"]["critical_a"] == s["critical_a"]["min"]
    assert out.exists() and (tmp_path / "pen.png").stat().st_size > 0
    p2 = _cli(*args)
    assert p2.returncode == 0 and json.loads(p2.stdout)["shares"] == d["shares"]
    assert "12 skipped" in p2.stderr


def test_ring_file_classes(tmp_path):
    """``--ring`` gives the classes of a study from a TOML file's [hdv]/[cav] tables: the same
    answer as the options; a file that places vehicles is refused in one line."""
    toml = tmp_path / "classes.toml"
    toml.write_text('[hdv]\na = 0.7\n[cav]\nbase = "fvdm"\nlambda_dv = 0.3\na = 1.1\n')
    common = ["--model", "none", "--vehicles", "10", "--shares", "0.5", "--samples", "2", "--format", "json",
              "--workers", "1", "--quiet", "--no-growth-rate"]
    a = _cli(*common, "--ring", str(toml))
    b = _cli(*common, "--hdv-param", "a=0.7", "--cav-base", "fvdm", "--cav-param", "lambda_dv=0.3",
             "--cav-param", "a=1.1")
    assert a.returncode == b.returncode == 0, a.stderr + b.stderr
    assert json.loads(a.stdout)["shares"] == json.loads(b.stdout)["shares"]
    for text, suffix, needle in [('arrangement = "3,1"\n', ".toml", "'arrangement' is not for a study"),
                                 ("class\nhdv\n", ".csv", "reads the classes of a TOML file")]:
        bad = tmp_path / f"bad{suffix}"
        bad.write_text(text)
        p = _cli(*common, "--ring", str(bad))
        assert p.returncode == 2 and needle in p.stderr and len(p.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_li_wang_zheng_formations_on_ovm_rings():
    """Li, Wang & Zheng 2020 find uniform spacing and one platoon the two optimal formations of
    2-4 AVs on OVM rings of 12-20 vehicles. Here the CAVs follow the paper's platoon laws (two-way
    connection), which use only other CAVs' states: a CAV among HDVs drives like an HDV. So the
    uniform spacing is as bad as an all-HDV ring (closed form 2 V' cos^2(pi/M)), the cluster of
    k single connected CAVs is the optimum over their placements, and one platoon of k (k >= 3)
    beats it."""
    for M, k in ((12, 2), (16, 3), (20, 4)):
        r = optimize_placement(PlatoonModel("twoway"), M, [1] * k, h=H)
        assert r.method == "exhaustive"
        hdv_ring = ovm_ring_critical(SLOPE, M)
        cluster = "1x{},{}".format(M - k, ",".join(["1c"] * k) if k < 3 else f"1cx{k}")
        assert r.best.arrangement == cluster and r.best.critical_a < hdv_ring - 0.05
        assert r.worst.critical_a == pytest.approx(hdv_ring, rel=1e-9)
        gaps = [(M - k) // k + (i < (M - k) % k) for i in range(k)]  # as even as the ring allows
        uniform = ",".join(",".join(["1c"] + ["1"] * g) for g in gaps)
        u = analyse_ring(PlatoonModel("twoway"), uniform, H, 1.0, growth=False).critical_a
        assert u == pytest.approx(hdv_ring, rel=1e-9)
        platoon = analyse_ring(PlatoonModel("twoway"), f"{k},1x{M - k}", H, 1.0, growth=False).critical_a
        if k >= 3:
            assert platoon < r.best.critical_a
