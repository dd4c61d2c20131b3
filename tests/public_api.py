"""The public API of ``stability`` and ``simulate``: every public module's ``__all__``.

Used by ``tests/test_public_api.py``, which compares the tree with the committed
``tests/public_api.json``. After a deliberate change of the public API, regenerate the file
and commit it with the change::

    python tests/public_api.py --write

Without ``--write`` the script prints the differences (exit status 1 if there are any).

A module is public when no component of its dotted name starts with ``_`` (so
``stability._kernels`` and ``stability.string_stability._transfer`` are private); the packages
``stability`` and ``simulate`` themselves are public modules.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import json
import pkgutil
import sys
from pathlib import Path

__all__ = ["PACKAGES", "API_FILE", "public_modules", "current_api", "load_api", "diff_api", "write_api"]

#: The distribution's top-level packages.
PACKAGES = ("stability", "simulate")
#: The committed record.
API_FILE = Path(__file__).with_name("public_api.json")
#: How to regenerate it, for messages.
REGENERATE = "python tests/public_api.py --write"


def _is_public(name: str) -> bool:
    return not any(part.startswith("_") for part in name.split("."))


def _import_failed(name: str) -> None:
    # walk_packages' onerror: a subpackage that does not import is an error, not a gap
    raise ImportError(f"cannot import {name}") from sys.exc_info()[1]


def public_modules() -> list[str]:
    """Dotted names of every public module of :data:`PACKAGES`, sorted (imports them all)."""
    names = []
    for pkg_name in PACKAGES:
        pkg = importlib.import_module(pkg_name)
        names.append(pkg_name)
        for info in pkgutil.walk_packages(pkg.__path__, prefix=f"{pkg_name}.", onerror=_import_failed):
            if _is_public(info.name):
                names.append(info.name)
    return sorted(names)


def current_api() -> tuple[dict[str, list[str]], list[str]]:
    """``({module: sorted __all__}, [modules without __all__])`` of the tree."""
    api: dict[str, list[str]] = {}
    missing: list[str] = []
    for name in public_modules():
        module = importlib.import_module(name)
        names = getattr(module, "__all__", None)
        if names is None:
            missing.append(name)
            continue
        api[name] = sorted(names)
    return api, missing


def load_api(path: Path = API_FILE) -> dict[str, list[str]]:
    """The committed record."""
    return json.loads(path.read_text())


def _dumps(api: dict[str, list[str]]) -> str:
    return json.dumps(api, indent=2, sort_keys=True) + "\n"


def diff_api(expected: dict[str, list[str]], actual: dict[str, list[str]]) -> str:
    """A readable account of the differences ("" if none): per module the names added and
    removed, then a unified diff of the two JSON texts."""
    lines = []
    for name in sorted(set(expected) | set(actual)):
        if name not in actual:
            lines.append(f"module {name} is gone (it was public)")
        elif name not in expected:
            lines.append(f"new public module {name}: {', '.join(actual[name]) or '(empty __all__)'}")
        else:
            added = sorted(set(actual[name]) - set(expected[name]))
            removed = sorted(set(expected[name]) - set(actual[name]))
            if added:
                lines.append(f"{name}: added {', '.join(added)}")
            if removed:
                lines.append(f"{name}: removed {', '.join(removed)}")
            if not added and not removed and actual[name] != expected[name]:
                lines.append(f"{name}: repeated names in __all__")
    if not lines:
        return ""
    udiff = difflib.unified_diff(_dumps(expected).splitlines(), _dumps(actual).splitlines(),
                                 fromfile=f"{API_FILE.name} (committed)", tofile="the tree", lineterm="")
    return "\n".join([*lines, "", *udiff])


def write_api(api: dict[str, list[str]], path: Path = API_FILE) -> None:
    """Write the record (sorted keys and names, two-space indentation)."""
    path.write_text(_dumps(api))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"rewrite {API_FILE.name} from the tree")
    args = parser.parse_args(argv)
    api, missing = current_api()
    if missing:
        print(f"modules without __all__ (add one): {', '.join(missing)}", file=sys.stderr)
        return 1
    if args.write:
        write_api(api)
        print(f"wrote {API_FILE} ({len(api)} modules, {sum(map(len, api.values()))} names)")
        return 0
    text = diff_api(load_api(), api) if API_FILE.exists() else f"{API_FILE} does not exist"
    if text:
        print(text)
        print(f"\nregenerate with: {REGENERATE}")
        return 1
    print(f"{API_FILE.name} matches the tree ({len(api)} modules)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
