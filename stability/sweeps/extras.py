"""The optional packages of sweeps (the ``sweep`` extra), checked before any work starts.

Every sweep needs ``threadpoolctl`` (one BLAS thread per chunk: :mod:`stability.sweeps.runner`),
writing NetCDF ``h5netcdf`` (and its ``h5py``), local worker processes ``cloudpickle``, a Dask
cluster ``dask`` and ``distributed``; they come with ``pip install 'platoon-stability[sweep]'``.
None of them is imported by ``import stability.sweeps``: :func:`check_extras` imports what a
sweep will use, at its start, so that a missing package is one line
(:class:`MissingExtraError`) instead of a traceback after the first chunks.

Examples
--------
>>> check_extras(out=None, workers=1)  # in memory, in this process: threadpoolctl only
>>> require(["no_such_package"], "this example")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
stability.sweeps.extras.MissingExtraError: this example needs the optional package 'no_such_package' of ...
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Iterable
from typing import Any

__all__ = ["SWEEP_EXTRA", "INSTALL_HINT", "MissingExtraError", "require", "check_extras"]

#: Name of the optional-dependency group of sweeps.
SWEEP_EXTRA = "sweep"
#: How to install it.
INSTALL_HINT = f"pip install 'platoon-stability[{SWEEP_EXTRA}]'"


class MissingExtraError(ImportError):
    """An optional package of the ``sweep`` extra is not installed (one line: what needs it,
    which package, how to install it)."""


def require(modules: Iterable[str], purpose: str) -> None:
    """Import ``modules``; :class:`MissingExtraError` naming the first that is missing.

    Parameters
    ----------
    modules : iterable of str
        Top-level module names (``"h5netcdf"``).
    purpose : str
        What needs them, for the message (``"writing NetCDF"``).
    """
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            # a package that is there but lacks one of its own dependencies names that one
            missing = exc.name if exc.name and exc.name.split(".")[0] != name else name
            raise MissingExtraError(
                f"{purpose} needs the optional package {missing!r} of the {SWEEP_EXTRA!r} extra: "
                f"{INSTALL_HINT}", name=missing) from None


def check_extras(*, out: Any = None, workers: int | None = None, scheduler: Any = None) -> None:
    """Check that the optional packages a sweep with these run options uses are installed.

    Parameters
    ----------
    out : path, optional
        The NetCDF output (``h5netcdf``, ``h5py``); ``threadpoolctl`` is checked in any case.
    workers : int, optional
        Local worker processes (``cloudpickle`` when more than one; ``None`` means
        ``os.cpu_count()``).
    scheduler : str or distributed.Client, optional
        A Dask cluster (``dask``, ``distributed``, ``cloudpickle``).

    Raises
    ------
    MissingExtraError
        One line, e.g. ``writing NetCDF needs the optional package 'h5netcdf' of the 'sweep'
        extra: pip install 'platoon-stability[sweep]'``.
    """
    require(("threadpoolctl",), "every sweep")
    if out is not None:
        require(("h5netcdf", "h5py"), "writing NetCDF")
    if scheduler is not None:
        require(("dask", "distributed", "cloudpickle"), "running on a Dask cluster")
    elif int(workers or os.cpu_count() or 1) > 1:
        require(("cloudpickle",), "running on local worker processes")
