"""``dqtool validate``: check a rig against the rules DQ001... (and any plugin's); exit 1 on an error finding."""

from __future__ import annotations

import click

from ..io.files import load
from ..rig.report_formats import render, render_text
from ..rig.rules import AXES, DEFAULT_TOLERANCE_DEG, ORDERS
from ..rig.validate import validate
from .common import format_option, stdout_console


@click.command()
@click.argument("asset", type=click.Path(dir_okay=False))
@click.option("--axis", type=click.Choice(list(AXES) + ["auto"]), default="+y", show_default=True,
              help="The local limb axis every joint should point along its limb; auto detects the best fit.")
@click.option("--order", type=click.Choice(ORDERS), default="depth", show_default=True,
              help="Joint order rule: depth (DQ001 and DQ002) or parents-first (DQ002 only).")
@click.option("--select", metavar="RULES", help="Comma-separated rule codes or prefixes to run (default: all).")
@click.option("--ignore", metavar="RULES", help="Comma-separated rule codes or prefixes to leave out.")
@click.option("--tolerance", "tolerance_deg", type=float, default=DEFAULT_TOLERANCE_DEG, show_default=True,
              metavar="DEG", help="Largest angle in degrees between a joint's limb axis and its limb.")
@format_option("text", "json", "sarif", "junit")
def command(asset: str, axis: str, order: str, select: str | None, ignore: str | None, tolerance_deg: float,
            output_format: str) -> int:  # fmt: skip
    """Check ASSET against what dual quaternion skinning with bulge compensation needs.

    Exit code 0 when no finding is an error, 1 when one is, 2 when ASSET cannot be read.
    """
    report = validate(load(asset), axis=axis, order=order, select=select, ignore=ignore,
                      tolerance_deg=tolerance_deg)  # fmt: skip
    report.source = asset
    rendered = render(report, output_format)
    if rendered is None:
        render_text(report, stdout_console)
    else:
        click.echo(rendered)
    return report.exit_code
