"""``dqtool individualize``: fit a template rig to one patient's measurements; write the twin and a report."""

from __future__ import annotations

import json
from pathlib import Path

import click
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from ..errors import InputError, UsageError
from ..io.files import atomic_output
from . import batch
from .cohort import run_cohort
from .common import compress_option, echo_json, echo_warnings, format_option, load_asset, save_asset, stdout_console
from .measure import announce_detection, pick_profile


@click.command()
@click.argument("template", type=click.Path(dir_okay=False))
@click.argument("measurements", type=click.Path(dir_okay=False))
@click.option(
    "-o", "--output", default=None, type=click.Path(dir_okay=False), help="The twin (.glb/.gltf/.usda/.usdc/.usd)."
)
@click.option(
    "--out-dir",
    default=None,
    type=click.Path(file_okay=False),
    help="For a cohort (CSV, TSV, XLSX or a YAML list): write DIR/<subject>.glb, DIR/<subject>.report.json and "
    "DIR/summary.csv.",
)
@click.option(
    "--units",
    type=click.Choice(("mm", "cm", "m", "in")),
    default=None,
    help="For a cohort: the unit of values whose column and row name none [default: mm].",
)
@click.option(
    "--report-png",
    "report_png",
    is_flag=False,
    flag_value="",
    default=None,
    metavar="[FILE]",
    help="Draw the report: template and twin, front and side, each measurement where it was taken, coloured by "
    "residual, beside the table (needs the compare extra). One subject: FILE (default: OUT with .png); a cohort: "
    "DIR/<subject>.png and DIR/contact-sheet.png.",
)
@click.option("--keep-going", is_flag=True, help="For a cohort: fit the readable rows when others cannot be read.")
@batch.parallel_options
@click.option(
    "--report",
    "report_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Write the report as JSON (all lengths in mm).",
)
@click.option(
    "--profile",
    "profile_name",
    default=None,
    help="Profile name or file; overrides the measurement file's 'profile' (default: that, else detected).",
)
@click.option(
    "--allow-outside-reference",
    "allow_reason",
    metavar="REASON",
    default=None,
    help="Accept values far outside the adult reference ranges, for this reason (recorded in the report).",
)
@click.option(
    "--embed-measurements",
    is_flag=True,
    help="Record the subject code and the targets in the twin's metadata (off by default: privacy).",
)
@click.option(
    "--unwrap",
    is_flag=True,
    help="Give the twin's primitives without texture coordinates an xatlas atlas (as `dqtool uv` does).",
)
@format_option("text", "json")
@compress_option
def command(
    template: str,
    measurements: str,
    output: str,
    report_path: str | None,
    profile_name: str | None,
    allow_reason: str | None,
    embed_measurements: bool,
    unwrap: bool,
    output_format: str,
    compress: str | None = None,
    out_dir: str | None = None,
    units: str | None = None,
    keep_going: bool = False,
    jobs: int | None = None,
    scheduler: str | None = None,
    report_png: str | None = None,
) -> None:
    """Fit TEMPLATE to the sizes in MEASUREMENTS (a dqtool-measurements/1 YAML file), or every subject of a
    cohort (a CSV, TSV or XLSX table, one row per subject, or a YAML list) with --out-dir.

    Lengths scale bones along themselves, girths scale the surface round them, stature sets every unmeasured
    segment; the twin is re-measured and the report says how close each measurement came.  Exit code 1 when a
    measurement misses its tolerance (lengths 0.5% or 1 mm, girths 2% or 3 mm, stature 1%).
    """
    from ..individualize.cohort import fit_twin
    from ..individualize.cohort_table import is_cohort_file
    from ..individualize.measurements import peek_profile
    from ..individualize.report import missed, subject_report

    if allow_reason is not None and not allow_reason.strip():
        raise InputError("--allow-outside-reference needs a reason")
    if report_png is not None:
        from ..individualize.picture import require_matplotlib

        require_matplotlib("--report-png")
    if is_cohort_file(measurements):
        if out_dir is None or output or report_path or unwrap:
            raise UsageError(f"{measurements} is a cohort: give --out-dir DIR (not -o, --report or --unwrap)")
        return run_cohort(
            template,
            measurements,
            out_dir=out_dir,
            profile_name=profile_name,
            units=units,
            allow_reason=allow_reason,
            embed=embed_measurements,
            keep_going=keep_going,
            jobs=jobs,
            scheduler=scheduler,
            output_format=output_format,
            pictures=_cohort_pictures(report_png),
        )
    if output is None or out_dir is not None or units is not None or keep_going or jobs is not None or scheduler:
        raise UsageError(
            "one subject's measurement file: give -o OUT "
            "(--out-dir, --units, --keep-going, --jobs, --scheduler are for cohorts)"
        )
    source = load_asset(template)
    profile, detected = pick_profile(source, profile_name or peek_profile(measurements), relative_to=measurements)
    patient = read_checked(measurements, profile, source, allow_reason)
    announce_detection(profile, detected)  # after the file's checks: a refusal stays one line
    echo_warnings(patient.warnings)
    twin, result = fit_twin(source, profile, patient, embed_measurements)
    if unwrap:
        from .uv import echo_report, unwrap_with_progress

        twin, unwrapped = unwrap_with_progress(twin)
        echo_report(output, unwrapped)
    save_asset(twin, output, inputs=(template, measurements), compress=compress)
    report = subject_report(template, patient, profile, result, output=output, allow_outside_reference=allow_reason)
    if report_path:
        with atomic_output(report_path, inputs=(template, measurements, output)) as staged:
            staged.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    if report_png is not None:
        from ..individualize.picture import draw_twin

        picture = report_png or str(Path(output).with_suffix(".png"))
        with atomic_output(picture, inputs=(template, measurements, output)) as staged:
            draw_twin(staged, report, source, load_asset(output), profile)  # as written: what `dqtool report` reads
    echo_warnings(result.warnings)
    if output_format == "json":
        echo_json(report)
    else:
        render_table(report, output)
    misses = missed(report)
    if misses:
        names = ", ".join(f"{m['name']} ({m['side']})" for m in misses)
        click.echo(f"dqtool: {output}: {len(misses)} measurement(s) outside tolerance: {names}", err=True)
        return 1
    return 0


def _cohort_pictures(report_png: str | None) -> bool:
    if report_png:
        raise UsageError("for a cohort, --report-png takes no file: the pictures go to DIR/<subject>.png")
    return report_png is not None


def read_checked(measurements: str, profile, asset, allow_reason: str | None):
    """The measurement file read against ``profile``, with the profile joints ``asset`` lacks reported in the
    same error (every problem at once)."""
    from ..individualize.measure import check_joints
    from ..individualize.measurements import MeasurementErrors, peek_measurement_names, read_measurements

    problems: list[str] = []
    patient = None
    try:
        patient = read_measurements(measurements, known=profile.known_sides(), allow_outside_reference=allow_reason)
    except MeasurementErrors as error:
        problems += error.lines()
    names = sorted(set(peek_measurement_names(measurements)) & set(profile.definitions))
    problems += [f"{asset.source_path}: {p}" for p in check_joints(profile, asset, names)]
    if problems:
        raise MeasurementErrors(problems, path=measurements)
    return patient


def render_table(report: dict, output: str) -> None:
    table = Table(title=f"{output}: profile {report['profile']['name']}, mm")
    columns = ("measurement", "side", "target", "template", "achieved", "residual", "%", "ok")
    for column in columns:
        table.add_column(column, justify="left" if column in ("measurement", "side") else "right", no_wrap=True)
    for row in report["measurements"]:
        table.add_row(
            escape(row["name"]),
            row["side"],
            f"{row['target']:.1f}",
            f"{row['template']:.1f}",
            f"{row['achieved']:.1f}",
            f"{row['residual']:+.2f}",
            f"{row['residual_percent']:+.3f}",
            "yes" if row["within_tolerance"] else "NO",
        )
    wide = stdout_console if stdout_console.is_terminal else Console(width=110)  # a pipe's 80 columns cut it
    wide.print(table)
