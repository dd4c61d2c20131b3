"""Simulation sweeps: a ring-road run at every point of a parameter grid, summarized by its metrics.

Each point is one :class:`~simulate.RingConfig` (the ``ringsim`` defaults, i.e. the paper's
Section 4, for every parameter the grid does not give) with ``save_interval=None``; a chunk's
configurations go through :func:`simulate.simulate_ensemble` together, which advances runs of
equal vehicle count and duration as one batch (each run's arithmetic stays its own, so a run's
result does not depend on its batch). The variables are the run's :class:`~simulate.Summary`:
``settled``, ``settling_time`` (NaN when not settled), ``final_headway_std``, ``final_spread``,
``min_speed``, ``max_speed``, ``min_headway``, ``braking_events`` (episodes), ``collisions``,
``finite``, and what ring-road studies report (:mod:`simulate.metrics`): ``braking_time``,
``vehicles_braked``, ``stopped_fraction``, ``jams``, ``wave_speed_kmh``, and over the last
window ``mean_speed``, ``mean_flow`` and ``speed_std``.

Fundamental diagram
-------------------
A sweep over ring lengths (``h`` or ``L``) gives flow and mean speed against density:
:func:`fundamental_diagram` puts them beside the model's equilibrium curve
``q = rho V(1/rho)`` and the densities at which :mod:`stability` predicts the same ring
(vehicles, cell, model, ``a``) to be linearly unstable (:func:`stability.stability_map` on a
fine grid of headways, each edge refined by bisection); :func:`simulate.plot.plot_fundamental_diagram`
draws it (``platoon-sweep simulate ... --figure FILE``).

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
from typing import TYPE_CHECKING, Any, ClassVar, cast

import numpy as np

from stability.base import CarFollowingModel, ovm
from stability.model_parameters import MODEL_PARAMETERS, PlatoonSweepTask, explicit_parameters, schema_parameter
from stability.sweeps import Grid, Parameter, SweepRun, Variable, run_sweep
from stability.vehicles import VehicleSpec  # (re-exported: platoon-sweep simulate's vehicles)

from .config import DelayNoise, Perturbation, RingConfig
from .limits import check_workload, estimate_workload
from .metrics import BRAKE_GAP, WINDOW, WINDOW_SAMPLE, summary_table

if TYPE_CHECKING:
    from stability.arrangement import Arrangement
    from stability.vehicles import VehicleRing

__all__ = ["SimulationTask", "simulation_sweep", "SEED_RULE", "FundamentalDiagram", "fundamental_diagram",
           "unstable_headways", "check_fd_grid", "FD_AXES", "DECIDE_E_FOLDS", "VehicleSpec", "vehicle_ring_at"]

#: The axes a fundamental diagram's sweep may have: one of ``h`` and ``L`` (the density), and seeds.
FD_AXES = ("h", "L", "seed")
#: e-folds of growth (``max Re lambda T``) an unstable run needs to show its prediction.
DECIDE_E_FOLDS = 3.0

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
    "integrator": _p("integrator", str, "euler", None, "time integrator (the paper's modified Euler, or RK4)",
                     choices=("euler", "rk4")),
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
    Variable("braking_time", "f8", "s", "time spent braking, summed over vehicles (vehicle-seconds)"),
    Variable("vehicles_braked", "i8", "1", "vehicles that braked at least once"),
    Variable("stopped_fraction", "f8", "1", "fraction of the vehicle-time below 1 m/s"),
    Variable("jams", "i8", "1", "clusters of vehicles slower than half the equilibrium speed at T"),
    Variable("wave_speed_kmh", "f8", "km/h", "propagation speed of the dominant wave over the last window, "
             "negative upstream (NaN: no wave)"),
    Variable("mean_speed", "f8", "m/s", "mean speed over the last window"),
    Variable("mean_flow", "f8", "veh/h", "mean flow rho * mean_speed over the last window"),
    Variable("speed_std", "f8", "m/s", "standard deviation of the speeds over the last window"),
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
    vehicle_spec : VehicleSpec, optional
        Heterogeneous vehicles (``--hdv-param``, ``--cav-param``, ``--hdv-base``, ``--cav-base``,
        ``--ring``), built at every point for its cell with the point's seed
        (:func:`vehicle_ring_at`); part of the sweep's identity.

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
    ``delay_noise_hold``, ``settle_tol``, ``integrator`` ("euler"); fixed only: ``delay_target``,
    ``cap_acceleration``,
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
    vehicle_spec: VehicleSpec | None = None
    _warnings: list = field(default_factory=list, init=False, repr=False)

    def identity(self) -> dict[str, Any]:
        """The base law, and the heterogeneous vehicles' description when there is one."""
        out = super().identity()
        if self.vehicle_spec is not None:
            out["vehicles"] = self.vehicle_spec.describe()
        return out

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
                key = (cfg.model, cfg.arrangement, cfg.headway, cfg.a, cfg.dt, cfg.vehicle_ring)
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
                "save_interval": "none (metrics are measured at every step)",
                "last_window": f"the last min({WINDOW:g} s, T/2), sampled every {WINDOW_SAMPLE:g} s",
                "braking_episode_gap": f"{BRAKE_GAP:g} s"}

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
        ring = None
        if self.vehicle_spec is not None:
            ring = vehicle_ring_at(self.vehicle_spec, cell, pt["vehicles"], pt["seed"])
            cell = ring.arrangement
        return RingConfig(
            model=model, arrangement=cell, vehicle_ring=ring, vehicles=pt["vehicles"], L=L, T=pt["T"], dt=pt["dt"],
            a=pt["a"], a_max=pt["a_max"], a_brake=pt["a_brake"], tau_safe=pt["tau_safe"],
            vehicle_length=pt["vehicle_length"], cap_acceleration=pt["cap_acceleration"],
            emergency_braking=pt["emergency_braking"], nonnegative_speed=pt["nonnegative_speed"],
            perturbation=Perturbation(pt["perturbation"], pt["speed_perturbation"], pt["mode"]),
            delay_noise=noise, seed=pt["seed"], save_interval=None, settle_tol=pt["settle_tol"],
            integrator=pt["integrator"],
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


def vehicle_ring_at(spec: VehicleSpec, cell: Arrangement, vehicles: int, seed: int) -> VehicleRing:
    """The heterogeneous ring of one run, as ``ringsim`` builds it from the same options.

    A ring whose values are drawn per vehicle (or given row by row in a ring file) is the whole
    ring, every vehicle drawn on its own from ``seed`` (as ``stabmap --ring-vehicles`` reads
    it); otherwise the cell repeats.

    Raises
    ------
    ValueError
        One line: an unknown parameter, a malformed distribution, a bad ring file, a ring file
        whose vehicles do not make up the ring, a class option for a class the ring lacks.
    """
    ring = spec.ring(cell, seed)
    if ring is None:
        raise ValueError("no heterogeneous vehicles given")
    for cls, params, base in (("hdv", spec.hdv_params, spec.hdv_base), ("cav", spec.cav_params, spec.cav_base)):
        if (params or base) and not (ring.classes == cls).any():
            flag = f"--{cls}-param" if params else f"--{cls}-base"
            raise ValueError(f"{flag} has no effect: the ring ({ring.arrangement.label}) has no {cls.upper()}s")
    n = ring.size
    if vehicles % n:
        where = f"the ring file has {n} vehicles" if spec.ring_file else f"the cell has {n} vehicles"
        raise ValueError(f"--vehicles {vehicles}: {where}, which does not divide {vehicles}")
    if ring.rows is not None and vehicles != n:
        raise ValueError(f"--vehicles {vehicles}: the ring file gives {n} vehicles one by one "
                         f"(use --vehicles {n})")
    if ring.random and vehicles != n:
        ring = ring.repeated(vehicles // n)  # the whole ring, every vehicle drawn on its own
    return ring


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


# -- the fundamental diagram ------------------------------------------------------------------
@dataclass(frozen=True)
class FundamentalDiagram:
    """Flow and mean speed against density from ring-road runs, beside the model's equilibrium
    curve and its linearly unstable densities (:func:`fundamental_diagram`).

    Attributes
    ----------
    density : ndarray
        Density of each run, ``vehicles / L``, veh/km.
    flow, speed : ndarray
        Mean flow (veh/h) and mean speed (m/s) of each run over its last window.
    settled : ndarray of bool
        Whether each run settled.
    curve_density, curve_flow, curve_speed : ndarray
        The equilibrium curve: ``q = rho V(1/rho)`` (veh/km, veh/h, m/s).
    unstable : tuple of (float, float)
        Density intervals (veh/km) where :mod:`stability` predicts the ring to be linearly
        unstable, within the densities swept (an interval reaching a swept end stops there).
    neutral : tuple of (float, float)
        Density intervals (veh/km) where the optimal velocity function is flat (free flow
        beyond ``h_f``, standstill below ``h_s``): nothing restores a headway, so a perturbed
        ring neither settles nor grows.
    label : str
        The model, ring and sensitivity, for titles.
    growth_rate : ndarray
        Largest real part of the ring's characteristic roots at each run's density
        (:func:`stability.spectrum` over its modes), 1/s; 0 where the OVF is flat.
    T : float
        Duration of the runs, s.

    A run is predicted to settle outside both kinds of interval. Inside the unstable band, near
    its edges (or all across a band of slow growth) a perturbation grows too little within
    ``T`` to show: such a run is not :attr:`decided` (``growth_rate T < DECIDE_E_FOLDS``), and only
    decided runs count as :attr:`disagreements`.
    """

    density: np.ndarray
    flow: np.ndarray
    speed: np.ndarray
    settled: np.ndarray
    curve_density: np.ndarray
    curve_flow: np.ndarray
    curve_speed: np.ndarray
    unstable: tuple[tuple[float, float], ...]
    label: str
    neutral: tuple[tuple[float, float], ...] = ()
    growth_rate: np.ndarray | None = None
    T: float = math.inf

    def predicted_unstable(self, density: Any) -> np.ndarray:
        """Whether each density (veh/km) lies in a predicted unstable interval.

        Examples
        --------
        >>> fd = FundamentalDiagram(*[np.zeros(0)] * 7, unstable=((20.0, 40.0),), label="")
        >>> fd.predicted_unstable([10.0, 30.0]).tolist()
        [False, True]
        """
        return _inside(density, self.unstable)

    def predicted_settled(self, density: Any) -> np.ndarray:
        """Whether a run at each density (veh/km) is predicted to settle: neither unstable nor
        neutral.

        Examples
        --------
        >>> fd = FundamentalDiagram(*[np.zeros(0)] * 7, unstable=((20.0, 40.0),), label="",
        ...                         neutral=((0.0, 10.0),))
        >>> fd.predicted_settled([5.0, 15.0, 30.0]).tolist()
        [False, True, False]
        """
        return ~(_inside(density, self.unstable) | _inside(density, self.neutral))

    @property
    def decided(self) -> np.ndarray:
        """Runs whose prediction a run of length ``T`` can show (see the class docstring)."""
        if self.growth_rate is None:
            return np.ones(self.density.shape, dtype=bool)
        slow = self.predicted_unstable(self.density) & (self.growth_rate * self.T < DECIDE_E_FOLDS)
        decided: np.ndarray = ~slow
        return decided

    @property
    def disagreements(self) -> np.ndarray:
        """Densities (veh/km) of the :attr:`decided` runs whose outcome differs from the
        prediction (:meth:`predicted_settled`)."""
        wrong = (self.settled != self.predicted_settled(self.density)) & self.decided
        return cast(np.ndarray, self.density[wrong])


def _inside(density: Any, intervals: Iterable[tuple[float, float]]) -> np.ndarray:
    rho = np.atleast_1d(np.asarray(density, dtype=float))
    out = np.zeros(rho.shape, dtype=bool)
    for lo, hi in intervals:
        out |= (rho >= lo) & (rho <= hi)
    return out


def unstable_headways(model: Any, cell: Any, vehicles: int, a: float, lo: float, hi: float,
                      points: int = 61, refine: int = 2, sub: int = 32) -> list[tuple[float, float]]:
    """Headway intervals (m) within ``[lo, hi]`` where the ring of ``vehicles`` vehicles is
    linearly unstable at sensitivity ``a``.

    :func:`stability.stability_map` (the finite ring's discrete modes) on ``points`` headways;
    then ``refine`` times, ``sub`` headways inside every grid interval where the verdict changes
    (all edges in one call), so each edge is located to ``(hi - lo) / ((points - 1) (sub + 1)^refine)``.
    Where the optimal velocity function is flat (``V'(h) = 0``: below ``h_s``, above ``h_f``)
    the ring is neutral, not unstable.

    Examples
    --------
    >>> from stability import Arrangement, PlatoonModel
    >>> band = unstable_headways(PlatoonModel("ovm"), Arrangement.uniform(1), 60, 1.5, 10.0, 40.0)
    >>> [(round(float(x), 2), round(float(y), 2)) for x, y in band]   # a < 2 V'(h), nearly
    [(14.65, 29.35)]
    """
    from stability import stability_map

    a_max = max(5.0, 2.0 * float(a))

    def unstable(hs: np.ndarray) -> np.ndarray:
        out = np.zeros(hs.shape, dtype=bool)
        # where the OVF is flat (V' = 0) nothing restores a headway and nothing grows: neutral
        live = np.asarray(model.base.slope(hs) > 1e-9) if model.base.ovf is not None else np.ones(hs.shape, bool)
        if live.any():
            smap = stability_map(model, cell, headways=hs[live], ring_vehicles=int(vehicles), a_max=a_max)
            out[live] = [not pt.stable_a.contains(a) for pt in smap.curves[0].points]
        return out

    hs = np.linspace(float(lo), float(hi), int(points))
    flags = unstable(hs)
    # brackets (x0, x1, verdict at x0, verdict at x1) around every change of verdict
    brackets = [(hs[i], hs[i + 1], bool(flags[i]), bool(flags[i + 1]))
                for i in np.flatnonzero(flags[1:] != flags[:-1])]
    for _ in range(refine):
        if not brackets:
            break
        inner = [np.linspace(x0, x1, sub + 2) for x0, x1, _, _ in brackets]
        found = unstable(np.concatenate([x[1:-1] for x in inner]))
        new = []
        for k, (x, (_, _, f0, f1)) in enumerate(zip(inner, brackets)):
            f = np.concatenate(([f0], found[k * sub:(k + 1) * sub], [f1]))
            new += [(x[j], x[j + 1], bool(f[j]), bool(f[j + 1])) for j in np.flatnonzero(f[1:] != f[:-1])]
        brackets = new
    edges = [0.5 * (x0 + x1) for x0, x1, _, _ in brackets]
    bounds = [float(lo), *edges, float(hi)]
    # the verdict alternates from one edge to the next, starting with the first headway's
    return [(bounds[k], bounds[k + 1]) for k in range(len(bounds) - 1) if bool(flags[0]) != (k % 2 == 1)]


def fundamental_diagram(dataset: Any, task: SimulationTask, grid: Grid, points: int = 61) -> FundamentalDiagram:
    """The fundamental diagram of a simulation sweep over ring lengths.

    Parameters
    ----------
    dataset : xarray.Dataset
        The sweep's results (the ``dataset`` of its :class:`~stability.sweeps.SweepRun`).
    task : SimulationTask
        The sweep's task (its base law).
    grid : Grid
        The sweep's grid: its axes only ``h`` or ``L`` (one of them, the density) and ``seed``
        (:func:`check_fd_grid`); every other parameter fixed.
    points : int
        Headways of the stability check before the edges are refined.

    Returns
    -------
    FundamentalDiagram

    Examples
    --------
    >>> g = Grid.of(h=[15.0, 30.0], vehicles=20, T=20.0)
    >>> task = SimulationTask()
    >>> run = run_sweep(task, g, None, workers=1)
    >>> fd = fundamental_diagram(run.dataset, task, task.prepare(g), points=7)
    >>> fd.density.round(2).tolist(), fd.settled.tolist()
    ([66.67, 33.33], [False, False])
    """
    from stability import equilibrium
    from stability.plot import arrangement_words

    check_fd_grid(grid)
    fixed = grid.fixed_dict
    pt = {**fixed, **{ax.name: ax.values[0] for ax in grid.axes}}
    model, cell = task.model(pt), task.cell(pt)
    vehicles, a = int(fixed["vehicles"]), float(fixed["a"])
    h = _headways(dataset, grid, vehicles)
    density = 1000.0 / h
    flow = np.asarray(dataset["mean_flow"].values, dtype=float)
    speed = np.asarray(dataset["mean_speed"].values, dtype=float)
    settled = np.asarray(dataset["settled"].values, dtype=bool)
    length = float(fixed["vehicle_length"])
    curve_h = np.geomspace(length * 1.0001, max(1000.0, float(h.max()) * 1.5), 400)
    curve_v = np.array([equilibrium(model, cell, float(x), a).speed for x in curve_h])
    lo, hi = float(h.min()), float(h.max())
    band = unstable_headways(model, cell, vehicles, a, lo, hi, points) if hi > lo else []
    unstable = tuple(sorted((1000.0 / y, 1000.0 / x) for x, y in band))
    neutral: list[tuple[float, float]] = []
    if model.base.ovf is not None:
        h_lo, h_hi = model.base.ovf.sensitive_range
        if lo < h_lo:
            neutral.append((1000.0 / min(h_lo, hi), 1000.0 / lo))
        if hi > h_hi:
            neutral.append((1000.0 / hi, 1000.0 / max(h_hi, lo)))
    ring = f"{arrangement_words(cell)}, " if model.connection != "ovm" else ""
    label = f"{model.label}; {ring}{vehicles} vehicles, a = {a:g} 1/s"
    growth = _growth_rates(model, cell, vehicles, a, h.ravel())
    return FundamentalDiagram(density.ravel(), flow.ravel(), speed.ravel(), settled.ravel(),
                              1000.0 / curve_h, 3.6 * curve_v * 1000.0 / curve_h, curve_v, unstable, label,
                              tuple(sorted(neutral)), growth, float(fixed["T"]))


def _growth_rates(model: Any, cell: Any, vehicles: int, a: float, h: np.ndarray) -> np.ndarray:
    """``max Re lambda`` over the ring's modes at each headway (0 where the OVF is flat)."""
    from stability import LinearRing, ring_modes, spectrum

    ring, modes = LinearRing(model, cell), ring_modes(vehicles // cell.size)
    rates: dict[float, float] = {}
    for x in np.unique(h):
        flat = model.base.ovf is not None and not float(model.base.slope(np.array([x]))[0]) > 1e-9
        rates[float(x)] = 0.0 if flat else float(np.nanmax(spectrum(ring, float(x), a, modes).real.values))
    return np.array([rates[float(x)] for x in h])


def check_fd_grid(grid: Grid) -> None:
    """``ValueError`` unless the grid sweeps the density (``h`` or ``L``, not both) and at most
    the seed besides: the unstable band belongs to one model at one sensitivity.

    Examples
    --------
    >>> check_fd_grid(Grid.of(h=[15.0, 22.0], seed=[0, 1]))
    >>> check_fd_grid(Grid.of(h=[15.0, 22.0], a=[0.5, 0.6]))
    Traceback (most recent call last):
    ...
    ValueError: a fundamental diagram sweeps the density (h or L) and at most the seed: a is swept too (fix it)
    """
    names = [ax.name for ax in grid.axes]
    other = [n for n in names if n not in FD_AXES]
    if other:
        raise ValueError(f"a fundamental diagram sweeps the density (h or L) and at most the seed: "
                         f"{', '.join(other)} {'is' if len(other) == 1 else 'are'} swept too (fix it)")
    if not any(n in ("h", "L") for n in names):
        raise ValueError("a fundamental diagram needs the density swept: several values of h or L")


def _headways(dataset: Any, grid: Grid, vehicles: int) -> np.ndarray:
    """Mean headway (m) of every point of the dataset, in its variables' shape."""
    shape = dataset["settled"].shape
    dims = dataset["settled"].dims
    if "h" in dims:
        h = dataset["h"].broadcast_like(dataset["settled"]).values
    else:
        h = dataset["L"].broadcast_like(dataset["settled"]).values / vehicles
    return np.asarray(h, dtype=float).reshape(shape)
