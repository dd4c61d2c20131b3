"""Summary metrics of a ring-road run, and the same quantities from stored trajectories.

The engine measures the run's metrics at every time step (so they do not depend on the save
interval); the functions here compute them from stored frames, for post-hoc analysis and as an
independent check.

What ring-road studies report (Sugiyama et al. 2008; Stern et al. 2018; Treiber & Kesting,
*Traffic Flow Dynamics*), with this module's definitions:

* **Braking episodes** (:func:`braking_episodes`): a vehicle's episode of emergency braking
  starts when it brakes after not having braked for at least :data:`BRAKE_GAP` seconds. The
  braking rule switches on and off from one step to the next while a vehicle slides along the
  safe distance (the braking deceleration closes the gap condition at once, the car-following
  law reopens it), and how often it switches is set by ``dt``; merging re-entries that follow
  within a fixed time, not a fixed number of steps, makes the count a property of the motion.
* **The last window** (:func:`last_window`): the last ``min(WINDOW, T / 2)`` seconds, sampled
  every :data:`WINDOW_SAMPLE` seconds (rounded to whole steps). Mean speed, flow ``q = rho v``
  (veh/h; on a ring the space-mean flow equals the flow a detector counts on average), the
  standard deviation of the speeds, and the wave speed are measured on these samples.
* **Wave speed** (:func:`wave_speed`): from the space-time field in vehicle numbers: the
  dominant Fourier mode ``k`` of the speeds around the ring advances in phase at ``omega``;
  a steady travelling wave then moves upstream through the vehicles at
  ``s = omega M / (2 pi k)`` vehicles per second, i.e. at ``c = vbar - s L / M`` over the
  ground (exact for a steady wave: vehicles cross any point of the wave at a rate
  ``rho (u - c)`` that is the same everywhere). km/h, negative upstream.
* **Jams** (:func:`count_jams`): clusters of consecutive vehicles (around the ring) slower than
  :data:`JAM_SPEED_FRACTION` of the equilibrium speed, at ``T``.
* **Stopped** (:func:`stopped_fraction`): the fraction of vehicle-time below
  :data:`STOP_SPEED` (1 m/s), over the whole run.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from .result import SimulationResult

__all__ = ["Summary", "summary_table", "ring_headways", "headway_spread", "settling_time",
           "speed_envelope", "BRAKE_GAP", "STOP_SPEED", "JAM_SPEED_FRACTION", "WINDOW",
           "WINDOW_SAMPLE", "WAVE_MIN_STD", "LastWindow", "last_window", "braking_episodes",
           "count_jams", "stopped_fraction", "mean_flow", "wave_speed"]

#: Seconds without braking after which a vehicle's next braking step starts a new episode.
BRAKE_GAP = 3.0
#: Speed below which a vehicle counts as stopped, m/s.
STOP_SPEED = 1.0
#: A vehicle slower than this fraction of the equilibrium speed belongs to a jam.
JAM_SPEED_FRACTION = 0.5
#: Length of the last window, s (at most half the run).
WINDOW = 200.0
#: Seconds between the samples of the last window (rounded to whole steps).
WINDOW_SAMPLE = 1.0
#: Standard deviation of the speeds (m/s) below which a ring has no wave to measure.
WAVE_MIN_STD = 0.01


@dataclass(frozen=True)
class Summary:
    """What a ring-road run did.

    Attributes
    ----------
    settled : bool
        The headway spread fell below the tolerance and stayed below it until ``T``.
    settling_time : float or None
        First time (s) from which the spread stays below the tolerance; ``None`` if not settled.
    final_headway_std : float
        Standard deviation of the headways over vehicles at ``T``, m.
    final_spread : float
        Spread (max minus min over vehicles) of the headway deviations from equilibrium at ``T``, m.
    min_speed, max_speed : float
        Extreme speeds over all vehicles and all time steps, m/s.
    min_headway : float
        Smallest headway over all vehicles and time steps, m.
    braking_events : int
        Episodes of emergency braking, summed over vehicles: a vehicle's episode starts when it
        brakes after :data:`BRAKE_GAP` seconds or more without braking (re-entries within that
        time continue the episode; see the module docstring). In 0.1.0 this counted
        every entry into the braking state, which grows as ``1 / dt``.
    collisions : int
        Onsets of a headway below the vehicle length.
    finite : bool
        No NaN or infinity in any state: a run whose state stops being finite ends there
        (and is never settled).
    nonfinite_time : float or None
        Time (s) of the first non-finite state; ``None`` if every state was finite.
    braking_time : float
        Time spent braking, summed over vehicles, vehicle-seconds.
    vehicles_braked : int or None
        Vehicles that braked at least once.
    stopped_fraction : float
        Fraction of the vehicle-time (all vehicles, all steps) below :data:`STOP_SPEED`.
    jams : int or None
        Clusters of consecutive vehicles slower than :data:`JAM_SPEED_FRACTION` times the
        equilibrium speed, at ``T``.
    wave_speed_kmh : float
        Propagation speed of the dominant wave over the last window, km/h, negative upstream
        (:func:`wave_speed`); ``nan`` when the speeds vary by less than :data:`WAVE_MIN_STD`.
    mean_speed : float
        Mean speed over vehicles and the last window, m/s.
    mean_flow : float
        Mean flow over the last window, ``rho * mean_speed``, veh/h.
    speed_std : float
        Standard deviation of the speeds over vehicles and the last window, m/s.
    window_start : float
        Start of the last window, s (it ends at ``T``; :func:`last_window`).

    ``None`` or ``nan`` in the fields after ``nonfinite_time``: not measured (a result saved
    before they existed).
    """

    settled: bool
    settling_time: float | None
    final_headway_std: float
    final_spread: float
    min_speed: float
    max_speed: float
    min_headway: float
    braking_events: int
    collisions: int
    finite: bool
    nonfinite_time: float | None = None
    braking_time: float = math.nan
    vehicles_braked: int | None = None
    stopped_fraction: float = math.nan
    jams: int | None = None
    wave_speed_kmh: float = math.nan
    mean_speed: float = math.nan
    mean_flow: float = math.nan
    speed_std: float = math.nan
    window_start: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (non-finite floats as ``None``)."""
        out = asdict(self)
        for k, val in out.items():
            if isinstance(val, float) and not np.isfinite(val):
                out[k] = None
        return out


def ring_headways(x: npt.ArrayLike, L: float) -> np.ndarray:
    """Headways ``x_{i+1} - x_i`` (last vehicle: ``x_0 + L - x_{M-1}``) along the last axis.

    Examples
    --------
    >>> ring_headways([0.0, 20.0, 45.0], 66.0).tolist()
    [20.0, 25.0, 21.0]
    """
    x = np.asarray(x, dtype=float)
    return np.concatenate([np.diff(x, axis=-1), x[..., :1] + L - x[..., -1:]], axis=-1)


def headway_spread(headway: npt.ArrayLike, eq_headway: npt.ArrayLike) -> np.ndarray:
    """Max minus min over vehicles (last axis) of ``headway - eq_headway``, m."""
    dev = np.asarray(headway, float) - np.asarray(eq_headway, float)
    spread: np.ndarray = dev.max(axis=-1) - dev.min(axis=-1)
    return spread


def settling_time(t: npt.ArrayLike, spread: npt.ArrayLike, tol: float) -> float | None:
    """First time from which ``spread < tol`` holds to the end; ``None`` if it fails at the end.

    Examples
    --------
    >>> settling_time([0, 1, 2, 3], [5.0, 0.05, 0.2, 0.01], 0.1)
    3.0
    >>> settling_time([0, 1], [5.0, 1.0], 0.1) is None
    True
    """
    t = np.asarray(t, float)
    ok = np.asarray(spread, float) < tol
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0] if bad.size == 0 else t[bad[-1] + 1])


def speed_envelope(v: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Minimum and maximum speed over vehicles (last axis) at each stored time."""
    v = np.asarray(v, float)
    return v.min(axis=-1), v.max(axis=-1)


@dataclass(frozen=True)
class LastWindow:
    """The samples of the last window of a run (:func:`last_window`).

    Attributes
    ----------
    start : int
        Step of the first sample (at least 1).
    every : int
        Steps between samples.
    samples : int
        Number of samples; the last is the state at ``T``.
    dt : float
        The time step, s.
    """

    start: int
    every: int
    samples: int
    dt: float

    @property
    def interval(self) -> float:
        """Seconds between samples."""
        return self.every * self.dt

    @property
    def start_time(self) -> float:
        """Time of the first sample, s."""
        return self.start * self.dt

    @property
    def steps(self) -> np.ndarray:
        """The sampled steps."""
        return self.start + self.every * np.arange(self.samples)


def last_window(T: float, dt: float, window: float = WINDOW, sample: float = WINDOW_SAMPLE) -> LastWindow:
    """The last ``min(window, T / 2)`` seconds of a run, sampled every ``sample`` seconds
    (rounded to a whole number of steps, at least one), ending with the state at ``T``.

    Examples
    --------
    >>> w = last_window(4000.0, 0.1)
    >>> w.samples, w.start_time, w.interval
    (201, 3800.0, 1.0)
    >>> last_window(20.0, 0.1).start_time
    10.0
    """
    steps = int(round(T / dt))
    every = max(1, int(round(sample / dt)))
    span = int(round(min(window, T / 2.0) / dt))
    samples = span // every + 1
    return LastWindow(steps - (samples - 1) * every, every, samples, float(dt))


def braking_episodes(braking: npt.ArrayLike, dt: float, gap: float = BRAKE_GAP) -> tuple[int, float, int]:
    """Episodes, vehicle-seconds and vehicles of emergency braking from the braking state of
    every vehicle at every step (shape ``(steps, vehicles)``).

    A braking step starts a new episode of its vehicle unless that vehicle braked less than
    ``gap`` seconds earlier.

    Returns
    -------
    episodes : int
    braking_time : float
        Braking steps times ``dt``, vehicle-seconds.
    vehicles_braked : int

    Examples
    --------
    >>> b = [[1, 0], [0, 0], [1, 0], [0, 0], [0, 0], [0, 0], [1, 1]]   # dt = 0.5 s
    >>> braking_episodes(b, 0.5, gap=1.5)   # vehicle 0: steps 0, 2 (1 s later) and 6 (2 s later)
    (3, 2.0, 2)
    """
    b = np.asarray(braking, dtype=bool)
    episodes = 0
    for j in range(b.shape[1]):
        steps = np.flatnonzero(b[:, j])
        if steps.size:
            episodes += 1 + int(np.sum(np.diff(steps) * dt >= gap))
    return episodes, float(b.sum() * dt), int(b.any(axis=0).sum())


def count_jams(v: npt.ArrayLike, threshold: float) -> int:
    """Clusters of consecutive vehicles around the ring (last axis: vehicle ``i + 1`` ahead of
    ``i``, the last one behind the first) slower than ``threshold``; a ring slow everywhere is
    one jam.

    Examples
    --------
    >>> count_jams([0.5, 9.0, 0.2, 0.1, 9.0, 9.0, 0.3], 5.0)   # the last and first vehicles: one jam
    2
    >>> count_jams([9.0, 9.0], 5.0), count_jams([1.0, 2.0], 5.0)
    (0, 1)
    """
    slow = np.asarray(v, dtype=float) < threshold
    if slow.all():
        return int(slow.size > 0)
    return int(np.sum(slow & ~np.roll(slow, 1)))


def stopped_fraction(v: npt.ArrayLike, stop_speed: float = STOP_SPEED) -> float:
    """Fraction of the entries of ``v`` (speeds at steps and vehicles) below ``stop_speed``.

    Examples
    --------
    >>> stopped_fraction([[0.0, 5.0], [0.5, 0.9]])
    0.75
    """
    v = np.asarray(v, dtype=float)
    return float(np.mean(v < stop_speed))


def mean_flow(v: npt.ArrayLike, L: float) -> float:
    """Flow ``rho * vbar`` (veh/h) of a ring of length ``L`` (m) from its speeds (last axis:
    vehicles; averaged over every other axis, m/s).

    Examples
    --------
    >>> mean_flow([[10.0, 10.0], [12.0, 8.0]], 44.0)   # 2 vehicles on 44 m at 10 m/s
    1636.3636363636363
    """
    v = np.asarray(v, dtype=float)
    return float(3600.0 * v.shape[-1] / L * v.mean())


def wave_speed(v: npt.ArrayLike, interval: float, L: float, cells: int = 1,
               min_std: float = WAVE_MIN_STD) -> float:
    """Propagation speed (km/h, negative upstream) of the dominant wave in a ring's speeds.

    Parameters
    ----------
    v : array_like, shape (samples, vehicles)
        Speeds (m/s) sampled every ``interval`` seconds; vehicle ``i + 1`` ahead of ``i``.
    interval : float
        Seconds between samples.
    L : float
        Ring length, m.
    cells : int
        The ring is this many copies of one cell of vehicles: a wave then has at most
        ``cells // 2`` crests around the ring (higher harmonics in vehicle number are the
        pattern within a cell, not a wave); ``1`` (a cell as long as the ring): up to ``M // 2``.
    min_std : float
        Below this standard deviation of the speeds (m/s) there is no wave: ``nan``.

    Returns
    -------
    float
        ``3.6 (vbar - omega L / (2 pi k))``: ``k`` the Fourier mode (waves around the ring, over
        vehicle numbers) of largest mean power, ``omega`` the least-squares slope of its unwrapped phase (see the
        module docstring); ``nan`` without a wave, with fewer than three samples, a
        non-finite speed or fewer than two vehicles. The phase must advance by less than
        ``pi`` between samples: the wave moves less than half its length (``M / (2 k)``
        vehicles) per sample.

    Examples
    --------
    >>> t = np.arange(100.0)[:, None]; j = np.arange(40)[None, :]
    >>> v = 10 + np.cos(2 * np.pi * 2 * (j + 0.75 * t) / 40)   # 2 waves, 0.75 vehicles/s upstream
    >>> round(wave_speed(v, 1.0, 800.0), 9)     # 3.6 (10 - 0.75 * 800 / 40) km/h
    -18.0
    """
    v = np.asarray(v, dtype=float)
    if v.ndim != 2 or v.shape[0] < 3 or v.shape[1] < 2 or not np.all(np.isfinite(v)):
        return math.nan
    if not np.std(v) >= min_std:
        return math.nan
    top = v.shape[1] // 2 if cells <= 1 else max(1, int(cells) // 2)
    modes = np.fft.rfft(v, axis=1)[:, 1:top + 1]  # k = 1 .. top crests around the ring
    k = int(np.argmax(np.mean(np.abs(modes) ** 2, axis=0))) + 1
    phase = np.unwrap(np.angle(modes[:, k - 1]))
    t = np.arange(v.shape[0]) * float(interval)
    omega = float(np.polyfit(t, phase, 1)[0])
    return 3.6 * (float(v.mean()) - omega * L / (2.0 * math.pi * k))


def summary_table(results: Iterable[Summary | SimulationResult]) -> dict[str, np.ndarray]:
    """The metrics of many runs as one array per metric (``settling_time``: ``nan`` if unsettled;
    ``nonfinite_time``: ``nan`` if finite).

    Examples
    --------
    >>> s = Summary(True, 12.5, 0.01, 0.02, 8.0, 12.0, 17.0, 4, 0, True)
    >>> summary_table([s, s])["settling_time"].tolist()
    [12.5, 12.5]
    """
    rows = [getattr(r, "metrics", r) for r in results]
    out: dict[str, np.ndarray] = {}
    for name in Summary.__dataclass_fields__:
        vals = [getattr(m, name) for m in rows]
        if name in ("settling_time", "nonfinite_time"):
            out[name] = np.array([np.nan if x is None else x for x in vals], dtype=float)
        else:
            out[name] = np.array(vals)
    return out
