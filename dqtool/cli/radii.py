"""``dqtool radii``: precompute per-vertex joint radii and store them in the asset."""

from __future__ import annotations

import click
import numpy as np

from ..io import files
from ..skinning.pipeline import RADIUS_ATTRIBUTE, attach_radii, skinned_primitives
from .common import compress_option, load_asset, save_asset
from .skinning_options import AXES


@click.command()
@click.argument("asset", type=click.Path(dir_okay=False))
@click.option(
    "--axis",
    default="+y",
    show_default=True,
    type=click.Choice(AXES),
    help="Signed local limb axis (for end joints' segments).",
)
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output asset (.glb/.gltf: vertex attribute _DQ_RADIUS; USD: primvars:dqtool:jointRadius).",
)
@compress_option
def command(asset: str, axis: str, output: str, compress: str | None) -> None:
    """Compute each skinned vertex's rest distance to the nearest bone segment and store it.

    dqs-bc then reads the stored radii instead of computing them for every pose.
    """
    source = load_asset(asset)
    attach_radii(source, axis=axis)
    save_asset(source, output, inputs=(asset,), compress=compress)
    radii = np.concatenate([p.attributes[RADIUS_ATTRIBUTE] for _, _, p in skinned_primitives(source)])
    stored_as = "primvars:dqtool:jointRadius" if files.suffix_of(output).startswith(".usd") else RADIUS_ATTRIBUTE
    click.echo(
        f"{output}: joint radii ({stored_as}) on {radii.size} vertices, "
        f"min {radii.min():.4g}, median {np.median(radii):.4g}, max {radii.max():.4g}",
        err=True,
    )
