"""``stabchart``: stability charts of multi-platoon car-following models in any two parameters.

A thin layer over :func:`stability.chart.stability_chart`: parse, call, print, map errors to
exit code 2 with one line and no traceback; exit code 3 when the chart could not be certified.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from typing import Any, cast

__all__ = ["main", "build_parser"]

PROG = "stabchart"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``stabchart`` (its options come from :data:`stability.options.OPTIONS`)."""
    from .command import CommandParser, finite_float
    from .options import add_format, add_option, add_ovf, add_quiet

    ap = CommandParser(
        prog=PROG,
        description="Stability charts in any two parameters (D-subdivision): every curve where a root crosses "
                    "the imaginary axis, traced by pseudo-arclength continuation, each region labelled with "
                    "its number of unstable roots, the stable region shaded.",
        epilog="Examples:\n"
               "  stabchart --x delay --y a --model twoway --N 4 --h 22\n"
               "  stabchart --x p --y a --model twoway --N 4 --delay 0.5 --ring-vehicles 40\n"
               "  stabchart --x t_df --y t_db --model twoway --N 4 --a 0.6 --format json --no-plot\n\n"
               "Exit status: 0 success; 2 bad input (one line on stderr); 3 results printed, but the chart "
               "could not be certified (a slice unresolved, a curve not traced to its ends, or counts that "
               "disagree within a region); 130 interrupted.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c = ap.add_argument_group("chart")
    add_option(c, "x", required=True, metavar="NAME")
    add_option(c, "y", required=True, metavar="NAME")
    add_option(c, "x_range", type=finite_float, nargs=2, metavar=("LO", "HI"))
    add_option(c, "y_range", type=finite_float, nargs=2, metavar=("LO", "HI"))
    g = ap.add_argument_group("model (the parameters that are not axes)")
    add_option(g, "model")
    add_option(g, "N", default=None, shown_default=4, type=int)
    add_option(g, "arrangement", metavar="SPEC")
    add_option(g, "p", default=None, shown_default=0.3, type=float)
    add_option(g, "delay", default=None, shown_default=0.0, type=float, metavar="T")
    add_option(g, "delay_bwd", type=float, metavar="T")
    add_option(g, "delay_target")
    add_option(g, "reaction_delay", default=None, shown_default=0.0, type=float, metavar="T")
    add_option(g, "delay_method", metavar="{exact,pade:K,taylor}")
    add_option(g, "base", metavar="{ovm,fvdm,idm,FILE}")
    add_option(g, "base_param", action="append", default=[], metavar="NAME=VALUE")
    add_ovf(g)
    add_option(g, "h", default=None, shown_default=22.0, type=float, metavar="H")
    add_option(g, "a", default=None, shown_default=0.6, type=float, metavar="A")
    s = ap.add_argument_group("computation")
    d = s.add_mutually_exclusive_group()
    add_option(d, "ring_vehicles", type=int, metavar="M")
    d.add_argument("--continuum", action="store_true", help="an infinitely long road (the default)")
    add_option(s, "a_max", type=float, help="top of the default range of a, 1/s [5]")
    add_option(s, "theta_points", type=int)
    add_option(s, "slices", type=int)
    add_option(s, "resolution", type=int)
    o = ap.add_argument_group("output")
    add_format(o, ("text", "csv", "json"))
    o.add_argument("--plot", metavar="PATH", default=None,
                   help="figure file, PNG/PDF/SVG by extension [stabchart_<model>_<cell>_<x>_<y>.png]")
    o.add_argument("--no-plot", action="store_true", help="write no figure")
    add_quiet(o)
    return ap


def _check(args: argparse.Namespace) -> None:
    from .options import OPTIONS

    if args.N is not None and args.arrangement is not None:
        raise ValueError("give either --N or --arrangement, not both")
    if args.N is not None and args.N < 1:
        raise ValueError(f"--N must be an integer >= 1, got {args.N}")
    for name in ("delay", "delay_bwd", "reaction_delay", "p", "h", "a", "a_max", "ring_vehicles", "theta_points",
                 "slices", "resolution"):
        OPTIONS[name].check(getattr(args, name))
    if args.p is not None and args.model != "twoway":
        raise ValueError(f"--p has no effect with --model {args.model}: only the two-way connection has a "
                         f"backward term")


def _plot_path(args: argparse.Namespace, cell: str, x: str, y: str) -> str | None:
    if args.no_plot:
        return None
    path = args.plot if args.plot is not None else f"stabchart_{args.model}_{cell.replace(',', '-')}_{x}_{y}.png"
    if os.path.splitext(path)[1].lower() not in (".png", ".pdf", ".svg"):
        raise ValueError(f"--plot {path!r}: expected a .png, .pdf or .svg file name")
    from .io import check_output_path

    check_output_path(path, (".png", ".pdf", ".svg"))
    return path


def run(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    _check(args)
    from .arrangement import Arrangement, parse_arrangement
    from .chart import parameter_name, plot_stability_chart, stability_chart
    from .command import EXIT_UNCERTIFIED
    from .delays import DelayMethod
    from .models import resolve_base, validate_law
    from .ovf import CosineOVF
    from .platoon import PlatoonModel

    DelayMethod.parse(args.delay_method)
    base = resolve_base(args.base, args.base_param, None if args.ovf is None else CosineOVF(*args.ovf))
    x, y = parameter_name(args.x, base), parameter_name(args.y, base)
    if x == y:
        raise ValueError(f"the same parameter {x!r} on both axes (--x {args.x} --y {args.y}): expected two "
                         f"different ones")
    given = {"delay": args.delay, "delay_bwd": args.delay_bwd, "p": args.p, "reaction_delay": args.reaction_delay,
             "h": args.h, "a": args.a}
    for axis, name in (("--x", x), ("--y", y)):
        if given.get(name) is not None:
            raise ValueError(f"{axis} {name} is an axis of the chart: drop --{name.replace('_', '-')} "
                             f"{given[name]:g} (or chart another parameter)")
    arrangement = (parse_arrangement(args.arrangement) if args.arrangement is not None
                   else Arrangement.uniform(4 if args.N is None else args.N))
    if args.ring_vehicles is not None and args.ring_vehicles % arrangement.size:
        raise ValueError(f"--ring-vehicles {args.ring_vehicles} is not a multiple of the cell size "
                         f"{arrangement.size} (arrangement {arrangement.label})")
    plot_path = _plot_path(args, arrangement.label, x, y)
    model = PlatoonModel(args.model, base=base, p=0.3 if args.p is None else args.p,
                         delay=0.0 if args.delay is None else args.delay, delay_bwd=args.delay_bwd,
                         delay_target=args.delay_target,
                         reaction_delay=0.0 if args.reaction_delay is None else args.reaction_delay)
    h = 22.0 if args.h is None else args.h
    if "h" not in (x, y):
        validate_law(base, [h])
    t0 = time.perf_counter()
    progress = None
    if not args.quiet:
        progress = lambda msg: print(f"{PROG}: {msg} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    chart = stability_chart(model, arrangement, x, y, args.x_range, args.y_range, h=h,
                            a=0.6 if args.a is None else args.a, ring_vehicles=args.ring_vehicles,
                            a_max=args.a_max, method=args.delay_method, theta_points=args.theta_points,
                            slices=args.slices, resolution=args.resolution, progress=progress)
    if args.format == "json":
        print(chart.to_json())
    elif args.format == "csv":
        sys.stdout.write(chart.to_csv())
    else:
        sys.stdout.write(chart.table())
    if plot_path is not None:
        import matplotlib

        matplotlib.use("Agg")
        from .io import atomic_output

        ax = plot_stability_chart(chart)
        with atomic_output(plot_path) as tmp:
            cast(Any, ax.figure).savefig(tmp, dpi=200, format=os.path.splitext(plot_path)[1][1:].lower())
        print(f"{PROG}: figure written to {os.path.abspath(plot_path)}",
              file=sys.stderr if args.format != "text" else sys.stdout)
    if not chart.certified:
        print(f"{PROG}: warning: the chart could not be certified (exit status 3): "
              f"{'; '.join(chart.notes) or 'see the notes'}", file=sys.stderr)
        return EXIT_UNCERTIFIED
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit status (:mod:`stability.command`: 2 for bad input,
    with one line on stderr; 3 when the chart is not certified)."""
    from .command import run_command

    return run_command(PROG, run, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
