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

With heterogeneous vehicles (``vehicle_spec``: ``--hdv-param``, ``--cav-param``, ``--hdv-base``,
``--cav-base``, ``--ring``, drawn with ``seed``) both run on the ring the same options give
``stabmap``, ``a`` being the scanned parameter (``scan``: ``a``, ``cav.a`` or ``hdv.a``).

Both are exactly what direct calls return (each point is computed on its own, so no result
depends on which other points share its chunk). ``stable`` and the sign of ``growth_rate`` agree
except within rounding of a boundary, and, on the continuum, where the instability sits between
the sampled mode angles (``stable`` includes the exact limit ``theta -> 0+``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .arrangement import Arrangement
from .base import CarFollowingModel, ovm
from .delays import DelayMethod
from .linear import LinearRing
from .maps import StabilityPoint, continuum_modes, stability_map
from .model_parameters import MODEL_PARAMETERS, PlatoonSweepTask, grid_cells, model_key, schema_parameter
from .platoon import PlatoonModel
from .roots import rightmost_root, ring_modes
from .sweeps import Grid, Parameter, SweepRun, Variable, run_sweep
from .vehicles import SCANS, VehicleRing, VehicleSpec

__all__ = ["StabilityTask", "stability_sweep"]

_PARAMETERS: dict[str, Parameter] = {
    **MODEL_PARAMETERS,
    "h": schema_parameter("h", float),
    "a": schema_parameter("a", float, default=None, none="not given (intervals only)"),
    "ring_vehicles": schema_parameter("ring_vehicles", int, none="continuum (infinitely long road)"),
    "a_max": schema_parameter("a_max", float, sweepable=False),
    "method": schema_parameter("delay_method", str, "method"),
    "theta_points": schema_parameter("theta_points", int, sweepable=False),
}


@dataclass(eq=False)
class StabilityTask(PlatoonSweepTask):
    """The stability engine at each point of a grid.

    Parameters
    ----------
    base : CarFollowingModel, optional
        The base car-following law of every vehicle (default: the OVM with the paper's cosine
        OVF); fixed for a sweep and recorded in its key and attributes.
    growth_rate : bool
        Also compute the rightmost root at the point's ``a`` (the costly part with delays).
    vehicle_spec : VehicleSpec, optional
        Heterogeneous vehicles, as the command line gives them; part of the sweep's identity.
    scan : {"a", "cav.a", "hdv.a"}
        What ``a`` sets with ``vehicle_spec`` (:meth:`.VehicleRing.sensitivities`).
    seed : int
        Seed of the per-vehicle draws.

    Sweep parameters (:class:`~stability.sweeps.grid.Grid` names): ``N`` or ``arrangement``,
    ``connection``, ``p``, ``delay``, ``delay_bwd`` (default: equal to ``delay``),
    ``reaction_delay``, ``h``, ``a`` (optional), ``ring_vehicles`` (default: the continuum),
    ``method``; fixed only: ``delay_target``, ``a_max``, ``theta_points``. A model option
    given explicitly must act at some point of the grid
    (:func:`~stability.model_parameters.check_model_effects`).

    Examples
    --------
    >>> task = StabilityTask()
    >>> g = task.prepare(Grid.of(connection="none", N=[2, 3], h=22.0))
    >>> [v.name for v in task.variables(g)][:3]
    ['V_prime', 'critical_a', 'n_intervals']
    """

    growth_rate: bool = True
    vehicle_spec: VehicleSpec | None = None
    scan: str = "a"
    seed: int = 0

    kind: ClassVar[str] = "stability"
    parameters: ClassVar[dict[str, Parameter]] = _PARAMETERS
    chunk_cap: ClassVar[int] = 4
    unit: ClassVar[str] = "points"

    # -- grid -----------------------------------------------------------------------------------
    def check(self, grid: Grid) -> None:
        if self.scan not in SCANS:
            raise ValueError(f"unknown scan {self.scan!r}: expected one of {', '.join(SCANS)}")
        if self.scan != "a" and self.vehicle_spec is None:
            raise ValueError(f"--scan {self.scan} needs CAV and HDV classes (--hdv-param, --cav-param, "
                             "--hdv-base, --cav-base or --ring)")
        cells = grid_cells(grid)
        if self.vehicle_spec is not None and self.vehicle_spec.ring_file is not None:
            cells = [self._file_ring().arrangement]
        if self.vehicle_spec is not None:
            for cell in cells:
                ring = self.vehicle_spec.ring(cell, self.seed)
                if ring is not None:
                    ring.sensitivities(self.scan, 1.0)  # refuses a scan of a class the ring lacks
                    if (ring.random or ring.rows is not None) and None in grid.values_of("ring_vehicles"):
                        raise ValueError("a ring whose vehicles are drawn or given one by one needs a "
                                         "finite ring (--ring-vehicles M)")
        for spec in grid.values_of("method"):
            DelayMethod.parse(spec)
        a_max = grid.fixed_dict["a_max"]
        for a in grid.values_of("a"):
            if a is not None and a > a_max:
                raise ValueError(f"a {a:g}: expected 0 < a <= a_max = {a_max:g} 1/s")
        for M in grid.values_of("ring_vehicles"):
            for cell in cells:
                if M is not None and M % cell.size:
                    raise ValueError(f"ring_vehicles {M}: expected a multiple of the cell size "
                                     f"{cell.size} of arrangement {cell.label!r}")
        if self.base.ovf is not None:
            lo, hi = self.base.ovf.sensitive_range
            for h in grid.values_of("h"):
                if not math.isfinite(h):  # (coerce refuses these; a direct call may not)
                    raise ValueError(f"h {h!r}: expected a finite number")
                if not self.base.slope(h) > 1e-9:
                    raise ValueError(f"h {h:g}: expected {lo:g} < h < {hi:g} m (V'(h) = 0 there: the "
                                     "OVF is flat, the equilibrium degenerate)")

    def identity(self) -> dict[str, Any]:
        out = {**super().identity(), "growth_rate": self.growth_rate}
        if self.vehicle_spec is not None:
            out.update(vehicles=self.vehicle_spec.describe(), scan=self.scan, seed=int(self.seed))
        return out

    def attrs(self, grid: Grid) -> dict[str, Any]:
        out = super().attrs(grid)
        if self.vehicle_spec is not None:
            out.update(vehicles=self.vehicle_spec.describe(), scan=self.scan, vehicle_seed=int(self.seed))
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
    def _file_ring(self) -> VehicleRing:
        spec = self.vehicle_spec
        assert spec is not None and spec.ring_file is not None
        ring: VehicleRing = self.cached(("vehicles", None), lambda: spec.ring(None, self.seed))
        return ring

    def _vehicles(self, cell: Arrangement) -> VehicleRing | None:
        spec = self.vehicle_spec
        if spec is not None and spec.ring_file is not None:
            return self._file_ring()
        return None if spec is None else self.cached(("vehicles", cell), lambda: spec.ring(cell, self.seed))

    def cell(self, values: Any) -> Arrangement:
        """The cell of a point (a ring file's own arrangement when one is given)."""
        if self.vehicle_spec is not None and self.vehicle_spec.ring_file is not None:
            return self._file_ring().arrangement
        return super().cell(values)

    def _point(self, pt: dict[str, Any]) -> tuple[PlatoonModel, Arrangement, StabilityPoint]:
        model, cell = self.model(pt), self.cell(pt)
        key = ("map", model_key(pt), cell, pt["h"], pt["ring_vehicles"], pt["a_max"], pt["method"],
               pt["theta_points"])
        vehicles = self._vehicles(cell)
        # a point differing only in a reuses the intervals
        point = self.cached(key, lambda: stability_map(
            model, cell, delays=[pt["delay"]], delay_bwd=pt["delay_bwd"], headways=[pt["h"]],
            ring_vehicles=pt["ring_vehicles"], a_max=pt["a_max"], method=pt["method"],
            theta_points=pt["theta_points"], vehicles=vehicles, scan=self.scan).curves[0].points[0])
        return model, cell, point

    def _ring(self, pt: dict[str, Any], model: PlatoonModel, cell: Arrangement) -> tuple[LinearRing, int]:
        """The point's linear ring and its number of cells (a drawn ring is taken whole, as by
        :func:`~stability.maps.stability_map`)."""
        M = pt["ring_vehicles"]
        vehicles = self._vehicles(cell)
        if vehicles is not None and (vehicles.random or vehicles.rows is not None):
            vehicles = vehicles.repeated(M // cell.size)
            cell = vehicles.arrangement
        ring = self.cached(("ring", model_key(pt), cell), lambda: LinearRing(model, cell, vehicles, self.scan))
        return ring, (0 if M is None else M // cell.size)

    def evaluate(self, grid: Grid, indices: Iterable[int]) -> dict[str, np.ndarray]:
        names = [v.name for v in self.variables(grid)]
        rows: dict[str, list] = {n: [] for n in names}
        for pt in grid.points(indices):
            model, cell, sp = self._point(pt)
            rows["V_prime"].append(np.nan if sp.slope is None else sp.slope)
            if "critical_a" in rows:
                crit = sp.critical_a
                rows["critical_a"].append(np.nan if crit is None else crit)
                rows["n_intervals"].append(len(sp.stable_a))
                ends = sp.stable_a.to_array()  # (lo, hi) per interval, hi = a_max for the open end
                rows["stable_lo"].append(ends[:, 0].tolist())
                rows["stable_hi"].append(ends[:, 1].tolist())
                rows["unstable_roots_at_a_max"].append(sp.unstable_at_a_max)
                rows["theorem"].append(np.nan if sp.theorem is None else sp.theorem)
                rows["longwave"].append(np.nan if sp.longwave is None else sp.longwave)
            a = pt["a"]
            if "stable" in rows:
                rows["stable"].append(sp.stable_a.contains(a))
            if "growth_rate" in rows:
                ring, cells = self._ring(pt, model, cell)
                modes = continuum_modes(pt["theta_points"]) if cells == 0 else ring_modes(cells)
                rr = rightmost_root(ring, pt["h"], a, modes, pt["method"])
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
                    vehicle_spec: VehicleSpec | None = None, scan: str = "a", seed: int = 0,
                    chunk: int | None = None, workers: int | None = None, scheduler=None,
                    progress=None, on_chunk=None, fresh: bool = False, **params: Any) -> SweepRun:
    """Run a stability sweep: ``params`` are the grid (lists are axes, scalars fixed values).

    See :class:`StabilityTask` for the parameters and :func:`stability.sweeps.runner.run_sweep`
    for the other arguments.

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
    task = StabilityTask(base=ovm() if base is None else base, growth_rate=growth_rate,
                         vehicle_spec=vehicle_spec, scan=scan, seed=seed)
    return run_sweep(task, Grid.of(**params), out, chunk=chunk, workers=workers, scheduler=scheduler,
                     progress=progress, on_chunk=on_chunk, fresh=fresh)
