"""Benchmark of penetration-rate studies (issue 11, point 4).

Run: ``python benchmarks/bench_penetration.py [--rings 1000] [--workers 2]``. Prints times;
asserts nothing.

1. The target: ``--rings`` random 120-vehicle rings (ten shares 0.1 .. 0.9 plus 0.05, platoons of
   four), two-way connection, exact delay 0.5 s, stable or not at one ``(h, a)`` (argument-principle
   counts only: ``critical_a=False, growth=False``), through the sweep machinery on ``--workers``
   local processes. Target: under 30 s wall on 2 cores.
2. The optional parts, per ring, in this process: the critical ``a`` (one D-subdivision) and the
   growth rate (Pade candidates refined on the exact characteristic function), on a few rings.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from stability import PlatoonModel
from stability.penetration import analyse_ring, penetration_study, sample_arrangement


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rings", type=int, default=1000, help="rings of part 1 (a multiple of 10) [1000]")
    ap.add_argument("--workers", type=int, default=2, help="local worker processes [2]")
    ap.add_argument("--per-ring", type=int, default=3, help="rings of part 2 [3]")
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}, load average at start: {os.getloadavg()[0]:.2f}")
    model = PlatoonModel("twoway", delay=0.5)
    shares = [0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
    K = args.rings // len(shares)
    t = time.perf_counter()
    res = penetration_study(model, vehicles=120, shares=shares, sizes="4", samples=K, h=22.0, a=0.8,
                            critical_a=False, growth=False, workers=args.workers)
    wall = time.perf_counter() - t
    n = K * len(shares)
    print(f"\n1. {n} random 120-vehicle rings, two-way, exact delay 0.5 s, stable or not at h = 22 m, a = 0.8:")
    print(f"   {wall:.2f} s wall ({n / wall:.1f} rings/s, {args.workers} workers; target < 30 s)")
    print(f"   {res.summary}")
    for r in res.shares:
        print(f"   share {r.share:4.2f}: stable {r.stable:4d}/{r.samples}, unresolved {r.unresolved}")

    print(f"\n2. per ring, in this process (120 vehicles, share 0.5, {args.per_ring} rings):")
    times: dict[str, list[float]] = {"count": [], "count + critical a": [], "count + growth rate": []}
    for k in range(args.per_ring):
        arr = sample_arrangement(120, 0.5, "4", seed=7, sample=k)
        for label, kw in (("count", {"critical_a": False, "growth": False}),
                          ("count + critical a", {"critical_a": True, "growth": False}),
                          ("count + growth rate", {"critical_a": False, "growth": True})):
            t = time.perf_counter()
            analyse_ring(model, arr, 22.0, 0.8, **kw)
            times[label].append(time.perf_counter() - t)
    for label, ts in times.items():
        print(f"   {label:<22} median {np.median(ts):7.3f} s  (max {max(ts):.3f} s)")


if __name__ == "__main__":
    main()
