"""The platoon model's parameters as sweep parameters, shared by the stability and simulation sweeps.

A point of a sweep over the platoon model names its cell (``N`` identical CAV platoons, or an
``arrangement``) and its model (``connection``, ``p``, ``delay``, ``delay_bwd``,
``delay_target``, ``reaction_delay``): :data:`MODEL_PARAMETERS` declares them
(:class:`~stability.sweeps.grid.Parameter` objects: types, defaults, units, bounds), and
:func:`build_model` and :func:`build_cell` turn a point's values into the
:class:`~stability.platoon.PlatoonModel` and :class:`~stability.arrangement.Arrangement`.
:func:`check_model_effects` refuses a model option given explicitly that has no effect at any
point of a grid (:func:`unused_model_options` says which options act on a ring).

:class:`PlatoonSweepTask` puts these together for a :class:`~stability.sweeps.task.SweepTask`
over the platoon model: the base car-following law, the ``N``/``arrangement`` choice among the
defaults, canonical arrangement spellings, the model checks, and one model object per distinct
parameter set. :class:`stability.sweep_stability.StabilityTask` and
:class:`simulate.sweep.SimulationTask` derive from it.

Examples
--------
>>> pt = {"connection": "twoway", "p": 0.3, "delay": 0.5, "delay_bwd": None,
...       "delay_target": "headway", "reaction_delay": 0.0, "arrangement": "6,1,1"}
>>> build_model(pt, ovm()).tau_b, build_cell(pt).label
(0.5, '6,1,1')
>>> sorted(MODEL_PARAMETERS) == sorted(MODEL_KEYS + ("N", "arrangement"))
True
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterable, Mapping
from dataclasses import dataclass, field
from itertools import islice, product
from typing import Any, ClassVar, TypeVar

from .arrangement import Arrangement, parse_arrangement
from .base import CarFollowingModel, ovm
from .options import OPTIONS
from .platoon import PlatoonModel
from .sweeps.grid import Axis, Grid, Parameter
from .sweeps.task import SweepTask
from .symbols import p as p_sym, tau_b, tau_f

__all__ = ["schema_parameter", "MODEL_PARAMETERS", "MODEL_KEYS", "model_key", "build_model", "build_cell",
           "grid_cells", "canonical_arrangements", "cell_defaults", "unused_model_options",
           "explicit_parameters", "check_model_effects", "PlatoonSweepTask"]

def schema_parameter(option: str, kind: type, name: str | None = None, **kw: Any) -> Parameter:
    """A sweep :class:`~stability.sweeps.Parameter` for parameter ``option`` of the schema
    (:data:`stability.options.OPTIONS`): its default, units, long name, choices and lower bound
    come from there (the same as every command's); ``name`` renames it in the grid, ``kw`` sets
    the rest (``sweepable``, ``none``) or overrides.

    Examples
    --------
    >>> p = schema_parameter("delay", float)
    >>> p.default, p.units, p.long_name, p.minimum
    (0.0, 's', 'forward communication delay tau_f', 0.0)
    """
    opt = OPTIONS[option]
    units = opt.units if opt.units is not None or kind is str or kind is bool else "1"
    fields = {"default": opt.default, "units": units, "long_name": opt.long_name, "choices": opt.choices,
              "minimum": opt.minimum, "exclusive": opt.exclusive}
    fields.update(kw)
    return Parameter(name or option, kind, **fields)


#: Parameters of the platoon model, shared by the stability and the simulation sweeps.
MODEL_PARAMETERS: dict[str, Parameter] = {
    p.name: p for p in [
        schema_parameter("N", int),
        schema_parameter("arrangement", str, none="uniform platoons of N"),
        schema_parameter("model", str, "connection"),
        schema_parameter("p", float),
        schema_parameter("delay", float),
        schema_parameter("delay_bwd", float, none="same as delay"),
        schema_parameter("delay_target", str, sweepable=False),
        schema_parameter("reaction_delay", float),
    ]
}

#: The parameters that make up a :class:`~stability.platoon.PlatoonModel` (besides its base law).
MODEL_KEYS = ("connection", "p", "delay", "delay_bwd", "delay_target", "reaction_delay")

#: Cached objects per task (a worker may see many chunks: the caches are bounded).
_CACHE_LIMIT = 4096

T = TypeVar("T")


def model_key(values: Mapping[str, Any]) -> tuple[Any, ...]:
    """The model parameters of a point, in :data:`MODEL_KEYS` order (a cache key).

    Examples
    --------
    >>> model_key({"connection": "none", "p": 0.3, "delay": 0.0, "delay_bwd": None,
    ...            "delay_target": "headway", "reaction_delay": 0.0, "h": 22.0})
    ('model', 'none', 0.3, 0.0, None, 'headway', 0.0)
    """
    return ("model", *(values[k] for k in MODEL_KEYS))


def _cached(cache: dict[Any, Any] | None, key: Hashable, build: Callable[[], T]) -> T:
    if cache is None:
        return build()
    if key not in cache:
        if len(cache) >= _CACHE_LIMIT:
            cache.clear()
        cache[key] = build()
    return cache[key]


def build_model(values: Mapping[str, Any], base: CarFollowingModel | None = None,
                cache: dict[Any, Any] | None = None) -> PlatoonModel:
    """The :class:`~stability.platoon.PlatoonModel` of a point's values (every key of
    :data:`MODEL_KEYS`), on the base law ``base`` (default: the OVM).

    With a ``cache`` (of one base law), one model object per distinct parameter set: the engine
    and the simulator cache their work by the model object.
    """
    return _cached(cache, model_key(values), lambda: PlatoonModel(
        values["connection"], base=base if base is not None else ovm(), p=values["p"],
        delay=values["delay"], delay_bwd=values["delay_bwd"], delay_target=values["delay_target"],
        reaction_delay=values["reaction_delay"]))


def build_cell(values: Mapping[str, Any], cache: dict[Any, Any] | None = None) -> Arrangement:
    """The cell of a point: its ``arrangement`` if given, else ``N`` identical CAV platoons.

    Examples
    --------
    >>> build_cell({"N": 3}).label, build_cell({"arrangement": "[4, 1]"}).label
    ('3', '4,1')
    """
    spec = values.get("arrangement")
    return _cached(cache, ("arr", spec, values.get("N")), lambda: (
        parse_arrangement(spec) if spec is not None else Arrangement.uniform(values["N"])))


def grid_cells(grid: Grid) -> list[Arrangement]:
    """Every cell of a grid (its arrangements and its uniform ``N`` cells), each parsed:
    ``ValueError`` for a malformed arrangement."""
    cells = [parse_arrangement(spec) for spec in grid.values_of("arrangement") if spec is not None]
    cells += [Arrangement.uniform(n) for n in grid.values_of("N") if n is not None]
    return cells


def canonical_arrangements(grid: Grid) -> Grid:
    """The grid with its arrangements in their canonical spelling (``"[6,1,1]"`` -> ``"6,1,1"``).

    Examples
    --------
    >>> canonical_arrangements(Grid.of(arrangement=["[3]", "2, 1"])).values_of("arrangement")
    ['3', '2,1']
    """
    axes = tuple(Axis(ax.name, tuple(parse_arrangement(v).label for v in ax.values))
                 if ax.name == "arrangement" else ax for ax in grid.axes)
    fixed = tuple((k, parse_arrangement(v).label if k == "arrangement" and v is not None else v)
                  for k, v in grid.fixed)
    return Grid(axes, fixed)


def cell_defaults(defaults: Mapping[str, Any], given: set[str]) -> dict[str, Any]:
    """``defaults`` (of the parameters not ``given``) without the unused one of ``N`` /
    ``arrangement``: a grid gives one or the other (``ValueError`` for both).

    Examples
    --------
    >>> sorted(cell_defaults({"N": 4, "p": 0.3}, {"arrangement"}))
    ['p']
    >>> sorted(cell_defaults({"N": 4, "arrangement": None, "p": 0.3}, set()))
    ['N', 'p']
    """
    if "N" in given and "arrangement" in given:
        raise ValueError("give either N or arrangement, not both")
    out = dict(defaults)
    out.pop("arrangement" if "arrangement" not in given else "N", None)
    return out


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


def explicit_parameters(grid: Grid, given: set[str],
                        parameters: Mapping[str, Parameter] = MODEL_PARAMETERS) -> set[str]:
    """The parameters of ``given`` that are axes of ``grid`` or fixed at a value other than
    their default in ``parameters`` (a name ``parameters`` does not know counts as explicit).

    Examples
    --------
    >>> sorted(explicit_parameters(Grid.of(p=0.3, delay=[0.0, 0.5], N=6), {"p", "delay", "N"}))
    ['N', 'delay']
    """
    fixed = grid.fixed_dict
    out = set()
    for name in given:
        p = parameters.get(name)
        if name in grid.names or p is None or fixed.get(name, p.default) != p.default:
            out.add(name)
    return out


def check_model_effects(grid: Grid, given: set[str], noise_kinds: Iterable[str] = ("none",),
                        parameters: Mapping[str, Parameter] = MODEL_PARAMETERS) -> None:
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
    parameters : mapping of str to Parameter
        The task's parameters, for their defaults (:func:`explicit_parameters`).

    Raises
    ------
    ValueError
        ``"p: no effect at any point of the sweep (only the two-way connection uses p)"`` and
        the like (see :func:`unused_model_options`).

    Examples
    --------
    >>> g = Grid.of(connection=["none", "front"], N=4, p=0.5, delay=0.0, delay_bwd=None,
    ...             delay_target="headway")
    >>> check_model_effects(g, {"connection", "p"})
    Traceback (most recent call last):
    ...
    ValueError: p: no effect at any point of the sweep (only the two-way connection uses p)
    """
    given = explicit_parameters(grid, given, parameters)
    names: list[str] = [n for n in ("p", "delay", "delay_bwd", "delay_target") if n in given]
    kinds = set(noise_kinds)
    if "delay_noise" in given and kinds != {"none"}:
        names.append("delay_noise")
    if not names:
        return
    cells = grid_cells(grid)
    combos = product(grid.values_of("connection"), cells, grid.values_of("delay"),
                     grid.values_of("delay_bwd"), sorted(kinds))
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


@dataclass(eq=False)
class PlatoonSweepTask(SweepTask):
    """A sweep task over the platoon model: what the stability and the simulation tasks share.

    Subclasses add their own parameters to :data:`MODEL_PARAMETERS` and implement
    :meth:`~stability.sweeps.task.SweepTask.variables` and
    :meth:`~stability.sweeps.task.SweepTask.evaluate`, building each point's model and cell
    with :meth:`model` and :meth:`cell`.

    Parameters
    ----------
    base : CarFollowingModel, optional
        The base car-following law of every vehicle (default: the OVM with the paper's cosine
        OVF); fixed for a sweep and recorded in its key and attributes. It pickles without its
        compiled caches (``CarFollowingModel.__reduce__``): a worker builds them itself, as the
        simulator needs their source for its kernel cache.

    Examples
    --------
    >>> class Sizes(PlatoonSweepTask):
    ...     kind = "sizes"
    ...     parameters = MODEL_PARAMETERS
    >>> t = Sizes()
    >>> g = t.prepare(Grid.of(arrangement=["[3]", "2,1"], connection="none"))
    >>> [t.cell(pt).size for pt in g.points(range(g.size))], t.base.name
    ([3, 3], 'OVM')
    >>> t.prepare(Grid.of(connection="none", p=0.5))
    Traceback (most recent call last):
    ...
    ValueError: p: no effect at any point of the sweep (only the two-way connection uses p)
    """

    base: CarFollowingModel = field(default_factory=ovm)
    _cache: dict[Any, Any] = field(default_factory=dict, init=False, repr=False)

    parameters: ClassVar[Mapping[str, Parameter]] = MODEL_PARAMETERS

    def __post_init__(self) -> None:
        if self.base is None:  # (``base=None`` asks for the default too)
            self.base = ovm()

    def defaults(self, given: set[str]) -> dict[str, Any]:
        """Every default except the unused one of ``N`` / ``arrangement``
        (:func:`~stability.model_parameters.cell_defaults`)."""
        return cell_defaults(super().defaults(given), given)

    def noise_kinds(self, grid: Grid) -> list[str]:
        """The delay-noise kinds of a prepared grid (``["none"]``: constant delays)."""
        return ["none"]

    def prepare(self, grid: Grid) -> Grid:
        """The grid validated and completed, arrangements in their canonical spelling; refuses
        model options without effect at every point
        (:func:`~stability.model_parameters.check_model_effects`)."""
        given = grid.given()
        out = super().prepare(canonical_arrangements(grid) if "arrangement" in given else grid)
        check_model_effects(out, given, self.noise_kinds(out), self.parameters)
        return out

    def identity(self) -> dict[str, Any]:
        """The base law (its name and equations)."""
        return {"base": self.base.name, "law": repr(self.base.law)}

    def attrs(self, grid: Grid) -> dict[str, Any]:
        """``base_model`` and ``base_law``."""
        return {"base_model": self.base.name, "base_law": str(self.base.law)}

    def model(self, values: Mapping[str, Any]) -> PlatoonModel:
        """The model of a point (one object per distinct parameter set)."""
        return build_model(values, self.base, self._cache)

    def cell(self, values: Mapping[str, Any]) -> Arrangement:
        """The cell of a point."""
        return build_cell(values, self._cache)

    def cached(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """``build()``, kept under ``key`` in the task's bounded cache (dropped when pickled)."""
        return _cached(self._cache, key, build)
