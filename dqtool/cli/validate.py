"""``dqtool validate``: check a rig against the rules DQ001... (and any plugin's); exit 1 on an error finding.

The file is read leniently (:func:`dqtool.rig.validate.validate_path`): what the other commands refuse is reported
as findings (DQ101-DQ105); only a file that cannot be checked at all is an error (exit 2), and even then ``--format
sarif`` and ``junit`` write a report naming the failure.
"""

from __future__ import annotations

import click

from .. import __version__
from ..errors import InputError
from ..io.options import ReadOptions
from ..rig.report_formats import render, render_failure, render_text
from ..rig.rules import AXES, DEFAULT_TOLERANCE_DEG, ORDERS
from ..rig.validate import validate_path
from . import batch, session
from .batch import FileResult, jobs_option
from .common import format_option, stdout_console


@click.command()
@click.argument("assets", nargs=-1, required=True, type=click.Path(dir_okay=False), metavar="ASSET...")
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
@jobs_option
def command(
    assets: tuple[str, ...],
    axis: str,
    order: str,
    select: str | None,
    ignore: str | None,
    tolerance_deg: float,
    output_format: str,
    jobs: int | None,
) -> int:
    """Check ASSET against what dual quaternion skinning with bulge compensation needs.

    Several ASSETs are checked at once (--jobs processes), one result line each (JSON lines with --format json).
    What the other commands refuse in ASSET is reported as findings, all at once (DQ101-DQ105).  Exit code 0
    when no finding is an error, 1 when one is, 2 when an ASSET cannot be checked at all: not JSON, not a GLB,
    not a USD layer (several: the worst).
    """
    options = dict(axis=axis, order=order, select=select, ignore=ignore, tolerance_deg=tolerance_deg)
    read_options = session.current().read_options
    if len(assets) > 1:
        if output_format in ("sarif", "junit"):
            raise click.UsageError(f"--format {output_format} takes one ASSET; use text or json for several")
        debug = _debug()
        tasks = dict(options, read_options=read_options)  # a value the workers get
        return batch.report(batch.run(validate_file, list(assets), jobs, tasks, debug), output_format)
    asset = assets[0]
    try:
        report = validate_path(asset, read_options, **options)
    except InputError as error:  # nothing could be checked: the one-line error, and a report that says so
        failure = render_failure(asset, error.message, output_format, __version__)
        if failure is not None:
            click.echo(failure)
        raise
    rendered = render(report, output_format)
    if rendered is None:
        render_text(report, stdout_console)
    else:
        click.echo(rendered)
    return report.exit_code


def _debug() -> bool:
    root = click.get_current_context().find_root()
    return bool(root.params.get("debug"))


def validate_file(path: str, read_options: ReadOptions, **options) -> FileResult:
    """One file of a many-file ``validate``: its summary line and its JSON report."""
    from ..rig.report_formats import to_json
    from ..rig.rules import Severity

    report = validate_path(path, read_options, **options)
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
