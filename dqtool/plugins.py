"""The plugin manager: built-in default plugins first, then installed ones (entry-point group ``dqtool``).

Set ``DQTOOL_LOAD_PLUGINS`` to a comma-separated list of distribution names to load only those third-party
plugins (an empty string loads none); unset, every installed plugin loads.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pluggy

from . import hookspecs
from .errors import PluginError

DEFAULT_PLUGINS = (
    "dqtool.default_plugins.formats",
    "dqtool.default_plugins.methods",
    "dqtool.default_plugins.rules",
    "dqtool.default_plugins.commands",
)

pm = pluggy.PluginManager("dqtool")
pm.add_hookspecs(hookspecs)

_loaded = False
_versions: dict[str, str] = {}
load_failures: list[dict[str, str]] = []
"""``{name, error}`` per installed plugin that failed to load or to add its commands (``dqtool plugins`` lists
them); each was skipped with a warning on stderr."""


def _report_failure(name: str, what: str, error: Exception) -> None:
    message = f"{what}: {error.__class__.__name__}: {error}"
    load_failures.append({"name": name, "error": message})
    print(f"dqtool: warning: plugin {name!r} skipped: {message}", file=sys.stderr)


def load_plugins() -> pluggy.PluginManager:
    """Register the default plugins and the allowed entry-point plugins, once.

    A plugin that fails to import is skipped with a one-line warning on stderr, so one broken package does not
    take every command down with it.  A load cut short (an interrupt, a timeout's signal) is taken up where it
    stopped by the next call: only a finished load counts.
    """
    global _loaded
    if _loaded:
        return pm
    for name in DEFAULT_PLUGINS:
        if pm.get_plugin(name) is None:
            pm.register(importlib.import_module(name), name=name)
    for entry_point in _allowed_entry_points():
        load_entry_point(entry_point)
    _loaded = True
    return pm


def load_entry_point(entry_point) -> bool:
    """Import and register one installed plugin; on failure report it and return False."""
    try:
        pm.register(entry_point.load(), name=entry_point.name)
    except Exception as error:  # a third party's bug: report it, keep the tool usable
        _report_failure(entry_point.name, "it failed to load", error)
        return False
    if entry_point.dist is not None:
        _versions[entry_point.name] = entry_point.dist.version
    return True


def _allowed_entry_points() -> list:
    """Entry points of group ``dqtool`` not yet registered, filtered by ``DQTOOL_LOAD_PLUGINS`` when it is set."""
    from .discovery import entry_points

    allow = os.environ.get("DQTOOL_LOAD_PLUGINS")
    wanted = None if allow is None else {n.strip() for n in allow.split(",") if n.strip()}
    return [
        ep
        for ep in entry_points(group="dqtool")
        if pm.get_plugin(ep.name) is None and (wanted is None or (ep.dist is not None and ep.dist.name in wanted))
    ]


@dataclass
class Registry:
    """What the plugins registered through one hook, by key, with the plugin that registered each."""

    kind: str
    items: dict[str, Any] = field(default_factory=dict)
    owners: dict[str, str] = field(default_factory=dict)

    def add(self, key: str, item: Any, owner: str) -> None:
        if key in self.items:
            raise PluginError(f"{self.kind} {key!r} registered twice: by {self.owners[key]} and by {owner}")
        self.items[key] = item
        self.owners[key] = owner


def implementations(hook_name: str) -> list[tuple[str, Callable]]:
    """``(plugin name, hook function)`` of every implementation of a hook, built-in plugins first.

    Goes through pluggy's own records, so an implementation registered under another name (``specname=``)
    counts too.
    """
    load_plugins()
    impls = getattr(pm.hook, hook_name).get_hookimpls()
    ordered = sorted(impls, key=lambda impl: impl.plugin_name not in DEFAULT_PLUGINS)
    return [(impl.plugin_name, impl.function) for impl in ordered]


def _collect(hook_name: str, kind: str, adapt: Callable[..., list[tuple[str, Any]]]) -> Registry:
    """Call one registry hook on every plugin, one plugin at a time so each item knows its owner.

    Raises:
        PluginError: a plugin registered a key twice or called ``register`` with the wrong arguments.
    """
    registry = Registry(kind)
    for owner, function in implementations(hook_name):
        function(register=_register_into(registry, owner, hook_name, adapt))
    return registry


def _register_into(
    registry: Registry, owner: str, hook_name: str, adapt: Callable[..., list[tuple[str, Any]]]
) -> Callable[..., None]:
    """The ``register`` callback one plugin's hook gets: it adds what the plugin registers under its name."""

    def register(*args, **kwargs):
        try:
            pairs = adapt(*args, **kwargs)
        except TypeError as error:
            raise PluginError(f"plugin {owner}: bad call to register() in {hook_name}: {error}") from None
        for key, item in pairs:
            registry.add(key, item, owner)

    return register


@dataclass(frozen=True)
class FormatHandler:
    """A reader or writer: the function, the suffixes it handles and a display name."""

    name: str
    suffixes: tuple[str, ...]
    function: Callable


def _format_adapter(suffixes, function, name=None):
    if isinstance(suffixes, str):
        suffixes = (suffixes,)
    handler = FormatHandler(name or function.__module__, tuple(s.lower() for s in suffixes), function)
    return [(s, handler) for s in handler.suffixes]


def _named(item) -> list[tuple[str, Any]]:
    return [(item.name, item)]


def _coded(rule) -> list[tuple[str, Any]]:
    return [(rule.code, rule)]


REGISTRY_HOOKS = {
    "skinning_methods": ("register_skinning_methods", "skinning method", _named),
    "readers": ("register_readers", "reader for suffix", _format_adapter),
    "writers": ("register_writers", "writer for suffix", _format_adapter),
    "rules": ("register_rules", "rule", _coded),
}


def registry(kind: str) -> Registry:
    """Everything registered through one registry hook (a key of ``REGISTRY_HOOKS``), with owners."""
    hook_name, label, adapt = REGISTRY_HOOKS[kind]
    return _collect(hook_name, label, adapt)


def skinning_methods() -> dict[str, Any]:
    """Skinning methods by name."""
    return registry("skinning_methods").items


def readers() -> dict[str, FormatHandler]:
    """Readers by lower-case file suffix (``.glb``)."""
    return registry("readers").items


def writers() -> dict[str, FormatHandler]:
    """Writers by lower-case file suffix."""
    return registry("writers").items


def rules() -> dict[str, Any]:
    """Validation rules by code."""
    return registry("rules").items


def plugin_commands() -> list[tuple[str, dict[str, Any]]]:
    """``(plugin name, {command name: click command})`` per plugin, each plugin's commands gathered on its own.

    A plugin whose ``register_commands`` fails is reported on stderr and contributes nothing.
    """
    import click

    result = []
    for owner, function in implementations("register_commands"):
        scratch = click.Group()
        try:
            function(cli=scratch)
        except Exception as error:  # a third party's bug: the other commands must still work
            _report_failure(owner, "it failed to add its commands", error)
            continue
        result.append((owner, dict(scratch.commands)))
    return result


def describe() -> list[dict[str, Any]]:
    """What each plugin provides, for ``dqtool plugins``: a list of ``{name, version, builtin, loaded, hooks,
    provides}``, then ``{name, loaded: false, error}`` for each plugin that was skipped."""
    load_plugins()
    registries = {kind: registry(kind) for kind in REGISTRY_HOOKS}
    commands = dict(plugin_commands())
    result = []
    for plugin in pm.get_plugins():
        name = pm.get_name(plugin)
        provides = {
            kind: sorted(k for k, owner in reg.owners.items() if owner == name) for kind, reg in registries.items()
        }
        hooks = sorted(h.name for h in pm.get_hookcallers(plugin) or [])
        provides["commands"] = sorted(commands.get(name, {}))
        result.append(
            {
                "name": name,
                "version": _versions.get(name),
                "builtin": name in DEFAULT_PLUGINS,
                "loaded": True,
                "hooks": hooks,
                "provides": {k: v for k, v in provides.items() if v},
            }
        )
    failed = [{"name": f["name"], "loaded": False, "error": f["error"]} for f in load_failures]
    return sorted(result, key=lambda p: (not p["builtin"], p["name"])) + failed
