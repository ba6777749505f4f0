"""``dqtool convert``: move a rig with its animation between glTF and USD (or between glTF flavours)."""

from __future__ import annotations

import click

from .common import compress_option, load_asset, save_asset


@click.command()
@click.argument("source", type=click.Path(dir_okay=False))
@click.argument("output", type=click.Path(dir_okay=False))
@compress_option
def command(source: str, output: str, compress: str | None) -> None:
    """Read SOURCE and write it as OUTPUT; the suffix picks the format (.glb .gltf .usda .usdc .usd .usdz)."""
    asset = load_asset(source)
    written = save_asset(asset, output, inputs=(source,), compress=compress)
    click.echo(
        f"{written[0]}: {len(asset.skins)} skins, {len(asset.meshes)} meshes, {len(asset.animations)} animations",
        err=True,
    )
