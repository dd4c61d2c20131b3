"""``platoon-penetration``: stability of random mixed rings against the share of CAVs.

A thin layer over :func:`stability.penetration.penetration_study` and
:func:`stability.penetration.optimize_placement`: parse, call, print, map errors to exit code 2
with one line and no traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

__all__ = ["main", "build_parser"]

PROG = "platoon-penetration"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``platoon-penetration``."""
    from .command import CommandParser
    from .options import add_format, add_option, add_quiet, add_vehicle_options

    ap = CommandParser(
        prog=PROG,
        description="Penetration-rate studies: for each CAV share, K random placements of CAV platoons "
                    "among HDVs on a ring of M vehicles, each analysed exactly: the fraction stable at "
                    "(h, a), the critical a and the growth rate (min/median/max), the best and worst "
                    "placements. With --optimize: the placement of given platoons minimising the critical a.",
        epilog="Example: platoon-penetration --model none twoway --vehicles 60 --shares 0:1:6 --samples 20 "
               "--delay 0.5 --figure pen.png\n\n"
               "Exit status: 0 success; 2 bad input (one line on stderr); 3 results printed, but some ring's "
               "stable set was not certified or its checks disagree; 130 interrupted.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    g = ap.add_argument_group("ring and model")
    g.add_argument("--model", nargs="+", default=["twoway"], choices=("none", "front", "twoway"),
                   help="connection level(s); several give one line each in the figure [twoway]")
    add_option(g, "vehicles", type=int, metavar="M", help="vehicles on the ring, M [120]")
    g.add_argument("--shares", nargs="+", default=["0:1:11"], metavar="S",
                   help="CAV shares in [0, 1]: values, lists 0.1,0.3 or START:STOP:COUNT [0:1:11]")
    g.add_argument("--platoon-sizes", default="4", metavar="SIZES",
                   help="platoon sizes: 4 (fixed), 2,4,6 (drawn uniformly) or 2:0.5,4:0.3,6:0.2 (weights) [4]")
    g.add_argument("--samples", type=int, default=20, metavar="K", help="random placements per share [20]")
    add_option(g, "p", default=None, shown_default=0.3, type=float)
    add_option(g, "delay", type=float, metavar="T")
    add_option(g, "delay_bwd", type=float, metavar="T")
    add_option(g, "delay_target")
    add_option(g, "reaction_delay", type=float, metavar="T")
    add_option(g, "delay_method", metavar="{exact,pade:K,taylor}")
    v = ap.add_argument_group("heterogeneous vehicles", "the classes of the drawn rings; --ring reads "
                              "them from the [hdv] and [cav] tables of a TOML file (the study places "
                              "the vehicles itself)")
    add_vehicle_options(v)
    add_option(v, "seed", type=int, help="seed of the placements and of the per-vehicle draws [0]")
    s = ap.add_argument_group("stability")
    add_option(s, "h", type=float, metavar="H")
    add_option(s, "a", type=float, metavar="A", help="value of the scanned sensitivity (--scan), 1/s [0.6]")
    add_option(s, "scan")
    add_option(s, "a_max", type=float)
    s.add_argument("--no-critical-a", action="store_true",
                   help="skip every ring's critical a (a D-subdivision each, the costly part): no best/worst")
    s.add_argument("--no-growth-rate", action="store_true", help="skip every ring's growth rate")
    o = ap.add_argument_group("optimisation")
    o.add_argument("--optimize", action="store_true",
                   help="search the placement of --optimize-platoons minimising the critical a instead")
    o.add_argument("--optimize-platoons", default=None, metavar="SIZES",
                   help="the CAV platoons to place, e.g. 1,1,1 (three single connected CAVs) or 3")
    o.add_argument("--exhaustive-limit", type=int, default=2000, metavar="N",
                   help="every distinct placement up to rotation when there are at most N [2000]")
    o.add_argument("--budget", type=int, default=400, metavar="N",
                   help="local search beyond: at most N placements analysed [400]")
    o.add_argument("--restarts", type=int, default=4, metavar="N", help="local-search restarts [4]")
    r = ap.add_argument_group("run and output")
    r.add_argument("--workers", type=int, default=None, metavar="W", help="local worker processes [all cores]")
    r.add_argument("--out", default=None, metavar="FILE.nc",
                   help="NetCDF file of every ring; rerunning resumes from its store FILE.nc.parts/")
    r.add_argument("--fresh", action="store_true", help="with --out: discard the stored rings first")
    r.add_argument("--figure", default=None, metavar="FILE",
                   help="stability probability against the share (PNG/PDF/SVG by extension)")
    add_format(r, ("text", "json"))
    add_quiet(r)
    return ap


def _int_at_least(value: int, low: int, flag: str, what: str) -> None:
    if value < low:
        raise ValueError(f"{flag} {value}: expected an integer >= {low} ({what})")


def _classes(args: argparse.Namespace) -> tuple[Any, Any]:
    from .vehicles import VehicleClass, load_classes, parse_class_params

    if not (args.hdv_param or args.cav_param or args.hdv_base or args.cav_base or args.ring):
        return None, None
    hdv = VehicleClass(args.hdv_base or "ovm", parse_class_params(args.hdv_param, "--hdv-param"))
    cav = VehicleClass(args.cav_base or "ovm", parse_class_params(args.cav_param, "--cav-param"))
    if args.ring is not None:  # the file's class tables extend the options'
        hdv, cav = load_classes(args.ring, hdv, cav)
    return hdv, cav


def run(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    from .command import EXIT_UNCERTIFIED
    from .options import OPTIONS
    from .sweeps import parse_values

    _int_at_least(args.samples, 1, "--samples", "K random placements per share")
    _int_at_least(args.vehicles, 2, "--vehicles", "vehicles on the ring")
    _int_at_least(args.seed, 0, "--seed", "a seed")
    if args.workers is not None:
        _int_at_least(args.workers, 1, "--workers", "worker processes")
    shares = parse_values(args.shares, float, "--shares")
    for x in shares:
        if not 0.0 <= x <= 1.0:
            raise ValueError(f"--shares {x:g}: expected a CAV share in [0, 1]")
    for name in ("delay", "delay_bwd", "reaction_delay", "p", "h", "a", "a_max"):
        OPTIONS[name].check(getattr(args, name))
    if args.p is not None and "twoway" not in args.model:
        raise ValueError(f"--p has no effect with --model {' '.join(args.model)}: only the two-way connection "
                         "uses p")
    if len(set(args.model)) != len(args.model):
        raise ValueError(f"--model {' '.join(args.model)}: a connection is given twice")
    from .delays import DelayMethod
    from .penetration import parse_sizes

    DelayMethod.parse(args.delay_method)
    parse_sizes(args.platoon_sizes)
    hdv, cav = _classes(args)
    figure = None
    if args.figure is not None:
        from .io import check_output_path

        figure = check_output_path(args.figure, (".png", ".pdf", ".svg"))
    from .platoon import PlatoonModel

    models = [PlatoonModel(c, p=0.3 if args.p is None else args.p, delay=args.delay, delay_bwd=args.delay_bwd,
                           delay_target=args.delay_target, reaction_delay=args.reaction_delay)
              for c in args.model]
    t0 = time.perf_counter()
    if args.optimize:
        return _optimize(args, models, hdv, cav, t0)
    progress = None
    if not args.quiet:
        progress = lambda f: print(f"{PROG}: {100 * f:5.1f} % of rings ({time.perf_counter() - t0:.1f} s)",
                                   file=sys.stderr)
    from .penetration import penetration_study

    res = penetration_study(models, vehicles=args.vehicles, shares=shares, sizes=args.platoon_sizes,
                            samples=args.samples, h=args.h, a=args.a, seed=args.seed, hdv=hdv, cav=cav,
                            scan=args.scan, a_max=args.a_max, method=args.delay_method,
                            critical_a=not args.no_critical_a, growth=not args.no_growth_rate, out=args.out,
                            workers=args.workers, progress=progress, fresh=args.fresh)
    from .command import version

    if args.format == "json":
        print(json.dumps({"version": version(), **res.to_dict()}))
    else:
        sys.stdout.write(res.table())
    if not args.quiet:
        print(f"{PROG}: {res.summary}", file=sys.stderr)
    if figure is not None:
        import matplotlib

        matplotlib.use("Agg")
        from .io import atomic_output
        from .penetration import plot_penetration

        ax = plot_penetration(res)
        with atomic_output(figure) as tmp:
            ax.figure.savefig(tmp, dpi=150, format=figure.suffix[1:].lower())
        print(f"{PROG}: figure written to {os.path.abspath(figure)}", file=sys.stderr)
    bad = sum(r.uncertified + r.disagreements for r in res.shares)
    if bad:
        print(f"{PROG}: warning: {bad} rings uncertified or with disagreeing checks (exit status 3)",
              file=sys.stderr)
        return EXIT_UNCERTIFIED
    return 0


def _optimize(args: argparse.Namespace, models: list[Any], hdv: Any, cav: Any, t0: float) -> int:
    from .penetration import optimize_placement

    if args.optimize_platoons is None:
        raise ValueError("--optimize needs --optimize-platoons SIZES (e.g. 1,1,1 or 3)")
    toks = [t.strip() for t in args.optimize_platoons.split(",")]
    if not all(t.isdigit() and int(t) >= 1 for t in toks):
        raise ValueError(f"--optimize-platoons {args.optimize_platoons!r}: expected platoon sizes >= 1 "
                         "separated by commas, e.g. 1,1,1 or 3")
    for flag, val in (("--exhaustive-limit", args.exhaustive_limit), ("--budget", args.budget),
                      ("--restarts", args.restarts)):
        _int_at_least(val, 1, flag, "a count")
    out = []
    for m in models:
        prog = None
        if not args.quiet:
            prog = lambda d, n, c=m.connection: print(f"{PROG}: {c}: {d}/{n} placements "
                                                      f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
        r = optimize_placement(m, args.vehicles, [int(t) for t in toks], h=args.h, hdv=hdv, cav=cav,
                               scan=args.scan, a_max=args.a_max, method=args.delay_method, seed=args.seed,
                               exhaustive_limit=args.exhaustive_limit, restarts=args.restarts,
                               budget=args.budget, progress=prog)
        out.append({"connection": m.connection, **r.to_dict()})
    from .command import version

    if args.format == "json":
        print(json.dumps({"version": version(), "vehicles": args.vehicles, "platoons": args.optimize_platoons,
                          "h": args.h, "scan": args.scan, "optimize": out}))
    else:
        for d in out:
            print(f"{d['connection']}: {d['method']} over {d['evaluated']} placements of "
                  f"{args.optimize_platoons} on {args.vehicles} vehicles (h = {args.h:g} m)")
            print(f"  best  critical {args.scan} = {d['best']['critical_a']}: {d['best']['arrangement']}")
            print(f"  worst critical {args.scan} = {d['worst']['critical_a']}: {d['worst']['arrangement']}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit status (2 for bad input, one line on stderr)."""
    from .command import run_command

    return run_command(PROG, run, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
