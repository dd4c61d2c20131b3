"""Rational transfer functions of the open string and the peak-gain (L2) string-stability test.

:func:`leader_transfer` and :func:`head_to_tail_transfer` are python-control transfer
functions (rational delay treatments); :func:`peak_gain` searches ``sup_w |G(i w)|`` and
returns a :class:`PeakGain` (plot it with :func:`stability.plot.plot_peak_gain`). The search is
described in :mod:`stability.string_stability`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize_scalar

from ..arrangement import Arrangement
from ..delays import DelayMethod
from ..platoon import PlatoonModel
from ._open_string import DEFAULT_PADE, OpenString, _same_law_as_ring
from ._validators import as_arrangement, check_index

if TYPE_CHECKING:  # python-control is imported lazily: importing it costs about a second
    import control

__all__ = ["leader_transfer", "head_to_tail_transfer", "PeakGain", "peak_gain"]


# -- rational transfer functions ---------------------------------------------------------------
def leader_transfer(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
                    vehicle: int = 0, *,
                    method: DelayMethod | str = DEFAULT_PADE) -> control.TransferFunction:
    """One vehicle's leader-to-follower transfer function ``X_i(s) / X_target(s)``.

    Input: the deviation of the position (equally: speed, acceleration) of the vehicle that
    vehicle ``vehicle`` of the cell follows (its law's single term); output: its own. The same
    law it has on the ring; for a unidirectional law only (``ovm``, ``none``, ``front``, and the
    followers and one-way leaders of ``twoway``).

    Parameters
    ----------
    model, arrangement, h, a
        As for :class:`OpenString`.
    vehicle : int
        Index in the cell, rear (0) to front.
    method : DelayMethod or str
        Delay treatment: ``"pade:K"`` (``K >= 1``), ``"taylor"``, or ``"exact"`` for an
        undelayed law (exact delays are not rational: see :func:`leader_response`).

    Returns
    -------
    control.TransferFunction
        SISO, denominator monic.

    Raises
    ------
    ValueError
        For a bad argument or a two-way leader.

    Examples
    --------
    The OVM follower ``a V' / (s^2 + a s + a V')``; at ``h = 22``, ``V' = pi/3``:

    >>> G = leader_transfer("ovm", "1", 22.0, 0.6)
    >>> [round(float(c), 6) for c in G.den[0][0]], [round(float(c), 6) for c in G.num[0][0]]
    ([1.0, 0.6, 0.628319], [0.628319])
    """
    arr = as_arrangement(arrangement)
    string = OpenString(model, arr, h, a, cells=1)
    i = check_index(vehicle, arr.size, "vehicle")
    _same_law_as_ring(string, i)
    return string.vehicle_transfer(i, method)


def head_to_tail_transfer(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
                          cells: int = 1, *, output: int = 0,
                          method: DelayMethod | str = DEFAULT_PADE) -> control.TransferFunction:
    """Head-to-tail transfer function ``X_out(s) / X_in(s)`` of an open string of ``cells`` cells.

    Input: the deviation of the position (equally: speed, acceleration) of the vehicle the
    string's front vehicle follows; output: string vehicle ``output`` (default 0, the rearmost).
    Well defined for two-way coupling (:mod:`stability.string_stability`).

    Parameters
    ----------
    model, arrangement, h, a, cells
        As for :class:`OpenString`.
    output : int
        String index of the output vehicle, rear (0) to front (``K n - 1``).
    method : DelayMethod or str
        ``"pade:K"``, ``"taylor"``, or ``"exact"`` without delays.

    Examples
    --------
    A unidirectional string is the product of its vehicles' transfers:

    >>> import numpy as np
    >>> G3 = head_to_tail_transfer("ovm", "1", 22.0, 0.6, cells=3)
    >>> G1 = leader_transfer("ovm", "1", 22.0, 0.6)
    >>> bool(np.isclose(G3(0.7j), G1(0.7j) ** 3, rtol=1e-12))
    True
    """
    return OpenString(model, arrangement, h, a, cells).transfer(output, method)


# -- the peak-gain test ------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PeakGain:
    """Result of :func:`peak_gain`: ``sup_w |G(i w)|`` of a head-to-tail transfer.

    Attributes
    ----------
    peak : float
        ``sup_{w >= 0} |G(i w)|`` (at least ``|G(0)| = 1``).
    frequency : float
        Where it is attained, rad/s; ``0.0`` when the supremum is ``|G(0)|`` (the gain only
        decreases away from ``w = 0``).
    string_stable : bool
        ``peak <= 1`` (within ``rtol``), no low-frequency growth (``curvature <= 0``, or
        ``== 0`` and ``quartic <= 0``) and an asymptotically stable string.
    method : str
        Delay treatment of ``G`` (``"exact"``, ``"pade:K"``, ``"taylor"``).
    static_gain : float
        ``|G(0)|``.
    curvature, quartic : float
        ``c_2``, ``c_4`` of ``|G(i w)|^2 / |G(0)|^2 = 1 + c_2 w^2 + c_4 w^4 + ...``, s^2, s^4.
    growth_rate : float
        Largest real part of the string's characteristic roots (input held still), 1/s.
    internally_stable : bool
        ``growth_rate < 0``: otherwise the L2 gain is infinite whatever ``peak`` says.
    omega, gain : ndarray
        The sampled frequencies (rad/s, increasing) and ``|G(i w)|`` there (for plots).
    label : str
        Model, cell, ``K``, ``h`` and ``a``.
    cells, output, input_gaps : int
        The string (:class:`OpenString`).
    """

    peak: float
    frequency: float
    string_stable: bool
    method: str
    static_gain: float
    curvature: float
    quartic: float
    growth_rate: float
    internally_stable: bool
    omega: np.ndarray = field(repr=False)
    gain: np.ndarray = field(repr=False)
    label: str
    cells: int
    output: int
    input_gaps: int


def peak_gain(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
              cells: int = 1, *, output: int = 0, method: DelayMethod | str = "exact",
              points_per_decade: int = 100, rtol: float = 1e-9) -> PeakGain:
    """The peak-gain (head-to-tail, L2) string-stability test ``sup_w |G(i w)| <= 1``.

    ``G`` is :func:`head_to_tail_response`. The search (:mod:`stability.string_stability`): the
    low-frequency expansion of ``|G|^2``, a logarithmic grid from ``1e-5`` to ``1e3`` times the
    laws' natural frequency seeded with the string's pole frequencies, then Brent's bounded
    method around each local maximum of the grid.

    Parameters
    ----------
    model, arrangement, h, a, cells, output
        As for :func:`head_to_tail_transfer`.
    method : DelayMethod or str
        Delay treatment, default exact.
    points_per_decade : int
        Grid density (``>= 1``).
    rtol : float
        Tolerance of ``peak <= 1`` and of ``curvature == 0`` (relative), ``>= 0``.

    Returns
    -------
    PeakGain

    Examples
    --------
    The OVM is string stable exactly when ``a >= 2 V'(h)`` (``2 V'(22) = 2.094``):

    >>> peak_gain("ovm", "1", 22.0, 2.2).string_stable
    True

    Below it the peak is ``V' / sqrt(a V' - a^2/4)`` at ``w^2 = a V' - a^2/2``:

    >>> r = peak_gain("ovm", "1", 22.0, 0.6)
    >>> r.string_stable, round(r.peak, 6), round(r.frequency, 6)
    (False, 1.427279, 0.669566)
    """
    if isinstance(points_per_decade, bool) or not isinstance(points_per_decade, (int, np.integer)) \
            or points_per_decade < 1:
        raise ValueError(f"points_per_decade must be an integer >= 1, got {points_per_decade!r}")
    if not (np.isfinite(rtol) and rtol >= 0):
        raise ValueError(f"rtol must be a finite number >= 0, got {rtol!r}")
    string = OpenString(model, arrangement, h, a, cells)
    out = check_index(output, string.size, "output vehicle")
    method = DelayMethod.parse(method)
    g0, c2, c4 = string.gain_expansion(out, method)
    poles = string.poles(method)
    growth = float(poles[0].real) if poles.size else -np.inf

    def gain(w: ArrayLike) -> np.ndarray:
        g: np.ndarray = np.abs(string.response(w, out, method))
        return g

    scale = string.frequency_scale()
    grid = np.logspace(np.log10(scale) - 5, np.log10(scale) + 3, 8 * points_per_decade + 1)
    seeds = [abs(float(p.imag)) for p in poles[:40]]
    if c2 > 0 and c4 < 0:
        seeds.append(math.sqrt(-c2 / (2 * c4)))  # where 1 + c2 w^2 + c4 w^4 peaks
    seeds = [w for w in seeds if grid[0] < w < grid[-1]]
    omega = np.unique(np.concatenate([grid, seeds]))
    g = gain(omega)
    best_w, best_g = 0.0, g0
    interior = np.flatnonzero((g[1:-1] >= g[:-2]) & (g[1:-1] >= g[2:])) + 1
    candidates = sorted(interior.tolist() + [0, len(g) - 1], key=lambda k: -g[k])[:8]
    extra_w, extra_g = [], []
    for k in candidates:
        # bracket of the grid maximum; below the grid, go two decades further down
        lo = np.log(omega[k - 1]) if k > 0 else np.log(omega[0]) - 2 * np.log(10)
        hi = np.log(omega[min(k + 1, len(omega) - 1)])
        res = minimize_scalar(lambda t: -float(gain(np.exp(t))), bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-10})
        if -res.fun > g[k]:
            w, val = float(np.exp(res.x)), -float(res.fun)
        else:
            w, val = float(omega[k]), float(g[k])
        extra_w.append(w)
        extra_g.append(val)
        if val > best_g:
            best_w, best_g = w, val
    if best_g <= g0 * (1 + 8 * np.finfo(float).eps):  # rounding above |G(0)| is not a peak
        best_w, best_g = 0.0, g0
    # c2 and c4 are compared with the laws' own time scale
    tol2, tol4 = rtol / scale**2, rtol / scale**4
    low_growth = c2 > tol2 or (abs(c2) <= tol2 and c4 > tol4)
    internally = growth < 0
    stable = bool(internally and best_g <= 1 + rtol and not low_growth)
    order = np.argsort(np.concatenate([omega, extra_w]))
    return PeakGain(
        peak=float(best_g), frequency=best_w, string_stable=stable, method=method.label,
        static_gain=g0, curvature=c2, quartic=c4, growth_rate=growth, internally_stable=internally,
        omega=np.concatenate([omega, extra_w])[order], gain=np.concatenate([g, extra_g])[order],
        label=string.label, cells=string.cells, output=out, input_gaps=string.input_gaps)
