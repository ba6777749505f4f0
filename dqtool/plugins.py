"""The plugin manager: built-in default plugins first, then installed ones (entry-point group ``dqtool``).

Set ``DQTOOL_LOAD_PLUGINS`` to a comma-separated list of distribution names to load only those third-party
plugins (an empty string loads none); unset, every installed plugin loads.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass, field
from typing import Any, Callable

import pluggy

from . import hookspecs

DEFAULT_PLUGINS = (
    "dqtool.default_plugins.formats",
    "dqtool.default_plugins.methods",
    "dqtool.default_plugins.rules",
    "dqtool.default_plugins.commands",
)

pm = pluggy.PluginManager("dqtool")
pm.add_hookspecs(hookspecs)

_loaded = False


def load_plugins() -> pluggy.PluginManager:
    """Register the default plugins and the allowed entry-point plugins, once."""
    global _loaded
    if _loaded:
        return pm
    _loaded = True
    for name in DEFAULT_PLUGINS:
        pm.register(importlib.import_module(name), name=name)
    allow = os.environ.get("DQTOOL_LOAD_PLUGINS")
    if allow is None:
        pm.load_setuptools_entrypoints("dqtool")
    else:
        wanted = {n.strip() for n in allow.split(",") if n.strip()}
        if wanted:
            from importlib.metadata import entry_points

            for ep in entry_points(group="dqtool"):
                if ep.dist is not None and ep.dist.name in wanted and pm.get_plugin(ep.name) is None:
                    pm.register(ep.load(), name=ep.name)
    return pm


@dataclass
class Registry:
    """What the plugins registered through one hook, by key, with the plugin that registered each."""

    kind: str
    items: dict[str, Any] = field(default_factory=dict)
    owners: dict[str, str] = field(default_factory=dict)

    def add(self, key: str, item: Any, owner: str) -> None:
        if key in self.items:
            raise ValueError(f"{self.kind} {key!r} registered twice: by {self.owners[key]} and by {owner}")
        self.items[key] = item
        self.owners[key] = owner


def _collect(hook_name: str, kind: str, adapt: Callable[..., list[tuple[str, Any]]]) -> Registry:
    """Call one registry hook on every plugin, one plugin at a time so each item knows its owner."""
    load_plugins()
    registry = Registry(kind)
    for plugin in pm.get_plugins():
        impl = getattr(plugin, hook_name, None)
        if impl is None or not getattr(impl, "dqtool_impl", None):
            continue
        owner = pm.get_name(plugin) or repr(plugin)

        def register(*args, **kwargs):
            for key, item in adapt(*args, **kwargs):
                registry.add(key, item, owner)

        impl(register=register)
    return registry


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


def _commands_of(plugin) -> list[str]:
    """Names of the commands a plugin adds, found by letting it add them to a scratch group."""
    import click

    scratch = click.Group()
    plugin.register_commands(cli=scratch)
    return sorted(scratch.commands)


def describe() -> list[dict[str, Any]]:
    """What each loaded plugin provides, for ``dqtool plugins``: a list of ``{name, version, hooks, provides}``."""
    load_plugins()
    registries = {kind: registry(kind) for kind in REGISTRY_HOOKS}
    versions = {pm.get_name(p): dist.version for p, dist in pm.list_plugin_distinfo()}
    result = []
    for plugin in pm.get_plugins():
        name = pm.get_name(plugin)
        provides = {
            kind: sorted(k for k, owner in reg.owners.items() if owner == name) for kind, reg in registries.items()
        }
        hooks = sorted(h.name for h in pm.get_hookcallers(plugin) or [])
        if "register_commands" in hooks:
            provides["commands"] = _commands_of(plugin)
        result.append(
            {
                "name": name,
                "version": versions.get(name),
                "builtin": name in DEFAULT_PLUGINS,
                "hooks": hooks,
                "provides": {k: v for k, v in provides.items() if v},
            }
        )
    return sorted(result, key=lambda p: (not p["builtin"], p["name"]))
