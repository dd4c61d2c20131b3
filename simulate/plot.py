"""Figures like the paper's: headways of selected vehicles, speed envelope, space-time diagram.

The panels are drawn on physical scales, not on the data's own range: headways and speeds from
0 to twice their equilibrium values (or the largest value reached), so that a settled ring is a
flat band and an unsettled one a wide spread, in every figure alike. Panels of one figure that
show the same quantity share one scale (:func:`plot_comparison`, :func:`common_ylim`); the
space-time diagram is a speed field (:func:`plot_space_time`) on the same speed scale as the
speed panel, in which stop-and-go waves show as stripes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from stability.io import atomic_outputs, check_output_path
from stability.options import FIGURE_FORMATS
from stability.plot import arrangement_words

from .result import SimulationResult
from .sweep import FundamentalDiagram

__all__ = ["headway_window", "plot_headways", "plot_speed_range", "plot_space_time",
           "plot_summary", "plot_comparison", "common_ylim", "headway_scale", "speed_scale",
           "figure_paths", "panel_figures", "save_figures", "FIGURE_FORMATS",
           "plot_fundamental_diagram", "save_fundamental_diagram", "check_figure_path"]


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


def _scale(equilibrium: float, values: np.ndarray) -> tuple[float, float]:
    """From 0 (or the smallest value, if negative) to twice the equilibrium value (or the
    largest value): equal for every run at one equilibrium, wider only where the run goes."""
    finite = values[np.isfinite(values)]
    lo = min(0.0, float(finite.min())) if finite.size else 0.0
    hi = max(2.0 * float(equilibrium), float(finite.max()) if finite.size else 0.0)
    return lo, hi if hi > lo else lo + 1.0


def _padded(lim: tuple[float, float]) -> tuple[float, float]:
    """Axis limits with room above the scale, so a curve at its top is not drawn on the frame."""
    return lim[0], lim[1] + 0.04 * (lim[1] - lim[0])


def headway_scale(result: SimulationResult, window: tuple[float, float] | None = None) -> tuple[float, float]:
    """The headway axis of :func:`plot_headways`, m: 0 to twice the largest equilibrium headway
    (or the largest headway in the time window, default :func:`headway_window`).

    Examples
    --------
    >>> from simulate import RingConfig, simulate
    >>> headway_scale(simulate(RingConfig(T=20.0)))
    (0.0, 44.0)
    """
    t0, t1 = headway_window(result) if window is None else window
    sel = (result.t >= t0) & (result.t <= t1)
    return _scale(float(np.max(result.eq_headway)), result.headway[sel])


def speed_scale(result: SimulationResult) -> tuple[float, float]:
    """The speed axis of :func:`plot_speed_range` and the colour scale of
    :func:`plot_space_time`, m/s: 0 to twice the equilibrium speed (or the top speed reached).

    Examples
    --------
    >>> from simulate import RingConfig, simulate
    >>> [round(x, 9) for x in speed_scale(simulate(RingConfig(T=20.0)))]  # equilibrium 10 m/s
    [0.0, 20.0]
    """
    return _scale(result.eq_speed, result.v)


def plot_headways(result: SimulationResult, ax=None, vehicles: Sequence[int] | None = None,
                  every: int = 6, window: tuple[float, float] | None = None, *,
                  ylim: tuple[float, float] | None = None):
    """Headways of selected vehicles against time (default every 6th vehicle, the paper's window).

    ``ylim`` defaults to :func:`headway_scale` (with a little room above). Returns the axes.
    """
    ax = _axes(ax)
    M = result.x.shape[1]
    idx = np.arange(0, M, every) if vehicles is None else np.asarray(vehicles, dtype=int)
    t0, t1 = headway_window(result) if window is None else window
    sel = (result.t >= t0) & (result.t <= t1)
    h = result.headway[sel][:, idx]
    ax.plot(result.t[sel], h, lw=0.8)
    ax.set_ylim(_padded(headway_scale(result, (t0, t1))) if ylim is None else ylim)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("headway (m)")
    ax.set_title(f"headways of {len(idx)} vehicles")
    return ax


def plot_speed_range(result: SimulationResult, ax=None, *, ylim: tuple[float, float] | None = None):
    """Minimum and maximum speed over all vehicles against time.

    ``ylim`` defaults to :func:`speed_scale` (with a little room above). Returns the axes.
    """
    ax = _axes(ax)
    vmin, vmax = result.speed_range()
    ax.plot(result.t, vmax, label="max speed", lw=0.9)
    ax.plot(result.t, vmin, label="min speed", lw=0.9)
    ax.set_ylim(_padded(speed_scale(result)) if ylim is None else ylim)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed (m/s)")
    ax.legend(loc="best", fontsize="small")
    return ax


def _speed_field(result: SimulationResult, frames: slice, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Speed at ``bins`` positions around the ring at each frame, shape ``(bins, frames)``:
    linear between the vehicles on either side (the ring is periodic)."""
    L = result.config.L
    grid = (np.arange(bins) + 0.5) * (L / bins)
    pos = np.mod(result.x[frames], L)
    v = result.v[frames]
    field = np.empty((bins, len(pos)))
    for k in range(len(pos)):
        order = np.argsort(pos[k], kind="stable")
        field[:, k] = np.interp(grid, pos[k][order], v[k][order], period=L)
    return grid, field


def plot_space_time(result: SimulationResult, ax=None, max_frames: int = 1000, cmap: str = "viridis", *,
                    y: str = "position", bins: int | None = None, clim: tuple[float, float] | None = None,
                    colorbar: bool = True):
    """Space-time diagram: speed as colour over time (x) and position on the ring (y).

    A ``pcolormesh`` of the speed field, in which waves show as stripes: with ``y="position"``
    the speed at ``bins`` positions around the ring (linear between neighbouring vehicles;
    default two per vehicle, 100 to 600); with ``y="vehicle"`` each vehicle's own speed, by
    vehicle number. At most ``max_frames`` evenly spaced stored frames are drawn.

    Parameters
    ----------
    result : SimulationResult
    ax : matplotlib Axes, optional
    max_frames : int
    cmap : str
        Colour map of the speed.
    y : {"position", "vehicle"}
    bins : int, optional
        Positions around the ring (``y="position"``).
    clim : (float, float), optional
        Colour scale, m/s; default :func:`speed_scale`.
    colorbar : bool
        Add a colour bar (labelled speed).

    Returns
    -------
    matplotlib.axes.Axes
        Holding one ``QuadMesh``.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from simulate import RingConfig, simulate
    >>> ax = plot_space_time(simulate(RingConfig(T=20.0)), y="vehicle")
    >>> type(ax.collections[0]).__name__, ax.get_ylabel()
    ('QuadMesh', 'vehicle')
    """
    if y not in ("position", "vehicle"):
        raise ValueError(f"y={y!r}: expected 'position' or 'vehicle'")
    ax = _axes(ax)
    F, M = result.v.shape
    frames = slice(None, None, max(1, int(np.ceil(F / max_frames))))
    t = result.t[frames]
    if y == "position":
        nbins = int(np.clip(2 * M, 100, 600)) if bins is None else int(bins)
        if nbins < 1:
            raise ValueError(f"bins={bins!r}: expected an integer >= 1")
        yy, speed = _speed_field(result, frames, nbins)
        ax.set_ylim(0.0, result.config.L)
        ax.set_ylabel("position on the ring (m)")
    else:
        yy, speed = np.arange(M), result.v[frames].T
        ax.set_ylim(-0.5, M - 0.5)
        ax.set_ylabel("vehicle")
    lo, hi = speed_scale(result) if clim is None else clim
    mesh = ax.pcolormesh(t, yy, speed, cmap=cmap, vmin=lo, vmax=hi, shading="nearest", rasterized=True)
    if colorbar:
        ax.figure.colorbar(mesh, ax=ax, label="speed (m/s)")
    ax.set_xlabel("time (s)")
    return ax


def common_ylim(axes) -> tuple[float, float]:
    """Give ``axes`` one y-scale, the union of their limits (so that panels of one quantity
    compare at a glance). Returns the limits.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import matplotlib.pyplot as plt
    >>> fig, (a, b) = plt.subplots(1, 2)
    >>> _ = a.set_ylim(0, 1), b.set_ylim(-1, 0.5)
    >>> common_ylim([a, b]), tuple(map(float, b.get_ylim()))
    ((-1.0, 1.0), (-1.0, 1.0))
    >>> plt.close(fig)
    """
    axes = list(np.ravel(axes))
    lims = np.array([ax.get_ylim() for ax in axes], dtype=float)
    out = (float(lims.min()), float(lims.max()))
    for ax in axes:
        ax.set_ylim(out)
    return out


def plot_summary(result: SimulationResult):
    """One figure with the three panels (headways, speed range, space-time). The speed panel
    and the space-time colours share one speed scale. Returns the figure."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 9), constrained_layout=True)
    speeds = speed_scale(result)
    plot_headways(result, axes[0])
    plot_speed_range(result, axes[1], ylim=_padded(speeds))
    plot_space_time(result, axes[2], clim=speeds)
    m = result.metrics
    state = f"settled at {m.settling_time:g} s" if m.settled else "not settled"
    fig.suptitle(f"{result.config.model.label}; {arrangement_words(result.config.arrangement)}: {state}",
                 fontsize="small")
    return fig


_KINDS = ("headways", "speeds", "spacetime")


def plot_comparison(results: Sequence[SimulationResult], kinds: Sequence[str] = ("headways", "speeds"),
                    titles: Sequence[str] | None = None, every: int = 6, *, figsize=None):
    """Runs side by side (one column each), one row per kind of panel, each row on one scale.

    Parameters
    ----------
    results : sequence of SimulationResult
    kinds : sequence of {"headways", "speeds", "spacetime"}
        The rows, top to bottom.
    titles : sequence of str, optional
        One per run; default the model, the platoons in words and the settling state.
    every : int
        Headway panels: every ``every``-th vehicle.
    figsize : (float, float), optional
        Default 3.6 by 3.0 inches per panel.

    Returns
    -------
    matplotlib.figure.Figure
        The rows share their y-axis (``sharey="row"``): a settled ring and an unsettled one
        differ at a glance. A space-time row shares one colour scale and one colour bar.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from simulate import RingConfig, simulate
    >>> from stability import PlatoonModel
    >>> runs = [simulate(RingConfig(PlatoonModel(m), T=20.0)) for m in ("none", "front")]
    >>> fig = plot_comparison(runs)
    >>> len({ax.get_ylim() for ax in fig.axes[:2]}), len({ax.get_ylim() for ax in fig.axes[2:]})
    (1, 1)
    """
    import matplotlib.pyplot as plt

    results = list(results)
    bad = [k for k in kinds if k not in _KINDS]
    if bad or not kinds:
        raise ValueError(f"kinds {list(kinds)!r}: expected some of {', '.join(_KINDS)}")
    if not results:
        raise ValueError("plot_comparison needs at least one result")
    rows, cols = len(kinds), len(results)
    fig, axes = plt.subplots(rows, cols, figsize=figsize or (3.6 * cols, 3.0 * rows), sharey="row",
                             constrained_layout=True, squeeze=False)
    scales = [speed_scale(r) for r in results]
    speeds = (min(s[0] for s in scales), max(s[1] for s in scales))  # one colour scale per figure
    for i, kind in enumerate(kinds):
        lims = []  # each panel's own scale, read before the next panel resets the shared axis
        for j, r in enumerate(results):
            ax = axes[i, j]
            if kind == "headways":
                plot_headways(r, ax, every=every)
            elif kind == "speeds":
                plot_speed_range(r, ax)
            else:
                plot_space_time(r, ax, clim=speeds, colorbar=False)
            lims.append(ax.get_ylim())
            if titles is not None:
                ax.set_title(titles[j], fontsize="x-small")
            else:
                m, c = r.metrics, r.config
                state = f"settled {m.settling_time:.0f} s" if m.settled else "not settled"
                ax.set_title(f"{c.model.label}\n{arrangement_words(c.arrangement)}: {state}", fontsize="x-small")
            if j:
                ax.set_ylabel("")
        axes[i, 0].set_ylim(min(lo for lo, _ in lims), max(hi for _, hi in lims))  # the row's union
        if kind == "spacetime":
            fig.colorbar(axes[i, -1].collections[0], ax=list(axes[i]), label="speed (m/s)")
    return fig


#: Figure formats :func:`save_figures` writes (matplotlib's names).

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


def plot_fundamental_diagram(fd: FundamentalDiagram, axes=None):
    """Flow and mean speed against density: the runs, the equilibrium curve and the unstable band.

    Each run is a marker (dot: settled; cross: not settled; open square: predicted unstable but
    growing too slowly to show within the run) at its density with its mean flow and mean speed
    over the last window; the line is the equilibrium ``q = rho V(1/rho)`` (and
    ``V(1/rho)``); the red band is where :mod:`stability` predicts the ring linearly unstable,
    the grey one where the optimal velocity function is flat (neutral).

    Parameters
    ----------
    fd : FundamentalDiagram
        From :func:`simulate.sweep.fundamental_diagram`.
    axes : pair of matplotlib Axes, optional
        Flow panel and speed panel; default a new figure with both side by side.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from simulate.sweep import FundamentalDiagram
    >>> rho = np.array([20.0, 45.0, 70.0]); v = np.array([18.0, 10.0, 3.0])
    >>> fd = FundamentalDiagram(rho, 3.6 * rho * v, v, np.array([True, False, True]), rho, 3.6 * rho * v, v,
    ...                         ((30.0, 60.0),), "example")
    >>> fig = plot_fundamental_diagram(fd)
    >>> [ax.get_xlabel() for ax in fig.axes]
    ['density (veh/km)', 'density (veh/km)']
    """
    import matplotlib.pyplot as plt

    if axes is None:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    ax_q, ax_v = axes
    fig = ax_q.figure
    for ax, runs, curve, ylabel in ((ax_q, fd.flow, fd.curve_flow, "flow (veh/h)"),
                                    (ax_v, 3.6 * fd.speed, 3.6 * fd.curve_speed, "mean speed (km/h)")):
        for k, (lo, hi) in enumerate(fd.unstable):
            ax.axvspan(lo, hi, color="tab:red", alpha=0.15, lw=0,
                       label="linearly unstable (stability)" if k == 0 else None)
        for k, (lo, hi) in enumerate(fd.neutral):
            ax.axvspan(lo, hi, color="0.5", alpha=0.15, lw=0,
                       label="neutral: V' = 0" if k == 0 else None)
        ax.plot(fd.curve_density, curve, color="0.3", lw=1.2, label="equilibrium")
        ok, slow = fd.settled, ~fd.decided
        ax.plot(fd.density[ok & ~slow], runs[ok & ~slow], "o", color="tab:blue", ms=4, label="run, settled")
        ax.plot(fd.density[~ok & ~slow], runs[~ok & ~slow], "x", color="tab:red", ms=5, label="run, not settled")
        if slow.any():
            ax.plot(fd.density[slow], runs[slow], "s", mfc="none", color="0.4", ms=5,
                    label="run, growth too slow to show in T")
        ax.set_xlabel("density (veh/km)")
        ax.set_ylabel(ylabel)
        finite = fd.density[np.isfinite(fd.density)]
        if finite.size:
            span = max(finite.max() - finite.min(), 1.0)
            ax.set_xlim(max(0.0, finite.min() - 0.1 * span), finite.max() + 0.1 * span)
        ax.set_ylim(bottom=0.0)
    ax_q.legend(fontsize="x-small", loc="best")
    fig.suptitle(f"Fundamental diagram: {fd.label}; runs over their last window", fontsize="small")
    return fig


def check_figure_path(path: str | Path) -> Path:
    """``path`` if it names a figure file that can be written (a suffix of ``FIGURE_FORMATS``:
    png, pdf, svg; an existing folder); ``ValueError`` otherwise.

    Examples
    --------
    >>> check_figure_path("fd.jpg")
    Traceback (most recent call last):
    ...
    ValueError: figure fd.jpg: expected a name ending in .png, .pdf or .svg
    """
    p = Path(path)
    if p.suffix.lstrip(".") not in FIGURE_FORMATS:
        raise ValueError(f"figure {path}: expected a name ending in "
                         f"{', '.join('.' + f for f in FIGURE_FORMATS[:-1])} or .{FIGURE_FORMATS[-1]}")
    return check_output_path(p, (p.suffix,))


def save_fundamental_diagram(fd: FundamentalDiagram, path: str | Path) -> Path:
    """Write :func:`plot_fundamental_diagram` to ``path`` (format from its suffix), atomically."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    target = check_figure_path(path)
    fig = plot_fundamental_diagram(fd)
    try:
        with atomic_outputs([target], suffix_checks=[(target.suffix,)]) as tmps:
            fig.savefig(tmps[0], format=target.suffix.lstrip("."), dpi=120)
    finally:
        plt.close(fig)
    return target
