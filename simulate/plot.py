"""Figures like the paper's: headways of selected vehicles, speed envelope, space-time diagram."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from stability.io import atomic_outputs, check_output_path

from .result import SimulationResult

__all__ = ["headway_window", "plot_headways", "plot_speed_range", "plot_space_time",
           "plot_summary", "figure_paths", "panel_figures", "save_figures", "FIGURE_FORMATS"]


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


#: Figure formats :func:`save_figures` writes (matplotlib's names).
FIGURE_FORMATS = ("png", "pdf", "svg")

_PANELS = ("headways", "speeds", "spacetime")


def figure_paths(prefix: str | Path, fmt: str = "png") -> list[Path]:
    """The files :func:`save_figures` writes, each checked (:func:`stability.io.check_output_path`).

    Call it before a long run to refuse a bad prefix or format up front.

    Raises
    ------
    ValueError
        An unknown format, a prefix whose folder does not exist, or a target that is a folder,
        a device or otherwise not a regular file.

    Examples
    --------
    >>> import tempfile
    >>> [p.name for p in figure_paths(Path(tempfile.mkdtemp()) / "run", "pdf")]
    ['run-headways.pdf', 'run-speeds.pdf', 'run-spacetime.pdf']
    >>> figure_paths("run", "jpg")
    Traceback (most recent call last):
    ...
    ValueError: figure format 'jpg': expected one of png, pdf, svg
    """
    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"figure format {fmt!r}: expected one of {', '.join(FIGURE_FORMATS)}")
    prefix = Path(prefix)
    if not prefix.name:
        raise ValueError(f"figure prefix {str(prefix)!r}: expected a file name prefix like figs/run")
    return [check_output_path(prefix.with_name(f"{prefix.name}-{name}.{fmt}"), (f".{fmt}",))
            for name in _PANELS]


def panel_figures(result: SimulationResult, every: int = 6):
    """The three panels of :func:`save_figures` as separate figures, one at a time.

    Yields ``(name, figure)`` with ``name`` in ``("headways", "speeds", "spacetime")``; the
    caller closes each figure (``matplotlib.pyplot.close``).
    """
    import matplotlib.pyplot as plt

    drawers = {"headways": lambda r, ax: plot_headways(r, ax, every=every),
               "speeds": plot_speed_range, "spacetime": plot_space_time}
    for name in _PANELS:
        fig, ax = plt.subplots(figsize=(6, 3.5), constrained_layout=True)
        try:
            drawers[name](result, ax)
        except BaseException:
            plt.close(fig)
            raise
        yield name, fig


def save_figures(result: SimulationResult, prefix: str | Path, fmt: str = "png", every: int = 6) -> list[Path]:
    """Write ``PREFIX-headways.FMT`` (every ``every``-th vehicle), ``PREFIX-speeds.FMT`` and
    ``PREFIX-spacetime.FMT``.

    All or nothing (:func:`stability.io.atomic_outputs`, each figure saved with an explicit
    ``format=``): if any figure fails, none of the three files changes and no partial or
    temporary file is left. The prefix's folder must exist.

    Raises
    ------
    ValueError
        See :func:`figure_paths` (checked before any figure is drawn).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    paths = figure_paths(prefix, fmt)
    with atomic_outputs(paths, suffix_checks=[(f".{fmt}",)] * len(paths)) as tmps:
        for (_, fig), tmp in zip(panel_figures(result, every), tmps):
            try:
                fig.savefig(tmp, format=fmt, dpi=120)
            finally:
                plt.close(fig)
    return paths
