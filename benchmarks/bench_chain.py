"""Benchmark: whole-ring arrangements through the O(M) chain against the dense path, in one process.

Workloads (issue 11):

1. One headway, stable intervals of a 120-vehicle whole ring ``6x15,1x30``, two-way connection,
   exact delay 0.5 s: the chain (:mod:`stability.chain`) against the dense per-frequency
   eigenvalues the engine used before (the baseline, same process).
2. The same for a ring of 1000 vehicles (``6x125,1x250``), heterogeneous HDVs (``a`` and
   ``v_f`` drawn per vehicle).
3. ``stabmap --model none --arrangement 6x15,1x30 --ring-vehicles 120`` (61 headways), wall
   time of the command.

Run:  python benchmarks/bench_chain.py [--skip-baseline]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np

import stability.linear as linear
from stability import LinearRing, PlatoonModel, parse_arrangement
from stability.neutral import NeutralSolver
from stability.roots import ring_modes
from stability.vehicles import VehicleClass, VehicleRing, parse_value


def solve_once(ring: LinearRing, h: float = 22.0) -> tuple[float, object]:
    solver = NeutralSolver(ring, ring_modes(1), 5.0)
    t = time.perf_counter()
    st = solver.solve([h])[0]
    return time.perf_counter() - t, st


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-baseline", action="store_true", help="do not time the dense path (slow)")
    args = ap.parse_args()
    model = PlatoonModel("twoway", delay=0.5)
    arr = parse_arrangement("6x15,1x30")
    solve_once(LinearRing(model, arr), 20.0)  # compile the kernels (numba caches them on disk)
    times = [solve_once(LinearRing(model, arr), h) for h in (18.0, 22.0, 26.0)]
    chain = min(t for t, _ in times)
    print(f"1. M=120 6x15,1x30 two-way, exact delay 0.5 s, one headway: chain {chain:.3f} s "
          f"(best of 3; {', '.join(f'{t:.3f}' for t, _ in times)}); stable "
          f"{[st.intervals.to_json() for _, st in times]}")
    if not args.skip_baseline:
        saved = linear.CHAIN_MIN_VEHICLES_COMMON
        linear.CHAIN_MIN_VEHICLES_COMMON = 10**9  # the dense path: eigenvalues of K per frequency
        try:
            dense, st = solve_once(LinearRing(model, arr), 22.0)
        finally:
            linear.CHAIN_MIN_VEHICLES_COMMON = saved
        same = np.allclose(st.intervals.to_array(), times[1][1].intervals.to_array(), rtol=1e-9)
        print(f"   dense baseline {dense:.2f} s, ratio {dense / times[1][0]:.1f}x; same intervals to 1e-9: {same}")
    big = VehicleRing(parse_arrangement("6x125,1x250"),
                      hdv=VehicleClass(values={"a": parse_value("U(0.5,0.7)"), "v_f": parse_value("N(20,1)")}),
                      cav=VehicleClass(values={"a": 1.0}), seed=1)
    ring = LinearRing(model, big.arrangement, big)
    t0 = time.perf_counter()
    ring.equilibrium(22.0)
    eq = time.perf_counter() - t0
    t, st = solve_once(ring)
    print(f"2. M=1000 heterogeneous, two-way, exact delay 0.5 s, one headway: {t:.2f} s "
          f"(equilibrium {eq:.2f} s); stable {st.intervals.to_json()}, certified {st.certified}")
    cmd = [sys.executable, "-m", "stability", "--model", "none", "--arrangement", "6x15,1x30",
           "--ring-vehicles", "120", "--no-plot", "--quiet", "--format", "json"]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True)
    print(f"3. stabmap --model none --arrangement 6x15,1x30 --ring-vehicles 120 (61 headways): "
          f"{time.perf_counter() - t0:.1f} s wall, exit {out.returncode}")


if __name__ == "__main__":
    main()
