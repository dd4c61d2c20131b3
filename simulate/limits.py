"""How much memory and time ring-road runs need, and where the commands draw the line.

:func:`estimate_workload` adds up, over a batch of runs, what the engine allocates and how many
vehicle-steps it advances:

* stored frames: positions and speeds, and the headways derived from them for figures, files
  and summaries: 24 bytes per vehicle and frame;
* the history ring buffer of the longest delay: 16 bytes per vehicle and step of lag (24 with
  the RK4 integrator, which keeps the accelerations too);
* delay-noise blocks (stochastic delays only): 8 bytes per link and step of a 500-step block;
* the vehicle laws' tables, built in Python: about 1 KiB per vehicle;
* the last window's speed samples (:func:`~simulate.metrics.last_window`): 8 bytes per vehicle
  and sample.

The compiled kernel advances about ``3e7`` vehicle-steps per second on one core.
:func:`check_workload` refuses work above :data:`MAX_VEHICLE_STEPS` (about five minutes of one
core) or :data:`MAX_BYTES` (well inside a workstation's memory), naming the limit and what to
change; ``force=True`` (``--force`` on the command line) runs it anyway.

Examples
--------
>>> from simulate import RingConfig
>>> w = estimate_workload(RingConfig())
>>> w.vehicle_steps, w.bytes < 2**24
(4800000, True)
>>> check_workload(RingConfig(T=4e8, save_interval=None))
Traceback (most recent call last):
...
ValueError: the run is 4.8e+11 vehicle-steps (120 vehicles x 4e+09 steps), about 4.44 h at 3e+07 per second, above the limit of 1e+10: use a larger --dt, a shorter --T or fewer --vehicles, or --force to run it anyway
"""  # noqa: E501 (a doctest's one-line error message)

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from .config import RingConfig
from .metrics import last_window

__all__ = ["MAX_VEHICLE_STEPS", "MAX_BYTES", "VEHICLE_STEPS_PER_SECOND", "Workload",
           "estimate_workload", "check_workload"]

#: Vehicle-steps above which a command refuses to run without ``--force``.
MAX_VEHICLE_STEPS = 10**10
#: Estimated bytes above which a command refuses to run without ``--force`` (4 GiB).
MAX_BYTES = 4 * 2**30
#: Speed of the compiled kernel on one core, for time estimates.
VEHICLE_STEPS_PER_SECOND = 3e7

_BLOCK = 500  # steps per kernel call (simulate.ring.CHUNK_STEPS)
_PER_VEHICLE = 1024  # bytes of the laws' tables per vehicle


@dataclass(frozen=True)
class Workload:
    """What a batch of runs needs.

    Attributes
    ----------
    runs : int
    vehicles : int
        Largest vehicle count of any run.
    steps : int
        Largest step count of any run.
    frames : int
        Largest stored-frame count of any run.
    vehicle_steps : int
        Sum over runs of vehicles times steps.
    bytes : int
        Estimated memory of the batch.
    frame_bytes : int
        The part of ``bytes`` in stored frames.
    history_bytes : int
        The part of ``bytes`` in the delay history.
    """

    runs: int
    vehicles: int
    steps: int
    frames: int
    vehicle_steps: int
    bytes: int
    frame_bytes: int
    history_bytes: int

    @property
    def seconds(self) -> float:
        """Estimated run time on one core, s."""
        return self.vehicle_steps / VEHICLE_STEPS_PER_SECOND


def _size(n: float) -> str:
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{int(n)} bytes"


def _duration(s: float) -> str:
    for unit, scale in (("years", 3.15e7), ("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= scale:
            return f"{s / scale:.3g} {unit}"
    return f"{s:.2g} s"


def estimate_workload(configs: RingConfig | Iterable[RingConfig]) -> Workload:
    """Vehicle-steps and memory of one run or of a batch (see the module docstring).

    Exact integer arithmetic: absurd values (``T = 1e300``) give absurd estimates, not overflow.
    """
    if isinstance(configs, RingConfig):
        configs = [configs]
    runs = vehicles = steps = frames = vsteps = total = frame_total = history_total = 0
    for c in configs:
        M, N, S = int(c.vehicles), int(c.steps), int(c.save_every)
        F = N // S + 1 if S else 1
        lag = c.max_lag / c.dt
        K = (math.ceil(lag) if math.isfinite(lag) else N) + 1
        links = 2 * M if c.delay_noise is not None else 0
        fb = 24 * M * F
        runs += 1
        vehicles, steps, frames = max(vehicles, M), max(steps, N), max(frames, F)
        vsteps += M * N
        frame_total += fb
        hb = (24 if c.integrator == "rk4" else 16) * M * K  # RK4 also keeps the accelerations
        history_total += hb
        window = last_window(float(c.T), float(c.dt)).samples
        total += fb + hb + 8 * links * _BLOCK + _PER_VEHICLE * M + 8 * M * window
    return Workload(runs, vehicles, steps, frames, vsteps, total, frame_total, history_total)


def check_workload(configs: RingConfig | Iterable[RingConfig], *, force: bool = False,
                   max_vehicle_steps: int | None = None, max_bytes: int | None = None) -> Workload:
    """The workload, if within the limits (or ``force``); ``ValueError`` naming the limit otherwise.

    Parameters
    ----------
    configs : RingConfig or iterable of RingConfig
    force : bool
        Skip the limits (``--force``).
    max_vehicle_steps, max_bytes : int, optional
        The limits; default :data:`MAX_VEHICLE_STEPS` and :data:`MAX_BYTES` (read at each call).

    Returns
    -------
    Workload
    """
    w = estimate_workload(configs)
    if force:
        return w
    max_vehicle_steps = MAX_VEHICLE_STEPS if max_vehicle_steps is None else max_vehicle_steps
    max_bytes = MAX_BYTES if max_bytes is None else max_bytes
    what = "the run" if w.runs == 1 else f"the {w.runs} runs"
    if w.vehicle_steps > max_vehicle_steps:
        shape = f"{w.vehicles} vehicles x {w.steps:.3g} steps" if w.runs == 1 else "in total"
        raise ValueError(
            f"{what} {'is' if w.runs == 1 else 'are'} {w.vehicle_steps:.3g} vehicle-steps ({shape}), about "
            f"{_duration(w.seconds)} at {VEHICLE_STEPS_PER_SECOND:.0e} per second, above the limit "
            f"of {max_vehicle_steps:.0e}: use a larger --dt, a shorter --T or fewer --vehicles, "
            "or --force to run it anyway")
    if w.bytes > max_bytes:
        hint = ("a coarser --save-interval or a shorter --T" if w.frame_bytes > w.bytes / 2
                else "fewer --vehicles or shorter delays" if w.history_bytes > w.bytes / 2
                else "fewer --vehicles")
        raise ValueError(
            f"{what} would need about {_size(w.bytes)} of memory ({w.frames:.3g} stored frames of "
            f"{w.vehicles} vehicles: {_size(w.frame_bytes)}), above the limit of {_size(max_bytes)}: "
            f"use {hint}, or --force to run it anyway")
    return w
