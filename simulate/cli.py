"""``ringsim``: run one ring-road experiment and print its summary.

Thin layer: parse, call :func:`simulate.simulate`, print; every input error is one line on
stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Sequence

__all__ = ["main", "build_parser", "config_from_args"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit code 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def _floats3(text: str) -> tuple[float, float, float]:
    parts = [p for p in text.replace(" ", "").split(",") if p]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected h_s,h_f,v_f (three numbers), got {text!r}")
    try:
        return tuple(float(p) for p in parts)  # type: ignore[return-value]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three numbers, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (defaults: the paper's Section 4)."""
    from stability import CONNECTIONS

    p = _Parser(prog="ringsim", description="Ring-road simulation of multi-platoon car-following "
                "models (defaults: the paper's Section 4 setup).")
    g = p.add_argument_group("model")
    g.add_argument("--model", choices=CONNECTIONS, default="none",
                   help="connection between platoons (ovm: all HDVs) [none]")
    g.add_argument("--N", type=int, default=5, help="platoon size (uniform platoons) [5]")
    g.add_argument("--arrangement", help="cell of platoons, front to back, e.g. '6,1,1' or '6x15,1x30' "
                   "(1 = HDV); overrides --N")
    g.add_argument("--scenario", help="one of the paper's scenarios (see --list-scenarios); "
                   "sets model, arrangement and delays")
    g.add_argument("--list-scenarios", action="store_true", help="list the paper's scenarios and exit")
    g.add_argument("--a", type=float, default=0.6, help="sensitivity a, 1/s [0.6]")
    g.add_argument("--p", type=float, default=0.3, help="smoothing factor p (two-way) [0.3]")
    g.add_argument("--base", default="ovm", metavar="{ovm,fvdm,idm,FILE}",
                   help="base car-following law: OVM, full velocity difference model, intelligent "
                        "driver model, or a model file (.toml or .py; see docs/own-model.md) [ovm]")
    g.add_argument("--base-param", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter of the base law, e.g. T=1.2 (repeatable)")
    g.add_argument("--ovf", type=_floats3, default=None, metavar="HS,HF,VF",
                   help="cosine OVF of the OVM/FVDM: h_s, h_f (m), v_f (m/s) [7,37,20]")
    g = p.add_argument_group("delays")
    g.add_argument("--delay", type=float, default=None, help="forward communication delay tau_f, s [0]")
    g.add_argument("--delay-bwd", type=float, default=None, help="backward delay tau_b, s [= --delay]")
    g.add_argument("--delay-target", choices=("headway", "remote"), default="headway",
                   help="delay the whole headway (paper) or the remote vehicle only [headway]")
    g.add_argument("--reaction-delay", type=float, default=0.0, help="reaction time tau_r, s [0]")
    g.add_argument("--delay-noise", choices=("none", "uniform", "exponential"), default=None,
                   help="random part r_d of t_d = t0 + r_d [none]")
    g.add_argument("--delay-noise-scale", type=float, default=0.2,
                   help="r_d ~ U(0, scale) or exponential with this mean, s [0.2]")
    g.add_argument("--delay-noise-hold", type=float, default=0.0,
                   help="seconds a draw is held (0: every step, inf: once per run) [0]")
    g = p.add_argument_group("ring and run")
    g.add_argument("--vehicles", type=int, default=120, help="vehicles on the ring [120]")
    g.add_argument("--L", type=float, default=2640.0, help="ring length, m [2640]")
    g.add_argument("--T", type=float, default=4000.0, help="duration, s [4000]")
    g.add_argument("--dt", type=float, default=0.1, help="time step, s [0.1]")
    g.add_argument("--seed", type=int, default=0, help="seed of the initial perturbation and delay noise [0]")
    g.add_argument("--perturbation", type=float, default=2.5, help="position perturbation amplitude, m [2.5]")
    g.add_argument("--speed-perturbation", type=float, default=2.5, help="speed perturbation amplitude, m/s [2.5]")
    g.add_argument("--mode", type=int, default=None, help="perturb along Fourier mode K instead of at random")
    g = p.add_argument_group("nonlinear modifications")
    g.add_argument("--a-max", type=float, default=3.0, help="maximum acceleration a_m, m/s^2 [3]")
    g.add_argument("--a-brake", type=float, default=-8.0, help="emergency braking a_b, m/s^2 [-8]")
    g.add_argument("--tau-safe", type=float, default=4.0, help="safety time headway of h_m, s [4]")
    g.add_argument("--length", type=float, default=5.0, help="vehicle length l, m [5]")
    g.add_argument("--no-cap", action="store_true", help="no maximum-acceleration cap")
    g.add_argument("--no-braking", action="store_true", help="no emergency braking")
    g.add_argument("--allow-negative-speed", action="store_true", help="do not clip speeds at 0")
    g.add_argument("--linear", action="store_true", help="all three modifications off")
    g = p.add_argument_group("output")
    g.add_argument("--save-interval", type=float, default=1.0, help="seconds between stored frames [1]")
    g.add_argument("--settle-tol", type=float, default=0.1, help="headway spread tolerance for 'settled', m [0.1]")
    g.add_argument("--out", help="write trajectories and parameters to this .npz file")
    g.add_argument("--plot", metavar="PREFIX", help="write PREFIX-headways, PREFIX-speeds, PREFIX-spacetime figures")
    g.add_argument("--plot-every", type=int, default=6, help="headway figure: every K-th vehicle [6]")
    g.add_argument("--plot-format", default="png", choices=("png", "pdf", "svg"), help="figure format [png]")
    g.add_argument("--format", choices=("text", "json"), default="text", help="summary format [text]")
    g.add_argument("--no-progress", action="store_true", help="no progress line")
    g.add_argument("--backend", choices=("numba", "python"), default="numba", help="time-stepping kernel [numba]")
    return p


def config_from_args(args: argparse.Namespace):
    """The :class:`~simulate.RingConfig` the arguments describe (``ValueError`` if invalid)."""
    from stability import Arrangement, CosineOVF, PlatoonModel, parse_arrangement
    from stability.models import resolve_base

    from .config import DelayNoise, Perturbation, RingConfig
    from .scenarios import scenario

    base = resolve_base(args.base, args.base_param, None if args.ovf is None else CosineOVF(*args.ovf))
    noise_kind = args.delay_noise
    if args.scenario:
        sc = scenario(args.scenario)
        connection, arrangement = sc.model.connection, sc.arrangement
        delay = sc.model.delay if args.delay is None else args.delay
        if noise_kind is None and sc.delay_noise is not None:
            noise_kind = sc.delay_noise.kind
    else:
        connection = args.model
        arrangement = parse_arrangement(args.arrangement) if args.arrangement else Arrangement.uniform(args.N)
        delay = 0.0 if args.delay is None else args.delay
    for name in ("delay_bwd", "reaction_delay", "delay_noise_scale"):
        val = getattr(args, name)
        if val is not None and not val >= 0:
            raise ValueError(f"{name.replace('_', ' ')} must be >= 0 s, got {val:g}")
    if not delay >= 0:
        raise ValueError(f"delay must be >= 0 s, got {delay:g}")
    model = PlatoonModel(connection, base=base, p=args.p, delay=delay, delay_bwd=args.delay_bwd,
                         delay_target=args.delay_target, reaction_delay=args.reaction_delay)
    noise = None
    if noise_kind not in (None, "none"):
        noise = DelayNoise(noise_kind, args.delay_noise_scale, args.delay_noise_hold)
    linear = args.linear
    return RingConfig(
        model=model, arrangement=arrangement, vehicles=args.vehicles, L=args.L, T=args.T, dt=args.dt,
        a=args.a, a_max=args.a_max, a_brake=args.a_brake, tau_safe=args.tau_safe,
        vehicle_length=args.length, cap_acceleration=not (linear or args.no_cap),
        emergency_braking=not (linear or args.no_braking),
        nonnegative_speed=not (linear or args.allow_negative_speed),
        perturbation=Perturbation(args.perturbation, args.speed_perturbation, args.mode),
        delay_noise=noise, seed=args.seed, save_interval=args.save_interval,
        settle_tol=args.settle_tol,
    )


def _text(result) -> str:
    m = result.metrics
    cfg = result.config
    lines = [
        f"model        {cfg.model.label}",
        f"arrangement  {cfg.arrangement.label} x {cfg.cells} ({cfg.vehicles} vehicles, L = {cfg.L:g} m, "
        f"h = {cfg.headway:g} m, V = {result.eq_speed:g} m/s)",
        f"run          T = {cfg.T:g} s, dt = {cfg.dt:g} s, seed {result.seed}",
        f"settled      {'yes, at %.1f s' % m.settling_time if m.settled else 'no'} (spread tolerance {cfg.settle_tol:g} m)",
        f"final        headway std {m.final_headway_std:.4g} m, spread {m.final_spread:.4g} m",
        f"speed        min {m.min_speed:.4g} m/s, max {m.max_speed:.4g} m/s",
        f"safety       {m.braking_events} emergency-braking events, {m.collisions} collisions, "
        f"min headway {m.min_headway:.4g} m",
    ]
    if not m.finite:
        lines.append("warning      the state became non-finite")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ringsim``; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.plot_every < 1:
        print("ringsim: error: --plot-every must be >= 1", file=sys.stderr)
        return 2
    if args.list_scenarios:
        from .scenarios import paper_scenarios

        for name, sc in paper_scenarios().items():
            print(f"{name:22s} {sc.description}")
        return 0
    try:
        cfg = config_from_args(args)
    except ValueError as exc:
        print(f"ringsim: error: {exc}", file=sys.stderr)
        return 2
    from .progress import Progress
    from .ring import simulate

    progress = None if args.no_progress else Progress("ringsim")
    try:
        result = simulate(cfg, backend=args.backend, progress=progress)
    except ValueError as exc:
        print(f"ringsim: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if progress is not None:
            progress.close()
    try:
        if args.out:
            result.save(args.out)
        if args.plot:
            from .plot import save_figures

            save_figures(result, args.plot, args.plot_format, every=args.plot_every)
    except OSError as exc:
        print(f"ringsim: error: cannot write output: {exc}", file=sys.stderr)
        return 2
    if args.format == "json":
        out = result.summary()
        out["parameters"] = _finite(result.parameters())
        print(json.dumps(out, allow_nan=False))
    else:
        print(_text(result))
    return 0


def _finite(obj):
    """Non-finite floats as strings (``"inf"``), for strict JSON."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    return obj


if __name__ == "__main__":
    raise SystemExit(main())
