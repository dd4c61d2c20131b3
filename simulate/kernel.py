"""Compiled time-stepping kernels: the source of ``simulate._kernel_source`` around a base law.

The kernel knows nothing about platoons: every vehicle's law arrives as a table of weighted
headway terms (built by :mod:`simulate.ring` from :meth:`stability.PlatoonModel.laws`) and the
base law ``f(h, dv, v, a)`` is the shared model's own expression
(:attr:`stability.CarFollowingModel.scalar`). For each distinct law the kernel's source and the
law's source are written together into one module in a cache folder and compiled by numba with
``cache=True``, so a new process loads the compiled code instead of compiling again (about 3 s
saved per process). The folder is ``$RINGSIM_CACHE_DIR``, else ``$XDG_CACHE_HOME/platoon-stability``
(default ``~/.cache/platoon-stability``); if it cannot be written, or the law's source cannot
stand on its own, the kernel is compiled in memory instead (same code, no cache).
``backend="python"`` runs the same source uncompiled (slow; a fallback and a check).
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import math
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from . import _kernel_source
from ._kernel_source import LAG_SNAP, split_lag
from ._laws import LawTable

__all__ = ["split_lag", "make_kernel", "LAG_SNAP", "cache_dir"]

# one source for both batch loops: the serial one is the parallel one with range for prange
# (a separate function, so that numba's cache keeps the two compilations apart)
_SOURCE = inspect.getsource(_kernel_source) + "\n\n" + inspect.getsource(_kernel_source.batch_parallel) \
    .replace("def batch_parallel(", "def batch_serial(").replace("in prange(", "in range(")

#: The vehicle's law when every vehicle has the base law (the base law is bound to ``_base``).
_HOMOGENEOUS = """def f(h, dv, v, a, i, kind, consts):
    return _base(h, dv, v, a)
"""

_COMPILE = '''

# ---- compilation (generated) ----
import numba as _nb

_opts = dict(cache={cache}, nogil=True, error_model="numpy")
{bind_laws}
f = _nb.njit(**_opts)(f)
split = _nb.njit(**_opts)(split_lag)
lagged = _nb.njit(**_opts)(lagged)
hermite = _nb.njit(**_opts)(hermite)
hermite_place = _nb.njit(**_opts)(hermite_place)
hermite_lagged = _nb.njit(**_opts)(hermite_lagged)
hermite_rows = _nb.njit(**_opts)(hermite_rows)
run_one_rk4 = _nb.njit(**_opts)(run_one_rk4)
run_one = _nb.njit(**_opts)(run_one)
prange = _nb.prange
batch_parallel = _nb.njit(parallel=True, **_opts)(batch_parallel)
batch_serial = _nb.njit(**_opts)(batch_serial)
'''


def cache_dir() -> Path:
    """Folder of the generated kernel modules and numba's cache."""
    env = os.environ.get("RINGSIM_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "platoon-stability"


def _law_source(scalar: Callable) -> str | None:
    """Source of the lambdified law if it is self-contained given ``from math import *``."""
    try:
        src = inspect.getsource(scalar)
    except (OSError, TypeError):
        return None
    ns: dict = {}
    try:
        exec("from math import *\n" + src, ns)
        g = ns[scalar.__name__]
        for args in ((22.0, 0.0, 10.0, 0.6), (3.0, 1.5, 4.0, 1.1), (60.0, -2.0, 25.0, 0.3)):
            a, b = g(*args), scalar(*args)
            if not (a == b or (math.isnan(a) and math.isnan(b))):
                return None
    except Exception:
        return None
    return src


def _load_module(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None  # a .py file always has a source loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _laws_text(base, table: LawTable | None) -> str | None:
    """The laws' source and the vehicle's law ``f`` (generated), or ``None`` if a law's source
    does not stand alone."""
    if table is not None:
        return ("\n\n# ---- the laws' structures (generated) ----\n" + "\n\n".join(table.sources)
                + "\n\n" + table.dispatcher_source())
    law = _law_source(base.scalar)
    if law is None:
        return None
    return ("\n\n# ---- base law (generated) ----\n" + law + f"\n_base = {base.scalar.__name__}\n\n"
            + _HOMOGENEOUS)


def _compiled_cached(base, table: LawTable | None = None) -> tuple[Callable, Callable] | None:
    laws = _laws_text(base, table)
    if laws is None:
        return None
    import numba
    import numpy

    names = ["_base"] if table is None else [f"_law{k}" for k in range(len(table.sources))]
    bind = "\n".join(f"{n} = _nb.njit(**_opts)({n})" for n in names)
    text = ("from math import *\n" + _SOURCE + laws + _COMPILE.format(cache=True, bind_laws=bind))
    key = hashlib.sha1("\0".join([text, numba.__version__, numpy.__version__]).encode()).hexdigest()[:20]
    name = f"ringsim_kernel_{key}"
    if name in sys.modules:
        mod = sys.modules[name]
        return mod.batch_parallel, mod.batch_serial
    folder = cache_dir()
    path = folder / f"{name}.py"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not path.exists() or path.read_text() != text:
            fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
            with os.fdopen(fd, "w") as fh:
                fh.write(text)
            os.replace(tmp, path)
        mod = _load_module(path, name)
    except OSError:
        return None
    return mod.batch_parallel, mod.batch_serial


def _in_memory(scalar: Callable | None, jit: bool, table: LawTable | None = None) -> tuple[Callable, Callable]:
    ns: dict = {"__name__": "ringsim_kernel_inline"}
    exec(compile(_SOURCE, _kernel_source.__file__, "exec"), ns)
    laws = {"_base": scalar} if table is None else {f"_law{k}": fn for k, fn in enumerate(table.functions)}
    ns.update(laws)
    exec(_HOMOGENEOUS if table is None else table.dispatcher_source(), ns)
    if jit:
        import numba

        opts: dict[str, Any] = dict(cache=False, nogil=True, error_model="numpy")
        for name, law in laws.items():
            ns[name] = numba.njit(**opts)(law)
        ns["f"] = numba.njit(**opts)(ns["f"])
        for fn in ("lagged", "hermite", "hermite_place", "hermite_lagged", "hermite_rows", "run_one", "run_one_rk4",
                   "batch_serial"):
            ns[fn] = numba.njit(**opts)(ns[fn])
        ns["split"] = numba.njit(**opts)(ns["split_lag"])
        ns["prange"] = numba.prange
        ns["batch_parallel"] = numba.njit(parallel=True, **opts)(ns["batch_parallel"])
    return ns["batch_parallel"], ns["batch_serial"]


_KERNELS: dict[tuple[str, bool], tuple[Callable, Callable]] = {}
_KEYS: dict[int, tuple[object, str]] = {}


def sp_key(base) -> str:
    """A key identifying a base law by its expression (one compilation per distinct law)."""
    hit = _KEYS.get(id(base))
    if hit is None or hit[0] is not base:
        hit = _KEYS[id(base)] = (base, repr(base.law))
    return hit[1]


def make_kernel(base, jit: bool = True, table: LawTable | None = None) -> tuple[Callable, Callable]:
    """The batch kernels ``(parallel, serial)`` for a base law, or for per-vehicle laws.

    Parameters
    ----------
    base : stability.CarFollowingModel
        Its :attr:`~stability.CarFollowingModel.scalar` function is every vehicle's law
        (without ``table``).
    jit : bool
        Compile with numba (cached on disk when possible), or run the source as plain Python.
    table : LawTable, optional
        Per-vehicle laws (a heterogeneous ring): one compiled branch per law structure, each
        vehicle's structure and literals passed in arrays (``simulate._laws``).
    """
    key = (sp_key(base) if table is None else "laws:" + table.key, bool(jit))
    if key not in _KERNELS:
        kernels = _compiled_cached(base, table) if jit else None
        _KERNELS[key] = kernels if kernels is not None else _in_memory(base.scalar, jit, table)
    return _KERNELS[key]
