"""``dqtool template``: write one of the built-in template rigs (``dqtool.individualize.templates``)."""

from __future__ import annotations

from pathlib import Path

import click

from .. import plugins
from ..errors import UsageError
from ..individualize.templates import TEMPLATES
from ..io import files
from .common import compress_option, save_asset


@click.command()
@click.argument("name", metavar="NAME", type=click.Choice(sorted(TEMPLATES)))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output asset: .glb, .gltf, .usda, .usdc, .usd or .usdz.",
)
@click.option(
    "--animation/--no-animation",
    default=True,
    show_default=True,
    help="Include the template's animation (human: walk; arm, leg: flex).",
)
@compress_option
def command(name: str, output: str, animation: bool, compress: str | None) -> None:
    """Write the built-in template NAME (human, arm or leg): a closed skinned mesh with adult proportions (the
    mean of the male and female ANSUR II medians).

    human: the whole body in an A-pose (animation: walk); arm, leg: the left arm or leg alone, where it is on the
    human (animation: flex).  The same bytes on every run.
    """
    check_writable(output)
    asset = TEMPLATES[name]()
    if not animation:
        asset.animations = []
    save_asset(asset, output, compress=compress)
    primitive = asset.meshes[0].primitives[0]
    moving = ", ".join(f"animation {a.name!r} ({a.duration:g} s)" for a in asset.animations) or "no animation"
    click.echo(
        f"{output}: template {name}: {primitive.vertex_count} vertices, {len(primitive.triangles())} "
        f"triangles, {len(asset.skins[0].joints)} joints, {moving}",
        err=True,
    )


def check_writable(output: str) -> None:
    """Refuse an output dqtool cannot write before spending seconds on building the template."""
    files.check_output(output)
    if files.suffix_of(output) not in plugins.writers():
        known = ", ".join(sorted(plugins.writers()))
        raise UsageError(f"no writer for {Path(output).suffix or 'files without a suffix'} (writable: {known})", output)
