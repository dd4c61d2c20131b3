"""Summary metrics of a ring-road run, and the same quantities from stored trajectories.

The engine measures the run's metrics at every time step (so they do not depend on the save
interval); the functions here compute them from stored frames, for post-hoc analysis and as an
independent check.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from .result import SimulationResult

__all__ = ["Summary", "summary_table", "ring_headways", "headway_spread", "settling_time",
           "speed_envelope"]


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
        Onsets of emergency braking (a vehicle entering the braking state).
    collisions : int
        Onsets of a headway below the vehicle length.
    finite : bool
        No NaN or infinity in any state: a run whose state stops being finite ends there
        (and is never settled).
    nonfinite_time : float or None
        Time (s) of the first non-finite state; ``None`` if every state was finite.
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
