"""The plugin system: built-ins registered as default plugins, the example plugin, test plugins in fixtures."""

from __future__ import annotations

import json

import numpy as np
import pytest

import dqtool
from dqtool import hookspecs, plugins
from dqtool.skinning.base import Deformed, Param


def test_builtin_features_come_through_the_hooks():
    plugins.load_plugins()
    names = [plugins.pm.get_name(p) for p in plugins.pm.get_plugins()]
    assert set(plugins.DEFAULT_PLUGINS) <= set(names)
    assert {"lbs", "dqs", "dqs-bc"} <= set(plugins.skinning_methods())
    assert {".gltf", ".glb", ".usda"} <= set(plugins.readers())


def test_every_hook_is_documented():
    for name in dir(hookspecs):
        hook = getattr(hookspecs, name)
        if getattr(hook, "dqtool_spec", None) is not None:
            assert hook.__doc__ and len(hook.__doc__.strip()) > 40, name


class _Twice:
    name = "twice"
    description = "test method: moves every vertex twice as far from the origin"
    params = (Param("factor", 2.0, "scale factor"),)

    def deform(self, job, factor=2.0):
        positions = np.broadcast_to(job.positions, (job.frame_count,) + job.positions.shape[-2:]) * factor
        return Deformed(positions=positions)


class _TestPlugin:
    __name__ = "dqtool-test-plugin"

    @dqtool.hookimpl
    def register_skinning_methods(self, register):
        register(_Twice())


@pytest.fixture
def test_plugin():
    plugin = _TestPlugin()
    plugins.load_plugins()
    plugins.pm.register(plugin, name="dqtool-test-plugin")
    try:
        yield plugin
    finally:
        plugins.pm.unregister(plugin)


def test_a_registered_plugin_method_is_listed(test_plugin, run_cli):
    code, out, _ = run_cli("methods", "--format", "json")
    assert code == 0
    listed = {m["name"]: m for m in json.loads(out)}
    assert listed["twice"]["plugin"] == "dqtool-test-plugin"
    code, out, _ = run_cli("plugins", "--format", "json")
    entry = next(p for p in json.loads(out) if p["name"] == "dqtool-test-plugin")
    assert entry["provides"]["skinning_methods"] == ["twice"]


def test_a_method_registered_twice_is_refused(test_plugin):
    class Again(_TestPlugin):
        pass

    again = Again()
    plugins.pm.register(again, name="dqtool-test-plugin-again")
    try:
        with pytest.raises(ValueError, match="registered twice"):
            plugins.skinning_methods()
    finally:
        plugins.pm.unregister(again)


def test_the_example_plugin_is_installed_and_loaded(run_cli):
    pytest.importorskip("dqtool_example")
    code, out, _ = run_cli("plugins", "--format", "json")
    assert code == 0
    example = next(p for p in json.loads(out) if p["name"] == "dqtool-example")
    assert example["version"] == "0.1.0"
    assert example["provides"]["skinning_methods"] == ["rigid"]
    assert example["provides"]["rules"] == ["EX001"]
    assert example["provides"]["commands"] == ["joints"]
