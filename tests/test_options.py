"""The shared command-line vocabulary: the schema, the parser, deprecated names, --version."""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from stability.command import CommandParser, version
from stability.options import OPTIONS, add_format, add_option, add_ovf, add_quiet, parse_ovf

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def _parser(*adders):
    ap = CommandParser(prog="demo")
    for add in adders:
        add(ap)
    return ap


@pytest.mark.parametrize("tokens", [["7", "37", "20"], ["7,37,20"], ["7, 37,20"]])
def test_one_ovf_syntax(tokens):
    ap = _parser(add_ovf)
    assert ap.parse_args(["--ovf", *tokens]).ovf == (7.0, 37.0, 20.0) == parse_ovf(tokens)
    assert ap.parse_args([]).ovf is None


@pytest.mark.parametrize("tokens", [["7", "37"], ["7,37,20,1"], ["a,b,c"], ["7", "nan", "20"]])
def test_bad_ovf_is_one_line_naming_the_flag(tokens, capsys):
    with pytest.raises(SystemExit) as exc:
        _parser(add_ovf).parse_args(["--ovf", *tokens])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and err.startswith("demo: error: --ovf")


def test_deprecated_flag_still_works_and_says_what_replaces_it(capsys):
    ap = _parser(lambda p: add_option(p, "acc_max", type=float))
    assert ap.parse_args(["--acc-max", "2"]).acc_max == 2.0
    assert capsys.readouterr().err == ""
    assert ap.parse_args(["--a-max", "2.5"]).acc_max == 2.5
    err = capsys.readouterr().err
    assert "--a-max is deprecated" in err and "use --acc-max" in err
    assert "--a-max" not in ap.format_help()  # hidden: the help shows the new name only


def test_quiet_and_format_vocabulary(capsys):
    ap = _parser(lambda p: add_quiet(p, legacy_no_progress=True),
                 lambda p: add_format(p, ("text", "csv", "json"), legacy_table=True))
    assert ap.parse_args([]).quiet is False and ap.parse_args([]).format == "text"
    assert ap.parse_args(["--quiet"]).quiet is True
    assert ap.parse_args(["--no-progress"]).quiet is True
    assert "use --quiet" in capsys.readouterr().err
    assert ap.parse_args(["--format", "table"]).format == "text"
    assert "use --format text" in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_every_option_checks_its_range_and_names_its_flag(name):
    opt = OPTIONS[name]
    assert opt.flag.startswith("--") and opt.help
    if opt.minimum is not None:
        assert opt.check(opt.minimum + 1.0) == opt.minimum + 1.0
        with pytest.raises(ValueError, match=f"^{opt.flag} must be"):
            opt.check(opt.minimum - 1.0)
        with pytest.raises(ValueError, match=f"^{opt.flag} must be"):
            opt.check(float("nan"))
    if opt.maximum is not None:
        with pytest.raises(ValueError, match=f"^{opt.flag} must be"):
            opt.check(opt.maximum * 2 + 1)
    if opt.default is not None and opt.minimum is not None and not isinstance(opt.default, tuple):
        assert opt.check(opt.default) == opt.default  # the defaults are allowed values


def test_the_simulator_and_the_maps_take_their_defaults_from_the_schema():
    import inspect

    from simulate import RingConfig
    from stability.maps import stability_map

    cfg = RingConfig()
    assert (cfg.a, cfg.a_max, cfg.T, cfg.dt, cfg.vehicles) == tuple(
        OPTIONS[n].default for n in ("a", "acc_max", "T", "dt", "vehicles"))
    sig = inspect.signature(stability_map).parameters
    assert sig["a_max"].default == OPTIONS["a_max"].default
    assert sig["theta_points"].default == OPTIONS["theta_points"].default


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_every_command_has_a_parser_a_version_and_its_installed_name(script, capsys):
    module = importlib.import_module(SCRIPTS[script].split(":")[0])
    ap = module.build_parser()
    assert isinstance(ap, argparse.ArgumentParser) and ap.prog == script
    with pytest.raises(SystemExit) as exc:
        ap.parse_args(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"{script} {version()}"
    assert "python -m" not in ap.format_help()


@pytest.mark.parametrize("package, prog", [("stability", "stabmap"), ("simulate", "ringsim")])
def test_python_dash_m(package, prog):
    r = subprocess.run([sys.executable, "-m", package, "--version"], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == f"{prog} {version()}", r.stderr


def test_import_is_lazy():
    # a bare import loads none of the heavy libraries (the commands' --help starts at once)
    code = ("import sys, stability, simulate; "
            "print(sorted(m for m in ('sympy', 'scipy', 'numba', 'matplotlib', 'xarray', 'dask') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout + r.stderr
    import stability

    assert stability.equilibrium.__name__ == "equilibrium"  # the function, not its module
    assert set(stability.__all__) <= set(dir(stability))
