"""Benchmark of parameter sweeps: serial in this process, local worker processes, a Dask cluster.

Run: ``python benchmarks/bench_sweep.py [--quick]``. The same sweeps run three ways, side by side
in one process: serial (``workers=1``: the baseline), a local ``ProcessPoolExecutor``
(``workers=2``), and a Dask ``LocalCluster`` of two single-threaded worker processes on loopback.
Prints times, throughputs and ratios, and whether the three Datasets are identical; asserts
nothing.

1. Simulations: ``--runs`` short ring-road runs (4 connection/delay settings x seeds; 40
   vehicles, T = 60 s, no stored frames). Cheap points, so start-up and transfer costs show:
   the process pool is started anew by every sweep (spawned workers import the package and
   load the compiled kernels), the Dask workers are started once (their start is reported
   separately) and are warm from the second sweep on.
2. Stability: exact delays on a 40-vehicle ring (spectral rightmost roots): expensive points,
   where the workers' start-up matters less.

On a two-core machine the serial simulations already use both cores (the simulator's batch
kernel is parallel over runs), so worker processes can at best match them there; the stability
engine runs on one core (one BLAS thread), so workers can double its rate.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from simulate.sweep import simulation_sweep
from stability.sweep_stability import stability_sweep


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def report(label: str, n: int, seconds: float, base: float | None, unit: str) -> None:
    ratio = "" if base is None else f"   {base / seconds:5.2f}x the serial rate"
    print(f"   {label:<34} {seconds:8.2f} s   {n / seconds:8.1f} {unit}/s{ratio}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1000 runs and 4 stability points")
    ap.add_argument("--runs", type=int, default=4000, help="simulations (a multiple of 4) [4000]")
    ap.add_argument("--workers", type=int, default=2, help="local processes and Dask workers [2]")
    args = ap.parse_args()
    runs = 1000 if args.quick else args.runs
    W = args.workers
    print(f"cores: {os.cpu_count()}, load average at start: {os.getloadavg()[0]:.2f}")

    from distributed import LocalCluster

    sim = dict(connection=["none", "twoway"], N=4, delay=[0.0, 0.8], vehicles=40, T=60.0)
    seeds = lambda k: range(k * runs // 4, (k + 1) * runs // 4)

    print(f"\n1. {runs} simulations (40 vehicles, T = 60 s: 600 steps each)")
    simulation_sweep(workers=1, **{**sim, "seed": range(8)})  # load kernels and caches
    ser, t_ser = timed(lambda: simulation_sweep(workers=1, seed=seeds(0), **sim))
    report("serial, this process", runs, t_ser, None, "runs")
    loc, t_loc = timed(lambda: simulation_sweep(workers=W, seed=seeds(0), **sim))
    report(f"{W} local processes (cold start)", runs, t_loc, t_ser, "runs")
    _, t_pool = timed(lambda: simulation_sweep(workers=W, chunk=1, **{**sim, "seed": range(W), "T": 1.0}))
    print(f"   (a sweep of {W} one-second runs on {W} new processes takes {t_pool:.2f} s: the cost of "
          "starting the workers, paid by every sweep)")
    c0 = time.perf_counter()
    with LocalCluster(n_workers=W, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                      processes=True) as cluster:
        t_start = time.perf_counter() - c0
        addr = cluster.scheduler_address
        dsk, t_cold = timed(lambda: simulation_sweep(scheduler=addr, seed=seeds(0), **sim))
        report(f"Dask, {W} workers (first sweep)", runs, t_cold, t_ser, "runs")
        _, t_warm = timed(lambda: simulation_sweep(scheduler=addr, seed=seeds(1), **sim))
        report(f"Dask, {W} workers (warm)", runs, t_warm, t_ser, "runs")
        _, t_loc2 = timed(lambda: simulation_sweep(workers=W, seed=seeds(1), **sim))
        report(f"{W} local processes (again)", runs, t_loc2, t_ser, "runs")
        print(f"   Dask cluster start: {t_start:.2f} s (not included above)")
        same = ser.dataset.identical(loc.dataset) and ser.dataset.identical(dsk.dataset)
        print(f"   identical Datasets (serial, processes, Dask): {same}")

        stab = dict(connection="twoway", N=[2, 4], delay=[0.35, 0.8] if args.quick else [0.35, 0.8, 1.2, 1.6],
                    h=22.0 if args.quick else [18.0, 22.0], a=0.6, ring_vehicles=40, chunk=1)
        print(f"\n2. stability, {len(stab['N']) * len(stab['delay']) * np.size(stab['h'])} points (exact delays, "
              "40-vehicle ring, growth rates), one point per chunk")
        s1, t1 = timed(lambda: stability_sweep(workers=1, **stab))
        n = s1.points
        report("serial, this process", n, t1, None, "points")
        s2, t2 = timed(lambda: stability_sweep(workers=W, **stab))
        report(f"{W} local processes (cold start)", n, t2, t1, "points")
        s3, t3 = timed(lambda: stability_sweep(scheduler=addr, **stab))
        report(f"Dask, {W} workers", n, t3, t1, "points")
        same = s1.dataset.identical(s2.dataset) and s1.dataset.identical(s3.dataset)
        print(f"   identical Datasets (serial, processes, Dask): {same}")
    print(f"\nload average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
