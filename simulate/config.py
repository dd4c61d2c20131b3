"""The parameters of one ring-road run: the paper's Section 4 setup as defaults.

Every constant of the paper's experiments is a field of :class:`RingConfig`; the vehicles'
equations come from the shared model (:class:`stability.PlatoonModel`), never from here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from typing import Any, Literal

import numpy as np

from stability import Arrangement, PlatoonModel
from stability.options import default
from stability.vehicles import VehicleClass, VehicleRing

__all__ = ["Perturbation", "DelayNoise", "RingConfig", "INTEGRATORS", "Integrator"]

#: The time-stepping schemes of the kernel: the paper's modified Euler scheme (first order, the
#: default) and classical fourth-order Runge-Kutta with cubic Hermite history
#: (:mod:`simulate._kernel_source`; ``docs/simulator-notes.md`` says when to use which).
INTEGRATORS = ("euler", "rk4")

Integrator = Literal["euler", "rk4"]


@dataclass(frozen=True)
class Perturbation:
    """Initial deviation from the equilibrium.

    Parameters
    ----------
    position, speed : float
        Amplitudes, m and m/s. Without ``mode``: ``x_i = e_i + r_i``, ``v_i = V + rbar_i`` with
        ``r_i, rbar_i ~ U(-amplitude, amplitude)`` drawn from the run's seed (positions first),
        as in the paper. With ``mode = k``: ``x_i = e_i + position cos(2 pi k i / M + phase)`` and
        ``v_i = V + speed cos(2 pi k i / M + phase)`` (deterministic).
    mode : int, optional
        Fourier mode number ``k`` (``0 < k < M``).
    phase : float
        Phase of the mode, rad.

    Examples
    --------
    >>> Perturbation().position, Perturbation(mode=1, speed=0.0).mode
    (2.5, 1)
    """

    position: float = 2.5
    speed: float = 2.5
    mode: int | None = None
    phase: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.position) and self.position >= 0):
            raise ValueError(f"position perturbation must be >= 0 m, got {self.position}")
        if not (math.isfinite(self.speed) and self.speed >= 0):
            raise ValueError(f"speed perturbation must be >= 0 m/s, got {self.speed}")
        if self.mode is not None and (isinstance(self.mode, bool) or int(self.mode) != self.mode):
            raise ValueError(f"perturbation mode must be an integer, got {self.mode!r}")

    def draw(self, rng: np.random.Generator, vehicles: int) -> tuple[np.ndarray, np.ndarray]:
        """Position and speed offsets of ``vehicles`` vehicles (rear of the first cell first)."""
        if self.mode is None:
            dx = rng.uniform(-self.position, self.position, vehicles)
            dv = rng.uniform(-self.speed, self.speed, vehicles)
            return dx, dv
        shape = np.cos(2 * np.pi * self.mode * np.arange(vehicles) / vehicles + self.phase)
        return self.position * shape, self.speed * shape


@dataclass(frozen=True)
class DelayNoise:
    """Random part ``r_d`` of a stochastic communication delay ``t_d = t0 + r_d``.

    ``t0`` is the link's constant delay (the model's ``tau_f`` forward, ``tau_b`` backward, or
    the leader's own, :meth:`stability.vehicles.VehicleRing.delays`). Each
    communication link (a leader's term with a delay) draws its own ``r_d`` independently.

    Parameters
    ----------
    kind : {"uniform", "exponential"}
        ``r_d ~ U(0, scale)``, or exponential with mean ``scale`` truncated at
        ``10 * scale``.
    scale : float
        s, ``>= 0``.
    hold : float
        Seconds a draw is held: ``0`` (default) draws anew every step; ``inf`` draws once per
        run (a fixed, random delay per link).

    Examples
    --------
    >>> DelayNoise("uniform", 0.2).max_value
    0.2
    """

    kind: Literal["uniform", "exponential"] = "uniform"
    scale: float = 0.2
    hold: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("uniform", "exponential"):
            raise ValueError(f"unknown delay noise {self.kind!r}: expected 'uniform' or 'exponential'")
        if not (math.isfinite(self.scale) and self.scale >= 0):
            raise ValueError(f"delay noise scale must be >= 0 s, got {self.scale}")
        if not self.hold >= 0:
            raise ValueError(f"delay noise hold must be >= 0 s, got {self.hold}")

    @property
    def max_value(self) -> float:
        """Largest possible draw, s."""
        return self.scale if self.kind == "uniform" else 10.0 * self.scale

    def sample(self, rng: np.random.Generator, shape: int | tuple[int, ...]) -> np.ndarray:
        """Draws of ``r_d`` (s)."""
        if self.kind == "uniform":
            return np.asarray(rng.random(shape) * self.scale)
        return np.asarray(np.minimum(rng.standard_exponential(shape) * self.scale, self.max_value))


@dataclass(frozen=True, eq=False)
class RingConfig:
    """One ring-road experiment; defaults are the paper's Section 4.

    Parameters
    ----------
    model : stability.PlatoonModel
        Connection level, base law (OVM with the cosine OVF ``(7, 37, 20)``), ``p``, delays.
    arrangement : stability.Arrangement
        The cell of platoons repeated around the ring (or one whole-ring arrangement).
    vehicles : int
        Vehicles on the ring, a multiple of the cell size.
    L : float
        Ring length, m.
    T, dt : float
        Duration and time step, s.
    a : float
        Sensitivity, 1/s.
    a_max : float
        Maximum acceleration ``a_m``, m/s^2 (``ringsim --acc-max``).
    a_brake : float
        Emergency braking deceleration ``a_b < 0``, m/s^2.
    tau_safe : float
        Safety time headway of ``h_m``, s.
    vehicle_length : float
        ``l``, m: ``h_m`` at zero closing speed, and a headway below it is a collision.
    cap_acceleration, emergency_braking, nonnegative_speed : bool
        The paper's nonlinear modifications; switch all off (:meth:`linear`) for
        linear-regime checks.
    perturbation : Perturbation
        Initial deviation from equilibrium.
    delay_noise : DelayNoise, optional
        Random part of the communication delays; ``None``: constant delays.
    seed : int, optional
        Seed of the initial perturbation and of the delay noise; ``None``: fresh entropy (the
        value used is recorded in the result).
    save_interval : float, optional
        Seconds between stored frames (a multiple of ``dt``); ``None`` stores the initial and
        final states only.
    settle_tol : float
        Settled when the spread (max minus min over vehicles) of the headways' deviations from
        equilibrium is below this, m, and stays below it to the end.
    vehicle_ring : stability.vehicles.VehicleRing, optional
        A heterogeneous ring: every vehicle's class, base law and parameters (the definition
        the stability engine reads, :class:`stability.LinearRing` with ``vehicles=``). Its
        arrangement must be ``arrangement``: the cell, whose vehicles (as drawn) repeat in every
        cell, or the whole ring (one cell). A class that sets no ``a`` gets ``a``. ``None``:
        every vehicle has the model's base law and ``a``.
    integrator : {"euler", "rk4"}
        The time-stepping scheme: the paper's modified Euler step (first order in ``dt``; the
        default, whose results are the paper's), or classical RK4 with cubic Hermite
        interpolation of the stored history (fourth order on smooth runs: growth rates and
        amplitudes converge at ``dt = 0.1`` s; about four times the work per step).

    Examples
    --------
    >>> cfg = RingConfig()
    >>> cfg.steps, cfg.headway, cfg.cells
    (40000, 22.0, 24)
    """

    model: PlatoonModel = field(default_factory=lambda: PlatoonModel("none"))
    arrangement: Arrangement = field(default_factory=lambda: Arrangement.uniform(5))
    # the defaults of the parameter schema (stability.options), which the commands show
    vehicles: int = default("vehicles")
    L: float = default("L")
    T: float = default("T")
    dt: float = default("dt")
    a: float = default("a")
    a_max: float = default("acc_max")
    a_brake: float = default("a_brake")
    tau_safe: float = default("tau_safe")
    vehicle_length: float = default("vehicle_length")
    cap_acceleration: bool = True
    emergency_braking: bool = True
    nonnegative_speed: bool = True
    perturbation: Perturbation = field(default_factory=Perturbation)
    delay_noise: DelayNoise | None = None
    seed: int | None = 0
    save_interval: float | None = 1.0
    settle_tol: float = 0.1
    vehicle_ring: VehicleRing | None = None
    integrator: Integrator = "euler"

    def __post_init__(self) -> None:
        self.validate()

    # -- validation ---------------------------------------------------------------------------
    def validate(self) -> None:
        """Raise ``ValueError`` (one line) for an inconsistent configuration."""
        if isinstance(self.vehicles, bool) or not isinstance(self.vehicles, (int, np.integer)) \
                or self.vehicles < 1:
            raise ValueError(f"vehicle count must be an integer >= 1, got {self.vehicles!r}")
        n = self.arrangement.size
        if n > self.vehicles:
            raise ValueError(
                f"arrangement {self.arrangement.label!r} has {n} vehicles per cell, more than the "
                f"{self.vehicles} vehicles on the ring"
            )
        if self.vehicles % n:
            raise ValueError(
                f"arrangement {self.arrangement.label!r} has {n} vehicles per cell, "
                f"which does not divide {self.vehicles} vehicles"
            )
        for name in ("L", "T", "dt", "a", "a_max", "tau_safe", "vehicle_length", "settle_tol"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float, np.floating)) and math.isfinite(val) and val > 0):
                raise ValueError(f"require {name} > 0, got {val!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {self.integrator!r}: expected one of "
                             f"{', '.join(map(repr, INTEGRATORS))}")
        if not (math.isfinite(self.a_brake) and self.a_brake < 0):
            raise ValueError(f"require a_brake < 0 (a deceleration), got {self.a_brake!r}")
        if not self.L > self.vehicles * self.vehicle_length:
            raise ValueError(
                f"ring too short: {self.vehicles} vehicles of length {self.vehicle_length:g} m "
                f"need L > {self.vehicles * self.vehicle_length:g} m, got L = {self.L:g} m"
            )
        steps = self.T / self.dt
        if not math.isfinite(steps):
            raise ValueError(f"T = {self.T:g} s is not a finite number of steps dt = {self.dt:g} s")
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 1:
            raise ValueError(f"T = {self.T:g} s must be a whole number of steps dt = {self.dt:g} s")
        if self.save_interval is not None:
            s = self.save_interval / self.dt
            if not (self.save_interval > 0 and math.isfinite(s)
                    and abs(s - round(s)) < 1e-9 * max(1.0, s)):
                raise ValueError(
                    f"save interval {self.save_interval:g} s must be a positive multiple of dt = {self.dt:g} s"
                )
        if self.seed is not None and (isinstance(self.seed, bool) or int(self.seed) != self.seed
                                      or self.seed < 0):
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        if self.perturbation.mode is not None and not 0 < self.perturbation.mode < self.vehicles:
            raise ValueError(
                f"perturbation mode must be in 1..{self.vehicles - 1}, got {self.perturbation.mode}"
            )
        if self.vehicle_ring is not None:
            vr = self.vehicle_ring
            if not isinstance(vr, VehicleRing):
                raise ValueError(f"vehicle_ring must be a stability.vehicles.VehicleRing, got {type(vr).__name__}")
            if vr.arrangement != self.arrangement:
                raise ValueError(f"the vehicle ring is for the arrangement {vr.arrangement.label} "
                                 f"({vr.size} vehicles), not {self.arrangement.label}: give "
                                 f"arrangement=vehicle_ring.arrangement")
        if self.max_lag > self.T:
            raise ValueError(
                f"delay {self.max_lag:g} s (reaction + communication + noise) is longer than the run T = {self.T:g} s"
            )

    # -- derived quantities ---------------------------------------------------------------------
    @property
    def steps(self) -> int:
        """Time steps of the run."""
        return int(round(self.T / self.dt))

    @property
    def save_every(self) -> int:
        """Steps between stored frames (0: initial and final state only)."""
        return 0 if self.save_interval is None else int(round(self.save_interval / self.dt))

    @property
    def headway(self) -> float:
        """Mean (equilibrium) headway ``L / vehicles``, m."""
        return self.L / self.vehicles

    @property
    def cells(self) -> int:
        """Copies of the arrangement's cell around the ring."""
        return self.vehicles // self.arrangement.size

    @property
    def max_lag(self) -> float:
        """Longest time (s) back in the history any term reads."""
        linked = self.model.connection in ("front", "twoway")
        vd = self.vehicle_definition
        if vd is not None and vd.own_delays:  # each vehicle's own (a bound: links and reactions)
            d = vd.delays(self.model)
            comm, react = (float(d[:, :2].max()) if linked else 0.0), float(d[:, 2].max())
        else:
            comm = max(self.model.tau_f, self.model.tau_b) if linked else 0.0
            react = float(self.model.reaction_delay)
        if self.delay_noise is not None and linked:
            comm += self.delay_noise.max_value
        return react + comm

    @cached_property
    def vehicle_definition(self) -> VehicleRing | None:
        """``vehicle_ring`` with ``a`` as the sensitivity of a class that sets none
        (``None`` for a homogeneous ring)."""
        vr = self.vehicle_ring
        if vr is None:
            return None

        def with_a(c: VehicleClass) -> VehicleClass:
            return c if "a" in c.values else VehicleClass(c.base, {"a": float(self.a), **c.values},
                                                          c.base_params, c.ovf)

        return VehicleRing(vr.arrangement, with_a(vr.hdv), with_a(vr.cav), vr.seed, vr.rows)

    @property
    def heterogeneous(self) -> bool:
        """Whether the vehicles differ in law or sensitivity (``vehicle_ring``)."""
        vd = self.vehicle_definition
        return vd is not None and not vd.is_uniform()

    def vehicle_laws(self) -> tuple[tuple[Any, ...], np.ndarray, np.ndarray]:
        """Every vehicle's base law and sensitivity around the ring.

        Returns
        -------
        laws : tuple of stability.CarFollowingModel
            The distinct laws (the model's base law alone for a homogeneous ring).
        law_of : ndarray of int, shape (vehicles,)
            Index into ``laws`` of each vehicle (rear vehicle of the first cell first).
        a : ndarray, shape (vehicles,)
            Each vehicle's sensitivity, 1/s.
        """
        vd = self.vehicle_definition
        M = self.vehicles
        if vd is None:
            return (self.model.base,), np.zeros(M, dtype=np.int64), np.full(M, float(self.a))
        return (tuple(vd.laws), np.tile(np.asarray(vd.law_of, dtype=np.int64), self.cells),
                np.tile(np.asarray(vd.given_a, dtype=float), self.cells))

    def replace(self, **changes: Any) -> RingConfig:
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)

    def linear(self) -> RingConfig:
        """The same run with the nonlinear modifications (cap, braking, ``v >= 0``) off."""
        return replace(self, cap_acceleration=False, emergency_braking=False, nonnegative_speed=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters of the run (model and arrangement as labels and values)."""
        m = self.model
        out: dict[str, Any] = {
            "connection": m.connection,
            "base": m.base.name,
            "ovf": m.base.ovf.name if m.base.ovf is not None else None,
            "p": float(m.p),
            "delay": m.tau_f,
            "delay_bwd": m.tau_b,
            "delay_target": m.delay_target,
            "reaction_delay": float(m.reaction_delay),
            "arrangement": self.arrangement.label,
        }
        for k in ("vehicles", "L", "T", "dt", "a", "a_max", "a_brake", "tau_safe", "vehicle_length",
                  "cap_acceleration", "emergency_braking", "nonnegative_speed", "seed",
                  "save_interval", "settle_tol"):
            out[k] = getattr(self, k)
        out["perturbation"] = asdict(self.perturbation)
        out["delay_noise"] = None if self.delay_noise is None else asdict(self.delay_noise)
        if self.integrator != "euler":  # only for RK4: the keys of Euler runs (and their files) stay
            out["integrator"] = self.integrator
        vd = self.vehicle_definition
        if vd is not None:  # only for a heterogeneous ring: older files and keys stay as they were
            laws, law_of, a = self.vehicle_laws()
            classes = np.tile(vd.classes, self.cells)
            out["vehicle_ring"] = {
                "hdv": vd.hdv.describe(), "cav": vd.cav.describe(), "seed": int(vd.seed),
                "cell": vd.size, "rows": vd.rows is not None,
                "classes": {c: int(np.sum(classes == c)) for c in ("hdv", "cav")},
                "laws": len(laws),
                "a": {c: [float(a[classes == c].min()), float(a[classes == c].max())]
                      for c in ("hdv", "cav") if np.any(classes == c)},
            }
        return out
