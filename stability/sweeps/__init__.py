"""Parameter sweeps, domain-free: a grid of parameters evaluated in chunks, stored as it goes,
resumable, and runnable in this process, in local worker processes or on a Dask cluster.

The pieces, one module each:

* :mod:`~stability.sweeps.grid`: :class:`Parameter`, :class:`Variable`, :class:`Axis`,
  :class:`Grid`, :func:`parse_values` (values from command-line text);
* :mod:`~stability.sweeps.task`: :class:`SweepTask`, what one point computes;
* :mod:`~stability.sweeps.protocols`: what the runner needs of an :class:`Executor` and a
  :class:`Store`;
* :mod:`~stability.sweeps.store`: :class:`ChunkStore` under a content-hash key
  (:func:`sweep_key`), so that a sweep resumes;
* :mod:`~stability.sweeps.executors`: :class:`Serial`, :class:`Processes`, :class:`Dask`;
* :mod:`~stability.sweeps.runner`: :func:`run_sweep` and its :class:`SweepRun`;
* :mod:`~stability.sweeps.dataset`: the :class:`xarray.Dataset` and its NetCDF file;
* :mod:`~stability.sweeps.extras`: the optional packages (``pip install
  'platoon-stability[sweep]'``), checked before any work.

Nothing here knows the platoon models: the tasks of this toolkit are
:class:`stability.sweep_stability.StabilityTask` and :class:`simulate.sweep.SimulationTask`,
on top of :mod:`stability.model_parameters`. ``import stability.sweeps`` imports neither
xarray nor Dask nor h5netcdf; they are imported when a sweep needs them.

Examples
--------
>>> from stability.sweeps import Grid, parse_values
>>> g = Grid.of(delay=parse_values("0:1.6:5"), N=[2, 4], h=22.0)
>>> g.describe(), g.size, g.points([9])
('delay 5 x N 2', 10, [{'h': 22.0, 'delay': 1.6, 'N': 4}])
"""

from .dataset import NETCDF_SUFFIXES, assemble_dataset, write_netcdf
from .executors import Dask, Processes, Serial, caused_by_interrupt, evaluate_chunk, make_executor
from .extras import MissingExtraError, check_extras
from .grid import Axis, Grid, Parameter, Variable, parse_values
from .protocols import Evaluator, Executor, Store
from .runner import ChunkReport, SweepRun, default_chunk, run_sweep
from .store import ChunkStore, MemoryStore, sweep_key
from .task import SweepTask

__all__ = [
    "Parameter", "Variable", "Axis", "Grid", "parse_values",
    "SweepTask",
    "Evaluator", "Executor", "Store",
    "ChunkStore", "MemoryStore", "sweep_key",
    "Serial", "Processes", "Dask", "make_executor", "evaluate_chunk", "caused_by_interrupt",
    "run_sweep", "SweepRun", "ChunkReport", "default_chunk",
    "assemble_dataset", "write_netcdf", "NETCDF_SUFFIXES",
    "MissingExtraError", "check_extras",
]
