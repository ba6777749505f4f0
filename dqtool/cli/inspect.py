"""``dqtool inspect``: skins, meshes, animations and morph targets of an asset, as tables or JSON."""

from __future__ import annotations

from collections.abc import Iterator
from itertools import islice

import click
from rich.markup import escape
from rich.table import Table

from ..describe import describe
from ..io.files import load
from . import session
from .common import echo_json, format_option, stdout_console

TABLE_ROWS = 200
"""Rows the text output shows per table (joints of a skin, mesh primitives, animations) before it says how many
more there are; ``--full`` shows every row (as plain columns past this many: a rich table of 60,000 rows takes a
minute to lay out)."""


@click.command()
@click.argument("asset", type=click.Path(dir_okay=False))
@format_option("text", "json")
@click.option(
    "--full",
    is_flag=True,
    help=f"Text: list every joint, primitive and animation (default: the first {TABLE_ROWS} of each table).",
)
def command(asset: str, output_format: str, full: bool) -> None:
    """Describe ASSET (glTF or USD): skins and joint depths, primitives, animations, morph targets.

    The JSON schema is documented in ``dqtool/describe.py`` and stable; it always lists everything.
    """
    report = describe(load(asset, session.current().read_options))  # the report lists the reader's warnings
    if output_format == "json":
        echo_json(report)
    else:
        render(report, full)


def render(report: dict, full: bool = False) -> None:
    console = stdout_console
    console.print(f"[bold]{escape(str(report['file']))}[/bold] ({report['format']})")
    for skin in report["skins"]:
        title = (
            f"skin {skin['index']} {skin['name']!r}: {skin['joint_count']} joints, root {skin['root']!r}, "
            f"depth {skin['max_depth']}"
        )
        rows = (
            [str(j), joint["name"], "-" if joint["parent"] is None else str(joint["parent"]), str(joint["depth"])]
            for j, joint in enumerate(skin["joints"])
        )
        _table(title, ("#", "joint", "parent", "depth"), rows, skin["joint_count"], "joints", full)
    rows = (
        [
            f"{mesh['index']} {mesh['name']}",
            str(p),
            str(prim["vertex_count"]),
            str(prim["triangle_count"]),
            str(prim["max_influences"]),
            str(prim["morph_target_count"]),
            " ".join(prim["attributes"]),
        ]
        for mesh in report["meshes"]
        for p, prim in enumerate(mesh["primitives"])
    )
    _table(
        "meshes",
        ("mesh", "prim", "vertices", "triangles", "max infl.", "morph targets", "attributes"),
        rows,
        sum(len(mesh["primitives"]) for mesh in report["meshes"]),
        "primitives",
        full,
    )
    if report["animations"]:
        rows = (
            [
                str(anim["index"]),
                anim["name"],
                f"{anim['duration']:.3f}",
                str(anim["channel_count"]),
                ", ".join(f"{k} {n}" for k, n in anim["interpolations"].items()),
            ]
            for anim in report["animations"]
        )
        _table(
            "animations",
            ("#", "name", "duration (s)", "channels", "interpolations"),
            rows,
            len(report["animations"]),
            "animations",
            full,
        )
    for warning in report["warnings"]:
        console.print(f"[yellow]warning:[/yellow] {escape(warning)}")


def _table(title: str, columns: tuple[str, ...], rows: Iterator[list[str]], count: int, what: str, full: bool):
    """Print the first TABLE_ROWS ``rows`` (``count`` in all) as a table, then a line saying how many were left
    out, or with ``full`` the rest as plain tab-separated lines."""
    table = Table(title=escape(title))
    for column in columns:
        table.add_column(column)
    for row in islice(rows, TABLE_ROWS):
        table.add_row(*(escape(cell) for cell in row))
    stdout_console.print(table)
    if count <= TABLE_ROWS:
        return
    if not full:
        stdout_console.print(
            f"... {count - TABLE_ROWS:,} more {what} (--full lists them all, --format json too)",
            markup=False,
            highlight=False,
        )
        return
    out = click.get_text_stream("stdout")
    for row in rows:
        out.write("\t".join(row) + "\n")
