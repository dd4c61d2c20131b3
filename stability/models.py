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
"""

from __future__ import annotations

import dataclasses
import inspect
import runpy
import tomllib
from tokenize import TokenError
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import sympy as sp

from .base import CarFollowingModel, V_function, ovm
from .ovf import CosineOVF, OptimalVelocity, TanhOVF
from .symbols import a, dv, h, v

__all__ = ["fvdm", "idm", "BASE_MODELS", "base_model", "model_from_expression", "load_model",
           "resolve_base"]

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


def base_model(name: str, **params: float) -> CarFollowingModel:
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


def _ovf(spec: str | Mapping[str, Any] | OptimalVelocity | None) -> OptimalVelocity:
    if isinstance(spec, OptimalVelocity):
        return spec
    kinds = {"cosine": CosineOVF, "tanh": TanhOVF}
    spec = {"kind": spec or "cosine"} if not isinstance(spec, Mapping) else dict(spec)
    kind = str(spec.pop("kind", "cosine")).lower()
    if kind not in kinds:
        raise ValueError(f"unknown ovf kind {kind!r}: expected 'cosine' or 'tanh'")
    try:
        return kinds[kind](**{k: float(x) for k, x in spec.items()})
    except TypeError as exc:
        raise ValueError(f"bad ovf parameter: {exc}") from None


def model_from_expression(acceleration: str | sp.Expr, parameters: Mapping[str, float] | None = None,
                          name: str = "custom", ovf: str | Mapping[str, Any] | OptimalVelocity | None = None,
                          headway_range: Sequence[float] | None = None) -> CarFollowingModel:
    """A base law from a SymPy expression or a string in ``h``, ``dv``, ``v``, ``a``, parameters.

    Parameters
    ----------
    acceleration : str or sympy.Expr
        ``f(h, dv, v)``. In a string, ``dv`` (or ``Delta_v``) is the relative speed, any SymPy
        function may be used (``tanh``, ``exp``, ``sqrt``...), and ``V(h)`` stands for an
        optimal velocity function (``ovf``).
    parameters : mapping of str to float, optional
        Values of every other name in the expression.
    name : str
    ovf : {"cosine", "tanh"}, mapping or OptimalVelocity, optional
        The OVF bound to ``V(h)``; a mapping gives ``kind`` and the OVF's parameters
        (``h_s``, ``h_f``, ``v_f`` for the cosine one). Default: the paper's cosine OVF.
    headway_range : (float, float), optional
        Headways of the default stability scan, m.

    Examples
    --------
    >>> m = model_from_expression("a*(V(h) - v) + k*dv", {"k": 0.2}, name="OVM+dv")
    >>> [round(float(x), 6) for x in m.partials(22.0, 0.6)]
    [0.628319, 0.2, -0.6]
    >>> m.sensitivity_form
    (1, 1)
    """
    parameters = dict(parameters or {})
    syms = {str(k): sp.Symbol(str(k), real=True) for k in parameters}
    local = {**syms, "h": h, "dv": dv, "Delta_v": dv, "v": v, "a": a, "V": V_function}
    if isinstance(acceleration, str):
        try:
            expr = sp.parse_expr(acceleration, local_dict=local)
        except (SyntaxError, TypeError, ValueError, TokenError) as exc:
            raise ValueError(f"cannot read the acceleration {acceleration!r}: {exc}") from None
    else:
        expr = sp.sympify(acceleration)
    values = {syms.get(str(k), k): float(x) for k, x in parameters.items()}
    if not expr.has(V_function):
        if ovf is not None:
            raise ValueError("an ovf is given but the acceleration does not use V(h)")
        return CarFollowingModel(expr, values, name=name,
                                 headway_range=tuple(headway_range) if headway_range else None)
    bad = {f for f in expr.atoms(V_function) if f.args != (h,)}
    if bad:
        raise ValueError(f"V may only be applied to the headway h, got {', '.join(map(str, bad))}")
    V = _ovf(ovf)
    return CarFollowingModel(expr.subs(V_function(h), V.expression), values, name=name, ovf=V,
                             template=expr, headway_range=tuple(headway_range) if headway_range else None)


def load_model(path: str | Path) -> CarFollowingModel:
    """A base law from a file: TOML (declarative) or Python (defines ``model``).

    A TOML file has the keys ``acceleration`` (a string, as for :func:`model_from_expression`)
    and optionally ``name``, ``headway_range = [min, max]``, a table ``[parameters]`` and
    ``ovf`` (``"cosine"``, ``"tanh"`` or a table with ``kind`` and the OVF's parameters). A
    Python file is run and must bind ``model`` to a :class:`~stability.base.CarFollowingModel`.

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
        spec = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"model file {path.name}: {exc}") from None
    unknown = set(spec) - {"name", "acceleration", "parameters", "ovf", "headway_range"}
    if unknown:
        raise ValueError(f"model file {path.name}: unknown keys {', '.join(sorted(unknown))} (expected "
                         f"name, acceleration, parameters, ovf, headway_range)")
    if "acceleration" not in spec:
        raise ValueError(f"model file {path.name}: missing key 'acceleration'")
    return model_from_expression(spec["acceleration"], spec.get("parameters"), spec.get("name", path.stem),
                                 spec.get("ovf"), spec.get("headway_range"))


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
        if ovf is not None:
            if spec.lower() == "idm":
                raise ValueError("the IDM has no optimal velocity function: --ovf does not apply")
            values = {"V": ovf, **values}
        return base_model(spec, **values)
    if not spec.endswith((".toml", ".py")):
        raise ValueError(f"unknown base model {spec!r}: expected one of {', '.join(BASE_MODELS)} "
                         f"or a model file (.toml or .py)")
    model = load_model(spec)
    return _with_parameters(model, values) if values else model
