"""Fitting a cohort: one twin and one report per subject, and a summary of every subject's residuals.

:func:`fit_subject` is one subject's whole fit as a plain function, inputs to outputs (the twin's bytes and the
report), with no file written and no global state: a process pool (``dqtool individualize --jobs``) or any other
batch engine calls it per subject.  :func:`summary_csv` writes the table of every subject's residuals.

Privacy: the twin holds no subject code, file name or value unless ``embed`` is given; the subject code and the
values appear in the report and the summary only.
"""

from __future__ import annotations

import csv
import hashlib
import io
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..model import Asset
from .fit import FitResult, Request, individualize
from .measurements import MeasurementFile
from .profiles import Profile
from .report import embed_measurements, missed, subject_report

SUMMARY_COLUMNS = ("subject", "row", "pass", "misses", "warnings", "rounds")


@dataclass
class SubjectFit:
    """One subject's outputs.

    Attributes:
        subject: the code.
        twin: the twin file's bytes (in the format of ``output_name``'s suffix).
        report: the report (as :func:`dqtool.individualize.report.subject_report` gives it).
        writer_warnings: what the writer could not keep (one line each).
    """

    subject: str
    twin: bytes
    report: dict[str, Any]
    writer_warnings: list[str] = field(default_factory=list)
    picture: bytes | None = None  # the report's PNG (:mod:`.picture`), when asked for

    @property
    def passed(self) -> bool:
        return not missed(self.report)


def fit_twin(
    template: Asset, profile: Profile, patient: MeasurementFile, embed: bool = False
) -> tuple[Asset, FitResult]:
    """The fitted twin of one subject (with the subject code, profile and targets in its metadata only when
    ``embed``)."""
    requests = [Request(t.name, t.side, t.value_mm) for t in patient.targets]
    twin, result = individualize(template, profile, requests)
    if embed:
        embed_measurements(
            twin,
            {
                "subject": patient.subject,
                "profile": profile.name,
                "units": "mm",
                "targets": [{"name": t.name, "side": t.side, "value": t.value_mm} for t in patient.targets],
            },
        )
    return twin, result


def fit_subject(
    template_path: str,
    profile: Profile,
    patient: MeasurementFile,
    *,
    output_name: str,
    allow_outside_reference: str | None = None,
    embed: bool = False,
    template: Asset | None = None,
    picture: bool = False,
) -> SubjectFit:
    """One subject's twin (as bytes) and report.

    Args:
        template_path: the template file (read unless ``template`` is given; hashed for the report).
        profile: the measurement definitions.
        patient: the subject's checked measurements.
        output_name: the path the twin will be written to (the report names it; its suffix picks the format).
        allow_outside_reference: the reason far-outside values are accepted (recorded in the report).
        embed: record the subject and targets in the twin.
        template: the template already read.
        picture: also draw the report's PNG (matplotlib, the ``compare`` extra).
    """
    from ..io import files
    from ..io.options import Diagnostics

    template = template if template is not None else files.load(template_path)
    twin, result = fit_twin(template, profile, patient, embed)
    diagnostics = Diagnostics()
    with tempfile.TemporaryDirectory(prefix="dqtool-twin-") as folder:
        staged = Path(folder) / f"twin{Path(output_name).suffix}"
        files.save(twin, staged, diagnostics=diagnostics)
        data = staged.read_bytes()
        written = files.load(staged) if picture else None  # drawn as written, as `dqtool report` reads it
    report = subject_report(
        template_path,
        patient,
        profile,
        result,
        output=output_name,
        allow_outside_reference=allow_outside_reference,
        output_sha256=hashlib.sha256(data).hexdigest(),
    )
    png = None
    if picture:
        from .picture import draw_twin

        buffer = io.BytesIO()
        draw_twin(buffer, report, template, written, profile)
        png = buffer.getvalue()
    return SubjectFit(patient.subject, data, report, list(diagnostics.warnings), png)


def summary_csv(reports: list[dict[str, Any]], failed: list[tuple[str, int | None, str]] = ()) -> str:
    """``summary.csv``'s text: per subject its row, pass (``yes``/``no``, ``error`` for a row that could not be
    read or fitted), the measurements that missed, the warning count, the fit's rounds, then one column per
    measurement and side (``NAME`` or ``NAME.left``) with its residual in mm (achieved - target; empty when not
    measured)."""
    names: list[str] = []
    for report in reports:
        for row in report["measurements"]:
            column = _column(row)
            if column not in names:
                names.append(column)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([*SUMMARY_COLUMNS, *(f"{n}.residual_mm" for n in names)])
    for report in reports:
        residuals = {_column(r): f"{r['residual'] or 0.0:.3f}" for r in report["measurements"]}  # no -0.000
        misses = " ".join(_column(r) for r in missed(report))
        writer.writerow(
            [
                report["subject"],
                report["measurements_file"].get("row", ""),
                "no" if misses else "yes",
                misses,
                len(report["warnings"]),
                report["fit"]["rounds"],
                *(residuals.get(n, "") for n in names),
            ]
        )
    for subject, row, _ in failed:
        writer.writerow([subject, "" if row is None else row, "error", "", "", "", *("" for _ in names)])
    return out.getvalue()


def _column(row: dict[str, Any]) -> str:
    return row["name"] if row["side"] == "both" else f"{row['name']}.{row['side']}"
