"""Penetration-rate studies: how the share and the placement of connected platoons decide stability.

A ring of ``M`` vehicles carries a share ``s`` of CAVs, grouped into platoons whose sizes are
fixed or drawn from a distribution over sizes; the rest are human-driven vehicles (HDVs). For
each share, ``K`` random placements of those platoons among the HDVs (seeded) are analysed
exactly, each as one whole-ring arrangement (:class:`~stability.linear.LinearRing` with the
O(M) chain determinant for long rings):

* **stable or not at** ``(h, a)``: the number of characteristic roots in the right half-plane
  by the argument principle (:meth:`.NeutralSolver.unstable_roots`); a ring whose count did not
  resolve is counted as *unresolved*, never as stable or unstable;
* **the critical** ``a`` (optional, the costly part: one D-subdivision per ring,
  :meth:`.NeutralSolver.solve`): the lower end of the stable interval of the scanned parameter
  that reaches ``a_max``; ``inf`` where no interval reaches it;
* **the growth rate** at ``(h, a)`` (optional): the rightmost characteristic root, from the
  roots of a Pade [2/2] matrix polynomial refined by Newton's method on the exact
  characteristic function (:func:`stability.roots.rightmost_root`).

Per share the study reports the stable fraction (with a Wilson confidence interval), the
minimum, median and maximum of the critical ``a`` and of the growth rate, and the best and
worst placements found (lowest and highest critical ``a``), each as an arrangement string that
``stabmap --arrangement`` reads. The points (connection x share x sample) run through the sweep
machinery (:mod:`stability.sweeps.runner`): in worker processes or on Dask, stored as they finish and
resumable when written to NetCDF.

:func:`optimize_placement` searches the placement of a given set of platoons that minimises the
critical ``a``: every distinct placement up to rotation for small rings, a seeded local search
with restarts beyond.

Examples
--------
>>> from stability import PlatoonModel
>>> study = penetration_study(PlatoonModel("twoway"), vehicles=20, shares=[0.0, 0.4], sizes="4",
...                           samples=3, h=22.0, a=1.2, seed=1, workers=1)
>>> [(r.share, r.samples, r.stable_fraction) for r in study.shares]
[(0.0, 3, 0.0), (0.4, 3, 0.3333333333333333)]
>>> sorted(study.shares[1].best.arrangement.split(",")).count("4")   # two platoons of four
2
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, cast

import numpy as np

from .arrangement import Arrangement, Platoon, parse_arrangement
from .delays import DelayMethod
from .linear import LinearRing
from .model_parameters import MODEL_PARAMETERS, build_model
from .platoon import PlatoonModel
from .sweeps import Grid, Parameter, SweepTask, Variable, run_sweep
from .vehicles import SCANS, VehicleClass, VehicleRing

__all__ = ["parse_sizes", "sample_arrangement", "canonical_rotation", "wilson_interval",
           "RingVerdict", "analyse_ring", "Placement", "ShareResult", "PenetrationResult",
           "PenetrationTask", "penetration_study", "OptimizeResult", "optimize_placement",
           "plot_penetration"]

_SIZES = re.compile(r"^\s*(\d+)\s*(?::\s*([0-9.eE+-]+))?\s*$")


def parse_sizes(spec: str | int | Mapping[int, float]) -> dict[int, float]:
    """Platoon sizes as a distribution ``{size: probability}``.

    ``"4"`` (or ``4``) is a fixed size; ``"2,4,6"`` draws each platoon's size uniformly among
    the sizes listed; ``"2:0.5,4:0.3,6:0.2"`` with the weights given (normalised).

    Raises
    ------
    ValueError
        Naming the token and the expected forms.

    Examples
    --------
    >>> parse_sizes("4"), parse_sizes("2,4")
    ({4: 1.0}, {2: 0.5, 4: 0.5})
    >>> parse_sizes("2:1,6:3")
    {2: 0.25, 6: 0.75}
    >>> parse_sizes("2:-1")
    Traceback (most recent call last):
    ...
    ValueError: platoon sizes '2:-1': token '2:-1' needs SIZE >= 1 and a weight > 0 (e.g. 4, 2,4,6 or 2:0.5,4:0.5)
    """
    if isinstance(spec, Mapping):
        items = [(int(k), float(v)) for k, v in spec.items()]
        text = ",".join(f"{k}:{v:g}" for k, v in items)
    else:
        text = str(spec)
        items = []
        if not text.strip():
            raise ValueError("platoon sizes '': expected e.g. 4, 2,4,6 or 2:0.5,4:0.5")
        for tok in text.split(","):
            m = _SIZES.match(tok)
            try:
                weight = float(m.group(2)) if m and m.group(2) is not None else 1.0
            except ValueError:
                m = None
            if not m:
                raise ValueError(f"platoon sizes {text!r}: token {tok.strip()!r} is not SIZE or SIZE:WEIGHT "
                                 "(e.g. 4, 2,4,6 or 2:0.5,4:0.5)")
            items.append((int(m.group(1)), weight))
    out: dict[int, float] = {}
    for size, w in items:
        if size < 1 or not (math.isfinite(w) and w > 0):
            tok = f"{size}:{w:g}" if not isinstance(spec, str) else next(
                t.strip() for t in text.split(",") if _SIZES.match(t) and int(_SIZES.match(t).group(1)) == size)  # type: ignore[union-attr]
            raise ValueError(f"platoon sizes {text!r}: token {tok!r} needs SIZE >= 1 and a weight > 0 "
                             "(e.g. 4, 2,4,6 or 2:0.5,4:0.5)")
        if size in out:
            raise ValueError(f"platoon sizes {text!r}: size {size} appears twice")
        out[size] = w
    total = sum(out.values())
    return {k: v / total for k, v in out.items()}


def _seed_of(seed: int, share: float, sample: int) -> np.random.SeedSequence:
    """The random stream of one ring: its share (to 1e-9) and sample number, under ``seed``
    (independent of which other shares or samples a study has)."""
    return np.random.SeedSequence([int(seed), int(round(share * 1e9)), int(sample)])


def _cav_count(vehicles: int, share: float) -> int:
    return int(math.floor(share * vehicles + 0.5))


def _platoons(rng: np.random.Generator, cavs: int, sizes: Mapping[int, float]) -> list[Platoon]:
    """Platoons with ``cavs`` vehicles in all: sizes drawn in turn, the last one cut to fit
    (a platoon of one is a single connected CAV)."""
    keys = np.array(sorted(sizes))
    probs = np.array([sizes[k] for k in keys])
    out: list[Platoon] = []
    left = cavs
    while left > 0:
        s = int(keys[0]) if keys.size == 1 else int(rng.choice(keys, p=probs))
        s = min(s, left)
        out.append(Platoon(s, cav=True))
        left -= s
    return out


def sample_arrangement(vehicles: int, share: float, sizes: str | Mapping[int, float], seed: int = 0,
                       sample: int = 0) -> Arrangement:
    """One random ring: ``round(share * vehicles)`` CAVs in platoons, placed at random among HDVs.

    The platoons' sizes are drawn from ``sizes`` (:func:`parse_sizes`) until they hold every
    CAV, the last cut to fit; then the platoons and the HDVs are put in a uniformly random
    order around the ring (every order of the multiset equally likely). Reproducible: the
    stream depends on ``seed``, ``share`` and ``sample`` only.

    Examples
    --------
    >>> arr = sample_arrangement(20, 0.4, "4", seed=3)
    >>> arr.size, sorted(p.size for p in arr.platoons if p.cav)
    (20, [4, 4])
    >>> sample_arrangement(20, 0.4, "4", seed=3) == arr
    True
    """
    sizes = parse_sizes(sizes) if not isinstance(sizes, dict) else sizes
    if not (isinstance(vehicles, int) and vehicles >= 1):
        raise ValueError(f"vehicles {vehicles!r}: expected an integer >= 1")
    if not (0.0 <= share <= 1.0):
        raise ValueError(f"share {share!r}: expected a CAV share in [0, 1]")
    rng = np.random.default_rng(_seed_of(seed, share, sample))
    cavs = _cav_count(vehicles, share)
    tokens = _platoons(rng, cavs, sizes) + [Platoon(1, cav=False)] * (vehicles - cavs)
    order = rng.permutation(len(tokens))
    return Arrangement(tuple(tokens[i] for i in order))


def canonical_rotation(arrangement: Arrangement) -> Arrangement:
    """The lexicographically smallest rotation of a whole-ring arrangement (one representative
    of the placements that differ only by where the ring is cut).

    Examples
    --------
    >>> canonical_rotation(parse_arrangement("1,4,1,1")).label
    '1x3,4'
    """
    pl = arrangement.platoons
    key = [(p.size, p.cav) for p in pl]
    best = min(range(len(pl)), key=lambda i: key[i:] + key[:i])
    return Arrangement(pl[best:] + pl[:best])


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (SciPy's ``binomtest``); ``nan`` without trials.

    Examples
    --------
    >>> lo, hi = wilson_interval(0, 10)
    >>> lo, round(hi, 4)
    (0.0, 0.2775)
    """
    if trials <= 0:
        return (math.nan, math.nan)
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(trials)).proportion_ci(confidence, method="wilson")
    return (float(ci.low), float(ci.high))


# -- one ring ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RingVerdict:
    """What :func:`analyse_ring` finds for one ring.

    Attributes
    ----------
    arrangement : str
        The ring, front to back (``stabmap --arrangement`` reads it).
    unstable_roots : int or None
        Roots in the right half-plane at ``(h, a)`` (argument principle); ``None``: unresolved.
    critical_a : float
        Lower end of the stable interval reaching ``a_max`` (``inf``: none); ``nan`` if not computed.
    certified : bool
        Whether the stable set behind ``critical_a`` was certified (``False`` if not computed).
    stable_by_intervals : bool or None
        Whether ``a`` lies in a stable interval (from the same D-subdivision; ``None`` if not
        computed): an independent check of the count.
    growth_rate : float
        Rightmost root's real part at ``(h, a)`` (``nan`` if not computed).
    """

    arrangement: str
    unstable_roots: int | None
    critical_a: float = math.nan
    certified: bool = False
    stable_by_intervals: bool | None = None
    growth_rate: float = math.nan

    @property
    def stable(self) -> bool | None:
        """Stable at ``(h, a)`` (``None``: the count did not resolve)."""
        return None if self.unstable_roots is None else self.unstable_roots == 0


def _linear_ring(model: PlatoonModel, arrangement: Arrangement, hdv: VehicleClass | None,
                 cav: VehicleClass | None, scan: str, seed: int) -> LinearRing:
    if hdv is None and cav is None:
        if scan != "a":
            raise ValueError(f"scan {scan!r} needs class parameters (hdv or cav); without them every vehicle "
                             "has the same a: use scan 'a'")
        return LinearRing(model, arrangement)
    vehicles = VehicleRing(arrangement, hdv or VehicleClass(), cav or VehicleClass(), seed=seed)
    return LinearRing(model, arrangement, vehicles=vehicles, scan=scan)


def analyse_ring(model: PlatoonModel, arrangement: Arrangement | str, h: float, a: float, *,
                 hdv: VehicleClass | None = None, cav: VehicleClass | None = None, scan: str = "a",
                 seed: int = 0, a_max: float = 5.0, method: DelayMethod | str = "exact",
                 critical_a: bool = True, growth: bool = True) -> RingVerdict:
    """Stability of one whole ring at ``(h, a)``, its critical ``a`` and growth rate.

    Parameters
    ----------
    model : PlatoonModel
    arrangement : Arrangement or str
        The whole ring, front to back.
    h, a : float
        Mean equilibrium headway (m) and the value of the scanned parameter (1/s).
    hdv, cav : VehicleClass, optional
        Class parameters (a heterogeneous ring, :class:`~stability.vehicles.VehicleRing`; values
        drawn with ``seed``).
    scan : {"a", "cav.a", "hdv.a"}
    a_max : float
    method : DelayMethod or str
    critical_a, growth : bool
        Compute the critical ``a`` (one D-subdivision) and the growth rate.

    Examples
    --------
    >>> from stability import PlatoonModel
    >>> v = analyse_ring(PlatoonModel("none"), "4,1x16", 22.0, 1.5)
    >>> v.stable, round(v.critical_a, 4), bool(v.growth_rate < 0)
    (False, 1.6161, False)
    """
    from .neutral import NeutralSolver
    from .roots import rightmost_root, ring_modes

    arr = parse_arrangement(arrangement) if isinstance(arrangement, str) else arrangement
    ring = _linear_ring(model, arr, hdv, cav, scan, seed)
    solver = NeutralSolver(ring, ring_modes(1), a_max, method)
    count = solver.unstable_roots(h, a)
    crit, cert, inside = math.nan, False, None
    if critical_a:
        st = solver.solve([h])[0]
        crit = math.inf if st.critical_a is None else float(st.critical_a)
        cert = bool(st.certified)
        inside = bool(st.intervals.contains(a))
    g = rightmost_root(ring, h, a, ring_modes(1), method).growth_rate if growth else math.nan
    return RingVerdict(arr.label, count, crit, cert, inside, g)


# -- the sweep task ------------------------------------------------------------------------------

def _class_spec(klass: VehicleClass | None) -> dict[str, Any] | None:
    if klass is None:
        return None
    return {"base": klass.base, "values": {k: str(v) for k, v in sorted(klass.values.items())},
            "base_params": list(klass.base_params), "ovf": None if klass.ovf is None else list(klass.ovf)}


_PARAMETERS: dict[str, Parameter] = {
    **{k: v for k, v in MODEL_PARAMETERS.items() if k not in ("N", "arrangement")},
    "share": Parameter("share", float, None, "1", "share of CAVs among the ring's vehicles", minimum=0.0),
    "sample": Parameter("sample", int, 0, "1", "random placement number", minimum=0),
    "arrangement": Parameter("arrangement", str, None, None, "a given whole-ring arrangement (front to back)",
                             none="random placements"),
    "vehicles": Parameter("vehicles", int, 120, "1", "vehicles on the ring", sweepable=False, minimum=1),
    "sizes": Parameter("sizes", str, "4", None, "platoon sizes (SIZE, SIZE,SIZE or SIZE:WEIGHT,...)",
                       sweepable=False),
    "h": Parameter("h", float, 22.0, "m", "mean equilibrium headway", sweepable=False, minimum=0.0, exclusive=True),
    "a": Parameter("a", float, 0.6, "1/s", "value of the scanned sensitivity", sweepable=False, minimum=0.0,
                   exclusive=True),
    "a_max": Parameter("a_max", float, 5.0, "1/s", "upper end of the sensitivity range", sweepable=False,
                       minimum=0.0, exclusive=True),
    "method": Parameter("method", str, "exact", None, "delay treatment", sweepable=False),
    "scan": Parameter("scan", str, "a", None, "the scanned sensitivity", sweepable=False, choices=SCANS),
    "seed": Parameter("seed", int, 0, "1", "seed of the placements and draws", sweepable=False, minimum=0),
}


@dataclass(eq=False)
class PenetrationTask(SweepTask):
    """One random ring (or a given arrangement) per point: stable or not, critical ``a``, growth rate.

    Parameters
    ----------
    hdv, cav : VehicleClass, optional
        Class parameters of a heterogeneous ring (recorded in the sweep's key).
    critical_a, growth : bool
        Compute the critical ``a`` and the growth rate of every ring (the costly parts).

    Sweep parameters: ``connection``, ``share`` and ``sample`` (axes), or ``arrangement`` (a
    given ring); fixed: ``vehicles``, ``sizes``, ``p``, ``delay``, ``delay_bwd``,
    ``delay_target``, ``reaction_delay``, ``h``, ``a``, ``a_max``, ``method``, ``scan``, ``seed``.

    Examples
    --------
    >>> t = PenetrationTask(growth=False)
    >>> g = t.prepare(Grid.of(connection="none", share=[0.2], sample=range(2), vehicles=10))
    >>> t.evaluate(g, [0, 1])["unstable_roots"].tolist()
    [6, 6]
    """

    hdv: VehicleClass | None = None
    cav: VehicleClass | None = None
    critical_a: bool = True
    growth: bool = True
    _cache: dict[Any, Any] = field(default_factory=dict, init=False, repr=False)

    kind: ClassVar[str] = "penetration"
    parameters: ClassVar[Mapping[str, Parameter]] = _PARAMETERS
    chunk_cap: ClassVar[int] = 16
    unit: ClassVar[str] = "rings"

    def check(self, grid: Grid) -> None:
        fixed = grid.fixed_dict
        M = fixed["vehicles"]
        parse_sizes(fixed["sizes"])
        DelayMethod.parse(fixed["method"])
        if not fixed["a"] <= fixed["a_max"]:
            raise ValueError(f"a {fixed['a']:g}: expected 0 < a <= a_max = {fixed['a_max']:g} 1/s")
        for conn in grid.values_of("connection"):
            if conn == "ovm":
                raise ValueError("connection 'ovm': every vehicle is an HDV there, no share of CAVs; "
                                 "expected none, front or twoway")
        scan = fixed["scan"]
        if scan != "a" and self.hdv is None and self.cav is None:
            raise ValueError(f"scan {scan!r} needs class parameters (--hdv-param/--cav-param or a class base "
                             "law); without them every vehicle has the same a: use --scan a")
        for spec in grid.values_of("arrangement"):
            if spec is not None and parse_arrangement(spec).size != M:
                raise ValueError(f"arrangement {spec!r} has {parse_arrangement(spec).size} vehicles, expected {M}")
        for s in grid.values_of("share"):
            if s is None:
                continue
            if not 0.0 <= s <= 1.0:
                raise ValueError(f"share {s:g}: expected a CAV share in [0, 1]")
            cavs = _cav_count(M, s)
            if scan == "cav.a" and cavs == 0:
                raise ValueError(f"share {s:g}: no CAV on a ring of {M} (scan cav.a needs CAVs)")
            if scan == "hdv.a" and cavs == M:
                raise ValueError(f"share {s:g}: no HDV on a ring of {M} (scan hdv.a needs HDVs)")

    def identity(self) -> dict[str, Any]:
        return {"hdv": _class_spec(self.hdv), "cav": _class_spec(self.cav), "critical_a": self.critical_a,
                "growth": self.growth}

    def attrs(self, grid: Grid) -> dict[str, Any]:
        return {"stable_definition": "no characteristic root in the right half-plane at (h, a) (argument "
                                     "principle); unstable_roots = -1: the count did not resolve",
                "hdv_class": "model base law" if self.hdv is None else self.hdv.describe(),
                "cav_class": "model base law" if self.cav is None else self.cav.describe()}

    def variables(self, grid: Grid) -> list[Variable]:
        width = 6 * int(grid.fixed_dict["vehicles"]) + 8
        out = [Variable("arrangement_label", f"U{width}", None, "the ring, front to back (stabmap --arrangement)"),
               Variable("unstable_roots", "i8", "1", "roots in the right half-plane at (h, a) (-1: unresolved)")]
        if self.critical_a:
            out += [Variable("critical_a", "f8", "1/s", "lower end of the stable interval reaching a_max "
                                                         "(inf: none)"),
                    Variable("certified", "bool", None, "the stable set was certified by root counts"),
                    Variable("stable_by_intervals", "bool", None, "a lies in a stable interval")]
        if self.growth:
            out.append(Variable("growth_rate", "f8", "1/s", "real part of the rightmost root at (h, a)"))
        return out

    def arrangement(self, pt: Mapping[str, Any]) -> Arrangement:
        """The ring of a point: its given arrangement, or its random placement."""
        if pt.get("arrangement") is not None:
            return parse_arrangement(pt["arrangement"])
        return sample_arrangement(pt["vehicles"], pt["share"], parse_sizes(pt["sizes"]), pt["seed"], pt["sample"])

    def evaluate(self, grid: Grid, indices: Iterable[int]) -> dict[str, np.ndarray]:
        rows: dict[str, list[Any]] = {v.name: [] for v in self.variables(grid)}
        for pt in grid.points(indices):
            model = build_model(pt, None, self._cache)
            arr = self.arrangement(pt)
            share = pt.get("share")
            draw_seed = int(_seed_of(pt["seed"], share if share is not None else 0.0,
                                     pt.get("sample", 0)).generate_state(1)[0])
            random = any(c is not None and c.random for c in (self.hdv, self.cav))
            key = ("ring", model, canonical_rotation(arr).label if not random else (arr.label, draw_seed))
            verdict = self._cache.get(key)
            if verdict is None:
                verdict = analyse_ring(model, arr, pt["h"], pt["a"], hdv=self.hdv, cav=self.cav, scan=pt["scan"],
                                       seed=draw_seed, a_max=pt["a_max"], method=pt["method"],
                                       critical_a=self.critical_a, growth=self.growth)
                if len(self._cache) > 4096:
                    self._cache.clear()
                self._cache[key] = verdict
            rows["arrangement_label"].append(arr.label)
            rows["unstable_roots"].append(-1 if verdict.unstable_roots is None else verdict.unstable_roots)
            if self.critical_a:
                rows["critical_a"].append(verdict.critical_a)
                rows["certified"].append(verdict.certified)
                rows["stable_by_intervals"].append(bool(verdict.stable_by_intervals))
            if self.growth:
                rows["growth_rate"].append(verdict.growth_rate)
        return {v.name: np.asarray(rows[v.name], dtype=v.dtype) for v in self.variables(grid)}


# -- results -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Placement:
    """A placement found: the whole ring, front to back, and its critical ``a`` (``inf``: none)."""

    arrangement: str
    critical_a: float


def _quantiles(x: np.ndarray) -> dict[str, float | None]:
    x = x[~np.isnan(x)]
    if not x.size:
        return {"min": None, "median": None, "max": None}
    return {"min": float(x.min()), "median": float(np.median(x)), "max": float(x.max())}


def _json_number(x: float | None) -> float | str | None:
    if x is None or math.isnan(x):
        return None
    return "inf" if math.isinf(x) else float(x)


@dataclass(frozen=True)
class ShareResult:
    """The rings of one connection at one share.

    Attributes
    ----------
    connection : str
    share : float
        Requested CAV share; ``cavs`` the CAVs per ring (``round(share * vehicles)``).
    samples, stable, unresolved : int
        Rings analysed, found stable, and whose root count did not resolve.
    critical_a, growth_rate : numpy.ndarray
        Per ring (``nan`` where not computed).
    arrangements : tuple of str
    uncertified : int
        Rings whose critical ``a`` could not be certified.
    disagreements : int
        Rings where the root count and the stable intervals disagree on stability at ``a``
        (or the growth rate's sign disagrees with the count).
    """

    connection: str
    share: float
    cavs: int
    samples: int
    stable: int
    unresolved: int
    critical_a: np.ndarray
    growth_rate: np.ndarray
    arrangements: tuple[str, ...]
    uncertified: int = 0
    disagreements: int = 0

    @property
    def resolved(self) -> int:
        """Rings with a resolved count."""
        return self.samples - self.unresolved

    @property
    def stable_fraction(self) -> float | None:
        """Stable rings among the resolved ones (``None`` if none resolved)."""
        return self.stable / self.resolved if self.resolved else None

    @property
    def confidence(self) -> tuple[float, float]:
        """Wilson 95 % interval of the stable fraction."""
        return wilson_interval(self.stable, self.resolved)

    def _extreme(self, pick: Callable[[np.ndarray], int]) -> Placement | None:
        c = self.critical_a
        ok = ~np.isnan(c)
        if not ok.any():
            return None
        idx = np.flatnonzero(ok)
        i = int(idx[pick(c[ok])])
        return Placement(self.arrangements[i], float(c[i]))

    @property
    def best(self) -> Placement | None:
        """The placement with the lowest critical ``a`` (``None`` without critical ``a``)."""
        return self._extreme(lambda c: int(np.argmin(c)))

    @property
    def worst(self) -> Placement | None:
        """The placement with the highest critical ``a``."""
        return self._extreme(lambda c: int(np.argmax(c)))

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of the command (``critical_a`` ``"inf"``: no stable interval up to a_max)."""
        q = _quantiles(self.critical_a)
        lo, hi = self.confidence
        out: dict[str, Any] = {
            "connection": self.connection, "share": self.share, "cavs": self.cavs, "samples": self.samples,
            "stable_fraction": self.stable_fraction, "stable": self.stable, "unresolved": self.unresolved,
            "stable_fraction_ci95": [lo, hi] if self.resolved else None,
            "critical_a": {k: _json_number(v) for k, v in q.items()},
            "growth_rate": _quantiles(self.growth_rate),
        }
        for name, pl in (("best", self.best), ("worst", self.worst)):
            out[name] = None if pl is None else {"arrangement": pl.arrangement,
                                                 "critical_a": _json_number(pl.critical_a)}
        out["uncertified"] = self.uncertified
        out["disagreements"] = self.disagreements
        return out


@dataclass(frozen=True)
class PenetrationResult:
    """A penetration-rate study: one :class:`ShareResult` per connection and share.

    Attributes
    ----------
    shares : list of ShareResult
        Connection by connection, share by share.
    settings : dict
        The study's inputs (JSON-able).
    dataset : xarray.Dataset or None
        Every ring's values (dimensions ``connection``, ``share``, ``sample``).
    summary : str
        The sweep's one-line summary.
    """

    shares: list[ShareResult]
    settings: dict[str, Any]
    dataset: Any = None
    summary: str = ""

    @property
    def connections(self) -> list[str]:
        """The connections studied, in order."""
        return list(dict.fromkeys(r.connection for r in self.shares))

    def to_dict(self) -> dict[str, Any]:
        """``{"shares": [...], ...}``: the command's JSON."""
        return {**self.settings, "shares": [r.to_dict() for r in self.shares]}

    def table(self) -> str:
        """A plain-text table, one row per connection and share."""
        lines = [f"{self.settings.get('vehicles')} vehicles, platoon sizes {self.settings.get('sizes')}, "
                 f"h = {self.settings.get('h'):g} m, {self.settings.get('scan')} = {self.settings.get('a'):g} 1/s"]
        lines.append(f"{'connection':<10} {'share':>6} {'CAVs':>5} {'K':>5} {'stable':>7} {'95% CI':>15} "
                     f"{'crit a min/med/max':>26} {'growth min/med/max':>30}")

        def f(x: Any) -> str:
            return "-" if x is None else (x if isinstance(x, str) else f"{x:.4g}")

        for r in self.shares:
            d = r.to_dict()
            ci = "-" if d["stable_fraction_ci95"] is None else "{:.2f}-{:.2f}".format(*d["stable_fraction_ci95"])
            c, g = d["critical_a"], d["growth_rate"]
            frac = "-" if r.stable_fraction is None else f"{r.stable_fraction:.3f}"
            lines.append(f"{r.connection:<10} {r.share:>6.3g} {r.cavs:>5} {r.samples:>5} {frac:>7} {ci:>15} "
                         f"{f(c['min']) + '/' + f(c['median']) + '/' + f(c['max']):>26} "
                         f"{f(g['min']) + '/' + f(g['median']) + '/' + f(g['max']):>30}")
            if r.unresolved:
                lines.append(f"{'':<10} note: {r.unresolved} rings unresolved (not counted in the fraction)")
            if r.best is not None and r.samples > 1:
                lines.append(f"{'':<10} best  {r.best.critical_a:.4g}: {r.best.arrangement}")
                lines.append(f"{'':<10} worst {r.worst.critical_a:.4g}: {r.worst.arrangement}")  # type: ignore[union-attr]
        return "\n".join(lines) + "\n"


def penetration_study(models: PlatoonModel | Sequence[PlatoonModel], *, vehicles: int = 120,
                      shares: Sequence[float] = (0.0, 0.25, 0.5, 0.75, 1.0), sizes: str | Mapping[int, float] = "4",
                      samples: int = 20, h: float = 22.0, a: float = 0.6, seed: int = 0,
                      hdv: VehicleClass | None = None, cav: VehicleClass | None = None, scan: str = "a",
                      a_max: float = 5.0, method: str = "exact", critical_a: bool = True, growth: bool = True,
                      out: Any = None, workers: int | None = None, scheduler: Any = None,
                      progress: Callable[[float], None] | None = None, fresh: bool = False) -> PenetrationResult:
    """Stability of random rings against the share of CAVs.

    Parameters
    ----------
    models : PlatoonModel or sequence of PlatoonModel
        One per connection level (``none``, ``front``, ``twoway``), all with the same ``p``,
        delays and reaction time, on the OVM with the paper's OVF (class laws: ``hdv``/``cav``).
    vehicles : int
        Vehicles on the ring, ``M``.
    shares : sequence of float
        CAV shares in ``[0, 1]``; each ring has ``round(share * M)`` CAVs.
    sizes : str or mapping
        Platoon sizes (:func:`parse_sizes`): ``"4"``, ``"2,4,6"``, ``"2:0.5,4:0.5"``.
    samples : int
        Random placements ``K`` per share (>= 1).
    h, a : float
        Mean equilibrium headway (m), value of the scanned sensitivity (1/s).
    seed : int
        Seed of the placements (and the class draws): ring ``k`` of share ``s`` is the same in
        every study with this seed.
    hdv, cav : VehicleClass, optional
        Class laws and parameters (values may be distributions, drawn per ring).
    scan : {"a", "cav.a", "hdv.a"}
        What ``a`` and the critical ``a`` refer to (:meth:`.VehicleRing.sensitivities`).
    a_max : float
    method : str
        Delay treatment.
    critical_a, growth : bool
        Compute every ring's critical ``a`` (one D-subdivision: about 1 s at M = 120 with delays)
        and growth rate (seconds at M = 120 with exact delays). Without the critical ``a`` there
        are no best and worst placements.
    out : path, optional
        NetCDF file of every ring (resumable: rerunning skips the stored rings).
    workers, scheduler
        Local worker processes or a Dask scheduler (:func:`stability.sweeps.run_sweep`).
    progress : callable, optional
        Called with the fraction of rings done.
    fresh : bool
        Discard stored rings first.

    Returns
    -------
    PenetrationResult

    Raises
    ------
    ValueError
        A share outside ``[0, 1]``, ``samples < 1``, malformed sizes and the like, in one line.
    """
    models = [models] if isinstance(models, PlatoonModel) else list(models)
    if not models:
        raise ValueError("give at least one model")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"samples {samples!r}: expected an integer K >= 1 (random placements per share)")
    shares = [float(s) for s in shares]
    for s in shares:
        if not (math.isfinite(s) and 0.0 <= s <= 1.0):
            raise ValueError(f"share {s:g}: expected a CAV share in [0, 1]")
    if not shares:
        raise ValueError("give at least one share")
    first = models[0]
    for m in models[1:]:
        if (m.p, m.delay, m.delay_bwd, m.delay_target, m.reaction_delay) != \
                (first.p, first.delay, first.delay_bwd, first.delay_target, first.reaction_delay):
            raise ValueError("the models must differ in their connection only (same p, delays, reaction time)")
    conns = [m.connection for m in models]
    if len(set(conns)) != len(conns):
        raise ValueError(f"connection given twice: {conns}")
    size_spec = ",".join(f"{k}:{v:.12g}" for k, v in sorted(parse_sizes(sizes).items()))
    task = PenetrationTask(hdv=hdv, cav=cav, critical_a=critical_a, growth=growth)
    grid = Grid.of(connection=conns, share=shares, sample=range(int(samples)), vehicles=int(vehicles),
                   sizes=size_spec, p=first.p, delay=first.delay, delay_bwd=first.delay_bwd,
                   delay_target=first.delay_target, reaction_delay=float(first.reaction_delay), h=float(h),
                   a=float(a), a_max=float(a_max), method=str(method), scan=scan, seed=int(seed))
    run = run_sweep(task, grid, out, workers=workers, scheduler=scheduler, progress=progress, fresh=fresh)
    ds = run.dataset
    results: list[ShareResult] = []
    for ci, conn in enumerate(conns):
        for si, s in enumerate(shares):
            sel = {"connection": ci, "share": si}
            counts = ds["unstable_roots"].isel(sel).values
            labels = tuple(str(x) for x in ds["arrangement_label"].isel(sel).values)
            crit = ds["critical_a"].isel(sel).values if critical_a else np.full(samples, np.nan)
            g = ds["growth_rate"].isel(sel).values if growth else np.full(samples, np.nan)
            resolved = counts >= 0
            disagree = 0
            if critical_a:
                inside = ds["stable_by_intervals"].isel(sel).values
                disagree += int(np.sum(resolved & (inside != (counts == 0))))
            if growth:
                gs = np.isfinite(g) & resolved
                disagree += int(np.sum(gs & ((g > 0) != (counts > 0)) & (np.abs(g) > 1e-9)))
            unc = int(np.sum(~ds["certified"].isel(sel).values)) if critical_a else 0
            results.append(ShareResult(conn, s, _cav_count(int(vehicles), s), int(samples),
                                       int(np.sum(counts == 0)), int(np.sum(~resolved)), np.asarray(crit, float),
                                       np.asarray(g, float), labels, unc, disagree))
    settings = {"vehicles": int(vehicles), "sizes": str(sizes) if not isinstance(sizes, Mapping) else size_spec,
                "models": [m.label for m in models], "connections": conns, "p": first.p, "delay": first.tau_f,
                "delay_bwd": first.tau_b, "reaction_delay": float(first.reaction_delay), "h": float(h),
                "a": float(a), "scan": scan, "a_max": float(a_max), "method": str(method), "seed": int(seed),
                "samples": int(samples),
                "hdv": "model base law" if hdv is None else hdv.describe(),
                "cav": "model base law" if cav is None else cav.describe(),
                "critical_a_computed": critical_a, "growth_rate_computed": growth}
    return PenetrationResult(results, settings, ds, run.summary())


# -- optimisation --------------------------------------------------------------------------------

def _necklaces(tokens: Sequence[Platoon]) -> list[tuple[Platoon, ...]]:
    """Every distinct cyclic order of the multiset ``tokens`` up to rotation (a canonical
    representative each): the first token is fixed to one of the rarest kind, the rest permuted."""
    kinds = sorted(set(tokens), key=lambda p: (tokens.count(p), p.size, p.cav))
    anchor = kinds[0]
    rest = list(tokens)
    rest.remove(anchor)
    seen: set[str] = set()
    out: list[tuple[Platoon, ...]] = []
    for perm in _multiset_permutations(rest):
        arr = canonical_rotation(Arrangement((anchor, *perm)))
        if arr.label not in seen:
            seen.add(arr.label)
            out.append(arr.platoons)
    return out


def _multiset_permutations(items: list[Platoon]) -> Iterable[tuple[Platoon, ...]]:
    counts: dict[Platoon, int] = {}
    for it in items:
        counts[it] = counts.get(it, 0) + 1
    keys = sorted(counts, key=lambda p: (p.size, p.cav))
    n = len(items)

    def rec(prefix: list[Platoon]) -> Iterable[tuple[Platoon, ...]]:
        if len(prefix) == n:
            yield tuple(prefix)
            return
        for k in keys:
            if counts[k]:
                counts[k] -= 1
                prefix.append(k)
                yield from rec(prefix)
                prefix.pop()
                counts[k] += 1

    return rec([])


def _placement_count(tokens: Sequence[Platoon]) -> float:
    """Number of linear orders of the multiset divided by its length: about the number of
    distinct placements up to rotation."""
    counts: dict[Platoon, int] = {}
    for t in tokens:
        counts[t] = counts.get(t, 0) + 1
    total = math.factorial(len(tokens))
    for c in counts.values():
        total //= math.factorial(c)
    return total / len(tokens)


@dataclass(frozen=True)
class OptimizeResult:
    """The placement minimising the critical ``a``.

    Attributes
    ----------
    best, worst : Placement
        The lowest and highest critical ``a`` among the placements evaluated.
    method : str
        ``"exhaustive"`` (every distinct placement up to rotation) or ``"local search"``.
    evaluated : int
        Distinct placements analysed.
    placements : list of Placement
        Every placement evaluated, best first.
    """

    best: Placement
    worst: Placement
    method: str
    evaluated: int
    placements: list[Placement]

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (the ten best placements)."""
        return {"method": self.method, "evaluated": self.evaluated,
                "best": {"arrangement": self.best.arrangement, "critical_a": _json_number(self.best.critical_a)},
                "worst": {"arrangement": self.worst.arrangement, "critical_a": _json_number(self.worst.critical_a)},
                "top": [{"arrangement": p.arrangement, "critical_a": _json_number(p.critical_a)}
                        for p in self.placements[:10]]}


def optimize_placement(model: PlatoonModel, vehicles: int, platoons: Sequence[int], *, h: float = 22.0,
                       hdv: VehicleClass | None = None, cav: VehicleClass | None = None, scan: str = "a",
                       a_max: float = 5.0, method: str = "exact", seed: int = 0, exhaustive_limit: int = 2000,
                       restarts: int = 4, budget: int = 400,
                       progress: Callable[[int, int], None] | None = None) -> OptimizeResult:
    """The placement of given CAV platoons among HDVs that minimises the critical ``a``.

    Parameters
    ----------
    model : PlatoonModel
    vehicles : int
        Vehicles on the ring.
    platoons : sequence of int
        The CAV platoons' sizes (``1``: a single connected CAV); the rest of the ring are HDVs.
    h, hdv, cav, scan, a_max, method
        As for :func:`analyse_ring` (class values drawn with ``seed``, the same for every placement).
    exhaustive_limit : int
        Evaluate every distinct placement up to rotation when there are at most this many.
    restarts, budget : int
        Beyond: a first-improvement local search (moves: swap an HDV with a platoon, or two
        platoons of different sizes) from ``restarts`` seeded random placements, at most
        ``budget`` distinct placements analysed in all.
    progress : callable, optional
        ``progress(done, total)`` after each placement.

    Examples
    --------
    >>> from stability import PlatoonModel
    >>> r = optimize_placement(PlatoonModel("twoway"), 8, [2, 2])
    >>> r.method, r.evaluated, r.best.arrangement
    ('exhaustive', 3, '1x4,2,2')
    """
    sizes = [int(s) for s in platoons]
    if any(s < 1 for s in sizes) or not sizes:
        raise ValueError(f"platoon sizes {platoons!r}: expected sizes >= 1")
    hdvs = vehicles - sum(sizes)
    if hdvs < 0:
        raise ValueError(f"platoons of {sum(sizes)} CAVs do not fit on a ring of {vehicles} vehicles")
    tokens = [Platoon(s, cav=True) for s in sizes] + [Platoon(1, cav=False)] * hdvs
    memo: dict[str, float] = {}
    total = _placement_count(tokens)

    def crit(pl: Sequence[Platoon]) -> float:
        arr = canonical_rotation(Arrangement(tuple(pl)))
        if arr.label not in memo:
            v = analyse_ring(model, arr, h, min(1.0, a_max), hdv=hdv, cav=cav, scan=scan, seed=seed,
                             a_max=a_max, method=method, critical_a=True, growth=False)
            memo[arr.label] = v.critical_a
            if progress is not None:
                progress(len(memo), int(math.ceil(total)) if total <= exhaustive_limit else budget)
        return memo[arr.label]

    if total <= exhaustive_limit:
        for pl in _necklaces(tokens):
            crit(pl)
        how = "exhaustive"
    else:
        how = "local search"
        rng = np.random.default_rng(seed)
        for _ in range(restarts):
            if len(memo) >= budget:
                break
            cur = [tokens[i] for i in rng.permutation(len(tokens))]
            cur_v = crit(cur)
            improved = True
            while improved and len(memo) < budget:
                improved = False
                pairs = [(i, j) for i in range(len(cur)) for j in range(i + 1, len(cur)) if cur[i] != cur[j]]
                for k in rng.permutation(len(pairs)):
                    i, j = pairs[k]
                    cand = list(cur)
                    cand[i], cand[j] = cand[j], cand[i]
                    v = crit(cand)
                    if v < cur_v:
                        cur, cur_v, improved = cand, v, True
                        break
                    if len(memo) >= budget:
                        break
    ranked = sorted((Placement(k, v) for k, v in memo.items()), key=lambda p: (p.critical_a, p.arrangement))
    return OptimizeResult(ranked[0], ranked[-1], how, len(memo), ranked)


# -- figure --------------------------------------------------------------------------------------

def plot_penetration(result: PenetrationResult, ax: Any = None) -> Any:
    """Stability probability against the CAV share, one line per connection, with Wilson 95 %
    confidence bands. Returns the matplotlib axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.0, 4.0))
    for conn in result.connections:
        rows = [r for r in result.shares if r.connection == conn and r.resolved]
        x = np.array([r.share for r in rows])
        y = np.array([cast(float, r.stable_fraction) for r in rows])
        lo = np.array([r.confidence[0] for r in rows])
        hi = np.array([r.confidence[1] for r in rows])
        (line,) = ax.plot(x, y, marker="o", label=conn)
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
    st = result.settings
    ax.set_xlabel("CAV share (penetration rate)")
    ax.set_ylabel("P(linearly stable)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlim(-0.02, 1.02)
    ax.set_title(f"M = {st['vehicles']}, sizes {st['sizes']}, h = {st['h']:g} m, {st['scan']} = {st['a']:g} 1/s, "
                 f"K = {st['samples']}", fontsize=9)
    ax.legend(title="connection (95 % Wilson bands)", fontsize=8, title_fontsize=8)
    ax.grid(alpha=0.3)
    return ax
