"""Stop-and-go branches: the wave amplitude against one parameter, swept up and then down.

Natural continuation of the periodic stop-and-go solution in the simulator: one parameter
(:data:`BRANCH_PARAMETERS`: ``a``, ``h``, a delay, ``p``) takes the values of a grid one after
the other; each run lasts ``step_time`` seconds and starts from the previous run's final state,
carried over to the new parameter value (:func:`carry_state`). The up sweep starts at the
smallest value from the configuration's own perturbed steady state; the down sweep starts at
the largest from the up sweep's last state and walks back. On each run's last ``window``
seconds the wave is measured (:class:`BranchPoint`): the headway spread (max minus min over
vehicles of the headway deviations, its largest value in the window), the smallest and
largest speed, half their difference (the speed amplitude), the jams at the end. Close to a
boundary the wave settles slowly (its rate vanishes there), so a run whose wave is still
growing, or a wave still decaying, is continued for another ``step_time`` from its own final
state, up to ``max_time`` seconds in all (``BranchPoint.converged``): the wave is settled
when the largest headway spread of the window's first quarter and of its last differ by less
than ``drift_tol`` (relative), or when it is below ``wave_tol`` and shrinking.

Where the two sweeps end, settled, on different attractors -- one on the uniform flow (speed
amplitude below ``wave_tol``), the other on a wave -- the ring is **bistable** (a subcritical
Hopf bifurcation, or a fold of the waves); :attr:`BranchResult.bistable_range` is the range of
those values; values where a sweep did not settle within ``max_time`` are
:attr:`BranchResult.unresolved`, not bistable. On a supercritical boundary both sweeps agree
and the amplitude vanishes continuously at the linear boundary.

Alongside, the linear analysis of the same finite ring (:func:`linear_growth`): the rightmost
root over the ring's Fourier modes at every grid value (:func:`stability.roots.rightmost_root`),
and the boundaries where its real part changes sign, refined by Brent's method
(:class:`LinearBoundary`); at each the Hopf bifurcation of the nonlinear ring, when
:mod:`stability.hopf` can give it (first Lyapunov coefficient, criticality, the predicted
amplitude ``K sqrt(|value - value_c|)`` on the side where the small wave exists).

Choices (documented in ``docs/simulator-notes.md``):

* **Carrying a state over** (:func:`carry_state`): the headway and speed *deviations* from the
  steady state are kept (a new headway ``h`` moves every headway by the change of ``h``, a new
  steady speed every speed by its change; the ring is rebuilt from its headways). The history
  before each run is the carried state driven at constant speed (the simulator's start), a
  small jolt where delays read it.
* **A kick** of ``kick`` m and m/s (uniform, seeded) is added to every carried state, so that a
  uniform flow that has become unstable leaves it (a perfectly uniform state would stay
  uniform); it also decides the branch inside a subcritical Hopf point's unstable wave smaller
  than the kick (within about ``kick^2`` of the boundary in the parameter, relative).
* **RK4 by default** (``integrator="rk4"``): the modified Euler scheme shifts growth rates by
  about ``dt omega^2 / 4`` and so moves the simulated Hopf point away from the linear boundary
  the figure draws; ``integrator="euler"`` runs the paper's scheme.

Examples
--------
>>> from stability import PlatoonModel, Arrangement
>>> cfg = RingConfig(PlatoonModel("ovm"), Arrangement.uniform(1), vehicles=10, L=220.0, a=1.8)
>>> res = stop_and_go_branches(cfg, "a", [1.80, 1.86, 1.92], step_time=300.0, window=50.0, hopf=False)
>>> [p.wave for p in res.up], [round(b.value, 3) for b in res.boundaries]
([True, True, False], [1.894])
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .config import INTEGRATORS, Integrator, RingConfig
from .metrics import ring_headways
from .result import SimulationResult
from .ring import simulate

if TYPE_CHECKING:
    import matplotlib.figure

    from stability.hopf import HopfPoint

__all__ = ["BRANCH_PARAMETERS", "BranchPoint", "LinearBoundary", "BranchResult", "with_parameter",
           "parameter_value", "carry_state", "wave_measures", "linear_growth", "linear_boundaries",
           "stop_and_go_branches", "plot_branches", "branch_values", "format_branches", "build_parser", "main"]

#: The parameters a branch can follow: the sensitivity, the equilibrium headway (the ring's
#: length changes, the vehicles stay), the forward and backward communication delays, the
#: smoothing factor of the two-way connection, the drivers' reaction time.
BRANCH_PARAMETERS = ("a", "h", "delay", "delay_bwd", "p", "reaction_delay")

#: Units of the parameters (axis labels, messages).
UNITS = {"a": "1/s", "h": "m", "delay": "s", "delay_bwd": "s", "p": "", "reaction_delay": "s"}


# -- the parameter ----------------------------------------------------------------------------
def _check_parameter(name: str) -> None:
    if name not in BRANCH_PARAMETERS:
        raise ValueError(f"unknown parameter {name!r} to ramp: expected one of {', '.join(BRANCH_PARAMETERS)}")


def parameter_value(config: RingConfig, name: str) -> float:
    """The value of parameter ``name`` in ``config``.

    Examples
    --------
    >>> parameter_value(RingConfig(), "h")
    22.0
    """
    _check_parameter(name)
    m = config.model
    return float({"a": config.a, "h": config.headway, "delay": m.tau_f, "delay_bwd": m.tau_b,
                  "p": float(m.p), "reaction_delay": float(m.reaction_delay)}[name])


def with_parameter(config: RingConfig, name: str, value: float) -> RingConfig:
    """``config`` with parameter ``name`` set to ``value`` (``h``: the ring length
    ``vehicles * value``, the vehicles unchanged).

    Raises
    ------
    ValueError
        An unknown parameter, one the model does not use (a delay without connected platoons,
        ``p`` without the two-way connection), or a value the configuration refuses.

    Examples
    --------
    >>> with_parameter(RingConfig(vehicles=20, L=440.0), "h", 25.0).L
    500.0
    """
    _check_parameter(name)
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r}: expected a finite number")
    m = config.model
    if name in ("delay", "delay_bwd") and m.connection not in ("front", "twoway"):
        raise ValueError(f"ramping {name} has no effect: the {m.connection!r} connection has no communication delays")
    if name == "delay_bwd" and m.connection != "twoway":
        raise ValueError("ramping delay_bwd has no effect: only the two-way connection reads the platoon behind")
    if name == "p" and m.connection != "twoway":
        raise ValueError("ramping p has no effect: only the two-way connection has a smoothing factor")
    if name == "a":
        return config.replace(a=float(value))
    if name == "h":
        return config.replace(L=float(value) * config.vehicles)
    if name == "delay" and m.delay_bwd is None:  # the backward delay keeps its value
        m = dataclasses.replace(m, delay_bwd=m.tau_b)
    changes: dict[str, Any] = {name: float(value)}
    return config.replace(model=dataclasses.replace(m, **changes))


def branch_values(start: float, stop: float, step: float) -> np.ndarray:
    """The grid ``start, start + step, ...`` up to ``stop`` (included within ``1e-9`` steps).

    Raises
    ------
    ValueError
        A non-positive or non-finite step, or an empty range (``stop < start``).

    Examples
    --------
    >>> branch_values(1.0, 1.5, 0.25).tolist()
    [1.0, 1.25, 1.5]
    """
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step {step!r}: expected a step > 0")
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ValueError(f"range {start!r} to {stop!r}: expected finite numbers")
    if stop < start:
        raise ValueError(f"empty range: from {start:g} to {stop:g} (expected from <= to)")
    n = int(math.floor((stop - start) / step + 1e-9))
    return start + step * np.arange(n + 1)


# -- carrying a state over, measuring a wave -------------------------------------------------
def carry_state(result: SimulationResult, config: RingConfig, kick: float = 0.0,
                rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The final state of ``result`` carried over to ``config`` (see the module docstring).

    Headway and speed deviations from the steady state are kept; the positions are rebuilt from
    the headways (vehicle 0 at 0). Deviations that would leave a headway shorter than a vehicle
    are scaled down until every headway is at least ``1.01`` vehicle lengths. ``kick`` adds
    uniform noise (m, m/s) from ``rng``. Speeds stay ``>= 0`` when ``config`` clips them.

    Returns
    -------
    positions, speeds : ndarray, shape (vehicles,)
    """
    from .ring import initial_state

    if config.vehicles != result.config.vehicles:
        raise ValueError("a state can only be carried over to a ring of as many vehicles")
    eq, _, _ = initial_state(config.replace(perturbation=dataclasses.replace(config.perturbation, position=0.0,
                                                                             speed=0.0)), seed=0)
    eq_h = np.tile(eq.headways, config.cells)
    dev = ring_headways(result.final_x, result.config.L) - result.eq_headway
    dv = result.final_v - result.eq_speed
    if kick > 0:
        rng = rng if rng is not None else np.random.default_rng(0)
        dev = dev + rng.uniform(-kick, kick, dev.size)
        dev -= dev.mean()  # the headways still make up the ring
        dv = dv + rng.uniform(-kick, kick, dv.size)
    floor = 1.01 * config.vehicle_length
    h = eq_h + dev
    if h.min() < floor:  # scale the deviations down: every vehicle keeps its place in the wave
        worst = int(np.argmin(h))
        h = eq_h + dev * (eq_h[worst] - floor) / (eq_h[worst] - h[worst])
    x = np.concatenate([[0.0], np.cumsum(h[:-1])])
    v = eq.speed + dv
    if config.nonnegative_speed:
        v = np.maximum(v, 0.0)
    return x, v


def wave_measures(result: SimulationResult, window: float) -> dict[str, float]:
    """The wave over the last ``window`` seconds of a run's stored frames.

    Returns
    -------
    dict
        ``headway_spread`` (m: the largest over the window of max minus min over vehicles of the
        headway deviations), ``speed_min``, ``speed_max`` (m/s, over vehicles and the window),
        ``speed_amplitude`` (half their difference), ``mean_speed`` (m/s), and ``drift``: the
        relative change of the largest spread from the window's first quarter to its last (a
        wave still growing or decaying; the largest, since the spread of a few vehicles
        sampling a travelling wave swings within a period).
    """
    t = result.t
    sel = t >= t[-1] - window - 1e-9
    if sel.sum() < 2:
        raise ValueError(f"the window of {window:g} s holds fewer than 2 stored frames")
    dev = result.headway[sel] - result.eq_headway
    spread = dev.max(axis=1) - dev.min(axis=1)
    v = result.v[sel]
    q = max(1, spread.size // 4)
    first, last = float(spread[:q].max()), float(spread[-q:].max())
    return {"headway_spread": float(spread.max()), "speed_min": float(v.min()), "speed_max": float(v.max()),
            "speed_amplitude": float((v.max() - v.min()) / 2), "mean_speed": float(v.mean()),
            "drift": (last - first) / max(first, last, 1e-12)}


@dataclass(frozen=True)
class BranchPoint:
    """One run of a sweep (:func:`stop_and_go_branches`).

    Attributes
    ----------
    value : float
        The parameter's value.
    direction : {"up", "down"}
    headway_spread, speed_min, speed_max, speed_amplitude, mean_speed, drift : float
        :func:`wave_measures` over the run's last window.
    jams : int or None
        Jams at the run's end (``Summary.jams``, :class:`.Summary`).
    braking_events, collisions : int
        Emergency-braking episodes and collision onsets in the run.
    finite : bool
        The run's state stayed finite.
    wave : bool
        ``speed_amplitude >= wave_tol``: the run ended on a wave, not on the uniform flow.
    converged : bool
        The wave settled (``|drift| <= drift_tol``, or no wave and shrinking) within
        ``max_time``.
    time : float
        Seconds simulated at this value (``step_time`` or a multiple, up to ``max_time``).
    """

    value: float
    direction: str
    headway_spread: float
    speed_min: float
    speed_max: float
    speed_amplitude: float
    mean_speed: float
    drift: float
    jams: int | None
    braking_events: int
    collisions: int
    finite: bool
    wave: bool
    converged: bool
    time: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (non-finite numbers as ``None``)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True)
class LinearBoundary:
    """A value where the ring's rightmost root crosses the imaginary axis.

    Attributes
    ----------
    value : float
        The parameter's critical value (Brent's method to ``1e-10`` relative).
    theta : float
        Mode angle per cell of the crossing root.
    omega : float
        Its frequency, rad/s (``|Im lambda|``).
    unstable_side : {"above", "below"}
        Where the ring is linearly unstable next to the boundary.
    hopf : stability.hopf.HopfPoint or None
        The Hopf bifurcation there (``None``: not computed, with ``note`` saying why).
    note : str or None
    """

    value: float
    theta: float
    omega: float
    unstable_side: str
    hopf: HopfPoint | None = field(default=None, compare=False)
    note: str | None = None

    def predicted_amplitude(self, values: np.ndarray) -> np.ndarray:
        """The Hopf prediction of the speed amplitude (m/s) at ``values`` (``nan`` where the small
        wave does not exist, or without a Hopf point)."""
        if self.hopf is None:
            return np.full(np.shape(values), np.nan)
        return np.asarray(self.hopf.amplitude(np.asarray(values, dtype=float)), dtype=float)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``value``, ``theta``, ``omega``, ``unstable_side``, ``hopf`` (the
        ``"hopf"`` object of ``stabmap``'s boundaries: ``first_lyapunov``, ``criticality``, ...),
        ``note``."""
        return {"value": self.value, "theta": self.theta, "omega": self.omega,
                "unstable_side": self.unstable_side,
                "hopf": None if self.hopf is None else self.hopf.to_dict(), "note": self.note}


@dataclass(frozen=True)
class BranchResult:
    """Both sweeps, the linear analysis, and the bistable values (:func:`stop_and_go_branches`).

    Attributes
    ----------
    parameter : str
    values : ndarray
        The grid, ascending.
    up, down : tuple of BranchPoint
        The sweeps, each in the order it ran (``down``: descending).
    growth : ndarray
        ``max Re lambda`` over the finite ring's modes at each grid value, 1/s.
    boundaries : tuple of LinearBoundary
    config : RingConfig
        The configuration at the first value (every other field as swept).
    step_time, window, kick, wave_tol, drift_tol, max_time : float
    """

    parameter: str
    values: np.ndarray
    up: tuple[BranchPoint, ...]
    down: tuple[BranchPoint, ...]
    growth: np.ndarray
    boundaries: tuple[LinearBoundary, ...]
    config: RingConfig
    step_time: float
    window: float
    kick: float
    wave_tol: float
    drift_tol: float
    max_time: float

    def _by_value(self, points: tuple[BranchPoint, ...]) -> list[BranchPoint]:
        return sorted(points, key=lambda p: p.value)

    @property
    def bistable(self) -> np.ndarray:
        """The grid values where one sweep settled on a wave and the other on the uniform flow."""
        up, down = self._by_value(self.up), self._by_value(self.down)
        return np.array([u.value for u, d in zip(up, down) if u.wave != d.wave and u.converged and d.converged],
                        dtype=float)

    @property
    def unresolved(self) -> np.ndarray:
        """The grid values where a sweep did not settle within ``max_time``."""
        up, down = self._by_value(self.up), self._by_value(self.down)
        return np.array([u.value for u, d in zip(up, down) if not (u.converged and d.converged)], dtype=float)

    @property
    def bistable_range(self) -> tuple[float, float] | None:
        """``(smallest, largest)`` of :attr:`bistable`, or ``None``."""
        b = self.bistable
        return (float(b.min()), float(b.max())) if b.size else None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the grid, both sweeps, the linear analysis, the bistable values."""
        rng = self.bistable_range
        return {"parameter": self.parameter, "unit": UNITS[self.parameter], "values": self.values.tolist(),
                "up": [p.to_dict() for p in self.up], "down": [p.to_dict() for p in self.down],
                "linear": {"growth": [float(g) for g in self.growth],
                           "boundaries": [b.to_dict() for b in self.boundaries]},
                "bistable": {"values": self.bistable.tolist(), "range": None if rng is None else list(rng),
                             "unresolved": self.unresolved.tolist()},
                "run": {"step_time": self.step_time, "window": self.window, "kick": self.kick,
                        "wave_tol": self.wave_tol, "drift_tol": self.drift_tol, "max_time": self.max_time,
                        "integrator": self.config.integrator},
                "parameters": self.config.to_dict()}


# -- the linear analysis ----------------------------------------------------------------------
def _ring_and_point(config: RingConfig):
    from stability import LinearRing

    if config.vehicle_ring is not None:
        raise ValueError("stop-and-go branches of heterogeneous rings (vehicle_ring) are not supported")
    return LinearRing(config.model, config.arrangement), config.headway, float(config.a)


def _growth(config: RingConfig):
    """The rightmost root over the finite ring's modes in ``[0, pi]`` (conjugates: the rest)."""
    from stability.roots import rightmost_root, ring_modes

    ring, h, a = _ring_and_point(config)
    modes = ring_modes(config.cells)
    modes = modes[modes <= np.pi + 1e-12]
    return rightmost_root(ring, h, a, modes)


def linear_growth(config: RingConfig, parameter: str, values: Sequence[float] | np.ndarray) -> np.ndarray:
    """``max Re lambda`` (1/s) over the finite ring's Fourier modes at each value (exact delays).

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement
    >>> cfg = RingConfig(PlatoonModel("ovm"), Arrangement.uniform(1), vehicles=10, L=220.0)
    >>> g = linear_growth(cfg, "a", [1.8, 2.0])
    >>> bool(g[0] > 0 > g[1])          # a_c = 2 V'(22) cos^2(pi / 10) = 1.894
    True
    """
    return np.array([_growth(with_parameter(config, parameter, float(v))).growth_rate for v in values])


def linear_boundaries(config: RingConfig, parameter: str, values: Sequence[float] | np.ndarray,
                      growth: np.ndarray | None = None, hopf: bool = True) -> tuple[LinearBoundary, ...]:
    """Every sign change of :func:`linear_growth` between neighbouring grid values, refined by
    Brent's method, with its crossing mode and (``hopf``) the Hopf bifurcation there
    (:func:`stability.hopf.hopf_point`, if the module is available).

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement
    >>> cfg = RingConfig(PlatoonModel("ovm"), Arrangement.uniform(1), vehicles=10, L=220.0)
    >>> b, = linear_boundaries(cfg, "a", [1.8, 2.0], hopf=False)
    >>> bool(abs(b.value - 2 * np.pi / 3 * np.cos(np.pi / 10) ** 2) < 1e-9), b.unstable_side
    (True, 'below')
    """
    from scipy.optimize import brentq

    vals = np.asarray(values, dtype=float)
    g = linear_growth(config, parameter, vals) if growth is None else np.asarray(growth)
    out = []
    for k in range(len(vals) - 1):
        if not (np.sign(g[k]) != np.sign(g[k + 1]) and g[k] != 0):
            continue
        lo, hi = float(vals[k]), float(vals[k + 1])

        def f(v: float) -> float:
            return _growth(with_parameter(config, parameter, v)).growth_rate

        crit = float(brentq(f, lo, hi, xtol=1e-12, rtol=1e-10)) if g[k + 1] != 0 else hi
        cfg_c = with_parameter(config, parameter, crit)
        rr = _growth(cfg_c)
        side = "above" if g[k + 1] > 0 else "below"
        pt, note = None, None
        if hopf:
            pt, note = _hopf_at(cfg_c, parameter, rr.theta, float(abs(rr.root.imag)), rr.root.imag < 0)
        else:
            note = "not computed"
        out.append(LinearBoundary(crit, float(rr.theta), float(abs(rr.root.imag)), side, pt, note))
    return tuple(out)


def _hopf_at(config: RingConfig, parameter: str, theta: float, omega: float,
             conjugate: bool) -> tuple[HopfPoint | None, str | None]:
    """The Hopf point of :mod:`stability.hopf` at a boundary, or ``None`` and why not."""
    try:
        from stability.hopf import hopf_point
    except ImportError:
        return None, "stability.hopf is not available"
    if not omega > 1e-9:
        return None, "a real root crosses (omega = 0): not a Hopf point"
    th = (2 * np.pi - theta) % (2 * np.pi) if conjugate else theta  # the mode whose root is +i omega
    try:
        pt = hopf_point(config.model, config.arrangement, config.headway, float(config.a), th, omega,
                        cells=config.cells, parameter=parameter)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError, NotImplementedError) as exc:
        return None, f"no Hopf point: {exc}"
    return pt, None if pt.simple else "the root pair is not simple: several waves cross together"


# -- the sweeps -------------------------------------------------------------------------------
def _run_point(cfg: RingConfig, start, window: float, wave_tol: float, drift_tol: float, max_time: float,
               direction: str, value: float) -> tuple[BranchPoint, SimulationResult]:
    """Run at one value until the wave settles (see the module docstring) or ``max_time``."""
    elapsed, braking, collisions = 0.0, 0, 0
    while True:
        res = simulate(cfg, start=start)
        m = res.metrics
        elapsed += cfg.T
        braking += m.braking_events
        collisions += m.collisions
        w = wave_measures(res, window)
        wave = bool(m.finite and w["speed_amplitude"] >= wave_tol)
        converged = bool(m.finite and (abs(w["drift"]) <= drift_tol or (not wave and w["drift"] < 0)))
        if converged or not m.finite or elapsed + cfg.T > max_time + 1e-9:
            break
        start = carry_state(res, cfg)
    point = BranchPoint(value, direction, w["headway_spread"], w["speed_min"], w["speed_max"],
                        w["speed_amplitude"], w["mean_speed"], w["drift"], m.jams, braking,
                        collisions, m.finite, wave, converged, elapsed)
    return point, res


def stop_and_go_branches(config: RingConfig, parameter: str, values: Sequence[float] | np.ndarray, *,
                         step_time: float = 600.0, window: float = 100.0, kick: float = 1e-3,
                         wave_tol: float = 0.1, drift_tol: float = 0.02, max_time: float | None = None,
                         save_interval: float = 0.5,
                         integrator: Integrator = "rk4", hopf: bool = True,
                         progress: Callable[[float], None] | None = None) -> BranchResult:
    """Sweep a parameter up and then down by natural continuation (see the module docstring).

    Parameters
    ----------
    config : RingConfig
        The ring, its model and the nonlinear modifications (cap, braking, ``v >= 0``: switch
        them off with ``cap_acceleration=False`` ... or :meth:`.RingConfig.linear`); its
        perturbation starts the up sweep. ``T``, ``save_interval`` and ``integrator`` are set
        here.
    parameter : str
        One of :data:`BRANCH_PARAMETERS`.
    values : sequence of float
        The grid (sorted here; at least one value).
    step_time : float
        Seconds each run lasts.
    window : float
        The last seconds of each run that are measured (at most ``step_time``).
    kick : float
        Noise (m, m/s) added to every carried-over state; ``>= 0``.
    wave_tol : float
        Speed amplitude (m/s) from which a run counts as a wave.
    drift_tol : float
        Relative change of the wave over the window below which it has settled.
    max_time : float, optional
        Seconds at most at one value (default ``10 * step_time``; at least ``step_time``).
    save_interval : float
        Seconds between the frames the wave is measured on (a multiple of ``dt``).
    integrator : {"rk4", "euler"}
    hopf : bool
        Compute the Hopf point at each linear boundary (:mod:`stability.hopf`).
    progress : callable, optional
        Called with the completed fraction (0..1) of the runs.

    Returns
    -------
    BranchResult
    """
    _check_parameter(parameter)
    vals = np.sort(np.asarray(values, dtype=float).ravel())
    if vals.size == 0:
        raise ValueError("empty range: no parameter values to sweep")
    if not np.all(np.isfinite(vals)):
        raise ValueError("the parameter values must be finite")
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}: expected one of {', '.join(INTEGRATORS)}")
    max_time = 10.0 * step_time if max_time is None else max_time
    for name, val in (("step_time", step_time), ("window", window), ("wave_tol", wave_tol),
                      ("drift_tol", drift_tol), ("save_interval", save_interval), ("max_time", max_time)):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"require {name} > 0, got {val!r}")
    if not window <= step_time:
        raise ValueError(f"the window ({window:g} s) is longer than each run ({step_time:g} s)")
    if not max_time >= step_time:
        raise ValueError(f"max_time ({max_time:g} s) is shorter than one run ({step_time:g} s)")
    if not (math.isfinite(kick) and kick >= 0):
        raise ValueError(f"require kick >= 0, got {kick!r}")
    base = config.replace(T=float(step_time), save_interval=float(save_interval), integrator=integrator)
    configs = [with_parameter(base, parameter, float(v)) for v in vals]  # every value checked first
    growth = linear_growth(base, parameter, vals)
    rng = np.random.default_rng(np.random.SeedSequence(0 if config.seed is None else config.seed, spawn_key=(7,)))
    total = 2 * len(vals)
    up: list[BranchPoint] = []
    down: list[BranchPoint] = []
    prev: SimulationResult | None = None
    order = [(k, "up") for k in range(len(vals))] + [(k, "down") for k in reversed(range(len(vals)))]
    for done, (k, direction) in enumerate(order):
        cfg = configs[k]
        start = None if prev is None else carry_state(prev, cfg, kick, rng)
        point, prev = _run_point(cfg, start, window, wave_tol, drift_tol, max_time, direction, float(vals[k]))
        (up if direction == "up" else down).append(point)
        if progress is not None:
            progress((done + 1) / total)
    boundaries = linear_boundaries(base, parameter, vals, growth, hopf=hopf)
    return BranchResult(parameter, vals, tuple(up), tuple(down), growth, boundaries, configs[0],
                        float(step_time), float(window), float(kick), float(wave_tol), float(drift_tol),
                        float(max_time))


# -- the figure -------------------------------------------------------------------------------
def plot_branches(result: BranchResult, fig: matplotlib.figure.Figure | None = None) -> matplotlib.figure.Figure:
    """Headway spread (top) and the smallest and largest speed (bottom) of both sweeps against
    the parameter, with the linearly unstable range shaded, the linear boundaries, the Hopf
    predictions (solid: a stable small wave, supercritical; dashed: an unstable one,
    subcritical) and the bistable range.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    if fig is None:
        fig = plt.figure(figsize=(7.5, 6.5))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    name, unit = result.parameter, UNITS[result.parameter]
    vals = result.values
    up = sorted(result.up, key=lambda p: p.value)
    down = sorted(result.down, key=lambda p: p.value)
    for pts, style, label in ((up, dict(marker="^", ls="-", color="C0"), "up sweep"),
                              (down, dict(marker="v", ls="--", color="C3", mfc="none"), "down sweep")):
        x = [p.value for p in pts]
        ax1.plot(x, [p.headway_spread for p in pts], label=label, **style)
        ax2.plot(x, [p.speed_max for p in pts], label=f"{label}: max speed", **style)
        ax2.plot(x, [p.speed_min for p in pts], label=f"{label}: min speed", **{**style, "alpha": 0.6})
    step = float(np.min(np.diff(vals))) if vals.size > 1 else 1.0
    lo, hi = float(vals[0] - step / 2), float(vals[-1] + step / 2)
    for pts in (up, down):
        bad = [p for p in pts if not p.converged]
        ax1.plot([p.value for p in bad], [p.headway_spread for p in bad], "x", color="k", ms=9, ls="none")
    ax1.plot([], [], "x", color="k", ls="none", label=f"not settled within {result.max_time:g} s")
    for ax in (ax1, ax2):
        for left, right in _unstable_intervals(result, lo, hi):
            ax.axvspan(left, right, color="0.9", lw=0, zorder=0)
        for bd in result.boundaries:
            ax.axvline(bd.value, color="k", lw=0.8, ls=":")
        rng = result.bistable_range
        if rng is not None:
            ax.axvspan(rng[0] - step / 2, rng[1] + step / 2, color="C1", alpha=0.15, lw=0, zorder=0)
    speed0 = float(np.mean([p.mean_speed for p in up if not p.wave] or [np.nan]))
    fine = np.linspace(lo, hi, 400)
    for b in result.boundaries:
        if b.hopf is None:
            continue
        amp = b.predicted_amplitude(fine)
        ls = "-" if b.hopf.criticality == "super" else "--"
        lab = f"Hopf ({b.hopf.criticality}critical, l1 = {b.hopf.first_lyapunov:.3g})"
        ax1.plot(fine, 2 * amp * float(np.max(b.hopf.headway_shape)), color="C2", ls=ls, label=lab)
        if math.isfinite(speed0):
            ax2.plot(fine, speed0 + amp, color="C2", ls=ls)
            ax2.plot(fine, speed0 - amp, color="C2", ls=ls)
    ax1.set_ylabel("headway spread (m)")
    ax2.set_ylabel("speed (m/s)")
    ax2.set_xlabel(f"{name} ({unit})" if unit else name)
    ax1.set_xlim(lo, hi)
    ax1.legend(fontsize=8, loc="best")
    cfg = result.config
    title = (f"{cfg.model.label}, {cfg.arrangement.label} x {cfg.cells}; grey: linearly unstable; "
             f"orange: bistable")
    ax1.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def _unstable_intervals(result: BranchResult, lo: float, hi: float) -> list[tuple[float, float]]:
    """The parameter ranges in ``[lo, hi]`` where the ring is linearly unstable: cut at the
    refined boundaries, each piece signed by the growth at a grid value inside it."""
    cuts = [lo, *sorted(b.value for b in result.boundaries if lo < b.value < hi), hi]
    out = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        inside = [g for v, g in zip(result.values, result.growth) if a <= v <= b]
        if inside and np.median(inside) > 0:
            out.append((a, b))
    return out


# -- the command ------------------------------------------------------------------------------
def build_parser():
    """The argument parser of ``platoon-branches``."""
    from stability.command import CommandParser, finite_float
    from stability.options import add_format, add_option, add_ovf, add_quiet

    from .cli import add_nonlinear_options

    num = finite_float
    ap = CommandParser(prog="platoon-branches", description=__doc__.split("\n")[0],
                       epilog="Exit status: 0 done; 2 bad input; 130 interrupted. Progress on stderr.")
    g = ap.add_argument_group("the sweep")
    g.add_argument("--ramp", required=True, metavar="PARAM",
                   help=f"the parameter to sweep: {', '.join(BRANCH_PARAMETERS)}")
    g.add_argument("--from", dest="start", type=num, required=True, help="first value")
    g.add_argument("--to", dest="stop", type=num, required=True, help="last value (>= --from)")
    g.add_argument("--step", type=num, required=True, help="grid step (> 0)")
    g.add_argument("--step-time", type=num, default=600.0, help="seconds each run lasts [600]")
    g.add_argument("--window", type=num, default=100.0, help="last seconds of each run measured [100]")
    g.add_argument("--kick", type=num, default=1e-3, help="noise added to each carried-over state, m and m/s [0.001]")
    g.add_argument("--wave-tol", type=num, default=0.1, help="speed amplitude from which a run is a wave, m/s [0.1]")
    g.add_argument("--drift-tol", type=num, default=0.02,
                   help="relative change of the wave over the window below which it has settled [0.02]")
    g.add_argument("--max-time", type=num, default=None,
                   help="seconds at most at one value, runs continued until the wave settles [10 x --step-time]")
    g.add_argument("--integrator", choices=INTEGRATORS, default="rk4",
                   help="time-stepping scheme [rk4: the modified Euler step shifts the Hopf point]")
    g.add_argument("--no-hopf", action="store_true", help="no Hopf prediction at the linear boundaries")
    g = ap.add_argument_group("model")
    add_option(g, "model", default="ovm")
    add_option(g, "N", type=int, default=None, shown_default=1)
    add_option(g, "arrangement")
    add_option(g, "a", type=num)
    add_option(g, "p", type=num, default=None, shown_default=0.3)
    add_option(g, "base", metavar="{ovm,fvdm,idm,FILE}")
    add_option(g, "base_param", action="append", default=[], metavar="NAME=VALUE")
    add_ovf(g)
    add_option(g, "delay", type=num, default=0.0, metavar="T")
    add_option(g, "delay_bwd", type=num, metavar="T")
    add_option(g, "delay_target")
    add_option(g, "reaction_delay", type=num, metavar="T")
    g = ap.add_argument_group("ring and runs")
    add_option(g, "vehicles", type=int, default=20)
    add_option(g, "h", type=num)
    add_option(g, "dt", type=num)
    add_option(g, "seed", type=int)
    g.add_argument("--perturbation", type=num, default=2.5, help="the up sweep's start: position perturbation, m [2.5]")
    g.add_argument("--speed-perturbation", type=num, default=2.5, help="speed perturbation, m/s [2.5]")
    add_nonlinear_options(ap.add_argument_group("nonlinear modifications (as ringsim)"))
    g = ap.add_argument_group("output")
    add_format(g)
    g.add_argument("--plot", metavar="PATH", help="write the figure here (.png, .pdf or .svg)")
    add_quiet(g)
    g.add_argument("--force", action="store_true", help="run work beyond the size limits")
    return ap


def _config_from_args(args) -> RingConfig:
    from stability import Arrangement, CosineOVF, PlatoonModel, parse_arrangement
    from stability.models import resolve_base
    from stability.options import OPTIONS

    from .cli import nonlinear_modifications
    from .config import Perturbation

    if args.N is not None and args.arrangement:
        raise ValueError("give either --N or --arrangement, not both")
    if args.p is not None and args.model != "twoway":
        raise ValueError(f"--p has no effect: the {args.model!r} connection has no smoothing factor")
    if (args.delay or args.delay_bwd is not None) and args.model not in ("front", "twoway"):
        raise ValueError(f"--delay has no effect: the {args.model!r} connection has no communication delays")
    base = resolve_base(args.base, args.base_param, None if args.ovf is None else CosineOVF(*args.ovf))
    arrangement = parse_arrangement(args.arrangement) if args.arrangement else Arrangement.uniform(args.N or 1)
    model = PlatoonModel(args.model, base=base, p=OPTIONS["p"].default if args.p is None else args.p,
                         delay=args.delay, delay_bwd=args.delay_bwd, delay_target=args.delay_target,
                         reaction_delay=args.reaction_delay)
    return RingConfig(model=model, arrangement=arrangement, vehicles=args.vehicles, L=args.h * args.vehicles,
                      dt=args.dt, a=args.a, **nonlinear_modifications(args),  # type: ignore[arg-type]
                      perturbation=Perturbation(args.perturbation, args.speed_perturbation), seed=args.seed,
                      T=args.step_time)


def format_branches(result: BranchResult) -> str:
    """Plain-text table of both sweeps and the linear analysis."""
    name = result.parameter
    lines = [f"{'':2}{name:>10} {'growth':>10} | {'up: spread':>10} {'v min':>6} {'v max':>6} {'jams':>4} | "
             f"{'down: spread':>12} {'v min':>6} {'v max':>6} {'jams':>4}"]
    down = {p.value: p for p in result.down}
    bistable = set(result.bistable.tolist())
    for k, u in enumerate(sorted(result.up, key=lambda p: p.value)):
        d = down[u.value]
        mark = "B " if u.value in bistable else ("? " if not (u.converged and d.converged) else "  ")
        lines.append(f"{mark}{u.value:10.4g} {result.growth[k]:10.3e} | {u.headway_spread:10.3g} {u.speed_min:6.3g} "
                     f"{u.speed_max:6.3g} {u.jams if u.jams is not None else '-':>4} | {d.headway_spread:12.3g} "
                     f"{d.speed_min:6.3g} {d.speed_max:6.3g} {d.jams if d.jams is not None else '-':>4}")
    lines.append("")
    for b in result.boundaries:
        hopf = "" if b.hopf is None else (f"; Hopf {b.hopf.criticality}critical, l1 = {b.hopf.first_lyapunov:.4g} "
                                          f"s^2/m^2, small wave {'above' if b.hopf.cycle_side > 0 else 'below'}")
        note = "" if b.note is None else f" ({b.note})"
        lines.append(f"linear boundary {name} = {b.value:.6g} (mode theta = {b.theta:.4g}, omega = {b.omega:.4g} "
                     f"rad/s, unstable {b.unstable_side}){hopf}{note}")
    if not result.boundaries:
        lines.append("no linear boundary in the range")
    rng = result.bistable_range
    lines.append("bistable (B): " + ("none" if rng is None else f"{name} from {rng[0]:.6g} to {rng[1]:.6g} "
                                     f"({result.bistable.size} of {result.values.size} values)"))
    if result.unresolved.size:
        lines.append(f"not settled within {result.max_time:g} s (?): {name} = "
                     + ", ".join(f"{v:.6g}" for v in result.unresolved))
    return "\n".join(lines)


def _run(argv: Sequence[str] | None) -> int:
    import json

    from stability.command import version
    from stability.io import atomic_output, check_output_path
    from stability.options import FIGURE_FORMATS

    from .limits import check_workload
    from .progress import Progress

    ap = build_parser()
    args = ap.parse_args(argv)
    if args.ramp not in BRANCH_PARAMETERS:
        raise ValueError(f"--ramp {args.ramp!r}: unknown parameter to ramp, expected one of "
                         f"{', '.join(BRANCH_PARAMETERS)}")
    if not args.step > 0:
        raise ValueError(f"--step {args.step:g}: expected a step > 0")
    if args.stop < args.start:
        raise ValueError(f"--from {args.start:g} --to {args.stop:g}: empty range (expected --from <= --to)")
    values = branch_values(args.start, args.stop, args.step)
    for name, flag in (("step_time", "--step-time"), ("window", "--window"), ("wave_tol", "--wave-tol"),
                       ("drift_tol", "--drift-tol")):
        if not getattr(args, name) > 0:
            raise ValueError(f"{flag} {getattr(args, name):g}: expected a number > 0")
    max_time = 10.0 * args.step_time if args.max_time is None else args.max_time
    if not max_time >= args.step_time:
        raise ValueError(f"--max-time {max_time:g}: expected at least --step-time {args.step_time:g}")
    if not args.kick >= 0:
        raise ValueError(f"--kick {args.kick:g}: expected a number >= 0")
    if args.window > args.step_time:
        raise ValueError(f"--window {args.window:g}: longer than --step-time {args.step_time:g}")
    if args.plot is not None:
        check_output_path(args.plot, tuple(f".{f}" for f in FIGURE_FORMATS))
    cfg = _config_from_args(args)
    from .ring import initial_state

    for v in values:  # every value of the ramp is a valid run with a steady state
        try:
            initial_state(with_parameter(cfg, args.ramp, float(v)))
        except ValueError as exc:
            raise ValueError(f"--ramp {args.ramp} at {v:g}: {exc}") from None
    # the most the sweeps can simulate: every value up and down, each for max_time
    runs = [with_parameter(cfg.replace(T=args.step_time * math.ceil(max_time / args.step_time - 1e-9),
                                       save_interval=None, integrator=args.integrator),
                           args.ramp, float(v)) for v in values]
    check_workload(runs + runs, force=args.force)
    progress = None if args.quiet else Progress("platoon-branches")
    try:
        result = stop_and_go_branches(cfg, args.ramp, values, step_time=args.step_time, window=args.window,
                                      kick=args.kick, wave_tol=args.wave_tol, drift_tol=args.drift_tol,
                                      max_time=max_time, integrator=args.integrator,
                                      hopf=not args.no_hopf, progress=progress)
    finally:
        if progress is not None:
            progress.close()
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig = plot_branches(result)
        try:
            with atomic_output(args.plot) as tmp:
                fig.savefig(tmp, format=args.plot.rsplit(".", 1)[-1].lower(), dpi=130)
        finally:
            plt.close(fig)
    if args.format == "json":
        print(json.dumps({"version": version(), **_finite(result.to_dict())}, allow_nan=False))
    else:
        print(format_branches(result))
    if not args.quiet:
        rng = result.bistable_range
        print(f"platoon-branches: {len(values)} values up and down; bistable: "
              f"{'none' if rng is None else f'{rng[0]:g} to {rng[1]:g}'}", file=sys.stderr)
    return 0


def _finite(obj: Any) -> Any:
    """Non-finite floats as ``None`` (strict JSON)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``platoon-branches``; returns the exit status (0, 2 bad input, 130)."""
    from stability.command import run_command

    return run_command("platoon-branches", _run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
