"""Figures: stability maps in the style of the paper's Figs. ``stabplot1``-``stabplot3``, and the
Bode magnitude of a peak-gain string-stability test.

Several curves share one map without stacked translucent fills (they would mix into brown):
each curve's stable region is hatched with its own pattern and outlined by its exact boundary,
in a colour-blind-safe palette (Okabe & Ito). An upward triangle on the top edge marks each
headway where a curve leaves the plotted range: no ``a <= a_max`` is stable there, its boundary
lies above ``a_max``. Legend entries are in words ("platoons of 4", "delay 0.8 s"); what all
curves share is the legend's title.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # only for annotations: importing the maps pulls in the root machinery
    from .arrangement import Arrangement, Platoon
    from .maps import NeutralCurve, StabilityMap
    from .string_stability import PeakGain

__all__ = ["plot_stability_map", "plot_stability_maps", "plot_peak_gain", "arrangement_words", "MAP_COLORS",
           "MAP_HATCHES"]

#: Line and hatch colours of the curves of a map, in order: the Okabe & Ito palette, which
#: stays distinct for the common colour-vision deficiencies (its yellow, too light on white,
#: is left out).
MAP_COLORS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000")

#: Hatch pattern of each curve's stable region, in order (one direction or dot per curve, so
#: that overlapping regions stay legible as a mesh).
MAP_HATCHES = ("/", "\\", "|", "-", ".", "x", "+", "o")


def arrangement_words(arrangement: Arrangement) -> str:
    """A cell of platoons in words, front to back, for legends and titles.

    Examples
    --------
    >>> from stability import Arrangement, parse_arrangement
    >>> arrangement_words(Arrangement.uniform(4)), arrangement_words(parse_arrangement("6,1,1"))
    ('platoons of 4', 'platoon of 6, then 2 HDVs')
    >>> arrangement_words(parse_arrangement("6x15,1x30")), arrangement_words(parse_arrangement("1"))
    ('15 platoons of 6, then 30 HDVs', 'HDVs only')
    """
    platoons = arrangement.platoons

    def kind(pl: Platoon) -> tuple[str, str]:  # (singular, plural)
        if not pl.cav:
            return "an HDV", "HDVs"
        if pl.size == 1:
            return "a connected CAV", "connected CAVs"
        return f"a platoon of {pl.size}", f"platoons of {pl.size}"

    if len(platoons) == 1:
        pl = platoons[0]
        return "HDVs only" if not pl.cav else kind(pl)[1]
    runs: list[str] = []  # front to back, consecutive equal platoons counted
    for pl, group in itertools.groupby(platoons):
        n = len(list(group))
        one, many = kind(pl)
        runs.append(one if n == 1 else f"{n} {many}")
    first = runs[0].split(" ", 1)
    runs[0] = first[1] if first[0] in ("a", "an") else runs[0]  # "platoon of 6, then an HDV"
    return ", then ".join(runs)


def _delay_words(sm: StabilityMap, curve: NeutralCurve) -> str | None:
    """The curve's communication delay in words, or None for a model without communication."""
    if sm.model.connection not in ("front", "twoway"):
        return None
    if sm.model.connection == "twoway" and curve.delay_bwd != curve.delay:
        return f"delays {curve.delay:g} s forward, {curve.delay_bwd:g} s backward"
    return "no delay" if curve.delay == 0 else f"delay {curve.delay:g} s"


def _curve_labels(maps: Sequence[StabilityMap], labels: Sequence[str] | None) -> tuple[list[str], str | None]:
    """Legend text of every curve, and the legend title (what all curves share), in words."""
    curves = [(sm, c) for sm in maps for c in sm.curves]
    if labels is not None:  # the caller's words per map; a map's curves differ by delay
        out = []
        for i, sm in enumerate(maps):
            for c in sm.curves:
                delay = _delay_words(sm, c) if len(sm.curves) > 1 else None
                out.append(labels[i] if delay is None else f"{labels[i]}, {delay}")
        return out, None
    parts = [[sm.model.label if len({m.model.label for m in maps}) > 1 else None,
              arrangement_words(sm.arrangement), _delay_words(sm, c)] for sm, c in curves]
    common: list[str] = []
    if len(curves) > 1:  # a part all curves share goes to the legend title
        for k in range(3):
            first = parts[0][k]
            if first is not None and all(p[k] == first for p in parts):
                common.append(first)
                for p in parts:
                    p[k] = None
    out = [", ".join(x for x in p if x) for p in parts]
    if not all(out):  # nothing distinguishes the curves: keep every part on each entry
        return [", ".join(x for x in (*common, *p) if x) for p in parts], None
    return out, ", ".join(common) or None


def plot_stability_maps(maps: Sequence[StabilityMap], labels: Sequence[str] | None = None,
                        ax=None, title: str | None = None, show_theorem: bool = True, *,
                        colors: Sequence[str] | None = None, hatches: Sequence[str] | None = None):
    """Overlay several maps, one colour and hatch pattern per curve.

    Each curve's stable region is hatched (no fill), its exact boundaries solid, the paper's
    printed criterion dashed in the same colour; an upward triangle on the top edge marks each
    headway where no ``a <= a_max`` is stable (the boundary lies above the plotted range).

    Parameters
    ----------
    maps : sequence of StabilityMap
        Their curves are drawn in order.
    labels : sequence of str, optional
        One legend text per map (a map with several curves adds each curve's delay). Default:
        the curves in words, what they share as the legend's title.
    ax : matplotlib Axes, optional
        Draw into it; default a new figure.
    title : str, optional
        Default: the model, the domain and the delay treatment.
    show_theorem : bool
        Draw the printed criterion where the maps have one.
    colors, hatches : sequence of str, optional
        Per curve, cycled; default :data:`MAP_COLORS` and :data:`MAP_HATCHES`.

    Returns
    -------
    matplotlib.axes.Axes
        One hatched collection per curve (``ax.collections``, labelled like its legend entry).

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from stability import PlatoonModel, Arrangement
    >>> from stability.maps import stability_map
    >>> hs = [15.0, 22.0, 29.0]
    >>> maps = [stability_map(PlatoonModel("none"), Arrangement.uniform(N), headways=hs) for N in (2, 3)]
    >>> ax = plot_stability_maps(maps)
    >>> [t.get_text() for t in ax.get_legend().get_texts()][:2]
    ['platoons of 2', 'platoons of 3']
    >>> [c.get_hatch() for c in ax.collections]
    ['/', '\\\\']
    """
    import matplotlib.pyplot as plt
    from matplotlib.artist import Artist
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Patch
    from matplotlib.transforms import ScaledTranslation

    if ax is None:
        _, ax = plt.subplots(figsize=(8.0, 4.4), constrained_layout=True)
    colors = list(colors or MAP_COLORS)
    hatches = list(hatches or MAP_HATCHES)
    texts, legend_title = _curve_labels(maps, labels)
    a_top = max(sm.a_max for sm in maps)
    handles: list[Artist] = []
    above = []  # (curve number, colour, headways with no stable a shown)
    k = 0
    for sm in maps:
        for curve in sm.curves:
            color, hatch, text = colors[k % len(colors)], hatches[k % len(hatches)], texts[k]
            h = np.array([pt.h for pt in curve.points])
            depth = max((len(pt.stable_a) for pt in curve.points), default=0)
            polygons = []
            for j in range(depth):
                lo = np.array([pt.stable_a[j][0] if len(pt.stable_a) > j else np.nan for pt in curve.points])
                hi = np.array([(pt.stable_a[j][1] if pt.stable_a[j][1] is not None else sm.a_max)
                               if len(pt.stable_a) > j else np.nan for pt in curve.points])
                polygons += _bands(h, lo, hi)
                ax.plot(h, lo, color=color, lw=1.6)
                upper = np.where(hi < sm.a_max, hi, np.nan)
                if np.isfinite(upper).any():
                    ax.plot(h, upper, color=color, lw=1.6)
            # one artist per curve: every band of its stable set, hatched in a lighter shade of
            # its colour (the boundaries stay in front)
            region = PolyCollection(polygons, facecolors="none", edgecolors=to_rgba(color, 0.55),
                                    hatch=hatch, linewidths=0, label=text, zorder=1)
            if hasattr(region, "set_hatch_linewidth"):  # matplotlib >= 3.10
                region.set_hatch_linewidth(0.7)
            ax.add_collection(region, autolim=True)
            # the legend's box is smaller than one hatch spacing: draw its pattern twice as dense
            handles.append(Patch(facecolor="none", edgecolor=color, hatch=2 * hatch, lw=1.6, label=text))
            if show_theorem and sm.theorem_label:
                th = np.array([pt.theorem if pt.theorem is not None else np.nan for pt in curve.points])
                ax.plot(h, th, color=color, lw=1.0, ls="--")
            gone = h[[not pt.stable_a for pt in curve.points]]
            if gone.size:
                above.append((k, color, gone))
            k += 1
    # legend entries that are artists of the axes (empty lines), so that a later ax.legend()
    # of the caller's lists them too
    if show_theorem and any(sm.theorem_label for sm in maps):
        handles += ax.plot([], [], color="0.3", ls="--", lw=1.0, label=f"{maps[0].theorem_label} (printed)")
    # zoom to the boundaries drawn, but keep a_max as the top edge when a curve leaves through it
    drawn = [v for line in ax.get_lines() for v in np.asarray(line.get_ydata(), float) if np.isfinite(v)]
    top = min(a_top, 1.3 * max(drawn)) if drawn and max(drawn) > 0 and not above else a_top
    for n, (_, color, gone) in enumerate(above):  # side by side where curves leave at one headway
        shift = ScaledTranslation((n - (len(above) - 1) / 2) * 7 / 72, 0, ax.figure.dpi_scale_trans)
        ax.plot(gone, np.full(gone.size, top), ls="none", marker="^", ms=7, color=color, clip_on=False,
                zorder=4, transform=ax.transData + shift, scalex=False, scaley=False)
    if above:
        handles += ax.plot([], [], ls="none", marker="^", ms=7, color="0.3", label=f"boundary above a = {top:g} 1/s")
    ax.set_xlabel("equilibrium headway $h$ (m)")
    ax.set_ylabel("sensitivity $a$ (1/s)")
    ax.set_ylim(0, top)
    ax.autoscale_view(scaley=False)
    # beside the axes: inside, it would hide the hatching and the markers on the top edge
    ax.legend(handles=handles, title=legend_title, fontsize=8, title_fontsize=8, frameon=False,
              loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, handlelength=2.4,
              handleheight=1.4)
    sm = maps[0]
    ax.set_title(title or f"{sm.model.label}\n{sm.domain}; stable above the solid line (hatched); "
                 f"delays {sm.method.label}", fontsize=9)
    return ax


def _bands(h: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    """Polygons between ``lo`` and ``hi`` over each run of headways where both are defined."""
    ok = np.isfinite(lo) & np.isfinite(hi)
    out = []
    edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(int), [0]))))
    for start, stop in zip(edges[::2], edges[1::2]):
        s = slice(start, stop)
        out.append(np.column_stack([np.concatenate([h[s], h[s][::-1]]),
                                    np.concatenate([lo[s], hi[s][::-1]])]))
    return out


def plot_stability_map(sm: StabilityMap, ax=None, title: str | None = None, show_theorem: bool = True, *,
                       colors: Sequence[str] | None = None, hatches: Sequence[str] | None = None):
    """Plot one :class:`~stability.maps.StabilityMap` (one curve per delay); see
    :func:`plot_stability_maps`.

    Examples
    --------
    >>> from stability import Arrangement, PlatoonModel, stability_map
    >>> sm = stability_map(PlatoonModel("none"), Arrangement.uniform(3), headways=[15.0, 22.0, 29.0])
    >>> ax = plot_stability_map(sm)
    >>> ax.get_xlabel()
    'equilibrium headway $h$ (m)'
    """
    return plot_stability_maps([sm], ax=ax, title=title, show_theorem=show_theorem, colors=colors,
                               hatches=hatches)


def plot_peak_gain(result: PeakGain, ax=None, title: str | None = None):
    """Bode magnitude ``20 log10 |G(i w)|`` of a :class:`~stability.string_stability.PeakGain`,
    with the 0 dB line and the peak.

    Returns the matplotlib ``Axes``.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from stability import peak_gain
    >>> ax = plot_peak_gain(peak_gain("ovm", "1", 22.0, 0.6))
    >>> ax.get_xscale(), ax.get_ylabel()
    ('log', '|G(iω)|, dB')
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogx(result.omega, 20 * np.log10(np.maximum(result.gain, 1e-300)), lw=1.5,
                label=f"head-to-tail, {result.method}")
    ax.axhline(0.0, color="0.4", lw=0.8, ls="--")
    if result.frequency > 0:
        ax.plot([result.frequency], [20 * np.log10(result.peak)], "o", color="C3",
                label=f"peak {result.peak:.4g} at {result.frequency:.3g} rad/s")
    ax.set_xlabel("ω, rad/s")
    ax.set_ylabel("|G(iω)|, dB")
    verdict = "string stable" if result.string_stable else "string unstable"
    ax.set_title(title if title is not None else f"{result.label}: {verdict}", fontsize=9)
    ax.legend(fontsize=8)
    return ax
