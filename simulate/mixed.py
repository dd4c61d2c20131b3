"""The paper's mixed-autonomy rings (Section 4.3) analysed exactly: ``platoon-mixed``.

For each 120-vehicle arrangement of :func:`simulate.scenarios.segregated` and
:func:`simulate.scenarios.evenly_mixed` (no connection, no delay, ``h = 22`` m): the HDV count,
the platoon multiset, ``max Re lambda`` at ``a = 0.6`` and the stable intervals of ``a`` in
``(0, a_max]`` (:func:`stability.mixed.stable_intervals`), next to the paper's statement. Rings
with the same platoon multiset have the same characteristic polynomial
(:mod:`stability.mixed`), which the ``order`` column checks on random reorderings.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

from stability import Arrangement, PlatoonModel, parse_arrangement
from stability.command import CommandParser, finite_float, run_command, version
from stability.mixed import growth_rate, order_check, stable_intervals

from .scenarios import evenly_mixed, segregated

__all__ = ["MixedRow", "paper_arrangements", "mixed_autonomy_table", "format_mixed_table", "main"]

#: What the paper says about each simulated case (Section 4.3).
PAPER = {
    "segregated-N6-h30": "settles ('N=6 can stabilize up to 30 HDVs')",
    "segregated-N6-h36": "does not settle",
    "segregated-N8-h32": "settles ('32 HDVs stabilized by N=8')",
    "segregated-N8-h40": "'nearly stable'",
    "evenly-N6-k2": "settles ('N=6 can stabilize up to 30 HDVs')",
    "evenly-N6-k3": "does not settle",
    "evenly-N8-k5": "settles ('N=8 can stabilize up to 48 HDVs')",
    "evenly-N8-k6": "settles ('up to 48 HDVs')",
}


@dataclass(frozen=True)
class MixedRow:
    """One arrangement's exact linear result."""

    name: str
    label: str
    hdvs: int
    multiset: str
    growth_rate: float
    stable_a: list
    critical_a: float | None
    order_spread: float | None
    paper: str


def paper_arrangements(total: int = 120) -> dict[str, Arrangement]:
    """The paper's mixed arrangements plus the all-HDV and all-CAV references (by name)."""
    out = {f"segregated-N{N}-h{k}": segregated(N, k, total) for N, k in ((6, 30), (6, 36), (8, 32), (8, 40))}
    out.update({f"evenly-N{N}-k{k}": evenly_mixed(N, k, total) for N, k in ((6, 2), (6, 3), (8, 5), (8, 6))})
    out["all-HDV"] = parse_arrangement(f"1x{total}")
    out["all-CAV-N6"] = parse_arrangement(f"6x{total // 6}")
    out["all-CAV-N8"] = parse_arrangement(f"8x{total // 8}")
    return out


def _multiset(arr: Arrangement) -> str:
    cnt = Counter(pl.size for pl in arr.platoons)
    return " + ".join(f"{c}x{s}" for s, c in sorted(cnt.items(), reverse=True))


def mixed_autonomy_table(h: float = 22.0, a: float = 0.6, a_max: float = 5.0,
                         names: Sequence[str] | None = None, permutations: int = 2,
                         samples: int = 25, progress: Callable[[float], None] | None = None) -> list[MixedRow]:
    """The exact linear analysis of the paper's mixed rings (no connection, no delay).

    Parameters
    ----------
    h, a : float
        Headway (m) and the sensitivity of the growth-rate column (1/s).
    a_max : float
        Upper end of the ``a`` range of the stable intervals.
    names : sequence of str, optional
        Subset of :func:`paper_arrangements`.
    permutations : int
        Random reorderings for the order-invariance column (0: skip).
    samples : int
        Scan points of :func:`stability.mixed.stable_intervals`.
    progress : callable, optional
        Called with the completed fraction (0..1) after each ring.
    """
    model = PlatoonModel("none")
    arrs = paper_arrangements()
    rows = []
    todo = list(names or arrs)
    for k, name in enumerate(todo):
        arr = arrs[name]
        iv = stable_intervals(model, arr, h, a_max, samples=samples, tol=1e-7)
        spread = None
        if permutations and len(set(pl.size for pl in arr.platoons)) > 1:
            spread = order_check(model, arr, h, a, permutations=permutations).max_spectrum_difference
        rows.append(MixedRow(name, arr.label, arr.hdv_count,
                             _multiset(arr), growth_rate(model, arr, h, a),
                             iv.to_json(), iv.critical_a, spread, PAPER.get(name, "")))
        if progress is not None:
            progress((k + 1) / len(todo))
    return rows


def format_mixed_table(rows: Sequence[MixedRow], a: float = 0.6) -> str:
    """The rows as a fixed-width text table (``a``: the sensitivity of the growth-rate column)."""
    head = (f"{'case':<19} {'HDVs':>4} {'platoons (multiset)':<20} {f'maxRe(a={a:g})':>14} "
            f"{'critical a':>10} {'order':>8}  paper")
    lines = [head, "-" * len(head)]
    for r in rows:
        crit = "none" if r.critical_a is None else f"{r.critical_a:.6f}"
        order = "-" if r.order_spread is None else f"{r.order_spread:.0e}"
        lines.append(f"{r.name:<19} {r.hdvs:>4} {r.multiset:<20} {r.growth_rate:14.6e} {crit:>10} "
                     f"{order:>8}  {r.paper}")
    return "\n".join(lines)


def _positive(text: str) -> float:
    val = finite_float(text)
    if not val > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return val


def build_parser() -> CommandParser:
    """The argument parser of ``platoon-mixed``."""
    from stability.options import add_format, add_option, add_quiet

    ap = CommandParser(prog="platoon-mixed", description=__doc__.split("\n")[0].split(":")[0] + ".")
    add_option(ap, "a", type=_positive, help="sensitivity of the growth-rate column, 1/s [0.6]")
    add_option(ap, "h", type=_positive)
    add_option(ap, "a_max", type=_positive)
    ap.add_argument("--only", nargs="*", help="subset of the case names")
    add_format(ap)
    add_quiet(ap)
    return ap


def _run(argv: Sequence[str] | None) -> int:
    from .progress import Progress

    ap = build_parser()
    args = ap.parse_args(argv)
    known = paper_arrangements()
    for n in args.only or []:
        if n not in known:
            ap.error(f"unknown case {n!r}: expected one of {', '.join(known)}")
    base = PlatoonModel("none").base
    if base.ovf is not None and not base.slope(args.h) > 1e-9:
        lo, hi = base.ovf.sensitive_range
        ap.error(f"--h {args.h:g}: expected {lo:g} < h < {hi:g} m (V'(h) = 0 there: the OVF is flat, "
                 "the equilibrium degenerate)")
    progress = None if args.quiet else Progress("platoon-mixed")
    try:
        rows = mixed_autonomy_table(args.h, args.a, args.a_max, args.only, progress=progress)
    finally:
        if progress is not None:
            progress.close()
    if args.format == "json":
        print(json.dumps({"version": version(), "rows": [asdict(r) for r in rows]}, indent=1))
    else:
        print(format_mixed_table(rows, args.a))
        print(f"\nno connection, no delay, h = {args.h:g} m, 120 vehicles; critical a: stable for "
              f"a in (critical, {args.a_max:g}]; order: max |lambda| change over random reorderings")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Command line ``platoon-mixed``: print the table of the paper's mixes; returns the exit
    code (2 for bad input, one line on stderr; 130 after Ctrl-C)."""
    return run_command("platoon-mixed", _run, argv)

