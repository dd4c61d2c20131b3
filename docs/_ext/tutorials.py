"""Sphinx extension: the notebooks of ``notebooks/`` as the site's tutorials.

The notebooks live at the top of the repository (``notebooks/*.ipynb``, committed without
outputs, executed by ``tests/test_notebooks.py``); Sphinx only reads files below its source
directory. At ``builder-inited`` each notebook is copied to ``docs/tutorials/`` (git-ignored),
where myst-nb executes it (``nb_execution_mode = "force"``) and renders it with its figures.
A copy is rewritten only when its notebook changed, and copies of notebooks that no longer
exist are removed, so the pages always mirror ``notebooks/``.

Configuration (``conf.py``)
---------------------------
``tutorials_source``
    Folder of the notebooks, relative to the configuration directory [``../notebooks``].
``tutorials_target``
    Folder below the source directory that receives the copies [``tutorials``].
"""

from __future__ import annotations

from pathlib import Path

from sphinx.errors import ExtensionError
from sphinx.util import logging

__all__ = ["copy_notebooks", "setup"]

logger = logging.getLogger(__name__)


def copy_notebooks(source: Path, target: Path) -> list[Path]:
    """Mirror ``source/*.ipynb`` into ``target``; returns the copies."""
    notebooks = sorted(source.glob("*.ipynb"))
    if not notebooks:
        raise ExtensionError(f"tutorials: no notebooks in {source}")
    target.mkdir(parents=True, exist_ok=True)
    names = {nb.name for nb in notebooks}
    for stale in target.glob("*.ipynb"):
        if stale.name not in names:
            stale.unlink()
    copies = []
    for nb in notebooks:
        copy = target / nb.name
        data = nb.read_bytes()
        if not copy.is_file() or copy.read_bytes() != data:
            copy.write_bytes(data)
        copies.append(copy)
    return copies


def _copy(app) -> None:
    source = Path(app.confdir, app.config.tutorials_source).resolve()
    target = Path(app.srcdir, app.config.tutorials_target)
    copies = copy_notebooks(source, target)
    logger.info("tutorials: %d notebooks from %s", len(copies), source)


def setup(app):
    app.add_config_value("tutorials_source", "../notebooks", "env")
    app.add_config_value("tutorials_target", "tutorials", "env")
    app.connect("builder-inited", _copy, priority=200)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
