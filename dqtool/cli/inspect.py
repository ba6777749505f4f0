"""``dqtool inspect``: skins, meshes, animations and morph targets of an asset, as tables or JSON."""

from __future__ import annotations

import click
from rich.markup import escape
from rich.table import Table

from ..describe import describe
from ..io.files import load
from .common import echo_json, format_option, stdout_console


@click.command()
@click.argument("asset", type=click.Path(dir_okay=False))
@format_option("text", "json")
def command(asset: str, output_format: str) -> None:
    """Describe ASSET (glTF or USD): skins and joint depths, primitives, animations, morph targets.

    The JSON schema is documented in ``dqtool/describe.py`` and stable.
    """
    report = describe(load(asset))
    if output_format == "json":
        echo_json(report)
    else:
        render(report)


def render(report: dict) -> None:
    console = stdout_console
    console.print(f"[bold]{escape(str(report['file']))}[/bold] ({report['format']})")
    for skin in report["skins"]:
        table = Table(title=escape(f"skin {skin['index']} {skin['name']!r}: {skin['joint_count']} joints, "
                                   f"root {skin['root']!r}, depth {skin['max_depth']}"))
        for column in ("#", "joint", "parent", "depth"):
            table.add_column(column)
        for j, joint in enumerate(skin["joints"]):
            parent = "-" if joint["parent"] is None else str(joint["parent"])
            table.add_row(str(j), escape(joint["name"]), parent, str(joint["depth"]))
        console.print(table)
    table = Table(title="meshes")
    for column in ("mesh", "prim", "vertices", "triangles", "max infl.", "morph targets", "attributes"):
        table.add_column(column)
    for mesh in report["meshes"]:
        for p, prim in enumerate(mesh["primitives"]):
            table.add_row(escape(f"{mesh['index']} {mesh['name']}"), str(p), str(prim["vertex_count"]),
                          str(prim["triangle_count"]), str(prim["max_influences"]), str(prim["morph_target_count"]),
                          " ".join(prim["attributes"]))
    console.print(table)
    if report["animations"]:
        table = Table(title="animations")
        for column in ("#", "name", "duration (s)", "channels", "interpolations"):
            table.add_column(column)
        for anim in report["animations"]:
            kinds = ", ".join(f"{k} {n}" for k, n in anim["interpolations"].items())
            table.add_row(str(anim["index"]), escape(anim["name"]), f"{anim['duration']:.3f}", str(anim["channel_count"]), kinds)
        console.print(table)
    for warning in report["warnings"]:
        console.print(f"[yellow]warning:[/yellow] {escape(warning)}")
