"""Every hook of the plugin contract is documented in docs/plugins.md."""

from __future__ import annotations

import inspect

from conftest import REPO

from dqtool import hookspecs


def hook_names() -> list[str]:
    return [
        name for name, function in inspect.getmembers(hookspecs, inspect.isfunction) if hasattr(function, "dqtool_spec")
    ]


def test_every_hook_has_a_section_in_the_plugin_docs():
    text = (REPO / "docs" / "plugins.md").read_text(encoding="utf-8")
    names = hook_names()
    assert "register_skinning_methods" in names
    missing = [name for name in names if f"### {name}\n" not in text]
    assert not missing, f"hooks without a section in docs/plugins.md: {missing}"


def test_every_hook_has_a_docstring():
    assert all(getattr(hookspecs, name).__doc__ for name in hook_names())


def test_every_name_of_the_extension_api_is_documented():
    import dqtool.extension

    text = (REPO / "docs" / "plugins.md").read_text(encoding="utf-8")
    missing = [name for name in dqtool.extension.__all__ if f"`{name}" not in text]
    assert not missing, f"extension API names missing from docs/plugins.md: {missing}"
