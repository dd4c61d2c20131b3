"""Simulation sweeps: a ring-road run at every point of a parameter grid, summarized by its metrics.

Each point is one :class:`~simulate.RingConfig` (the ``ringsim`` defaults, i.e. the paper's
Section 4, for every parameter the grid does not give) with ``save_interval=None``; a chunk's
configurations go through :func:`simulate.simulate_ensemble` together, which advances runs of
equal vehicle count and duration as one batch (each run's arithmetic stays its own, so a run's
result does not depend on its batch). The variables are the run's :class:`~simulate.Summary`:
``settled``, ``settling_time`` (NaN when not settled), ``final_headway_std``, ``final_spread``,
``min_speed``, ``max_speed``, ``min_headway``, ``braking_events``, ``collisions``, ``finite``.

Seeds
-----
A point's seed is its ``seed`` parameter (an axis, e.g. ``seed=range(1000)``, or the fixed value,
default 0), used unchanged as ``RingConfig.seed``: it draws the initial perturbation (positions,
then speeds) and, through ``SeedSequence(seed, spawn_key=(1,))``, the delay noise. Nothing else
feeds the random numbers, so a point's run is exactly ``ringsim`` with the same options and
``--seed`` (whatever chunk, worker or executor ran it), and points that differ only in other
parameters share their random perturbation (common random numbers: differences between
parameter values are not blurred by different draws).

The ring length is ``L = h * vehicles`` unless ``L`` itself is given.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from itertools import product
from typing import Any, ClassVar

import numpy as np

from stability.base import CarFollowingModel, ovm
from stability.model_parameters import MODEL_PARAMETERS, PlatoonSweepTask, explicit_parameters, schema_parameter
from stability.sweeps import Grid, Parameter, SweepRun, Variable, run_sweep

from .config import DelayNoise, Perturbation, RingConfig
from .limits import check_workload, estimate_workload
from .metrics import summary_table

__all__ = ["SimulationTask", "simulation_sweep", "SEED_RULE"]

SEED_RULE = ("seed of a point = its seed coordinate (or the fixed seed), used as RingConfig.seed: "
             "the run equals ringsim with the same options and --seed")


def _p(*args, **kw) -> Parameter:
    return Parameter(*args, **kw)


_PARAMETERS: dict[str, Parameter] = {
    **MODEL_PARAMETERS,
    "N": replace(MODEL_PARAMETERS["N"], default=5),  # the ringsim defaults
    "connection": replace(MODEL_PARAMETERS["connection"], default="none"),
    "a": schema_parameter("a", float),
    "h": _p("h", float, 22.0, "m", "equilibrium headway (L = h * vehicles)", minimum=0, exclusive=True),
    "L": _p("L", float, None, "m", "ring length", minimum=0, exclusive=True, none="h * vehicles"),
    "vehicles": schema_parameter("vehicles", int),
    "T": schema_parameter("T", float),
    "dt": schema_parameter("dt", float),
    "seed": schema_parameter("seed", int),
    # the Dataset keeps RingConfig's name; the command's flag is --acc-max
    "a_max": schema_parameter("acc_max", float, "a_max"),
    "a_brake": schema_parameter("a_brake", float),
    "tau_safe": schema_parameter("tau_safe", float),
    "vehicle_length": schema_parameter("vehicle_length", float),
    "cap_acceleration": _p("cap_acceleration", bool, True, None, "maximum-acceleration cap",
                           sweepable=False),
    "emergency_braking": _p("emergency_braking", bool, True, None, "emergency braking", sweepable=False),
    "nonnegative_speed": _p("nonnegative_speed", bool, True, None, "speeds clipped at 0", sweepable=False),
    "perturbation": _p("perturbation", float, 2.5, "m", "initial position perturbation amplitude",
                       minimum=0),
    "speed_perturbation": _p("speed_perturbation", float, 2.5, "m/s",
                             "initial speed perturbation amplitude", minimum=0),
    "mode": _p("mode", int, None, "1", "Fourier mode of a deterministic perturbation",
               none="random (uniform draws from the seed)"),
    "delay_noise": _p("delay_noise", str, "none", None, "random part r_d of the delays",
                      choices=("none", "uniform", "exponential")),
    "delay_noise_scale": _p("delay_noise_scale", float, 0.2, "s", "scale of r_d", minimum=0),
    "delay_noise_hold": _p("delay_noise_hold", float, 0.0, "s", "seconds a delay draw is held",
                           minimum=0, finite=False),
    "settle_tol": _p("settle_tol", float, 0.1, "m", "headway spread tolerance of 'settled'",
                     minimum=0, exclusive=True),
}

_VARIABLES = [
    Variable("settled", "bool", None, "headway spread below settle_tol from some time to the end"),
    Variable("settling_time", "f8", "s", "time from which the spread stays below settle_tol (NaN: not settled)"),
    Variable("final_headway_std", "f8", "m", "standard deviation of the headways at T"),
    Variable("final_spread", "f8", "m", "spread of the headway deviations from equilibrium at T"),
    Variable("min_speed", "f8", "m/s", "smallest speed of any vehicle at any step"),
    Variable("max_speed", "f8", "m/s", "largest speed of any vehicle at any step"),
    Variable("min_headway", "f8", "m", "smallest headway of any vehicle at any step"),
    Variable("braking_events", "i8", "1", "onsets of emergency braking"),
    Variable("collisions", "i8", "1", "onsets of a headway below the vehicle length"),
    Variable("finite", "bool", None, "no NaN or infinity in any state (a non-finite state ends the run)"),
]

#: Bytes of one batch of runs advanced together (a chunk is split into batches below this).
BATCH_BYTES = 2**30
#: Distinct initial states checked for overlapping vehicles before a sweep (beyond: the corners).
INITIAL_CHECKS = 20000
_INITIAL_KEYS = ("seed", "perturbation", "mode", "vehicles", "L", "h", "vehicle_length", "N",
                 "arrangement", "a")

# numba's workqueue threading layer must not be entered from two threads at once (a Dask worker
# with several threads); one chunk at a time per process is the safe choice.
_KERNEL_LOCK = threading.Lock()


@dataclass(eq=False)
class SimulationTask(PlatoonSweepTask):
    """Ring-road runs at each point of a grid.

    Parameters
    ----------
    base : CarFollowingModel, optional
        Base car-following law of every vehicle (default: the OVM with the paper's cosine OVF).
    force : bool
        Run points beyond the size limits of :mod:`simulate.limits`, or linear runs
        (``cap_acceleration``, ``emergency_braking`` and ``nonnegative_speed`` all off) whose
        time step is beyond the explicit scheme's stability limit (:mod:`simulate.scheme`).
        Not part of the sweep's identity: it changes what is refused, not the results.

    Checks before any work (:meth:`prepare`): every corner of the grid is a valid configuration
    within the limits; no point starts with overlapping vehicles (every distinct initial state
    up to :data:`INITIAL_CHECKS`, else the corners); no model option given explicitly is
    without effect at every point (e.g. ``p`` without the two-way connection, ``a_max`` without
    the cap). A time step beyond the stability limit with the nonlinear modifications on is
    reported in :attr:`warnings`.

    Sweep parameters (:class:`~stability.sweeps.grid.Grid` names, ``ringsim`` defaults): ``N`` (5) or
    ``arrangement``, ``connection`` ("none"), ``p``, ``delay``, ``delay_bwd``,
    ``reaction_delay``, ``a`` (0.6), ``h`` (22) or ``L``, ``vehicles`` (120), ``T`` (4000),
    ``dt``, ``seed`` (0), ``a_max``, ``a_brake``, ``tau_safe``, ``vehicle_length``,
    ``perturbation``, ``speed_perturbation``, ``mode``, ``delay_noise``, ``delay_noise_scale``,
    ``delay_noise_hold``, ``settle_tol``; fixed only: ``delay_target``, ``cap_acceleration``,
    ``emergency_braking``, ``nonnegative_speed``.

    Examples
    --------
    >>> task = SimulationTask()
    >>> g = task.prepare(Grid.of(seed=[1, 2], vehicles=30, T=20.0))
    >>> cfg = task.config(g.points([1])[0])
    >>> cfg.seed, cfg.L, cfg.save_interval
    (2, 660.0, None)
    """

    force: bool = False
    _warnings: list = field(default_factory=list, init=False, repr=False)

    kind: ClassVar[str] = "simulate"
    parameters: ClassVar[dict[str, Parameter]] = _PARAMETERS
    chunk_cap: ClassVar[int] = 500
    unit: ClassVar[str] = "runs"

    # -- grid -----------------------------------------------------------------------------------
    def defaults(self, given: set[str]) -> dict[str, Any]:
        if "h" in given and "L" in given:
            raise ValueError("give either h or L, not both")
        out = super().defaults(given)
        out.pop("h" if "L" in given else "L", None)
        return out

    def noise_kinds(self, grid: Grid) -> list[str]:
        return grid.values_of("delay_noise")

    def prepare(self, grid: Grid) -> Grid:
        """The grid validated and completed (see the class docstring for the checks)."""
        given = grid.given()
        out = super().prepare(grid)
        fixed = out.fixed_dict
        given = explicit_parameters(out, given, self.parameters)
        if all(k == "none" for k in out.values_of("delay_noise")):
            for name in ("delay_noise_scale", "delay_noise_hold"):
                if name in given:
                    raise ValueError(f"{name}: no effect without random delays (delay_noise)")
        for name, switch, flag in (("a_max", "cap_acceleration", "--no-cap"),
                                   ("a_brake", "emergency_braking", "--no-braking"),
                                   ("tau_safe", "emergency_braking", "--no-braking")):
            if name in given and not fixed[switch]:
                raise ValueError(f"{name}: no effect with {switch} off ({flag} or --linear)")
        self._check_initial_states(out)
        return out

    @property
    def warnings(self) -> tuple[str, ...]:
        """Warnings of the last :meth:`prepare` (a time step beyond the scheme's stability
        limit with the nonlinear modifications on, at some corner of the grid)."""
        return tuple(getattr(self, "_warnings", ()))

    def _check_initial_states(self, grid: Grid) -> None:
        """Every distinct initial state (up to :data:`INITIAL_CHECKS`) free of overlaps."""
        from .ring import initial_state

        keys = list(_INITIAL_KEYS)
        if grid.fixed_dict.get("delay_target") == "remote":  # the steady state moves with the model
            keys += ["connection", "p", "delay", "delay_bwd", "reaction_delay"]
        keys = [k for k in keys if k in grid.names]
        sizes = [len(ax.values) for ax in grid.axes if ax.name in keys]
        if int(np.prod(sizes, dtype=np.int64)) > INITIAL_CHECKS:
            return  # the corners were checked by check()
        axes = [ax for ax in grid.axes if ax.name in keys]
        for combo in product(*(ax.values for ax in axes)):
            pt = {**grid.fixed_dict, **{ax.name: ax.values[0] for ax in grid.axes},
                  **dict(zip((ax.name for ax in axes), combo))}
            try:
                initial_state(self.config(pt))
            except ValueError as exc:
                where = ", ".join(f"{ax.name}={v}" for ax, v in zip(axes, combo))
                raise ValueError(f"{exc} (at {where})" if where else str(exc)) from None

    def check(self, grid: Grid) -> None:
        """Build the configurations at the corners of the grid (each axis's smallest and largest
        value, every value of short or non-numeric axes): the constraints between parameters
        (cell size dividing the vehicles, ring long enough, delay shorter than the run) are
        monotone in each, so a grid whose corners are valid is valid. Each corner is also held
        to the size limits (:func:`simulate.limits.check_workload`) and to the time step's
        stability limit (:func:`simulate.scheme.step_limit`)."""
        from .ring import initial_state
        from .scheme import step_limit

        warnings: list[str] = []
        limits: dict[tuple[Any, ...], Any] = {}
        choices = []
        for ax in grid.axes:
            vals = list(ax.values)
            if len(vals) > 3 and all(isinstance(v, (int, float)) for v in vals):
                vals = [min(vals), max(vals)]
            if ax.name in ("vehicles", "arrangement", "N"):  # divisibility is not monotone
                vals = list(ax.values)
            choices.append(vals)
        combos = product(*choices)
        for k, combo in enumerate(combos):
            if k >= 4096:
                break
            pt = {**grid.fixed_dict, **dict(zip(grid.names, combo))}
            try:
                cfg = self.config(pt)
                check_workload(cfg, force=self.force)
                initial_state(cfg)
                key = (cfg.model, cfg.arrangement, cfg.headway, cfg.a, cfg.dt)
                if key not in limits:
                    limits[key] = step_limit(cfg)
                lim = limits[key]
                if not lim.stable:
                    linear = not (cfg.cap_acceleration or cfg.emergency_braking or cfg.nonnegative_speed)
                    if linear and not self.force:
                        raise ValueError(f"{lim.message()} (refused for linear runs: nothing bounds "
                                         "the error; force runs it anyway)")
                    if lim.message() not in warnings:
                        warnings.append(lim.message())
            except ValueError as exc:
                where = ", ".join(f"{n}={v}" for n, v in zip(grid.names, combo))
                raise ValueError(f"{exc} (at {where})" if where else str(exc)) from None
        self._warnings = warnings

    def attrs(self, grid: Grid) -> dict[str, Any]:
        return {**super().attrs(grid), "seed_rule": SEED_RULE,
                "save_interval": "none (metrics are measured at every step)"}

    def variables(self, grid: Grid) -> list[Variable]:
        return list(_VARIABLES)

    # -- evaluation -----------------------------------------------------------------------------
    def config(self, pt: dict[str, Any]) -> RingConfig:
        """The run of one point (``ValueError`` if its parameters are inconsistent)."""
        model, cell = self.model(pt), self.cell(pt)
        L = pt["L"] if pt.get("L") is not None else pt["h"] * pt["vehicles"]
        noise = None
        if pt["delay_noise"] != "none":
            noise = DelayNoise(pt["delay_noise"], pt["delay_noise_scale"], pt["delay_noise_hold"])
        if not math.isfinite(L):
            raise ValueError(f"ring length L = {L!r} is not finite")
        return RingConfig(
            model=model, arrangement=cell, vehicles=pt["vehicles"], L=L, T=pt["T"], dt=pt["dt"],
            a=pt["a"], a_max=pt["a_max"], a_brake=pt["a_brake"], tau_safe=pt["tau_safe"],
            vehicle_length=pt["vehicle_length"], cap_acceleration=pt["cap_acceleration"],
            emergency_braking=pt["emergency_braking"], nonnegative_speed=pt["nonnegative_speed"],
            perturbation=Perturbation(pt["perturbation"], pt["speed_perturbation"], pt["mode"]),
            delay_noise=noise, seed=pt["seed"], save_interval=None, settle_tol=pt["settle_tol"],
        )

    def evaluate(self, grid: Grid, indices: Iterable[int]) -> dict[str, np.ndarray]:
        from .ring import simulate_ensemble

        configs = [self.config(pt) for pt in grid.points(indices)]
        results = []
        with _KERNEL_LOCK:
            for batch in _batches(configs, BATCH_BYTES):  # a run's result is batch-independent
                results += simulate_ensemble(batch)
        table = summary_table(results)
        return {v.name: np.asarray(table[v.name], dtype=v.dtype) for v in _VARIABLES}


def _batches(configs: list[RingConfig], limit: int) -> list[list[RingConfig]]:
    """Consecutive runs in batches of at most ``limit`` estimated bytes (at least one run each)."""
    out: list[list[RingConfig]] = []
    size = 0
    for cfg in configs:
        b = estimate_workload(cfg).bytes
        if not out or size + b > limit:
            out.append([])
            size = 0
        out[-1].append(cfg)
        size += b
    return out


def simulation_sweep(out=None, *, base: CarFollowingModel | None = None, chunk: int | None = None,
                     workers: int | None = None, scheduler=None, progress=None, on_chunk=None,
                     fresh: bool = False, force: bool = False, **params: Any) -> SweepRun:
    """Run a simulation sweep: ``params`` are the grid (lists are axes, scalars fixed values).

    See :class:`SimulationTask` for the parameters and ``force``, and
    :func:`stability.sweeps.runner.run_sweep` for the other arguments.

    Examples
    --------
    >>> run = simulation_sweep(connection="twoway", N=4, delay=[0.0, 0.8], seed=range(3),
    ...                        vehicles=32, T=30.0, workers=1)
    >>> run.dataset["settled"].dims, run.computed, run.dataset.attrs["vehicles"]
    (('delay', 'seed'), 6, 32)
    """
    task = SimulationTask(base=ovm() if base is None else base, force=force)
    return run_sweep(task, Grid.of(**params), out, chunk=chunk, workers=workers, scheduler=scheduler,
                     progress=progress, on_chunk=on_chunk, fresh=fresh)
