"""``docs/own-model.md`` works as written: its TOML is the example file, its Python blocks run in
order (they assert their own results), its commands exit 0 with the output they describe."""

from __future__ import annotations

import contextlib
import io
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "own-model.md"
COMMANDS = {"stabmap": "stability.cli", "ringsim": "simulate.cli"}


def blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", PAGE.read_text(), flags=re.S)


def test_toml_block_is_the_example_file():
    (block,) = blocks("toml")
    assert tomllib.loads(block) == tomllib.loads((ROOT / "docs/examples/tanh_ovm_dv.toml").read_text())


def test_python_blocks_run_in_order(monkeypatch):
    monkeypatch.chdir(ROOT)
    ns: dict = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for code in blocks("python"):
            exec(compile(code, str(PAGE), "exec"), ns)
    text = out.getvalue()
    # the numbers the page states
    assert "long waves of identical vehicles stable for a > 1.322" in text
    assert ns["law"].sensitivity_form == (1, 1)
    assert ns["table"].all_agree


@pytest.mark.parametrize("line", [b.strip() for b in blocks("console")], ids=lambda s: s.split()[1])
def test_console_commands_run(line):
    assert line.startswith("$ ")
    prog, *args = shlex.split(line[2:])
    out = subprocess.run([sys.executable, "-m", COMMANDS[prog], *args], capture_output=True, text=True, cwd=ROOT)
    # the page says which command prints uncertified points (exit status 3) and why
    expected = 3 if prog == "stabmap" and "--model twoway" in line else 0
    assert out.returncode == expected, out.stderr
    if expected == 3:
        assert "could not be certified" in out.stderr and " ?" in out.stdout
    if prog == "stabmap" and "--model ovm" in line:
        # exact boundary, derived long-wave and Wilson & Ward agree: no note printed
        assert "W&W" in out.stdout and "note:" not in out.stdout
    if prog == "ringsim":
        assert "tanh OVM with relative-speed term" in out.stdout
