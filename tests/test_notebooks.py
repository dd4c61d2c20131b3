"""The tutorials in ``notebooks/``: each is a story with its own checks, and runs clean.

Every notebook is executed with nbclient (each asserts its own results against independent
checks); the Sphinx site renders the same notebooks (``tests/test_docs.py``). Needs
``nbformat``, ``nbclient`` and ``ipykernel`` (a ``python3`` kernel); skipped without them.
Notebooks are committed without outputs; execution happens in memory only.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
TUTORIALS = {"quickstart", "theorems", "delays", "mixed_autonomy", "reproduction", "other_models",
             "beyond_linear_stability"}
IDS = [p.stem for p in NOTEBOOKS]


def test_notebooks_exist():
    assert {p.stem for p in NOTEBOOKS} >= TUTORIALS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_is_a_tutorial(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    markdown = [c.source for c in nb.cells if c.cell_type == "markdown"]
    code = [c.source for c in nb.cells if c.cell_type == "code"]
    assert all(not c.get("outputs") and c.get("execution_count") is None
               for c in nb.cells if c.cell_type == "code"), "commit notebooks without outputs"
    # a story: a title, the question first, prose between the code, a way on at the end
    assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# ")
    assert len(markdown) >= 5 and len(markdown) >= len(code) // 2
    assert "what to try next" in markdown[-1].lower()
    # one title (H1) only, so the rendered page has one; sections below it
    assert sum(len(re.findall(r"^# ", m, flags=re.M)) for m in markdown) == 1
    # figures inline: no backend switch (the test sets MPLBACKEND=Agg itself)
    assert not any("matplotlib.use(" in c for c in code)
    # results are checked, not just printed
    assert sum(len(re.findall(r"^\s*assert\b", c, flags=re.M)) for c in code) >= 3


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_runs(path, monkeypatch):
    nb = nbformat.read(path, as_version=4)
    # the kernel imports the project from the repository root
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    # one BLAS thread: the notebooks' matrices are small, and threaded LAPACK on a loaded
    # machine is many times slower for them
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "1")
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(ROOT)}})
    client.execute()
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
