"""A sweep's result: the stored chunks assembled into an :class:`xarray.Dataset`, and NetCDF.

The Dataset has one dimension per axis, with coordinates and variables carrying ``units`` and
``long_name`` (CF conventions), and the fixed parameters in ``attrs`` (``None`` written as what
it means, booleans as ``"true"``/``"false"``, their units in ``fixed_units``). It is written
with ``engine="h5netcdf"``, atomically (:func:`stability.io.atomic_output`). ``xarray`` and
``h5netcdf`` are imported only here, when needed.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..io import atomic_output
from .grid import Grid, Parameter, Variable
from .protocols import Store
from .store import software
from .task import SweepTask

__all__ = ["assemble_dataset", "write_netcdf", "NETCDF_SUFFIXES"]

#: File names a sweep's NetCDF output may have.
NETCDF_SUFFIXES = (".nc", ".nc4", ".h5")


def _attr_value(p: Parameter | None, val: Any) -> Any:
    if val is None:
        return p.none if p is not None and p.none else "none"
    if isinstance(val, bool):
        return "true" if val else "false"
    return val


def assemble_dataset(task: SweepTask, grid: Grid, variables: Sequence[Variable], store: Store,
                     key: str) -> Any:
    """The :class:`xarray.Dataset` of a sweep from its stored chunks.

    One dimension per axis (with the parameter's ``units`` and ``long_name``), one variable per
    task variable (a variable with ``extra`` gets that trailing dimension, as wide as its widest
    chunk, padded with NaN), the fixed parameters and the task's :meth:`~stability.sweeps.task.SweepTask.attrs`
    in ``attrs``.

    Raises
    ------
    RuntimeError
        Some point of the grid is not in the store.
    """
    import xarray as xr  # deferred: importing xarray costs about half a second

    total, shape = grid.size, grid.shape
    have = np.zeros(total, dtype=bool)
    parts = list(store.chunks())
    widths = {v.extra: 1 for v in variables if v.extra}
    for d in parts:
        for v in variables:
            if v.extra and v.name in d:
                widths[v.extra] = max(widths[v.extra], d[v.name].shape[1] if d[v.name].ndim == 2 else 1)
    arrays: dict[str, np.ndarray] = {}
    for v in variables:
        extra = (widths[v.extra],) if v.extra else ()
        fill = np.nan if np.dtype(v.dtype).kind == "f" else 0
        arrays[v.name] = np.full((total, *extra), fill, dtype=v.dtype)
    for d in parts:
        idx = d["index"]
        have[idx] = True
        for v in variables:
            val = d[v.name]
            if v.extra:
                arrays[v.name][idx, : val.shape[1]] = val
            else:
                arrays[v.name][idx] = val
    if not have.all():
        raise RuntimeError(f"{int((~have).sum())} of {total} points are missing from the store")
    coords: dict[str, Any] = {}
    for ax in grid.axes:
        p = task.parameters[ax.name]
        vals = np.array(ax.values, dtype=object) if p.kind is str else np.array(ax.values)
        coords[ax.name] = (ax.name, vals, _cf_attrs(p.units, p.long_name))
    for dim, width in widths.items():
        coords[dim] = (dim, np.arange(width), {"long_name": f"{dim} number"})
    data_vars = {}
    for v in variables:
        dims = grid.names + ((v.extra,) if v.extra else ())
        arr = arrays[v.name].reshape(shape + arrays[v.name].shape[1:])
        data_vars[v.name] = (dims, arr, _cf_attrs(v.units, v.long_name))
    attrs: dict[str, Any] = {
        "title": f"platoon-sweep {task.kind}",
        "sweep_kind": task.kind,
        "sweep_key": key,
        "software": software(),
        "point_order": "C order over the dimensions (the last varies fastest)",
    }
    units = []
    for name, val in grid.fixed:
        param = task.parameters.get(name)
        attrs[name] = _attr_value(param, val)
        if param is not None and param.units and param.units != "1" and val is not None:
            units.append(f"{name}: {param.units}")
    attrs["fixed_units"] = "; ".join(units)
    attrs.update(task.attrs(grid))
    return xr.Dataset(data_vars, coords, attrs)


def _cf_attrs(units: str | None, long_name: str) -> dict[str, str]:
    out = {"long_name": long_name} if long_name else {}
    if units is not None:
        out["units"] = units
    return out


def write_netcdf(ds: Any, path: str | os.PathLike[str]) -> None:
    """Write ``ds`` to NetCDF at ``path`` (``engine="h5netcdf"``), whole or not at all."""
    with atomic_output(path, suffix_check=NETCDF_SUFFIXES) as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")
