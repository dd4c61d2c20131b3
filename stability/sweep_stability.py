"""Stability sweeps: the exact engine at every point of a parameter grid.

At each point (arrangement or platoon size ``N``, connection, ``p``, delays, headway ``h``,
optionally ``a`` and a finite ring's ``ring_vehicles``) the task runs

* :func:`stability.maps.stability_map` with that one headway: the exact stable intervals of
  ``a`` in ``(0, a_max]`` (D-subdivision), hence ``stable`` at the point's ``a``: ``a`` lies
  inside a stable interval; and, when ``a`` is not an axis, the intervals themselves
  (``stable_lo``, ``stable_hi`` along the dimension ``interval``), ``critical_a`` (lower end of
  the interval reaching ``a_max``), the closed-form criteria and the roots unstable at ``a_max``;
* :func:`stability.roots.rightmost_root` at ``(h, a)`` over the ring's modes (a finite ring's
  discrete Fourier modes, else :func:`stability.maps.continuum_modes`): ``growth_rate``, the
  largest real part of any characteristic root except the translation root, with its frequency
  and mode angle.

Both are exactly what direct calls return (each point is computed on its own, so no result
depends on which other points share its chunk). ``stable`` and the sign of ``growth_rate`` agree
except within rounding of a boundary, and, on the continuum, where the instability sits between
the sampled mode angles (``stable`` includes the exact limit ``theta -> 0+``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Iterable

import numpy as np

from .arrangement import Arrangement, parse_arrangement
from .base import CarFollowingModel, ovm
from .delays import DelayMethod
from .linear import LinearRing
from .maps import StabilityPoint, continuum_modes, stability_map
from .platoon import CONNECTIONS, PlatoonModel
from .roots import rightmost_root, ring_modes
from .symbols import p as p_sym
from .symbols import tau_b, tau_f
from .sweep import Grid, Parameter, SweepRun, SweepTask, Variable, run_sweep

__all__ = ["StabilityTask", "stability_sweep", "MODEL_PARAMETERS", "unused_model_options",
           "check_model_effects", "explicit_parameters"]


def _p(*args, **kw) -> Parameter:
    return Parameter(*args, **kw)


#: Parameters of the platoon model, shared with the simulation sweep.
MODEL_PARAMETERS: dict[str, Parameter] = {
    p.name: p for p in [
        _p("N", int, 4, "1", "platoon size (identical CAV platoons)", minimum=1),
        _p("arrangement", str, None, None, "cell of platoons, front to back (1 = HDV)",
           none="uniform platoons of N"),
        _p("connection", str, "twoway", None, "inter-platoon connection", choices=CONNECTIONS),
        _p("p", float, 0.3, "1", "smoothing factor of the two-way connection", minimum=0),
        _p("delay", float, 0.0, "s", "forward communication delay t_df", minimum=0),
        _p("delay_bwd", float, None, "s", "backward communication delay t_db", minimum=0,
           none="same as delay"),
        _p("delay_target", str, "headway", None, "what a delay applies to", sweepable=False,
           choices=("headway", "remote")),
        _p("reaction_delay", float, 0.0, "s", "reaction time of every vehicle", minimum=0),
    ]
}

_PARAMETERS: dict[str, Parameter] = {
    **MODEL_PARAMETERS,
    "h": _p("h", float, 22.0, "m", "equilibrium headway", minimum=0, exclusive=True),
    "a": _p("a", float, None, "1/s", "sensitivity", minimum=0, exclusive=True,
            none="not given (intervals only)"),
    "ring_vehicles": _p("ring_vehicles", int, None, "1", "vehicles on a finite ring", minimum=1,
                        none="continuum (infinitely long road)"),
    "a_max": _p("a_max", float, 5.0, "1/s", "upper end of the sensitivity range", sweepable=False,
                minimum=0, exclusive=True),
    "method": _p("method", str, "exact", None, "delay treatment (exact, pade:K, taylor)"),
    "theta_points": _p("theta_points", int, 64, "1", "continuum: mode angles in (0, pi]",
                       sweepable=False, minimum=2),
}


def unused_model_options(model: PlatoonModel, arrangement: Arrangement,
                         delay_noise: bool = False) -> dict[str, str]:
    """The model's options that have no effect on this ring, each with the reason.

    Keys among ``"p"``, ``"delay"``, ``"delay_bwd"``, ``"delay_noise"``, ``"delay_target"``:
    ``p`` acts only on two-way leaders with a CAV platoon behind them, the communication
    delays and their noise only on communication links (a forward link needs a CAV platoon
    ahead; ``delay`` also sets the backward delay unless ``delay_bwd`` is given), and the delay
    target only where a link has a delay (``delay_noise``: the delays are random). The
    commands and the sweeps refuse an option given explicitly that has no effect (a sweep: at
    no point of its grid).

    Examples
    --------
    >>> sorted(unused_model_options(PlatoonModel("none"), Arrangement.uniform(4)))
    ['delay', 'delay_bwd', 'delay_noise', 'delay_target', 'p']
    >>> sorted(unused_model_options(PlatoonModel("front", delay=0.5), Arrangement.uniform(4)))
    ['delay_bwd', 'p']
    """
    terms = [t for law in model.laws(arrangement) for t in law.terms]
    fwd = any(t.delay == tau_f for t in terms)
    bwd = any(t.delay == tau_b for t in terms)
    uses_p = any(t.weight.has(p_sym) for t in terms)
    conn = model.connection
    out: dict[str, str] = {}
    why = (f"the {conn!r} model has no communication between platoons" if conn in ("ovm", "none")
           else f"arrangement {arrangement.label!r} has no connected platoons to communicate")
    if not uses_p:
        out["p"] = ("only the two-way connection uses p" if conn != "twoway" else
                    f"no platoon of arrangement {arrangement.label!r} has a connected platoon behind it")
    if not (fwd or (bwd and model.delay_bwd is None)):
        out["delay"] = why
    if not bwd:
        out["delay_bwd"] = (why if not fwd else
                            "only the two-way connection has backward links" if conn != "twoway" else
                            f"no platoon of arrangement {arrangement.label!r} has a connected platoon behind it")
    if not (fwd or bwd):
        out["delay_noise"] = why
    delayed = (fwd and model.tau_f > 0) or (bwd and model.tau_b > 0) or \
        ((fwd or bwd) and delay_noise)
    if not delayed:
        out["delay_target"] = "no communication link has a delay"
    return out


def explicit_parameters(grid: Grid, given: set[str]) -> set[str]:
    """The parameters of ``given`` that are axes of ``grid`` or fixed at a value other than
    their default (:data:`MODEL_PARAMETERS` and the task's own parameters alike)."""
    fixed = grid.fixed_dict
    out = set()
    for name in given:
        p = _PARAMETERS.get(name)
        if name in grid.names or p is None or fixed.get(name, p.default) != p.default:
            out.add(name)
    return out


def check_model_effects(grid: Grid, given: set[str], noise_kinds: Iterable[str] = ("none",)) -> None:
    """Refuse a model option given explicitly that has no effect at any point of a sweep.

    Parameters
    ----------
    grid : Grid
        The prepared grid (every model parameter present, as an axis or fixed).
    given : set of str
        The parameters the caller gave (before defaults were filled in). One counts only as an
        axis or with a value other than its default, so that preparing a prepared grid (which
        holds every default) again is harmless.
    noise_kinds : iterable of str
        The delay-noise kinds of the sweep (``"none"``: constant delays).

    Raises
    ------
    ValueError
        ``"p: no effect at any point of the sweep (only the two-way connection uses p)"`` and
        the like (see :func:`unused_model_options`).
    """
    from itertools import islice, product

    given = explicit_parameters(grid, given)
    names = [n for n in ("p", "delay", "delay_bwd", "delay_target") if n in given]
    kinds = set(noise_kinds)
    if "delay_noise" in given and kinds != {"none"}:
        names.append("delay_noise")
    if not names:
        return
    cells = _check_model_values(grid)
    combos = product(_values(grid, "connection"), cells, _values(grid, "delay"),
                     _values(grid, "delay_bwd"), sorted(kinds))
    reasons: dict[str, str] = {}
    effective: set[str] = set()
    for conn, cell, delay, delay_bwd, kind in islice(combos, 4096):
        model = PlatoonModel(conn, delay=delay, delay_bwd=delay_bwd)
        unused = unused_model_options(model, cell, kind != "none")
        for n in names:
            if n in unused:
                reasons.setdefault(n, unused[n])
            else:
                effective.add(n)
    for n in names:
        if n not in effective and n in reasons:
            raise ValueError(f"{n}: no effect at any point of the sweep ({reasons[n]})")


def _arrangement_defaults(task: SweepTask, given: set[str]) -> dict[str, Any]:
    """Defaults without the unused one of ``N`` / ``arrangement``."""
    if "N" in given and "arrangement" in given:
        raise ValueError("give either N or arrangement, not both")
    out = SweepTask.defaults(task, given)
    out.pop("arrangement" if "arrangement" not in given else "N", None)
    return out


def _values(grid: Grid, name: str) -> list:
    for ax in grid.axes:
        if ax.name == name:
            return list(ax.values)
    return [grid.fixed_dict.get(name)]


def _cell(pt: dict[str, Any], cache: dict) -> Arrangement:
    spec = pt.get("arrangement")
    key = ("arr", spec, pt.get("N"))
    if key not in cache:
        cache[key] = parse_arrangement(spec) if spec is not None else Arrangement.uniform(pt["N"])
    return cache[key]


def _model_key(pt: dict[str, Any]) -> tuple:
    return ("model", pt["connection"], pt["p"], pt["delay"], pt["delay_bwd"], pt["delay_target"],
            pt["reaction_delay"])


def _model(pt: dict[str, Any], base: CarFollowingModel, cache: dict) -> PlatoonModel:
    """One model object per distinct parameter set (the engine and the simulator cache by it)."""
    key = _model_key(pt)
    if key not in cache:
        cache[key] = PlatoonModel(pt["connection"], base=base, p=pt["p"], delay=pt["delay"],
                                  delay_bwd=pt["delay_bwd"], delay_target=pt["delay_target"],
                                  reaction_delay=pt["reaction_delay"])
    return cache[key]


def _check_model_values(grid: Grid) -> list[Arrangement]:
    """Parse every arrangement; returns them."""
    cells = []
    for spec in _values(grid, "arrangement"):
        if spec is not None:
            cells.append(parse_arrangement(spec))
    for n in _values(grid, "N"):
        if n is not None:
            cells.append(Arrangement.uniform(n))
    return cells


def _normalize_arrangements(grid: Grid) -> Grid:
    """Arrangement specs in their canonical spelling (``"[6,1,1]"`` -> ``"6,1,1"``)."""
    from .sweep import Axis

    axes = tuple(Axis(ax.name, tuple(parse_arrangement(v).label for v in ax.values))
                 if ax.name == "arrangement" else ax for ax in grid.axes)
    fixed = tuple((k, parse_arrangement(v).label if k == "arrangement" and v is not None else v)
                  for k, v in grid.fixed)
    return Grid(axes, fixed)


@dataclass(eq=False)
class StabilityTask(SweepTask):
    """The stability engine at each point of a grid.

    Parameters
    ----------
    base : CarFollowingModel, optional
        The base car-following law of every vehicle (default: the OVM with the paper's cosine
        OVF); fixed for a sweep and recorded in its key and attributes.
    growth_rate : bool
        Also compute the rightmost root at the point's ``a`` (the costly part with delays).

    Sweep parameters (:class:`~stability.sweep.Grid` names): ``N`` or ``arrangement``,
    ``connection``, ``p``, ``delay``, ``delay_bwd`` (default: equal to ``delay``),
    ``reaction_delay``, ``h``, ``a`` (optional), ``ring_vehicles`` (default: the continuum),
    ``method``; fixed only: ``delay_target``, ``a_max``, ``theta_points``.

    Examples
    --------
    >>> task = StabilityTask()
    >>> g = task.prepare(Grid.of(connection="none", N=[2, 3], h=22.0))
    >>> [v.name for v in task.variables(g)][:3]
    ['V_prime', 'critical_a', 'n_intervals']
    """

    base: CarFollowingModel | None = None
    growth_rate: bool = True
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    kind: ClassVar[str] = "stability"
    parameters: ClassVar[dict[str, Parameter]] = _PARAMETERS
    chunk_cap: ClassVar[int] = 4
    unit: ClassVar[str] = "points"

    def __post_init__(self) -> None:
        if self.base is None:
            self.base = ovm()

    # -- grid -----------------------------------------------------------------------------------
    def defaults(self, given: set[str]) -> dict[str, Any]:
        return _arrangement_defaults(self, given)

    def check(self, grid: Grid) -> None:
        cells = _check_model_values(grid)
        for spec in _values(grid, "method"):
            DelayMethod.parse(spec)
        a_max = grid.fixed_dict["a_max"]
        for a in _values(grid, "a"):
            if a is not None and a > a_max:
                raise ValueError(f"a {a:g}: expected 0 < a <= a_max = {a_max:g} 1/s")
        for M in _values(grid, "ring_vehicles"):
            for cell in cells:
                if M is not None and M % cell.size:
                    raise ValueError(f"ring_vehicles {M}: expected a multiple of the cell size "
                                     f"{cell.size} of arrangement {cell.label!r}")
        if self.base.ovf is not None:
            lo, hi = self.base.ovf.sensitive_range
            for h in _values(grid, "h"):
                if not math.isfinite(h):  # (coerce refuses these; a direct call may not)
                    raise ValueError(f"h {h!r}: expected a finite number")
                if not self.base.slope(h) > 1e-9:
                    raise ValueError(f"h {h:g}: expected {lo:g} < h < {hi:g} m (V'(h) = 0 there: the "
                                     "OVF is flat, the equilibrium degenerate)")

    def prepare(self, grid: Grid) -> Grid:
        """The grid validated and completed; also refuses model options without effect
        (:func:`check_model_effects`)."""
        given = grid.given()
        out = super().prepare(_normalize_arrangements(grid) if "arrangement" in given else grid)
        check_model_effects(out, given)
        return out

    def identity(self) -> dict[str, Any]:
        b = self.base
        return {"base": b.name, "law": repr(b.law), "growth_rate": self.growth_rate}

    def attrs(self, grid: Grid) -> dict[str, Any]:
        b = self.base
        out = {"base_model": b.name, "base_law": str(b.law)}
        names = {v.name for v in self.variables(grid)}
        if "stable" in names:
            out["stable_definition"] = "a lies in an exact stable interval of (0, a_max] (stability_map)"
        if "growth_rate" in names:
            out["growth_rate_definition"] = ("largest real part of the rightmost root over the ring's "
                                             "modes (translation root excluded; rightmost_root)")
        return out

    def variables(self, grid: Grid) -> list[Variable]:
        a_axis = "a" in grid.names
        has_a = a_axis or grid.fixed_dict.get("a") is not None
        out = [Variable("V_prime", "f8", "1/s", "slope V'(h) of the optimal velocity function")]
        if not a_axis:
            out += [
                Variable("critical_a", "f8", "1/s",
                         "lower end of the stable interval reaching a_max (NaN: none)"),
                Variable("n_intervals", "i8", "1", "number of stable intervals of a in (0, a_max]"),
                Variable("stable_lo", "f8", "1/s", "lower end of a stable interval of a", "interval"),
                Variable("stable_hi", "f8", "1/s", "upper end of a stable interval of a (a_max: "
                         "stable up to a_max)", "interval"),
                Variable("unstable_roots_at_a_max", "i8", "1",
                         "characteristic roots in the right half-plane at a_max"),
                Variable("theorem", "f8", "1/s", "the paper's printed criterion (NaN: none)"),
                Variable("longwave", "f8", "1/s", "derived long-wave criterion (NaN: none)"),
            ]
        if has_a:
            out.append(Variable("stable", "bool", None, "asymptotically stable at this a"))
            if self.growth_rate:
                out += [
                    Variable("growth_rate", "f8", "1/s", "real part of the rightmost characteristic root"),
                    Variable("frequency", "f8", "rad/s", "imaginary part of the rightmost root"),
                    Variable("theta", "f8", "rad", "mode angle (per cell) of the rightmost root"),
                ]
        return out

    # -- evaluation -----------------------------------------------------------------------------
    def _point(self, pt: dict[str, Any]) -> tuple[PlatoonModel, Arrangement, StabilityPoint]:
        if len(self._cache) > 4096:  # bounded: a worker may see many chunks
            self._cache.clear()
        model, cell = _model(pt, self.base, self._cache), _cell(pt, self._cache)
        key = ("map", _model_key(pt), cell, pt["h"], pt["ring_vehicles"], pt["a_max"], pt["method"],
               pt["theta_points"])
        if key not in self._cache:  # a point differing only in a reuses the intervals
            sm = stability_map(model, cell, delays=[pt["delay"]], delay_bwd=pt["delay_bwd"],
                               headways=[pt["h"]], ring_vehicles=pt["ring_vehicles"],
                               a_max=pt["a_max"], method=pt["method"], theta_points=pt["theta_points"])
            self._cache[key] = sm.curves[0].points[0]
        return model, cell, self._cache[key]

    def _ring(self, pt: dict[str, Any], model: PlatoonModel, cell: Arrangement) -> LinearRing:
        key = ("ring", _model_key(pt), cell)
        if key not in self._cache:
            self._cache[key] = LinearRing(model, cell)
        return self._cache[key]

    def evaluate(self, grid: Grid, indices: Iterable[int]) -> dict[str, np.ndarray]:
        names = [v.name for v in self.variables(grid)]
        rows: dict[str, list] = {n: [] for n in names}
        for pt in grid.points(indices):
            model, cell, sp = self._point(pt)
            a_max = pt["a_max"]
            rows["V_prime"].append(sp.slope)
            if "critical_a" in rows:
                crit = sp.critical_a
                rows["critical_a"].append(np.nan if crit is None else crit)
                rows["n_intervals"].append(len(sp.stable_a))
                rows["stable_lo"].append([lo for lo, _ in sp.stable_a])
                rows["stable_hi"].append([a_max if hi is None else hi for _, hi in sp.stable_a])
                rows["unstable_roots_at_a_max"].append(sp.unstable_at_a_max)
                rows["theorem"].append(np.nan if sp.theorem is None else sp.theorem)
                rows["longwave"].append(np.nan if sp.longwave is None else sp.longwave)
            a = pt.get("a")
            if "stable" in rows:
                rows["stable"].append(any(lo < a < (a_max if hi is None else hi) or
                                          (hi is None and a == a_max) for lo, hi in sp.stable_a))
            if "growth_rate" in rows:
                M = pt["ring_vehicles"]
                modes = continuum_modes(pt["theta_points"]) if M is None else ring_modes(M // cell.size)
                rr = rightmost_root(self._ring(pt, model, cell), pt["h"], a, modes, pt["method"])
                rows["growth_rate"].append(rr.growth_rate)
                rows["frequency"].append(rr.root.imag)
                rows["theta"].append(rr.theta)
        out: dict[str, np.ndarray] = {}
        for v in self.variables(grid):
            if v.extra:
                width = max([1] + [len(r) for r in rows[v.name]])
                arr = np.full((len(rows[v.name]), width), np.nan)
                for k, r in enumerate(rows[v.name]):
                    arr[k, : len(r)] = r
                out[v.name] = arr
            else:
                out[v.name] = np.asarray(rows[v.name], dtype=v.dtype)
        return out


def stability_sweep(out=None, *, base: CarFollowingModel | None = None, growth_rate: bool = True,
                    chunk: int | None = None, workers: int | None = None, scheduler=None,
                    progress=None, on_chunk=None, fresh: bool = False, **params: Any) -> SweepRun:
    """Run a stability sweep: ``params`` are the grid (lists are axes, scalars fixed values).

    See :class:`StabilityTask` for the parameters and :func:`stability.sweep.run_sweep` for the
    other arguments.

    Examples
    --------
    >>> run = stability_sweep(connection="twoway", N=4, delay=[0.0, 0.35], h=22.0, a=0.6,
    ...                       ring_vehicles=40, workers=1)
    >>> ds = run.dataset
    >>> ds["stable"].dims, bool(ds["stable"].all()), bool((ds["growth_rate"] < 0).all())
    (('delay',), True, True)
    >>> float(ds["critical_a"].sel(delay=0.0)) < 0.6
    True
    """
    task = StabilityTask(base=base, growth_rate=growth_rate)
    return run_sweep(task, Grid.of(**params), out, chunk=chunk, workers=workers, scheduler=scheduler,
                     progress=progress, on_chunk=on_chunk, fresh=fresh)
