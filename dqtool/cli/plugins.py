"""``dqtool plugins``: what plugins are loaded and what each provides."""

from __future__ import annotations

import click
from rich.markup import escape
from rich.table import Table

from .. import plugins
from .common import echo_json, format_option, stdout_console


@click.command()
@format_option("text", "json")
def command(output_format: str) -> None:
    """List loaded plugins (built-in ones included) and what each provides."""
    described = plugins.describe()
    if output_format == "json":
        echo_json(described)
        return
    table = Table(title="dqtool plugins")
    for column in ("name", "version", "provides"):
        table.add_column(column)
    for plugin in described:
        if not plugin["loaded"]:
            table.add_row(escape(plugin["name"]), "-", f"[red]not loaded[/red]: {escape(plugin['error'])}")
            continue
        provides = "; ".join(f"{kind}: {', '.join(items)}" for kind, items in plugin["provides"].items())
        version = plugin["version"] or ("built-in" if plugin["builtin"] else "-")
        table.add_row(escape(plugin["name"]), version, escape(provides) or "-")
    stdout_console.print(table)
