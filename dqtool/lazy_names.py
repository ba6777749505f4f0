"""A package's public names imported from their modules on first use (PEP 562).

``__getattr__, __dir__ = lazy_names(__name__, {"name": "module", ...})`` in a package's ``__init__`` makes
``package.name`` import ``module`` (absolute, or relative to the package with a leading dot) the first time it is
asked for, and keeps the value in the package: importing the package, or one of its modules, then costs only what
is used.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_names(package: str, module_of: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package``, offering the names of ``module_of`` (name -> module)."""

    def __getattr__(name: str) -> Any:
        module = module_of.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module, package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(module_of))

    return __getattr__, __dir__
