"""Figures like the paper's: headways of selected vehicles, speed envelope, space-time diagram."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .result import SimulationResult

__all__ = ["headway_window", "plot_headways", "plot_speed_range", "plot_space_time",
           "plot_summary", "save_figures"]


def headway_window(result: SimulationResult, tail: float = 200.0, minimum: float = 10.0) -> tuple[float, float]:
    """The paper's time window for headway plots.

    Not settled: the last ``tail`` seconds (3800-4000 s for the paper's runs). Settled: from 0
    to the settling time (at least ``minimum`` seconds).

    Examples
    --------
    >>> from simulate import RingConfig, simulate
    >>> headway_window(simulate(RingConfig(T=20.0)))
    (0.0, 20.0)
    """
    T = float(result.t[-1])
    ts = result.metrics.settling_time
    if result.metrics.settled and ts is not None:
        return 0.0, float(min(T, max(ts, minimum)))
    return max(0.0, T - tail), T


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(6, 3.5))
    return ax


def plot_headways(result: SimulationResult, ax=None, vehicles: Sequence[int] | None = None,
                  every: int = 6, window: tuple[float, float] | None = None):
    """Headways of selected vehicles against time (default every 6th vehicle, the paper's window).

    Returns the axes.
    """
    ax = _axes(ax)
    M = result.x.shape[1]
    idx = np.arange(0, M, every) if vehicles is None else np.asarray(vehicles, dtype=int)
    t0, t1 = headway_window(result) if window is None else window
    sel = (result.t >= t0) & (result.t <= t1)
    h = result.headway[sel][:, idx]
    ax.plot(result.t[sel], h, lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("headway (m)")
    ax.set_title(f"headways of {len(idx)} vehicles")
    return ax


def plot_speed_range(result: SimulationResult, ax=None):
    """Minimum and maximum speed over all vehicles against time. Returns the axes."""
    ax = _axes(ax)
    vmin, vmax = result.speed_range()
    ax.plot(result.t, vmax, label="max speed", lw=0.9)
    ax.plot(result.t, vmin, label="min speed", lw=0.9)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed (m/s)")
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_space_time(result: SimulationResult, ax=None, max_frames: int = 1000, cmap: str = "viridis"):
    """Space-time diagram (position on the ring against time) coloured by speed.

    At most ``max_frames`` evenly spaced stored frames are drawn. Returns the axes.
    """
    ax = _axes(ax)
    F = len(result.t)
    step = max(1, int(np.ceil(F / max_frames)))
    t = result.t[::step]
    pos = np.mod(result.x[::step], result.config.L)
    v = result.v[::step]
    tt = np.broadcast_to(t[:, None], pos.shape)
    sc = ax.scatter(tt.ravel(), pos.ravel(), c=v.ravel(), s=0.5, cmap=cmap, marker=".",
                    linewidths=0, rasterized=True)
    ax.figure.colorbar(sc, ax=ax, label="speed (m/s)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position (m)")
    return ax


def plot_summary(result: SimulationResult):
    """One figure with the three panels. Returns the figure."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 9), constrained_layout=True)
    plot_headways(result, axes[0])
    plot_speed_range(result, axes[1])
    plot_space_time(result, axes[2])
    m = result.metrics
    state = f"settled at {m.settling_time:g} s" if m.settled else "not settled"
    fig.suptitle(f"{result.config.model.label}; {result.config.arrangement.label}: {state}", fontsize="small")
    return fig


def save_figures(result: SimulationResult, prefix: str | Path, fmt: str = "png", every: int = 6) -> list[Path]:
    """Write ``PREFIX-headways.FMT`` (every ``every``-th vehicle), ``PREFIX-speeds.FMT`` and
    ``PREFIX-spacetime.FMT``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    prefix = Path(prefix)
    if prefix.parent and not prefix.parent.exists():
        prefix.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    panels = (("headways", lambda r, ax: plot_headways(r, ax, every=every)),
              ("speeds", plot_speed_range), ("spacetime", plot_space_time))
    for name, fn in panels:
        fig, ax = plt.subplots(figsize=(6, 3.5), constrained_layout=True)
        fn(result, ax)
        path = prefix.with_name(f"{prefix.name}-{name}.{fmt}")
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths
