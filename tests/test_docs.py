"""The Sphinx site builds with warnings as errors (skipped without the ``docs`` extra).

The build executes the tutorials (``notebooks/*.ipynb``, through myst-nb) and generates the
command-line reference from the commands' parsers (``docs/_ext/cli_reference.py``).
"""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("numpydoc")
pytest.importorskip("myst_nb")

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


@pytest.fixture(scope="module")
def html(tmp_path_factory):
    # a fresh output and doctree folder, so no cached page hides a warning; a subprocess, so
    # Sphinx's imports and patches stay out of the test session
    tmp = tmp_path_factory.mktemp("docs")
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
           "-d", str(tmp / "doctrees"), str(DOCS), str(tmp / "html")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1200)
    if proc.returncode != 0:
        message = proc.stderr[-5000:]
        # a failing tutorial stops the build; the failing cell is only in Sphinx's crash log
        saved = re.search(r"full traceback has been saved in:\s*(\S+)", proc.stderr)
        if saved and Path(saved.group(1)).is_file():
            log = re.sub(r"\x1b\[[0-9;]*m", "", Path(saved.group(1)).read_text(errors="replace"))
            message += f"\n--- {saved.group(1)} (end) ---\n{log[-6000:]}"
        pytest.fail(message, pytrace=False)
    return tmp / "html"


def test_docs_build_without_warnings(html):
    assert (html / "api.html").is_file()
    assert (html / "generated" / "stability.platoon.html").is_file()


def test_tutorials_are_executed_with_figures(html):
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        page = html / "tutorials" / f"{nb.stem}.html"
        assert page.is_file(), f"no tutorial page for {nb.name}"
        text = page.read_text(encoding="utf-8")
        assert "cell_output" in text, f"{nb.name} was not executed"
        assert "<img" in text, f"{nb.name} shows no figure"
    index = (html / "index.html").read_text(encoding="utf-8")
    assert 'href="tutorials/quickstart.html"' in index


def test_cli_reference_lists_every_command_and_option(html):
    page = (html / "generated" / "cli.html").read_text(encoding="utf-8")
    with open(ROOT / "pyproject.toml", "rb") as fh:
        scripts = tomllib.load(fh)["project"]["scripts"]
    for script in scripts:
        assert f'id="cmdoption-{script}-h"' in page, f"{script} missing from the CLI reference"
    # options of a command, of a subcommand, and their help texts
    assert 'id="cmdoption-stabmap-delay-method"' in page
    assert 'id="cmdoption-ringsim-delay-noise"' in page
    assert 'id="cmdoption-platoon-sweep-stability-ring-vehicles"' in page
    assert 'id="cmdoption-platoon-sweep-simulate-seed"' in page
    assert re.search(r"Pade.{0,80}Taylor", re.sub(r"<[^>]+>", "", page))
    index = (html / "index.html").read_text(encoding="utf-8")
    assert 'href="generated/cli.html"' in index
