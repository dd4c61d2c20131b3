"""``platoon-sweep``: parameter sweeps of the stability engine or the simulator, to NetCDF.

A thin layer over :func:`stability.sweeps.runner.run_sweep` with
:class:`stability.sweep_stability.StabilityTask` (``platoon-sweep stability``) or
:class:`simulate.sweep.SimulationTask` (``platoon-sweep simulate``): parse, call, print the
summary; bad input is one line on stderr and exit code 2 (checked before any work: values,
options without effect at any point of the grid, for simulations what ``ringsim`` refuses, per
point, and the optional packages of the ``sweep`` extra that the run needs; ``--force`` lifts
the size limits), Ctrl-C one line and exit code 130 (see :mod:`stability.sweeps.executors` for
the workers).

Value syntax of every swept option (the option names are those of ``stabmap`` and ``ringsim``):
``0.35`` (one value: a fixed parameter, in the Dataset's attributes), ``0,0.35,0.8`` or
``0 0.35 0.8`` (a list: a dimension), ``0.4:1.0:7`` (7 evenly spaced values from 0.4 to 1.0),
and for integers ``0:999`` (every integer from 0 to 999). Arrangements are separated by spaces
or ``;`` since they contain commas: ``--arrangement 6,1,1 4,1``.

``platoon-sweep simulate --figure FILE`` (``.png``, ``.pdf`` or ``.svg``) also draws the
fundamental diagram of the sweep (:func:`simulate.sweep.fundamental_diagram`): the grid must
sweep the density (``--h`` or ``--L``, several values) and at most ``--seed`` besides (checked
before any work); the predicted unstable densities and the runs that disagree are printed.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from stability.command import CommandParser, ignore_further_interrupts
from stability.options import add_deprecated_alias, add_option, add_ovf, add_quiet
from stability.sweeps import MissingExtraError, caused_by_interrupt

if TYPE_CHECKING:
    from stability.model_parameters import PlatoonSweepTask

__all__ = ["main", "build_parser", "grid_from_args"]

PROG = "platoon-sweep"


# option, parameter, kind, help; the kind is float, int, str, or "spec" (arrangements)
_Row = tuple[str, str, Any, str]
_MODEL: list[_Row] = [
    ("--N", "N", int, "platoon size(s) of identical CAV platoons"),
    ("--arrangement", "arrangement", "spec", "cell(s) of platoons instead of --N, front to back "
     "('6,1,1': a platoon of 6 then two HDVs; 'SIZExCOUNT' repeats); several separated by spaces or ';'"),
    ("--p", "p", float, "smoothing factor p of the two-way connection"),
    ("--delay", "delay", float, "forward communication delay tau_f, s"),
    ("--delay-bwd", "delay_bwd", float, "backward delay tau_b, s"),
    ("--reaction-delay", "reaction_delay", float, "reaction time of every vehicle, s"),
]
_STABILITY: list[_Row] = [
    ("--model", "connection", str, "connection(s): ovm, none, front, twoway"),
    *_MODEL,
    ("--delay-method", "method", str, "delay treatment(s): exact, pade:K, taylor"),
    ("--h", "h", float, "equilibrium headway(s), m"),
    ("--a", "a", float, "sensitivity a, 1/s: stable and growth rate at a; without it only the "
     "stable intervals; as a list, no intervals (they do not depend on a)"),
    ("--ring-vehicles", "ring_vehicles", int, "finite ring(s) of M vehicles"),
]
_SIMULATE: list[_Row] = [
    ("--model", "connection", str, "connection(s): ovm, none, front, twoway"),
    *_MODEL,
    ("--a", "a", float, "sensitivity a, 1/s"),
    ("--h", "h", float, "equilibrium headway(s), m: ring length L = h * vehicles"),
    ("--L", "L", float, "ring length(s), m, instead of --h"),
    ("--vehicles", "vehicles", int, "vehicles on the ring"),
    ("--T", "T", float, "duration, s"),
    ("--dt", "dt", float, "time step, s"),
    ("--seed", "seed", int, "seed(s) of the initial perturbation and the delay noise, e.g. 0:999"),
    ("--perturbation", "perturbation", float, "position perturbation amplitude, m"),
    ("--speed-perturbation", "speed_perturbation", float, "speed perturbation amplitude, m/s"),
    ("--mode", "mode", int, "perturb along Fourier mode K instead of at random"),
    ("--delay-noise", "delay_noise", str, "random part r_d of tau = tau_0 + r_d: none, uniform, exponential"),
    ("--delay-noise-scale", "delay_noise_scale", float, "scale of r_d, s"),
    ("--delay-noise-hold", "delay_noise_hold", float, "seconds a draw is held (0: every step, inf: once)"),
    ("--acc-max", "a_max", float, "maximum acceleration a_m, m/s^2"),
    ("--a-brake", "a_brake", float, "emergency braking a_b, m/s^2 (negative: write --a-brake=-9,-8)"),
    ("--tau-safe", "tau_safe", float, "safety time headway of h_m, s"),
    ("--length", "vehicle_length", float, "vehicle length l, m"),
    ("--integrator", "integrator", str, "time integrator(s): euler (the paper's modified Euler), rk4"),
    ("--settle-tol", "settle_tol", float, "headway spread tolerance for 'settled', m"),
]


def _dest(param: str) -> str:
    return f"sweep_{param}"


def _default_text(task_cls, param: str) -> str:
    p = task_cls.parameters[param]
    if p.default is None:
        return p.none or "none"
    return f"{p.default:g}" if isinstance(p.default, float) else str(p.default)


def _add_common(sp: argparse.ArgumentParser) -> None:
    g = sp.add_argument_group("run")
    g.add_argument("--out", default="sweep.nc", metavar="PATH",
                   help="NetCDF file to write [sweep.nc]; finished chunks are kept in PATH.parts/ so "
                        "that rerunning the same command resumes")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask cluster (distributed.Client(ADDRESS), e.g. tcp://scheduler-host:8786); "
                        "its workers need platoon-stability installed")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help=f"local worker processes [os.cpu_count() = {os.cpu_count()}]; 1 runs in this process")
    g.add_argument("--chunk", type=int, default=None, metavar="K",
                   help="points per chunk [about four chunks per worker, at most 500 runs or 4 "
                        "stability points]")
    g.add_argument("--fresh", action="store_true", help="discard the stored chunks of this sweep first")
    add_quiet(g)


def _add_axes(sp: argparse.ArgumentParser, table, task_cls, title: str) -> None:
    g = sp.add_argument_group(title, "Each takes one value (fixed: an attribute of the result) or "
                              "several (a dimension): 0.35 | 0,0.35,0.8 | 0 0.35 0.8 | 0.4:1.0:7 "
                              "(START:STOP:COUNT, both ends included) | integers also 0:999 (every "
                              "integer). Defaults in brackets.")
    for flag, param, kind, text in table:
        metavar = "SPEC" if kind == "spec" else ("I" if kind is int else ("NAME" if kind is str else "X"))
        g.add_argument(flag, dest=_dest(param), nargs="+", default=None, metavar=metavar,
                       help=f"{text} [{_default_text(task_cls, param)}]")


def _add_base(g) -> None:
    g.add_argument("--base", default="ovm", metavar="{ovm,fvdm,idm,FILE}",
                   help="base car-following law of every vehicle: the OVM, the full velocity difference "
                        "model, the intelligent driver model, or a .toml/.py model file [ovm]")
    g.add_argument("--base-param", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter of the base law, e.g. T=1.2 (repeatable)")
    add_ovf(g)


def build_parser() -> argparse.ArgumentParser:
    """The parser with its two subcommands."""
    from stability.sweep_stability import StabilityTask

    from .sweep import SimulationTask

    ap = CommandParser(prog=PROG, description="Parameter sweeps of the stability engine or the ring-road "
                 "simulator, resumable, on local processes or a Dask cluster; results as NetCDF "
                 "(xarray.Dataset, one dimension per swept parameter).",
                 epilog="Examples: platoon-sweep simulate --model none,twoway --N 4 --delay 0,0.8 "
                        "--seed 0:249 --vehicles 40 --T 60 --out sim.nc;  platoon-sweep stability "
                        "--model twoway --N 2,4,6 --delay 0:1.6:5 --h 22 --ring-vehicles 120 --out stab.nc")
    subs = ap.add_subparsers(dest="command", metavar="{stability,simulate}", parser_class=CommandParser)
    subs.required = True
    st = subs.add_parser("stability", help="exact stability (stable, growth rate, critical a) at each point",
                         description="The stability engine at every point of the grid: stable intervals of a "
                                     "(critical_a) and, with --a, stable and the growth rate.")
    _add_axes(st, _STABILITY, StabilityTask, "grid")
    g = st.add_argument_group("fixed")
    g.add_argument("--delay-target", choices=["headway", "remote"], default=None,
                   help="delay the whole headway (the paper) or only the remote vehicle's position [headway]")
    add_option(g, "a_max", type=float)
    add_option(g, "theta_points", type=int)
    g.add_argument("--no-growth-rate", action="store_true",
                   help="skip the rightmost roots (the costly part with delays)")
    _add_base(g)
    from stability.options import add_vehicle_options

    v = st.add_argument_group("heterogeneous vehicles", "every vehicle its own class, law and parameters "
                              "(as stabmap reads them; a ring with drawn values needs --ring-vehicles)")
    add_vehicle_options(v)
    add_option(v, "seed", type=int, help="seed of the per-vehicle draws of --hdv-param/--cav-param [0]")
    add_option(v, "scan")
    _add_common(st)

    si = subs.add_parser("simulate", help="ring-road runs: settled, settling time, spreads, collisions ...",
                         description="A ring-road run at every point of the grid (ringsim's defaults), "
                                     "summarized by its metrics. The seed of a point is its --seed value.")
    _add_axes(si, _SIMULATE, SimulationTask, "grid")
    add_deprecated_alias(si, "--a-max", "--acc-max", _dest("a_max"), nargs="+", metavar="X")
    g = si.add_argument_group("fixed")
    g.add_argument("--delay-target", choices=["headway", "remote"], default=None,
                   help="delay the whole headway (the paper) or the remote vehicle only [headway]")
    g.add_argument("--force", action="store_true",
                   help="run points beyond the size limits (about 1e10 vehicle-steps or 4 GiB per run), "
                        "or --linear runs with a time step beyond the scheme's stability limit")
    g.add_argument("--no-cap", action="store_true", help="no maximum-acceleration cap")
    g.add_argument("--no-braking", action="store_true", help="no emergency braking")
    g.add_argument("--allow-negative-speed", action="store_true", help="do not clip speeds at 0")
    g.add_argument("--linear", action="store_true", help="all three modifications off")
    _add_base(g)
    from stability.options import add_vehicle_options

    h = si.add_argument_group("heterogeneous vehicles", "every vehicle its own class, law and parameters "
                              "(as ringsim and stabmap read them); values drawn per vehicle come from "
                              "each point's --seed")
    add_vehicle_options(h)
    _add_common(si)
    si.add_argument_group("figure").add_argument(
        "--figure", metavar="FILE", default=None,
        help="also draw the fundamental diagram (flow and mean speed against density, the "
             "equilibrium curve and the linearly unstable densities) to FILE (.png, .pdf, .svg); "
             "needs --h or --L swept and nothing else but --seed")
    return ap


def _base(args):
    """The base law from ``--base``, ``--base-param`` and ``--ovf`` (as ``stabmap`` and ``ringsim``)."""
    from stability import CosineOVF
    from stability.models import resolve_base

    return resolve_base(args.base, args.base_param, None if args.ovf is None else CosineOVF(*args.ovf))


def grid_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The sweep's parameters from parsed arguments: lists for dimensions, scalars for fixed."""
    from stability.sweeps import parse_values

    table = _STABILITY if args.command == "stability" else _SIMULATE
    params: dict[str, Any] = {}
    for flag, param, kind, _ in table:
        tokens = getattr(args, _dest(param))
        if tokens is None:
            continue
        if kind == "spec":
            vals = parse_values(tokens, str, flag, sep=";")
        else:
            vals = parse_values(tokens, kind, flag)
        params[param] = vals[0] if len(vals) == 1 else vals
    if args.delay_target is not None:  # only when given: it must then have an effect
        params["delay_target"] = args.delay_target
    if args.command == "stability":
        params["a_max"] = args.a_max
        params["theta_points"] = args.theta_points
    else:
        params["cap_acceleration"] = not (args.linear or args.no_cap)
        params["emergency_braking"] = not (args.linear or args.no_braking)
        params["nonnegative_speed"] = not (args.linear or args.allow_negative_speed)
    return params


_ADDRESS = re.compile(r"^(?:(?:tcp|tls|ucx|ws|wss|inproc)://)?[^\s/:]+(?::\d+)?/?$|^inproc://\S+$")


def _check_run_options(args) -> None:
    if args.scheduler is not None and args.workers is not None:
        raise ValueError("give either --scheduler or --workers, not both")
    if args.scheduler is not None and not _ADDRESS.match(args.scheduler):
        raise ValueError(f"--scheduler {args.scheduler!r}: expected a Dask scheduler address like "
                         "tcp://127.0.0.1:8786")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers {args.workers}: expected an integer >= 1")
    if args.chunk is not None and args.chunk < 1:
        raise ValueError(f"--chunk {args.chunk}: expected an integer >= 1 (points per chunk)")


_FIXED_FLAGS = {"a_max": "--a-max", "theta_points": "--theta-points", "delay_target": "--delay-target"}


def _option_names(msg: str, table) -> str:
    """Name the command-line option in a library message (``reaction_delay`` -> ``--reaction-delay``)."""
    flags = [(flag, param) for flag, param, _, _ in table] + [(f, p) for p, f in _FIXED_FLAGS.items()]
    for flag, param in flags:
        if re.match(rf"{re.escape(param)}(:| \S+: expected| \S+ \S+: expected)", msg):
            return flag + msg[len(param):]
    return msg


def run(argv: Sequence[str] | None = None, state: dict | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    from stability.sweeps import Grid, check_extras, run_sweep

    from .progress import Progress

    state = {} if state is None else state
    table = _STABILITY if args.command == "stability" else _SIMULATE
    state["table"] = table
    _check_run_options(args)
    check_extras(out=args.out, workers=args.workers, scheduler=args.scheduler)
    base = _base(args)
    task: PlatoonSweepTask
    from stability.vehicles import VehicleSpec

    spec = VehicleSpec(args.base, tuple(args.base_param), None if args.ovf is None else tuple(args.ovf),
                       tuple(args.hdv_param), tuple(args.cav_param), args.hdv_base, args.cav_base, args.ring)
    if args.command == "stability":
        from stability.sweep_stability import StabilityTask

        if args.seed < 0:
            raise ValueError(f"--seed {args.seed}: expected an integer >= 0")
        if args.ring is not None and (getattr(args, _dest("N")) or getattr(args, _dest("arrangement"))):
            raise ValueError("give either --ring or --N/--arrangement: the ring file gives the arrangement")
        task = StabilityTask(base=base, growth_rate=not args.no_growth_rate,
                             vehicle_spec=spec if spec.given else None, scan=args.scan, seed=args.seed)
    else:
        from .sweep import SimulationTask

        if spec.given and getattr(args, "figure", None) is not None:
            raise ValueError("--figure draws the fundamental diagram of a homogeneous ring: it cannot be "
                             "given with --hdv-param/--cav-param/--hdv-base/--cav-base/--ring")
        task = SimulationTask(base=base, force=args.force, vehicle_spec=spec if spec.given else None)
    grid = Grid.of(**grid_from_args(args))
    figure = getattr(args, "figure", None)
    if figure is not None:
        from .plot import check_figure_path
        from .sweep import check_fd_grid

        check_figure_path(figure)
        check_fd_grid(grid)
    # every value checked first, each with its own one-line message (run_sweep repeats this)
    prepared = task.prepare(grid)
    if "h" in grid.given():  # the law must have a usable steady state at every headway swept
        from stability.models import validate_law

        hs = next((ax.values for ax in prepared.axes if ax.name == "h"), None)
        validate_law(base, np.atleast_1d(np.asarray(hs if hs is not None else prepared.fixed_dict["h"],
                                                    dtype=float)))
    for msg in getattr(task, "warnings", ()):
        print(f"{PROG}: warning: {msg}", file=sys.stderr)
    progress = None if args.quiet else Progress(PROG)
    state["out"] = args.out

    def on_chunk(report) -> None:
        state["done"], state["total"] = report.done, report.total

    try:
        result = run_sweep(task, grid, args.out, chunk=args.chunk, workers=args.workers,
                           scheduler=args.scheduler, progress=progress, on_chunk=on_chunk,
                           fresh=args.fresh)
    finally:
        if progress is not None:
            progress.close()
    print(f"{PROG} {args.command}: {result.summary()}")
    if figure is not None:
        print(_fundamental_diagram(task, prepared, result.dataset, figure))
    return 0


def _fundamental_diagram(task, grid, dataset, figure) -> str:
    """Draw the sweep's fundamental diagram to ``figure``; the lines to print about it."""
    from .plot import save_fundamental_diagram
    from .sweep import DECIDE_E_FOLDS, fundamental_diagram

    fd = fundamental_diagram(dataset, task, grid)
    save_fundamental_diagram(fd, figure)
    band = ", ".join(f"{lo:.4g}-{hi:.4g}" for lo, hi in fd.unstable) or "none"
    flat = ", ".join(f"{lo:.4g}-{hi:.4g}" for lo, hi in fd.neutral) or "none"
    unsettled = np.unique(np.round(fd.density[~fd.settled], 4))
    odd = np.unique(np.round(fd.disagreements, 4))
    open_ = np.unique(np.round(fd.density[~fd.decided], 4))
    lines = [f"fundamental diagram: {figure}",
             f"  predicted linearly unstable (veh/km): {band}; neutral (V' = 0): {flat}",
             f"  runs not settled at (veh/km): {', '.join(f'{x:.4g}' for x in unsettled) or 'none'}",
             f"  runs disagreeing with the prediction at (veh/km): {', '.join(f'{x:.4g}' for x in odd) or 'none'}"]
    if open_.size:
        lines.append(f"  unstable but growing too slowly to show in T (max Re lambda T < {DECIDE_E_FOLDS:g}) "
                     f"at (veh/km): {', '.join(f'{x:.4g}' for x in open_)}")
    return "\n".join(lines)


def _interrupted(state: dict) -> int:
    """The one line after Ctrl-C; exit status 130."""
    ignore_further_interrupts()
    done = state.get("done")
    where = f"{state['out']}.parts" if "out" in state else "the store"
    stored = f"{done} of {state['total']} points are stored in {where}; " if done else ""
    print(f"{PROG}: interrupted; {stored}rerun the same command to resume", file=sys.stderr)
    return 130


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit code (2 for bad input, with one line on stderr;
    130 after Ctrl-C)."""
    state: dict = {}
    try:
        return run(argv, state)
    except (ValueError, NotImplementedError, ConnectionError, MissingExtraError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"{PROG}: error: {_option_names(msg, state.get('table', []))}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{PROG}: error: cannot write output: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted(state)
    except Exception as exc:  # a failed worker or chunk: one line, no traceback
        if caused_by_interrupt(exc):  # Ctrl-C inside compiled code
            return _interrupted(state)
        if os.environ.get("PLATOON_SWEEP_DEBUG"):
            raise
        msg = str(exc).splitlines()[0] if str(exc) else ""
        print(f"{PROG}: error: {type(exc).__name__}: {msg} (set PLATOON_SWEEP_DEBUG=1 for the "
              "traceback; finished chunks are stored, rerun to resume)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
