"""``dqtool uv``: an xatlas UV atlas for every primitive without texture coordinates, the rig left as it poses."""

from __future__ import annotations

import click

from .. import uv
from ..io import files
from .common import compress_option, load_asset, progress, save_asset

LARGE_MESH_TRIANGLES = 20_000
"""From this many triangles to unwrap, a terminal shows a progress bar."""


def unwrap_with_progress(asset, **options):
    """:func:`dqtool.uv.unwrap` with a progress bar (on a terminal, for large meshes); returns ``(asset, report)``."""
    total = uv.triangle_count(asset, force=options.get("force", False))
    if total < LARGE_MESH_TRIANGLES:
        return uv.unwrap(asset, **options)
    with progress("unwrapping", total) as advance:
        return uv.unwrap(asset, progress=advance, **options)


def echo_report(output, report) -> None:
    for note in report.notes if files.suffix_of(output).startswith(".usd") else ():
        click.echo(f"dqtool: warning: {note}", err=True)
    for line in report.primitives:
        click.echo(f"{output}: {line.line()}", err=True)
    if report.kept:
        click.echo(
            f"{output}: {len(report.kept)} primitive(s) with texture coordinates kept as they were "
            "(dqtool uv --force unwraps them too)",
            err=True,
        )


@click.command()
@click.argument("asset", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output asset (.glb/.gltf: TEXCOORD_n; USD: primvars:st, st1..).",
)
@click.option(
    "--set",
    "texcoord_set",
    type=click.IntRange(min=0),
    default=None,
    help="TEXCOORD_n to write (an existing set is replaced) [default: the first free set].",
)
@click.option("--force", is_flag=True, help="Unwrap primitives that already have texture coordinates too.")
@click.option(
    "--resolution",
    type=click.IntRange(min=1),
    default=uv.DEFAULT_RESOLUTION,
    show_default=True,
    help="Atlas size in pixels (xatlas fits its texel density to it roughly; the summary gives its size).",
)
@click.option(
    "--padding",
    type=click.IntRange(min=0),
    default=uv.DEFAULT_PADDING,
    show_default=True,
    help="Pixels between charts.",
)
@compress_option
def command(
    asset: str,
    output: str,
    texcoord_set: int | None,
    force: bool,
    resolution: int,
    padding: int,
    compress: str | None,
) -> None:
    """Give every mesh primitive without texture coordinates (all with --force) an xatlas atlas in [0, 1].

    Vertices on chart seams are split; every vertex attribute (skin weights, morph targets, colours, custom
    attributes) follows, so the rig poses exactly as before.  One summary line per primitive on stderr.
    """
    files.check_output(output, (asset,))
    source = load_asset(asset)
    unwrapped, report = unwrap_with_progress(
        source, texcoord_set=texcoord_set, force=force, resolution=resolution, padding=padding
    )
    save_asset(unwrapped, output, inputs=(asset,), compress=compress)
    echo_report(output, report)
