"""Stability maps: stable intervals of ``a`` against the equilibrium headway, for one or more delays.

:func:`stability_map` is what the ``stabmap`` command runs. For a finite ring of ``M`` vehicles
the modes are the ring's discrete Fourier modes; for the continuum (an infinitely long road)
``theta`` runs over a grid of ``(0, pi]`` refined towards 0, and the long-wave limit
``theta -> 0+`` is imposed exactly through the derived criterion ``lambda_2 > 0``.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .arrangement import Arrangement
from .command import version
from .criteria import (
    LongWaveCriterion,
    has_symbolic_longwave,
    longwave_coefficients,
    positive_intervals,
    printed_criterion,
    wilson_ward_critical,
)
from .delays import DelayMethod
from .intervals import StableIntervals
from .linear import LinearRing
from .neutral import NeutralSolver, StableSet
from .options import default
from .platoon import PlatoonModel
from .roots import ring_modes
from .vehicles import VehicleRing

if TYPE_CHECKING:  # xarray is imported where it is used: ``import stability`` stays light
    import xarray

    from .base import CarFollowingModel
    from .hopf import HopfBoundary

__all__ = ["StabilityPoint", "NeutralCurve", "StabilityMap", "stability_map", "continuum_modes",
           "default_headways", "check_headways", "ring_cells"]


@dataclass(frozen=True)
class StabilityPoint:
    """Stability at one headway: the exact stable intervals and the closed-form criteria.

    ``slope`` is ``V'(h)`` (``None`` for a law without an OVF); ``theorem`` the paper's printed
    critical ``a``, ``longwave`` the derived one, ``wilson_ward`` that of the Wilson & Ward
    test for strings of identical undelayed vehicles (HDV-only cells, continuum).
    ``certified`` says whether independent root counts confirmed ``stable_a``
    (``certified`` of :class:`~stability.neutral.StableSet`; for the continuum, on the grid of mode angles).
    ``stable_a`` is a :class:`~stability.intervals.StableIntervals` (a plain list of ``(lo, hi)``
    pairs is accepted and converted, with the range's top unknown).
    ``boundaries``: with ``stability_map(..., hopf=True)``, the Hopf bifurcation at every end of
    ``stable_a`` inside ``(0, a_max)`` (:class:`~stability.hopf.HopfBoundary`), else ``None``.
    """

    h: float
    slope: float | None
    stable_a: StableIntervals
    theorem: float | None
    longwave: float | None
    unstable_at_a_max: int = 0
    wilson_ward: float | None = None
    certified: bool = True
    boundaries: tuple[HopfBoundary, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.stable_a, StableIntervals):
            object.__setattr__(self, "stable_a", StableIntervals(self.stable_a))

    @property
    def critical_a(self) -> float | None:
        """Lower end of the stable interval reaching ``a_max``, if any
        (:attr:`StableIntervals.critical_a <stability.intervals.StableIntervals.critical_a>`)."""
        return self.stable_a.critical_a

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the JSON output of ``stabmap``; ``"boundaries"`` only when computed)."""
        out: dict[str, Any] = {"h": self.h, "V_prime": self.slope,
                               "stable_a": self.stable_a.to_json(),
                               "theorem": self.theorem, "longwave": self.longwave,
                               "unstable_roots_at_a_max": self.unstable_at_a_max,
                               "wilson_ward": self.wilson_ward, "certified": self.certified}
        if self.boundaries is not None:
            out["boundaries"] = [b.to_dict() for b in self.boundaries]
        return out


@dataclass(frozen=True)
class NeutralCurve:
    """All points of one delay setting."""

    delay: float
    delay_bwd: float
    points: list[StabilityPoint]

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the JSON output of ``stabmap``)."""
        return {"delay": self.delay, "delay_bwd": self.delay_bwd,
                "points": [pt.to_dict() for pt in self.points]}


@dataclass(frozen=True)
class StabilityMap:
    """The result of :func:`stability_map`; plot it with :func:`stability.plot.plot_stability_map`."""

    model: PlatoonModel
    arrangement: Arrangement
    ring_vehicles: int | None
    a_max: float
    method: DelayMethod
    curves: list[NeutralCurve]
    theorem_label: str | None = None
    notes: list[str] = field(default_factory=list)
    #: What ``stable_a`` is an interval of (:data:`stability.vehicles.SCANS`).
    scan: str = "a"
    #: The vehicles' own laws and parameters, for a heterogeneous ring.
    vehicles: VehicleRing | None = None

    @property
    def certified(self) -> bool:
        """Whether every point's stable set was certified by independent root counts."""
        return all(pt.certified for c in self.curves for pt in c.points)

    @property
    def domain(self) -> str:
        """``"continuum"`` or the ring's size, for reports."""
        return "continuum" if self.ring_vehicles is None else f"ring of {self.ring_vehicles} vehicles"

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the JSON output of ``stabmap``)."""
        m = self.model
        return {
            "model": m.connection,
            "version": version(),
            "scan": self.scan,
            "certified": self.certified,
            "base": m.base.name,
            "arrangement": self.arrangement.label,
            "p": m.p if m.connection == "twoway" else None,
            "delay_target": m.delay_target,
            "reaction_delay": m.reaction_delay,
            "delay_method": self.method.label,
            "ring_vehicles": self.ring_vehicles,
            "continuum": self.ring_vehicles is None,
            "a_max": self.a_max,
            "theorem_label": self.theorem_label,
            "notes": self.notes,
            "curves": [c.to_dict() for c in self.curves],
            **({} if self.vehicles is None else {"vehicles": {
                "hdv": self.vehicles.hdv.describe(), "cav": self.vehicles.cav.describe(),
                "seed": int(self.vehicles.seed), "count": self.vehicles.size}}),
        }

    def to_json(self, **kw: Any) -> str:
        """The :meth:`to_dict` data as JSON."""
        return json.dumps(self.to_dict(), **kw)

    def to_xarray(self) -> xarray.Dataset:
        """The map as an :class:`xarray.Dataset` over ``(delay, h)``.

        Variables (``nan`` where a value is ``None``): ``critical_a`` (lower end of the stable
        interval reaching ``a_max``), ``lowest_boundary`` (the smallest ``a`` where stability
        changes), ``n_intervals``, ``stable_lo`` / ``stable_hi`` along ``interval`` (padded with
        ``nan``; an open upper end is ``a_max``), ``certified``, ``unstable_roots_at_a_max``,
        the closed-form columns ``theorem``, ``longwave`` and ``wilson_ward``, and ``V_prime``
        over ``h``. Coordinate ``delay_bwd`` runs along ``delay``. ``attrs`` are the scalar
        entries of :meth:`to_dict` (``None`` as ``"none"``, booleans as ``"true"`` /
        ``"false"``, the notes joined by newlines), netCDF-ready.

        Examples
        --------
        >>> from stability import PlatoonModel, Arrangement
        >>> sm = stability_map(PlatoonModel("none"), Arrangement.uniform(3), delays=[0.0],
        ...                    headways=[18.0, 22.0])
        >>> ds = sm.to_xarray()
        >>> ds["critical_a"].dims, round(float(ds["critical_a"].sel(delay=0.0, h=22.0)), 6)
        (('delay', 'h'), 1.256637)
        >>> ds.attrs["arrangement"], ds["stable_hi"].attrs["units"]
        ('3', '1/s')
        """
        import xarray as xr

        hs = [pt.h for pt in self.curves[0].points] if self.curves else []
        if any([pt.h for pt in c.points] != hs for c in self.curves):
            raise ValueError("the curves of the map are over different headways")
        D, H = len(self.curves), len(hs)
        width = max((len(pt.stable_a) for c in self.curves for pt in c.points), default=0)
        num: Callable[[float | None], float] = lambda x: np.nan if x is None else float(x)
        f = {k: np.full((D, H), np.nan) for k in ("critical_a", "lowest_boundary", "theorem", "longwave",
                                                   "wilson_ward")}
        lo, hi = np.full((D, H, width), np.nan), np.full((D, H, width), np.nan)
        n_iv, unstable = np.zeros((D, H), dtype=np.int64), np.zeros((D, H), dtype=np.int64)
        certified = np.zeros((D, H), dtype=bool)
        for d, c in enumerate(self.curves):
            for k, pt in enumerate(c.points):
                f["critical_a"][d, k] = num(pt.critical_a)
                ends = pt.stable_a.boundaries
                f["lowest_boundary"][d, k] = ends[0] if ends else np.nan
                f["theorem"][d, k], f["longwave"][d, k] = num(pt.theorem), num(pt.longwave)
                f["wilson_ward"][d, k] = num(pt.wilson_ward)
                arr = StableIntervals(pt.stable_a, self.a_max).to_array()
                lo[d, k, :len(arr)], hi[d, k, :len(arr)] = arr[:, 0], arr[:, 1]
                n_iv[d, k], unstable[d, k] = len(arr), pt.unstable_at_a_max
                certified[d, k] = pt.certified
        slope = np.array([num(pt.slope) for pt in self.curves[0].points]) if self.curves else np.zeros(0)
        dh, per = ("delay", "h"), ("delay", "h", "interval")
        inv = "1/s"
        data = {
            "critical_a": (dh, f["critical_a"], {"long_name": "lowest a from which every a up to a_max "
                                                               "is stable", "units": inv}),
            "lowest_boundary": (dh, f["lowest_boundary"], {"long_name": "smallest a where stability "
                                                                         "changes", "units": inv}),
            "n_intervals": (dh, n_iv, {"long_name": "number of stable intervals of a in (0, a_max]"}),
            "stable_lo": (per, lo, {"long_name": "lower end of a stable interval", "units": inv}),
            "stable_hi": (per, hi, {"long_name": "upper end of a stable interval (a_max: up to a_max)",
                                    "units": inv}),
            "certified": (dh, certified, {"long_name": "stable set confirmed by independent root counts"}),
            "unstable_roots_at_a_max": (dh, unstable, {"long_name": "roots in the right half-plane at "
                                                                    "a_max"}),
            "theorem": (dh, f["theorem"], {"long_name": "critical a of the printed theorem",
                                           "units": inv}),
            "longwave": (dh, f["longwave"], {"long_name": "critical a of the derived long-wave "
                                                          "criterion", "units": inv}),
            "wilson_ward": (dh, f["wilson_ward"], {"long_name": "critical a of the Wilson & Ward test",
                                                   "units": inv}),
            "V_prime": (("h",), slope, {"long_name": "slope of the optimal velocity function",
                                        "units": inv}),
        }
        coords = {
            "delay": ("delay", np.array([c.delay for c in self.curves], dtype=float),
                      {"long_name": "forward communication delay", "units": "s"}),
            "delay_bwd": ("delay", np.array([c.delay_bwd for c in self.curves], dtype=float),
                          {"long_name": "backward communication delay", "units": "s"}),
            "h": ("h", np.array(hs, dtype=float), {"long_name": "equilibrium headway", "units": "m"}),
            "interval": ("interval", np.arange(width), {"long_name": "interval number"}),
        }
        attrs: dict[str, Any] = {}
        for key, val in self.to_dict().items():
            if key == "curves":
                continue
            if key == "notes":
                val = "\n".join(val)
            attrs[key] = "none" if val is None else ("true" if val else "false") if isinstance(val, bool) else val
        return xr.Dataset(data, coords, attrs)


def check_headways(base: CarFollowingModel, h: ArrayLike) -> None:
    """Refuse headways without a usable steady state: not finite, or where the optimal velocity
    function is flat (``V'(h) = 0``: no restoring force, a degenerate equilibrium).

    Raises
    ------
    ValueError
        Naming the first bad headway and the admissible range.
    """
    h = np.asarray(h, dtype=float)
    if h.ndim != 1 or h.size == 0 or not np.all(np.isfinite(h)):
        bad = h.ravel()[~np.isfinite(h.ravel())]
        raise ValueError(f"headways must be finite numbers in m, got {bad[0] if bad.size else h.tolist()}")
    if base.ovf is not None:
        slopes = base.slope(h)
        bad = np.flatnonzero(~(slopes > 1e-9))  # V' = 0 up to rounding at h_s and h_f
        if bad.size:
            lo, hi = base.ovf.sensitive_range
            raise ValueError(f"headway h={h[bad[0]]:g} m has V'(h) = 0: the OVF is flat there, so the "
                             f"equilibrium is degenerate (no restoring force); expected {lo:g} < h < {hi:g}")


def ring_cells(ring_vehicles: int, arrangement: Arrangement) -> int:
    """The cells of a finite ring of ``ring_vehicles`` vehicles.

    Raises
    ------
    ValueError
        In one line: not a positive integer, or not a multiple of the cell size.

    Examples
    --------
    >>> from stability import Arrangement
    >>> ring_cells(120, Arrangement.uniform(4))
    30
    """
    if isinstance(ring_vehicles, bool) or int(ring_vehicles) != ring_vehicles or ring_vehicles < 1:
        raise ValueError(f"ring vehicles M must be a positive integer, got {ring_vehicles!r}")
    if ring_vehicles % arrangement.size:
        raise ValueError(f"ring vehicles M={ring_vehicles} is not a multiple of the cell size "
                         f"{arrangement.size} (arrangement {arrangement.label})")
    return int(ring_vehicles) // arrangement.size


def default_headways(model: PlatoonModel, points: int = 61) -> np.ndarray:
    """``points`` headways spread across the open interval
    :attr:`~stability.base.CarFollowingModel.default_headway_range` (for the OVM ``(h_s, h_f)``)."""
    lo, hi = model.base.default_headway_range
    return np.linspace(lo, hi, points + 2)[1:-1]


def continuum_modes(points: int = 64) -> np.ndarray:
    """Mode angles for the continuum: 0, and ``pi (k/K)^2`` for ``k = 1..K`` (dense near 0)."""
    k = np.arange(1, points + 1)
    return np.concatenate(([0.0], np.pi * (k / points) ** 2))


def _longwave_set(ring: LinearRing, h: float, a_max: float, method: DelayMethod) -> list[tuple[float, float]]:
    """Intervals of ``(0, a_max]`` where ``lambda_2 > 0``, from the numeric expansion
    (cells too large for the symbolic route)."""
    return positive_intervals(lambda x: longwave_coefficients(ring, h, x, method)[1], a_max, 200)


#: The defaults of the parameter schema (every command shows the same ones).
_A_MAX, _METHOD, _THETA_POINTS = default("a_max"), default("delay_method"), default("theta_points")


def stability_map(
    model: PlatoonModel,
    arrangement: Arrangement,
    delays: Sequence[float] | None = None,
    delay_bwd: float | None = None,
    headways: ArrayLike | None = None,
    ring_vehicles: int | None = None,
    a_max: float = _A_MAX,
    method: DelayMethod | str = _METHOD,
    theta_points: int = _THETA_POINTS,
    progress: Callable[[str], None] | None = None,
    vehicles: VehicleRing | None = None,
    scan: str = "a",
    hopf: bool = False,
) -> StabilityMap:
    """Exact stable intervals of ``a`` across headways, one curve per delay.

    Parameters
    ----------
    model : PlatoonModel
        With ``delays``, its ``delay`` and ``delay_bwd`` are replaced by each entry of ``delays``
        (and by ``delay_bwd`` if given, else the same value); without, it is mapped as it is.
    arrangement : Arrangement
        The repeating cell.
    delays : sequence of float, optional
        Forward communication delays, s (one curve each); default: the model's own delays
        (one curve).
    delay_bwd : float, optional
        Backward delay for every curve of ``delays``; default equal to the forward delay.
    headways : sequence of float, optional
        Equilibrium headways, m; default :func:`default_headways`.
    ring_vehicles : int, optional
        ``M`` for a finite ring (a multiple of the cell size); ``None`` for the continuum.
    a_max : float
        Upper end of the sensitivity range, 1/s.
    method : DelayMethod or str
        ``"exact"`` (default), ``"pade:K"``, ``"taylor"``.
    theta_points : int
        Continuum only: number of mode angles in ``(0, pi]``.
    progress : callable, optional
        Receives one line of text per finished curve.
    vehicles : VehicleRing, optional
        The vehicles' own laws and parameters (:mod:`stability.vehicles`) for ``arrangement``.
        With values drawn per vehicle the ring is taken whole (``ring_vehicles`` needed): one
        cell of ``M`` vehicles, each drawn on its own.
    scan : {"a", "cav.a", "hdv.a"}
        With ``vehicles``: what ``stable_a`` is an interval of (:meth:`.VehicleRing.sensitivities`):
        the mean sensitivity of the ring with every vehicle's ``a`` in proportion, that of the
        CAVs with the HDVs at their own ``a``, or the converse.
    hopf : bool
        Also the Hopf bifurcation of the nonlinear ring at every end of the stable intervals
        (:func:`stability.hopf.hopf_boundaries`: first Lyapunov coefficient, sub- or
        supercritical), as ``StabilityPoint.boundaries``. Exact delays and rings of one law only.

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement
    >>> sm = stability_map(PlatoonModel("none"), Arrangement.uniform(3), headways=[22.0])
    >>> pt = sm.curves[0].points[0]
    >>> round(pt.critical_a, 6), round(pt.theorem, 6)       # Theorem 1 holds for N = 3
    (1.256637, 1.256637)
    """
    method = DelayMethod.parse(method)
    if not (np.isfinite(a_max) and a_max > 0):
        raise ValueError(f"a_max must be > 0, got {a_max}")
    if vehicles is not None and vehicles.arrangement != arrangement:
        raise ValueError(f"the vehicles are for the arrangement {vehicles.arrangement.label}, not {arrangement.label}")
    if vehicles is None and scan != "a":
        raise ValueError(f"--scan {scan} needs CAV and HDV classes (--hdv-param, --cav-param, --ring)")
    if vehicles is not None and (vehicles.random or vehicles.rows is not None):
        if ring_vehicles is None:
            raise ValueError("a ring whose vehicles are drawn or given one by one needs a finite ring "
                             "(--ring-vehicles M)")
        vehicles = vehicles.repeated(ring_cells(ring_vehicles, arrangement))
        arrangement = vehicles.arrangement
    # own delays count as heterogeneous here (LinearRing folds equal ones into the model)
    heterogeneous = vehicles is not None and (not vehicles.is_uniform(scan) or vehicles.own_delays)
    if ring_vehicles is not None:
        modes = ring_modes(ring_cells(ring_vehicles, arrangement))
    else:
        modes = continuum_modes(theta_points)
    if vehicles is not None and not heterogeneous:  # one law and one a: the homogeneous ring
        model = dataclasses.replace(model, base=vehicles.laws[0])
        vehicles = None
    h = default_headways(model) if headways is None else np.asarray(headways, dtype=float)
    if not heterogeneous:
        check_headways(model.base, h)
    slopes = model.base.slope(h)
    has_slope = model.base.ovf is not None and not heterogeneous
    # Wilson & Ward's test is for strings of identical undelayed vehicles: HDV-only cells
    hdv_string = (ring_vehicles is None and not model.reaction_delay and not heterogeneous
                  and (model.connection == "ovm" or not any(pl.cav for pl in arrangement.platoons)))
    printed = None
    curves = []
    notes: list[str] = []
    if delays is None:  # the model as it is (a given delay_bwd replaces its own)
        variants = [model if delay_bwd is None else dataclasses.replace(model, delay_bwd=delay_bwd)]
    else:
        variants = [dataclasses.replace(model, delay=float(d), delay_bwd=delay_bwd) for d in delays]
    for m in variants:
        ring = LinearRing(m, arrangement, vehicles, scan)
        solver = NeutralSolver(ring, modes, a_max, method)
        sets: list[StableSet] = solver.solve(h)
        hopf_ring = _hopf_analysis(hopf, m, arrangement, heterogeneous, method, notes)
        printed = None if heterogeneous else printed_criterion(m, arrangement)
        lw = _longwave(m, arrangement, ring, method)
        points = []
        for k, st in enumerate(sets):
            intervals = st.intervals
            if ring_vehicles is None:  # between grid angles a boundary may reach further
                intervals = _refine_envelope(solver, st, modes, a_max)
            limit = None
            if ring_vehicles is None and ring.common_point:  # the limit theta -> 0+, exactly
                limit = StableIntervals(lw.stable_set(float(slopes[k]), a_max) if lw is not None
                                        else _longwave_set(ring, float(h[k]), a_max, method), a_max)
                intervals = intervals.intersect(limit)
            th = None
            if printed is not None:
                val = float(printed(slopes[k]))
                th = val if np.isfinite(val) else None
            lw_crit = None
            if lw is not None:
                roots = [r for r in lw.critical_values(float(slopes[k])) if r <= a_max]
                lw_crit = max(roots) if roots else None
            if lw_crit is None and limit is not None:  # e.g. stable for every a
                lw_crit = limit.critical_a
            ww = wilson_ward_critical(m.base, float(h[k]), a_max) if hdv_string else None
            ends = None
            if hopf_ring is not None:
                from .hopf import hopf_boundaries

                cells = None if ring_vehicles is None else ring_vehicles // arrangement.size
                ends = tuple(hopf_boundaries(hopf_ring, st, intervals, solver.modes, cells, a_max))
            points.append(StabilityPoint(float(h[k]), float(slopes[k]) if has_slope else None,
                                         intervals, th, lw_crit, st.unstable_at_a_max, ww, st.certified,
                                         ends))
        curves.append(NeutralCurve(m.tau_f, m.tau_b, points))
        uncertified = [pt.h for pt in points if not pt.certified]
        if uncertified:
            notes.append(f"delay {m.tau_f:g} s: the stable set at {len(uncertified)} of {len(points)} "
                         f"headways (first h = {uncertified[0]:g} m) could not be certified by root "
                         f"counts: treat it as unreliable (certified: false)")
        notes.extend(_disagreements(printed.label if printed else None, "printed", m, points, a_max,
                                    lambda pt: pt.theorem))
        notes.extend(_disagreements("derived long-wave criterion", "derived", m, points, a_max,
                                    lambda pt: pt.longwave) if ring_vehicles is None else [])
        notes.extend(_disagreements("Wilson & Ward 2011 test" if hdv_string else None, "generic long-wave",
                                    m, points, a_max, lambda pt: pt.wilson_ward))
        if progress is not None:
            progress(f"delay {m.tau_f:g} s: {len(points)} headways done")
    return StabilityMap(model, arrangement, ring_vehicles, float(a_max), method, curves,
                        printed.label if printed else None, notes, scan, vehicles)


def _hopf_analysis(hopf: bool, model: PlatoonModel, arrangement: Arrangement, heterogeneous: bool,
                   method: DelayMethod, notes: list[str]) -> Any:
    """The :class:`~stability.hopf.HopfAnalysis` of a map's curve, or ``None`` (with a note
    when it was asked for but does not apply)."""
    if not hopf:
        return None
    if heterogeneous or not method.is_exact:
        why = "heterogeneous rings" if heterogeneous else f"delay treatment {method.label} (exact only)"
        note = f"Hopf criticality is not computed for {why}"
        if note not in notes:
            notes.append(note)
        return None
    from .hopf import HopfAnalysis

    try:  # the law's derivatives are derived symbolically here: a law SymPy cannot take loses
        return HopfAnalysis(model, arrangement)  # only its Hopf entries, never the map
    except Exception as exc:  # noqa: BLE001 (any failure of the optional part)
        notes.append(f"Hopf criticality is not computed: {exc}")
        return None


def _disagreements(label: str | None, kind: str, model: PlatoonModel, points: list[StabilityPoint], a_max: float,
                   value: Callable[[StabilityPoint], float | None]) -> list[str]:
    """Notes where a closed-form criterion and the exact lower boundary differ (rel. > 1e-6)."""
    if label is None:
        return []
    diffs = []
    for pt in points:
        exact, closed = pt.critical_a, value(pt)
        if exact is None and closed is None:
            continue
        if exact is None or closed is None or abs(exact - closed) > 1e-6 * max(abs(exact), 1e-12):
            diffs.append((pt.h, exact, closed))
    if not diffs:
        return []
    h, exact, closed = max(diffs, key=lambda d: abs((d[1] or a_max) - (d[2] or a_max)))
    fmt: Callable[[float | None], str] = lambda x: f"{x:.4g}" if x is not None else f"none in (0, {a_max:g}]"
    return [f"delay {model.tau_f:g} s: the {label} ({kind}) differs from the exact boundary at "
            f"{len(diffs)} of {len(points)} headways; largest at h = {h:g} m: exact {fmt(exact)}, "
            f"{kind} {fmt(closed)}"]


def _refine_envelope(solver: NeutralSolver, st: StableSet, modes: np.ndarray, a_max: float) -> StableIntervals:
    """Continuum: move each boundary to the extreme of its crossing branch between grid angles.

    A lower end (roots leave the right half-plane as ``a`` grows) is the largest crossing ``a``
    over the neighbouring angles; an upper end the smallest.
    """
    out = []
    for lo, hi in st.intervals.to_array():
        lo, hi = float(lo), float(hi)
        for end, sense in ((lo, +1), (hi, -1)):
            if end <= 0 or end >= a_max:
                continue
            c = min(st.crossings, key=lambda c: abs(c.a - end))
            if abs(c.a - end) > 1e-9 * (1 + end) or c.theta == 0:
                continue
            k = int(np.argmin(np.abs(modes - c.theta)))
            bracket = (modes[max(k - 1, 1)], modes[min(k + 1, len(modes) - 1)])
            if bracket[1] <= bracket[0]:
                continue
            new = float(solver.envelope(st.h, c, bracket, sense))
            lo, hi = (new, hi) if sense > 0 else (lo, new)
        if hi > lo:
            out.append((lo, hi))
    return StableIntervals(out, a_max)


def _longwave(model: PlatoonModel, arrangement: Arrangement, ring: LinearRing,
              method: DelayMethod) -> LongWaveCriterion | None:
    """The symbolic long-wave criterion where it is affordable (common point, small cell)."""
    # the symbolic expansion of mixed two-way or front cells can take minutes (simplification)
    mixed_connected = not arrangement.is_uniform and model.connection in ("front", "twoway")
    if (not ring.common_point or arrangement.size > 12 or mixed_connected
            or not has_symbolic_longwave(model.base)):
        return None  # the numeric expansion serves
    return LongWaveCriterion(model, arrangement, method if method.kind == "taylor" else "exact")
