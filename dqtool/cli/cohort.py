"""``dqtool individualize TEMPLATE COHORT --out-dir DIR``: every subject of a cohort file, in a process pool or on
a Dask cluster (``--scheduler``)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..errors import InputErrors, UsageError
from ..io.files import atomic_output
from . import batch
from .common import echo_json, echo_warnings, stdout_console

TWIN_SUFFIX = ".glb"


def run_cohort(
    template: str,
    cohort_path: str,
    *,
    out_dir: str,
    profile_name: str | None,
    units: str | None,
    allow_reason: str | None,
    embed: bool,
    keep_going: bool,
    jobs: int | None,
    output_format: str,
    scheduler: str | None = None,
    pictures: bool = False,
) -> int:
    """Fit every readable subject; returns the exit code (2 a row could not be read or fitted, 1 a subject missed
    a tolerance, 0 all within)."""
    from ..individualize.cohort_table import read_cohort
    from ..individualize.measure import check_joints
    from .common import load_asset
    from .measure import announce_detection, pick_profile

    source = load_asset(template)
    profile, detected = pick_profile(source, profile_name, relative_to=cohort_path)
    cohort = read_cohort(cohort_path, profile.known_sides(), units=units, allow_outside_reference=allow_reason)
    names = sorted({t.name for s in cohort.subjects for t in s.targets})
    joint_problems = [f"{template}: {p}" for p in check_joints(profile, source, names)]
    if joint_problems or cohort.fatal or not cohort.subjects or (cohort.problems and not keep_going):
        lines = cohort.problems + joint_problems
        if not cohort.subjects and not lines:
            lines = [f"{cohort_path}: no subject to fit"]
        hint = (
            [] if cohort.fatal or joint_problems or not cohort.subjects else ["pass --keep-going to fit the other rows"]
        )
        raise InputErrors(lines + [f"{cohort_path}: {h}" for h in hint], path=cohort_path)
    announce_detection(profile, detected)
    for line in cohort.problems:
        click.echo(f"dqtool: {line}", err=True)
    folder = _output_folder(out_dir)
    patients = {s.subject: s for s in cohort.subjects}
    kwargs = {
        "template": template,
        "profile": profile,
        "patients": patients,
        "out_dir": str(folder),
        "allow_reason": allow_reason,
        "embed": embed,
        "picture": pictures,
    }
    reports, failed, worst = [], [], 2 if cohort.problems else 0
    for result in batch.run(_fit_one, list(patients), kwargs, jobs, scheduler):
        patient = patients[result.path]
        if result.exit_code == 2:
            click.echo(f"dqtool: {result.line}", err=True)
            failed.append((result.path, patient.row, result.line))
            worst = 2
            continue
        echo_warnings(result.data["warnings"])
        reports.append(result.data["report"])
        if result.exit_code == 1:
            click.echo(f"dqtool: {result.line}", err=True)
            worst = max(worst, 1)
    order = {subject: i for i, subject in enumerate(patients)}  # results come as they finish: list them as given
    reports.sort(key=lambda report: order[report["subject"]])
    failed.sort(key=lambda failure: order[failure[0]])
    _write_summary(folder / "summary.csv", reports, failed, (template, cohort_path))
    if pictures and reports:
        _write_contact_sheet(folder, reports)
    _show(reports, failed, folder, output_format)
    return worst


def _output_folder(out_dir: str) -> Path:
    folder = Path(out_dir)
    if folder.exists() and not folder.is_dir():
        raise UsageError("--out-dir is not a folder", out_dir)
    if not folder.exists():
        if not folder.parent.is_dir():
            raise UsageError("the folder --out-dir would be created in does not exist", out_dir)
        folder.mkdir()
    return folder


def _fit_one(subject: str, *, template, profile, patients, out_dir, allow_reason, embed, picture) -> batch.FileResult:
    """One subject's fit (in a worker): the twin and the report written into ``out_dir``."""
    from ..individualize.cohort import fit_subject
    from ..individualize.report import missed

    patient = patients[subject]
    folder = Path(out_dir)
    twin_path = folder / f"{subject}{TWIN_SUFFIX}"
    fitted = fit_subject(
        template,
        profile,
        patient,
        output_name=str(twin_path),
        allow_outside_reference=allow_reason,
        embed=embed,
        picture=picture,
    )
    inputs = (template, patient.path)
    with atomic_output(twin_path, inputs=inputs) as staged:
        staged.write_bytes(fitted.twin)
    with atomic_output(folder / f"{subject}.report.json", inputs=inputs) as staged:
        staged.write_text(json.dumps(fitted.report, indent=2) + "\n", encoding="utf-8")
    if fitted.picture is not None:
        with atomic_output(folder / f"{subject}.png", inputs=inputs) as staged:
            staged.write_bytes(fitted.picture)
    misses = missed(fitted.report)
    names = ", ".join(f"{m['name']} ({m['side']})" for m in misses)
    line = f"{twin_path}: {len(misses)} measurement(s) outside tolerance: {names}" if misses else str(twin_path)
    warnings = fitted.report["warnings"] + fitted.writer_warnings
    return batch.FileResult(subject, 1 if misses else 0, line, {"report": fitted.report, "warnings": warnings})


def _write_summary(path: Path, reports, failed, inputs) -> None:
    from ..individualize.cohort import summary_csv

    with atomic_output(path, inputs=inputs) as staged:
        staged.write_text(summary_csv(reports, failed), encoding="utf-8")


def _write_contact_sheet(folder: Path, reports) -> None:
    from ..individualize.picture import render_contact_sheet
    from ..individualize.report import missed

    pictures = [(r["subject"], folder / f"{r['subject']}.png", not missed(r)) for r in reports]
    with atomic_output(folder / "contact-sheet.png") as staged:
        render_contact_sheet(staged, pictures)


def _show(reports, failed, folder: Path, output_format: str) -> None:
    from ..individualize.report import missed

    if output_format == "json":
        echo_json({"summary": str(folder / "summary.csv"), "subjects": reports, "failed": [f[0] for f in failed]})
        return
    from rich.table import Table

    table = Table(title=f"{folder}: {len(reports)} twin(s), mm")
    for column in ("subject", "measurements", "worst residual %", "warnings", "ok"):
        table.add_column(column, justify="left" if column == "subject" else "right", no_wrap=True)
    for report in reports:
        worst = max((abs(r["residual_percent"]) for r in report["measurements"]), default=0.0)
        table.add_row(
            report["subject"],
            str(len(report["measurements"])),
            f"{worst:.3f}",
            str(len(report["warnings"])),
            "NO" if missed(report) else "yes",
        )
    for subject, _, _ in failed:
        table.add_row(subject, "", "", "", "error")
    stdout_console.print(table)
