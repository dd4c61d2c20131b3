"""Sphinx extension: a command-line reference page generated from the commands' own parsers.

At ``builder-inited`` the ``[project.scripts]`` table of ``pyproject.toml`` is read; for each
console script ``NAME = "module:main"`` the module is imported and its ``build_parser()`` called
(every command module exposes ``build_parser() -> argparse.ArgumentParser``). The page lists
each command with its description, usage and every option with its help text, grouped as
argparse groups them, subcommands included, so it always says what ``COMMAND --help`` says.

A module without ``build_parser()``, or one that does not return an ``ArgumentParser``, stops
the build with an error naming the script: the reference never silently drops a command.

Configuration (``conf.py``)
---------------------------
``cli_reference_pyproject``
    Path of ``pyproject.toml``, relative to the configuration directory [``../pyproject.toml``].
``cli_reference_output``
    Page to write, relative to the source directory [``generated/cli.rst``].
"""

from __future__ import annotations

import argparse
import importlib
import re
import tomllib
from pathlib import Path

from sphinx.errors import ExtensionError
from sphinx.util import logging

__all__ = ["commands", "render", "setup"]

logger = logging.getLogger(__name__)

#: Width of the usage lines (fixed, so the page does not depend on the terminal).
USAGE_WIDTH = 88

# Characters with a meaning in reStructuredText inline markup, and those Sphinx's smart quotes
# would change ('--' into a dash, straight quotes into curly ones): help texts are plain text,
# and what they quote is typed on a command line.
_RST_SPECIAL = re.compile(r"([\\`*_|<>\[\]:'\"-])")
# An option named in a help text (``--delay``, ``-h``, ``--a-brake=-9``), shown as code.
_OPTION_TOKEN = re.compile(r"(?<![\w-])(--?[A-Za-z][\w-]*(?:=[^\s;)\]]*[^\s;)\].,:])?)")


def commands(pyproject: Path) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """``(script, module, parser)`` for every console script of ``pyproject``, in table order.

    Raises
    ------
    sphinx.errors.ExtensionError
        No ``[project.scripts]`` table, a target that is not ``module:main``, a module that
        cannot be imported, without ``build_parser()``, or whose ``build_parser()`` returns
        something else than an ``argparse.ArgumentParser``.
    """
    with open(pyproject, "rb") as fh:
        scripts = tomllib.load(fh).get("project", {}).get("scripts")
    if not scripts:
        raise ExtensionError(f"cli_reference: no [project.scripts] table in {pyproject}")
    found = []
    for script, target in scripts.items():
        module_name, sep, _ = target.partition(":")
        if not sep or not module_name:
            raise ExtensionError(f"cli_reference: script {script!r}: target {target!r} is not 'module:function'")
        try:
            module = importlib.import_module(module_name)
        except Exception as exc:
            raise ExtensionError(f"cli_reference: script {script!r}: cannot import {module_name}: {exc!r}") from exc
        build = getattr(module, "build_parser", None)
        if not callable(build):
            raise ExtensionError(f"cli_reference: script {script!r}: {module_name} has no build_parser() "
                                 "(every command module must expose build_parser() -> argparse.ArgumentParser)")
        parser = build()
        if not isinstance(parser, argparse.ArgumentParser):
            raise ExtensionError(f"cli_reference: script {script!r}: {module_name}.build_parser() returned "
                                 f"{type(parser).__name__}, not an argparse.ArgumentParser")
        found.append((script, module_name, parser))
    return found


def _escape(text: str) -> str:
    """Plain text as reStructuredText: markup characters escaped, option names as literals."""
    parts = _OPTION_TOKEN.split(text)
    return "".join(f"``{part}``" if i % 2 else _RST_SPECIAL.sub(r"\\\1", part)
                   for i, part in enumerate(parts))


def _paragraphs(text: str | None, prog: str) -> list[str]:
    """Plain-text paragraphs of a description or epilog (``%(prog)s`` expanded), escaped."""
    if not text:
        return []
    if "%(prog)" in text:
        text = text % {"prog": prog}
    paras = [" ".join(p.split()) for p in re.split(r"\n\s*\n", text)]
    return [_escape(p) for p in paras if p]


def _formatter(parser: argparse.ArgumentParser) -> argparse.HelpFormatter:
    try:
        return parser.formatter_class(prog=parser.prog, width=USAGE_WIDTH)
    except TypeError:  # a formatter class without the width keyword
        return parser._get_formatter()


def _usage(parser: argparse.ArgumentParser) -> str:
    fmt = _formatter(parser)
    fmt.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    return fmt.format_help().strip()


def _subparsers(parser: argparse.ArgumentParser):
    return [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]


def _heading(text: str, char: str) -> list[str]:
    return [text, char * len(text), ""]


def _indent(lines: list[str], prefix: str = "   ") -> list[str]:
    return [prefix + line if line else "" for line in lines]


def _option(action: argparse.Action, fmt: argparse.HelpFormatter, exclusive: dict) -> list[str]:
    invocation = fmt._format_action_invocation(action)
    body = []
    if action.help:
        body.append(_escape(" ".join(fmt._expand_help(action).split())))
    if action.choices and not isinstance(action, argparse._SubParsersAction):
        shown = ", ".join(f"``{c}``" for c in action.choices)
        if shown and "{" not in invocation:
            body.append(f"Choices: {shown}.")
    others = exclusive.get(id(action))
    if others:
        body.append("Not together with " + ", ".join(f"``{o}``" for o in others) + ".")
    lines = [f".. option:: {invocation}", ""]
    for i, para in enumerate(body):
        if i:
            lines.append("")
        lines.extend(_indent([para]))
    return lines + [""]


def _exclusive(parser: argparse.ArgumentParser) -> dict:
    """``id(action) -> [flags of the actions it excludes]`` from the mutually exclusive groups."""
    out: dict = {}
    for group in parser._mutually_exclusive_groups:
        acts = [a for a in group._group_actions if a.help is not argparse.SUPPRESS]
        for a in acts:
            out[id(a)] = [o.option_strings[-1] if o.option_strings else o.dest for o in acts if o is not a]
    return out


def _parser_body(parser: argparse.ArgumentParser, program: str, levels: str) -> list[str]:
    """Description, usage, the option groups and the epilog of one (sub)parser."""
    lines: list[str] = []
    for para in _paragraphs(parser.description, parser.prog):
        lines += [para, ""]
    lines += [".. code-block:: text", ""] + _indent(_usage(parser).splitlines()) + [""]
    fmt = _formatter(parser)
    exclusive = _exclusive(parser)
    lines += [f".. program:: {program}", ""]
    subcommands = []
    for group in parser._action_groups:
        actions = [a for a in group._group_actions if a.help is not argparse.SUPPRESS]
        if not actions:
            continue
        lines += _heading(group.title or "options", levels[0])
        for para in _paragraphs(group.description, parser.prog):
            lines += [para, ""]
        for action in actions:
            if isinstance(action, argparse._SubParsersAction):
                subcommands.append(action)
                helps = {c.dest: c.help for c in action._choices_actions}
                lines += [f".. option:: {fmt._format_action_invocation(action)}", ""]
                lines += _indent(["One of the subcommands below:"]) + [""]
                for name in action.choices:
                    lines += _indent([f"- ``{name}``: {_escape(helps.get(name) or '')}"])
                lines.append("")
            else:
                lines += _option(action, fmt, exclusive)
    for action in subcommands:
        for name, sub in action.choices.items():
            lines += _heading(f"{program} {name}", levels[0])
            lines += _parser_body(sub, f"{program} {name}", levels[1:])
            lines += [".. program:: " + program, ""]
    for para in _paragraphs(parser.epilog, parser.prog):
        lines += [para, ""]
    return lines


def render(found: list[tuple[str, str, argparse.ArgumentParser]]) -> str:
    """The reStructuredText page for ``found`` (the output of :func:`commands`)."""
    lines = _heading("Command-line reference", "=")
    lines += [
        "Every command the package installs, with every option, as its own ``--help`` prints it: "
        "this page is generated at each documentation build from the commands' argument "
        "parsers (``build_parser()`` of the module named in ``pyproject.toml``'s "
        "``[project.scripts]``). Bracketed values are defaults.",
        "",
        ".. contents:: Commands",
        "   :local:",
        "   :depth: 1",
        "",
    ]
    for script, module, parser in found:
        lines += _heading(script, "-")
        lines += [f"Module :mod:`{module}` (``{module}.build_parser()``).", ""]
        lines += _parser_body(parser, script, "~^\"'")
    return "\n".join(lines).rstrip() + "\n"


def _generate(app) -> None:
    pyproject = Path(app.confdir, app.config.cli_reference_pyproject).resolve()
    out = Path(app.srcdir, app.config.cli_reference_output)
    text = render(commands(pyproject))
    out.parent.mkdir(parents=True, exist_ok=True)
    if not out.is_file() or out.read_text(encoding="utf-8") != text:
        out.write_text(text, encoding="utf-8")
    logger.info("cli_reference: wrote %s", out)


def setup(app):
    app.add_config_value("cli_reference_pyproject", "../pyproject.toml", "env")
    app.add_config_value("cli_reference_output", "generated/cli.rst", "env")
    # after conf.py's stub cleanup (priority 100), which empties docs/generated/
    app.connect("builder-inited", _generate, priority=200)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
