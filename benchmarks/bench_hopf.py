"""Benchmark of Hopf criticality (issue 12, point 3): one first Lyapunov coefficient.

Run: ``python benchmarks/bench_hopf.py [--repeat 20]``. Prints times and ratios; asserts nothing.

The target: one first Lyapunov coefficient on a 120-vehicle ring with delay (two-way connection,
platoons of four, exact delay 0.5 s, ``h = 22`` m) at its boundary: under 1 s.

1. Cold: the first coefficient of a fresh process, including the base law's symbolic second and
   third derivatives (SymPy, once per law) and the Newton refinement of the crossing.
2. Warm: the same again, and a coefficient at a crossing the neutral solver has already
   refined (what a stability map does at each boundary).
3. Baseline in this process: the same coefficient with the whole ring as one cell (120 x 120
   solves instead of the 4 x 4 ones of the block-circulant reduction; the values agree).
4. What ``stabmap`` pays: a 61-headway map of the same ring with and without ``hopf=True``
   (best of 3; the machine is shared, so the load average is printed).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from stability import Arrangement, PlatoonModel
from stability.arrangement import parse_arrangement
from stability.hopf import HopfAnalysis
from stability.maps import stability_map


def _best(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20, help="repetitions of the warm timings (best of) [20]")
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}, load average at start: {os.getloadavg()[0]:.2f}")
    model, cell, h, cells = PlatoonModel("twoway", delay=0.5), Arrangement.uniform(4), 22.0, 30
    # a rough guess of the boundary's crossing (mode k = 1): the refinement finds it
    guess = (0.39, 2 * np.pi / cells, 0.055)

    t = time.perf_counter()
    pt = HopfAnalysis(model, cell).point(h, guess[0], guess[1], guess[2], cells=cells)
    cold = time.perf_counter() - t
    print("\n1. one first Lyapunov coefficient, 120-vehicle ring, two-way, delay 0.5 s, h = 22 m (target < 1 s):")
    print(f"   cold (symbolic derivatives + refinement + normal form): {cold:.3f} s")
    print(f"   a_c = {pt.a:.9f}, theta = {pt.theta:.6f}, omega = {pt.omega:.6f}: l1 = {pt.first_lyapunov:.6e} "
          f"({pt.criticality}critical), c1 = {pt.c1:.6e}")

    ha = HopfAnalysis(model, cell)
    warm, _ = _best(lambda: ha.point(h, *guess, cells=cells), args.repeat)
    exact, _ = _best(lambda: ha.point(h, pt.a, pt.theta, pt.omega, cells=cells, refine=False), args.repeat)
    print(f"\n2. warm: from the rough guess {warm * 1e3:.2f} ms; at a refined crossing {exact * 1e3:.2f} ms")

    whole = HopfAnalysis(model, parse_arrangement(",".join(["4"] * cells)))
    full, ref = _best(lambda: whole.point(h, pt.a, 0.0, pt.omega, cells=1, refine=False), 3)
    print("\n3. baseline: the whole ring as one cell (120 x 120 solves, same crossing):")
    print(f"   {full * 1e3:.1f} ms: the cell-sized reduction is {full / exact:.0f}x faster; "
          f"|c1 difference| / |c1| = {abs(ref.c1 - pt.c1) / abs(pt.c1):.1e}")

    hs = np.linspace(7, 37, 63)[1:-1]
    plain, _ = _best(lambda: stability_map(model, cell, headways=hs, ring_vehicles=120), 3)
    with_hopf, sm = _best(lambda: stability_map(model, cell, headways=hs, ring_vehicles=120, hopf=True), 3)
    kinds = [b.hopf.criticality for p in sm.curves[0].points for b in p.boundaries if b.hopf is not None]
    print(f"\n4. 61-headway map of this ring (best of 3, warm; load average now {os.getloadavg()[0]:.2f}):")
    print(f"   without Hopf {plain:.3f} s, with Hopf {with_hopf:.3f} s: +{with_hopf - plain:.3f} s "
          f"({(with_hopf - plain) / len(hs) * 1e3:.2f} ms per headway, ratio {with_hopf / plain:.2f}); "
          f"{kinds.count('sub')} subcritical, {kinds.count('super')} supercritical boundaries")


if __name__ == "__main__":
    main()
