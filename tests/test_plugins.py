"""The plugin system: built-ins registered as default plugins, the example plugin, test plugins in fixtures."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import click
import numpy as np
import pytest
from conftest import registered_plugin

import dqtool
from dqtool import hookspecs, plugins
from dqtool.errors import PluginError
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
    with registered_plugin(_TestPlugin(), "dqtool-test-plugin") as plugin:
        yield plugin


def test_a_registered_plugin_method_is_listed(test_plugin, run_cli):
    code, out, _ = run_cli("methods", "--format", "json")
    assert code == 0
    listed = {m["name"]: m for m in json.loads(out)}
    assert listed["twice"]["plugin"] == "dqtool-test-plugin"
    code, out, _ = run_cli("plugins", "--format", "json")
    entry = next(p for p in json.loads(out) if p["name"] == "dqtool-test-plugin")
    assert entry["provides"]["skinning_methods"] == ["twice"]


def test_a_method_registered_twice_is_one_line_naming_both_plugins(test_plugin, run_cli, tmp_path):
    class Again(_TestPlugin):
        pass

    with registered_plugin(Again(), "dqtool-test-plugin-again"):
        with pytest.raises(
            PluginError, match="registered twice: by dqtool-test-plugin and by dqtool-test-plugin-again"
        ):
            plugins.skinning_methods()
        code, _, err = run_cli("methods")
        assert code == 2 and "registered twice" in err and len(err.strip().splitlines()) == 1


def test_a_plugin_that_fails_to_import_is_skipped_with_a_warning(capsys):
    class BrokenEntryPoint:
        name, dist = "dqtool-broken", None

        def load(self):
            raise ImportError("No module named 'numpyy'")

    before = len(plugins.load_failures)
    try:
        assert plugins.load_entry_point(BrokenEntryPoint()) is False
        assert "plugin 'dqtool-broken' skipped: it failed to load: ImportError" in capsys.readouterr().err
        failed = [p for p in plugins.describe() if not p["loaded"]]
        assert failed[-1]["name"] == "dqtool-broken" and "numpyy" in failed[-1]["error"]
        assert "lbs" in plugins.skinning_methods()  # everything else still works
    finally:
        del plugins.load_failures[before:]


class _CommandPlugin:
    def __init__(self, name, fail=False):
        self.name, self.fail = name, fail

    @dqtool.hookimpl
    def register_commands(self, cli):
        if self.fail:
            raise RuntimeError("boom")

        @click.command(name=self.name)
        def command():
            click.echo("plugin command")

        cli.add_command(command)


def test_plugin_commands_cannot_replace_builtins_and_a_failing_one_is_skipped(capsys):
    from dqtool.cli.main import add_plugin_commands

    clash, broken, fresh = _CommandPlugin("pose"), _CommandPlugin("x", fail=True), _CommandPlugin("hello")
    names = ["dqtool-clash", "dqtool-failing", "dqtool-fresh"]
    before = len(plugins.load_failures)
    for plugin, name in zip((clash, broken, fresh), names):
        plugins.pm.register(plugin, name=name)
    try:
        group = click.Group()
        add_plugin_commands(group)
        err = capsys.readouterr().err
        assert "plugin 'dqtool-clash': command 'pose' is already provided by 'dqtool.default_plugins.commands'" in err
        assert "plugin 'dqtool-failing' skipped: it failed to add its commands: RuntimeError: boom" in err
        assert group.commands["pose"].callback.__module__ == "dqtool.cli.pose"
        assert "hello" in group.commands
    finally:
        for name in names:
            plugins.pm.unregister(name=name)
        del plugins.load_failures[before:]


def test_the_example_plugin_is_installed_and_loaded(run_cli):
    pytest.importorskip("dqtool_example")
    code, out, _ = run_cli("plugins", "--format", "json")
    assert code == 0
    example = next(p for p in json.loads(out) if p["name"] == "dqtool-example")
    assert example["version"] == "0.1.0"
    assert example["provides"]["skinning_methods"] == ["rigid"]
    assert example["provides"]["rules"] == ["EX001"]
    assert example["provides"]["commands"] == ["joints"]


@pytest.mark.parametrize("allow, loaded", [("", False), ("dqtool-example", True), ("someone-else", False)])
def test_the_allow_list_decides_which_installed_plugins_load(allow, loaded):
    pytest.importorskip("dqtool_example")
    env = {**os.environ, "DQTOOL_LOAD_PLUGINS": allow}
    done = subprocess.run(
        [sys.executable, "-m", "dqtool", "plugins", "--format", "json"], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    names = {p["name"] for p in json.loads(done.stdout)}
    assert ("dqtool-example" in names) is loaded
    assert set(plugins.DEFAULT_PLUGINS) <= names


class _FailingReader:
    """Reads ``.fail`` files by raising what the file names: ``ValueError`` (bad data) or ``KeyError`` (a bug)."""

    __name__ = "dqtool-failing-reader"

    @dqtool.hookimpl
    def register_readers(self, register):
        def read(path):
            error = {"ValueError": ValueError, "KeyError": KeyError, "TypeError": TypeError}[path.read_text().strip()]
            raise error("from the reader")

        register((".fail",), read, name="failing")


@pytest.mark.parametrize("raised", ["KeyError", "TypeError"])
def test_a_readers_programming_error_is_an_internal_error_not_bad_input(raised, run_cli, tmp_path):
    from dqtool.io.files import load

    path = tmp_path / "asset.fail"
    path.write_text(raised)
    with registered_plugin(_FailingReader(), "dqtool-failing-reader"):
        with pytest.raises({"KeyError": KeyError, "TypeError": TypeError}[raised]):
            load(path)
        code, _, stderr = run_cli("inspect", path)
    assert code == 2
    assert stderr.startswith(f"dqtool: internal error: {raised}:") and "rerun with --debug" in stderr


def test_a_value_error_while_reading_is_bad_input(run_cli, tmp_path):
    from dqtool.errors import InputError
    from dqtool.io.files import load

    path = tmp_path / "asset.fail"
    path.write_text("ValueError")
    with registered_plugin(_FailingReader(), "dqtool-failing-reader"):
        with pytest.raises(InputError, match="cannot read: ValueError: from the reader"):
            load(path)
        code, _, stderr = run_cli("inspect", path)
    assert code == 2
    assert stderr == f"dqtool: {path}: cannot read: ValueError: from the reader\n"


def test_a_plugin_load_cut_short_is_taken_up_by_the_next_call(monkeypatch):
    pytest.importorskip("dqtool_example")
    plugins.load_plugins()
    example = plugins.pm.get_plugin("dqtool-example")
    plugins.pm.unregister(name="dqtool-example")
    monkeypatch.setattr(plugins, "_loaded", False)
    real = plugins.load_entry_point
    calls = []

    def interrupted_once(entry_point):
        calls.append(entry_point.name)
        if len(calls) == 1:
            raise KeyboardInterrupt  # what a signal does in the middle of an import
        return real(entry_point)

    monkeypatch.setattr(plugins, "load_entry_point", interrupted_once)
    try:
        with pytest.raises(KeyboardInterrupt):
            plugins.load_plugins()
        assert not plugins._loaded
        assert "rigid" in plugins.skinning_methods()  # the next call finishes the load
        assert plugins._loaded and calls == ["dqtool-example", "dqtool-example"]
    finally:
        if plugins.pm.get_plugin("dqtool-example") is None:
            plugins.pm.register(example, name="dqtool-example")
