"""Benchmark: the stabmap engine against a straightforward baseline, in one process.

Workload (issue 2): ``stabmap --model twoway --N 4 --delay 0 0.35 0.8 1.2 1.6
--ring-vehicles 120 --h-points 301 --no-plot`` with exact delays.

Baseline: for each (delay, headway), bisection on ``a`` of the rightmost eigenvalue over all
modes, each from a Chebyshev spectral discretization of the mode's delay system (no Newton
refinement, no reuse across headways). It is far too slow for all 1505 points, so it runs on
an evenly spread subsample and its time is scaled to the full workload.

It also times the neutral solver with and without its certificate (the independent root counts
at every reported end), in the same process.

Run:  python benchmarks/bench_stabmap.py [--baseline-points 4]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time

import numpy as np

from stability import Arrangement, LinearRing, PlatoonModel
from stability.maps import stability_map
from stability.neutral import NeutralSolver
from stability.roots import ring_modes
from stability.spectral import spectral_eigenvalues

DELAYS = [0.0, 0.35, 0.8, 1.2, 1.6]
ARGS = ["--model", "twoway", "--N", "4", "--delay", *map(str, DELAYS),
       "--ring-vehicles", "120", "--h-points", "301", "--no-plot", "--format", "json", "--quiet"]


def baseline_growth(ring, modes, h, a, nodes=30):
    rate = -np.inf
    for th in modes:
        ev = spectral_eigenvalues(ring.delay_system(th, h, a), nodes)
        if th == 0.0:
            ev = np.delete(ev, np.argmin(np.abs(ev)))
        rate = max(rate, ev.real.max())
    return rate


def baseline_critical(ring, modes, h, a_max=5.0, tol=1e-8):
    """Bisection for the lower stability boundary, assuming unstable at small a, stable at a_max."""
    lo, hi = 1e-6, a_max
    if baseline_growth(ring, modes, h, hi) >= 0:
        return None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if baseline_growth(ring, modes, h, mid) < 0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline-points", type=int, default=4, help="headways per delay for the baseline")
    args = ap.parse_args()
    h = np.linspace(7, 37, 303)[1:-1]

    exe = shutil.which("stabmap")
    CLI = [exe, *ARGS] if exe else [sys.executable, "-m", "stability.cli", *ARGS]
    t = time.perf_counter()
    subprocess.run(CLI, check=True, stdout=subprocess.DEVNULL)
    t_cli = time.perf_counter() - t
    print(f"stabmap command (wall, incl. start-up): {t_cli:.2f} s   [stabmap {' '.join(ARGS)}]")

    t = time.perf_counter()
    sm = stability_map(PlatoonModel("twoway"), Arrangement.uniform(4), delays=DELAYS, headways=h,
                       ring_vehicles=120)
    t_fast = time.perf_counter() - t
    print(f"engine, in process: {t_fast:.2f} s for {len(DELAYS) * h.size} (delay, h) points, "
          f"{sum(pt.certified for c in sm.curves for pt in c.points)} certified")

    # the cost of certification: the same crossing search without the root counts that check it
    t = time.perf_counter()
    for d in DELAYS:
        NeutralSolver(LinearRing(PlatoonModel("twoway", delay=d), Arrangement.uniform(4)), ring_modes(30),
                      5.0, certify=False).solve(h)
    t_plain = time.perf_counter() - t
    t = time.perf_counter()
    for d in DELAYS:
        NeutralSolver(LinearRing(PlatoonModel("twoway", delay=d), Arrangement.uniform(4)), ring_modes(30),
                      5.0).solve(h)
    t_cert = time.perf_counter() - t
    print(f"neutral solver: {t_cert:.2f} s certified, {t_plain:.2f} s without the certificate "
          f"(ratio {t_cert / t_plain:.2f})")

    sub = np.linspace(0, h.size - 1, args.baseline_points).round().astype(int)
    modes = ring_modes(30)
    worst, n_base = 0.0, 0
    t = time.perf_counter()
    for ci, d in enumerate(DELAYS):
        ring = LinearRing(PlatoonModel("twoway", delay=d), Arrangement.uniform(4))
        for k in sub:
            ref = baseline_critical(ring, modes, h[k])
            got = sm.curves[ci].points[k].critical_a
            n_base += 1
            if (ref is None) != (got is None):
                print(f"  disagreement at delay {d}, h {h[k]:.3f}: baseline {ref}, engine {got}")
                worst = np.inf
            elif ref is not None:
                worst = max(worst, abs(ref - got))
    t_base = (time.perf_counter() - t) / n_base * len(DELAYS) * h.size
    print(f"baseline (spectral eigenvalues + bisection): {t_base:.0f} s scaled from {n_base} points")
    print(f"speed-up engine vs baseline: {t_base / t_fast:.0f}x (in process), "
          f"{t_base / t_cli:.0f}x (whole command)")
    print(f"max |a_c(engine) - a_c(baseline)| over the subsample: {worst:.2e} 1/s")


if __name__ == "__main__":
    sys.exit(main())
