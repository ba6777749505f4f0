"""``dqtool measure``: a rig's own measurements, as a profile defines them, in the measurement file schema."""

from __future__ import annotations

from pathlib import Path

import click
from rich.markup import escape
from rich.table import Table

from ..io.files import atomic_output
from .common import echo_json, load_asset, stdout_console

UNIT_CHOICES = ("mm", "cm", "m", "in")


@click.command()
@click.argument("asset", type=click.Path(dir_okay=False))
@click.option(
    "--profile",
    "profile_name",
    default=None,
    help="Built-in profile name or profile YAML file (default: detected from the joint names).",
)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    default=None,
    help="Write the measurements as a measurement file to edit and pass to individualize: YAML, or a cohort "
    "table's row with a .csv or .tsv suffix.",
)
@click.option(
    "--units", type=click.Choice(UNIT_CHOICES), default="mm", show_default=True, help="Units of the values written."
)
@click.option(
    "--format",
    "output_format",
    type=click.Choice(("text", "json", "yaml", "csv")),
    default="text",
    show_default=True,
    help="What to print on stdout.",
)
def command(asset: str, profile_name: str | None, output: str | None, units: str, output_format: str) -> None:
    """Measure ASSET's rest pose as its profile defines each measurement (lengths between joint centres, girths
    round the bones, stature)."""
    from ..individualize.cohort_table import dump_cohort, subject_code_for
    from ..individualize.measure import check_joints, measurable, measure
    from ..individualize.measurements import Target, dump_measurements

    source = load_asset(asset)
    profile = choose_profile(source, profile_name)
    skipped = [n for n in profile.definitions if n not in measurable(profile, source)]
    for problem in check_joints(profile, source, skipped):
        click.echo(f"dqtool: warning: {asset}: {problem}; not measured", err=True)
    measured = measure(source, profile)
    for m in measured:
        if m.note:
            click.echo(f"dqtool: warning: {asset}: {m.name} ({m.side}): {m.note}", err=True)
    profile_ref = profile.name if profile.source == "built-in" else profile.source
    targets = [Target(m.name, m.side, m.value_mm, None) for m in measured]
    text = dump_measurements(targets, units=units, profile=profile_ref)
    table = dump_cohort([(subject_code_for(asset), targets)], units=units)
    if output:
        suffix = Path(output).suffix.lower()
        written = dump_cohort([(subject_code_for(asset), targets)], units, "\t") if suffix == ".tsv" else text
        written = table if suffix == ".csv" else written
        with atomic_output(output, inputs=(asset,)) as staged:
            staged.write_text(written, encoding="utf-8")
    if output_format == "yaml":
        click.echo(text, nl=False)
    elif output_format == "csv":
        click.echo(table, nl=False)
    elif output_format == "json":
        echo_json(
            {
                "profile": profile.name,
                "units": "mm",
                "measurements": [
                    {
                        "name": m.name,
                        "side": m.side,
                        "kind": m.kind,
                        "value": round(m.value_mm, 3),
                        "joints": list(m.joints),
                        **({"note": m.note} if m.note else {}),
                    }
                    for m in measured
                ],
            }
        )
    else:
        table = Table(title=f"{asset} (profile {profile.name}, rest pose)")
        for column in ("measurement", "side", "kind", "mm", "joints"):
            table.add_column(column, justify="right" if column == "mm" else "left", no_wrap=column != "joints")
        for m in measured:
            table.add_row(escape(m.name), m.side, m.kind, f"{m.value_mm:.1f}", escape(" - ".join(m.joints)))
        stdout_console.print(table)


def choose_profile(asset, profile_name: str | None, relative_to: str | None = None):
    """The named profile, or the detected one (said on stderr)."""
    profile, detected = pick_profile(asset, profile_name, relative_to)
    announce_detection(profile, detected)
    return profile


def pick_profile(asset, profile_name: str | None, relative_to: str | None = None):
    """(the named profile, None), or (the detected one, the share of its joints the rig has)."""
    from ..individualize.profiles import detect_profile, load_profile

    if profile_name:
        return load_profile(profile_name, relative_to=relative_to), None
    return detect_profile(asset)


def announce_detection(profile, detected: float | None) -> None:
    """Say on stderr which profile was detected (nothing when it was named)."""
    if detected is not None:
        click.echo(f"dqtool: profile {profile.name} (detected: the rig has {detected:.0%} of its joints)", err=True)
