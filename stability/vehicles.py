"""Rings given vehicle by vehicle: classes of vehicles, per-vehicle parameters, ring files.

Mixed traffic is heterogeneous: drivers differ from each other, and connected vehicles (CAVs)
differ from drivers in gain, optimal velocity function and law. A :class:`VehicleRing` gives
each vehicle of a cell its class (an HDV, or a member of a CAV platoon), its base law and that
law's parameters; both the stability engine (:class:`~stability.linear.LinearRing` with
``vehicles=``) and the simulator read it.

* :class:`VehicleClass`: the defaults of a class, a base law (``"ovm"``, ``"fvdm"``, ``"idm"``
  or a model file) and values of its parameters, the sensitivity ``a`` included. A value is a
  number or a :class:`Distribution` drawn per vehicle: ``U(lo,hi)``, ``N(mean,sd)`` (truncated
  to the parameter's admissible values) or ``LN(mu,sigma)``, reproducible with a seed.
* :func:`load_ring`: a ring file, TOML (per-class tables and optional per-vehicle rows) or CSV
  (one row per vehicle), read as data: no value is evaluated.
* :meth:`VehicleRing.equilibrium`: the uniform-flow steady state of a heterogeneous ring has one
  common speed and a headway per vehicle; it is solved for the mean headway, or refused in one
  line where none exists.
* :meth:`VehicleRing.sensitivities`: what a stability map scans (:data:`SCANS`): every vehicle's
  ``a`` in proportion (``"a"``), the CAVs' with the HDVs held (``"cav.a"``), or the converse.
* :meth:`VehicleRing.delays`: each vehicle's own delays (:data:`DELAYS`): its reaction time
  ``reaction_delay`` and, for a CAV platoon leader, the delays ``delay`` and ``delay_bwd`` of its
  links to the platoon ahead and behind; unset values are the model's.

Examples
--------
>>> from stability.arrangement import parse_arrangement
>>> ring = VehicleRing(parse_arrangement("3,1,1"), hdv=VehicleClass(values={"a": 0.6}),
...                    cav=VehicleClass("fvdm", {"a": 1.0, "lambda_dv": 0.3}))
>>> ring.classes.tolist()                      # rear to front: two HDVs, then the platoon
['hdv', 'hdv', 'cav', 'cav', 'cav']
>>> ring.sensitivities("cav.a", 2.0).tolist()  # CAVs scanned, HDVs held at their own a
[0.6, 0.6, 2.0, 2.0, 2.0]
"""

from __future__ import annotations

import csv
import inspect
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from .arrangement import Arrangement, Platoon, parse_arrangement

if TYPE_CHECKING:
    from .base import CarFollowingModel
    from .equilibrium import Equilibrium
    from .platoon import PlatoonModel

__all__ = ["SCANS", "DELAYS", "Distribution", "parse_value", "VehicleClass", "VehicleRing", "load_ring", "load_classes",
           "parse_class_params", "vehicle_ring", "vehicle_values", "VehicleSpec"]

#: What a stability map of a heterogeneous ring scans (see :meth:`VehicleRing.sensitivities`).
SCANS = ("a", "cav.a", "hdv.a")

#: Per-vehicle delays, s, besides the base law's parameters: a leader's forward and backward
#: communication delays (the links to the platoons ahead and behind; CAVs only) and the reaction
#: time. Unset, they are the model's (``--delay``, ``--delay-bwd``, ``--reaction-delay``).
DELAYS = ("delay", "delay_bwd", "reaction_delay")
_LINK_DELAYS = DELAYS[:2]

#: Admissible values of parameters the toolkit knows (open lower bounds): a draw outside is redrawn.
_POSITIVE = {"a", "h_s", "h_f", "v_f", "v0", "T", "s0", "b", "delta"}

_DIST = re.compile(r"^\s*(U|N|LN)\s*\(\s*([^,()]+?)\s*,\s*([^,()]+?)\s*\)\s*$", re.IGNORECASE)


@dataclass(frozen=True)
class Distribution:
    """A distribution of a parameter over vehicles: ``U(lo,hi)``, ``N(mean,sd)``, ``LN(mu,sigma)``.

    ``N`` is truncated to the parameter's admissible values by redrawing (a sensitivity must be
    positive); ``LN`` is ``exp(N(mu, sigma))``.

    Examples
    --------
    >>> d = parse_value("U(0.5,0.7)")
    >>> d, round(d.mean, 12)
    (Distribution(kind='U', first=0.5, second=0.7), 0.6)
    >>> bool(np.all((d.draw(np.random.default_rng(1), 1000) >= 0.5)))
    True
    """

    kind: Literal["U", "N", "LN"]
    first: float
    second: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.first) and math.isfinite(self.second)):
            raise ValueError(f"malformed distribution {self}: parameters must be finite numbers")
        if self.kind == "U" and not self.second > self.first:
            raise ValueError(f"malformed distribution {self}: U(lo,hi) needs lo < hi")
        if self.kind in ("N", "LN") and not self.second > 0:
            raise ValueError(f"malformed distribution {self}: the spread must be > 0")

    def __str__(self) -> str:
        return f"{self.kind}({self.first:g},{self.second:g})"

    @property
    def mean(self) -> float:
        """Mean of the (untruncated) distribution."""
        if self.kind == "U":
            return 0.5 * (self.first + self.second)
        if self.kind == "N":
            return self.first
        return math.exp(self.first + 0.5 * self.second**2)

    def draw(self, rng: np.random.Generator, size: int, positive: bool = False) -> np.ndarray:
        """``size`` independent values; with ``positive``, only values ``> 0`` (redrawn)."""
        def sample(k: int) -> np.ndarray:
            if self.kind == "U":
                return rng.uniform(self.first, self.second, k)
            if self.kind == "N":
                return rng.normal(self.first, self.second, k)
            return np.exp(rng.normal(self.first, self.second, k))

        out = sample(size)
        if positive:
            if self.kind == "U" and self.second <= 0:
                raise ValueError(f"distribution {self} has no positive values")
            for _ in range(1000):
                bad = out <= 0
                if not bad.any():
                    break
                out[bad] = sample(int(bad.sum()))
            else:
                raise ValueError(f"distribution {self} gives almost no positive values")
        return out


def parse_value(text: str | float) -> float | Distribution:
    """A number, or a distribution ``U(lo,hi)``, ``N(mean,sd)``, ``LN(mu,sigma)`` (read as data).

    Raises
    ------
    ValueError
        Naming the text and the accepted forms.
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value = float(text)
        if not math.isfinite(value):
            raise ValueError(f"bad value {text!r}: expected a finite number")
        return value
    if not isinstance(text, str):
        raise ValueError(f"bad value {text!r}: expected a number or U(lo,hi), N(mean,sd), LN(mu,sigma)")
    m = _DIST.match(text)
    try:
        if m:
            return Distribution(m.group(1).upper(), float(m.group(2)), float(m.group(3)))  # type: ignore[arg-type]
        value = float(text)
    except ValueError as exc:
        if "distribution" in str(exc):
            raise
        value = math.nan
    if not math.isfinite(value):
        raise ValueError(f"malformed value {text!r}: expected a number or a distribution "
                         f"U(lo,hi), N(mean,sd), LN(mu,sigma)")
    return value


def parse_class_params(items: Sequence[str], option: str = "--hdv-param") -> dict[str, float | Distribution]:
    """``NAME=VALUE`` items (a value may be a distribution) as a dictionary.

    Examples
    --------
    >>> parse_class_params(["a=U(0.5,0.7)", "v_f=18"])
    {'a': Distribution(kind='U', first=0.5, second=0.7), 'v_f': 18.0}
    """
    out: dict[str, float | Distribution] = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"bad {option} {item!r}: expected NAME=VALUE, e.g. a=0.6 or a=U(0.5,0.7)")
        try:
            out[key.strip()] = parse_value(val.strip())
        except ValueError as exc:
            raise ValueError(f"bad {option} {item!r}: {exc}") from None
    return out


@lru_cache(maxsize=16)
def _law_parameters(base: str) -> tuple[str, ...]:
    """Parameter names a class may set for a base law (besides ``a``): a catalogue factory's
    keywords (the OVF's ``h_s, h_f, v_f`` for the OVM and FVDM), or a model file's parameters."""
    from .models import BASE_MODELS, load_model

    if base.lower() in BASE_MODELS:
        names = [p for p in inspect.signature(BASE_MODELS[base.lower()]).parameters if p != "V"]
        if "V" in inspect.signature(BASE_MODELS[base.lower()]).parameters:
            names = ["h_s", "h_f", "v_f", *names]
        return tuple(names)
    return tuple(sorted(str(k) for k in load_model(base).parameters))


@lru_cache(maxsize=4096)
def _law(base: str, values: tuple[tuple[str, float], ...], base_params: tuple[str, ...],
         ovf: tuple[float, float, float] | None) -> CarFollowingModel:
    """The base law of one vehicle (cached: vehicles with equal values share it)."""
    from .models import resolve_base
    from .ovf import CosineOVF

    vals = dict(values)
    shape: dict[str, float] = {k: vals.pop(k) for k in ("h_s", "h_f", "v_f") if k in vals}
    V = None
    if shape or ovf is not None:
        fields: dict[str, float] = dict(zip(("h_s", "h_f", "v_f"), ovf if ovf is not None else (7.0, 37.0, 20.0)))
        fields.update(shape)
        V = CosineOVF(**fields)
    return resolve_base(base, [*base_params, *(f"{k}={v!r}" for k, v in vals.items())], V)


@dataclass(frozen=True)
class VehicleClass:
    """The defaults of one class of vehicles: a base law and values of its parameters.

    Parameters
    ----------
    base : str
        ``"ovm"``, ``"fvdm"``, ``"idm"`` or a model file (``.toml``/``.py``).
    values : mapping of str to float or Distribution
        Parameters of the law (e.g. ``lambda_dv``, the OVF's ``h_s``, ``h_f``, ``v_f``, the IDM's
        ``T``) and the sensitivity ``a`` (default 0.6, the paper's); a distribution is drawn per
        vehicle.
        The vehicles' own delays (:data:`DELAYS`, s) may be set here too: ``reaction_delay``
        for either class, the link delays ``delay`` and ``delay_bwd`` for CAVs.
    base_params : tuple of str
        ``NAME=VALUE`` items every vehicle of the class shares (``--base-param``).
    ovf : (h_s, h_f, v_f), optional
        The cosine OVF of the OVM and FVDM (``--ovf``); ``values`` override its fields.
    """

    base: str = "ovm"
    values: Mapping[str, float | Distribution] = field(default_factory=dict)
    base_params: tuple[str, ...] = ()
    ovf: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        allowed = _law_parameters(self.base)
        unknown = sorted(set(self.values) - {"a", *allowed, *DELAYS})
        if unknown:
            raise ValueError(f"base law {self.base!r} has no parameter {', '.join(unknown)} "
                             f"(its parameters: a, {', '.join(allowed) or 'none'}; and the delays "
                             f"{', '.join(DELAYS)})")
        for k, v in self.values.items():
            if k in _POSITIVE and isinstance(v, float) and not v > 0:
                raise ValueError(f"parameter {k} must be > 0, got {v:g}")
            if k in DELAYS and isinstance(v, float) and not v >= 0:
                raise ValueError(f"{k} must be >= 0 s, got {v:g}")

    @property
    def random(self) -> bool:
        """Whether some value is drawn per vehicle."""
        return any(isinstance(v, Distribution) for v in self.values.values())

    def describe(self) -> str:
        """One line: the law and the values (for reports)."""
        vals = ", ".join(f"{k}={v}" if isinstance(v, Distribution) else f"{k}={v:g}"
                         for k, v in self.values.items())
        return f"{self.base}" + (f" ({vals})" if vals else "")


@dataclass(frozen=True, eq=False)
class VehicleRing:
    """A cell of platoons whose vehicles each have a class, a base law and parameters.

    Parameters
    ----------
    arrangement : Arrangement
        The platoons, front to back (:mod:`stability.arrangement`); for a heterogeneous ring
        usually the whole ring (one cell).
    hdv, cav : VehicleClass
        Defaults of the human-driven vehicles and of the CAVs (platoon members and single
        connected CAVs).
    seed : int
        Seed of the draws of every distribution.
    rows : sequence of mappings, optional
        Per-vehicle values, front to back (one per vehicle of the cell), overriding the class's.

    Notes
    -----
    Vehicles are indexed rear to front, like :meth:`.PlatoonModel.laws`.
    """

    arrangement: Arrangement
    hdv: VehicleClass = field(default_factory=VehicleClass)
    cav: VehicleClass = field(default_factory=VehicleClass)
    seed: int = 0
    rows: tuple[Mapping[str, float | Distribution], ...] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        links = sorted(set(self.hdv.values) & set(_LINK_DELAYS))
        if links:
            raise ValueError(f"HDVs have no communication link: {links[0]} is a CAV parameter "
                             f"(an HDV may set reaction_delay)")
        if self.rows is not None:
            if len(self.rows) != self.arrangement.size:
                raise ValueError(f"{len(self.rows)} vehicle rows for an arrangement of "
                                 f"{self.arrangement.size} vehicles ({self.arrangement.label})")
            cls = self.classes[::-1]
            for i, row in enumerate(self.rows):  # validated against the vehicle's class
                VehicleClass(self.hdv.base if cls[i] == "hdv" else self.cav.base, row)
                links = sorted(set(row) & set(_LINK_DELAYS))
                if cls[i] == "hdv" and links:
                    raise ValueError(f"vehicle {i + 1} is an HDV: it has no communication link "
                                     f"({links[0]} is a CAV parameter)")

    @property
    def size(self) -> int:
        """Vehicles in the cell."""
        return self.arrangement.size

    @cached_property
    def classes(self) -> np.ndarray:
        """``"hdv"`` or ``"cav"`` per vehicle, rear to front."""
        out: list[str] = []
        for pl in reversed(self.arrangement.platoons):
            out.extend(["cav" if pl.cav else "hdv"] * pl.size)
        return np.array(out)

    @property
    def random(self) -> bool:
        """Whether some value is drawn per vehicle."""
        rows = self.rows or ()
        return self.hdv.random or self.cav.random or any(isinstance(v, Distribution)
                                                          for r in rows for v in r.values())

    @cached_property
    def _resolved(self) -> tuple[tuple[CarFollowingModel, ...], np.ndarray, np.ndarray, np.ndarray]:
        """The distinct laws, each vehicle's law index, sensitivity and own delays (``nan``:
        unset), rear to front."""
        from .options import default

        rng = np.random.default_rng(int(self.seed))
        n = self.size
        cls = self.classes
        # the values of every vehicle, rear to front: class defaults, then the rows
        per: list[dict[str, float | Distribution]] = [
            dict((self.cav if c == "cav" else self.hdv).values) for c in cls]
        if self.rows is not None:
            for i, row in enumerate(reversed(self.rows)):
                per[i].update(row)
        drawn: list[dict[str, float]] = [{} for _ in range(n)]
        names = sorted({k for d in per for k in d})
        for k in names:  # one draw per parameter and distribution, in a fixed order
            groups: dict[str, list[int]] = {}
            for i, d in enumerate(per):
                v = d.get(k)
                if isinstance(v, Distribution):
                    groups.setdefault(str(v), []).append(i)
                elif v is not None:
                    drawn[i][k] = float(v)
            for spec in sorted(groups):
                idx = groups[spec]
                dist = per[idx[0]][k]
                assert isinstance(dist, Distribution)
                for i, x in zip(idx, dist.draw(rng, len(idx), positive=k in _POSITIVE)):
                    drawn[i][k] = float(x)
        laws: dict[tuple[Any, ...], int] = {}
        law_of = np.empty(n, dtype=int)
        sens = np.empty(n)
        delays = np.full((n, len(DELAYS)), np.nan)
        objects: list[CarFollowingModel] = []
        for i, c in enumerate(cls):
            klass = self.cav if c == "cav" else self.hdv
            vals = dict(drawn[i])
            sens[i] = vals.pop("a", default("a"))
            for j, name in enumerate(DELAYS):
                delays[i, j] = vals.pop(name, np.nan)
            key = (klass.base, tuple(sorted(vals.items())), klass.base_params, klass.ovf)
            if key not in laws:
                laws[key] = len(objects)
                objects.append(_law(*key))
            law_of[i] = laws[key]
        return tuple(objects), law_of, sens, delays

    @property
    def laws(self) -> tuple[CarFollowingModel, ...]:
        """The distinct base laws of the cell."""
        return self._resolved[0]

    @property
    def law_of(self) -> np.ndarray:
        """Index into :attr:`laws` of each vehicle's base law, rear to front."""
        return self._resolved[1]

    @property
    def given_a(self) -> np.ndarray:
        """Each vehicle's own sensitivity ``a`` (1/s), rear to front."""
        return self._resolved[2]

    @property
    def own_delays(self) -> bool:
        """Whether some vehicle sets one of its delays (:data:`DELAYS`)."""
        return bool(np.isfinite(self._resolved[3]).any())

    def delays(self, model: PlatoonModel) -> np.ndarray:
        """Each vehicle's delays ``(delay, delay_bwd, reaction_delay)``, s, shape ``(n, 3)``,
        rear to front: its own where set, else the model's (``tau_f``, ``tau_b``, ``tau_r``).

        A leader's ``delay`` and ``delay_bwd`` are those of its links to the platoons ahead and
        behind; other vehicles' link delays are never read.
        """
        own = self._resolved[3]
        defaults = np.array([model.tau_f, model.tau_b, float(model.reaction_delay)])
        out = np.where(np.isfinite(own), own, defaults[None, :])
        # a vehicle that sets its forward delay only: the backward one follows, as for the model
        fwd_only = np.isfinite(own[:, 0]) & ~np.isfinite(own[:, 1]) & (model.delay_bwd is None)
        out[fwd_only, 1] = own[fwd_only, 0]
        return out

    def uniform_delays(self, model: PlatoonModel) -> dict[str, float] | None:
        """The delays as model fields (``delay``, ``delay_bwd``, ``reaction_delay``) where every
        vehicle that reads them has the same ones (links: the CAVs; reaction: all), else ``None``."""
        d = self.delays(model)
        cav = self.classes == "cav"
        out: dict[str, float] = {}
        for j, name in enumerate(DELAYS):
            col = d[cav, j] if j < 2 else d[:, j]
            if col.size == 0:
                col = np.array([[model.tau_f, model.tau_b][j]])
            if not np.all(col == col[0]):
                return None
            out[name] = float(col[0])
        return out

    def is_uniform(self, scan: str = "a") -> bool:
        """Whether every vehicle has the same law and, under ``scan``, the same sensitivity."""
        a = self.sensitivities(scan, 1.0)
        return len(self.laws) == 1 and bool(np.all(a == a[0]))

    def sensitivities(self, scan: str, value: float) -> np.ndarray:
        """Each vehicle's sensitivity when the scanned parameter has the value ``value``.

        * ``"a"``: every vehicle's own ``a`` scaled in proportion, so that their mean is
          ``value`` (equal ``a`` everywhere: all are ``value``, as for a homogeneous ring);
        * ``"cav.a"``: the CAVs' ``a`` scaled so that their mean is ``value``; the HDVs keep
          their own;
        * ``"hdv.a"``: the converse.
        """
        if scan not in SCANS:
            raise ValueError(f"unknown scan {scan!r}: expected one of {', '.join(SCANS)}")
        a = self.given_a.copy()
        if scan == "a":
            return value * a / a.mean()
        sel = self.classes == scan.split(".")[0]
        if not sel.any():
            raise ValueError(f"--scan {scan}: the ring ({self.arrangement.label}) has no "
                             f"{scan.split('.')[0].upper()}s")
        a[sel] = value * a[sel] / a[sel].mean()
        return a

    def law_at(self, vehicle: int) -> CarFollowingModel:
        """Base law of one vehicle (rear-to-front index)."""
        return self.laws[int(self.law_of[vehicle])]

    def repeated(self, cells: int) -> VehicleRing:
        """The same classes on ``cells`` copies of the cell, every vehicle drawn on its own."""
        if cells == 1:
            return self
        if self.rows is not None:
            raise ValueError("a ring given vehicle by vehicle cannot be repeated")
        return VehicleRing(Arrangement(self.arrangement.platoons * cells), self.hdv, self.cav, self.seed)

    def equilibrium(self, model: PlatoonModel, h: float) -> Equilibrium:
        """The steady state at mean headway ``h``: a common speed and each vehicle's headway.

        Every vehicle's law vanishes (``x'' = 0``), at one speed; the headways sum to ``n h``.
        Solved by Newton's method with the sparse Jacobian of the laws (O(n) per step).

        Raises
        ------
        ValueError
            In one line, where there is no such steady state (e.g. the common speed would lie
            outside one class's range of speeds) or it is degenerate (a vehicle on a flat part
            of its optimal velocity function).
        """
        return _equilibrium(self, model, float(h))


def vehicle_values(model: PlatoonModel, ring: VehicleRing | None, n: int | None = None) -> list[dict[Any, float]]:
    """The values of the model's symbols (``p``, ``tau_f``, ``tau_b``, ``tau_r``) for every vehicle
    of the cell, rear to front: :attr:`.PlatoonModel.values` with each vehicle's own delays
    (:meth:`VehicleRing.delays`). Without a ring, the model's for each of ``n`` vehicles."""
    from .symbols import tau_b, tau_f, tau_r

    base = model.values
    if ring is None or not ring.own_delays:
        return [base] * (ring.size if ring is not None else int(n or 0))
    return [{**base, tau_f: float(d[0]), tau_b: float(d[1]), tau_r: float(d[2])} for d in ring.delays(model)]


def _equilibrium(ring: VehicleRing, model: PlatoonModel, h: float) -> Equilibrium:
    import scipy.sparse as sps
    from scipy.sparse.linalg import spsolve

    from .equilibrium import Equilibrium

    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"mean headway must be a positive number in m, got {h}")
    laws = model.laws(ring.arrangement)
    n = ring.size
    vals = vehicle_values(model, ring)
    remote = model.delay_target == "remote"
    # every term point: vehicle, weight, the gaps it spans, its delay shift
    q_of: list[int] = []
    w_of: list[float] = []
    g_of: list[int] = []
    shift_of: list[float] = []
    span_rows: list[int] = []
    span_cols: list[int] = []
    for q, law in enumerate(laws):
        for t in law.terms:
            r = t.offset
            idx = np.arange(q, q + r) if r > 0 else np.arange(q + r, q)
            k = len(q_of)
            q_of.append(q)
            w_of.append(float(t.weight.subs(vals[q])))
            g_of.append(t.gaps)
            shift_of.append(np.sign(r) * float(t.delay.subs(vals[q])) if remote else 0.0)
            span_rows.extend([k] * idx.size)
            span_cols.extend((idx % n).tolist())
    q_arr, w_arr, g_arr = np.array(q_of), np.array(w_of), np.array(g_of, dtype=float)
    sh = np.array(shift_of)
    K = q_arr.size
    span = sps.csr_matrix((np.ones(len(span_rows)), (span_rows, span_cols)), shape=(K, n))
    a_q = ring.given_a[q_arr]
    law_q = ring.law_of[q_arr]

    def terms(z: np.ndarray) -> tuple[np.ndarray, ...]:
        gaps, v = z[:n], z[n]
        H = (span @ gaps - sh * v) / g_arr
        f, fh, fv = np.empty(K), np.empty(K), np.empty(K)
        for L, law in enumerate(ring.laws):
            sel = law_q == L
            f[sel] = law.numeric(H[sel], 0.0, v, a_q[sel])
            p = law.partials(H[sel], a_q[sel], speed=np.full(int(sel.sum()), v))
            fh[sel], fv[sel] = p[0], p[2]
        return H, f, fh, fv

    def residual(z: np.ndarray) -> np.ndarray:
        _, f, _, _ = terms(z)
        acc = np.bincount(q_arr, weights=w_arr * f, minlength=n)
        return np.append(acc, z[:n].sum() - n * h)

    # start: every vehicle at h, at the mean of their steady speeds there
    v0 = np.array([float(ring.law_at(q).equilibrium_speed(h, ring.given_a[q])) for q in range(n)])
    if not np.all(np.isfinite(v0)):
        raise ValueError(f"no steady state at h={h:g} m for vehicle {int(np.flatnonzero(~np.isfinite(v0))[0])}")
    z = np.append(np.full(n, h), v0.mean())
    res = residual(z)
    scale = 1.0 + np.abs(v0).max()
    for _ in range(60):
        if np.max(np.abs(res)) < 1e-11 * scale:
            break
        H, f, fh, fv = terms(z)
        Jg = sps.diags(w_arr * fh / g_arr) @ span  # d(term)/d gaps
        Jv = w_arr * (fv - fh * sh / g_arr)
        rows = sps.csr_matrix((np.ones(K), (q_arr, np.arange(K))), shape=(n, K))
        J = sps.bmat([[rows @ Jg, sps.csr_matrix((rows @ Jv)[:, None])],
                      [sps.csr_matrix(np.ones((1, n))), None]], format="csc")
        try:
            with np.errstate(all="ignore"):
                step = spsolve(J, -res)
        except RuntimeError:  # a singular Jacobian (SuperLU): no Newton step from here
            break
        if not np.all(np.isfinite(step)):
            break
        frac = 1.0
        for _ in range(30):  # backtracking: the residual must shrink
            trial = z + frac * step
            r_new = residual(trial)
            if np.all(np.isfinite(r_new)) and np.linalg.norm(r_new) < np.linalg.norm(res):
                break
            frac *= 0.5
        else:
            break
        z, res = trial, r_new
    if not (np.max(np.abs(res)) < 1e-8 * scale):
        raise ValueError(f"no common steady state at mean headway h={h:g} m: the vehicles' laws have no "
                         f"common speed there (the classes' speed ranges do not overlap?)")
    gaps, v = z[:n], float(z[n])
    H, _, fh, _ = terms(z)
    if v < 0 or np.any(gaps <= 0):
        raise ValueError(f"no common steady state at mean headway h={h:g} m: it would need "
                         f"{'a negative speed' if v < 0 else 'a headway <= 0'}")
    flat = np.flatnonzero(~(np.abs(fh) > 1e-9))
    if flat.size:
        q = int(q_arr[flat[0]])
        raise ValueError(f"the common steady state at mean headway h={h:g} m (speed {v:.4g} m/s) is "
                         f"degenerate: vehicle {q} ({ring.classes[q].upper()}) sits at headway "
                         f"{H[flat[0]]:.4g} m where its law has no restoring force (f_h = 0)")
    return Equilibrium(gaps.copy(), v)


def _platoons_from_classes(classes: Sequence[str], platoon_ids: Sequence[str], where: str) -> Arrangement:
    """Platoons, front to back, from per-vehicle classes and platoon ids (consecutive CAVs
    with the same id form a platoon; an HDV is a platoon of one)."""
    platoons: list[Platoon] = []
    prev: str | None = None
    for cls, pid in zip(classes, platoon_ids):
        if cls == "hdv":
            platoons.append(Platoon(1, cav=False))
            prev = None
        elif prev is not None and pid == prev and pid != "":
            platoons[-1] = Platoon(platoons[-1].size + 1, cav=True)
        else:
            platoons.append(Platoon(1, cav=True))
            prev = pid if pid != "" else None
    if not platoons:
        raise ValueError(f"{where}: no vehicles")
    return Arrangement(tuple(platoons))


_ROW_KEYS = ("class", "platoon")


def load_ring(path: str | Path, hdv: VehicleClass | None = None, cav: VehicleClass | None = None,
              seed: int = 0, vehicles: int | None = None) -> VehicleRing:
    """A ring from a TOML or CSV file (read as data: nothing is evaluated).

    TOML: an optional ``arrangement = "6x15,1x30"``, class tables ``[hdv]`` and ``[cav]`` (``base``
    and parameter values, numbers or strings like ``"U(0.5,0.7)"``), and optional per-vehicle
    rows ``[[vehicle]]``, front to back, with ``class`` (``"hdv"`` or ``"cav"``), ``platoon``
    (consecutive CAVs with the same id form a platoon) and values. CSV: one row per vehicle,
    front to back, columns ``class``, ``platoon`` and parameter names (empty cell: the class's
    value; a distribution is quoted, ``"U(0.5,0.7)"``, for its comma).

    Parameters
    ----------
    path : str or Path
    hdv, cav : VehicleClass, optional
        Class defaults the file's class tables extend (e.g. from the command line).
    seed : int
    vehicles : int, optional
        The number of vehicles the ring must have.

    Raises
    ------
    ValueError
        In one line naming the file and the problem: an unknown key or column, a malformed value,
        a wrong number of vehicles.
    """
    path = Path(path)
    where = f"ring file {path.name}"
    hdv = hdv or VehicleClass()
    cav = cav or VehicleClass()
    try:
        if path.suffix.lower() == ".toml":
            with open(path, "rb") as fh:
                spec = tomllib.load(fh)
            unknown = sorted(set(spec) - {"arrangement", "hdv", "cav", "vehicle"})
            if unknown:
                raise ValueError(f"unknown key {unknown[0]!r} (expected arrangement, hdv, cav, vehicle)")
            classes = _toml_classes(spec, path, hdv, cav)
            rows_in = spec.get("vehicle")
            arrangement = spec.get("arrangement")
            if rows_in is None:
                if arrangement is None:
                    raise ValueError("give an arrangement or [[vehicle]] rows")
                if not isinstance(arrangement, str):
                    raise ValueError("arrangement must be a string such as '6x15,1x30'")
                ring = VehicleRing(parse_arrangement(arrangement), classes["hdv"], classes["cav"], seed)
            else:
                if not isinstance(rows_in, list) or not all(isinstance(r, dict) for r in rows_in):
                    raise ValueError("[[vehicle]] must be an array of tables")
                ring = _ring_from_rows(rows_in, classes["hdv"], classes["cav"], seed, arrangement, where)
        elif path.suffix.lower() == ".csv":
            with open(path, newline="") as fh:
                reader = csv.DictReader(fh)
                rows = [dict(r) for r in reader]
                if reader.fieldnames is None or "class" not in reader.fieldnames:
                    raise ValueError("the header must name a column 'class' (hdv or cav)")
            ring = _ring_from_rows(rows, hdv, cav, seed, None, where)
        else:
            raise ValueError("expected a .toml or .csv file")
    except OSError as exc:
        raise ValueError(f"{where}: cannot read it ({exc.strerror or exc})") from None
    except ValueError as exc:
        msg = " ".join(str(exc).split())
        raise ValueError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    if vehicles is not None and ring.size != vehicles:
        raise ValueError(f"{where} has {ring.size} vehicles, expected {vehicles} (--ring-vehicles)")
    return ring


def _toml_classes(spec: dict[str, Any], path: Path, hdv: VehicleClass, cav: VehicleClass) -> dict[str, VehicleClass]:
    """The ``[hdv]`` and ``[cav]`` tables of a TOML ring file, extending ``hdv`` and ``cav``."""
    classes = {"hdv": hdv, "cav": cav}
    for name in ("hdv", "cav"):
        table = spec.get(name, {})
        if not isinstance(table, dict):
            raise ValueError(f"[{name}] must be a table")
        base = table.get("base", classes[name].base)
        if not isinstance(base, str):
            raise ValueError(f"[{name}] base must be a string")
        if base != classes[name].base and not Path(base).is_absolute() and base.endswith((".toml", ".py")):
            base = str(path.parent / base)
        vals = dict(classes[name].values)
        vals.update({k: parse_value(v) for k, v in table.items() if k != "base"})
        classes[name] = VehicleClass(base, vals, classes[name].base_params, classes[name].ovf)
    return classes


def load_classes(path: str | Path, hdv: VehicleClass | None = None,
                 cav: VehicleClass | None = None) -> tuple[VehicleClass, VehicleClass]:
    """The two classes of a TOML ring file that has only ``[hdv]`` and ``[cav]`` tables (for
    studies that draw their own rings, e.g. ``platoon-penetration --ring``).

    Raises
    ------
    ValueError
        In one line: not a TOML file, an unknown key, or vehicles or an arrangement given (the
        study places the vehicles itself).
    """
    path = Path(path)
    where = f"ring file {path.name}"
    try:
        if path.suffix.lower() != ".toml":
            raise ValueError("a study that draws its own rings reads the classes of a TOML file "
                             "([hdv] and [cav] tables)")
        with open(path, "rb") as fh:
            spec = tomllib.load(fh)
        unknown = sorted(set(spec) - {"hdv", "cav"})
        if unknown:
            raise ValueError(f"{unknown[0]!r} is not for a study that draws its own rings "
                             "(expected only [hdv] and [cav] tables)")
        classes = _toml_classes(spec, path, hdv or VehicleClass(), cav or VehicleClass())
    except OSError as exc:
        raise ValueError(f"{where}: cannot read it ({exc.strerror or exc})") from None
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        msg = " ".join(str(exc).split())
        raise ValueError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    return classes["hdv"], classes["cav"]


def _ring_from_rows(rows: list[dict[str, Any]], hdv: VehicleClass, cav: VehicleClass, seed: int,
                    arrangement: Any, where: str) -> VehicleRing:
    classes, pids, values = [], [], []
    known = {"a", *_law_parameters(hdv.base), *_law_parameters(cav.base), *DELAYS}
    for k, row in enumerate(rows, start=1):
        cls = str(row.get("class", "")).strip().lower()
        if cls not in ("hdv", "cav"):
            raise ValueError(f"vehicle {k}: class must be 'hdv' or 'cav', got {row.get('class')!r}")
        law = (hdv if cls == "hdv" else cav).base
        allowed = {"a", *_law_parameters(law), *(DELAYS if cls == "cav" else ("reaction_delay",))}
        vals: dict[str, float | Distribution] = {}
        for key, val in row.items():
            if key in _ROW_KEYS:
                continue
            if key not in known:
                raise ValueError(f"unknown column {key!r} (expected class, platoon, {', '.join(sorted(known))})")
            if val is None or (isinstance(val, str) and not val.strip()):
                continue  # the class's value (a column of the other class's law stays empty here)
            if key not in allowed:
                raise ValueError(f"vehicle {k}: a {cls.upper()} with law {law!r} has no parameter {key!r} "
                                 f"(its parameters: {', '.join(sorted(allowed))})")
            vals[key] = parse_value(val if not isinstance(val, str) else val.strip())
        classes.append(cls)
        pids.append(str(row.get("platoon", "") or "").strip())
        values.append(vals)
    arr = _platoons_from_classes(classes, pids, where)
    if arrangement is not None and parse_arrangement(str(arrangement)) != arr:
        raise ValueError(f"the [[vehicle]] rows make the arrangement {arr.label}, not {arrangement}")
    return VehicleRing(arr, hdv, cav, seed, tuple(values))


def vehicle_ring(arrangement: Arrangement | None, base: str = "ovm", base_params: Sequence[str] = (),
                 ovf: tuple[float, float, float] | None = None, hdv_params: Sequence[str] = (),
                 cav_params: Sequence[str] = (), hdv_base: str | None = None, cav_base: str | None = None,
                 ring: str | Path | None = None, seed: int = 0, vehicles: int | None = None) -> VehicleRing | None:
    """The heterogeneous ring the command-line options describe, or ``None`` when they
    describe none (every vehicle with the base law and its parameters).

    Parameters
    ----------
    arrangement : Arrangement or None
        The cell (``--N``/``--arrangement``); ignored with a ring file.
    base, base_params, ovf
        ``--base``, ``--base-param`` and ``--ovf`` (shared by both classes).
    hdv_params, cav_params : sequence of str
        ``--hdv-param`` and ``--cav-param`` items, ``NAME=VALUE`` (a value may be a distribution).
    hdv_base, cav_base : str, optional
        ``--hdv-base`` and ``--cav-base`` (default ``base``).
    ring : path, optional
        ``--ring``: a ring file (:func:`load_ring`).
    seed : int
        ``--seed`` of the draws.
    vehicles : int, optional
        The number of vehicles a ring file must have.

    Examples
    --------
    >>> vehicle_ring(parse_arrangement("4"), hdv_params=[]) is None
    True
    >>> vehicle_ring(parse_arrangement("2,1"), cav_params=["a=1.2"]).given_a.tolist()
    [0.6, 1.2, 1.2]
    """
    hdv = VehicleClass(hdv_base or base, parse_class_params(hdv_params, "--hdv-param"), tuple(base_params), ovf)
    cav = VehicleClass(cav_base or base, parse_class_params(cav_params, "--cav-param"), tuple(base_params), ovf)
    if ring is not None:
        return load_ring(ring, hdv, cav, seed, vehicles)
    if not (hdv_params or cav_params or hdv_base or cav_base) or arrangement is None:
        return None
    return VehicleRing(arrangement, hdv, cav, seed)


@dataclass(frozen=True)
class VehicleSpec:
    """Heterogeneous vehicles as the command line gives them (:func:`~stability.vehicles.vehicle_ring`), for sweeps
    (``platoon-sweep``): the items, kept as text, so that each point builds its own ring.

    Parameters
    ----------
    base : str
        ``--base`` (each class's law unless ``hdv_base``/``cav_base``).
    base_params : tuple of str
        ``--base-param`` items.
    ovf : (h_s, h_f, v_f), optional
        ``--ovf``.
    hdv_params, cav_params : tuple of str
        ``--hdv-param`` and ``--cav-param`` items (a value may be a distribution).
    hdv_base, cav_base : str, optional
    ring_file : str, optional
        ``--ring``: a ring file (it gives the arrangement).
    """

    base: str = "ovm"
    base_params: tuple[str, ...] = ()
    ovf: tuple[float, float, float] | None = None
    hdv_params: tuple[str, ...] = ()
    cav_params: tuple[str, ...] = ()
    hdv_base: str | None = None
    cav_base: str | None = None
    ring_file: str | None = None

    @property
    def given(self) -> bool:
        """Whether any heterogeneous option is set."""
        return bool(self.hdv_params or self.cav_params or self.hdv_base or self.cav_base or self.ring_file)

    def describe(self) -> str:
        """One line (the sweep's identity and attributes)."""
        parts = [f"{k}={v}" for k, v in (("hdv_params", self.hdv_params), ("cav_params", self.cav_params),
                                         ("hdv_base", self.hdv_base), ("cav_base", self.cav_base),
                                         ("ring", self.ring_file)) if v]
        return "; ".join(parts)

    def ring(self, cell: Arrangement | None, seed: int = 0) -> VehicleRing | None:
        """The ring of one point (``None``: no heterogeneous option given); a ring file gives
        its own arrangement (``cell`` is then not read)."""
        return vehicle_ring(cell, self.base, self.base_params, self.ovf, self.hdv_params, self.cav_params,
                            self.hdv_base, self.cav_base, self.ring_file, int(seed))
