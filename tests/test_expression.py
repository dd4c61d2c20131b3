"""The whitelist parser of acceleration laws (``stability.expression``), model files as data,
and the law validation of ``stability.models.validate_law``.

Expected expressions are built by hand with SymPy operators, never by parsing text.
"""

from __future__ import annotations

import ast
import json
import time
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings, strategies as st

from stability import ovm
from stability.base import V_function
from stability.expression import FUNCTIONS, MAX_DEPTH, parse_expression
from stability.models import fvdm, idm, load_model, model_from_expression, validate_law
from stability.symbols import a, dv, h, v

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "tanh_ovm_dv.toml"
#: Seconds a refusal may take: it must come from the bounds, never from computing the number.
QUICK = 5.0


def real(*names: str) -> list[sp.Symbol]:
    return [sp.Symbol(n, real=True) for n in names]


# -- (a) malicious and runaway input is refused, quickly, and runs nothing ----------------------
# ``{S}`` stands for the sentinel file the expression would create if anything ran it.
MALICIOUS = [
    ("().__class__.__bases__[0].__subclasses__()", "calls are allowed only of function names"),
    ("().__class__.__bases__[0]", "subscript is not allowed"),
    ("__import__('os').system('touch {S}')", "calls are allowed only of function names"),
    ("a*(V(h) - v) + 0*__import__('os').system('touch {S}')", "calls are allowed only of function names"),
    ("__import__", "name '__import__' is not allowed"),
    ("h + __builtins__", "name '__builtins__' is not allowed"),
    ("exec(\"open('{S}', 'w')\")", "unknown function 'exec'"),
    ("eval(\"open('{S}', 'w')\")", "unknown function 'eval'"),
    ("open('{S}', 'w')", "unknown function 'open'"),
    ("system('touch {S}')", "unknown function 'system'"),
    ("getattr(h, '__class__')", "unknown function 'getattr'"),
    ("(lambda: open('{S}', 'w'))()", "calls are allowed only of function names"),
    ("lambda: 0", "lambda is not allowed"),
    ("[open('{S}', 'w') for x in h]", "comprehension is not allowed"),
    ("h.__class__", "attribute access is not allowed"),
    ("exp.__globals__", "attribute access is not allowed"),
    ("tanh(h)(h)", "calls are allowed only of function names"),
    ("Max(h, v)[0]", "subscript is not allowed"),
    ("'{S}'", "string is not allowed"),
    ("f\"{{open('{S}', 'w')}}\"", "f-string is not allowed"),
    ("Max(h, key=open('{S}', 'w'))", "keyword argument is not allowed"),
    ("Max(*[h, v])", "starred argument is not allowed"),
    ("h if open('{S}', 'w') else v", "conditional expression"),
    ("(x := open('{S}', 'w'))", "assignment expression"),
    ("h < v", "comparison is not allowed"),
    ("h and v", "boolean operator"),
    ("h // 2", "operator '//' is not allowed"),
    ("9**9**9", "exponent '9\\*\\*9' exceeds 64"),
    ("0*9**9**9", "exponent '9\\*\\*9' exceeds 64"),
    ("h**(10**10)", "exponent '\\(?10\\*\\*10\\)?' exceeds 64"),
    ("((2**64)**64)**64", "too large a number"),
    ("((h**64)**64)", "exceeds 64"),
    ("(2*h**64)**64", "exceeds 64"),
    ("0**-1 + h", "division by zero"),
    ("((10**30*exp(h))**64)**64", "too large a number"),
    ("exp(exp(1e300))", "too large a number"),
    ("exp(1000)*h", "too large a number"),
    ("1/0 + h", "division by zero"),
    ("h/(h - h)", "division by zero"),
    ("log(0)", "not a finite real number"),
    ("1e999*h", "not a finite number"),
    ("1" * 40 + "*h", "more than 30 digits"),
    ("1j*h", "complex number is not allowed"),
    ("True*h", "literal True is not allowed"),
    ("(" * 3000 + "h" + ")" * 3000, "longer than 2000 characters"),
    ("(" * 100 + "h" + ")" * 100, f"nested more than {MAX_DEPTH} brackets"),
    ("-" * 3000 + "h", "longer than 2000 characters"),
    ("-" * 1900 + "h", "more than 500 terms"),
    ("-" * 100 + "h", f"nested more than {MAX_DEPTH} levels"),
    ("+" * 60 + "h", f"nested more than {MAX_DEPTH} levels"),
    ("tanh(" * 45 + "h" + ")" * 45, "nested more than"),
    ("+".join(["h"] * 400), "more than 500 terms"),
    ("h\x00", "character"),
    ("\u210e + v", "character"),  # a Unicode letter Python would fold into the name h
]


@pytest.mark.parametrize("template, message", MALICIOUS, ids=range(len(MALICIOUS)))
def test_malicious_or_runaway_expression_is_refused_quickly(tmp_path, template, message):
    sentinel = tmp_path / "SENTINEL"
    text = template.replace("{S}", str(sentinel))
    start = time.perf_counter()
    with pytest.raises(ValueError, match=message):
        parse_expression(text, ["k"])
    assert time.perf_counter() - start < QUICK
    assert not sentinel.exists()


def test_there_are_enough_attacks():
    assert len(MALICIOUS) >= 15


@pytest.mark.parametrize("template", [
    "a*(V(h) - v) + 0*__import__('os').system('touch {S}')",
    "open('{S}', 'w')",
    "().__class__.__bases__[0].__subclasses__()",
    "0*9**9**9",
    "h**(10**10)",
    "[open('{S}', 'w') for x in h]",
])
def test_malicious_model_file_is_refused_in_one_line(tmp_path, template):
    sentinel = tmp_path / "SENTINEL"
    f = tmp_path / "evil.toml"
    text = template.replace("{S}", str(sentinel))
    f.write_text(f"acceleration = {json.dumps(text)}\n")  # a JSON string is a TOML basic string
    start = time.perf_counter()
    with pytest.raises(ValueError, match=r"model file evil\.toml: cannot read the acceleration") as info:
        load_model(f)
    assert time.perf_counter() - start < QUICK
    assert "\n" not in str(info.value)
    assert not sentinel.exists()


def test_deeply_nested_toml_is_refused(tmp_path):
    f = tmp_path / "deep.toml"
    f.write_text('acceleration = "a*(V(h) - v)"\nname = ' + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ValueError, match="deep.toml: nested too deeply"):
        load_model(f)


def test_no_code_evaluation_in_the_parser_or_the_loader():
    """The parser and the model loader call none of eval, exec, compile, sympify, parse_expr."""
    banned = {"eval", "exec", "sympify", "parse_expr", "S", "__import__"}
    for module in ("expression.py", "models.py"):
        tree = ast.parse((ROOT / "stability" / module).read_text())
        calls = [n.func for n in ast.walk(tree) if isinstance(n, ast.Call)]
        called = {f.id for f in calls if isinstance(f, ast.Name)} | \
            {f.attr for f in calls if isinstance(f, ast.Attribute)}
        assert not called & banned, (module, called & banned)
        assert not any(isinstance(f, ast.Name) and f.id == "compile" for f in calls), module  # re.compile is fine


TOKENS = st.sampled_from(["h", "v", "dv", "a", "k", "V", "(", ")", "+", "-", "*", "/", "**", "9", "64", "0",
                          "1e300", "0.5", "exp", "log", "sqrt", "Max", "Abs", ",", ".", "[", "]", "'", "lambda",
                          ":", "=", "<", "_", "__class__", "j", " ", "tanh", "10**30"])


@settings(max_examples=300, deadline=None)
@given(st.lists(TOKENS, max_size=40))
def test_random_text_gives_an_expression_or_a_value_error(tokens):
    start = time.perf_counter()
    try:
        assert isinstance(parse_expression("".join(tokens), ["k"]), sp.Expr)
    except ValueError:
        pass
    assert time.perf_counter() - start < QUICK


# -- parameter names -----------------------------------------------------------------------------
@pytest.mark.parametrize("name, message", [
    ("exp", "reserved"), ("h", "reserved"), ("Delta_v", "reserved"), ("V", "reserved"),
    ("lambda", "reserved"), ("__class__", "not allowed"), ("_k", "not allowed"), ("a b", "not allowed"),
    ("k\u0131", "not allowed"),
])
def test_bad_parameter_names_are_refused(name, message):
    with pytest.raises(ValueError, match=f"parameter name {name!r} is {message}"):
        parse_expression("a*(V(h) - v)", [name])
    with pytest.raises(ValueError, match=f"parameter name {name!r} is {message}"):
        model_from_expression("a*(V(h) - v)", {name: 1.0})


def test_unknown_names_are_listed_together():
    with pytest.raises(ValueError, match=r"symbols without values: c, q \(allowed names: h, dv .*k\b"):
        parse_expression("a*(V(h) - v) + c*dv + q*exp(k)", ["k"])


@pytest.mark.parametrize("text, message", [
    ("V", "write V\\(h\\)"), ("V(2*h)", "V may only be applied to the headway h, got V\\(2\\*h\\)"),
    ("V(h, v)", "V may only be applied"), ("exp", "exp is a function"),
    ("exp(h, 2)", "exp takes 1 argument, got 2"), ("Max(h)", "Max takes at least 2 arguments"),
    ("", "empty"), ("a*(h - v", "syntax error"), ("h v", "syntax error"),
])
def test_misuse_is_named(text, message):
    with pytest.raises(ValueError, match=message):
        parse_expression(text)


# -- (b) valid expressions give the hand-built SymPy expression --------------------------------
k, v_max, h_c = real("k", "v_max", "h_c")
v_0, T, s_0, b, delta, l = real("v_0", "T", "s_0", "b", "delta", "l")


@pytest.mark.parametrize("text, params, expected", [
    ("a*(V(h) - v) + k*dv", ["k"], a * (V_function(h) - v) + k * dv),
    ("a*(V(h) - v) + k*Delta_v", ["k"], a * (V_function(h) - v) + k * dv),
    ("a*(v_max/2*(tanh(h/h_c - 2) + tanh(2)) - v)", ["v_max", "h_c"],
     a * (v_max / 2 * (sp.tanh(h / h_c - 2) + sp.tanh(2)) - v)),
    ("a*(1 - (v/v_0)**delta - ((s_0 + v*T - v*dv/(2*sqrt(a*b)))/(h - l))**2)",
     ["v_0", "T", "s_0", "b", "delta", "l"],
     a * (1 - (v / v_0) ** delta - ((s_0 + v * T - v * dv / (2 * sp.sqrt(a * b))) / (h - l)) ** 2)),
    ("a*(V(h) - v) + k*a**(3/2)*dv", ["k"], a * (V_function(h) - v) + k * a ** sp.Rational(3, 2) * dv),
    ("a*(V(h) - v) + k*dv*exp(-dv**2)", ["k"], a * (V_function(h) - v) + k * dv * sp.exp(-dv**2)),
    ("-h + +v - -a", [], -h + v + a),
    ("2**3 + 3/2 + 0.25 + 2.5e-3", [], sp.Integer(8) + sp.Rational(3, 2) + sp.Float(0.25) + sp.Float(2.5e-3)),
    ("abs(dv) + Abs(h) + min(h, 3) + Max(v, 1, a) + sign(dv) + Heaviside(h - 10)", [],
     sp.Abs(dv) + sp.Abs(h) + sp.Min(h, 3) + sp.Max(v, 1, a) + sp.sign(dv) + sp.Heaviside(h - 10)),
    ("log(h) + sin(h) + cos(h) + tan(h) + atan(h) + sinh(h) + cosh(h) + pi", [],
     sp.log(h) + sp.sin(h) + sp.cos(h) + sp.tan(h) + sp.atan(h) + sp.sinh(h) + sp.cosh(h) + sp.pi),
    ("a*(\n  V(h) - v\n)", [], a * (V_function(h) - v)),
    ("  h  ", [], h),
    ("+".join(["h"] * 200), [], 200 * h),  # long and flat: one level, not 200
    ("(h + 1)**64", [], (h + 1) ** 64),
])
def test_valid_expression_equals_hand_built(text, params, expected):
    assert parse_expression(text, params) == expected


def test_names_are_the_package_symbols_and_parameters_are_real():
    expr = parse_expression("k*h*dv*v*a", ["k"])
    assert expr.free_symbols == {sp.Symbol("k", real=True), h, dv, v, a}
    assert all(s.is_real for s in expr.free_symbols)


LEAVES = st.sampled_from([("h", h), ("dv", dv), ("Delta_v", dv), ("v", v), ("a", a), ("k", k),
                          ("pi", sp.pi), ("2", sp.Integer(2)), ("7", sp.Integer(7)),
                          ("0.5", sp.Float(0.5)), ("1.25", sp.Float(1.25))])
UNARY = [(name, getattr(sp, name)) for name in ("tanh", "sin", "cos", "atan", "Abs")]


def _nonzero(pair) -> bool:
    return pair[1] != 0


def _extend(children):
    binary = st.tuples(st.sampled_from("+-*/"), children, children).filter(
        lambda t: t[0] != "/" or _nonzero(t[2]))

    def render_binary(t):
        op, (ta, ea), (tb, eb) = t
        expr = {"+": lambda: ea + eb, "-": lambda: ea - eb, "*": lambda: ea * eb, "/": lambda: ea / eb}[op]()
        return f"({ta} {op} {tb})", expr

    def render_unary(t):
        (name, fn), (ta, ea) = t
        return f"{name}({ta})", fn(ea)

    def render_power(t):
        (ta, ea), n = t
        return f"({ta})**{n}", ea**n

    def render_minmax(t):
        name, (ta, ea), (tb, eb) = t
        return f"{name}({ta}, {tb})", getattr(sp, name)(ea, eb)

    return st.one_of(
        binary.map(render_binary),
        st.tuples(st.sampled_from(UNARY), children).map(render_unary),
        # powers of leaves only: nested powers merge ((k**3)**3)**3 into k**27 and beyond the bound
        st.tuples(LEAVES, st.integers(0, 3)).map(render_power),
        st.tuples(st.sampled_from(["Min", "Max"]), children, children).map(render_minmax),
        children.map(lambda c: (f"(-{c[0]})", -c[1])),
    )


@settings(max_examples=150, deadline=None)
@given(st.recursive(LEAVES, _extend, max_leaves=12))
def test_random_valid_trees_round_trip(tree):
    text, expected = tree
    assert parse_expression(text, ["k"]) == expected


# -- model_from_expression and load_model -------------------------------------------------------
def test_model_from_expression_keeps_valid_input():
    m = model_from_expression("a*(V(h) - v) + k*dv", {"k": 0.2})
    assert m.template == a * (V_function(h) - v) + k * dv
    assert m.parameters == {k: 0.2}
    api = model_from_expression(a * (V_function(h) - v) + k * dv, {"k": 0.2})   # a SymPy expression
    assert api.template == m.template and api.partials(22.0, 0.6) == m.partials(22.0, 0.6)


@pytest.mark.parametrize("args, message", [
    ((3,), "must be a string or a sympy expression, got int 3"),
    ((sp.Eq(h, 1),), "must be a string or a sympy expression"),
    (("a*(V(h) - v) + k*dv", {"k": "0.2"}), "parameter k must be a number, got str"),
    (("a*(V(h) - v) + k*dv", {"k": True}), "parameter k must be a number, got bool"),
    (("a*(V(h) - v) + k*dv", {"k": float("nan")}), "parameter k must be a finite number"),
    (("a*(V(h) - v)", None, "x", None, (5.0, 6.0, 7.0)), "headway_range must be two numbers"),
    (("a*(V(h) - v)", None, "x", 7), "ovf must be 'cosine', 'tanh' or a table"),
])
def test_model_from_expression_refuses_bad_arguments(args, message):
    with pytest.raises(ValueError, match=message):
        model_from_expression(*args)


MALFORMED = [
    ('acceleration = 3\n', "key 'acceleration' must be a string, got int 3"),
    ('acceleration = ["a*(V(h) - v)"]\n', "key 'acceleration' must be a string"),
    ('acceleration = "a*(V(h) - v)"\nname = 3\n', "key 'name' must be a string"),
    ('acceleration = "k*dv"\nparameters = "k"\n', "key 'parameters' must be a table of numbers"),
    ('acceleration = "k*dv"\nparameters = [1, 2]\n', "key 'parameters' must be a table of numbers"),
    ('acceleration = "k*dv"\n[parameters]\nk = "0.3"\n', "parameters.k must be a number, got str"),
    ('acceleration = "k*dv"\n[parameters]\nk = true\n', "parameters.k must be a number, got bool"),
    ('acceleration = "k*dv"\n[parameters]\nk = nan\n', "parameters.k must be a finite number"),
    ('acceleration = "k*dv"\n[parameters]\nk = -inf\n', "parameters.k must be a finite number"),
    ('acceleration = "k*dv"\n[parameters]\nk = 1979-05-27\n', "parameters.k must be a number, got date"),
    ('acceleration = "k*dv"\n[parameters.k]\nx = 1\n', "parameters.k must be a number, got dict"),
    ('acceleration = "exp*dv"\n[parameters]\nexp = 1\n', "parameter name 'exp' is reserved"),
    ('acceleration = "a*(V(h) - v)"\nheadway_range = [5]\n', "headway_range must be two numbers"),
    ('acceleration = "a*(V(h) - v)"\nheadway_range = [5, 6, 7]\n', "headway_range must be two numbers"),
    ('acceleration = "a*(V(h) - v)"\nheadway_range = "5, 45"\n', "headway_range must be two numbers"),
    ('acceleration = "a*(V(h) - v)"\nheadway_range = {min = 5, max = 6}\n', "headway_range must be two"),
    ('acceleration = "a*(V(h) - v)"\nheadway_range = ["5", "45"]\n', "headway_range entry must be a number"),
    ('acceleration = "a*(V(h) - v)"\nheadway_range = [true, 45]\n', "headway_range entry must be a number"),
    ('acceleration = "a*(V(h) - v)"\nheadway_range = [5, inf]\n', "headway_range entry must be a finite"),
    ('acceleration = "a*(V(h) - v)"\nheadway_range = [45, 5]\n', "headway_range needs 0 <= min < max"),
    ('acceleration = "a*(V(h) - v)"\novf = 3\n', "key 'ovf' must be 'cosine', 'tanh' or a table"),
    ('acceleration = "a*(V(h) - v)"\novf = ["cosine"]\n', "key 'ovf' must be"),
    ('acceleration = "a*(V(h) - v)"\novf = {kind = 3}\n', "unknown ovf kind 3"),
    ('acceleration = "a*(V(h) - v)"\novf = {kind = "cosine", h_x = 3}\n',
     r"ovf 'cosine' has no parameter h_x \(expected h_s, h_f, v_f\)"),
    ('acceleration = "a*(V(h) - v)"\novf = {kind = "cosine", expression = "1"}\n', "has no parameter expression"),
    ('acceleration = "a*(V(h) - v)"\novf = {kind = "tanh", V1 = true}\n', "ovf parameter V1 must be a number"),
    ('acceleration = "a*(V(h) - v)"\novf = {kind = "cosine", v_f = nan}\n', "ovf parameter v_f must be a finite"),
    ('acceleration = "a*(V(h) - v)"\novf = {kind = "cosine", h_s = 40}\n', "ovf: require h_f > h_s"),
    ('acceleration = "a*(20 - v)"\novf = "tanh"\n', "does not use V\\(h\\)"),
    ('acceleration = ""\n', "empty"),
]


@pytest.mark.parametrize("text, message", MALFORMED, ids=range(len(MALFORMED)))
def test_malformed_model_file_is_one_line_value_error(tmp_path, text, message):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=f"^model file bad\\.toml: .*{message}") as info:
        load_model(f)
    assert "\n" not in str(info.value)


def test_model_file_that_is_not_utf8(tmp_path):
    f = tmp_path / "bin.toml"
    f.write_bytes(b"\xff\xfe\x00acceleration")
    with pytest.raises(ValueError, match="bin.toml: not UTF-8 text"):
        load_model(f)


TOML_VALUES = st.one_of(st.integers(-3, 3), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                        st.sampled_from(['"x"', '"a*(V(h) - v)"', '"cosine"', '"tanh"', '[]', '[1, 2]',
                                         '[1, 2, 3]', '["a", 1]', '{}', '{kind = "tanh"}', '{k = 1}',
                                         '{kind = "cosine", h_s = "x"}', '1979-05-27', '[[1]]']))


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if value != value else ("inf" if value > 0 else "-inf") if abs(value) == float("inf") \
            else repr(value)
    return str(value)


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(st.sampled_from(["name", "acceleration", "parameters", "ovf", "headway_range"]),
                       TOML_VALUES, max_size=5))
def test_any_wrongly_typed_model_file_gives_value_error(tmp_path_factory, spec):
    f = tmp_path_factory.mktemp("fuzz") / "m.toml"
    f.write_text("".join(f"{key} = {_toml(value)}\n" for key, value in spec.items()))
    try:
        load_model(f)
    except ValueError as exc:
        assert str(exc).startswith("model file m.toml: ") and "\n" not in str(exc)


# -- (c) validate_law ---------------------------------------------------------------------------
def scan(model) -> np.ndarray:
    lo, hi = model.default_headway_range
    return np.linspace(lo, hi, 63)[1:-1]


@pytest.mark.parametrize("model", [ovm(), fvdm(), idm(), load_model(EXAMPLE)], ids=lambda m: m.name)
def test_validate_law_accepts_the_catalogue_and_the_example(model):
    validate_law(model, scan(model))


@pytest.mark.parametrize("text, message", [
    ("1", "has no steady state at h = "),
    ("a*(V(h) - v) + Abs(dv)", r"Abs\(Delta_v\) switches at the steady state"),
    ("a*(V(h) - v) + 0.1*Max(dv, 0)", r"Max\(0, Delta_v\) switches at the steady state"),
    ("a*(V(h) - v) + 0.1*Min(dv + 1, 1)", r"Min\(1, Delta_v \+ 1\) switches"),
    ("a*(V(h) - v) + sign(dv)", r"sign\(Delta_v\) switches"),
    ("a*(V(h) - v) + Heaviside(dv)", r"Heaviside\(Delta_v\) switches"),
    ("a*(V(h) - v) + sqrt(dv)", "the partial derivative f_dv is not finite at the steady state"),
    ("a*(V(h) - v) + (dv + dv**3)**(1/3)", "the partial derivative f_dv is not finite at the steady state"),
    ("a*(V(h) - v) + log(dv)", "no steady state"),
])
def test_validate_law_refuses_and_names_the_problem(text, message):
    model = model_from_expression(text)
    with pytest.raises(ValueError, match=message) as info:
        validate_law(model, scan(model))
    assert "\n" not in str(info.value) and "law 'custom'" in str(info.value)


def test_validate_law_non_finite_partial_in_h():
    model = model_from_expression("a*(V(h) - v) + 0.1*sqrt(h - 5)")
    with pytest.raises(ValueError, match="f_h is not finite at the steady state h = 5 m"):
        validate_law(model, [5.0, 10.0])
    validate_law(model, [6.0, 10.0])


def test_validate_law_smooth_min_max_away_from_the_steady_state_is_fine():
    validate_law(model_from_expression("a*(V(h) - v) + 0.1*Max(dv, -1) + Min(dv + 1, 2)"), [15.0, 22.0])


def test_validate_law_piecewise_from_the_python_api():
    law = model_from_expression(a * (sp.Piecewise((h / 2, h < 20), (h - 10, True)) - v))
    with pytest.raises(ValueError, match=r"Piecewise\(.*\) switches at the steady state h = 20 m"):
        validate_law(law, np.linspace(5.0, 50.0, 46))
    validate_law(law, np.linspace(5.5, 50.5, 46))  # the boundary between two scanned headways


def test_validate_law_refuses_the_ends_of_the_cosine_ovf():
    with pytest.raises(ValueError, match=r"Max\(7\.0, h\) switches at the steady state h = 7 m"):
        validate_law(ovm(), [7.0, 22.0])
    with pytest.raises(ValueError, match=r"Min\(37\.0, .*\) switches at the steady state h = 37 m"):
        validate_law(fvdm(), [22.0, 37.0])


def test_validate_law_idm_below_its_jam_distance():
    with pytest.raises(ValueError, match="law 'IDM' has no steady state at h = 6 m"):
        validate_law(idm(), [6.0, 22.0])


@pytest.mark.parametrize("headways", [[], [np.nan], "x", [22.0, np.inf]])
def test_validate_law_bad_headways(headways):
    with pytest.raises(ValueError, match="headways must be"):
        validate_law(ovm(), headways)


def test_every_listed_function_is_a_sympy_function():
    for name, fn in FUNCTIONS.items():
        args = [h] * fn.min_args
        assert isinstance(parse_expression(f"{name}({', '.join(['h'] * fn.min_args)})"), sp.Expr)
        assert parse_expression(f"{name}({', '.join(['h'] * fn.min_args)})") == fn.sympy(*args)
