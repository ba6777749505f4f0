"""``dqtool profiles``: the built-in measurement profiles; ``dqtool profiles show NAME`` prints one as YAML."""

from __future__ import annotations

import click
from rich.markup import escape
from rich.table import Table

from .common import echo_json, format_option, stdout_console


def profile_table() -> list[dict]:
    from ..individualize.profiles import builtin_names, load_profile

    rows = []
    for name in builtin_names():
        profile = load_profile(name)
        rows.append(
            {
                "name": name,
                "description": profile.description,
                "measurements": list(profile.definitions),
                "joints": profile.all_joints(),
            }
        )
    return rows


@click.group(invoke_without_command=True)
@format_option("text", "json")
@click.pass_context
def command(context: click.Context, output_format: str) -> None:
    """List the built-in profiles (what each measurement means on a family of rigs)."""
    if context.invoked_subcommand is not None:
        return
    rows = profile_table()
    if output_format == "json":
        echo_json(rows)
        return
    table = Table(title="measurement profiles")
    for column in ("profile", "description", "measurements"):
        table.add_column(column)
    for row in rows:
        table.add_row(escape(row["name"]), escape(row["description"]), str(len(row["measurements"])))
    stdout_console.print(table)


@command.command("show")
@click.argument("name")
def show(name: str) -> None:
    """Print profile NAME (a built-in name or a profile file) as YAML."""
    from ..individualize.profiles import load_profile

    click.echo(load_profile(name).text, nl=False)
