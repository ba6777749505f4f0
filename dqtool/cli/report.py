"""``dqtool report REPORT.json -o report.png``: the picture of a saved individualization report."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..errors import InputError, UsageError
from ..io.files import atomic_output
from .common import load_asset


@click.command()
@click.argument("report_path", metavar="REPORT", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="The picture (.png).")
@click.option(
    "--template",
    "template_path",
    default=None,
    type=click.Path(dir_okay=False),
    help="The template rig [default: the report's template path].",
)
@click.option(
    "--twin",
    "twin_path",
    default=None,
    type=click.Path(dir_okay=False),
    help="The twin [default: the report's output].",
)
@click.option("--profile", "profile_name", default=None, help="Profile name or file [default: the report's profile].")
def command(report_path: str, output: str, template_path: str | None, twin_path: str | None, profile_name: str | None):
    """Draw REPORT (``individualize --report``): template and twin, front and side, every measurement where it was
    taken, coloured by residual, beside the table of targets, achieved values and tolerances (needs the compare
    extra: matplotlib)."""
    from ..individualize.picture import draw_twin, require_matplotlib
    from ..individualize.profiles import load_profile

    require_matplotlib("dqtool report")
    if Path(output).suffix.lower() != ".png":
        raise UsageError("the picture is a PNG: give -o FILE.png", output)
    report = read_report(report_path)
    template_path = template_path or report["template"]["path"]
    twin_path = twin_path or (report.get("output") or {}).get("path")
    if not twin_path:
        raise InputError("the report names no twin; pass --twin", report_path)
    profile = report["profile"]
    name = profile_name or (profile.get("name") if profile.get("source") == "built-in" else profile.get("source"))
    if not name:
        raise InputError("the report names no profile; pass --profile", report_path)
    draw = load_profile(name)
    template, twin = load_asset(template_path), load_asset(twin_path)
    with atomic_output(output, inputs=(report_path, template_path, twin_path)) as staged:
        draw_twin(staged, report, template, twin, draw)
    click.echo(output)


def read_report(path: str) -> dict:
    """A report written by ``individualize --report``.

    Raises:
        InputError: unreadable, not JSON, or without the keys a picture needs.
    """
    try:
        report = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"cannot read the report: {error}", path) from None
    except json.JSONDecodeError as error:
        raise InputError(f"not a JSON report: {error.msg} (line {error.lineno})", path) from None
    needed = {"template": dict, "profile": dict, "measurements": list, "fit": dict}
    if (
        not isinstance(report, dict)
        or report.get("tool") != "dqtool"
        or not all(isinstance(report.get(k), kind) for k, kind in needed.items())
        or not all(isinstance(row, dict) and _ROW_KEYS <= set(row) for row in report["measurements"])
    ):
        raise InputError(f"not a dqtool individualize report (it needs {', '.join(needed)})", path)
    return report


_ROW_KEYS = {"name", "side", "kind", "target", "achieved", "residual", "tolerance", "within_tolerance"}
