"""The plugins of this repository use dqtool's declared extension API only: ``dqtool`` (for ``hookimpl``),
``dqtool.hookspecs`` and ``dqtool.extension``.  Every module of ``plugins/*/dqtool_*`` is parsed, not imported, so
the test holds whether or not the plugins are installed."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import dqtool.extension

PLUGINS = Path(__file__).resolve().parents[1] / "plugins"
PUBLIC = {"dqtool", "dqtool.hookspecs", "dqtool.extension"}


def plugin_modules() -> list[Path]:
    return sorted(path for package in PLUGINS.glob("*/dqtool_*") for path in package.rglob("*.py"))


def dqtool_imports(source: str) -> list[tuple[int, str]]:
    """``(line, module)`` of every import of dqtool or one of its modules in ``source``, however spelled:
    ``import dqtool.x``, ``from dqtool.x import y``, ``from dqtool import x`` (a module ``dqtool.x`` unless x is
    ``hookimpl``), at any depth of the code."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names if alias.name.split(".")[0] == "dqtool"]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module.split(".")[0] == "dqtool":
            if node.module == "dqtool":
                found += [(node.lineno, "dqtool" if a.name == "hookimpl" else f"dqtool.{a.name}") for a in node.names]
            else:
                found.append((node.lineno, node.module))
    return found


def outside_the_api(source: str) -> list[str]:
    return [f"line {line}: {module}" for line, module in dqtool_imports(source) if module not in PUBLIC]


def test_every_plugin_module_is_checked():
    names = {path.parent.name for path in plugin_modules()}
    assert {"dqtool_example", "dqtool_bulgefree", "dqtool_cor"} <= names


@pytest.mark.parametrize("path", plugin_modules(), ids=lambda p: str(p.relative_to(PLUGINS)))
def test_plugin_imports_only_the_extension_api(path):
    breaches = outside_the_api(path.read_text(encoding="utf-8"))
    assert not breaches, f"{path.relative_to(PLUGINS)} imports dqtool beyond its extension API: {breaches}"


@pytest.mark.parametrize(
    "source",
    [
        "from dqtool.skinning.lbs import top_joint",
        "import dqtool.io.files",
        "from dqtool import model",
        "def command():\n    from dqtool.io.files import load\n",
        "import dqtool.extension, dqtool.rig.rules as rules",
    ],
)
def test_the_check_catches_every_spelling_of_a_private_import(source):
    assert outside_the_api(source)


@pytest.mark.parametrize(
    "source",
    [
        "import dqtool",
        "from dqtool import hookimpl",
        "from dqtool import hookspecs, extension",
        "from dqtool.extension import top_joint",
        "import dqtool.hookspecs",
        "from . import cache",
        "import numpy",
    ],
)
def test_the_check_lets_the_api_through(source):
    assert not outside_the_api(source)


def test_the_extension_api_names_what_it_exports():
    missing = [name for name in dqtool.extension.__all__ if not hasattr(dqtool.extension, name)]
    assert not missing
    assert "top_joint" in dqtool.extension.__all__ and "give_back" in dqtool.extension.__all__
