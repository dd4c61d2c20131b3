"""Sphinx configuration: the API reference is generated from the numpydoc docstrings.

Build: ``sphinx-build -W --keep-going -b html docs docs/_build/html`` (from the repository root).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import inspect
import os
import re
import sys
from pathlib import Path

# Import the packages from this checkout even without ``pip install -e .``; the notebooks'
# kernels (separate processes) find them through PYTHONPATH.
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
# This site's own extensions (the tutorials, the command-line reference).
sys.path.insert(0, str(Path(__file__).resolve().parent / "_ext"))

project = "platoon-stability"
author = "platoon-stability authors"
copyright = "platoon-stability authors"
try:
    from importlib.metadata import version as _version

    release = _version("platoon-stability")
except Exception:  # not installed: building from a bare checkout
    release = ""

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "myst_nb",  # MyST Markdown (the notes) and Jupyter notebooks (the tutorials)
    "tutorials",  # docs/_ext/tutorials.py: notebooks/*.ipynb -> docs/tutorials/
    "cli_reference",  # docs/_ext/cli_reference.py: generated/cli.rst from the commands' parsers
]

# .md (MyST) and .ipynb are registered by myst_nb
source_suffix = {".rst": "restructuredtext"}
root_doc = "index"
templates_path = ["_templates"]
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints"]

# ---- autodoc / autosummary ------------------------------------------------------------------
# Stubs are written to docs/generated/ at every build (git-ignored), one page per module.
autosummary_generate = True
# Follow each module's __all__ so the tables list exactly the public API.
autosummary_ignore_module_all = False
autodoc_member_order = "bysource"
# Types are documented in the numpydoc Parameters/Returns sections; signatures keep the hints.
autodoc_typehints = "signature"
# Defaults as written in the source (``rtol=RTOL``), not their values.
autodoc_preserve_defaults = True

# ---- numpydoc --------------------------------------------------------------------------------
# Members are documented by autodoc on the module page; numpydoc's own member tables would
# point at stub pages that do not exist (one page per module, not per method).
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
# Keep the Attributes sections of dataclasses as written (no separate autosummary of them).
numpydoc_attributes_as_param_list = True
numpydoc_xref_param_type = False

# ---- MyST (the Markdown notes) --------------------------------------------------------------
# GitHub-style anchors so "#section" links inside the notes work on the site as on GitHub.
myst_heading_anchors = 3

# ---- myst-nb (the tutorials) -----------------------------------------------------------------
# The notebooks are committed without outputs: every build runs them (in docs/tutorials/, the
# copies' folder), and a notebook that fails (one of its assertions, an exception) fails the
# build. Figures are shown inline.
nb_execution_mode = "force"
nb_execution_timeout = 300  # seconds per cell
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True
# inline figures in the executed notebooks even where MPLBACKEND says otherwise (e.g. Agg):
# without it the kernel (ipykernel) chooses its inline backend
os.environ.pop("MPLBACKEND", None)
# one BLAS thread in the kernels: their matrices are small, and on a loaded machine threaded
# LAPACK makes them many times slower (e.g. a 240 x 240 eigenproblem: 2 s instead of 0.05 s)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# ---- cross-references -----------------------------------------------------------------------
# Report every unresolved reference (with -W, as an error) ...
nitpicky = True
# ... except third-party types: no intersphinx (the build must not need the network).
nitpick_ignore_regex = [
    ("py:.*", r"(numpy|np|scipy|sympy|matplotlib|control|numba)(\..+)?"),
    ("py:.*", r"(xarray|distributed|dask)(\..+)?"),  # parameter sweeps
    ("py:.*", r"(pathlib|argparse|collections\.abc|typing|os|concurrent\.futures)\..+"),  # standard library
    ("py:class", r"ArrayLike"),  # numpy.typing.ArrayLike, imported by name in the annotations
    ("py:.*", r"(stability|simulate)\._\w+(\..+)?"),  # private modules (in public annotations)
]

# ---- HTML ------------------------------------------------------------------------------------
html_theme = "alabaster"
html_static_path: list[str] = []
html_theme_options = {"description": "Linear stability and simulation of multi-platoon car-following"}


_PACKAGES = ("stability", "simulate")


def _package_object(package: str, dotted: str):
    """``(module, name, rest)`` of ``package.<dotted>`` as documented, or None."""
    first, *rest = dotted.split(".")
    obj = getattr(importlib.import_module(package), first, None)
    module = getattr(obj, "__module__", None)
    if obj is None or not module or not module.startswith(package + "."):
        return None
    return module, getattr(obj, "__name__", first), rest


def _resolve_reexport(app, env, node, contnode):
    """Resolve a name re-exported by a package to where autodoc documents it.

    Docstrings refer to the API as the packages export it (``stability.PlatoonModel.laws``),
    but each object is documented once, in its own module. On a package's page (its table of
    summary lines) a name relative to the object's own module is looked up in the package.
    """
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "").lstrip("~.")
    parts = target.split(".")
    found = None
    if parts[0] in _PACKAGES:  # the innermost (sub)package that re-exports the name
        for i in range(len(parts) - 1, 0, -1):
            package = ".".join(parts[:i])
            try:
                is_package = hasattr(importlib.import_module(package), "__path__")
            except ImportError:
                continue
            if is_package:
                found = _package_object(package, ".".join(parts[i:]))
                if found is not None:
                    break
    elif node.get("py:module") in _PACKAGES:
        found = _package_object(node["py:module"], target)
    else:
        return None
    if found is None:
        return None
    module, name, rest = found
    new_target = ".".join([module, name, *rest])
    domain = env.get_domain("py")
    return domain.resolve_xref(env, node.get("refdoc"), app.builder, node.get("reftype"),
                               new_target, node, contnode)


def _factory_defaults(app, what, name, obj, options, signature, return_annotation):
    """Show a dataclass ``default_factory`` as the call it makes, not ``<factory>``.

    ``<factory>`` is not Python, so Sphinx falls back to splitting the signature on commas,
    which breaks annotations such as ``tuple[X, ...]`` into bogus cross-references.
    """
    if what != "class" or not signature or "<factory>" not in signature:
        return None
    if not dataclasses.is_dataclass(obj):
        return None
    for f in dataclasses.fields(obj):
        if f.default_factory is dataclasses.MISSING:
            continue
        factory = f.default_factory
        text = "..."
        if getattr(factory, "__name__", "<lambda>") != "<lambda>":
            text = f"{factory.__name__}()"
        else:  # the lambda's body, from the source line that defines it
            try:
                body = inspect.getsource(factory).split("lambda", 1)[1].split(":", 1)[1]
                depth, end = 0, len(body)
                for i, ch in enumerate(body):
                    depth += ch in "([{"
                    depth -= ch in ")]}"
                    if depth < 0 or (depth == 0 and ch == ","):
                        end = i
                        break
                text = body[:end].strip() or text
            except (OSError, TypeError, IndexError):
                pass
        # the first placeholder after this field's name is its own
        at = re.search(rf"(?:^|[(,])\s*{re.escape(f.name)}\s*[:=]", signature)
        hole = signature.find("<factory>", at.end()) if at else -1
        if hole >= 0:
            signature = signature[:hole] + text + signature[hole + len("<factory>"):]
    return signature, return_annotation


def _skip_class_data(app, what, name, obj, skip, options):
    """Leave a class's data attributes to its numpydoc Parameters/Attributes sections.

    ``:undoc-members:`` keeps undocumented methods and properties on the page, but it would
    also list every dataclass field a second time, bare.
    """
    if what != "class":
        return None
    routine = inspect.isroutine(obj) or isinstance(
        obj, (property, functools.cached_property, classmethod, staticmethod, type))
    return None if routine else True


def _clear_stubs(app):
    """Start from no stubs, so a module dropped from api.rst leaves no orphan page behind."""
    for stub in Path(app.srcdir, "generated").glob("*.rst"):
        stub.unlink()


def setup(app):
    # before autosummary writes the stubs (priority 500)
    app.connect("builder-inited", _clear_stubs, priority=100)
    app.connect("autodoc-skip-member", _skip_class_data)
    app.connect("missing-reference", _resolve_reexport)
    app.connect("autodoc-process-signature", _factory_defaults)
