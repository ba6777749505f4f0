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
from urllib.parse import quote

from rich.console import Console
from rich.markup import escape

from .json_lines import pointer_lines
from .rules import Finding, Rule, Severity
from .validate import Report

FORMATS = ("text", "json", "sarif", "junit")
SARIF_SCHEMA = "https://json.schemastore.org/sarif-2.1.0.json"
SRCROOT = "%SRCROOT%"
INFORMATION_URI = "https://docs.oasis-open.org/sarif/sarif/v2.1.0/sarif-v2.1.0.html"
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
            "max_findings_per_rule": report.max_findings_per_rule,
            "omitted": report.omitted,
            "findings": [finding_dict(f) for f in report.findings],
        }
    )
    return out


def to_sarif(report: Report, root: str | Path | None = None) -> dict[str, Any]:
    """A SARIF 2.1.0 log with one run: the rules as ``tool.driver.rules``, the findings as ``results``.

    Args:
        root: the folder artifact URIs are relative to (``%SRCROOT%``, what code scanning resolves against the
            repository); the working folder by default.
    """
    index = {rule.code: i for i, rule in enumerate(report.rules)}
    root = Path.cwd() if root is None else Path(root)
    location = _artifact_location(report.source, root) if report.source else None
    lines = _finding_lines(report)
    run: dict[str, Any] = {
        "tool": {
            "driver": {
                "name": "dqtool",
                "version": report.tool_version,
                "informationUri": INFORMATION_URI,
                "rules": [_sarif_rule(rule) for rule in report.rules],
            }
        },
        "originalUriBaseIds": {SRCROOT: {"uri": root.absolute().as_uri().rstrip("/") + "/"}},
        "results": [_sarif_result(f, index, location, lines) for f in report.findings],
        "properties": {
            "axis": report.axis,
            "axisDetected": report.axis_detected,
            "order": report.order,
            "toleranceDeg": report.tolerance_deg,
            "omittedResults": report.omitted,
        },
    }
    if report.notes:
        notifications = [{"level": "note", "message": {"text": note}} for note in report.notes]
        run["invocations"] = [{"executionSuccessful": True, "toolExecutionNotifications": notifications}]
    if location:
        run["artifacts"] = [{"location": location}]
    return {"$schema": SARIF_SCHEMA, "version": "2.1.0", "runs": [run]}


def failure_sarif(source: str, message: str, tool_version: str, root: str | Path | None = None) -> dict[str, Any]:
    """A SARIF log for a file that could not be checked: no results, one error notification naming the failure."""
    root = Path.cwd() if root is None else Path(root)
    location = _artifact_location(source, root)
    notification: dict[str, Any] = {
        "level": "error",
        "message": {"text": message},
        "locations": [{"physicalLocation": {"artifactLocation": {**location, "index": 0}}}],
    }
    run = {
        "tool": {"driver": {"name": "dqtool", "version": tool_version, "informationUri": INFORMATION_URI, "rules": []}},
        "originalUriBaseIds": {SRCROOT: {"uri": root.absolute().as_uri().rstrip("/") + "/"}},
        "invocations": [{"executionSuccessful": False, "toolExecutionNotifications": [notification]}],
        "artifacts": [{"location": location}],
        "results": [],
    }
    return {"$schema": SARIF_SCHEMA, "version": "2.1.0", "runs": [run]}


def merge_sarif(logs: list[dict[str, Any]]) -> dict[str, Any]:
    """One SARIF log with one run for several assets' logs (:func:`to_sarif` each, same root): the rules once each,
    every asset an artifact (its run's properties on it), every result pointing at its artifact and rule.

    Code scanning wants one run per tool and category, so a pipeline uploads this rather than a log per asset.
    """
    if not logs:
        return {"$schema": SARIF_SCHEMA, "version": "2.1.0", "runs": []}
    rules: dict[str, dict[str, Any]] = {}
    for log in logs:
        for rule in log["runs"][0]["tool"]["driver"]["rules"]:
            rules.setdefault(rule["id"], rule)
    order = {code: i for i, code in enumerate(sorted(rules))}
    artifacts, results = [], []
    for log in logs:
        (run,) = log["runs"]
        for artifact in run.get("artifacts", []):
            artifacts.append({**artifact, "properties": run.get("properties", {})})
        for result in run["results"]:
            result = {**result, "ruleIndex": order[result["ruleId"]]} if result["ruleId"] in order else dict(result)
            for location in result.get("locations", []):
                if "physicalLocation" in location:
                    location["physicalLocation"]["artifactLocation"]["index"] = len(artifacts) - 1
            results.append(result)
    first = logs[0]["runs"][0]
    driver = {**first["tool"]["driver"], "rules": [rules[code] for code in sorted(rules)]}
    run = {
        "tool": {"driver": driver},
        "originalUriBaseIds": first["originalUriBaseIds"],
        "artifacts": artifacts,
        "results": results,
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


def merge_junit(documents: list[str]) -> str:
    """One JUnit XML document for several assets' (:func:`to_junit` each): a ``testsuite`` per asset."""
    suites = ET.Element("testsuites", name="dqtool validate")
    totals = dict.fromkeys(("tests", "failures", "errors", "skipped"), 0)
    for document in documents:
        for suite in ET.fromstring(document).findall("testsuite"):
            suites.append(suite)
            for key in totals:
                totals[key] += int(suite.get(key, "0"))
    for key, value in totals.items():
        suites.set(key, str(value))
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


def _sarif_rule(rule: Rule) -> dict[str, Any]:
    """A reporting descriptor: summary, rationale, and help (rationale and fix) as text and markdown."""
    rationale = rule.help or rule.summary
    return {
        "id": rule.code,
        "name": rule.name,
        "shortDescription": {"text": rule.summary},
        "fullDescription": {"text": rationale},
        "help": {
            "text": f"{rationale} Fix: {rule.fix}",
            "markdown": f"{rationale}\n\n**Fix:** {rule.fix}"
            + (f"\n\n**--fix:** {rule.autofix}" if rule.autofix else ""),
        },
        "defaultConfiguration": {"level": SARIF_LEVELS[rule.severity]},
    }


def _finding_lines(report: Report) -> dict[str, int]:
    """``{pointer: line}`` of the findings' objects in a ``.gltf`` source (a JSON text); empty for other assets."""
    if not report.source or Path(report.source).suffix.lower() != ".gltf":
        return {}
    try:
        text = Path(report.source).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return {}
    return pointer_lines(text, {f.pointer() for f in report.findings if f.pointer()})


def _sarif_result(
    finding: Finding, index: dict[str, int], artifact: dict[str, Any] | None, lines: dict[str, int]
) -> dict[str, Any]:
    """One result: always a logical location (the object's pointer, ``/`` for the whole asset) and, with a
    source, a physical one: the line of the object in a ``.gltf``, line 1 elsewhere (a GLB or USD crate has no
    lines; the logical location says which object)."""
    result: dict[str, Any] = {
        "ruleId": finding.code,
        "level": SARIF_LEVELS[Severity(finding.severity)],
        "message": {"text": f"{finding.message}. Fix: {finding.fix}" if finding.fix else finding.message},
    }
    if finding.code in index:
        result["ruleIndex"] = index[finding.code]
    pointer = finding.pointer()
    logical = {"fullyQualifiedName": pointer or "/", "kind": "element" if pointer else "module"}
    if finding.name:
        logical["name"] = finding.name
    location: dict[str, Any] = {"logicalLocations": [logical]}
    if artifact is not None:
        region = {"startLine": lines.get(pointer, 1)}
        location["physicalLocation"] = {"artifactLocation": {**artifact, "index": 0}, "region": region}
    result["locations"] = [location]
    properties = {**finding.location(), **finding.data}
    if properties:
        result["properties"] = properties
    return result


def _artifact_location(path: str, root: Path) -> dict[str, str]:
    """The asset's URI: relative to ``root`` (``uriBaseId`` ``%SRCROOT%``) when it lies under it, else an
    absolute ``file://`` URI."""
    absolute = Path(path) if Path(path).is_absolute() else Path.cwd() / path
    try:
        relative = absolute.resolve().relative_to(root.resolve())
    except ValueError:
        return {"uri": absolute.resolve().as_uri()}
    return {"uri": quote(relative.as_posix()), "uriBaseId": SRCROOT}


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
            failure.text = "\n".join([_line(f) for f in errors] + _more(report, rule.code))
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


def _more(report: Report, code: str) -> list[str]:
    """``["... and 39,990 more"]`` when the cap left findings of ``code`` out, else ``[]``."""
    n = report.omitted.get(code, 0)
    return [f"... and {n:,} more"] if n else []


def _line(finding: Finding) -> str:
    return f"{finding.severity}: {finding.message} (fix: {finding.fix})"


def render_text(report: Report, console: Console) -> None:
    """Human-readable output: one line per finding with its fix, then a summary line."""
    source = report.source or "asset"
    for index, finding in enumerate(report.findings):
        style = STYLES[Severity(finding.severity)]
        console.print(f"{escape(source)}: [{style}]{finding.code} {finding.severity}[/] {escape(finding.message)}")
        if finding.fix:
            console.print(f"    fix: {escape(finding.fix)}", style="dim")
        last_of_rule = index + 1 == len(report.findings) or report.findings[index + 1].code != finding.code
        for line in _more(report, finding.code) if last_of_rule else []:
            console.print(f"{escape(source)}: {finding.code} {line} (--max-findings-per-rule 0 lists all)")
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
