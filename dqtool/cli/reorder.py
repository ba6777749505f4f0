"""``dqtool reorder``: rewrite each skin's joint list into depth (or parents-first) order, deformation unchanged."""

from __future__ import annotations

import click
import numpy as np

from ..rig.reorder import permute_joints, plan_reorder
from ..rig.rules import ORDERS
from .common import compress_option, load_asset, save_asset


@click.command()
@click.argument("asset", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Where to write the result.")
@click.option(
    "--order",
    type=click.Choice(ORDERS),
    default="depth",
    show_default=True,
    help="depth: sorted by depth (what dqs-bc wants); parents-first: each joint after its parent.",
)
@compress_option
def command(asset: str, output: str, order: str, compress: str | None) -> None:
    """Reorder the joints of every skin in ASSET and write OUTPUT.

    Inverse bind matrices and every JOINTS_n value follow the joints, so every pose deforms exactly as before.
    Ties keep their old order; a skin already in order is left as it is.
    """
    source = load_asset(asset)
    plans = plan_reorder(source, order)
    written = save_asset(permute_joints(source, plans), output, inputs=(asset,), compress=compress)
    for s, new_to_old in enumerate(plans):
        moved = int(np.count_nonzero(new_to_old != np.arange(len(new_to_old))))
        name = f" {source.skins[s].name!r}" if source.skins[s].name else ""
        click.echo(f"{written[0]}: skin {s}{name}: {moved} of {len(new_to_old)} joints moved ({order} order)", err=True)
