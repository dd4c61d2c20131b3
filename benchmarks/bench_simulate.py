"""Benchmark of the ring-road simulator against a straightforward NumPy implementation.

Run: ``python benchmarks/bench_simulate.py [--quick]``. Everything is measured in this process,
side by side; times are the best of several repetitions (compile time excluded and reported
separately). Prints times, ratios and throughputs; asserts nothing.

1. The paper's run (120 vehicles, 40,000 steps, no connection, platoons of 5, no delay):
   the engine against a NumPy loop over steps vectorized over vehicles.
2. A constant communication delay (two-way, platoons of 4; 0.8 s = whole steps, 0.35 s =
   interpolated) against the same model without delay.
3. An ensemble of 256 paper runs (seeds 0..255) advanced together: vehicle-steps per second.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from simulate import RingConfig, simulate, simulate_ensemble
from stability import Arrangement, PlatoonModel


def numpy_baseline(cfg: RingConfig, x0: np.ndarray, v0: np.ndarray) -> np.ndarray:
    """The paper's scheme without delays: a Python loop over steps, NumPy over vehicles."""
    laws = cfg.model.laws(cfg.arrangement)
    n, M, L, dt = len(laws), cfg.vehicles, cfg.L, cfg.dt
    assert all(len(l.terms) == 1 for l in laws), "baseline handles one-term laws only"
    off = np.array([laws[i % n].terms[0].offset for i in range(M)])
    j = np.arange(M) + off
    wrap = np.floor_divide(j, M) * L
    j = j % M
    f = cfg.model.base.numeric
    x, v = x0.copy(), v0.copy()
    for _ in range(cfg.steps):
        acc = f((x[j] + wrap - x) / off, (v[j] - v) / off, v, cfg.a)
        h = np.roll(x, -1) - x
        h[-1] += L
        dvp = np.maximum(v - np.roll(v, -1), 0.0)
        hm = dvp**2 / abs(2 * cfg.a_brake) + cfg.tau_safe * dvp + cfg.vehicle_length
        acc = np.where(h < hm, cfg.a_brake, np.minimum(acc, cfg.a_max))
        vn = np.maximum(v + acc * dt, 0.0)
        x = x + (v + vn) / 2 * dt
        v = vn
    return x


def best(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def best_cpu(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t = time.thread_time()
        fn()
        times.append(time.thread_time() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions and a 64-run ensemble")
    ap.add_argument("--ensemble", type=int, default=256)
    args = ap.parse_args()
    reps = 2 if args.quick else 5
    B = 64 if args.quick else args.ensemble
    print(f"cores: {os.cpu_count()}, load average at start: {os.getloadavg()[0]:.2f}")

    paper = RingConfig(PlatoonModel("none"), Arrangement.uniform(5))
    t = time.perf_counter()
    simulate(paper.replace(T=1.0))
    print(f"compile (first call): {time.perf_counter() - t:.2f} s")

    res = simulate(paper)
    xb = numpy_baseline(paper, res.x[0], res.v[0])
    print(f"check: engine vs NumPy baseline, max |dx| at T = {np.abs(res.final_x - xb).max():.2e} m")

    t_np = best(lambda: numpy_baseline(paper, res.x[0], res.v[0]), 1 if args.quick else 2)
    t_eng = best(lambda: simulate(paper), reps)
    t_kernel = min(simulate(paper).elapsed for _ in range(reps))
    t_cpu = best_cpu(lambda: simulate(paper), reps)
    t_np_cpu = best_cpu(lambda: numpy_baseline(paper, res.x[0], res.v[0]), 1)
    print("\n1. paper's run (120 vehicles, 40,000 steps, no delay)")
    print(f"   NumPy baseline        {t_np:8.3f} s")
    print(f"   engine (whole call)   {t_eng:8.3f} s   speed-up {t_np / t_eng:6.1f}x")
    print(f"   engine (time loop)    {t_kernel:8.3f} s   speed-up {t_np / t_kernel:6.1f}x")
    print(f"   CPU time of this thread: baseline {t_np_cpu:.3f} s, engine {t_cpu:.3f} s, "
          f"speed-up {t_np_cpu / t_cpu:.1f}x (less sensitive to other load)")

    print("\n2. constant delay (two-way, platoons of 4)")
    tw = RingConfig(PlatoonModel("twoway"), Arrangement.uniform(4))
    t0 = best(lambda: simulate(tw), reps)
    print(f"   no delay              {t0:8.3f} s")
    for d in (0.8, 0.35):
        cfg = tw.replace(model=PlatoonModel("twoway", delay=d))
        td = best(lambda cfg=cfg: simulate(cfg), reps)
        print(f"   delay {d:<4g} s          {td:8.3f} s   ratio to no delay {td / t0:5.2f}, "
              f"to the paper's run {td / t_eng:5.2f}")

    print(f"\n3. ensemble of {B} paper runs (seeds 0..{B - 1}), no stored trajectories")
    cfgs = [paper.replace(seed=s, save_interval=None) for s in range(B)]
    p0 = time.process_time()
    t_ens = best(lambda: simulate_ensemble(cfgs), 1 if args.quick else 2)
    cpu = (time.process_time() - p0) / (1 if args.quick else 2)
    vs = B * paper.vehicles * paper.steps
    print(f"   time                  {t_ens:8.3f} s")
    print(f"   throughput            {vs / t_ens / 1e6:8.1f} million vehicle-steps/s "
          f"({t_ens / B * 1e3:.1f} ms per run)")
    print(f"   CPU time used         {cpu:8.3f} s   ({cpu / t_ens:.2f} cores busy on average)")
    print(f"\nload average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
