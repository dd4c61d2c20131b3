"""``stabmap``: exact neutral-stability maps of multi-platoon car-following models.

A thin layer over :func:`stability.maps.stability_map`: parse, call, print, map errors to
exit code 2 with one line and no traceback.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
import time
from collections.abc import Sequence

import numpy as np

from .command import EXIT_UNCERTIFIED

__all__ = ["main", "build_parser"]

PROG = "stabmap"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``stabmap`` (its options come from :data:`stability.options.OPTIONS`)."""
    from .command import CommandParser
    from .options import add_format, add_option, add_ovf, add_quiet, add_vehicle_options

    ap = CommandParser(
        prog=PROG,
        description="Exact linear stability maps (stable sensitivity a against equilibrium headway h) "
                    "of multi-platoon car-following models on a ring road or an infinite road.",
        epilog="Example: stabmap --model twoway --N 4 --delay 0 0.35 0.8 1.2 1.6\n\n"
               "Exit status: 0 success; 2 bad input (one line on stderr); 3 results printed, but the "
               "stable set of at least one point could not be certified by independent root counts "
               "(marked 'certified: false' in JSON, '?' in the table); 130 interrupted.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    g = ap.add_argument_group("model")
    add_option(g, "model")
    add_option(g, "N", default=None, shown_default=4, type=int)
    add_option(g, "arrangement", metavar="SPEC")
    add_option(g, "p", default=None, shown_default=0.3, type=float)
    add_option(g, "delay", type=float, nargs="+", default=None, shown_default=0.0, metavar="T",
               help="forward communication delay(s) tau_f, s; several values give several curves [0]")
    add_option(g, "delay_bwd", type=float, metavar="T")
    add_option(g, "delay_target")
    add_option(g, "reaction_delay", type=float, metavar="T")
    add_option(g, "delay_method", metavar="{exact,pade:K,taylor}")
    add_option(g, "base", metavar="{ovm,fvdm,idm,FILE}")
    add_option(g, "base_param", action="append", default=[], metavar="NAME=VALUE")
    add_ovf(g)
    v = ap.add_argument_group("heterogeneous vehicles (a ring with drawn values needs --ring-vehicles)")
    add_vehicle_options(v)
    add_option(v, "seed", type=int, help="seed of the per-vehicle draws of --hdv-param/--cav-param [0]")
    s = ap.add_argument_group("scan")
    add_option(s, "scan")
    s.add_argument("--h", type=float, nargs="+", default=None, metavar="H", help="headway(s), m")
    s.add_argument("--h-range", type=float, nargs=2, default=None, metavar=("MIN", "MAX"),
                   help="headway range, m [the open interval (h_s, h_f)]")
    s.add_argument("--h-points", type=int, default=61, metavar="K", help="headways in the range [61]")
    d = s.add_mutually_exclusive_group()
    add_option(d, "ring_vehicles", type=int, metavar="M")
    d.add_argument("--continuum", action="store_true", help="an infinitely long road (the default)")
    add_option(s, "a_max", type=float)
    add_option(s, "theta_points", type=int)
    q = ap.add_argument_group("design query (instead of a map; stability.design)")
    add_option(q, "solve_for")
    add_option(q, "solve_range", type=float, nargs=2, metavar=("LO", "HI"))
    add_option(q, "a", type=float, default=None, metavar="A",
               help="sensitivity a, 1/s, with --solve-for delay, p or N [0.6]")
    o = ap.add_argument_group("output")
    add_format(o, ("text", "csv", "json"), legacy_table=True)
    o.add_argument("--plot", metavar="PATH", default=None,
                   help="figure file, PNG/PDF/SVG by extension [stabmap_<model>_<cell>.png]")
    o.add_argument("--no-plot", action="store_true", help="write no figure")
    o.add_argument("--criterion", action="store_true",
                   help="print the derived long-wave criterion beside the paper's printed theorem")
    o.add_argument("--latex", action="store_true", help="with --criterion: LaTeX instead of plain text")
    from .options import OPTIONS

    add_option(o, "hopf", action=argparse.BooleanOptionalAction, help=OPTIONS["hopf"].help)
    add_quiet(o)
    o.add_argument("--force", action="store_true",
                   help="run work beyond the size limits (cell size, headways, modes, memory)")
    return ap


#: Size limits of one run (``--force`` lifts them): the engine's dense per-mode matrices
#: are ``n x n`` at every frequency of a grid of a few thousand points.
_LIMITS = {"cell vehicles": 400, "headways": 100_000, "modes": 50_000, "memory (GiB)": 8.0}
#: A cell with a chain of platoons (:mod:`stability.chain`) costs O(n): its own vehicle limit.
_CHAIN_LIMIT = 20_000


class UsageError(ValueError):
    """A bad option value."""


def _check(args) -> None:
    if args.N is not None and args.arrangement is not None:
        raise UsageError("give either --N or --arrangement, not both")
    if args.ring is not None and (args.N is not None or args.arrangement is not None):
        raise UsageError("give either --ring or --N/--arrangement, not both (the ring file has the platoons)")
    if args.seed < 0:
        raise UsageError(f"--seed must be an integer >= 0, got {args.seed}")
    if args.N is not None and args.N < 1:
        raise UsageError(f"--N must be an integer >= 1, got {args.N}")
    from .options import OPTIONS

    for t in args.delay:
        OPTIONS["delay"].check(t)
    for name in ("delay_bwd", "reaction_delay", "p"):
        OPTIONS[name].check(getattr(args, name))
    if args.p is not None and args.model != "twoway":
        raise UsageError(f"--p has no effect with --model {args.model}: only the two-way connection "
                         f"has a backward term")
    if args.model == "ovm" and (any(args.delay) or args.delay_bwd):
        raise UsageError("communication delays have no effect with --model ovm (no connection); "
                         "for a driver's reaction time use --reaction-delay")
    OPTIONS["a_max"].check(args.a_max)
    if args.h is not None:
        for x in args.h:
            if not np.isfinite(x):
                raise UsageError(f"--h must be a finite headway in m, got {x:g}")
    if args.h_range is not None and not np.all(np.isfinite(args.h_range)):
        raise UsageError(f"--h-range must be finite, got {args.h_range[0]:g} {args.h_range[1]:g}")
    if args.h_points < 1:
        raise UsageError(f"--h-points must be >= 1, got {args.h_points}")
    if args.h_points > _LIMITS["headways"] and not args.force:
        raise UsageError(f"--h-points {args.h_points} is above the limit {_LIMITS['headways']} for one run; "
                         f"use fewer, or --force to run it anyway")
    if args.theta_points < 2:
        raise UsageError(f"--theta-points must be >= 2, got {args.theta_points}")
    if args.ring_vehicles is not None and args.ring_vehicles < 1:
        raise UsageError(f"--ring-vehicles must be >= 1, got {args.ring_vehicles}")
    if args.h is not None and args.h_range is not None:
        raise UsageError("give either --h or --h-range, not both")
    if args.latex and not args.criterion:
        raise UsageError("--latex goes with --criterion")


def _check_size(args, arrangement, headways: int) -> None:
    """Refuse, up front, work beyond :data:`_LIMITS` (``--force`` lifts the limits)."""
    if args.force:
        return
    n = arrangement.size
    modes = args.theta_points + 1 if args.ring_vehicles is None else args.ring_vehicles // n // 2 + 1
    # per headway and frequency: a few complex arrays over the cell's branches
    memory = 64.0 * headways * n * 6000 / 2**30
    from .linear import CHAIN_MIN_VEHICLES

    if n >= CHAIN_MIN_VEHICLES and len(arrangement.platoons) >= 3:  # the O(n) chain, headway by headway
        if n > _CHAIN_LIMIT:
            raise UsageError(f"this run needs {n} cell vehicles, above the limit {_CHAIN_LIMIT} for one run; "
                             f"use fewer, or --force to run it anyway")
        memory, n = 8.0 * 20000 * 4 * n / 2**30, 0  # the factors' phases on one headway's grid
    for name, value in (("cell vehicles", n), ("headways", headways), ("modes", modes),
                        ("memory (GiB)", memory)):
        if value > _LIMITS[name]:
            shown = f"{value:.1f}" if isinstance(value, float) else str(value)
            raise UsageError(f"this run needs {shown} {name}, above the limit {_LIMITS[name]:g} for "
                             f"one run; use fewer, or --force to run it anyway")


def _plot_path(args, arrangement) -> str | None:
    """The figure's path, checked before any computation."""
    if args.no_plot:
        return None
    path = args.plot if args.plot is not None else f"stabmap_{args.model}_{arrangement.label.replace(',', '-')}.png"
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".png", ".pdf", ".svg"):
        raise UsageError(f"--plot {path!r}: expected a .png, .pdf or .svg file name")
    from .io import check_output_path

    check_output_path(path, (".png", ".pdf", ".svg"))
    return path


def _headways(args, base) -> np.ndarray:
    if args.h is not None:
        return np.asarray(args.h, dtype=float)
    lo, hi = args.h_range if args.h_range is not None else base.default_headway_range
    if not hi > lo:
        raise UsageError(f"--h-range needs MIN < MAX, got {lo:g} {hi:g}")
    if args.h_range is None:  # the open interval: the steady state degenerates at both ends
        return np.linspace(lo, hi, args.h_points + 2)[1:-1]
    return np.linspace(lo, hi, args.h_points)


def _fmt_intervals(iv) -> str:
    if not iv:
        return "none"
    return " U ".join(f"({lo:.4g}, {'a_max' if hi is None else f'{hi:.4g}'}]" for lo, hi in iv)


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.4g}"


def _fmt_hopf(pt) -> str:
    """The criticality at each end of a point's stable intervals, ascending: ``super,sub``."""
    return ",".join("?" if b.hopf is None else b.hopf.criticality for b in pt.boundaries) or "-"


def _table(sm, rows_max: int = 15) -> str:
    out = io.StringIO()
    out.write(f"{sm.model.label}; cell {sm.arrangement.label}; {sm.domain}; delays {sm.method.label}; "
              f"a in (0, {sm.a_max:g}]\n")
    theorem = sm.theorem_label or "no printed theorem"
    for curve in sm.curves:
        out.write(f"\ndelay tau_f = {curve.delay:g} s, tau_b = {curve.delay_bwd:g} s\n")
        pts = curve.points
        ww = any(pt.wilson_ward is not None for pt in pts)
        hopf = any(pt.boundaries is not None for pt in pts)
        out.write(f"{'h (m)':>8} {'V_prime':>8}  {'stable a (exact)':<30} {'theorem':>8} {'longwave':>8}"
                  + (f" {'W&W':>8}" if ww else "") + (f"  {'Hopf':<10}" if hopf else "") + "\n")
        step = max(1, int(np.ceil(len(pts) / rows_max)))
        for pt in pts[::step]:
            stable = _fmt_intervals(pt.stable_a) + ("" if pt.certified else " ?")
            out.write(f"{pt.h:8.3f} {_fmt(pt.slope):>8}  {stable:<30} "
                      f"{_fmt(pt.theorem):>8} {_fmt(pt.longwave):>8}"
                      + (f" {_fmt(pt.wilson_ward):>8}" if ww else "")
                      + (f"  {_fmt_hopf(pt) if pt.boundaries is not None else '-':<10}" if hopf else "") + "\n")
        if step > 1:
            out.write(f"(every {step}th of {len(pts)} headways; --format csv or json for all)\n")
    if any(pt.boundaries is not None for c in sm.curves for pt in c.points):
        out.write("\nHopf: criticality of the nonlinear ring's Hopf bifurcation at each end of the stable "
                  "intervals (super: a small wave past the boundary; sub: bistable before it; ?: not "
                  "computed, see --format json)")
    out.write(f"\ntheorem: {theorem}; longwave: derived lambda_2 > 0 boundary"
              + ("; W&W: Wilson & Ward 2011 test" if any(pt.wilson_ward is not None for c in sm.curves
                                                          for pt in c.points) else "") + "\n")
    if not sm.certified:
        out.write("?: not certified by independent root counts (treat as unreliable)\n")
    for note in sm.notes:
        out.write(f"note: {note}\n")
    return out.getvalue()


def _csv(sm) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["delay", "delay_bwd", "h", "V_prime", "interval", "a_lo", "a_hi", "theorem", "longwave",
                "wilson_ward", "certified", "hopf_lo", "hopf_hi"])
    for curve in sm.curves:
        for pt in curve.points:
            ivs = pt.stable_a or [(None, None)]
            at = {b.a: ("?" if b.hopf is None else b.hopf.criticality) for b in pt.boundaries or ()}
            for k, (lo, hi) in enumerate(ivs):
                w.writerow([curve.delay, curve.delay_bwd, pt.h, "" if pt.slope is None else pt.slope,
                            k if pt.stable_a else "",
                            "" if lo is None else lo, "" if hi is None else hi,
                            "" if pt.theorem is None else pt.theorem,
                            "" if pt.longwave is None else pt.longwave,
                            "" if pt.wilson_ward is None else pt.wilson_ward, pt.certified,
                            at.get(lo, ""), at.get(hi, "")])
    return out.getvalue()


def _criterion(model, arrangement, latex: bool) -> dict:
    import sympy as sp

    from .criteria import LongWaveCriterion, has_symbolic_longwave, printed_criterion, wilson_ward_expression
    from .symbols import Vp, p

    pc = printed_criterion(model, arrangement)
    printed = None
    if pc is not None:
        N, td = pc.N, sp.Symbol("t_d")
        if pc.label.startswith("Theorem 1"):
            printed = 2 * N * Vp / ((N - 1) ** 2 + 1)
        elif pc.label.startswith("Bando"):
            printed = 2 * Vp
        else:
            printed = 2 * Vp / ((1 + 2 * p) * (N - 2 * td * Vp))
            if pc.label.endswith("(p = 0)"):
                printed = printed.subs(p, 0)
    show = sp.latex if latex else sp.sstr
    out = {
        "printed_theorem": pc.label if pc else None,
        "printed_condition": None if printed is None else f"a > {show(printed)}",
        "lambda1": None, "lambda2": None,
        "derived_condition": "lambda_2 > 0 (numeric expansion: the law's partials vary with h or v "
                             "beyond V'(h), or with sqrt(a), so no closed form is printed)",
        "wilson_ward_condition": f"{show(wilson_ward_expression(model.base))} > 0",
    }
    if has_symbolic_longwave(model.base):
        lw = LongWaveCriterion(model, arrangement)
        out.update(lambda1=show(lw.lambda1), lambda2=show(lw.lambda2),
                   derived_condition="lambda_2 > 0" + ("" if not lw.critical else "  <=>  a > "
                                                       + " or ".join(show(c) for c in lw.critical)))
    return out


def run(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.solve_for is not None or args.a is not None:  # a design query, not a map
        from .design import solve_for_command

        return solve_for_command(args, PROG)
    args.delay = [0.0] if args.delay is None else args.delay
    from .arrangement import Arrangement, parse_arrangement
    from .delays import DelayMethod
    from .maps import check_headways, stability_map
    from .models import resolve_base, validate_law
    from .ovf import CosineOVF
    from .platoon import PlatoonModel

    _check(args)
    DelayMethod.parse(args.delay_method)
    from .vehicles import vehicle_ring

    base = resolve_base(args.base, args.base_param, None if args.ovf is None else CosineOVF(*args.ovf))
    arrangement = (parse_arrangement(args.arrangement) if args.arrangement is not None
                   else Arrangement.uniform(4 if args.N is None else args.N))
    vehicles = vehicle_ring(arrangement, args.base, args.base_param, args.ovf, args.hdv_param, args.cav_param,
                            args.hdv_base, args.cav_base, args.ring, args.seed)
    if vehicles is not None:
        arrangement = vehicles.arrangement
    if args.ring_vehicles is not None and args.ring_vehicles % arrangement.size:
        raise UsageError(f"--ring-vehicles {args.ring_vehicles} is not a multiple of the cell size "
                         f"{arrangement.size} (arrangement {arrangement.label})")
    plot_path = _plot_path(args, arrangement)
    model = PlatoonModel(args.model, base=base, p=0.3 if args.p is None else args.p, delay=args.delay[0],
                         delay_bwd=args.delay_bwd, delay_target=args.delay_target,
                         reaction_delay=args.reaction_delay)
    h = _headways(args, base)
    _check_size(args, arrangement, h.size)
    if vehicles is None:
        check_headways(base, h)
        validate_law(base, h)
    else:
        for law in vehicles.laws:  # each vehicle's own headways are checked with its equilibrium
            validate_law(law, [law.default_headway_range[0] * 0.5 + law.default_headway_range[1] * 0.5])
    t0 = time.perf_counter()
    progress = None
    if not args.quiet:
        progress = lambda msg: print(f"{PROG}: {msg} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    sm = stability_map(model, arrangement, delays=args.delay, delay_bwd=args.delay_bwd, headways=h,
                       ring_vehicles=args.ring_vehicles, a_max=args.a_max, method=args.delay_method,
                       theta_points=args.theta_points, progress=progress, vehicles=vehicles, scan=args.scan,
                       hopf=args.hopf)
    crit = _criterion(model, arrangement, args.latex) if args.criterion else None
    if args.format == "json":
        d = sm.to_dict()
        if crit is not None:
            d["criterion"] = crit
        print(json.dumps(d))
    elif args.format == "csv":
        sys.stdout.write(_csv(sm))
    else:
        if crit is not None:
            print("printed theorem :", crit["printed_theorem"] or "none for this configuration",
                  "" if crit["printed_condition"] is None else f"-> {crit['printed_condition']}")
            if crit["lambda1"] is not None:
                print("derived lambda_1:", crit["lambda1"])
                print("derived lambda_2:", crit["lambda2"])
            print("derived criterion:", crit["derived_condition"])
            print("Wilson & Ward (identical undelayed vehicles):", crit["wilson_ward_condition"])
            print()
        sys.stdout.write(_table(sm))
    if plot_path is not None:
        import matplotlib

        matplotlib.use("Agg")
        from .io import atomic_output
        from .plot import plot_stability_map

        ax = plot_stability_map(sm)
        if args.hopf:
            from .hopf import plot_hopf_boundaries

            plot_hopf_boundaries(sm, ax)
        with atomic_output(plot_path) as tmp:
            ax.figure.savefig(tmp, dpi=200, format=os.path.splitext(plot_path)[1][1:].lower())
        print(f"{PROG}: figure written to {os.path.abspath(plot_path)}",
              file=sys.stderr if args.format != "text" else sys.stdout)
    if not sm.certified:
        print(f"{PROG}: warning: some stable sets could not be certified (exit status 3)", file=sys.stderr)
        return EXIT_UNCERTIFIED
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit status (:mod:`stability.command`: 2 for bad input,
    with one line on stderr; 3 when not every stable set is certified)."""
    from .command import run_command

    return run_command(PROG, run, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
