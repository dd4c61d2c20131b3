"""Import contracts of the sweeps.

* ``stability.sweeps`` is domain-free: its modules import nothing of ``stability`` but
  ``stability.sweeps.*`` and the ``stability.io`` utility (no models, no engine).
* ``simulate`` uses only public names of ``stability``: no name starting with ``_`` (and no
  private module) is imported from it.
* ``import stability.sweeps`` imports none of the heavy or optional packages (xarray, Dask,
  h5netcdf), and a sweep that needs a missing one fails with one line naming the extra.

The checks read the source (``ast``), so they also see imports inside functions and under
``TYPE_CHECKING``.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "stability" / "sweeps"
SIMULATE = ROOT / "simulate"
ALLOWED = ("stability.sweeps", "stability.io")


def _package(rel: str) -> str:
    """The package the relative imports of the module at ``rel`` (``stability/sweeps/grid.py``)
    start from."""
    parts = rel[: -len(".py")].split("/")
    return ".".join(parts[:-1])


def imports(rel: str, source: str) -> list[tuple[int, str, str | None]]:
    """Every import of a module: ``(line, module, name)`` with relative imports resolved;
    ``name`` is the imported name of a ``from`` import (``None`` for ``import x``), and a
    call ``importlib.import_module("x")`` / ``__import__("x")`` with a literal counts too."""
    out: list[tuple[int, str, str | None]] = []
    for node in ast.walk(ast.parse(source, rel)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:
                base = _package(rel).split(".")
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            out += [(node.lineno, module, alias.name) for alias in node.names]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            func = node.func
            fname = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if fname in ("import_module", "__import__"):
                out.append((node.lineno, node.args[0].value, None))
    return out


def _of_stability(module: str) -> bool:
    return module == "stability" or module.startswith("stability.")


def _targets(module: str, name: str | None) -> list[str]:
    """What an import of ``stability`` reaches (``from stability import x`` -> ``stability.x``)."""
    if not _of_stability(module):
        return []
    return [f"stability.{name}"] if module == "stability" and name is not None else [module]


def domain_imports(sources: dict[str, str]) -> list[str]:
    """Imports of ``stability`` outside :data:`ALLOWED`, as ``file:line: target`` (once each)."""
    found = [f"{rel}:{line}: {target}"
             for rel, text in sources.items() for line, module, name in imports(rel, text)
             for target in _targets(module, name)
             if not any(target == a or target.startswith(a + ".") for a in ALLOWED)]
    return list(dict.fromkeys(found))


def private_imports(sources: dict[str, str]) -> list[str]:
    """Private names or modules imported from ``stability``, as ``file:line: module name``."""
    return [f"{rel}:{line}: {module} {name or ''}".rstrip()
            for rel, text in sources.items() for line, module, name in imports(rel, text)
            if _of_stability(module) and (any(p.startswith("_") for p in module.split("."))
                                          or (name or "").startswith("_"))]


def _sources(folder: Path) -> dict[str, str]:
    return {str(f.relative_to(ROOT)): f.read_text() for f in sorted(folder.glob("*.py"))}


def test_the_sweeps_import_nothing_of_the_models_or_the_engine():
    sources = _sources(SWEEPS)
    assert {Path(rel).name for rel in sources} >= {
        "__init__.py", "grid.py", "task.py", "protocols.py", "store.py", "executors.py",
        "runner.py", "dataset.py", "extras.py"}
    assert domain_imports(sources) == []


def test_simulate_imports_only_public_names_of_stability():
    sources = _sources(SIMULATE)
    assert len(sources) > 10
    assert private_imports(sources) == []


# -- the checks can fail ----------------------------------------------------------------------
@pytest.mark.parametrize("source, target", [
    ("from stability.platoon import PlatoonModel\n", "stability.platoon"),
    ("from ..maps import stability_map\n", "stability.maps"),
    ("from .. import neutral\n", "stability.neutral"),
    ("import stability.roots as r\n", "stability.roots"),
    ("def f():\n    from stability import PlatoonModel\n", "stability.PlatoonModel"),
    ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..base import ovm\n", "stability.base"),
    ("import importlib\nm = importlib.import_module('stability.maps')\n", "stability.maps"),
    ("from ..sweep_stability import StabilityTask\n", "stability.sweep_stability"),
])
def test_a_domain_import_in_the_sweeps_is_caught(source, target):
    line = source.count("\n")
    assert domain_imports({"stability/sweeps/bad.py": source}) == [f"stability/sweeps/bad.py:{line}: {target}"]


def test_the_old_layout_would_fail():
    # the old core imported its executors from a sibling module outside any sweeps package
    old = "from .io import atomic_output\nfrom .sweep_executors import Dask, Processes, Serial\n"
    assert domain_imports({"stability/sweeps/runner.py": old.replace("from .io", "from ..io")}) == []
    assert domain_imports({"stability/sweep.py": old}) == ["stability/sweep.py:2: stability.sweep_executors"]


@pytest.mark.parametrize("source", [
    "from .grid import Grid\nfrom ..io import atomic_write\nimport stability.sweeps.store\n",
    "from stability.io import atomic_output\nimport numpy as np\nfrom . import task\n",
])
def test_allowed_imports_pass(source):
    assert domain_imports({"stability/sweeps/ok.py": source}) == []


def test_the_old_private_imports_of_simulate_would_be_caught():
    # what simulate/sweep.py imported before the model parameters became public
    old = ("from stability.sweep_stability import (MODEL_PARAMETERS, _arrangement_defaults, _cell,\n"
           "                                       _model, check_model_effects)\n"
           "from stability._kernels import scan\nfrom stability import ovm\n"
           "from stability.command import version as _version\n")
    assert private_imports({"simulate/old.py": old}) == [
        "simulate/old.py:1: stability.sweep_stability _arrangement_defaults",
        "simulate/old.py:1: stability.sweep_stability _cell",
        "simulate/old.py:1: stability.sweep_stability _model",
        "simulate/old.py:3: stability._kernels scan",
    ]


# -- heavy and optional packages ---------------------------------------------------------------
def test_importing_the_sweeps_is_cheap():
    code = ("import sys, stability.sweeps, stability.model_parameters; "
            "print(sorted(m for m in ('xarray', 'dask', 'distributed', 'h5netcdf', 'h5py', "
            "'cloudpickle', 'threadpoolctl') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


HINT = "of the 'sweep' extra: pip install 'platoon-stability[sweep]'"


@pytest.mark.parametrize("missing, kw, purpose", [
    ("dask", dict(scheduler="tcp://127.0.0.1:1"), "running on a Dask cluster"),
    ("distributed", dict(scheduler="tcp://127.0.0.1:1"), "running on a Dask cluster"),
    ("h5netcdf", dict(workers=1, out="s.nc"), "writing NetCDF"),
    ("cloudpickle", dict(workers=2), "running on local worker processes"),
    ("threadpoolctl", dict(workers=1), "every sweep"),
])
def test_a_missing_optional_package_is_one_clear_error(tmp_path, monkeypatch, missing, kw, purpose):
    from stability.sweep_stability import StabilityTask
    from stability.sweeps import Grid, MissingExtraError, run_sweep

    monkeypatch.setitem(sys.modules, missing, None)  # as if it were not installed
    if "out" in kw:
        kw["out"] = tmp_path / kw["out"]
    with pytest.raises(MissingExtraError) as info:
        run_sweep(StabilityTask(), Grid.of(connection="none", N=[2, 3], ring_vehicles=12), **kw)
    assert str(info.value) == f"{purpose} needs the optional package {missing!r} {HINT}"
    assert isinstance(info.value, ImportError) and info.value.name == missing
    assert list(tmp_path.iterdir()) == []  # before any work: no store, no output


@pytest.mark.parametrize("missing, args", [
    ("h5netcdf", ["--workers", "1"]),
    ("dask", ["--scheduler", "tcp://127.0.0.1:1"]),
])
def test_the_command_reports_a_missing_extra_in_one_line(tmp_path, monkeypatch, capsys, missing, args):
    from simulate.sweep_cli import main

    monkeypatch.setitem(sys.modules, missing, None)
    code = main(["stability", "--model", "none", "--N", "2,3", "--ring-vehicles", "12", "--quiet",
                 "--out", str(tmp_path / "s.nc"), *args])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith("platoon-sweep: error: ") and f"{missing!r} {HINT}" in err
    assert list(tmp_path.iterdir()) == []
