"""``dqtool methods``: the registered skinning methods and their parameters."""

from __future__ import annotations

import click
from rich.markup import escape
from rich.table import Table

from .. import plugins
from .common import echo_json, format_option, stdout_console


def method_table() -> list[dict]:
    registered = plugins.registry("skinning_methods")
    return [
        {
            "name": method.name,
            "description": method.description,
            "plugin": registered.owners[name],
            "parameters": [{"name": p.name, "default": p.default, "help": p.help} for p in method.params],
        }
        for name, method in sorted(registered.items.items())
    ]


@click.command()
@format_option("text", "json")
def command(output_format: str) -> None:
    """List skinning methods (built-in and from plugins) with their parameters."""
    methods = method_table()
    if output_format == "json":
        echo_json(methods)
        return
    table = Table(title="skinning methods")
    for column in ("method", "description", "parameters", "plugin"):
        table.add_column(column)
    for m in methods:
        params = "\n".join(f"{p['name']} = {p['default']}: {p['help']}" for p in m["parameters"]) or "-"
        table.add_row(escape(m["name"]), escape(m["description"]), escape(params), escape(m["plugin"]))
    stdout_console.print(table)
