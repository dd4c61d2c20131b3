"""Regenerate every figure of the paper, and summarise every simulation scenario beside its
linear prediction: ``platoon-reproduce OUTDIR [--quick]``.

Figures (PNG, each titled with its parameters):

* ``ch3_f1``: the cosine OVF ``(7, 37, 20)`` and the fundamental diagram ``q = V(1/rho) rho``;
* ``stabplot1``-``stabplot3``: exact continuum neutral curves (:func:`stability.maps.stability_map`)
  with the printed theorems dashed (:func:`stability.plot.plot_stability_maps`): no connection
  ``N = 2..6``; front connection ``N = 2..6``; two-way ``N = 4``, ``p = 0.3``,
  ``t_d = 0, 0.35, 0.8, 1.2, 1.6`` s (the paper's panels);
* ``sim1-1-1h``/``v``, ``sim1-1-2h``, ``sim1-2-1h``/``v``, ``sim1-2-2``, ``sim2-1-1h``,
  ``sim2-2-1h``: headways (every 6th vehicle, the paper's window) and speed envelopes of the
  paper's scenarios (:func:`simulate.scenarios.paper_scenarios`), seed 0.

``summary.txt`` / ``summary.json``: for each scenario and several seeds, settled or not, the
settling time and the final spread, next to ``max Re lambda`` of the same 120-vehicle ring
(constant part ``t0`` of a random delay) and the paper's statement. ``--quick`` shortens the
runs (``T = 400`` s) and coarsens the maps, for CI.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from stability import LinearRing
from stability.command import CommandParser, run_command, version
from stability.io import atomic_output, atomic_write, check_output_path
from stability.roots import rightmost_root, ring_modes

from .ring import simulate_ensemble
from .scenarios import Scenario, paper_scenarios

__all__ = ["FIGURES", "PAPER_STATEMENTS", "ScenarioRow", "linear_prediction", "scenario_summary",
           "format_summary", "figure_ch3_f1", "figure_stability_maps", "figure_simulation",
           "output_files", "check_outdir", "reproduce", "main"]

#: Simulation figures of the paper: name -> (scenarios, panels).
FIGURES: dict[str, tuple[tuple[str, ...], str]] = {
    "sim1-1-1h": (("none-N2", "none-N3", "none-N4", "none-N5"), "headways"),
    "sim1-1-1v": (("none-N2", "none-N3", "none-N4", "none-N5"), "speeds"),
    "sim1-1-2h": (("front-N2", "front-N3", "front-N4", "twoway-N2"), "headways"),
    "sim1-2-1h": (("twoway-N4-td0.35", "twoway-N4-td0.8", "twoway-N4-td1.2", "twoway-N4-td1.6"), "headways"),
    "sim1-2-1v": (("twoway-N4-td0.35", "twoway-N4-td0.8", "twoway-N4-td1.2", "twoway-N4-td1.6"), "speeds"),
    "sim1-2-2": (("twoway-N4-td0.6+rd", "twoway-N4-td1+rd"), "both"),
    "sim2-1-1h": (("segregated-N6-h30", "segregated-N6-h36", "segregated-N8-h32", "segregated-N8-h40"), "headways"),
    "sim2-2-1h": (("evenly-N6-k2", "evenly-N6-k3", "evenly-N8-k5", "evenly-N8-k6"), "headways"),
}

#: What the paper states about each scenario (Section 4).
PAPER_STATEMENTS = {
    "none-N2": "not stable", "none-N3": "not stable", "none-N4": "not stable",
    "none-N5": "stabilized ('N=5 is already stabilized')",
    "front-N2": "not stable", "front-N3": "not stable", "front-N4": "equilibrium ('four CAVs')",
    "twoway-N2": "equilibrium ('two CAVs')",
    "twoway-N4-td0.35": "delay degrades stability", "twoway-N4-td0.8": "delay degrades stability",
    "twoway-N4-td1.2": "delay degrades stability", "twoway-N4-td1.6": "variance grows exponentially with delay",
    "twoway-N4-td0.6+rd": "noise negligible/marginal", "twoway-N4-td1+rd": "noise negligible/marginal",
    "segregated-N6-h30": "stable (up to 30 HDVs)", "segregated-N6-h36": "not stable",
    "segregated-N8-h32": "stable (32 HDVs)", "segregated-N8-h40": "'nearly stable'",
    "evenly-N6-k2": "stable (up to 30 HDVs)", "evenly-N6-k3": "not stable",
    "evenly-N8-k5": "stable (up to 48 HDVs)", "evenly-N8-k6": "stable (up to 48 HDVs)",
}


@dataclass(frozen=True)
class ScenarioRow:
    """Outcome of one scenario over several seeds, beside its linear prediction."""

    name: str
    figure: str
    growth_rate: float
    seeds: int
    settled: int
    settling_time_median: float | None
    final_spread_max: float
    collisions: int
    paper: str
    T: float


def linear_prediction(sc: Scenario, vehicles: int = 120, h: float = 22.0, a: float = 0.6) -> float:
    """``max Re lambda`` (1/s) of the scenario's ring (constant delays; a random delay's
    constant part ``t0``)."""
    arr = sc.arrangement
    if arr.size == vehicles and sc.model.tau_f == 0 and sc.model.tau_b == 0:
        from stability.mixed import growth_rate  # whole-ring cell: dense Jacobian is faster

        return growth_rate(sc.model, arr, h, a)
    ring = LinearRing(sc.model, arr)
    return rightmost_root(ring, h, a, ring_modes(vehicles // arr.size)).growth_rate


def _figure_of(name: str) -> str:
    return ", ".join(f for f, (names, _) in FIGURES.items() if name in names)


def scenario_summary(names: Sequence[str] | None = None, seeds: Sequence[int] = (0, 1, 2),
                     T: float = 4000.0) -> list[ScenarioRow]:
    """Run every scenario (``len(seeds)`` seeds, the paper's setup otherwise) and tabulate."""
    scs = paper_scenarios()
    names = list(names or scs)
    cfgs = [scs[n].config(T=T, seed=s, save_interval=None) for n in names for s in seeds]
    res = simulate_ensemble(cfgs)
    rows = []
    k = len(seeds)
    for i, n in enumerate(names):
        ms = [r.metrics for r in res[i * k:(i + 1) * k]]
        times = [m.settling_time for m in ms if m.settled and m.settling_time is not None]
        rows.append(ScenarioRow(n, _figure_of(n), linear_prediction(scs[n]), k, sum(m.settled for m in ms),
                                float(np.median(times)) if times else None,
                                float(max(m.final_spread for m in ms)), int(sum(m.collisions for m in ms)),
                                PAPER_STATEMENTS.get(n, ""), float(T)))
    return rows


def format_summary(rows: Sequence[ScenarioRow]) -> str:
    """The scenario rows as a fixed-width text table."""
    head = (f"{'scenario':<20} {'figure':<20} {'maxRe lambda':>12} {'settled':>8} {'t_settle':>9} "
            f"{'spread (m)':>10} {'coll':>5}  paper")
    lines = [head, "-" * len(head)]
    for r in rows:
        ts = "-" if r.settling_time_median is None else f"{r.settling_time_median:.0f}"
        lines.append(f"{r.name:<20} {r.figure:<20} {r.growth_rate:12.3e} {r.settled:>4}/{r.seeds:<3} {ts:>9} "
                     f"{r.final_spread_max:10.3g} {r.collisions:>5}  {r.paper}")
    return "\n".join(lines)


# -- figures ---------------------------------------------------------------------------------
def figure_ch3_f1(path: Path) -> Path:
    """OVF and fundamental diagram (vehicle length 5 m)."""
    import matplotlib.pyplot as plt

    from stability import CosineOVF

    V = CosineOVF()
    h = np.linspace(0.0, 60.0, 601)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.5), constrained_layout=True)
    a1.plot(h, V(h))
    a1.set_xlabel("headway h (m)")
    a1.set_ylabel("V(h) (m/s)")
    rho = np.linspace(1e-4, 1 / 5.0, 400)  # density, veh/m, up to jam at the vehicle length
    a2.plot(rho * 1000, V(1 / rho) * rho * 3600)
    a2.set_xlabel("density (veh/km)")
    a2.set_ylabel("flow (veh/h)")
    fig.suptitle("Fig. ch3_f1: cosine OVF h_s=7 m, h_f=37 m, v_f=20 m/s; fundamental diagram q = rho V(1/rho)",
                 fontsize="small")
    _save(fig, path, dpi=110)
    return path


def figure_stability_maps(outdir: Path, quick: bool = False) -> list[Path]:
    """``stabplot1``-``stabplot3``: exact continuum boundaries, printed theorems dashed."""
    from stability import Arrangement, PlatoonModel
    from stability.maps import stability_map
    from stability.plot import plot_stability_maps

    hs = np.linspace(8.0, 36.0, 8 if quick else 29)
    tp = 16 if quick else 64
    specs = [
        ("stabplot1", "no connection", [(PlatoonModel("none"), N, (0.0,)) for N in range(2, 7)]),
        ("stabplot2", "front connection (p=0, t_d=0)", [(PlatoonModel("front"), N, (0.0,)) for N in range(2, 7)]),
        ("stabplot3", "two-way, N=4, p=0.3", [(PlatoonModel("twoway", p=0.3), 4, (td,))
                                               for td in (0.0, 0.35, 0.8, 1.2, 1.6)]),
    ]
    paths = []
    for name, title, items in specs:
        maps = [stability_map(model, Arrangement.uniform(N), delays=delays, headways=hs, theta_points=tp)
                for model, N, delays in items]
        ax = plot_stability_maps(maps,  # labelled in words ("platoons of 4", "delay 0.8 s")
                                 title=f"Fig. {name}: {title}; continuum, exact (solid), printed theorem (dashed)")
        path = outdir / f"{name}.png"
        _save(ax.figure, path, dpi=110)
        paths.append(path)
    return paths


def figure_simulation(name: str, results: dict, path: Path) -> Path:
    """One simulation figure of the paper from finished runs (scenario name -> result)."""
    import matplotlib.pyplot as plt

    from .plot import common_ylim, plot_headways, plot_speed_range

    names, panels = FIGURES[name]
    kinds = ["headways", "speeds"] if panels == "both" else [panels]
    fig, axes = plt.subplots(len(kinds), len(names), figsize=(3.6 * len(names), 3.0 * len(kinds)),
                             constrained_layout=True, squeeze=False)
    for j, n in enumerate(names):
        r = results[n]
        for i, kind in enumerate(kinds):
            ax = axes[i, j]
            if kind == "headways":
                plot_headways(r, ax, every=6)
            else:
                plot_speed_range(r, ax)
            m = r.metrics
            state = f"settled {m.settling_time:.0f} s" if m.settled else "not settled"
            ax.set_title(f"{n}\n{state}", fontsize="x-small")
    for i in range(len(kinds)):  # one y-scale per row: stable and unstable rings look different
        common_ylim(axes[i])
    c = results[names[0]].config
    noise = "" if c.delay_noise is None else \
        f"; r_d ~ {c.delay_noise.kind}(0, {c.delay_noise.scale:g} s), " + \
        ("redrawn every step" if c.delay_noise.hold == 0 else f"held {c.delay_noise.hold:g} s")
    fig.suptitle(f"Fig. {name}: {c.model.label}{noise}\n{c.vehicles} vehicles, L={c.L:g} m, a={c.a:g}, "
                 f"T={c.T:g} s, dt={c.dt:g} s, seed {c.seed}, perturbation "
                 f"U(-{c.perturbation.position:g}, {c.perturbation.position:g}) m and m/s;\n"
                 f"cap a_m={c.a_max:g}, braking a_b={c.a_brake:g}", fontsize="small")
    _save(fig, path, dpi=100)
    return path


def _save(fig, path: Path, dpi: int) -> None:
    """Write a PNG atomically (:func:`stability.io.atomic_output`) and close the figure."""
    import matplotlib.pyplot as plt

    try:
        with atomic_output(path, suffix_check=(".png",)) as tmp:
            fig.savefig(tmp, format="png", dpi=dpi)
    finally:
        plt.close(fig)


def output_files(outdir: str | Path) -> list[Path]:
    """Every file :func:`reproduce` writes into ``outdir``."""
    out = Path(outdir)
    names = ["ch3_f1", "stabplot1", "stabplot2", "stabplot3", *FIGURES]
    return [out / f"{n}.png" for n in names] + [out / "summary.txt", out / "summary.json"]


def check_outdir(outdir: str | Path) -> Path:
    """``outdir``, if :func:`reproduce` can create it (or write into it); ``ValueError`` otherwise.

    The folder may not exist yet (it is created, with its parents); what exists of it must be
    a writable folder, and every file it would write must be a regular file or absent.
    """
    out = Path(outdir)
    if not str(outdir).strip():
        raise ValueError("output folder is empty: expected a folder name")
    first = out
    while not first.exists():
        if first.parent == first:
            break
        first = first.parent
    if os.path.lexists(first) and not first.is_dir():
        raise ValueError(f"output folder {str(outdir)!r}: {str(first)!r} is not a folder")
    if not os.access(first, os.W_OK | os.X_OK):
        raise ValueError(f"output folder {str(outdir)!r}: {str(first)!r} is not writable")
    if out.is_dir():
        for f in output_files(out):
            check_output_path(f, None)
    return out


def reproduce(outdir: str | Path, quick: bool = False, seeds: Sequence[int] = (0, 1, 2),
              progress: Callable[[str], None] | None = None) -> dict:
    """Write every figure and the scenario summary into ``outdir``; returns the paths and rows.

    The folder is checked first (:func:`check_outdir`) and created if needed. Each file is
    written atomically (:mod:`stability.io`): an interrupted or failed run leaves the files
    finished so far, each complete, and no partial or temporary file. ``progress``, if given,
    is called with a line of text after each stage.
    """
    say = progress or (lambda msg: None)
    import matplotlib

    matplotlib.use("Agg")
    out = check_outdir(outdir)
    out.mkdir(parents=True, exist_ok=True)
    T = 400.0 if quick else 4000.0
    paths = [figure_ch3_f1(out / "ch3_f1.png")]
    paths += figure_stability_maps(out, quick)
    say(f"{len(paths)} figures of the stability maps written")
    scs = paper_scenarios()
    needed = sorted({n for names, _ in FIGURES.values() for n in names})
    runs = simulate_ensemble([scs[n].config(T=T, seed=0, save_interval=1.0) for n in needed])
    results = dict(zip(needed, runs))
    for name in FIGURES:
        paths.append(figure_simulation(name, results, out / f"{name}.png"))
    say(f"{len(FIGURES)} simulation figures written; the summary runs {len(needed)} scenarios x "
        f"{len(seeds)} seeds")
    rows = scenario_summary(needed, seeds, T)
    atomic_write(out / "summary.txt", format_summary(rows) + "\n")
    atomic_write(out / "summary.json", json.dumps({"version": version(), "rows": [asdict(r) for r in rows]},
                                                  indent=1))
    return {"figures": paths, "rows": rows}


def build_parser() -> CommandParser:
    """The argument parser of ``platoon-reproduce``."""
    from stability.options import add_quiet

    ap = CommandParser(prog="platoon-reproduce", description=__doc__.split(":")[0].replace("\n", " ") + ".")
    ap.add_argument("outdir", help="folder of the figures and the summary (created if needed)")
    ap.add_argument("--quick", action="store_true", help="T = 400 s and coarse maps (CI)")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per scenario in the summary [3]")
    ap.add_argument("--summary-only", action="store_true", help="print the scenario summary only")
    add_quiet(ap)
    return ap


def _run(argv: Sequence[str] | None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error(f"--seeds {args.seeds}: expected an integer >= 1")
    tic = time.perf_counter()
    if args.summary_only:
        rows = scenario_summary(seeds=range(args.seeds), T=400.0 if args.quick else 4000.0)
        print(format_summary(rows))
        return 0
    check_outdir(args.outdir)
    report = None
    if not args.quiet:
        report = lambda msg: print(f"platoon-reproduce: {msg} ({time.perf_counter() - tic:.0f} s)",  # noqa: E731
                                   file=sys.stderr)
    done = reproduce(args.outdir, args.quick, tuple(range(args.seeds)), progress=report)
    print(format_summary(done["rows"]))
    print(f"\n{len(done['figures'])} figures in {args.outdir} ({time.perf_counter() - tic:.0f} s)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Command line ``platoon-reproduce OUTDIR``: the figures and the summary; returns the exit
    code (2 for bad input, one line on stderr; 130 after Ctrl-C)."""
    return run_command("platoon-reproduce", _run, argv)

