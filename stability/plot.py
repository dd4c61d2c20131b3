"""Figures of stability maps, in the style of the paper's Figs. ``stabplot1``-``stabplot3``."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .maps import StabilityMap

__all__ = ["plot_stability_map", "plot_stability_maps"]


def _label(sm: StabilityMap, curve) -> str:
    cell = f"cell {sm.arrangement.label}"
    if sm.model.connection not in ("front", "twoway"):
        return cell
    if curve.delay_bwd != curve.delay and sm.model.connection == "twoway":
        return f"{cell}, $t_{{df}}$ = {curve.delay:g} s, $t_{{db}}$ = {curve.delay_bwd:g} s"
    return f"{cell}, $t_d$ = {curve.delay:g} s"


def plot_stability_maps(maps: Sequence[StabilityMap], labels: Sequence[str] | None = None,
                        ax=None, title: str | None = None, show_theorem: bool = True):
    """Overlay several maps (one colour per curve): stable regions shaded, exact boundaries
    solid, the paper's printed criterion dashed.

    Returns the matplotlib ``Axes``.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.4), constrained_layout=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    k = 0
    a_top = max(sm.a_max for sm in maps)
    alpha = max(0.04, 0.2 / sum(len(sm.curves) for sm in maps))  # overlaps stay light
    for i, sm in enumerate(maps):
        for curve in sm.curves:
            color = colors[k % len(colors)]
            k += 1
            h = np.array([pt.h for pt in curve.points])
            label = labels[i] if labels is not None else _label(sm, curve)
            depth = max((len(pt.stable_a) for pt in curve.points), default=0)
            for j in range(depth):
                lo = np.array([pt.stable_a[j][0] if len(pt.stable_a) > j else np.nan for pt in curve.points])
                hi = np.array([(pt.stable_a[j][1] if pt.stable_a[j][1] is not None else sm.a_max)
                               if len(pt.stable_a) > j else np.nan for pt in curve.points])
                ax.fill_between(h, lo, hi, where=np.isfinite(lo), color=color, alpha=alpha, lw=0)
                ax.plot(h, lo, color=color, lw=1.6, label=label if j == 0 else None)
                upper = np.where(hi < sm.a_max, hi, np.nan)
                if np.isfinite(upper).any():
                    ax.plot(h, upper, color=color, lw=1.6)
            if show_theorem and sm.theorem_label:
                th = np.array([pt.theorem if pt.theorem is not None else np.nan for pt in curve.points])
                ax.plot(h, th, color=color, lw=1.0, ls="--")
    if show_theorem and any(sm.theorem_label for sm in maps):
        ax.plot([], [], color="0.3", ls="--", lw=1.0, label=f"{maps[0].theorem_label} (printed)")
    ax.set_xlabel("equilibrium headway $h$ (m)")
    ax.set_ylabel("sensitivity $a$ (1/s)")
    # zoom to the boundaries drawn (stable regions reaching a_max stay shaded to the top)
    drawn = [v for line in ax.get_lines() for v in np.asarray(line.get_ydata(), float) if np.isfinite(v)]
    top = min(a_top, 1.3 * max(drawn)) if drawn and max(drawn) > 0 else a_top
    ax.set_ylim(0, top)
    ax.legend(fontsize=8, frameon=False, loc="upper right")
    sm = maps[0]
    ax.set_title(title or f"{sm.model.label}\n{sm.domain}; stable above the solid line (shaded); "
                 f"delays {sm.method.label}", fontsize=9)
    return ax


def plot_stability_map(sm: StabilityMap, ax=None, title: str | None = None, show_theorem: bool = True):
    """Plot one :class:`~stability.maps.StabilityMap` (one curve per delay).

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from stability import PlatoonModel, Arrangement
    >>> from stability.maps import stability_map
    >>> sm = stability_map(PlatoonModel("none"), Arrangement.uniform(3), headways=[15.0, 22.0, 29.0])
    >>> ax = plot_stability_map(sm)
    >>> ax.get_xlabel()
    'equilibrium headway $h$ (m)'
    """
    return plot_stability_maps([sm], ax=ax, title=title, show_theorem=show_theorem)
