"""A catalogue of base car-following laws, and user-defined laws from an expression or a file.

Every law is a :class:`~stability.base.CarFollowingModel`: one SymPy expression
``x'' = f(h, dv, v)`` in the package's symbols (:mod:`stability.symbols`: headway ``h``,
relative speed ``Delta_v`` = speed ahead minus own speed, own speed ``v``, sensitivity ``a``)
and named parameters. The stability engine differentiates that expression and the simulator
compiles it, so a law defined once is analysed and simulated consistently.

* :func:`~stability.base.ovm`: Bando et al. (1995), ``a [V(h) - v]``.
* :func:`fvdm`: the full velocity difference model of Jiang, Wu & Zhu (2001),
  ``a [V(h) - v] + lambda_dv Delta_v``.
* :func:`idm`: the intelligent driver model of Treiber, Hennecke & Helbing (2000),
  ``a [1 - (v/v_0)^delta - (s*/s)^2]``, ``s* = s_0 + v T - v Delta_v / (2 sqrt(a b))``, with
  the gap ``s = h - l`` (``h`` is front to front).
* :func:`model_from_expression` and :func:`load_model` (a TOML or Python file): your own law.
  A TOML file is data: its formula is read by a whitelist parser (``stability.expression``),
  never evaluated; a Python file is a plugin, run with your permissions.
* :func:`validate_law`: refuses a law the linear analysis cannot use on given headways (no
  steady state, a non-finite partial, a kink at the steady state).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import numbers
import runpy
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import sympy as sp

from .base import CarFollowingModel, V_function, ovm
from .expression import parameter_symbols, parse_expression
from .ovf import CosineOVF, OptimalVelocity, TanhOVF
from .symbols import a, dv, h, v

__all__ = ["fvdm", "idm", "BASE_MODELS", "base_model", "model_from_expression", "load_model",
           "resolve_base", "validate_law"]

#: Weight of the relative-speed term of the FVDM, 1/s.
_lambda_dv = sp.Symbol("lambda_dv", nonnegative=True)
_v0, _T, _s0, _b, _delta, _l = sp.symbols("v_0 T s_0 b delta l", positive=True)


def fvdm(V: OptimalVelocity | None = None, lambda_dv: float = 0.5) -> CarFollowingModel:
    """The full velocity difference model ``a [V(h) - v] + lambda_dv Delta_v`` (Jiang et al. 2001).

    Parameters
    ----------
    V : OptimalVelocity, optional
        Default: the paper's cosine OVF ``(7, 37, 20)``.
    lambda_dv : float
        Weight of the relative speed, 1/s (Jiang et al. use 0.5).

    Examples
    --------
    >>> m = fvdm()
    >>> m.template
    Delta_v*lambda_dv + a*(-v + V(h))
    >>> [round(float(x), 6) for x in m.partials(22.0, 0.6)]    # f_h = a V', f_dv, f_v = -a
    [0.628319, 0.5, -0.6]
    """
    V = CosineOVF() if V is None else V
    k = _lambda_dv
    return CarFollowingModel(a * (V.expression - v) + k * dv, {k: float(lambda_dv)}, name="FVDM",
                             ovf=V, template=a * (V_function(h) - v) + k * dv)


def idm(v0: float = 33.3, T: float = 1.6, s0: float = 2.0, b: float = 1.67, delta: float = 4.0,
        length: float = 5.0, h_max: float = 60.0) -> CarFollowingModel:
    """The intelligent driver model (Treiber, Hennecke & Helbing 2000), ``a`` its maximum acceleration.

    ``x'' = a [1 - (v/v_0)^delta - (s*/s)^2]`` with ``s = h - l`` and
    ``s* = s_0 + v T - v Delta_v / (2 sqrt(a b))`` (``Delta_v`` is the speed ahead minus own
    speed, so an approaching vehicle has ``Delta_v < 0``). The original form, without the later
    ``max(0, .)`` on the dynamic part of ``s*`` (it does not act near a steady state).

    Parameters
    ----------
    v0, T, s0, b, delta : float
        Desired speed (m/s), time gap (s), jam distance (m), comfortable deceleration
        (m/s^2), acceleration exponent. Defaults: Treiber et al.'s highway values.
    length : float
        Vehicle length ``l`` (m); the paper's simulator uses 5 m.
    h_max : float
        Upper end of the default headway scan, m (the lower end is ``l + s_0``).

    Examples
    --------
    >>> m = idm()
    >>> round(float(m.equilibrium_speed(22.0)), 6)
    9.342042
    >>> m.sensitivity_form              # partials are polynomials of degree 2 in sqrt(a)
    (2, 2)
    """
    for name, val in (("v0", v0), ("T", T), ("s0", s0), ("b", b), ("delta", delta)):
        if not val > 0:
            raise ValueError(f"IDM parameter {name} must be > 0, got {val}")
    if not length >= 0:
        raise ValueError(f"IDM vehicle length must be >= 0 m, got {length}")
    s_star = _s0 + v * _T - v * dv / (2 * sp.sqrt(a * _b))
    law = a * (1 - (v / _v0) ** _delta - (s_star / (h - _l)) ** 2)
    params = {_v0: v0, _T: T, _s0: s0, _b: b, _delta: delta, _l: length}
    return CarFollowingModel(law, {k: float(x) for k, x in params.items()}, name="IDM",
                             headway_range=(length + s0, float(h_max)))


#: Catalogue models by name, for the command-line ``--base`` option.
BASE_MODELS: dict[str, Callable[..., CarFollowingModel]] = {"ovm": ovm, "fvdm": fvdm, "idm": idm}


def base_model(name: str, **params: float | OptimalVelocity) -> CarFollowingModel:
    """A catalogue model by name (``"ovm"``, ``"fvdm"``, ``"idm"``) with keyword parameters.

    Examples
    --------
    >>> base_model("idm", T=1.2).parameters[sp.Symbol("T", positive=True)]
    1.2
    """
    key = name.lower()
    if key not in BASE_MODELS:
        raise ValueError(f"unknown base model {name!r}: expected one of {', '.join(BASE_MODELS)} "
                         f"or a model file (.toml or .py)")
    factory = BASE_MODELS[key]
    allowed = list(inspect.signature(factory).parameters)
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ValueError(f"base model {key!r} has no parameter {', '.join(unknown)}: expected "
                         f"{', '.join(x for x in allowed if x != 'V')}")
    return factory(**params)


def _number(value: Any, what: str) -> float:
    """``value`` as a finite float; bools, strings and non-finite values refused (one line)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{what} must be a number, got {_describe(value)}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{what} must be a finite number, got {out}")
    return out


def _describe(value: Any) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


_OVF_KINDS: dict[str, type[OptimalVelocity]] = {"cosine": CosineOVF, "tanh": TanhOVF}


def _ovf(spec: str | Mapping[str, Any] | OptimalVelocity | None) -> OptimalVelocity:
    if isinstance(spec, OptimalVelocity):
        return spec
    if spec is None or isinstance(spec, str):
        spec = {"kind": spec or "cosine"}
    elif not isinstance(spec, Mapping):
        raise ValueError(f"ovf must be 'cosine', 'tanh' or a table with kind and the OVF's parameters, "
                         f"got {_describe(spec)}")
    spec = dict(spec)
    kind = spec.pop("kind", "cosine")
    if not isinstance(kind, str) or kind.lower() not in _OVF_KINDS:
        raise ValueError(f"unknown ovf kind {kind!r}: expected 'cosine' or 'tanh'")
    cls = _OVF_KINDS[kind.lower()]
    allowed = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(str(k) for k in spec if k not in allowed)
    if unknown:
        raise ValueError(f"ovf {kind.lower()!r} has no parameter {', '.join(unknown)} "
                         f"(expected {', '.join(allowed)})")
    values: dict[str, Any] = {k: _number(x, f"ovf parameter {k}") for k, x in spec.items()}
    try:
        return cls(**values)
    except ValueError as exc:
        raise ValueError(f"ovf: {exc}") from None


def _headway_range(value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (Sequence, np.ndarray)) \
            or len(value) != 2:
        raise ValueError(f"headway_range must be two numbers [min, max], got {_describe(value)}")
    lo, hi = (_number(x, "each headway_range entry") for x in value)
    if not 0 <= lo < hi:
        raise ValueError(f"headway_range needs 0 <= min < max, got [{lo:g}, {hi:g}]")
    return lo, hi


def _short(text: str, n: int = 80) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


def model_from_expression(acceleration: str | sp.Expr, parameters: Mapping[str, float] | None = None,
                          name: str = "custom", ovf: str | Mapping[str, Any] | OptimalVelocity | None = None,
                          headway_range: Sequence[float] | None = None) -> CarFollowingModel:
    """A base law from a SymPy expression or a string in ``h``, ``dv``, ``v``, ``a``, parameters.

    Parameters
    ----------
    acceleration : str or sympy.Expr
        ``f(h, dv, v)``. A string is read by the whitelist parser
        ``stability.expression.parse_expression`` (never evaluated as code): ``dv`` (or
        ``Delta_v``) is the relative speed, ``V(h)`` stands for an optimal velocity function
        (``ovf``), and the functions ``exp``, ``log``, ``sqrt``, ``tanh``, ``Max``... of
        ``stability.expression.FUNCTIONS`` may be used. A SymPy expression is taken as it is.
    parameters : mapping of str to float, optional
        Values of every other name in the expression.
    name : str
    ovf : {"cosine", "tanh"}, mapping or OptimalVelocity, optional
        The OVF bound to ``V(h)``; a mapping gives ``kind`` and the OVF's parameters
        (``h_s``, ``h_f``, ``v_f`` for the cosine one). Default: the paper's cosine OVF.
    headway_range : (float, float), optional
        Headways of the default stability scan, m.

    Raises
    ------
    ValueError
        A string outside the whitelist, a name without a value, a parameter that is not a
        finite number, a bad ``ovf`` or ``headway_range``.

    Examples
    --------
    >>> m = model_from_expression("a*(V(h) - v) + k*dv", {"k": 0.2}, name="OVM+dv")
    >>> [round(float(x), 6) for x in m.partials(22.0, 0.6)]
    [0.628319, 0.2, -0.6]
    >>> m.sensitivity_form
    (1, 1)
    """
    parameters = dict(parameters or {})
    values = {str(k): _number(x, f"parameter {k}") for k, x in parameters.items()}
    if isinstance(acceleration, str):
        syms = parameter_symbols(values)
        try:
            expr = parse_expression(acceleration, values)
        except ValueError as exc:
            raise ValueError(f"cannot read the acceleration {_short(acceleration)!r}: {exc}") from None
    elif isinstance(acceleration, sp.Expr):
        expr = acceleration  # the Python API: already an expression, nothing to parse
        syms = {k: sp.Symbol(k, real=True) for k in values}
    else:
        raise ValueError(f"the acceleration must be a string or a sympy expression, got "
                         f"{_describe(acceleration)}")
    values = {syms[str(k)]: values[str(k)] for k in parameters}
    hr = _headway_range(headway_range)
    if not expr.has(V_function):
        if ovf is not None:
            raise ValueError("an ovf is given but the acceleration does not use V(h)")
        return CarFollowingModel(expr, values, name=name, headway_range=hr)
    bad = {f for f in expr.atoms(V_function) if f.args != (h,)}
    if bad:
        raise ValueError(f"V may only be applied to the headway h, got {', '.join(map(str, bad))}")
    V = _ovf(ovf)
    return CarFollowingModel(expr.subs(V_function(h), V.expression), values, name=name, ovf=V,
                             template=expr, headway_range=hr)


#: Largest model file read, bytes (a law is a few lines).
_MAX_FILE_BYTES = 1_000_000
_TOML_KEYS = ("name", "acceleration", "parameters", "ovf", "headway_range")


def _checked_toml(spec: dict[str, Any]) -> dict[str, Any]:
    """The keys of a TOML model file, type by type; messages name the key."""
    unknown = set(spec) - set(_TOML_KEYS)
    if unknown:
        raise ValueError(f"unknown keys {', '.join(sorted(unknown))} (expected {', '.join(_TOML_KEYS)})")
    if "acceleration" not in spec:
        raise ValueError("missing key 'acceleration'")
    for key in ("name", "acceleration"):
        if key in spec and not isinstance(spec[key], str):
            raise ValueError(f"key {key!r} must be a string, got {_describe(spec[key])}")
    params = spec.get("parameters", {})
    if not isinstance(params, dict):
        raise ValueError(f"key 'parameters' must be a table of numbers, got {_describe(params)}")
    for k, x in params.items():
        _number(x, f"parameters.{k}")
    _headway_range(spec.get("headway_range"))
    ovf = spec.get("ovf")
    if ovf is not None and not isinstance(ovf, (str, dict)):
        raise ValueError(f"key 'ovf' must be 'cosine', 'tanh' or a table, got {_describe(ovf)}")
    return spec


def load_model(path: str | Path) -> CarFollowingModel:
    """A base law from a file: TOML (declarative data) or Python (a plugin, defines ``model``).

    A TOML file has the keys ``acceleration`` (a string, read by the whitelist parser as for
    :func:`model_from_expression`) and optionally ``name``, ``headway_range = [min, max]``, a
    table ``[parameters]`` of numbers and ``ovf`` (``"cosine"``, ``"tanh"`` or a table with
    ``kind`` and the OVF's parameters); a malformed file gives a one-line ``ValueError``
    naming the file and the key. A Python file is *run* (it is code, with your permissions: load
    only files you trust) and must bind ``model`` to a :class:`~stability.base.CarFollowingModel`.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "m.toml"
    >>> _ = f.write_text('name = "mine"\\nacceleration = "a*(V(h) - v)"\\n')
    >>> load_model(f).name
    'mine'
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file {str(path)!r} not found")
    if path.suffix == ".py":
        try:
            ns = runpy.run_path(str(path))
        except Exception as exc:  # the user's own code: report, do not trace back
            raise ValueError(f"model file {path.name}: {type(exc).__name__}: {exc}") from None
        model = ns.get("model")
        if not isinstance(model, CarFollowingModel):
            raise ValueError(f"model file {path.name} must define `model`, a stability.CarFollowingModel")
        return model
    if path.suffix != ".toml":
        raise ValueError(f"model file {path.name}: expected a .toml or .py file")
    try:
        if path.stat().st_size > _MAX_FILE_BYTES:
            raise ValueError(f"larger than {_MAX_FILE_BYTES} bytes")
        spec = _checked_toml(tomllib.loads(path.read_bytes().decode("utf-8")))
        return model_from_expression(spec["acceleration"], spec.get("parameters"), spec.get("name", path.stem),
                                     spec.get("ovf"), spec.get("headway_range"))
    except UnicodeDecodeError:
        raise ValueError(f"model file {path.name}: not UTF-8 text") from None
    except RecursionError:  # tomllib recurses into nested arrays and inline tables
        raise ValueError(f"model file {path.name}: nested too deeply") from None
    except ValueError as exc:  # tomllib.TOMLDecodeError is a ValueError too
        raise ValueError(f"model file {path.name}: {' '.join(str(exc).split())}") from None


def _with_parameters(model: CarFollowingModel, overrides: Mapping[str, float]) -> CarFollowingModel:
    by_name = {str(k): k for k in model.parameters}
    unknown = set(overrides) - set(by_name)
    if unknown:
        raise ValueError(f"model {model.name!r} has no parameter {', '.join(sorted(unknown))} (its "
                         f"parameters: {', '.join(sorted(by_name)) or 'none'})")
    params = dict(model.parameters)
    params.update({by_name[k]: float(x) for k, x in overrides.items()})
    return dataclasses.replace(model, parameters=params)


def resolve_base(spec: str, overrides: Sequence[str] = (), ovf: OptimalVelocity | None = None) -> CarFollowingModel:
    """The base law named on a command line: a catalogue name or a model file, with overrides.

    Parameters
    ----------
    spec : str
        ``"ovm"``, ``"fvdm"``, ``"idm"``, or the path of a ``.toml``/``.py`` model file.
    overrides : sequence of str
        ``NAME=VALUE`` items: keyword parameters of a catalogue model (e.g. ``T=1.2``), or
        parameters of a file model.
    ovf : OptimalVelocity, optional
        The OVF of the OVM and FVDM (default: the paper's cosine OVF).

    Examples
    --------
    >>> resolve_base("fvdm", ["lambda_dv=0.3"]).parameters
    {lambda_dv: 0.3}
    """
    values: dict[str, float] = {}
    for item in overrides:
        key, sep, val = item.partition("=")
        try:
            values[key.strip()] = float(val)
        except ValueError:
            sep = ""
        if not sep or not key.strip():
            raise ValueError(f"bad model parameter {item!r}: expected NAME=VALUE with a number")
    if spec.lower() in BASE_MODELS:
        params: dict[str, float | OptimalVelocity] = dict(values)
        if ovf is not None:
            if spec.lower() == "idm":
                raise ValueError("the IDM has no optimal velocity function: --ovf does not apply")
            params = {"V": ovf, **values}
        return base_model(spec, **params)
    if not spec.endswith((".toml", ".py")):
        raise ValueError(f"unknown base model {spec!r}: expected one of {', '.join(BASE_MODELS)} "
                         f"or a model file (.toml or .py)")
    model = load_model(spec)
    return _with_parameters(model, values) if values else model


#: Sensitivities at which :func:`validate_law` checks the steady state and the partials.
_CHECK_SENSITIVITIES = (1.0, 0.5)
#: Functions whose derivative jumps where their argument(s) switch.
_SWITCHING = (sp.Abs, sp.Max, sp.Min, sp.Piecewise, sp.sign, sp.Heaviside)


def _switch_quantities(node: sp.Basic) -> list[sp.Expr]:
    """Quantities that vanish where ``node`` switches (for Max/Min: its arguments, compared)."""
    if isinstance(node, sp.Piecewise):
        out: list[sp.Expr] = []
        for _, cond in node.args:
            rels = [cond] if isinstance(cond, sp.core.relational.Relational) else \
                sorted(cond.atoms(sp.core.relational.Relational), key=sp.default_sort_key)
            out.extend(r.lhs - r.rhs for r in rels)
        return out
    return list(node.args)


def _switches(node: sp.Basic, vals: list[np.ndarray], tol: float = 1e-9) -> np.ndarray:
    """Per headway: whether ``node`` sits on a switching point (its argument at 0, a tie)."""
    vals = [np.asarray(x, dtype=float) for x in vals]
    if isinstance(node, (sp.Max, sp.Min)):
        stack = np.sort(np.stack(np.broadcast_arrays(*vals)), axis=0)
        first, second = (stack[-1], stack[-2]) if isinstance(node, sp.Max) else (stack[0], stack[1])
        tie: np.ndarray = np.abs(first - second) <= tol * (1 + np.maximum(np.abs(first), np.abs(second)))
        return tie
    if not vals:
        return np.zeros((), dtype=bool)
    at_zero: np.ndarray = np.any(np.stack(np.broadcast_arrays(*[np.abs(x) <= tol for x in vals])), axis=0)
    return at_zero


def validate_law(model: CarFollowingModel, headways: npt.ArrayLike) -> None:
    """Refuse a law the linear analysis cannot use on these headways (one-line ValueError).

    Checked at every headway, at the sensitivities ``a = 1`` and ``a = 0.5``:

    * a steady state exists: the equilibrium speed of ``f(h, 0, v) = 0`` is finite;
    * the partial derivatives ``f_h``, ``f_dv``, ``f_v`` there are finite;
    * no ``Abs``, ``Max``, ``Min``, ``Piecewise``, ``sign`` or ``Heaviside`` of the law
      (the OVF's included) switches at the steady state ``(h, dv = 0, v)``: an argument of
      ``Abs``/``sign``/``Heaviside`` at zero, the leading arguments of ``Max``/``Min`` tied,
      or a ``Piecewise`` condition on its boundary. There the derivative is not defined
      (``Abs(dv)`` always switches at ``dv = 0``).

    Parameters
    ----------
    model : CarFollowingModel
        The base law.
    headways : array_like of float
        The headways (m) the analysis will use, e.g. a command's scan. The ends of an OVF's
        sensitive range are switching points of the cosine OVF: scan the open interval.

    Raises
    ------
    ValueError
        Naming the law, the failed check and the headway.

    Examples
    --------
    >>> import numpy as np
    >>> lo, hi = ovm().default_headway_range
    >>> validate_law(ovm(), np.linspace(lo, hi, 63)[1:-1])
    >>> validate_law(model_from_expression("a*(V(h) - v) + Abs(dv)"), [22.0])
    Traceback (most recent call last):
    ...
    ValueError: law 'custom': Abs(Delta_v) switches at the steady state h = 22 m, Delta_v = 0, v = 10 m/s (a = 1): its derivative is not defined there
    """  # noqa: E501 (a doctest's one-line error message)
    try:
        hw = np.asarray(headways, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"headways must be numbers, got {_describe(headways)}") from None
    if hw.size == 0 or not np.all(np.isfinite(hw)):
        raise ValueError(f"headways must be finite numbers, at least one, got {_describe(headways)}")
    label = f"law {model.name!r}"
    nodes = sorted({x for x in sp.preorder_traversal(model.law) if isinstance(x, _SWITCHING)},
                   key=sp.default_sort_key)
    groups = [_switch_quantities(x) for x in nodes]
    flat = [q for g in groups for q in g]
    quantities = sp.lambdify((h, dv, v, a), flat, "numpy") if flat else None
    zero = np.zeros_like(hw)
    failed = (ArithmeticError, ValueError, TypeError, NameError)  # NameError: lambdify lacks e.g. DiracDelta
    for sens in _CHECK_SENSITIVITIES:
        with np.errstate(all="ignore"):
            try:
                speed = np.asarray(model.equilibrium_speed(hw, sens), dtype=float)
            except failed:
                speed = np.full_like(hw, np.nan)
            bad = ~np.isfinite(speed)
            if bad.any():
                raise ValueError(f"{label} has no steady state at h = {hw[bad][0]:g} m (a = {sens:g}): "
                                 f"f(h, 0, v) = 0 has no finite solution v >= 0")
            # switching points first: there the partials may not even be printable (DiracDelta)
            try:
                values = [] if quantities is None else \
                    [np.broadcast_to(np.asarray(x, dtype=float), hw.shape)
                     for x in quantities(hw, zero, speed, np.full_like(hw, sens))]
            except failed:
                values = [np.full_like(hw, np.nan)] * len(flat)
        start = 0
        for node, group in zip(nodes, groups):
            vals = values[start:start + len(group)]
            start += len(group)
            if not vals:
                continue
            finite = np.all(np.isfinite(np.stack(vals)), axis=0)
            if not finite.all():
                i = np.flatnonzero(~finite)[0]
                raise ValueError(f"{label}: an argument of {_short(sp.sstr(node), 60)} is not finite at the "
                                 f"steady state h = {hw[i]:g} m, v = {speed[i]:g} m/s (a = {sens:g})")
            hit = np.broadcast_to(_switches(node, vals), hw.shape)
            if hit.any():
                i = np.flatnonzero(hit)[0]
                raise ValueError(f"{label}: {_short(sp.sstr(node), 60)} switches at the steady state "
                                 f"h = {hw[i]:g} m, Delta_v = 0, v = {speed[i]:g} m/s (a = {sens:g}): its "
                                 f"derivative is not defined there")
        with np.errstate(all="ignore"):
            try:
                parts: Sequence[np.ndarray] = model.partials(hw, sens, speed=speed, rel_speed=zero)
            except failed:
                parts = [np.full_like(hw, np.nan)] * 3
        for pname, part in zip(("f_h", "f_dv", "f_v"), parts):
            bad = ~np.isfinite(part)
            if bad.any():
                i = np.flatnonzero(bad)[0]
                raise ValueError(f"{label}: the partial derivative {pname} is not finite at the steady "
                                 f"state h = {hw[i]:g} m, v = {speed[i]:g} m/s (a = {sens:g})")
