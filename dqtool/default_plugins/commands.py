"""Built-in commands, each a module in ``dqtool.cli`` exposing a click command named ``command``."""

from __future__ import annotations

from dqtool import hookimpl

COMMANDS = (
    "inspect",
    "plugins",
    "methods",
    "pose",
    "radii",
    "validate",
    "reorder",
    "align",
    "bake",
    "convert",
    "profiles",
    "measure",
    "individualize",
    "report",
    "template",
    "compare",
    "uv",
)


@hookimpl
def register_commands(cli):
    from dqtool.cli.lazy import LazyCommand  # each module is imported when its command runs

    for name in COMMANDS:
        cli.add_command(LazyCommand(name, f"dqtool.cli.{name}"), name=name)
