"""A whitelist parser for acceleration laws written as text (the ``acceleration`` of a model file).

A model file is data, so its formula must not be able to run code or exhaust the machine.
:func:`parse_expression` therefore never hands the text to ``eval``, ``exec``,
``sympy.sympify`` or ``sympy.parse_expr``: it reads it with Python's ``ast`` parser (syntax
only, nothing is executed) and builds the SymPy expression itself, node by node, from a short
list of allowed constructs. Anything else is refused with a ``ValueError`` that names the
offending construct.

**Allowed.**

* numbers: integer literals (at most ``MAX_INT_DIGITS`` = 30 digits) and finite float
  literals; not complex, not ``True``/``False``;
* names: ``h`` (headway), ``dv`` or ``Delta_v`` (relative speed), ``v`` (own speed), ``a``
  (sensitivity), the constant ``pi``, the parameter names given by the caller, and ``V``
  only as the call ``V(h)`` (the optimal velocity function);
* operators: unary ``+ -``, binary ``+ - * / **``, parentheses;
* calls, with positional arguments only, of the functions in ``FUNCTIONS``, each mapped to
  its SymPy function: ``exp``, ``log`` (natural), ``sqrt``, ``sin``, ``cos``, ``tan``,
  ``atan``, ``sinh``, ``cosh``, ``tanh``, ``Abs``/``abs``, ``sign``, ``Heaviside`` (one
  argument each) and ``Min``/``min``, ``Max``/``max`` (two or more). No ``Piecewise``: it
  would need comparisons and tuples.

**Bounds.** The text has at most ``MAX_LENGTH`` = 2000 characters (printable ASCII), at most
``MAX_NODES`` = 500 expression nodes and at most ``MAX_DEPTH`` = 40 levels of nesting
(brackets, operators, calls; a long flat sum or product counts as one level). A numeric
exponent may not exceed ``MAX_EXPONENT`` = 64 in magnitude (also after SymPy merges
``(x**a)**b``), and every purely numeric sub-expression must stay a finite real number of
moderate size (no ``9**9**9``, ``1/0``, ``log(0)``, ``exp(1000)``): this is checked with
floating-point arithmetic *before* SymPy computes anything exactly.
"""

from __future__ import annotations

import ast
import keyword
import math
import re
import warnings
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

import sympy as sp

from .base import V_function
from .symbols import a, dv, h, v

__all__ = ["parse_expression", "parameter_symbols", "AllowedFunction", "FUNCTIONS", "NAMES", "RESERVED",
           "MAX_LENGTH", "MAX_NODES", "MAX_DEPTH", "MAX_EXPONENT", "MAX_INT_DIGITS"]

#: Longest accepted text, characters.
MAX_LENGTH = 2000
#: Most expression nodes (names, numbers, operations, calls) in the parsed text.
MAX_NODES = 500
#: Deepest nesting of brackets and of operations.
MAX_DEPTH = 40
#: Largest magnitude of a numeric exponent.
MAX_EXPONENT = 64
#: Most digits of an integer literal.
MAX_INT_DIGITS = 30
#: Largest exact rational SymPy may compute (bits of numerator or denominator).
_MAX_BITS = 4096

#: The symbols a law may use, by the names the text may give them.
NAMES: dict[str, sp.Expr] = {"h": h, "dv": dv, "Delta_v": dv, "v": v, "a": a, "pi": sp.pi}


class AllowedFunction(NamedTuple):
    """A function a law may call: its SymPy form, the same on floats (for the size guards), and
    how many positional arguments it takes (``max_args=None``: any number from ``min_args``)."""

    sympy: Callable
    numeric: Callable[..., float]  # the same function on floats, for the size guards
    min_args: int
    max_args: int | None


def _sign(x: float) -> float:
    return float((x > 0) - (x < 0))


def _heaviside(x: float) -> float:
    return 0.0 if x < 0 else 1.0 if x > 0 else 0.5  # SymPy's Heaviside(0) = 1/2


_UNARY: dict[str, tuple[Any, Callable[..., float]]] = {
    "exp": (sp.exp, math.exp), "log": (sp.log, math.log), "sqrt": (sp.sqrt, math.sqrt),
    "sin": (sp.sin, math.sin), "cos": (sp.cos, math.cos), "tan": (sp.tan, math.tan),
    "atan": (sp.atan, math.atan), "sinh": (sp.sinh, math.sinh), "cosh": (sp.cosh, math.cosh),
    "tanh": (sp.tanh, math.tanh), "Abs": (sp.Abs, abs), "abs": (sp.Abs, abs),
    "sign": (sp.sign, _sign), "Heaviside": (sp.Heaviside, _heaviside)}

_VARIADIC: tuple[tuple[str, Any, Callable[..., float]], ...] = (
    ("Min", sp.Min, min), ("min", sp.Min, min), ("Max", sp.Max, max), ("max", sp.Max, max))

#: The functions a law may call, each mapped explicitly to its SymPy function.
FUNCTIONS: dict[str, AllowedFunction] = {
    **{name: AllowedFunction(s, f, 1, 1) for name, (s, f) in _UNARY.items()},
    **{name: AllowedFunction(s, f, 2, None) for name, s, f in _VARIADIC},
}

#: Names a parameter may not take: they already mean something in a law.
RESERVED = frozenset(NAMES) | frozenset(FUNCTIONS) | {"V"}

_OPERATORS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**",
              ast.FloorDiv: "//", ast.Mod: "%", ast.MatMult: "@", ast.LShift: "<<",
              ast.RShift: ">>", ast.BitOr: "|", ast.BitAnd: "&", ast.BitXor: "^",
              ast.UAdd: "unary +", ast.USub: "unary -", ast.Not: "not", ast.Invert: "~"}

#: How a refused node is named in the error message.
_REFUSED = {
    ast.Attribute: "attribute access", ast.Subscript: "subscript", ast.Slice: "slice",
    ast.Lambda: "lambda", ast.ListComp: "comprehension", ast.SetComp: "comprehension",
    ast.DictComp: "comprehension", ast.GeneratorExp: "comprehension (generator)",
    ast.JoinedStr: "f-string", ast.FormattedValue: "f-string", ast.Compare: "comparison",
    ast.BoolOp: "boolean operator (and/or)", ast.NamedExpr: "assignment expression (:=)",
    ast.Starred: "starred argument", ast.IfExp: "conditional expression (if/else)",
    ast.List: "list", ast.Tuple: "tuple", ast.Set: "set", ast.Dict: "dict",
    ast.Await: "await", ast.Yield: "yield", ast.YieldFrom: "yield",
}

_PARAMETER_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def parameter_symbols(names: Iterable[str]) -> dict[str, sp.Symbol]:
    """A real :class:`sympy.Symbol` per parameter name, after checking the name.

    Parameters
    ----------
    names : iterable of str
        Each must start with an ASCII letter, continue with letters, digits or ``_``, and be
        neither a Python keyword nor one of :data:`RESERVED`.

    Returns
    -------
    dict of str to sympy.Symbol

    Raises
    ------
    ValueError
        Naming the first bad name.

    Examples
    --------
    >>> parameter_symbols(["k", "v_max"])
    {'k': k, 'v_max': v_max}
    >>> parameter_symbols(["exp"])
    Traceback (most recent call last):
    ...
    ValueError: parameter name 'exp' is reserved (a Python keyword, a symbol or a function of the law): rename it
    """
    out = {}
    for name in names:
        name = str(name)
        if not _PARAMETER_NAME.fullmatch(name):
            raise ValueError(f"parameter name {name!r} is not allowed: use letters, digits and '_', "
                             f"starting with a letter")
        if keyword.iskeyword(name) or name in RESERVED:
            raise ValueError(f"parameter name {name!r} is reserved (a Python keyword, a symbol or a "
                             f"function of the law): rename it")
        out[name] = sp.Symbol(name, real=True)
    return out


def _short(text: str, n: int = 60) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


class _Builder:
    """Builds ``(expression, value)`` per node; ``value`` is the float value of a purely
    numeric sub-expression (else ``None``), used to refuse runaway numbers before SymPy
    computes them exactly."""

    def __init__(self, text: str, parameters: dict[str, sp.Symbol]):
        self.text = text
        self.names = {**NAMES, **parameters}
        self.unknown: dict[str, sp.Symbol] = {}

    def segment(self, node: ast.AST) -> str:
        return repr(_short(ast.get_source_segment(self.text, node) or type(node).__name__))

    def refuse(self, what: str, node: ast.AST) -> ValueError:
        return ValueError(f"{what} is not allowed: {self.segment(node)}")

    def finite(self, value: float | None, node: ast.AST) -> float | None:
        if value is not None and not math.isfinite(value):
            raise ValueError(f"{self.segment(node)} is not a finite number")
        return value

    def coefficient(self, expr: sp.Expr, power: float, node: ast.AST) -> int:
        """Bits of the exact rational coefficient of ``expr**power``, refused beyond _MAX_BITS."""
        coeff = expr.as_coeff_Mul()[0] if expr.is_Mul else expr
        if isinstance(coeff, sp.Float) and float(coeff) != 0.0:  # SymPy's floats go far beyond 1e308
            size = abs(float(coeff))
            if not math.isfinite(size) or abs(power * math.log10(size)) > 308:
                raise ValueError(f"{self.segment(node)} is too large a number")
        bits = max(abs(coeff.p).bit_length(), coeff.q.bit_length()) if isinstance(coeff, sp.Rational) else 0
        if bits * abs(power) > _MAX_BITS:
            raise ValueError(f"{self.segment(node)} is too large a number")
        return bits

    def result(self, expr: sp.Expr, value: float | None, node: ast.AST) -> tuple[sp.Expr, float | None]:
        self.coefficient(expr, 1, node)
        if value is None and isinstance(expr, sp.Number):  # e.g. h - h: a number after all
            try:
                value = float(expr) if expr.is_finite else math.nan
            except OverflowError:
                value = math.inf
        if expr.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
            raise ValueError(f"{self.segment(node)} is not finite (a division by zero?)")
        return expr, self.finite(value, node)

    def build(self, node: ast.AST, depth: int = 0) -> tuple[sp.Expr, float | None]:
        if depth > MAX_DEPTH:
            raise ValueError(f"the expression is nested more than {MAX_DEPTH} levels deep")
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.UnaryOp):
            if not isinstance(node.op, (ast.UAdd, ast.USub)):
                raise self.refuse(f"operator {_OPERATORS.get(type(node.op), '?')!r}", node)
            expr, value = self.build(node.operand, depth + 1)
            if isinstance(node.op, ast.UAdd):
                return expr, value
            return self.result(-expr, None if value is None else -value, node)
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, (ast.Add, ast.Sub)):
                return self.chain(node, depth, (ast.Add, ast.Sub))
            if isinstance(node.op, (ast.Mult, ast.Div)):
                return self.chain(node, depth, (ast.Mult, ast.Div))
            if isinstance(node.op, ast.Pow):
                return self.power(node, depth)
            raise self.refuse(f"operator {_OPERATORS.get(type(node.op), '?')!r}", node)
        if isinstance(node, ast.Call):
            return self.call(node, depth)
        raise self.refuse(_REFUSED.get(type(node), type(node).__name__), node)

    def constant(self, node: ast.Constant) -> tuple[sp.Expr, float]:
        value = node.value
        # bool is a subclass of int: test it first
        if isinstance(value, bool) or value is None or value is Ellipsis:
            raise self.refuse(f"literal {value!r}", node)
        if isinstance(value, int):
            if abs(value) >= 10**MAX_INT_DIGITS:
                raise ValueError(f"integer literal with more than {MAX_INT_DIGITS} digits is not allowed: "
                                 f"{self.segment(node)}")
            return sp.Integer(value), float(value)
        if isinstance(value, float):
            if not math.isfinite(value):
                raise ValueError(f"{self.segment(node)} is not a finite number")
            return sp.Float(value), value
        kinds = {str: "string", bytes: "bytes literal", complex: "complex number"}
        raise self.refuse(kinds.get(type(value), f"literal of type {type(value).__name__}"), node)

    def name(self, node: ast.Name) -> tuple[sp.Expr, float | None]:
        name = node.id
        if name in self.names:
            expr = self.names[name]
            return expr, (math.pi if expr is sp.pi else None)
        if name == "V":
            raise ValueError("V is the optimal velocity function: write V(h)")
        if name in FUNCTIONS:
            raise ValueError(f"{name} is a function: call it, e.g. {name}(h)")
        if name.startswith("_"):
            raise ValueError(f"name {name!r} is not allowed (names starting with '_' are refused)")
        # an unknown name: collected, reported together once the whole text has been read
        sym = self.unknown.setdefault(name, sp.Symbol(name, real=True))
        return sym, None

    def chain(self, node: ast.BinOp, depth: int, ops: tuple[type, ...]) -> tuple[sp.Expr, float | None]:
        # a + b - c + ... is a left-leaning tree as deep as it is long: read it flat so that
        # only genuine nesting counts against MAX_DEPTH (and the recursion stays shallow)
        whole = node
        items: list[tuple[type, ast.expr]] = []
        cur: ast.expr = node
        while isinstance(cur, ast.BinOp) and isinstance(cur.op, ops):
            items.append((type(cur.op), cur.right))
            cur = cur.left
        items.append((ops[0], cur))
        items.reverse()
        # folded left to right with SymPy's operators, exactly as Python would evaluate the
        # text (so the result equals a hand-built expression); the float value of the numeric
        # operands folded so far, which SymPy combines whatever symbols stand between them,
        # is checked at every step, before SymPy computes the exact number
        expr, known, numeric = None, None, True
        for op, operand in items:
            term, value = self.build(operand, depth + 1)
            if op is ast.Div and (value == 0.0 or term == 0):
                raise ValueError(f"division by zero: {self.segment(operand)}")
            numeric = numeric and value is not None
            if value is not None:
                if known is None:
                    known = 0.0 if op in (ast.Add, ast.Sub) else 1.0
                if op is ast.Add:
                    known += value
                elif op is ast.Sub:
                    known -= value
                elif op is ast.Mult:
                    known *= value
                else:
                    known /= value
                self.finite(known, whole)
            self.coefficient(term, 1, whole)
            if expr is None:
                expr = term
            elif op is ast.Add:
                expr = expr + term
            elif op is ast.Sub:
                expr = expr - term
            elif op is ast.Mult:
                expr = expr * term
            else:
                expr = expr / term
            self.coefficient(expr, 1, whole)
        return self.result(expr, known if numeric else None, whole)

    def power(self, node: ast.BinOp, depth: int) -> tuple[sp.Expr, float | None]:
        base, bval = self.build(node.left, depth + 1)
        exp, evalue = self.build(node.right, depth + 1)
        if evalue is not None and abs(evalue) > MAX_EXPONENT:
            raise ValueError(f"exponent {self.segment(node.right)} exceeds {MAX_EXPONENT} in magnitude")
        value = None
        if bval is not None and evalue is not None:
            if bval == 0.0 and evalue < 0:
                raise ValueError(f"division by zero: {self.segment(node)}")
            try:
                value = math.pow(bval, evalue)
            except OverflowError:
                raise ValueError(f"{self.segment(node)} is too large a number") from None
            except ValueError:
                raise ValueError(f"{self.segment(node)} is not a real number") from None
        if evalue is not None:  # SymPy raises an exact coefficient to the power: bound it first
            self.coefficient(base, evalue, node)
        expr = base**exp
        # (x**64)**64 collapses to x**4096, (2*x**64)**64 to 2**64*x**4096: bound the exponents
        # SymPy ends up with, too
        for factor in sp.Mul.make_args(expr):
            if isinstance(factor, sp.Pow) and factor.exp.is_Number and abs(factor.exp) > MAX_EXPONENT:
                raise ValueError(f"exponent of {self.segment(node)} exceeds {MAX_EXPONENT} in magnitude")
        return self.result(expr, value, node)

    def call(self, node: ast.Call, depth: int) -> tuple[sp.Expr, float | None]:
        if not isinstance(node.func, ast.Name):
            raise ValueError(f"calls are allowed only of function names, not of "
                             f"{self.segment(node.func)}")
        name = node.func.id
        if node.keywords:
            raise self.refuse("keyword argument", node)
        for arg in node.args:
            if isinstance(arg, ast.Starred):
                raise self.refuse("starred argument", arg)
        if name == "V":
            if len(node.args) != 1:
                raise ValueError(f"V may only be applied to the headway h, got {self.segment(node)}")
            arg, _ = self.build(node.args[0], depth + 1)
            if arg != h:
                raise ValueError(f"V may only be applied to the headway h, got V({arg})")
            return V_function(h), None
        if name not in FUNCTIONS:
            raise ValueError(f"unknown function {name!r} (allowed: {', '.join(FUNCTIONS)})")
        fn = FUNCTIONS[name]
        n = len(node.args)
        if n < fn.min_args or (fn.max_args is not None and n > fn.max_args):
            wanted = (f"{fn.min_args}" if fn.max_args == fn.min_args else f"at least {fn.min_args}")
            raise ValueError(f"{name} takes {wanted} argument{'s' * (fn.min_args > 1)}, got {n}: "
                             f"{self.segment(node)}")
        built = [self.build(arg, depth + 1) for arg in node.args]
        value = None
        if all(x is not None for _, x in built):
            try:
                value = float(fn.numeric(*(x for _, x in built)))
            except OverflowError:
                raise ValueError(f"{self.segment(node)} is too large a number") from None
            except (ValueError, ZeroDivisionError):
                raise ValueError(f"{self.segment(node)} is not a finite real number") from None
            self.finite(value, node)
        return self.result(fn.sympy(*(e for e, _ in built)), value, node)


def _bracket_depth(text: str) -> int:
    depth = deepest = 0
    for ch in text:
        if ch in "([{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in ")]}":
            depth -= 1
    return deepest


def parse_expression(text: str, parameters: Iterable[str] = ()) -> sp.Expr:
    """The SymPy expression of an acceleration law written as text, read by a whitelist.

    Parameters
    ----------
    text : str
        The law ``f(h, dv, v)``, e.g. ``"a*(V(h) - v) + k*dv"``. See the module documentation
        for what is allowed: the names ``h``, ``dv``/``Delta_v``, ``v``, ``a``, ``pi``,
        ``V(h)`` and the parameters; numbers; ``+ - * / **``; the functions of
        :data:`FUNCTIONS`.
    parameters : iterable of str
        Names of the law's parameters; each becomes a real :class:`sympy.Symbol`. A name must
        start with a letter and may not be one of :data:`RESERVED` or a Python keyword.

    Returns
    -------
    sympy.Expr
        The law in the package's symbols (:mod:`stability.symbols`), with ``V(h)`` as the
        undefined function :data:`~stability.base.V_function`.

    Raises
    ------
    ValueError
        For anything outside the whitelist or the bounds, naming the offending construct; for
        names that are neither symbols nor parameters (``symbols without values: ...``).

    Examples
    --------
    >>> parse_expression("a*(V(h) - v) + k*dv", ["k"])
    Delta_v*k + a*(-v + V(h))
    >>> parse_expression("__import__('os').system('true')")
    Traceback (most recent call last):
    ...
    ValueError: calls are allowed only of function names, not of "__import__('os').system"
    >>> parse_expression("h**9**9")
    Traceback (most recent call last):
    ...
    ValueError: exponent '9**9' exceeds 64 in magnitude
    """
    if not isinstance(text, str):
        raise ValueError(f"the expression must be a string, got {type(text).__name__}")
    params = parameter_symbols(parameters)
    text = text.strip()
    if not text:
        raise ValueError("the expression is empty")
    if len(text) > MAX_LENGTH:
        raise ValueError(f"the expression is longer than {MAX_LENGTH} characters ({len(text)})")
    # ASCII only: Python folds some Unicode letters into ASCII names (NFKC), which would hide
    # what a name really is
    bad = next((c for c in text if not (c.isascii() and (c.isprintable() or c in "\n\t\r"))), None)
    if bad is not None:
        raise ValueError(f"character {bad!r} is not allowed (printable ASCII text only)")
    if _bracket_depth(text) > MAX_DEPTH:
        raise ValueError(f"the expression is nested more than {MAX_DEPTH} brackets deep")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. SyntaxWarning for '1 is 1': refused below anyway
            tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"syntax error: {exc.msg}") from None
    except (ValueError, RecursionError, MemoryError, OverflowError):
        raise ValueError("the expression is too complex to parse") from None
    count = sum(isinstance(node, ast.expr) for node in ast.walk(tree))
    if count > MAX_NODES:
        raise ValueError(f"the expression has more than {MAX_NODES} terms and operations ({count})")
    builder = _Builder(text, params)
    try:
        expr, _ = builder.build(tree.body)
    except RecursionError:  # cannot happen within MAX_DEPTH; never let it escape regardless
        raise ValueError("the expression is too complex to parse") from None
    if builder.unknown:
        allowed = ", ".join(["h", "dv (or Delta_v)", "v", "a", "pi", "V(h)", *params])
        raise ValueError(f"symbols without values: {', '.join(sorted(builder.unknown))} "
                         f"(allowed names: {allowed}; give every other name a value in the parameters)")
    return expr
