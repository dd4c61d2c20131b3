"""Base laws beyond the OVM: IDM, FVDM and user-defined laws, in the engine and the simulator.

Closed forms are written out here by hand (published partial derivatives and criteria), never
taken from the package's symbolic differentiation.
"""

from __future__ import annotations

import json
import math
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.optimize import brentq

from reference import full_jacobian
from stability import Arrangement, LinearRing, NeutralSolver, PlatoonModel, ovm, stability_map
from stability.criteria import longwave_coefficients, wilson_ward, wilson_ward_critical
from stability.maps import continuum_modes
from stability.models import base_model, fvdm, idm, load_model, model_from_expression, resolve_base
from stability.ovf import CosineOVF, TanhOVF

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "tanh_ovm_dv.toml"
HDV = Arrangement.uniform(1)


# -- closed forms ------------------------------------------------------------------------------
def idm_closed_form(h, v0, T, s0, b, delta, length):
    """Treiber et al.'s IDM at its steady state: speed, and ``(X, Y, Z)`` with
    ``f_v = -a X``, ``f_dv = sqrt(a) Y``, ``f_h = a Z`` (``f_dv`` for dv = speed ahead - own)."""
    s = h - length
    ve = brentq(lambda u: 1 - (u / v0) ** delta - ((s0 + u * T) / s) ** 2, 0.0, v0)
    s_star = s0 + ve * T
    X = delta * ve ** (delta - 1) / v0**delta + 2 * T * s_star / s**2
    Y = ve * s_star / (s**2 * math.sqrt(b))
    Z = 2 * s_star**2 / s**3
    return ve, X, Y, Z


def idm_critical_a(X, Y, Z):
    """Wilson & Ward for the IDM: ``a X^2/2 + sqrt(a) X Y - Z > 0``, a quadratic in ``sqrt(a)``."""
    return ((math.sqrt(Y**2 + 2 * Z) - Y) / X) ** 2


def continuum_critical(base, h, a_max=5.0):
    sm = stability_map(PlatoonModel("ovm", base=base), HDV, headways=[h], a_max=a_max)
    return sm.curves[0].points[0]


# -- IDM ---------------------------------------------------------------------------------------
@settings(max_examples=8, deadline=None)
@given(v0=st.floats(20.0, 40.0), T=st.floats(0.8, 2.0), s0=st.floats(1.0, 3.0), b=st.floats(1.0, 3.0),
       delta=st.sampled_from([4.0, 3.0]), frac=st.floats(0.05, 0.6))
def test_idm_engine_boundary_equals_published_closed_form(v0, T, s0, b, delta, frac):
    length = 5.0
    h = length + s0 + frac * 60.0
    base = idm(v0=v0, T=T, s0=s0, b=b, delta=delta, length=length)
    ve, X, Y, Z = idm_closed_form(h, v0, T, s0, b, delta, length)
    assert float(base.equilibrium_speed(h)) == pytest.approx(ve, rel=1e-12)
    fh, fdv, fv = base.partials(h, 1.7)
    assert (fh, fdv, fv) == pytest.approx((1.7 * Z, math.sqrt(1.7) * Y, -1.7 * X), rel=1e-10)
    expected = idm_critical_a(X, Y, Z)
    pt = continuum_critical(base, h, a_max=max(5.0, 2 * expected))
    assert pt.critical_a == pytest.approx(expected, rel=1e-9)
    assert pt.wilson_ward == pytest.approx(expected, rel=1e-9)


def test_idm_sensitivity_form_and_steady_state():
    base = idm()
    assert base.sensitivity_form == (2, 2)
    assert not base.affine_in_sensitivity
    h = np.array([8.0, 22.0, 55.0])
    v = base.equilibrium_speed(h)
    assert np.all(np.abs(base.numeric(h, 0.0, v, 1.3)) < 1e-12)
    # below the jam distance there is no steady motion
    assert np.isnan(base.equilibrium_speed(6.0))


def test_idm_boundary_equals_full_unreduced_system():
    """Two-way IDM platoons: the engine's boundary separates full-system growth rates."""
    model = PlatoonModel("twoway", base=idm(), p=0.3)
    cell = Arrangement.uniform(4)
    M, h = 40, 22.0
    sm = stability_map(model, cell, headways=[h], ring_vehicles=M)
    a_c = sm.curves[0].points[0].critical_a
    assert a_c is not None and 0.05 < a_c < 5.0

    def rate(a):
        ev = np.linalg.eigvals(full_jacobian(model, cell, M, h, a))
        return np.delete(ev, np.argmin(np.abs(ev))).real.max()

    assert rate(a_c * 0.99) > 0 > rate(a_c * 1.01)
    full = brentq(rate, a_c * 0.99, a_c * 1.01, xtol=1e-12)
    assert full == pytest.approx(a_c, rel=1e-6)


def test_idm_with_delay_boundary_separates_rightmost_roots():
    from stability.roots import rightmost_root, ring_modes

    model = PlatoonModel("twoway", base=idm(), p=0.3, delay=0.6)
    cell = Arrangement.uniform(4)
    sm = stability_map(model, cell, delays=[0.6], headways=[22.0], ring_vehicles=60)
    a_c = sm.curves[0].points[0].critical_a
    ring = LinearRing(model, cell)
    modes = ring_modes(15)
    lo = rightmost_root(ring, 22.0, a_c * 0.98, modes).growth_rate
    hi = rightmost_root(ring, 22.0, a_c * 1.02, modes).growth_rate
    assert lo > 0 > hi


# -- FVDM --------------------------------------------------------------------------------------
@settings(max_examples=10, deadline=None)
@given(lam=st.floats(0.0, 0.8), h=st.floats(9.0, 35.0))
def test_fvdm_engine_boundary_equals_jiang_criterion(lam, h):
    """Jiang, Wu & Zhu (2001): stable iff V'(h) < a/2 + lambda, i.e. a > 2 (V' - lambda)."""
    base = fvdm(lambda_dv=lam)
    slope = float(CosineOVF().derivative(h))
    expected = max(2 * (slope - lam), 0.0)
    pt = continuum_critical(base, h)
    assert pt.critical_a == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert pt.wilson_ward == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_fvdm_with_zero_weight_is_the_ovm():
    for h in (12.0, 22.0, 30.0):
        assert fvdm(lambda_dv=0.0).partials(h, 0.8) == pytest.approx(ovm().partials(h, 0.8), abs=0)
    sm = stability_map(PlatoonModel("none", base=fvdm(lambda_dv=0.0)), Arrangement.uniform(3), headways=[22.0])
    ref = stability_map(PlatoonModel("none"), Arrangement.uniform(3), headways=[22.0])
    assert sm.curves[0].points[0].critical_a == pytest.approx(ref.curves[0].points[0].critical_a, rel=1e-12)
    assert sm.theorem_label is None and ref.theorem_label == "Theorem 1"  # the theorems are the OVM's


# -- Wilson & Ward against the engine's long-wave expansion ------------------------------------
@settings(max_examples=25, deadline=None)
@given(which=st.sampled_from(["ovm", "fvdm", "idm", "file"]), h=st.floats(10.0, 34.0),
       a=st.floats(0.2, 3.0))
def test_lambda2_is_wilson_ward_times_positive_factor(which, h, a):
    """For an HDV ring, lambda_2 = (f_h / (-f_v)^3) (f_v^2/2 - f_dv f_v - f_h) exactly."""
    base = {"ovm": ovm(), "fvdm": fvdm(), "idm": idm(), "file": load_model(EXAMPLE)}[which]
    ring = LinearRing(PlatoonModel("ovm", base=base), HDV)
    _, lam2 = longwave_coefficients(ring, h, a)
    fh, fdv, fv = base.partials(h, a)
    expected = fh / (-fv) ** 3 * (fv**2 / 2 - fdv * fv - fh)
    assert lam2 == pytest.approx(float(expected), rel=1e-9, abs=1e-14)
    assert float(wilson_ward(base, h, a)) == pytest.approx(float(fv**2 / 2 - fdv * fv - fh), rel=1e-14)


def test_wilson_ward_critical_is_bando_for_the_ovm():
    for h in (10.0, 22.0, 33.0):
        assert wilson_ward_critical(ovm(), h) == pytest.approx(2 * float(CosineOVF().derivative(h)), rel=1e-12)


# -- user-defined laws -------------------------------------------------------------------------
def test_user_law_round_trip_analysed_and_simulated():
    """Defined once (a TOML file), analysed (= its closed form), simulated in the linear regime
    (= the predicted rightmost root, the cross-validation rule)."""
    from simulate import RingConfig
    from simulate.crossval import CrossvalCase, growth_rate_comparison

    base = load_model(EXAMPLE)
    assert base.sensitivity_form == (1, 1)
    # closed form for a [V(h) - v] + k dv with V written out: a > 2 (V'(h) - k)
    h = 22.0
    slope = 10.0 / 10.0 * (1 - math.tanh(h / 10.0 - 2) ** 2)
    pt = continuum_critical(base, h)
    assert pt.critical_a == pytest.approx(2 * (slope - 0.3), rel=1e-9)
    cases = [CrossvalCase(f"user {conn} a={a}", RingConfig(PlatoonModel(conn, base=base, delay=0.5),
                                                         Arrangement.uniform(4), vehicles=40, L=40 * h, a=a))
             for conn, a in (("twoway", 0.12), ("front", 0.25), ("none", 0.7))]
    table = growth_rate_comparison(cases)
    assert table.all_agree, [(r.name, r.predicted, r.measured) for r in table.rows]
    assert any(r.predicted.real > 0 for r in table.rows) and any(r.predicted.real < 0 for r in table.rows)


def test_python_model_file(tmp_path):
    f = tmp_path / "mine.py"
    f.write_text("from stability.models import model_from_expression\n"
                 "model = model_from_expression('a*(V(h) - v) + 0.1*dv', name='py-model', ovf='tanh')\n")
    m = load_model(f)
    assert m.name == "py-model" and isinstance(m.ovf, TanhOVF)
    assert m.partials(25.0, 1.0)[1] == pytest.approx(0.1)


@pytest.mark.parametrize("text, message", [
    ('acceleration = "a*(V(h) - v) + c*dv"\n', "symbols without values: c"),
    ('name = "x"\n', "missing key 'acceleration'"),
    ('acceleration = "a*(V(2*h) - v)"\n', "V may only be applied to the headway"),
    ('acceleration = "a*(h - v"\n', "cannot read the acceleration"),
    ('acceleration = "a*(V(h) - v)"\nspeed = 3\n', "unknown keys speed"),
    ('acceleration = "a*(V(h) - v)"\novf = "spline"\n', "unknown ovf kind 'spline'"),
    ('acceleration = [1, 2\n', "model file m.toml"),
])
def test_model_file_errors_name_the_problem(tmp_path, text, message):
    f = tmp_path / "m.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("*", r"\*")):
        load_model(f)


def test_model_file_path_errors(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        load_model(tmp_path / "absent.toml")
    (tmp_path / "m.txt").write_text("x")
    with pytest.raises(ValueError, match="expected a .toml or .py file"):
        load_model(tmp_path / "m.txt")
    (tmp_path / "m.py").write_text("model = 3\n")
    with pytest.raises(ValueError, match="must define `model`"):
        load_model(tmp_path / "m.py")


def test_resolve_base_overrides_and_errors():
    assert resolve_base("idm", ["T=1.2"]).parameters == idm(T=1.2).parameters
    assert float(resolve_base(str(EXAMPLE), ["k=0.5"]).partials(22.0, 1.0)[1]) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="has no parameter X: expected v0, T"):
        resolve_base("idm", ["X=1"])
    with pytest.raises(ValueError, match="expected NAME=VALUE"):
        resolve_base("fvdm", ["lambda_dv"])
    with pytest.raises(ValueError, match="unknown base model 'gipps'"):
        base_model("gipps")
    with pytest.raises(ValueError, match="no parameter q"):
        resolve_base(str(EXAMPLE), ["q=1"])
    with pytest.raises(ValueError, match="IDM has no optimal velocity"):
        resolve_base("idm", [], CosineOVF())


def test_law_whose_steady_state_moves_with_a_is_refused():
    m = model_from_expression("a*20/(1 + (10/h)**2) - v + 0.1*dv")
    assert m.sensitivity_form is None
    with pytest.raises(NotImplementedError, match="steady state depends on a"):
        NeutralSolver(LinearRing(PlatoonModel("ovm", base=m), HDV), continuum_modes(8), 5.0)


def test_models_pickle_with_their_caches_filled():
    for m in (ovm(), fvdm(TanhOVF()), idm(), load_model(EXAMPLE)):
        before = m.partials(22.0, 1.1)
        m.scalar  # noqa: B018 - fill the cache of compiled functions
        back = pickle.loads(pickle.dumps(PlatoonModel("twoway", base=m)))
        assert back.base.partials(22.0, 1.1) == before and back.base.name == m.name


# -- command lines -----------------------------------------------------------------------------
def test_stabmap_base_idm_json_reports_wilson_ward():
    out = subprocess.run([sys.executable, "-m", "stability.cli", "--model", "ovm", "--N", "1", "--base", "idm",
                          "--h", "15", "25", "--format", "json", "--no-plot", "--quiet"],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    d = json.loads(out.stdout)
    assert d["base"] == "IDM"
    for pt in d["curves"][0]["points"]:
        _, X, Y, Z = idm_closed_form(pt["h"], 33.3, 1.6, 2.0, 1.67, 4.0, 5.0)
        assert pt["stable_a"][-1][0] == pytest.approx(idm_critical_a(X, Y, Z), rel=1e-9)
        assert pt["wilson_ward"] == pytest.approx(pt["stable_a"][-1][0], rel=1e-9)
        assert pt["V_prime"] is None
    assert d["notes"] == []


@pytest.mark.parametrize("cli, args", [
    ("stability.cli", ["--base", "nope"]),
    ("stability.cli", ["--base", "idm", "--ovf", "7", "37", "20"]),
    ("stability.cli", ["--base", "fvdm", "--base-param", "lambda=1"]),
    ("simulate.cli", ["--base", "missing.toml"]),
    ("simulate.cli", ["--base", "idm", "--base-param", "T=x"]),
])
def test_cli_bad_base_is_one_line_exit_2(cli, args):
    out = subprocess.run([sys.executable, "-m", cli, *args, "--quiet"],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_ringsim_with_model_file_matches_api():
    from simulate import RingConfig, simulate

    out = subprocess.run([sys.executable, "-m", "simulate.cli", "--base", str(EXAMPLE), "--base-param", "k=0.2",
                          "--model", "twoway", "--N", "4", "--T", "30", "--format", "json", "--quiet"],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    d = json.loads(out.stdout)
    base = resolve_base(str(EXAMPLE), ["k=0.2"])
    res = simulate(RingConfig(PlatoonModel("twoway", base=base), Arrangement.uniform(4), T=30.0))
    assert d["parameters"]["base"] == base.name
    assert d["min_headway"] == pytest.approx(res.metrics.min_headway, rel=1e-12)


def test_idm_continuum_envelope_stays_on_the_parameter_branch():
    """Between grid angles the continuation must not jump to the mirrored branch sigma < 0
    (a = sigma^2 > 0 there too): the map equals the long-wave limit, which the rightmost
    roots confirm (a regression: h = 29.2 m once gave 3.95 instead of 0.644)."""
    from stability.roots import rightmost_root

    model = PlatoonModel("twoway", base=idm(), delay=1.0)
    sm = stability_map(model, Arrangement.uniform(4), delays=[1.0], headways=[29.2258, 31.79])
    assert sm.notes == []
    ring = LinearRing(model, Arrangement.uniform(4))
    for pt in sm.curves[0].points:
        assert pt.critical_a == pytest.approx(pt.longwave, rel=1e-9)
        assert rightmost_root(ring, pt.h, 2.0, continuum_modes(64)).growth_rate < 0


def test_law_cubic_in_sqrt_a_uses_the_companion_branch_roots():
    """Partials of degree 3 in sigma = sqrt(a) (beyond the IDM's quadratic): the boundary is the
    root of the hand-written Wilson & Ward expression a/2 + c a^(3/2) - V'(h)."""
    law = model_from_expression("a*(V(h) - v) + c*a**(3/2)*dv", {"c": 0.1})
    assert law.sensitivity_form == (2, 3)
    for h in (15.0, 22.0):
        slope = float(CosineOVF().derivative(h))
        expected = brentq(lambda x, slope=slope: x / 2 + 0.1 * x**1.5 - slope, 1e-6, 5.0, xtol=1e-14)
        assert continuum_critical(law, h).critical_a == pytest.approx(expected, rel=1e-9)
