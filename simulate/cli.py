"""``ringsim``: run one ring-road experiment and print its summary.

Thin layer: parse, check, call :func:`simulate.simulate`, write, print. Everything is checked
before the run starts, and every problem is one line on stderr (:mod:`stability.command`):

* exit status 2, bad input: a value that is not a finite number (``--T nan``), out of range, or
  inconsistent with another (``--N 1000`` with 120 vehicles); an option that would have no
  effect (``--p`` without the two-way connection, communication delays without connected
  platoons, ``--acc-max`` with ``--no-cap``, ``--plot-format`` without ``--plot``, ``--N`` with
  ``--arrangement``) or that the ``--scenario`` already sets; an initial state with overlapping
  vehicles; an output path that is not a writable ``.npz`` file (or figure prefix); work beyond
  the limits of :mod:`simulate.limits` (``--force`` runs it anyway); in ``--linear`` mode, a time
  step beyond the explicit scheme's stability limit (:mod:`simulate.scheme`; ``--force`` runs
  it anyway; with the nonlinear modifications on it is a warning line on stderr);
* a warning line on stderr (the run goes ahead) when the ring is linearly stable but some
  Fourier mode is damped by less than the scheme's growth-rate bias ``dt omega^2 / 4``
  (:func:`simulate.scheme.growth_bias`): whether the run settles may then depend on ``dt``;
* exit status 1: the run ended early because its state stopped being finite (the summary is
  still printed, with ``"finite": false`` and ``nonfinite_time``, and the files are written);
* exit status 130: Ctrl-C.

Outputs are all or nothing (:func:`stability.io.atomic_outputs`): the ``--out`` file and the
``--plot`` figures are written to temporary files beside their targets and renamed into place
only once all of them are complete, so a failed or interrupted run leaves every target as it
was (absent, or its previous content) and no temporary file.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Sequence
from dataclasses import replace

from stability.command import EXIT_FAILED, EXIT_OK, CommandParser, finite_float, float_or_inf, run_command, version

__all__ = ["main", "build_parser", "config_from_args", "add_nonlinear_options", "nonlinear_modifications"]

PROG = "ringsim"

def _defaults() -> dict:
    """Defaults of the options whose explicit use is checked (they are ``None`` when not given):
    the schema's, with the paper's Section 4 setup where it differs from the maps'."""
    from stability.options import OPTIONS

    names = ("p", "delay", "delay_target", "reaction_delay", "acc_max", "a_brake", "tau_safe")
    return {**{n: OPTIONS[n].default for n in names}, "model": "none", "N": 5,
            "delay_noise_scale": 0.2, "delay_noise_hold": 0.0, "plot_every": 6, "plot_format": "png"}


DEFAULTS = _defaults()

#: Options a ``--scenario`` sets (its model, arrangement and delays), with their flags.
SCENARIO_SETS = (("model", "--model"), ("N", "--N"), ("arrangement", "--arrangement"),
                 ("p", "--p"), ("delay", "--delay"), ("delay_bwd", "--delay-bwd"),
                 ("delay_target", "--delay-target"), ("reaction_delay", "--reaction-delay"),
                 ("delay_noise", "--delay-noise"), ("delay_noise_scale", "--delay-noise-scale"),
                 ("delay_noise_hold", "--delay-noise-hold"))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (defaults: the paper's Section 4; options from
    :data:`stability.options.OPTIONS`)."""
    from stability.options import (
        FIGURE_FORMATS,
        OPTIONS,
        add_format,
        add_option,
        add_ovf,
        add_quiet,
        add_vehicle_options,
    )

    num = finite_float
    D = DEFAULTS
    p = CommandParser(prog=PROG, description="Ring-road simulation of multi-platoon car-following "
                      "models (defaults: the paper's Section 4 setup).",
                      epilog="Exit status: 0 done; 1 the state became non-finite (summary printed); "
                             "2 bad input or refused work; 130 interrupted.")
    g = p.add_argument_group("model")
    add_option(g, "model", default=None, shown_default=D["model"])
    add_option(g, "N", type=int, default=None, shown_default=D["N"])
    add_option(g, "arrangement")
    g.add_argument("--scenario", help="one of the paper's scenarios (see --list-scenarios); "
                   "sets model, arrangement and delays (those options cannot be given with it)")
    g.add_argument("--list-scenarios", action="store_true", help="list the paper's scenarios and exit")
    add_option(g, "a", type=num)
    add_option(g, "p", type=num, default=None, shown_default=D["p"])
    add_option(g, "base", metavar="{ovm,fvdm,idm,FILE}")
    add_option(g, "base_param", action="append", default=[], metavar="NAME=VALUE")
    add_ovf(g)
    g = p.add_argument_group("heterogeneous vehicles", "every vehicle its own class, law and parameters "
                             "(the definition stabmap reads); values drawn per vehicle come from --seed")
    add_vehicle_options(g)
    g = p.add_argument_group("delays")
    add_option(g, "delay", type=num, default=None, shown_default=D["delay"], metavar="T")
    add_option(g, "delay_bwd", type=num, metavar="T")
    add_option(g, "delay_target", default=None, shown_default=D["delay_target"])
    add_option(g, "reaction_delay", type=num, default=None, shown_default=D["reaction_delay"], metavar="T")
    g.add_argument("--delay-noise", choices=("none", "uniform", "exponential"), default=None,
                   help="random part r_d of tau = tau_0 + r_d [none]")
    g.add_argument("--delay-noise-scale", type=num, default=None,
                   help="r_d ~ U(0, scale) or exponential with this mean, s [0.2]")
    g.add_argument("--delay-noise-hold", type=float_or_inf, default=None,
                   help="seconds a draw is held (0: every step, inf: once per run) [0]")
    g = p.add_argument_group("ring and run")
    add_option(g, "vehicles", type=int)
    add_option(g, "L", type=num)
    add_option(g, "T", type=num)
    add_option(g, "dt", type=num)
    g.add_argument("--integrator", choices=("euler", "rk4"), default="euler",
                   help="time-stepping scheme: the paper's modified Euler step (first order) or "
                        "classical RK4 with cubic Hermite history (fourth order, about 4x the work "
                        "per step; see docs/simulator-notes.md) [euler]")
    add_option(g, "seed", type=int, help=OPTIONS["seed"].help_text().replace(
        "seed of the initial perturbation and the delay noise",
        "seed of the initial perturbation, the delay noise and the per-vehicle draws of "
        "--hdv-param/--cav-param/--ring distributions"))
    g.add_argument("--perturbation", type=num, default=2.5, help="position perturbation amplitude, m [2.5]")
    g.add_argument("--speed-perturbation", type=num, default=2.5, help="speed perturbation amplitude, m/s [2.5]")
    g.add_argument("--mode", type=int, default=None, help="perturb along Fourier mode K instead of at random")
    g.add_argument("--force", action="store_true",
                   help="run work beyond the size limits (about 1e10 vehicle-steps or 4 GiB), or a "
                        "--linear run with a time step beyond the scheme's stability limit")
    add_nonlinear_options(p.add_argument_group("nonlinear modifications"))
    g = p.add_argument_group("output")
    g.add_argument("--save-interval", type=num, default=1.0, help="seconds between stored frames [1]")
    g.add_argument("--settle-tol", type=num, default=0.1, help="headway spread tolerance for 'settled', m [0.1]")
    g.add_argument("--out", help="write trajectories and parameters to this .npz file")
    g.add_argument("--plot", metavar="PREFIX", help="write PREFIX-headways, PREFIX-speeds, PREFIX-spacetime figures")
    g.add_argument("--plot-every", type=int, default=None, help="headway figure: every K-th vehicle [6]")
    g.add_argument("--plot-format", default=None, choices=FIGURE_FORMATS, help="figure format [png]")
    add_format(g)
    add_quiet(g, legacy_no_progress=True)
    g.add_argument("--backend", choices=("numba", "python"), default="numba", help="time-stepping kernel [numba]")
    return p


def add_nonlinear_options(group) -> None:
    """The paper's nonlinear modifications as options (``ringsim``, ``platoon-branches``): their
    values and the switches that turn them off (:func:`nonlinear_modifications` reads them)."""
    from stability.options import add_option

    for name in ("acc_max", "a_brake", "tau_safe"):
        add_option(group, name, type=finite_float, default=None, shown_default=DEFAULTS[name])
    add_option(group, "vehicle_length", type=finite_float)
    group.add_argument("--no-cap", action="store_true", help="no maximum-acceleration cap")
    group.add_argument("--no-braking", action="store_true", help="no emergency braking")
    group.add_argument("--allow-negative-speed", action="store_true", help="do not clip speeds at 0")
    group.add_argument("--linear", action="store_true", help="all three modifications off")


def nonlinear_modifications(args: argparse.Namespace) -> dict[str, object]:
    """:class:`~simulate.RingConfig` keywords of the options of :func:`add_nonlinear_options`.

    Raises
    ------
    ValueError
        One line, for a value that its switch turns off (``--acc-max`` with ``--no-cap`` ...).
    """
    linear = args.linear
    cap = not (linear or args.no_cap)
    braking = not (linear or args.no_braking)
    for name, flag, on, switch in (("acc_max", "--acc-max", cap, "--no-cap"),
                                   ("a_brake", "--a-brake", braking, "--no-braking"),
                                   ("tau_safe", "--tau-safe", braking, "--no-braking")):
        if _given(args, name) and not on:
            raise ValueError(f"{flag} has no effect with {'--linear' if linear else switch}")
    return dict(a_max=_value(args, "acc_max"), a_brake=_value(args, "a_brake"), tau_safe=_value(args, "tau_safe"),
                vehicle_length=args.vehicle_length, cap_acceleration=cap, emergency_braking=braking,
                nonnegative_speed=not (linear or args.allow_negative_speed))


def _given(args: argparse.Namespace, name: str) -> bool:
    return getattr(args, name, None) is not None


def _value(args: argparse.Namespace, name: str):
    val = getattr(args, name, None)
    return DEFAULTS.get(name) if val is None else val


def config_from_args(args: argparse.Namespace):
    """The :class:`~simulate.RingConfig` the arguments describe.

    Raises
    ------
    ValueError
        One line naming the option, for an invalid value, an option without effect (see the
        module docstring) or one that the ``--scenario`` sets.
    """
    from stability import Arrangement, CosineOVF, PlatoonModel, parse_arrangement
    from stability.model_parameters import unused_model_options
    from stability.models import resolve_base

    from .config import DelayNoise, Perturbation, RingConfig
    from .scenarios import scenario

    if _given(args, "N") and _given(args, "arrangement"):
        raise ValueError("give either --N or --arrangement, not both")
    base = resolve_base(args.base, args.base_param, None if args.ovf is None else CosineOVF(*args.ovf))
    if args.scenario:
        sc = scenario(args.scenario)
        for name, flag in SCENARIO_SETS:
            if _given(args, name):
                raise ValueError(f"--scenario {args.scenario} sets the model, arrangement and delays: "
                                 f"{flag} cannot be given with it (drop {flag}, or drop --scenario "
                                 "and give the model yourself)")
        model, arrangement, noise = replace(sc.model, base=base), sc.arrangement, sc.delay_noise
    else:
        arrangement = (parse_arrangement(args.arrangement) if args.arrangement
                       else Arrangement.uniform(_value(args, "N")))
        model = PlatoonModel(_value(args, "model"), base=base, p=_value(args, "p"),
                             delay=_value(args, "delay"), delay_bwd=args.delay_bwd,
                             delay_target=_value(args, "delay_target"),
                             reaction_delay=_value(args, "reaction_delay"))
        kind = args.delay_noise
        noise = None
        if kind not in (None, "none"):
            noise = DelayNoise(kind, _value(args, "delay_noise_scale"), _value(args, "delay_noise_hold"))
        else:
            for name, flag in (("delay_noise_scale", "--delay-noise-scale"),
                               ("delay_noise_hold", "--delay-noise-hold")):
                if _given(args, name):
                    raise ValueError(f"{flag} has no effect without --delay-noise uniform or exponential")
        unused = unused_model_options(model, arrangement, noise is not None)
        for name, flag in (("p", "--p"), ("delay", "--delay"), ("delay_bwd", "--delay-bwd"),
                           ("delay_noise", "--delay-noise"), ("delay_target", "--delay-target")):
            if _given(args, name) and name in unused and not (name == "delay_noise" and noise is None):
                raise ValueError(f"{flag} has no effect: {unused[name]}")
    vehicle_ring, arrangement = _vehicle_ring(args, arrangement)
    modifications = nonlinear_modifications(args)
    try:
        return RingConfig(
            model=model, arrangement=arrangement, vehicles=args.vehicles, L=args.L, T=args.T, dt=args.dt,
            a=args.a, **modifications,  # type: ignore[arg-type]
            perturbation=Perturbation(args.perturbation, args.speed_perturbation, args.mode),
            delay_noise=noise, seed=args.seed, save_interval=args.save_interval,
            settle_tol=args.settle_tol, vehicle_ring=vehicle_ring, integrator=args.integrator,
        )
    except ValueError as exc:
        raise ValueError(_with_flag(str(exc))) from None


def _vehicle_ring(args: argparse.Namespace, arrangement):
    """The heterogeneous ring of ``--hdv-param/--cav-param/--hdv-base/--cav-base/--ring`` and the
    arrangement the run then has, or ``(None, arrangement)``.

    As in ``stabmap``: a ring whose values are drawn (or given row by row) is the whole ring,
    every vehicle drawn on its own with ``--seed``; otherwise the cell repeats.
    """
    from stability.vehicles import vehicle_ring

    if args.ring is not None:
        for name, flag in (("N", "--N"), ("arrangement", "--arrangement"), ("scenario", "--scenario")):
            if getattr(args, name, None):
                raise ValueError(f"--ring gives the arrangement: {flag} cannot be given with it")
    seed = 0 if args.seed is None else args.seed
    ring = vehicle_ring(arrangement, args.base, args.base_param, args.ovf, args.hdv_param, args.cav_param,
                        args.hdv_base, args.cav_base, args.ring, seed)
    if ring is None:
        return None, arrangement
    for cls, flags in (("hdv", ("hdv_param", "hdv_base")), ("cav", ("cav_param", "cav_base"))):
        used = [f"--{f.replace('_', '-')}" for f in flags if getattr(args, f)]
        if used and not (ring.classes == cls).any():
            raise ValueError(f"{used[0]} has no effect: the ring ({ring.arrangement.label}) has no "
                             f"{cls.upper()}s")
    M, n = args.vehicles, ring.size
    if M % n:
        where = f"the ring file has {n} vehicles" if args.ring else f"the cell has {n} vehicles"
        raise ValueError(f"--vehicles {M}: {where}, which does not divide {M}")
    if ring.rows is not None and M != n:
        raise ValueError(f"--vehicles {M}: the ring file gives {n} vehicles one by one (use --vehicles {n})")
    if ring.random and M != n:
        ring = ring.repeated(M // n)  # the whole ring, every vehicle drawn on its own
    return ring, ring.arrangement


#: RingConfig messages about one field that do not start with ``require FIELD``, and the flag.
_MESSAGE_FLAGS = (
    ("vehicle count ", "--vehicles"), ("position perturbation ", "--perturbation"),
    ("speed perturbation ", "--speed-perturbation"), ("perturbation mode ", "--mode"),
    ("delay noise scale ", "--delay-noise-scale"), ("delay noise hold ", "--delay-noise-hold"),
    ("seed ", "--seed"), ("save interval ", "--save-interval"),
)


def _with_flag(message: str) -> str:
    """A configuration message about one field, prefixed with the flag that sets it (the
    schema's flag for ``require FIELD ...``).

    Examples
    --------
    >>> _with_flag("require a_max > 0, got -1.0")
    '--acc-max: require a_max > 0, got -1.0'
    >>> _with_flag("require settle_tol > 0, got 0")
    '--settle-tol: require settle_tol > 0, got 0'
    >>> _with_flag("ring too short: ...")
    'ring too short: ...'
    """
    from stability.options import OPTIONS

    field = re.match(r"require (\w+) ", message)
    if field:
        name = "acc_max" if field[1] == "a_max" else field[1]  # RingConfig.a_max is --acc-max
        flag = OPTIONS[name].flag if name in OPTIONS else "--" + name.replace("_", "-")
        return f"{flag}: {message}"
    for start, flag in _MESSAGE_FLAGS:
        if message.startswith(start):
            return f"{flag}: {message}"
    return message


def _text(result) -> str:
    m = result.metrics
    cfg = result.config
    lines = [
        f"model        {cfg.model.label}",
        *([f"vehicles     {_classes_line(cfg)}"] if cfg.vehicle_definition is not None else []),
        f"arrangement  {cfg.arrangement.label} x {cfg.cells} ({cfg.vehicles} vehicles, L = {cfg.L:g} m, "
        f"h = {cfg.headway:g} m, V = {result.eq_speed:g} m/s)",
        f"run          T = {cfg.T:g} s, dt = {cfg.dt:g} s{', RK4' if cfg.integrator == 'rk4' else ''}, "
        f"seed {result.seed}",
        f"settled      {f'yes, at {m.settling_time:.1f} s' if m.settled else 'no'} "
        f"(spread tolerance {cfg.settle_tol:g} m)",
        f"final        headway std {m.final_headway_std:.4g} m, spread {m.final_spread:.4g} m",
        f"speed        min {m.min_speed:.4g} m/s, max {m.max_speed:.4g} m/s",
        f"safety       {m.braking_events} emergency-braking episodes ({m.vehicles_braked} vehicles, "
        f"{m.braking_time:.4g} vehicle-s), {m.collisions} collisions, min headway {m.min_headway:.4g} m",
        f"waves        {m.jams} jams at T, wave speed {_kmh(m.wave_speed_kmh)}, "
        f"{100 * m.stopped_fraction:.3g} % of vehicle-time stopped (< 1 m/s)",
        f"last window  {m.window_start:g}-{cfg.T:g} s: mean speed {m.mean_speed:.4g} m/s (std "
        f"{m.speed_std:.3g}), flow {m.mean_flow:.4g} veh/h",
    ]
    if not m.finite:
        lines.append(f"warning      the state became non-finite at t = {m.nonfinite_time:g} s: "
                     "the run ended there")
    return "\n".join(lines)


def _classes_line(cfg) -> str:
    """The classes of a heterogeneous run, in one line."""
    info = cfg.to_dict()["vehicle_ring"]
    parts = [f"{c.upper()} x {info['classes'][c]}: {info[c]}" for c in ("hdv", "cav") if info["classes"][c]]
    return "; ".join(parts) + f" ({info['laws']} distinct laws, seed {info['seed']})"


def vehicles_summary(cfg) -> dict | None:
    """The ``"vehicles"`` object of a heterogeneous run's JSON summary (the keys of
    ``stabmap``'s, with the class counts and ranges of ``a``), or ``None``."""
    vd = cfg.vehicle_definition
    if vd is None:
        return None
    info = cfg.to_dict()["vehicle_ring"]
    return {"hdv": info["hdv"], "cav": info["cav"], "seed": info["seed"], "count": cfg.vehicles,
            "classes": info["classes"], "laws": info["laws"], "a": info["a"]}


def _kmh(speed: float) -> str:
    return "- (no wave)" if not math.isfinite(speed) else f"{speed:.3g} km/h"


def _check_outputs(args) -> list:
    """The output files (checked; before any work)."""
    from stability.io import check_output_path

    from .plot import figure_paths
    from .result import NPZ_SUFFIXES

    paths = []
    if args.out is not None:
        paths.append(check_output_path(args.out, NPZ_SUFFIXES))
    if args.plot is not None:
        paths += figure_paths(args.plot, _value(args, "plot_format"))
    return paths


def _write_outputs(args, result) -> None:
    """The ``--out`` file and the figures, all or nothing (see the module docstring)."""
    from stability.io import atomic_outputs

    from .result import NPZ_SUFFIXES

    paths = _check_outputs(args)
    if not paths:
        return
    fmt = _value(args, "plot_format")
    checks = ([NPZ_SUFFIXES] if args.out is not None else []) + \
        ([(f".{fmt}",)] * 3 if args.plot is not None else [])
    with atomic_outputs(paths, suffix_checks=checks) as tmps:
        if args.out is not None:
            with open(tmps.pop(0), "wb") as fh:
                result.to_npz(fh)
        if args.plot is not None:
            import matplotlib

            matplotlib.use("Agg", force=False)
            import matplotlib.pyplot as plt

            from .plot import panel_figures

            for (_, fig), tmp in zip(panel_figures(result, _value(args, "plot_every")), tmps):
                try:
                    fig.savefig(tmp, format=fmt, dpi=120)
                finally:
                    plt.close(fig)


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.list_scenarios:
        from .scenarios import paper_scenarios

        for name, sc in paper_scenarios().items():
            print(f"{name:22s} {sc.description}")
        return EXIT_OK
    if args.plot is None:
        for name, flag in (("plot_every", "--plot-every"), ("plot_format", "--plot-format")):
            if _given(args, name):
                raise ValueError(f"{flag} has no effect without --plot")
    if _value(args, "plot_every") < 1:
        raise ValueError(f"--plot-every {args.plot_every}: expected an integer >= 1")
    _check_outputs(args)
    cfg = config_from_args(args)
    from stability.models import validate_law

    if cfg.vehicle_definition is None:  # (a heterogeneous ring: its equilibrium checks every law)
        validate_law(cfg.model.base, [cfg.headway])  # a law that cannot be linearized or has no steady state

    from .limits import check_workload
    from .progress import Progress
    from .ring import initial_state, simulate
    from .scheme import growth_bias, step_limit

    check_workload(cfg, force=args.force)
    if cfg.seed is not None:
        initial_state(cfg)  # overlapping vehicles, no steady state: refused before the run
    limit = step_limit(cfg)
    if not limit.stable:
        linear = not (cfg.cap_acceleration or cfg.emergency_braking or cfg.nonnegative_speed)
        if linear and not args.force:
            raise ValueError(f"{limit.message()} (refused with --linear: nothing bounds the error; "
                             "--force runs it anyway)")
        print(f"{PROG}: warning: {limit.message()}", file=sys.stderr)
    else:
        bias = _growth_bias(cfg, growth_bias)
        if bias is not None and bias.verdict_may_depend_on_dt:
            print(f"{PROG}: warning: {bias.message()}", file=sys.stderr)

    progress = None if args.quiet else Progress(PROG)
    try:
        result = simulate(cfg, backend=args.backend, progress=progress)
    finally:
        if progress is not None:
            progress.close()
    _write_outputs(args, result)
    if args.format == "json":
        out = {"version": version(), **result.summary()}
        classes = vehicles_summary(result.config)
        if classes is not None:
            out["vehicles"] = classes
        out["parameters"] = _finite(result.parameters())
        print(json.dumps(out, allow_nan=False))
    else:
        print(_text(result))
    if not result.metrics.finite:
        print(f"{PROG}: error: the state became non-finite (NaN or infinity) at t = "
              f"{result.metrics.nonfinite_time:g} s; the run ended there and the summary says "
              "\"finite\": false (a smaller --dt may help)", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _growth_bias(cfg, estimate):
    """The scheme's bias per mode, or ``None`` when the engine cannot give the roots (the run
    goes ahead without the warning)."""
    import numpy as np

    try:
        return estimate(cfg)
    except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError):
        return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ringsim``; returns the exit status (see the module docstring)."""
    return run_command(PROG, _run, argv)


def _finite(obj):
    """Non-finite floats as strings (``"inf"``), for strict JSON."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    return obj


if __name__ == "__main__":
    raise SystemExit(main())
