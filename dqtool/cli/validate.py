"""``dqtool validate``: check a rig against the rules DQ001... (and any plugin's); exit 1 on an error finding.

The settings come from the configuration file that applies to each asset (:mod:`dqtool.rig.config`), with the
options given on the command line on top.

The file is read leniently (:func:`dqtool.rig.validate.validate_path`): what the other commands refuse is reported
as findings (DQ101-DQ105); only a file that cannot be checked at all is an error (exit 2), and even then ``--format
sarif`` and ``junit`` write a report naming the failure.
"""

from __future__ import annotations

import json

import click

from .. import __version__, plugins
from ..batch import expand_inputs
from ..errors import InputError, UsageError
from ..io.files import load
from ..io.options import STRICT, ReadOptions
from ..rig.config import METHODS, TARGETS, describe_settings, find_config, resolve, settings_dict
from ..rig.fix import fix_asset, fix_dict, fix_lines
from ..rig.report_formats import merge_junit, merge_sarif, render, render_failure, render_text
from ..rig.rules import AXES, ORDERS
from ..rig.validate import validate, validate_path
from . import batch, session
from .batch import FileResult, batch_options
from .common import format_option, load_asset, save_asset, stdout_console


@click.command()
@click.argument("assets", nargs=-1, required=True, type=click.Path(), metavar="ASSET...")
@click.option(
    "--axis",
    type=click.Choice(list(AXES) + ["auto"]),
    default=None,
    help="The local limb axis every joint should point along its limb; auto (as in pose and bake) "
    "detects the best fit per skin [default: auto].",
)
@click.option(
    "--order",
    type=click.Choice(ORDERS),
    default=None,
    help="Joint order rule: depth (DQ001 and DQ002) or parents-first (DQ002 only) [default: depth].",
)
@click.option(
    "--select", metavar="RULES", help="Comma-separated rule codes or prefixes to run, instead of the configuration's."
)
@click.option("--ignore", metavar="RULES", help="Comma-separated rule codes or prefixes to leave out.")
@click.option(
    "--tolerance",
    "tolerance_deg",
    type=float,
    default=None,
    metavar="DEG",
    help="Largest angle in degrees between a joint's limb axis and its limb [default: 10].",
)
@click.option(
    "--max-findings-per-rule",
    type=click.IntRange(min=0),
    default=None,
    metavar="N",
    help="Findings of one rule listed; the others are counted (0: list all) [default: 10].",
)
@click.option(
    "--target",
    type=click.Choice(TARGETS),
    default=None,
    help="The runtime the asset is for: DQ016 checks its influence limit (and --fix limits to it).",
)
@click.option(
    "--method",
    type=click.Choice(METHODS),
    default=None,
    help="The skinning method the asset is baked for: DQ017 checks a USD skel:skinningMethod [default: dqs-bc].",
)
@click.option(
    "--config",
    "config_file",
    type=click.Path(dir_okay=False),
    help="The configuration file to use (pyproject.toml or dqtool.toml) instead of the one found.",
)
@click.option("--isolated", is_flag=True, help="Read no configuration file.")
@click.option("--show-config", is_flag=True, help="Print the settings that apply to each ASSET and where from.")
@click.option(
    "--fix",
    is_flag=True,
    help="Apply the repairs of docs/validate.md's --fix column (joint order, weight sums within 0.01, zero "
    "weights), write -o OUT (or the input with --fix-in-place), say what changed and the largest pose change, then "
    "validate the result.",
)
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Where --fix writes the repaired asset.")
@click.option("--fix-in-place", is_flag=True, help="With --fix: replace ASSET (atomically) instead of writing -o.")
@click.option("--diff", is_flag=True, help="Print what --fix would change without writing; exit 1 when it would.")
@click.option(
    "--max-influences",
    type=click.IntRange(min=1),
    default=None,
    metavar="N",
    help="With --fix: keep each vertex's N largest weights, renormalised (changes poses: the change is reported).",
)
@format_option("text", "json", "sarif", "junit")
@batch_options
def command(
    assets: tuple[str, ...],
    axis: str | None,
    order: str | None,
    select: str | None,
    ignore: str | None,
    tolerance_deg: float | None,
    max_findings_per_rule: int | None,
    target: str | None,
    method: str | None,
    config_file: str | None,
    isolated: bool,
    show_config: bool,
    fix: bool,
    output: str | None,
    fix_in_place: bool,
    diff: bool,
    max_influences: int | None,
    output_format: str,
    jobs: int | None,
    scheduler: str | None,
    upload: bool,
    pattern: str | None,
) -> int:
    """Check ASSET against what dual quaternion skinning with bulge compensation needs.

    Settings come from [tool.dqtool.validate] in the nearest pyproject.toml (or [validate] in dqtool.toml) above
    each ASSET; options given here win.  Several ASSETs (a folder: every glTF/USD file under it) are checked at
    once (--jobs processes, or the Dask --scheduler's workers), one result line each as each finishes (JSON lines
    with --format json).  Exit code 0 when no finding is an error, 1 when one is, 2 when an ASSET
    or the configuration cannot be read (several: the worst).  What the other commands refuse in ASSET is
    reported as findings, all at once (DQ101-DQ105); an ASSET that cannot be checked at all (not JSON, not a GLB,
    not a USD layer) is exit 2.
    """
    overrides = {
        "axis": axis,
        "order": order,
        "select": select,
        "ignore": ignore,
        "tolerance": tolerance_deg,
        "max-findings-per-rule": max_findings_per_rule,
        "max-influences": max_influences,
        "target": target,
        "method": method,
    }
    settings = dict(overrides=overrides, config=config_file, isolated=isolated)
    batch.check_upload(upload, scheduler)
    read_options = session.current().read_options  # a value the workers get
    if show_config:
        return _show_config(assets, settings, output_format)
    if fix or diff or output or fix_in_place:
        return _fix(assets, settings, fix, output, fix_in_place, diff, output_format)
    paths, _ = expand_inputs(assets, pattern)
    if len(assets) > 1 or paths != list(assets) or scheduler:
        tasks = {**settings, "output_format": output_format, "read_options": read_options}
        if upload and config_file:
            raise UsageError(
                "--config names a file on this machine the workers cannot see: with --upload, put "
                "the settings in a dqtool.toml above the ASSETs (it is uploaded with each)"
            )
        companions = None if isolated else _config_of
        results = batch.run(validate_file, paths, tasks, jobs, scheduler, upload=upload, companions=companions)
        if output_format in ("sarif", "junit"):
            return _merged(results, output_format, paths)
        return batch.report(results, output_format, len(paths))
    asset = assets[0]
    try:
        report = validate_asset(asset, read_options=read_options, **settings)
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


def _config_of(asset: str) -> list[str]:
    """The configuration file that applies to ``asset``, as a list (what ``--upload`` sends with it)."""
    found = find_config(asset)
    return [str(found)] if found else []


def _show_config(assets: tuple[str, ...], settings: dict, output_format: str) -> int:
    rules = plugins.rules()
    for asset in assets:
        resolved = resolve(asset, rules, **settings)
        if output_format == "json":
            click.echo(json.dumps(settings_dict(resolved, asset)))
        else:
            click.echo("\n".join(describe_settings(resolved, asset)))
    return 0


def _fix(assets, settings: dict, fix: bool, output, in_place: bool, diff: bool, output_format: str) -> int:
    """``--fix`` / ``--diff``: repair one ASSET, write it (or print the changes), validate what was written."""
    if len(assets) > 1:
        raise click.UsageError("--fix and --diff take one ASSET")
    if not diff and not fix:
        raise click.UsageError("-o and --fix-in-place go with --fix")
    if fix and not diff and (output is None) == (not in_place):
        raise click.UsageError("--fix needs -o OUT or --fix-in-place (one of them)")
    asset = assets[0]
    rules = plugins.rules()
    resolved = resolve(asset, rules, **settings)
    source = load_asset(asset)
    result = fix_asset(
        source,
        order=resolved["order"],
        max_influences=resolved.max_influences,
        align_axis=resolved["axis"] if "DQ003" in resolved["fixable"] else None,
        tolerance_deg=resolved["tolerance"],
    )
    lines = fix_lines(result, asset, "would fix" if diff else "fixed")
    if diff:
        click.echo("\n".join(lines))
        return 1 if result.changed else 0
    click.echo("\n".join(lines), err=True)
    if in_place and not result.changed:
        written = [asset]  # nothing to repair: the input is left untouched
    else:
        written = save_asset(result.asset, asset if in_place else output, inputs=(asset,))
    read_options = session.current().read_options
    report = validate(load(written[0], read_options), rules=rules, **resolved.validate_options())  # input's settings
    report.source = str(written[0])
    rendered = render(report, output_format)
    if rendered is None:
        render_text(report, stdout_console)
    elif output_format == "json":
        data = json.loads(rendered)
        data["fixes"] = fix_dict(result, str(written[0]))
        click.echo(json.dumps(data, indent=2))
    else:
        click.echo(rendered)
    return report.exit_code


def _merged(results, output_format: str, paths: list[str]) -> int:
    """Several assets' SARIF logs as one run (JUnit documents as one, a suite per asset), in the order the assets
    were given whatever order they finished in; unreadable files get their one line on stderr.  Returns the worst
    exit code."""
    worst, documents = 0, {}
    for result in results:
        worst = max(worst, result.exit_code)
        if result.exit_code == 2:
            click.echo(result.line, err=True)
        else:
            documents[result.path] = result.data["document"]
    documents = [documents[path] for path in paths if path in documents]
    if output_format == "sarif":
        click.echo(json.dumps(merge_sarif(documents), indent=2))
    else:
        click.echo(merge_junit(documents), nl=False)
    return worst


def validate_asset(path: str, overrides: dict, config: str | None, isolated: bool, read_options: ReadOptions = STRICT):
    """The :class:`~dqtool.rig.validate.Report` of the file at ``path`` under the settings that apply to it, read
    leniently (:func:`dqtool.rig.validate.validate_path`)."""
    rules = plugins.rules()
    resolved = resolve(path, rules, overrides, config, isolated)
    return validate_path(path, read_options, rules=rules, **resolved.validate_options())


def validate_file(path: str, output_format: str = "json", read_options: ReadOptions = STRICT, **settings) -> FileResult:
    """One file of a many-file ``validate``: its summary line and its JSON report (with sarif or junit, the
    file's document in ``data["document"]``, for :func:`_merged`)."""
    from ..rig.report_formats import to_json, to_junit, to_sarif
    from ..rig.rules import Severity

    report = validate_asset(path, read_options=read_options, **settings)
    counts = {str(s): report.count(s) for s in Severity}
    verdict = "problems" if report.exit_code else "ok"
    line = (
        f"{path}: {verdict} ("
        + ", ".join(f"{n} {name}{'' if n == 1 or name == 'info' else 's'}" for name, n in counts.items())
        + ")"
    )
    if output_format in ("sarif", "junit"):
        document = to_sarif(report) if output_format == "sarif" else to_junit(report)
        return FileResult(path, report.exit_code, line, {"document": document})
    data = to_json(report)
    data["exit_code"] = report.exit_code
    return FileResult(path, report.exit_code, line, data)
