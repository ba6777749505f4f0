"""``dqtool align``: re-orient joint frames so one local axis runs along every limb, deformation unchanged."""

from __future__ import annotations

import click
import numpy as np

from ..rig.align import joint_corrections, reorient
from ..rig.rules import AXES, DEFAULT_TOLERANCE_DEG
from .common import compress_option, load_asset, save_asset


@click.command()
@click.argument("asset", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Where to write the result.")
@click.option(
    "--axis",
    type=click.Choice(list(AXES)),
    default="+y",
    show_default=True,
    help="The local axis that should run from each joint toward its child.",
)
@click.option(
    "--tolerance",
    "tolerance_deg",
    type=float,
    default=DEFAULT_TOLERANCE_DEG,
    show_default=True,
    metavar="DEG",
    help="A joint with several children already within this angle is left as it is.",
)
@compress_option
def command(asset: str, output: str, axis: str, tolerance_deg: float, compress: str | None) -> None:
    """Turn the joint frames of ASSET so AXIS runs toward each joint's child, and write OUTPUT.

    Inverse bind matrices, child transforms and every animation channel are compensated, so every pose deforms
    exactly as before.  Leaf joints take their parent's correction.  Refused (exit 2) when a joint that must turn
    has a non-uniform scale, which the turned frame could only hold as a shear.
    """
    source = load_asset(asset)
    corrections = joint_corrections(source, axis, tolerance_deg)
    written = save_asset(reorient(source, corrections), output, inputs=(asset,), compress=compress)
    turned = np.abs(corrections[:, 3]) < 1.0 - 1e-15
    joints = {int(n) for skin in source.skins for n in skin.joints}
    click.echo(
        f"{written[0]}: {int(turned.sum())} of {len(joints)} joints re-oriented so that {axis} runs along the limb",
        err=True,
    )
