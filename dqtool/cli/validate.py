"""``dqtool validate``: check a rig against the rules DQ001... (and any plugin's); exit 1 on an error finding."""

from __future__ import annotations

import click

from ..batch import expand_inputs
from ..io.files import load
from ..rig.report_formats import render, render_text
from ..rig.rules import AXES, DEFAULT_TOLERANCE_DEG, ORDERS
from ..rig.validate import validate
from . import batch
from .batch import FileResult, batch_options
from .common import format_option, stdout_console


@click.command()
@click.argument("assets", nargs=-1, required=True, type=click.Path(), metavar="ASSET...")
@click.option(
    "--axis",
    type=click.Choice(list(AXES) + ["auto"]),
    default="auto",
    show_default=True,
    help="The local limb axis every joint should point along its limb; auto (as in pose and bake) "
    "detects the best fit per skin.",
)
@click.option(
    "--order",
    type=click.Choice(ORDERS),
    default="depth",
    show_default=True,
    help="Joint order rule: depth (DQ001 and DQ002) or parents-first (DQ002 only).",
)
@click.option("--select", metavar="RULES", help="Comma-separated rule codes or prefixes to run (default: all).")
@click.option("--ignore", metavar="RULES", help="Comma-separated rule codes or prefixes to leave out.")
@click.option(
    "--tolerance",
    "tolerance_deg",
    type=float,
    default=DEFAULT_TOLERANCE_DEG,
    show_default=True,
    metavar="DEG",
    help="Largest angle in degrees between a joint's limb axis and its limb.",
)
@format_option("text", "json", "sarif", "junit")
@batch_options
def command(
    assets: tuple[str, ...],
    axis: str,
    order: str,
    select: str | None,
    ignore: str | None,
    tolerance_deg: float,
    output_format: str,
    jobs: int | None,
    scheduler: str | None,
    pattern: str | None,
) -> int:
    """Check ASSET against what dual quaternion skinning with bulge compensation needs.

    Several ASSETs (a folder: every glTF/USD file under it) are checked at once (--jobs processes, or the Dask
    --scheduler's workers), one result line each as each finishes (JSON lines with --format json).  Exit code 0 when no finding is an error, 1 when one is, 2 when an ASSET cannot be read (several: the worst).
    """
    options = dict(axis=axis, order=order, select=select, ignore=ignore, tolerance_deg=tolerance_deg)
    paths, _ = expand_inputs(assets, pattern)
    if len(assets) > 1 or paths != list(assets) or scheduler:
        if output_format in ("sarif", "junit"):
            raise click.UsageError(f"--format {output_format} takes one ASSET; use text or json for several")
        return batch.report(batch.run(validate_file, paths, options, jobs, scheduler), output_format, len(paths))
    asset = assets[0]
    report = validate(load(asset), **options)
    report.source = asset
    rendered = render(report, output_format)
    if rendered is None:
        render_text(report, stdout_console)
    else:
        click.echo(rendered)
    return report.exit_code


def validate_file(path: str, **options) -> FileResult:
    """One file of a many-file ``validate``: its summary line and its JSON report."""
    from ..rig.report_formats import to_json
    from ..rig.rules import Severity

    report = validate(load(path), **options)
    report.source = path
    counts = {str(s): report.count(s) for s in Severity}
    verdict = "problems" if report.exit_code else "ok"
    line = (
        f"{path}: {verdict} ("
        + ", ".join(f"{n} {name}{'' if n == 1 or name == 'info' else 's'}" for name, n in counts.items())
        + ")"
    )
    data = to_json(report)
    data["exit_code"] = report.exit_code
    return FileResult(path, report.exit_code, line, data)
