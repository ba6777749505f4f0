"""Built-in commands, each a module in ``dqtool.cli`` exposing a click command named ``command``."""

from __future__ import annotations

import importlib

from dqtool import hookimpl

COMMANDS = ("inspect", "plugins", "methods", "pose", "radii", "validate", "reorder", "align", "bake", "convert",
            "profiles", "measure", "individualize", "template", "compare")


@hookimpl
def register_commands(cli):
    for name in COMMANDS:
        cli.add_command(importlib.import_module(f"dqtool.cli.{name}").command, name=name)
