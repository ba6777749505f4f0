"""Render a validation :class:`~dqtool.rig.validate.Report` as text (rich), JSON, SARIF 2.1.0 or JUnit XML.

The JSON and SARIF layouts are documented in ``docs/validate.md``; JUnit XML shows each rule that ran as one test
case (failed when it found an error, skipped when ``--select``/``--ignore`` left it out or when the file left no
model to check), so CI systems list the rules like tests.

A file that could not be checked at all (not JSON, not a GLB, not a USD layer) still gets a valid SARIF log or
JUnit file from :func:`render_failure`, naming the failure (SARIF ``invocations[].toolExecutionNotifications``).
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape

from .rules import Finding, Rule, Severity
from .validate import Report

FORMATS = ("text", "json", "sarif", "junit")
SARIF_SCHEMA = "https://json.schemastore.org/sarif-2.1.0.json"
SARIF_LEVELS = {Severity.ERROR: "error", Severity.WARNING: "warning", Severity.INFO: "note"}
STYLES = {Severity.ERROR: "bold red", Severity.WARNING: "yellow", Severity.INFO: "cyan"}


def finding_dict(finding: Finding) -> dict[str, Any]:
    """One finding as JSON: code, severity, message, fix, the location fields that are set, pointer, data."""
    out: dict[str, Any] = {"code": finding.code, "severity": str(finding.severity), "message": finding.message}
    if finding.fix:
        out["fix"] = finding.fix
    out.update(finding.location())
    if finding.pointer():
        out["pointer"] = finding.pointer()
    if finding.data:
        out["data"] = finding.data
    return out


def rule_dict(rule: Rule) -> dict[str, Any]:
    return {
        "code": rule.code,
        "name": rule.name,
        "severity": str(rule.severity),
        "summary": rule.summary,
        "fix": rule.fix,
    }


def to_json(report: Report) -> dict[str, Any]:
    """The JSON document of ``--format json``."""
    out: dict[str, Any] = {
        "tool": "dqtool",
        "version": report.tool_version,
        "source": report.source,
        "axis": report.axis,
        "axis_detected": report.axis_detected,
    }
    if report.axis_detected:
        out["axis_fit"] = report.axis_fit
    out.update(
        {
            "order": report.order,
            "tolerance_deg": report.tolerance_deg,
            "summary": {str(s): report.count(s) for s in Severity},
            "exit_code": report.exit_code,
            "rules": [rule_dict(r) for r in report.rules],
            "skipped_rules": [r.code for r in report.skipped],
            "not_run_rules": [r.code for r in report.not_run],
            "notes": list(report.notes),
            "findings": [finding_dict(f) for f in report.findings],
        }
    )
    return out


def to_sarif(report: Report) -> dict[str, Any]:
    """A SARIF 2.1.0 log with one run: the rules as ``tool.driver.rules``, the findings as ``results``."""
    index = {rule.code: i for i, rule in enumerate(report.rules)}
    rules = [
        {
            "id": rule.code,
            "name": rule.name,
            "shortDescription": {"text": rule.summary},
            "fullDescription": {"text": rule.help or rule.summary},
            "help": {"text": f"Fix: {rule.fix}"},
            "defaultConfiguration": {"level": SARIF_LEVELS[rule.severity]},
        }
        for rule in report.rules
    ]
    run: dict[str, Any] = {
        "tool": {"driver": {"name": "dqtool", "version": report.tool_version, "rules": rules}},
        "results": [_sarif_result(f, index, report.source) for f in report.findings],
        "properties": {
            "axis": report.axis,
            "axisDetected": report.axis_detected,
            "order": report.order,
            "toleranceDeg": report.tolerance_deg,
        },
    }
    if report.notes:
        notifications = [{"level": "note", "message": {"text": note}} for note in report.notes]
        run["invocations"] = [{"executionSuccessful": True, "toolExecutionNotifications": notifications}]
    if report.source:
        run["artifacts"] = [{"location": {"uri": _uri(report.source)}}]
    return {"$schema": SARIF_SCHEMA, "version": "2.1.0", "runs": [run]}


def failure_sarif(source: str, message: str, tool_version: str) -> dict[str, Any]:
    """A SARIF log for a file that could not be checked: no results, one error notification naming the failure."""
    notification: dict[str, Any] = {
        "level": "error",
        "message": {"text": message},
        "locations": [{"physicalLocation": {"artifactLocation": {"uri": _uri(source), "index": 0}}}],
    }
    run = {
        "tool": {"driver": {"name": "dqtool", "version": tool_version, "rules": []}},
        "invocations": [{"executionSuccessful": False, "toolExecutionNotifications": [notification]}],
        "artifacts": [{"location": {"uri": _uri(source)}}],
        "results": [],
    }
    return {"$schema": SARIF_SCHEMA, "version": "2.1.0", "runs": [run]}


def failure_junit(source: str, message: str) -> str:
    """JUnit XML for a file that could not be checked: one test case, reading the file, in error."""
    name = Path(source).name
    suites = ET.Element("testsuites", name="dqtool validate", tests="1", failures="0", errors="1", skipped="0")
    suite = ET.SubElement(suites, "testsuite", name=name, tests="1", failures="0", errors="1", skipped="0")
    suite.set("file", source)
    case = ET.SubElement(suite, "testcase", classname=f"dqtool.validate.{name}", name=f"read {name}")
    ET.SubElement(case, "error", message=message, type="unreadable").text = message
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, encoding="unicode") + "\n"


def render_failure(source: str, message: str, output_format: str, tool_version: str) -> str | None:
    """For a file that could not be checked at all: the SARIF or JUnit report naming the failure; None for the
    other formats (the one-line error is all they say)."""
    if output_format == "sarif":
        return json.dumps(failure_sarif(source, message, tool_version), indent=2)
    if output_format == "junit":
        return failure_junit(source, message)
    return None


def _sarif_result(finding: Finding, index: dict[str, int], source: str | None) -> dict[str, Any]:
    result: dict[str, Any] = {
        "ruleId": finding.code,
        "level": SARIF_LEVELS[Severity(finding.severity)],
        "message": {"text": f"{finding.message}. Fix: {finding.fix}" if finding.fix else finding.message},
    }
    if finding.code in index:
        result["ruleIndex"] = index[finding.code]
    location: dict[str, Any] = {}
    if source:
        location["physicalLocation"] = {"artifactLocation": {"uri": _uri(source), "index": 0}}
    if finding.pointer():
        logical = {"fullyQualifiedName": finding.pointer(), "kind": "element"}
        if finding.name:
            logical["name"] = finding.name
        location["logicalLocations"] = [logical]
    if location:
        result["locations"] = [location]
    properties = {**finding.location(), **finding.data}
    if properties:
        result["properties"] = properties
    return result


def _uri(path: str) -> str:
    """A relative path as a relative URI reference, an absolute one as a ``file://`` URI."""
    p = Path(path)
    return p.as_uri() if p.is_absolute() else p.as_posix()


def to_junit(report: Report) -> str:
    """JUnit XML: one ``testsuite`` for the asset, one ``testcase`` per rule.

    A rule with error-level findings fails (``<failure>`` lists them); warnings and notes go to the test case's
    ``<system-out>``; rules left out by select/ignore are ``<skipped>``.
    """
    name = Path(report.source).name if report.source else "asset"
    failed = {f.code for f in report.findings if f.severity == Severity.ERROR}
    total = len(report.rules) + len(report.skipped) + len(report.not_run)
    skipped = str(len(report.skipped) + len(report.not_run))
    counts = dict(tests=str(total), failures=str(len(failed)), errors="0", skipped=skipped)
    suites = ET.Element("testsuites", name="dqtool validate", **counts)
    suite = ET.SubElement(suites, "testsuite", name=name, **counts)
    if report.source:
        suite.set("file", report.source)
    for rule in report.rules:
        case = _testcase(suite, rule, name)
        findings = [f for f in report.findings if f.code == rule.code]
        errors = [f for f in findings if f.severity == Severity.ERROR]
        if errors:
            failure = ET.SubElement(
                case, "failure", message=f"{len(errors)} error(s): {errors[0].message}", type=rule.code
            )
            failure.text = "\n".join(_line(f) for f in errors)
        others = [f for f in findings if f.severity != Severity.ERROR]
        if others:
            ET.SubElement(case, "system-out").text = "\n".join(_line(f) for f in others)
    for rule in report.skipped:
        ET.SubElement(_testcase(suite, rule, name), "skipped", message="left out by --select/--ignore")
    for rule in report.not_run:
        ET.SubElement(_testcase(suite, rule, name), "skipped", message="not run: the file left no model to check")
    if report.notes:
        ET.SubElement(suite, "system-out").text = "\n".join(report.notes)
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, encoding="unicode") + "\n"


def _testcase(suite: ET.Element, rule: Rule, asset_name: str) -> ET.Element:
    return ET.SubElement(
        suite, "testcase", classname=f"dqtool.validate.{asset_name}", name=f"{rule.code} {rule.name}: {rule.summary}"
    )


def _line(finding: Finding) -> str:
    return f"{finding.severity}: {finding.message} (fix: {finding.fix})"


def render_text(report: Report, console: Console) -> None:
    """Human-readable output: one line per finding with its fix, then a summary line."""
    source = report.source or "asset"
    for finding in report.findings:
        style = STYLES[Severity(finding.severity)]
        console.print(f"{escape(source)}: [{style}]{finding.code} {finding.severity}[/] {escape(finding.message)}")
        if finding.fix:
            console.print(f"    fix: {escape(finding.fix)}", style="dim")
    for note in report.notes:
        console.print(f"{escape(source)}: note: {escape(note)}")
    console.print(_summary(report))


def _summary(report: Report) -> str:
    counts = ", ".join(
        f"{report.count(s)} {s}{'s' if report.count(s) != 1 and s != Severity.INFO else ''}" for s in Severity
    )
    axis = report.axis
    if report.axis_detected:
        fit = report.axis_fit.get(report.axis)
        share = f", fits {fit:.0%} of the limbs" if fit is not None else ", no limb to fit"
        axis = f"{report.axis} (detected{share})"
    verdict = "[bold red]FAIL[/]" if report.has_errors else "[bold green]OK[/]"
    return (
        f"{verdict} {counts}; {len(report.rules)} rules, limb axis {axis}, order {report.order}, "
        f"tolerance {report.tolerance_deg:g} deg"
    )


def render(report: Report, output_format: str) -> str | None:
    """The report as a string for json, sarif and junit; None for text (use :func:`render_text`)."""
    if output_format == "json":
        return json.dumps(to_json(report), indent=2)
    if output_format == "sarif":
        return json.dumps(to_sarif(report), indent=2)
    if output_format == "junit":
        return to_junit(report)
    if output_format == "text":
        return None
    raise ValueError(f"unknown report format {output_format!r} (use one of {', '.join(FORMATS)})")
