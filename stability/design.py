"""Design queries: every interval of one parameter where the ring is stable, the others given.

``stabmap --solve-for delay|p|a|N`` runs :func:`solve_for`. Nothing is assumed about
monotonicity: the answer is the whole stable set of the free parameter within its range.

* ``delay`` (the forward delay; the backward one follows it unless the model fixes it) and
  ``p``: the crossings of the one-dimensional slice of :mod:`stability.chart` through the given
  point (zeros of ``det P(i omega)`` in the (frequency, parameter) plane by winding numbers,
  Newton-refined; on the continuum also the envelope points of the modes' crossings and the
  roots of the long-wave coefficient ``lambda_2``) cut the range into pieces of constant
  stability; each piece is decided by a count of unstable roots at its middle (argument
  principle, :meth:`.NeutralSolver.unstable_roots`; on the continuum over the grid of mode
  angles, with ``lambda_2 > 0`` for the long waves). On a finite ring each end is checked by
  counts just inside and just outside it.
* ``a``: the stable intervals of the one-dimensional map itself (:func:`stability.maps.stability_map`).
* ``N``: an integer scan over platoon sizes (identical platoons of ``N``); each size is stable
  or not at the given point by the same counts (on a finite ring of ``M`` vehicles only the
  sizes that divide ``M``).

The headline answer (:attr:`DesignResult.critical`) is the one a designer asks for: the
largest tolerable delay (the end of the stable interval that starts at the range's start), the
smallest stable smoothing factor, the critical ``a`` (from which the ring stays stable to the
range's top), the smallest stable platoon size.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .arrangement import Arrangement
from .delays import DelayMethod
from .intervals import StableIntervals
from .platoon import PlatoonModel

if TYPE_CHECKING:  # the maps import the root machinery
    from .maps import StabilityMap

__all__ = ["SOLVE_PARAMETERS", "Boundary", "DesignResult", "solve_for", "default_solve_range", "solve_for_command"]

#: The parameters a design query can solve for.
SOLVE_PARAMETERS = ("delay", "p", "a", "N")

_WORDS = {"delay": "forward delay t_df (s)", "p": "smoothing factor p", "a": "sensitivity a (1/s)",
          "N": "platoon size N"}


@dataclass(frozen=True)
class Boundary:
    """Where stability changes along the free parameter: a root of mode ``theta`` crosses at
    ``+-i omega`` (``kind="mode"``), or the continuum's envelope of crossings (``"fold"``), or
    the long-wave limit (``"longwave"``, ``omega = theta = 0``)."""

    value: float
    kind: str
    theta: float
    omega: float

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the JSON output)."""
        return {"value": self.value, "kind": self.kind, "theta": self.theta, "omega": self.omega}


@dataclass(frozen=True)
class DesignResult:
    """The stable set of one parameter, the others given.

    Attributes
    ----------
    parameter : {"delay", "p", "a", "N"}
    range : (float, float)
        The range searched (integers for ``N``).
    intervals : StableIntervals or tuple of (int, int)
        The stable intervals: open intervals within the range (an end at the range's edge is
        that edge, not a boundary; ``None`` as upper end: stable up to the range's top), or for
        ``N`` the runs of consecutive stable sizes ``(first, last)``.
    stable_values : tuple of int
        ``N`` only: every stable size.
    boundaries : tuple of Boundary
        The ends of the intervals that are boundaries of stability.
    given : dict
        The other parameters' values.
    certified : bool
        Every count resolved (and on a finite ring the counts just inside and outside each end
        agreed with the intervals).
    notes : list of str
    stability_map : StabilityMap or None
        For ``a``: the one-dimensional map (:func:`stability.maps.stability_map`) the answer is.
    """

    parameter: str
    range: tuple[float, float]
    intervals: Any
    given: dict[str, Any]
    boundaries: tuple[Boundary, ...] = ()
    stable_values: tuple[int, ...] = ()
    certified: bool = True
    notes: list[str] = field(default_factory=list)
    #: ``parameter="a"``: the one-dimensional map the answer is read from.
    stability_map: StabilityMap | None = None

    @property
    def critical(self) -> float | int | None:
        """The headline answer: the largest tolerable delay (upper end of the stable interval
        starting at the range's start; the range's top if stable throughout); the smallest
        stable ``p`` (the lower end of the first stable interval: larger values may be unstable
        again, see ``intervals``); the critical ``a`` (from which every ``a`` up to the
        range's top is stable); the smallest stable ``N``. ``None`` when there is none."""
        if self.parameter == "N":
            return self.stable_values[0] if self.stable_values else None
        iv: StableIntervals = self.intervals
        if self.parameter == "delay":
            if not iv or iv[0][0] > self.range[0]:
                return None
            hi = iv[0][1]
            return self.range[1] if hi is None else float(hi)
        if self.parameter == "p":
            return float(iv[0][0]) if iv else None
        return iv.critical_a

    def to_dict(self) -> dict[str, Any]:
        """Plain data: the ``"solve_for"`` object of ``stabmap --format json``."""
        if self.parameter == "N":
            stable: Any = [list(r) for r in self.intervals]
        else:
            stable = self.intervals.to_json()
        return {"parameter": self.parameter, "range": list(self.range), "given": self.given,
                "stable": stable, "stable_values": list(self.stable_values) if self.parameter == "N" else None,
                "critical": self.critical, "boundaries": [b.to_dict() for b in self.boundaries],
                "certified": self.certified, "notes": self.notes}

    def to_json(self, **kw: Any) -> str:
        """The :meth:`to_dict` data as JSON."""
        return json.dumps(self.to_dict(), **kw)

    def summary(self) -> str:
        """One paragraph of text: the stable set and the headline answer."""
        given = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                          for k, v in self.given.items() if v is not None)
        lo, hi = self.range
        if self.parameter == "N":
            runs = " U ".join(f"{a}..{b}" if b > a else f"{a}" for a, b in self.intervals) or "none"
            head = f"smallest stable N: {self.critical}" if self.critical is not None else "no stable N"
            text = f"stable {_WORDS['N']} in {lo:g}..{hi:g}: {runs}; {head}"
        else:
            iv: StableIntervals = self.intervals
            parts = [f"({a:.6g}, {'top' if b is None else f'{b:.6g}'})" for a, b in iv]
            words = {"delay": "largest tolerable delay", "p": "smallest stable p",
                     "a": "critical a"}[self.parameter]
            crit = self.critical
            text = (f"stable {_WORDS[self.parameter]} in [{lo:g}, {hi:g}]: {' U '.join(parts) or 'none'}; "
                    f"{words}: {'none' if crit is None else f'{crit:.6g}'}")
        out = f"{text}\n(given {given})\n"
        if not self.certified:
            out += "not certified: treat as unreliable\n"
        for note in self.notes:
            out += f"note: {note}\n"
        return out


def default_solve_range(parameter: str, a_max: float = 5.0) -> tuple[float, float]:
    """The range searched by default: delay ``[0, 2]`` s, ``p`` ``[0, 1]``, ``a`` ``(0, a_max]``,
    ``N`` from 1 to 10.

    Examples
    --------
    >>> default_solve_range("delay"), default_solve_range("N")
    ((0.0, 2.0), (1, 10))
    """
    if parameter == "delay":
        return 0.0, 2.0
    if parameter == "p":
        return 0.0, 1.0
    if parameter == "a":
        return 0.0, float(a_max)
    if parameter == "N":
        return 1, 10
    raise ValueError(f"unknown parameter {parameter!r} to solve for: expected one of {', '.join(SOLVE_PARAMETERS)}")


def _count(model: PlatoonModel, arrangement: Arrangement, h: float, a: float, ring_vehicles: int | None,
           method: DelayMethod, theta_points: int) -> int | None:
    """Unstable roots at one point over every mode (argument principle); on the continuum over
    the grid of mode angles, with one more when the long waves are unstable (``lambda_2 < 0``)."""
    from .criteria import longwave_coefficients
    from .linear import LinearRing
    from .maps import continuum_modes
    from .neutral import NeutralSolver
    from .roots import ring_modes

    ring = LinearRing(model, arrangement)
    modes = continuum_modes(theta_points) if ring_vehicles is None else ring_modes(ring_vehicles // arrangement.size)
    count = NeutralSolver(ring, modes, max(5.0, 2 * a), method).unstable_roots(h, a)
    if count is None or ring_vehicles is not None:
        return count
    return count + int(longwave_coefficients(ring, h, a, method)[1] < 0)


def solve_for(parameter: str, model: PlatoonModel, arrangement: Arrangement | None = None, *, h: float = 22.0,
              a: float | None = 0.6, ring_vehicles: int | None = None,
              value_range: tuple[float, float] | None = None, a_max: float = 5.0,
              method: DelayMethod | str = "exact", theta_points: int = 64,
              progress: Callable[[str], None] | None = None) -> DesignResult:
    """Every interval of ``parameter`` in ``value_range`` where the ring is stable.

    Parameters
    ----------
    parameter : {"delay", "p", "a", "N"}
    model : PlatoonModel
        The other parameters (for ``delay`` its ``delay_bwd``: ``None`` follows the forward delay).
    arrangement : Arrangement, optional
        The repeating cell (default platoons of 4); ignored for ``N``, which scans identical
        platoons of each size.
    h : float
        Equilibrium headway, m.
    a : float, optional
        Sensitivity, 1/s (unused for ``parameter="a"``).
    ring_vehicles : int, optional
        ``M`` of a finite ring; default the continuum.
    value_range : (float, float), optional
        Default :func:`default_solve_range`.
    a_max : float
        Top of the range of ``a`` (``parameter="a"``).
    method : DelayMethod or str
    theta_points : int
        Continuum: mode angles in ``(0, pi]`` of the counts.

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement
    >>> r = solve_for("N", PlatoonModel("none"), h=22.0, a=1.0, value_range=(1, 6), ring_vehicles=60)
    >>> r.stable_values, r.critical       # Theorem 1: 2 N V'(22) / ((N - 1)^2 + 1) < a = 1 from N = 4
    ((4, 5, 6), 4)
    """
    if parameter not in SOLVE_PARAMETERS:
        raise ValueError(f"unknown parameter {parameter!r} to solve for: expected one of {', '.join(SOLVE_PARAMETERS)}")
    method = DelayMethod.parse(method)
    arrangement = Arrangement.uniform(4) if arrangement is None else arrangement
    lo, hi = default_solve_range(parameter, a_max) if value_range is None else value_range
    if not (math.isfinite(lo) and math.isfinite(hi)) or not hi > lo:
        raise ValueError(f"--solve-range {lo:g} {hi:g} is empty: expected LO < HI (finite)")
    if parameter != "a" and not (a is not None and math.isfinite(a) and a > 0):
        raise ValueError(f"the sensitivity a must be given and > 0 to solve for {parameter}, got {a}")
    given: dict[str, Any] = {"h": float(h), "a": None if parameter == "a" else float(a),  # type: ignore[arg-type]
                             "delay": None if parameter == "delay" else model.tau_f,
                             "delay_bwd": None if model.delay_bwd is None else model.tau_b,
                             "p": None if parameter == "p" or model.connection != "twoway" else float(model.p),
                             "reaction_delay": float(model.reaction_delay), "model": model.connection,
                             "arrangement": None if parameter == "N" else arrangement.label,
                             "ring_vehicles": ring_vehicles}
    if parameter == "N":
        return _solve_N(model, h, float(a), ring_vehicles, (int(lo), int(hi)), method, theta_points, given, progress)  # type: ignore[arg-type]
    if ring_vehicles is not None:
        from .maps import ring_cells

        ring_cells(ring_vehicles, arrangement)
    if parameter == "a":
        return _solve_a(model, arrangement, h, ring_vehicles, (float(lo), float(hi)), method, theta_points, given)
    return _solve_slice(parameter, model, arrangement, h, float(a), ring_vehicles, (float(lo), float(hi)),  # type: ignore[arg-type]
                        method, theta_points, given, progress)


def _solve_a(model: PlatoonModel, arrangement: Arrangement, h: float, ring_vehicles: int | None,
             rng: tuple[float, float], method: DelayMethod, theta_points: int, given: dict[str, Any]) -> DesignResult:
    from .maps import stability_map

    if rng[0] != 0.0:
        raise ValueError(f"--solve-range {rng[0]:g} {rng[1]:g}: the range of a starts at 0 (the map scans (0, a_max])")
    sm = stability_map(model, arrangement, headways=[h], ring_vehicles=ring_vehicles, a_max=rng[1], method=method,
                       theta_points=theta_points)
    pt = sm.curves[0].points[0]
    ends = tuple(Boundary(float(v), "map", float("nan"), float("nan")) for v in pt.stable_a.boundaries)
    return DesignResult("a", rng, pt.stable_a, given, ends, certified=pt.certified, notes=list(sm.notes),
                        stability_map=sm)


def _solve_slice(parameter: str, model: PlatoonModel, arrangement: Arrangement, h: float, a: float,
                 ring_vehicles: int | None, rng: tuple[float, float], method: DelayMethod, theta_points: int,
                 given: dict[str, Any], progress: Callable[[str], None] | None) -> DesignResult:
    from .chart import ChartAxis, _axis, _Builder, _real_root_of, _System

    if rng[0] < 0:
        raise ValueError(f"--solve-range {rng[0]:g} {rng[1]:g}: {parameter} must be >= 0")
    fixed: dict[str, float | None] = {"h": float(h), "a": float(a), "delay": model.tau_f,
                                      "delay_bwd": None if model.delay_bwd is None else model.tau_b,
                                      "p": float(model.p), "reaction_delay": float(model.reaction_delay)}
    from .maps import check_headways

    check_headways(model.base, np.array([float(h)]))
    system = _System(model, arrangement, (parameter, "a"), fixed, method)
    ax = _axis(parameter, rng, model.base, 5.0, "solve")
    ay = ChartAxis("a", a, a, a, a)
    builder = _Builder(system, ax, ay, ring_vehicles, theta_points, 2, 16, progress)
    cross = builder.crossings(0, a)
    # on the continuum a single mode's crossing is inside a band of unstable modes: only the
    # band's edges (envelope points, the long-wave limit, a real root at pi) change stability
    found: list[Boundary] = [] if builder.continuum else [Boundary(x, "mode", th, w) for th, w, x, _ in cross]
    for th in builder.seed_modes:
        if (th == 0.0 and not builder.continuum) or np.isclose(th, np.pi):
            for x, _ in builder._sign_changes(_real_root_of(system, float(th)), 0, a, 201):
                found.append(Boundary(x, "real", float(th), 0.0))
    if builder.continuum:
        from .chart import _normalize_mode

        for u in builder._folds_on_slice(0, a, cross):
            w, t = _normalize_mode(np.array([u[0]]), np.array([u[1]]))
            found.append(Boundary(float(u[2]), "fold", float(t[0]), float(w[0])))
        for x, _ in builder._sign_changes(system.longwave, 0, a, 81):
            found.append(Boundary(x, "longwave", 0.0, 0.0))
    found.sort(key=lambda b: b.value)
    cuts: list[Boundary] = []
    for b in found:
        if ax.start < b.value < ax.stop and not (cuts and abs(b.value - cuts[-1].value) < 1e-12 * (1 + abs(b.value))):
            cuts.append(b)
    edges = [ax.start] + [b.value for b in cuts] + [ax.stop]

    def count(v: float) -> int | None:
        m, hh, aa = system.model_at(v, a)
        return _count(m, arrangement, hh, aa, ring_vehicles, method, theta_points)

    certified = builder.resolved
    stable = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        c = count(0.5 * (lo + hi))
        certified &= c is not None
        stable.append(c == 0)
    intervals: list[tuple[float, float]] = []
    ends: list[Boundary] = []
    for k, ok in enumerate(stable):
        if not ok:
            continue
        start, stop = edges[k], edges[k + 1]
        if intervals and intervals[-1][1] == start:
            start = intervals.pop()[0]
        intervals.append((start, stop))
    for ends_of in intervals:
        for v in ends_of:
            end = next((c for c in cuts if c.value == v), None)
            if end is not None:
                ends.append(end)
    notes: list[str] = []
    if not builder.resolved:
        notes.append("the phase of det P could not be resolved along the slice: a crossing may be missed")
    if ring_vehicles is not None:  # each end: stability changes between just inside and just outside
        step = 1e-6 * (ax.stop - ax.start)
        for b in ends:
            below, above = count(b.value - step), count(b.value + step)
            if below is None or above is None or (below == 0) == (above == 0):
                certified = False
                notes.append(f"the counts on both sides of the end {b.value:.6g} do not change stability")
    top = rng[1] if ax.stop == rng[1] else None
    iv = StableIntervals([(lo, None if hi == ax.stop else hi) for lo, hi in intervals], top)
    if ax.start != rng[0] and iv and iv[0][0] == ax.start:  # an open end approached: report the range's end
        iv = StableIntervals([(rng[0], iv[0][1]), *list(iv)[1:]], top)
    return DesignResult(parameter, rng, iv, given, tuple(ends), certified=bool(certified), notes=notes)


def _solve_N(model: PlatoonModel, h: float, a: float, ring_vehicles: int | None, rng: tuple[int, int],
             method: DelayMethod, theta_points: int, given: dict[str, Any],
             progress: Callable[[str], None] | None) -> DesignResult:
    lo, hi = rng
    if lo < 1 or hi < lo:
        raise ValueError(f"--solve-range {lo} {hi}: expected platoon sizes 1 <= LO < HI")
    if hi - lo > 200:
        raise ValueError(f"--solve-range {lo} {hi}: at most 200 platoon sizes in one scan")
    from .maps import check_headways

    check_headways(model.base, np.array([float(h)]))
    stable: list[int] = []
    certified = True
    notes: list[str] = []
    skipped = []
    for N in range(lo, hi + 1):
        if ring_vehicles is not None and ring_vehicles % N:
            skipped.append(N)
            continue
        c = _count(model, Arrangement.uniform(N), h, a, ring_vehicles, method, theta_points)
        certified &= c is not None
        if c == 0:
            stable.append(N)
        if progress is not None:
            progress(f"N = {N}: {'stable' if c == 0 else 'unstable' if c else 'unresolved'}")
    if skipped:
        notes.append(f"platoon sizes that do not divide the ring's {ring_vehicles} vehicles were skipped: "
                     f"{', '.join(map(str, skipped))}")
    runs: list[tuple[int, int]] = []  # runs of consecutive sizes considered (skipped ones bridged)
    previous = False
    for N in range(lo, hi + 1):
        if N in skipped:
            continue
        if N in stable and previous:
            runs[-1] = (runs[-1][0], N)
        elif N in stable:
            runs.append((N, N))
        previous = N in stable
    return DesignResult("N", (lo, hi), tuple(runs), given, stable_values=tuple(stable), certified=certified,
                        notes=notes)



# -- the command line: stabmap --solve-for ------------------------------------------------------------

def solve_for_command(args: Any, prog: str = "stabmap") -> int:
    """``stabmap --solve-for PARAM``: the design query for the parsed options of ``stabmap``
    (:func:`stability.cli.build_parser`); prints the answer and returns the exit status (3 when
    not certified). Options that conflict with the query raise ``ValueError`` (exit status 2)."""
    import sys
    import time

    from .command import EXIT_UNCERTIFIED
    from .options import OPTIONS

    param = args.solve_for
    if param is None:
        raise ValueError("--a goes with --solve-for (a map scans a; to fix a, solve for delay, p or N)")
    given_flags = {"delay": args.delay is not None, "p": args.p is not None, "a": args.a is not None,
                   "N": args.N is not None or args.arrangement is not None}
    if given_flags[param]:
        flag = {"delay": "--delay", "p": "--p", "a": "--a", "N": "--N/--arrangement"}[param]
        raise ValueError(f"--solve-for {param} with its own value given ({flag}): drop {flag}, it is what is "
                         f"solved for")
    if args.N is not None and args.arrangement is not None:
        raise ValueError("give either --N or --arrangement, not both")
    for flag, bad in (("--h-range", args.h_range is not None), ("--plot", args.plot is not None),
                      ("--criterion", args.criterion), ("--scan", args.scan != "a"),
                      ("--hdv-param/--cav-param/--hdv-base/--cav-base/--ring",
                       bool(args.hdv_param or args.cav_param or args.hdv_base or args.cav_base or args.ring))):
        if bad:
            raise ValueError(f"{flag} does not apply to --solve-for {param} (a design query at one point)")
    if args.h is not None and len(args.h) != 1:
        raise ValueError(f"--solve-for {param} takes one headway (--h H), got {len(args.h)}")
    if args.delay is not None and len(args.delay) != 1:
        raise ValueError(f"--solve-for {param} takes one forward delay (--delay T), got {len(args.delay)}")
    for name in ("delay_bwd", "reaction_delay", "p", "a", "a_max"):
        OPTIONS[name].check(getattr(args, name))
    for t in args.delay or ():
        OPTIONS["delay"].check(t)
    if args.p is not None and args.model != "twoway":
        raise ValueError(f"--p has no effect with --model {args.model}: only the two-way connection has a "
                         f"backward term")
    from .arrangement import Arrangement, parse_arrangement
    from .maps import StabilityMap
    from .models import resolve_base, validate_law
    from .ovf import CosineOVF

    base = resolve_base(args.base, args.base_param, None if args.ovf is None else CosineOVF(*args.ovf))
    arrangement = (parse_arrangement(args.arrangement) if args.arrangement is not None
                   else Arrangement.uniform(4 if args.N is None else args.N))
    h = OPTIONS["h"].default if args.h is None else OPTIONS["h"].check(args.h[0])
    validate_law(base, [h])
    a = OPTIONS["a"].default if args.a is None else args.a
    model = PlatoonModel(args.model, base=base, p=0.3 if args.p is None else args.p,
                         delay=0.0 if args.delay is None else args.delay[0], delay_bwd=args.delay_bwd,
                         delay_target=args.delay_target, reaction_delay=args.reaction_delay)
    rng = None
    if args.solve_range is not None:
        rng = (int(args.solve_range[0]), int(args.solve_range[1])) if param == "N" else tuple(args.solve_range)
        if param == "N" and any(v != int(v) for v in args.solve_range):
            raise ValueError(f"--solve-range {args.solve_range[0]:g} {args.solve_range[1]:g}: platoon sizes are "
                             f"integers")
    t0 = time.perf_counter()
    progress = None
    if not args.quiet:
        progress = lambda msg: print(f"{prog}: {msg} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    res = solve_for(param, model, arrangement, h=h, a=None if param == "a" else a, ring_vehicles=args.ring_vehicles,
                    value_range=rng, a_max=args.a_max, method=args.delay_method, theta_points=args.theta_points,
                    progress=progress)
    if args.format == "json":
        shown = Arrangement.uniform(res.stable_values[0] if res.stable_values else int(res.range[0])) \
            if param == "N" else arrangement
        sm = res.stability_map or StabilityMap(model, shown, args.ring_vehicles, float(args.a_max),
                                               DelayMethod.parse(args.delay_method), [], notes=list(res.notes))
        d = sm.to_dict()
        if param == "N":
            d["arrangement"] = None  # the platoon size is what was solved for
        d["certified"] = bool(d["certified"] and res.certified)
        d["solve_for"] = res.to_dict()
        print(json.dumps(d))
    elif args.format == "csv":
        import csv
        import io

        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(["parameter", "interval", "lo", "hi", "certified"])
        for k, (lo, hi) in enumerate(res.intervals):
            w.writerow([param, k, lo, "" if hi is None else hi, res.certified])
        sys.stdout.write(out.getvalue())
    else:
        sys.stdout.write(res.summary())
    if not res.certified:
        print(f"{prog}: warning: the answer could not be certified (exit status 3)", file=sys.stderr)
        return EXIT_UNCERTIFIED
    return 0
