"""Public names of a package loaded on first use (PEP 562).

``import stability`` and ``import simulate`` load no submodule: each name of the package's
``__all__`` is imported from its module when it is first looked up, so that a command's
``--help`` does not pay for SymPy, SciPy and Numba.

Examples
--------
>>> getattr_, dir_ = lazy_exports("stability", {"PlatoonModel": "platoon"})
>>> getattr_("PlatoonModel").__name__
'PlatoonModel'
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``: name ``n`` of ``exports`` is imported from the
    submodule ``exports[n]`` when first looked up, then bound in the package."""

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        setattr(sys.modules[package], name, value)  # the next lookup is a plain one
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__
