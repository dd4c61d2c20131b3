"""The ring-road engine: build every vehicle's law from the shared model and step it in time.

Each vehicle's acceleration is the shared model's weighted sum (:meth:`stability.PlatoonModel.laws`) ::

    acc_i = sum_k w_k f(H_k, DV_k, v_i(t - tau_r)),
    H_k = sign(o_k) (x_{i+o_k}(t - tau_r - tau_k) - x_i(t - tau_r - tau_s)) / |o_k|,

(``DV_k`` the same with speeds, ``tau_s = tau_k`` for ``delay_target="headway"``, 0 for
``"remote"``; a wrapped neighbour's position gets ``+-L``), then the paper's nonlinear
modifications (emergency braking when the current headway is below ``h_m``, else the cap
``min(acc, a_m)``) and the modified Euler step ``v += acc dt; x += (v_old + v_new)/2 dt`` with
``v >= 0``. Delayed states are read from a stored history by linear interpolation between steps.
With ``RingConfig(integrator="rk4")`` the step is classical RK4 instead, every stage with the
modifications on its own state, and delayed states are cubic Hermite interpolants of the stored
positions, speeds and accelerations (:mod:`simulate._kernel_source`).
Before ``t = 0`` every vehicle is taken to have driven at its initial speed
(``x(t) = x(0) + v(0) t``), so an equilibrium start is a steady state for every model.

Runs with the same base law, integrator, vehicle count, ``T``, ``dt`` and save interval are advanced
together along a batch axis (:func:`simulate_ensemble`); each run's arithmetic is independent of
the batch, so per-run results are identical to separate runs.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Literal, cast

import numpy as np
import sympy as sp

from stability import equilibrium
from stability.vehicles import vehicle_values

from ._kernel_source import EULER, RK4
from ._laws import LawTable, law_table
from .config import Perturbation, RingConfig  # noqa: F401 (Perturbation: in a doctest)
from .kernel import make_kernel, sp_key, split_lag
from .metrics import (
    BRAKE_GAP,
    JAM_SPEED_FRACTION,
    STOP_SPEED,
    Summary,
    count_jams,
    last_window,
    mean_flow,
    ring_headways,
    wave_speed,
)
from .result import SimulationResult

if TYPE_CHECKING:
    from stability.arrangement import Arrangement
    from stability.base import CarFollowingModel
    from stability.equilibrium import Equilibrium
    from stability.platoon import PlatoonModel
    from stability.vehicles import VehicleRing

__all__ = ["simulate", "simulate_ensemble", "grid", "initial_state", "CHUNK_STEPS"]

#: Steps advanced per kernel call (progress and delay-noise blocks); fixed, so results never
#: depend on how a run is split.
CHUNK_STEPS = 500

Backend = Literal["numba", "python"]


@dataclass
class _Plan:
    """Everything one run needs, as NumPy arrays."""

    config: RingConfig
    seed: int
    eq_h: np.ndarray
    eq_speed: float
    x0: np.ndarray
    v0: np.ndarray
    terms: dict[str, np.ndarray]
    lags: list[tuple[int, float]]
    tr_id: np.ndarray
    tau_r: np.ndarray
    links: int
    lag_steps: int
    noise_rng: np.random.Generator | None
    a: np.ndarray
    law_kind: np.ndarray
    law_c: np.ndarray
    table: LawTable | None
    base: CarFollowingModel


_BASES: dict[str, CarFollowingModel] = {}


def _canonical(model: PlatoonModel) -> PlatoonModel:
    """The model with the first-seen instance of an equal base law: the base caches its
    symbolic equilibrium solution per instance (about 0.7 s each), so equal laws share one."""
    base = _BASES.setdefault(sp_key(model.base), model.base)
    return model if base is model.base else replace(model, base=base)


_CELLS: dict[tuple[int, object], tuple[object, list[list[tuple[int, float, float, bool]]]]] = {}


def _cell_terms(model: PlatoonModel, arrangement: Arrangement,
                vehicles: VehicleRing | None = None) -> list[list[tuple[int, float, float, bool]]]:
    """Numeric ``(offset, weight, delay, is_link)`` of every term of every cell vehicle; with
    ``vehicles`` that set their own delays, each vehicle's (:meth:`.VehicleRing.delays`)."""
    if vehicles is not None:
        per = vehicle_values(model, vehicles)
        return [[(t.offset, float(t.weight.subs(per[q])), float(t.delay.subs(per[q])), t.delay != sp.S.Zero)
                 for t in law.terms] for q, law in enumerate(model.laws(arrangement))]
    hit = _CELLS.get((id(model), arrangement))
    if hit is not None and hit[0] is model:
        return hit[1]
    if len(_CELLS) > 4096:
        _CELLS.clear()
    vals = model.values
    out = [[(t.offset, float(t.weight.subs(vals)), float(t.delay.subs(vals)), t.delay != sp.S.Zero)
             for t in law.terms] for law in model.laws(arrangement)]
    _CELLS[(id(model), arrangement)] = (model, out)
    return out


def initial_state(config: RingConfig, seed: int | None = None) -> tuple[Equilibrium, np.ndarray, np.ndarray]:
    """The steady state and the perturbed initial positions and speeds of a run.

    Parameters
    ----------
    config : RingConfig
    seed : int, optional
        Seed of the perturbation; default ``config.seed`` (which must then not be ``None``).

    Returns
    -------
    eq : stability.Equilibrium
        The cell's steady state.
    x0, v0 : ndarray, shape (vehicles,)
        Initial positions (m) and speeds (m/s).

    Raises
    ------
    ValueError
        The law has no steady state at the run's headway (a non-finite speed), or the
        perturbation makes vehicles overlap: an initial headway below the vehicle length.

    Examples
    --------
    >>> eq, x0, v0 = initial_state(RingConfig(vehicles=30, L=660.0))
    >>> round(eq.speed, 9), x0.shape
    (10.0, (30,))
    >>> initial_state(RingConfig(perturbation=Perturbation(9.0)))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: overlapping vehicles in the initial state: the position perturbation (up to 9 m) leaves vehicle 91 4.842 m behind the one ahead, less than the vehicle length 5 m ...
    """  # noqa: E501 (a doctest's one-line error message)
    seed = config.seed if seed is None else seed
    if seed is None:
        raise ValueError("initial_state needs a seed (config.seed is None)")
    M = config.vehicles
    vd = config.vehicle_definition
    if vd is not None:  # every vehicle's own law: a common speed, a headway per vehicle
        eq = vd.equilibrium(config.model, config.headway)
    else:
        eq = equilibrium(_canonical(config.model), config.arrangement, config.headway, config.a)
    if not (np.all(np.isfinite(eq.headways)) and np.isfinite(eq.speed)):
        raise ValueError(f"the base law {config.model.base.name} has no steady state at headway "
                         f"h = {config.headway:g} m (equilibrium speed {eq.speed})")
    dx, dv = config.perturbation.draw(np.random.default_rng(seed), M)
    x0 = eq.positions(config.cells) + dx
    v0 = np.full(M, eq.speed) + dv
    h0 = ring_headways(x0, config.L)
    worst = int(np.argmin(h0))
    if not h0[worst] >= config.vehicle_length:
        raise ValueError(
            f"overlapping vehicles in the initial state: the position perturbation (up to "
            f"{config.perturbation.position:g} m) leaves vehicle {worst} {h0[worst]:.4g} m behind "
            f"the one ahead, less than the vehicle length {config.vehicle_length:g} m (equilibrium "
            f"headway {config.headway:g} m): use a smaller perturbation or a longer ring")
    return eq, x0, v0


def _start_state(config: RingConfig, start: tuple[Any, Any]) -> tuple[np.ndarray, np.ndarray]:
    """A given initial state, checked: ``vehicles`` finite positions (increasing around the ring,
    each at least a vehicle length behind the one ahead) and finite speeds."""
    M = config.vehicles
    x0, v0 = (np.array(s, dtype=float).reshape(-1) for s in start)
    if x0.shape != (M,) or v0.shape != (M,):
        raise ValueError(f"the start state must give {M} positions and {M} speeds, got {x0.size} and {v0.size}")
    if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(v0))):
        raise ValueError("the start state is not finite")
    h0 = ring_headways(x0, config.L)
    worst = int(np.argmin(h0))
    if not h0[worst] >= config.vehicle_length:
        raise ValueError(f"overlapping vehicles in the start state: vehicle {worst} is {h0[worst]:.4g} m behind "
                         f"the one ahead, less than the vehicle length {config.vehicle_length:g} m")
    return x0, v0


def _plan(config: RingConfig, given: tuple[Any, Any] | None = None) -> _Plan:
    model, M, dt = config.model, config.vehicles, config.dt
    seed = config.seed
    if seed is None:
        seed = int(cast(int, np.random.SeedSequence().entropy) % (2**63))
    eq, x0, v0 = initial_state(config, seed)
    if given is not None:  # the steady state of the configuration, the state given
        x0, v0 = _start_state(config, given)
    eq_h = np.tile(eq.headways, config.cells)

    headway_target = model.delay_target == "headway"
    vd = config.vehicle_definition
    own = vd if vd is not None and vd.own_delays else None
    cell = _cell_terms(model, config.arrangement, own)
    n = len(cell)
    tau_cell = own.delays(model)[:, 2] if own is not None else np.full(n, float(model.reaction_delay))
    rows: dict[str, list[Any]] = {k: [] for k in ("other", "wrap", "gaps", "w", "ol", "sl",
                                              "link", "tau", "self")}
    lags: list[tuple[int, float]] = [(0, 0.0)]

    def lag_id(lag: float) -> int:
        key = split_lag(lag, dt)
        if key not in lags:
            lags.append(key)
        return lags.index(key)

    tau_r = np.tile(tau_cell, M // n)
    tr_id = np.array([lag_id(float(t)) for t in tau_r], dtype=np.int64)
    start = [0]
    links = 0
    max_lag = float(tau_r.max())
    noise_max = config.delay_noise.max_value if config.delay_noise is not None else 0.0
    for i in range(M):
        for offset, weight, tau, is_link in cell[i % n]:
            j = i + offset
            ol = lag_id(tau_r[i] + tau)
            sl = ol if headway_target else int(tr_id[i])
            rows["other"].append(j % M)
            rows["wrap"].append(float(j // M))
            rows["gaps"].append(float(offset))  # signed: H = (x_o - x_s) / offset
            rows["w"].append(weight)
            rows["ol"].append(ol)
            rows["sl"].append(sl)
            rows["link"].append(links if is_link else -1)
            rows["tau"].append(tau)
            rows["self"].append(headway_target)
            links += int(is_link)
            max_lag = max(max_lag, tau_r[i] + tau + (noise_max if is_link else 0.0))
        start.append(len(rows["other"]))
    kinds = {"other": np.uint64, "ol": np.uint64, "sl": np.uint64, "link": np.int64, "self": np.bool_}
    terms: dict[str, np.ndarray] = {k: np.asarray(vv, dtype=kinds.get(k, np.float64)) for k, vv in rows.items()}
    terms["start"] = np.asarray(start, dtype=np.uint64)
    nl, fl = split_lag(max_lag, dt)
    lag_steps = nl + (1 if fl > 0 else 0)
    noise_rng = None
    if config.delay_noise is not None and links:
        noise_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
    laws, law_of, a = config.vehicle_laws()
    table = None
    base = model.base
    law_kind = np.zeros(M, dtype=np.int64)
    law_c = np.zeros((M, 1))
    if len(laws) == 1:  # one law (perhaps with per-vehicle a): the homogeneous kernel
        base = _BASES.setdefault(sp_key(laws[0]), laws[0])
    else:
        table = law_table(laws)
        if table is None:
            raise ValueError("the laws of this heterogeneous ring cannot be compiled vehicle by vehicle "
                             "(a law whose source is not a lambdified expression of h, Delta_v, v, a)")
        law_kind = table.kind[law_of]
        law_c = table.consts[law_of]
    return _Plan(config, seed, eq_h, float(eq.speed), x0, v0, terms, lags, tr_id, tau_r,
                 links, lag_steps, noise_rng, a, law_kind, law_c, table, base)


def _kernel_key(plan: _Plan) -> str:
    """Runs with the same key share one compiled kernel (one batch)."""
    return sp_key(plan.base) if plan.table is None else "laws:" + plan.table.key


class _NoiseStream:
    """Per-step delay noise of one run: draw ``d`` covers steps ``[d H, (d + 1) H)``."""

    def __init__(self, plan: _Plan) -> None:
        cfg = plan.config
        self.noise = cfg.delay_noise
        self.rng = plan.noise_rng
        self.links = plan.links
        hold = 0.0 if self.noise is None else self.noise.hold
        self.hold_steps = None if not np.isfinite(hold) else max(1, int(round(hold / cfg.dt)))
        self.current: np.ndarray | None = None
        self.current_index = -1

    def block(self, g0: int, n: int, width: int) -> np.ndarray:
        out = np.zeros((n, max(width, 1)))
        if self.rng is None:
            return out
        assert self.noise is not None  # a run draws delay noise only when it has some (_plan)
        if self.hold_steps is None:  # one draw per run
            if self.current is None:
                self.current = self.noise.sample(self.rng, self.links)
            out[:, : self.links] = self.current
            return out
        H = self.hold_steps
        d = (g0 + np.arange(n)) // H
        first = d[0] if self.current_index != d[0] else d[0] + 1
        count = d[-1] - first + 1
        fresh = self.noise.sample(self.rng, (max(count, 0), self.links))
        table = fresh if self.current_index != d[0] else np.vstack([cast(np.ndarray, self.current)[None], fresh])
        out[:, : self.links] = table[d - d[0]]
        self.current = table[-1]
        self.current_index = d[-1]
        return out


def _pad(arrays: list[np.ndarray], fill: float) -> np.ndarray:
    width = max(1, max(len(a) for a in arrays))
    out = np.full((len(arrays), width), fill, dtype=arrays[0].dtype)
    for b, a in enumerate(arrays):
        out[b, : len(a)] = a
    return out


def _run_group(plans: list[_Plan], backend: Backend,
               progress: Callable[[float], None] | None) -> list[SimulationResult]:
    cfg0 = plans[0].config
    B, M, N, dt, S = len(plans), cfg0.vehicles, cfg0.steps, cfg0.dt, cfg0.save_every
    table = {} if plans[0].table is None else {"table": plans[0].table}  # (the homogeneous call as before)
    parallel, serial = make_kernel(plans[0].base, jit=(backend == "numba"), **table)
    kernel = serial if B == 1 else parallel
    K = 1 if max(p.lag_steps for p in plans) == 0 else max(p.lag_steps for p in plans) + 1
    hx = np.empty((B, K, M))
    hv = np.empty((B, K, M))
    rk4 = cfg0.integrator == "rk4"
    # RK4 keeps the accelerations too (the Hermite derivatives of the speeds): 0 before t = 0
    ha = np.zeros((B, K, M) if rk4 else (B, 1, 1))
    for b, p in enumerate(plans):
        for g in range(-(K - 1), 1):
            hx[b, g % K] = p.x0 + p.v0 * (g * dt)
            hv[b, g % K] = p.v0
    frames = N // S + 1 if S else 1
    out_x = np.full((B, frames, M), np.nan)  # frames after a run ends early stay NaN
    out_v = np.full((B, frames, M), np.nan)
    out_x[:, 0] = hx[:, 0]
    out_v[:, 0] = hv[:, 0]

    def col(name: str, dtype: type = np.float64) -> np.ndarray:
        return np.array([getattr(p.config, name) for p in plans], dtype=dtype)

    T = [p.terms for p in plans]
    tab = {k: _pad([t[k] for t in T], -1 if k == "link" else 0) for k in T[0] if k != "start"}
    tab["gaps"][tab["gaps"] == 0] = 1.0
    start = np.stack([t["start"] for t in T])
    width = max(p.links for p in plans)
    has_noise = any(p.noise_rng is not None for p in plans)
    streams = [_NoiseStream(p) for p in plans]
    window = last_window(cfg0.T, dt)
    tail_v = np.full((B, window.samples, M), np.nan)  # samples after a run ends early stay NaN
    last_brake = np.full((B, M), -1, dtype=np.int64)
    prev_coll = np.zeros((B, M), dtype=np.bool_)
    counters = np.zeros((B, 6), dtype=np.int64)
    counters[:, 2:4] = -1  # last unsettled step; step of a non-finite state
    extremes = np.tile(np.array([np.inf, -np.inf, np.inf]), (B, 1))
    acc = np.zeros((B, M))
    nlag = max(len(p.lags) for p in plans)
    DX = np.zeros((B, nlag, M))
    DV = np.zeros((B, nlag, M))
    width_c = max(p.law_c.shape[1] for p in plans)
    law_c = np.zeros((B, M, width_c))
    for b, p in enumerate(plans):
        law_c[b, :, : p.law_c.shape[1]] = p.law_c
    args = (dt, K, col("L"), np.stack([p.a for p in plans]), np.stack([p.law_kind for p in plans]), law_c,
            col("a_max"), col("a_brake"), col("tau_safe"),
            col("vehicle_length"), col("cap_acceleration", np.bool_), col("emergency_braking", np.bool_),
            col("nonnegative_speed", np.bool_), col("settle_tol"),
            _pad([np.array([n for n, _ in p.lags], dtype=np.int64) for p in plans], 0),
            _pad([np.array([f for _, f in p.lags]) for p in plans], 0.0),
            np.stack([p.tr_id for p in plans]), np.stack([p.eq_h for p in plans]),
            start, tab["other"], tab["wrap"], tab["gaps"], tab["w"], tab["ol"], tab["sl"],
            tab["link"], tab["tau"],
            np.stack([p.tau_r for p in plans]), tab["self"])
    tic = time.perf_counter()
    g = 0
    while g < N:
        n = min(CHUNK_STEPS, N - g)
        if has_noise:
            noise = np.stack([s.block(g, n, width) for s in streams])
        else:
            noise = np.zeros((B, 1, 1))
        kernel(hx, hv, ha, RK4 if rk4 else EULER, g, n, g + n == N, *args, noise, has_noise, S, out_x, out_v, 0,
               window.start, window.every, tail_v, BRAKE_GAP, STOP_SPEED,
               last_brake, prev_coll, counters, extremes, acc, DX, DV)
        g += n
        if progress is not None:
            progress(g / N)
        if (counters[:, 3] >= 0).all():  # every run ended at a non-finite state
            if progress is not None:
                progress(1.0)
            break
    elapsed = time.perf_counter() - tic

    results = []
    for b, p in enumerate(plans):
        cfg = p.config
        stop = int(counters[b, 3])
        finite = stop < 0
        end = N if finite else stop  # the state the run ended with
        fx, fv = hx[b, end % K].copy(), hv[b, end % K].copy()
        with np.errstate(all="ignore"):  # a non-finite final state gives NaN metrics, quietly
            fh = ring_headways(fx, cfg.L)
            dev = fh - p.eq_h
            std, spread = float(np.std(fh)), float(dev.max() - dev.min())
        last_bad = int(counters[b, 2])
        settled = finite and last_bad < N
        advanced = N if finite else stop  # steps whose state was observed and advanced
        tail = tail_v[b]
        with np.errstate(all="ignore"):
            window_stats = (float(tail.mean()), mean_flow(tail, cfg.L), float(tail.std()))
        metrics = Summary(
            settled=settled,
            settling_time=(last_bad + 1) * dt if settled else None,
            final_headway_std=std,
            final_spread=spread,
            min_speed=float(extremes[b, 0]),
            max_speed=float(extremes[b, 1]),
            min_headway=float(extremes[b, 2]),
            braking_events=int(counters[b, 0]),
            collisions=int(counters[b, 1]),
            finite=finite,
            nonfinite_time=None if finite else stop * dt,
            braking_time=int(counters[b, 4]) * dt,
            vehicles_braked=int(np.sum(last_brake[b] >= 0)),
            stopped_fraction=int(counters[b, 5]) / (M * advanced) if advanced else math.nan,
            jams=count_jams(fv, JAM_SPEED_FRACTION * p.eq_speed),
            wave_speed_kmh=wave_speed(tail, window.interval, cfg.L, cfg.cells),
            mean_speed=window_stats[0],
            mean_flow=window_stats[1],
            speed_std=window_stats[2],
            window_start=window.start_time,
        )
        t = np.arange(frames) * (S * dt) if S else np.zeros(1)
        results.append(SimulationResult(cfg, p.seed, t, out_x[b], out_v[b], p.eq_h, p.eq_speed,
                                        metrics, fx, fv, elapsed))
    return results


def simulate_ensemble(
    configs: Sequence[RingConfig],
    backend: Backend = "numba",
    progress: Callable[[float], None] | None = None,
    starts: Sequence[tuple[Any, Any] | None] | None = None,
) -> list[SimulationResult]:
    """Run many configurations, advanced together along a batch axis.

    Runs sharing the base law (or the structures of their vehicles' laws), the integrator,
    vehicle count, ``T``, ``dt`` and save interval form one batch
    (parallel over runs); arrangements, connections, delays, seeds and every other parameter
    may differ within a batch. Each result equals that of :func:`simulate` on its own.
    Stored frames cost ``16 * vehicles`` bytes per frame and run: for large ensembles use
    ``save_interval=None`` (metrics and final state only) or a coarse interval.

    Parameters
    ----------
    configs : sequence of RingConfig
    backend : {"numba", "python"}
        Compiled kernel, or the same source as plain Python (slow; for checks).
    progress : callable, optional
        Called with the completed fraction (0..1) of each batch.
    starts : sequence of (positions, speeds) or None, optional
        Per run, an initial state to start from instead of the configuration's perturbed
        steady state (e.g. the final state of another run: ``SimulationResult.final_x``,
        ``final_v``); before ``t = 0`` the vehicles drive at these speeds. ``None`` entries
        (and ``starts=None``) keep the configuration's start.

    Examples
    --------
    >>> cfg = RingConfig(T=10.0, save_interval=None)
    >>> runs = simulate_ensemble([cfg.replace(seed=s) for s in (1, 2)])
    >>> [r.seed for r in runs]
    [1, 2]
    """
    configs = list(configs)
    if backend not in ("numba", "python"):
        raise ValueError(f"unknown backend {backend!r}: expected 'numba' or 'python'")
    given = [None] * len(configs) if starts is None else list(starts)
    if len(given) != len(configs):
        raise ValueError(f"{len(given)} start states for {len(configs)} configurations")
    plans = [_plan(c, st) for c, st in zip(configs, given)]
    groups: dict[tuple[Any, ...], list[int]] = {}
    for idx, c in enumerate(configs):
        key = (_kernel_key(plans[idx]), c.integrator, c.vehicles, c.steps, float(c.dt), c.save_every)
        groups.setdefault(key, []).append(idx)
    out: list[SimulationResult | None] = [None] * len(configs)
    for idxs in groups.values():
        for idx, res in zip(idxs, _run_group([plans[i] for i in idxs], backend, progress)):
            out[idx] = res
    return out  # type: ignore[return-value]


def simulate(
    config: RingConfig | None = None,
    backend: Backend = "numba",
    progress: Callable[[float], None] | None = None,
    start: tuple[Any, Any] | None = None,
) -> SimulationResult:
    """Run one ring-road experiment.

    Parameters
    ----------
    config : RingConfig, optional
        Default: the paper's setup with the no-connection model and platoons of 5.
    backend : {"numba", "python"}
    progress : callable, optional
        Called with the completed fraction (0..1).
    start : (positions, speeds), optional
        Start from this state instead of the perturbed steady state (see
        :func:`simulate_ensemble`).

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement
    >>> cfg = RingConfig(PlatoonModel("twoway", delay=0.35), Arrangement.uniform(4), T=20.0)
    >>> res = simulate(cfg)
    >>> res.x.shape, res.metrics.collisions
    ((21, 120), 0)
    """
    return simulate_ensemble([config or RingConfig()], backend=backend, progress=progress, starts=[start])[0]


def grid(base: RingConfig, **values: Sequence[Any]) -> list[RingConfig]:
    """Every combination of the given field values (a parameter sweep), as configurations.

    Parameters
    ----------
    base : RingConfig
        Fields not swept.
    **values : sequences
        Field name to the values it takes, e.g. ``seed=range(100), a=[0.5, 0.6]``. The last
        field varies fastest.

    Examples
    --------
    >>> cfgs = grid(RingConfig(T=10.0), a=[0.5, 0.6], seed=range(3))
    >>> len(cfgs), [(c.a, c.seed) for c in cfgs[:4]]
    (6, [(0.5, 0), (0.5, 1), (0.5, 2), (0.6, 0)])
    """
    names = list(values)
    return [base.replace(**dict(zip(names, combo)))
            for combo in itertools.product(*(list(values[n]) for n in names))]
