"""Benchmark of stability charts (issue 12, point 1).

Run: ``python benchmarks/bench_chart.py [--delays 41]``. Prints times; asserts nothing. One BLAS
and numba thread unless the environment says otherwise.

The target: the ``(t_d, a)`` chart of the two-way connected platoons of four on the continuum at
``h = 22`` m, every curve for ``t_d`` in ``[0, 2]`` s and ``a`` in ``(0, 5]`` (``stabchart --x delay
--y a --model twoway --N 4 --h 22``). Target: under 5 s wall.

1. the curves alone (``regions=False``), then the whole chart (curves, regions counted by the
   argument principle, certified), each after a warm-up chart (compiled kernels loaded);
2. the baseline, in the same process: what the same picture costs today, the (h, a) engine's
   one-dimensional solves on a grid of ``--delays`` delays at ``h = 22`` (stable intervals of
   ``a`` per delay; a grid, not curves); and the ratio.
"""

from __future__ import annotations

import argparse
import inspect
import os
import time

# one BLAS and one numba thread: the matrices are 4 x 4; threaded kernels on a loaded machine are
# slower for them (set these before numpy loads; a value already set is kept)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def main() -> None:
    import numpy as np

    from stability import Arrangement, PlatoonModel
    from stability.chart import stability_chart
    from stability.maps import stability_map

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delays", type=int, default=41, help="delays of the baseline grid [41]")
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}, load average at start: {os.getloadavg()[0]:.2f}, "
          f"BLAS/numba threads: {os.environ['OPENBLAS_NUM_THREADS']}/{os.environ['NUMBA_NUM_THREADS']}")
    model, cell = PlatoonModel("twoway"), Arrangement.uniform(4)
    t = time.perf_counter()
    stability_chart(model, cell, "delay", "a", x_range=(0.0, 0.3), y_range=(2.0, 3.0), slices=2, resolution=20)
    print(f"warm-up (a small chart: imports, compiled kernels): {time.perf_counter() - t:.2f} s")

    t = time.perf_counter()
    curves = stability_chart(model, cell, "delay", "a", regions=False)
    t_curves = time.perf_counter() - t
    t = time.perf_counter()
    chart = stability_chart(model, cell, "delay", "a")
    t_chart = time.perf_counter() - t
    points = sum(len(c.x) for c in chart.curves)
    print("\n1. the (t_d, a) chart, two-way N = 4, continuum, h = 22 m, t_d in [0, 2] s, a in (0, 5]:")
    print(f"   curves only: {t_curves:.2f} s wall ({len(curves.curves)} curves; target < 5 s)")
    print(f"   whole chart: {t_chart:.2f} s wall ({len(chart.curves)} curves, {points} points, "
          f"{len(chart.regions)} regions counted, certified: {chart.certified})")
    for c in chart.curves:
        print(f"     {c.kind:<9} theta {'varies' if c.theta is None else f'{c.theta:.4f}':>7}  "
              f"{len(c.x):4d} points  ({c.x[0]:.3f}, {c.y[0]:.3f}) -> ({c.x[-1]:.3f}, {c.y[-1]:.3f})")

    kw = {"hopf": False} if "hopf" in inspect.signature(stability_map).parameters else {}
    delays = np.linspace(0.0, 2.0, args.delays)
    t = time.perf_counter()
    sm = stability_map(model, cell, delays=list(delays), headways=[22.0], **kw)
    t_grid = time.perf_counter() - t
    crit = [c.points[0].critical_a for c in sm.curves]
    print(f"\n2. baseline: the (h, a) engine on {args.delays} delays at h = 22 m: {t_grid:.2f} s wall")
    print(f"   ratio chart / baseline: {t_chart / t_grid:.2f} (curves only: {t_curves / t_grid:.2f})")
    # the chart's boundary where the grid has one: the same numbers
    diffs = []
    for d, a_c in zip(delays, crit):
        if a_c is None:
            continue
        near = [abs(p["y"] - a_c) for c in chart.curves for p in chart.locate(c, x=float(d))]
        diffs.append(min(near) if near else np.inf)
    print(f"   largest distance of a grid boundary from a chart curve: {max(diffs):.2e} "
          f"({len(diffs)} delays with a stable a)")


if __name__ == "__main__":
    main()
