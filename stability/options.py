"""The parameter schema: names, flags, units, defaults, ranges and help text, defined once.

Every command (``stabmap``, ``ringsim``, ``platoon-sweep``, ...) builds its options from
:data:`OPTIONS`, the sweeps take their defaults from it, and :class:`simulate.RingConfig` its
field defaults; a parameter is described in one place. The module is pure Python (no NumPy,
no SymPy), so that a command's ``--help`` starts at once.

Vocabulary (the same in every command):

* delays are ``tau_f`` (forward), ``tau_b`` (backward), ``tau_r`` (reaction), in s;
* ``a`` is the sensitivity (1/s); ``a_max`` the top of the sensitivity range of a stability
  computation; ``acc_max`` the simulator's maximum acceleration ``a_m`` (m/s^2);
* ``--ovf`` takes ``h_s h_f v_f`` as three numbers or as ``h_s,h_f,v_f``;
* ``--format`` is ``text``, ``json`` (and ``csv`` where the result is a table);
  ``--quiet`` silences the progress line.

Examples
--------
>>> OPTIONS["delay"].help_text()
'forward communication delay tau_f, s [0]'
>>> OPTIONS["acc_max"].flag, OPTIONS["acc_max"].deprecated
('--acc-max', ('--a-max',))
>>> OPTIONS["p"].check(0.5)
0.5
>>> OPTIONS["p"].check(-1)
Traceback (most recent call last):
...
ValueError: --p must be between 0 and 100, got -1
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["CONNECTIONS", "DELAY_TARGETS", "FORMATS", "FIGURE_FORMATS", "Option", "OPTIONS", "add_option", "add_ovf",
           "add_format", "add_quiet", "add_deprecated_alias", "add_vehicle_options", "parse_ovf", "default"]

#: Inter-platoon connections (``ovm``: every vehicle an HDV).
CONNECTIONS = ("ovm", "none", "front", "twoway")
#: What a communication delay applies to: the whole headway (the paper) or the remote position.
DELAY_TARGETS = ("headway", "remote")
#: The ``--format`` vocabulary of every command.
FORMATS = ("text", "csv", "json")
#: Figure files the commands write (by extension or ``--plot-format``).
FIGURE_FORMATS = ("png", "pdf", "svg")


@dataclass(frozen=True)
class Option:
    """One parameter of the toolkit, as every command and sweep names and checks it.

    Parameters
    ----------
    name : str
        Python name (a keyword argument, a sweep dimension); the flag is ``--`` + ``name``
        with ``-`` for ``_`` unless ``flag`` says otherwise.
    help : str
        What it is, in words (its symbol included).
    units : str, optional
        Units shown after the help (``"s"``, ``"1/s"``, ``"m"``); ``None`` for none.
    default : object
        The toolkit's default (the paper's value); a command may use another one (e.g.
        ``ringsim``'s Section 4 setup), which its help then shows.
    minimum, maximum : float, optional
        Allowed range of a number (inclusive, unless ``exclusive``: a strict lower bound).
    exclusive : bool
        The minimum itself is refused.
    choices : tuple of str, optional
    flag : str, optional
    deprecated : tuple of str
        Old flags still accepted for one release (with a warning line on stderr).
    long_name : str, optional
        Short name for data files (a NetCDF ``long_name``); ``help`` when not given.
    """

    name: str
    help: str
    units: str | None = None
    default: Any = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive: bool = False
    choices: tuple[str, ...] | None = None
    flag: str = ""
    deprecated: tuple[str, ...] = ()
    long_name: str = ""

    def __post_init__(self) -> None:
        if not self.flag:
            object.__setattr__(self, "flag", "--" + self.name.replace("_", "-"))
        if not self.long_name:
            object.__setattr__(self, "long_name", self.help)

    def help_text(self, default: Any = ...) -> str:
        """``help, units [default]``: the option's line in every ``--help``."""
        value = self.default if default is ... else default
        text = self.help + (f", {self.units}" if self.units else "")
        if value is None or value is False or value == []:
            return text
        if isinstance(value, (list, tuple)):
            value = " ".join(map(_show, value))
        return f"{text} [{_show(value)}]"

    def check(self, value: Any, flag: str | None = None) -> Any:
        """``value`` if it is in range, else ``ValueError`` naming the flag and the range."""
        if value is None or isinstance(value, str):
            return value
        flag = flag or self.flag
        lo, hi = self.minimum, self.maximum
        ok = math.isfinite(value) and (lo is None or value > lo or (value == lo and not self.exclusive)) \
            and (hi is None or value <= hi)
        if ok:
            return value
        unit = f" {self.units}" if self.units and self.units != "1" else ""
        if lo is not None and hi is not None and not self.exclusive:
            expected = f"between {lo:g} and {hi:g}{unit}"
        elif lo is not None and hi is not None:
            expected = f"> {lo:g} and <= {hi:g}{unit}"
        else:
            expected = f"{'>' if self.exclusive else '>='} {lo:g}{unit}" if lo is not None else f"<= {hi:g}{unit}"
        raise ValueError(f"{flag} must be {expected}, got {_show(value)}")


def _show(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _options(*opts: Option) -> dict[str, Option]:
    return {o.name: o for o in opts}


#: The parameters shared by the commands and the sweeps, with the paper's defaults.
OPTIONS: dict[str, Option] = _options(
    # the model
    Option("model", "inter-platoon connection; ovm = every vehicle an HDV", default="twoway",
           choices=CONNECTIONS, long_name="inter-platoon connection"),
    Option("N", "identical CAV platoons of size N", default=4, minimum=1,
           long_name="platoon size (identical CAV platoons)"),
    Option("arrangement", "a repeating cell instead of --N, front to back: '6,1,1' (a platoon of 6, then "
           "two HDVs), '6x15,1x30' (SIZExCOUNT; size 1 = HDV, '1c' = one connected CAV)",
           long_name="cell of platoons, front to back (1 = HDV)"),
    Option("p", "smoothing factor p of the two-way connection (the platoon behind)", default=0.3,
           minimum=0.0, maximum=100.0, long_name="smoothing factor of the two-way connection"),
    Option("delay", "forward communication delay tau_f", "s", 0.0, minimum=0.0, maximum=60.0),
    Option("delay_bwd", "backward communication delay tau_b (default: equal to the forward delay)", "s",
           minimum=0.0, maximum=60.0, long_name="backward communication delay tau_b"),
    Option("delay_target", "delay the whole headway (the paper) or only the remote vehicle's position",
           default="headway", choices=DELAY_TARGETS, long_name="what a delay applies to"),
    Option("reaction_delay", "reaction time tau_r of every vehicle: the whole law acts on the delayed state",
           "s", 0.0, minimum=0.0, maximum=60.0, long_name="reaction time of every vehicle"),
    Option("delay_method", "exact (transcendental), Pade [K/K] (pade:K), or the paper's first-order Taylor",
           default="exact", long_name="delay treatment (exact, pade:K, taylor)"),
    Option("base", "base car-following law of every vehicle: the OVM, the full velocity difference model, "
           "the intelligent driver model, or a model file (.toml or .py; see docs/own-model.md)",
           default="ovm"),
    Option("base_param", "a parameter of the base law, e.g. T=1.2 or lambda_dv=0.3 (repeatable)"),
    Option("ovf", "cosine optimal velocity function of the OVM/FVDM: h_s, h_f (m), v_f (m/s), as "
           "'7 37 20' or '7,37,20'", default=(7.0, 37.0, 20.0)),
    # the stability computation
    Option("hdv_param", "a parameter of the HDVs' law (or their sensitivity a, or their own "
                        "reaction_delay), overriding --base-param: NAME=VALUE, the value a number or a "
                        "distribution drawn per vehicle, U(lo,hi), N(mean,sd) or LN(mu,sigma) (repeatable)"),
    Option("cav_param", "as --hdv-param, for the CAVs (platoon members and single connected CAVs); "
                        "also delay and delay_bwd, a leader's own link delays"),
    Option("hdv_base", "base law of the HDVs: ovm, fvdm, idm or a model file (default: --base)"),
    Option("cav_base", "base law of the CAVs: ovm, fvdm, idm or a model file (default: --base)"),
    Option("ring", "the ring vehicle by vehicle: a TOML or CSV ring file (classes, platoons, "
                   "per-vehicle parameters); replaces --N/--arrangement"),
    Option("scan", "what the sensitivity axis scans: every vehicle's a in proportion (a), the CAVs' a "
                   "with the HDVs held (cav.a), or the HDVs' (hdv.a)", default="a",
           choices=("a", "cav.a", "hdv.a")),
    Option("h", "equilibrium headway", "m", 22.0, minimum=0.0, exclusive=True),
    Option("a", "sensitivity a", "1/s", 0.6, minimum=0.0, exclusive=True, long_name="sensitivity"),
    Option("a_max", "upper end of the sensitivity range", "1/s", 5.0, minimum=0.0, maximum=1e6,
           exclusive=True),
    Option("ring_vehicles", "a finite ring of M vehicles (its discrete Fourier modes)", minimum=1,
           long_name="vehicles on a finite ring"),
    Option("theta_points", "continuum: mode angles in (0, pi]", default=64, minimum=2),
    # stability charts and design queries
    Option("x", "parameter of the chart's x axis: h, a, delay (t_df), delay_bwd (t_db), p, reaction_delay, or "
                "a parameter of the base law (e.g. v_f, lambda_dv, T)", long_name="chart x-axis parameter"),
    Option("y", "parameter of the chart's y axis (as --x)", long_name="chart y-axis parameter"),
    Option("x_range", "range of the x axis [the paper's: a in (0, a_max], delays in [0, 2] s, h in (h_s, h_f), "
                      "p in [0, 1], a base-law parameter from half to 1.5 times its value]",
           long_name="chart x-axis range"),
    Option("y_range", "range of the y axis (as --x-range)", long_name="chart y-axis range"),
    Option("slices", "slices per direction, the chart's edges included, whose crossings seed the curves",
           default=4, minimum=2),
    Option("resolution", "pixels per side of the raster that finds the chart's regions", default=200,
           minimum=16),
    Option("solve_for", "design query: every interval of this parameter where the ring is stable, the others "
                        "given (delay: the forward delay, the backward one following unless --delay-bwd; N: the "
                        "platoon size, an integer scan)", choices=("delay", "p", "a", "N"),
           long_name="parameter of the design query"),
    Option("solve_range", "range of --solve-for's parameter [delay: 0 to 2 s; p: 0 to 1; a: (0, a_max]; "
                          "N: 1 to 10]", long_name="range of the design query"),
    Option("hopf", "the Hopf bifurcation of the nonlinear ring at every end of the stable intervals: "
                   "first Lyapunov coefficient, sub- or supercritical (--no-hopf: skip it)", default=True,
           long_name="Hopf criticality at the boundaries"),
    # the simulation (the paper's Section 4)
    Option("vehicles", "vehicles on the ring", default=120, minimum=1),
    Option("L", "ring length", "m", 2640.0, minimum=0.0, exclusive=True),
    Option("T", "duration", "s", 4000.0, minimum=0.0, exclusive=True),
    Option("dt", "time step", "s", 0.1, minimum=0.0, exclusive=True),
    Option("seed", "seed of the initial perturbation and the delay noise", default=0, minimum=0),
    Option("acc_max", "maximum acceleration a_m", "m/s^2", 3.0, minimum=0.0, exclusive=True,
           deprecated=("--a-max",)),
    Option("a_brake", "emergency braking a_b", "m/s^2", -8.0, long_name="emergency braking deceleration a_b"),
    Option("tau_safe", "safety time headway of h_m", "s", 4.0, minimum=0.0, exclusive=True),
    Option("vehicle_length", "vehicle length l", "m", 5.0, minimum=0.0, exclusive=True, flag="--length"),
)


def default(name: str) -> Any:
    """The toolkit's default of parameter ``name`` (:data:`OPTIONS`).

    Examples
    --------
    >>> default("a_max"), default("theta_points")
    (5.0, 64)
    """
    return OPTIONS[name].default


class _DeprecatedFlag(argparse.Action):
    """Stores like the new flag and says once, on stderr, which flag replaces the old one."""

    def __init__(self, option_strings: Sequence[str], dest: str, new_flag: str = "", **kw: Any) -> None:
        self.new_flag = new_flag
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        _warn_deprecated(parser, str(option_string), self.new_flag)
        setattr(namespace, self.dest, self.const if self.nargs == 0 else values)


def _warn_deprecated(parser: argparse.ArgumentParser, old: str, new: str) -> None:
    print(f"{parser.prog}: warning: {old} is deprecated and will be removed in the next release; use {new}",
          file=sys.stderr)


def add_option(group: Any, name: str, *, default: Any = ..., shown_default: Any = ..., **kw: Any) -> argparse.Action:
    """Add parameter ``name`` of :data:`OPTIONS` to an ``argparse`` parser or group.

    ``default`` is the value argparse stores when the flag is absent (the schema's default
    unless given; ``None`` lets a command see whether the flag was given); ``shown_default``
    the one the help shows (the schema's default unless given). Other keyword arguments go to
    ``add_argument`` (``type``, ``nargs``, ``metavar``, ...); ``choices`` and ``help`` come
    from the schema unless given. The option's deprecated flags are added as hidden aliases.
    """
    opt = OPTIONS[name]
    stored = opt.default if default is ... else default
    shown = (opt.default if default is ... else default) if shown_default is ... else shown_default
    kw.setdefault("help", opt.help_text(shown))
    if opt.choices is not None and "choices" not in kw and kw.get("action") is None:
        kw["choices"] = opt.choices
    action: argparse.Action = group.add_argument(opt.flag, dest=name, default=stored, **kw)
    for old in opt.deprecated:
        add_deprecated_alias(group, old, opt.flag, name,
                             **{k: kw[k] for k in ("type", "nargs", "metavar", "choices") if k in kw})
    return action


def add_deprecated_alias(group: Any, old: str, new: str, dest: str, **kw: Any) -> argparse.Action:
    """Accept ``old`` like ``new`` for one more release: hidden from ``--help``, a warning line on
    stderr when used. ``kw`` (``nargs``, ``type``, ...) as for ``new``."""
    action: argparse.Action = group.add_argument(old, dest=dest, action=_DeprecatedFlag, new_flag=new,
                                                 help=argparse.SUPPRESS, **kw)
    return action


def parse_ovf(tokens: Any, flag: str = "--ovf") -> tuple[float, float, float]:
    """``h_s, h_f, v_f`` from ``--ovf`` tokens: ``['7', '37', '20']`` or ``['7,37,20']``.

    Examples
    --------
    >>> parse_ovf(["7,37,20"]) == parse_ovf(["7", "37", "20"]) == (7.0, 37.0, 20.0)
    True
    >>> parse_ovf(["7", "37"])
    Traceback (most recent call last):
    ...
    ValueError: --ovf '7 37': expected three numbers h_s h_f v_f, e.g. 7 37 20 or 7,37,20
    """
    tokens = [tokens] if isinstance(tokens, str) else list(tokens)
    parts = [t for tok in tokens for t in tok.replace(" ", ",").split(",") if t]
    try:
        vals = tuple(float(t) for t in parts)
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        which = "finite numbers" if len(vals) == 3 else "numbers"
        raise ValueError(f"{flag} {' '.join(tokens)!r}: expected three {which} h_s h_f v_f, "
                         "e.g. 7 37 20 or 7,37,20")
    return vals[0], vals[1], vals[2]


class _OvfAction(argparse.Action):
    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        try:
            setattr(namespace, self.dest, parse_ovf(values, option_string or "--ovf"))
        except ValueError as exc:
            parser.error(str(exc))


def add_ovf(group: Any, **kw: Any) -> argparse.Action:
    """``--ovf HS HF VF`` (or ``HS,HF,VF``), stored as a tuple of three floats or ``None``."""
    return add_option(group, "ovf", default=None, shown_default=kw.pop("shown_default", "7 37 20"),
                      nargs="+", metavar="OVF", action=_OvfAction, **kw)


def add_vehicle_options(group: Any) -> None:
    """The heterogeneous-ring options: ``--hdv-param``, ``--cav-param``, ``--hdv-base``,
    ``--cav-base`` and ``--ring`` (read by :func:`stability.vehicles.vehicle_ring`)."""
    add_option(group, "hdv_param", action="append", default=[], metavar="NAME=VALUE")
    add_option(group, "cav_param", action="append", default=[], metavar="NAME=VALUE")
    add_option(group, "hdv_base", metavar="LAW")
    add_option(group, "cav_base", metavar="LAW")
    add_option(group, "ring", metavar="FILE")


class _FormatAction(argparse.Action):
    """``--format``; the old spelling ``table`` (of ``stabmap``) still means ``text``."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        if values == "table":
            _warn_deprecated(parser, "--format table", "--format text")
            values = "text"
        setattr(namespace, self.dest, values)


def add_format(group: Any, formats: tuple[str, ...] = ("text", "json"), legacy_table: bool = False) -> argparse.Action:
    """``--format {text,csv,json}`` (a subset of :data:`FORMATS`), default ``text``."""
    choices = tuple(f for f in FORMATS if f in formats)
    action: argparse.Action = group.add_argument("--format", choices=choices + (("table",) if legacy_table else ()),
                              default="text", action=_FormatAction, metavar="{" + ",".join(choices) + "}",
                              help="output format [text]")
    return action


def add_quiet(group: Any, legacy_no_progress: bool = False) -> None:
    """``--quiet``: no progress line on stderr (``--no-progress``: its old name in ``ringsim``)."""
    group.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    if legacy_no_progress:
        group.add_argument("--no-progress", dest="quiet", action=_DeprecatedFlag, nargs=0, new_flag="--quiet",
                           const=True, help=argparse.SUPPRESS)
