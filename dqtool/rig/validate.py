"""Run the validation rules on an asset: ``validate(asset, ...) -> Report``.

Rules come from the plugin registry (``dqtool.plugins.rules()``: the built-ins of
:mod:`dqtool.rig.rules` families plus any plugin's), filtered by ``select`` and ``ignore`` (codes or code prefixes,
as in ruff: ``DQ00`` selects DQ001-DQ009).  With ``axis="auto"`` the signed local axis that fits the most limbs is
detected first (:func:`dqtool.skinning.limbs.detect_axis`) and the axis rule checks against it.

What the lenient read recorded of the file (``diagnostics``) is reported by the rules of
:mod:`dqtool.rig.rules.input`; when those problems left no model to build (``asset`` None), the rules that need
one are listed as not run, with the reason in the report's notes.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from .. import __version__, plugins
from ..errors import InputError, UsageError
from ..io.options import STRICT, Diagnostics, ReadOptions
from ..model import Asset
from ..skinning.limbs import AUTO, axis_name, detect_axis
from .rules import DEFAULT_TOLERANCE_DEG, Finding, Rule, Severity, ValidationContext

# Findings of one rule ``dqtool validate`` lists by default; the others are counted (``... and 39,990 more``).
DEFAULT_MAX_FINDINGS_PER_RULE = 10


@dataclass
class Report:
    """The verdict of one validation run.

    Attributes:
        findings: every finding, in rule-code order, then in the order the rule found them.
        rules: the rules that ran, by code order.
        skipped: rules left out by ``select``/``ignore``.
        not_run: rules chosen but not run: they need a model and the file's problems left none.
        notes: what the reader of the report should know beyond the findings (why rules did not run, problems
            not listed).
        axis: the limb axis checked (detected when ``axis_detected``).
        axis_detected: True with ``--axis auto``.
        axis_fit: with auto, per candidate axis the share of checkable joints within the tolerance.
        order, tolerance_deg: the options of the run.
        source: the asset's file, or None.
        omitted: per rule code, how many of its findings were left out of ``findings`` by the cap
            (``max_findings_per_rule``); counted in :meth:`count`.
        omitted_severities: per ``(code, severity)`` the same counts, by the severity the findings had.
        max_findings_per_rule: the cap of the run (None: none).
    """

    findings: list[Finding]
    rules: list[Rule]
    skipped: list[Rule] = field(default_factory=list)
    not_run: list[Rule] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    axis: str = "+y"
    axis_detected: bool = False
    axis_fit: dict[str, float] = field(default_factory=dict)
    order: str = "depth"
    tolerance_deg: float = DEFAULT_TOLERANCE_DEG
    source: str | None = None
    tool_version: str = __version__
    omitted_severities: dict[tuple[str, Severity], int] = field(default_factory=dict)
    max_findings_per_rule: int | None = None

    @property
    def omitted(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for (code, _), n in sorted(self.omitted_severities.items()):
            out[code] = out.get(code, 0) + n
        return out

    def count(self, severity: Severity | str) -> int:
        """Findings of ``severity``, those left out by the cap included."""
        severity = Severity(severity)
        shown = sum(1 for f in self.findings if f.severity == severity)
        return shown + sum(n for (_, s), n in self.omitted_severities.items() if s == severity)

    @property
    def has_errors(self) -> bool:
        return self.count(Severity.ERROR) > 0

    @property
    def exit_code(self) -> int:
        """1 when any finding is an error, else 0 (the CLI's contract)."""
        return 1 if self.has_errors else 0

    def findings_of(self, code: str) -> list[Finding]:
        return [f for f in self.findings if f.code == code]


def validate(
    asset: Asset | None,
    axis: str = "+y",
    order: str = "depth",
    select: Iterable[str] | str | None = None,
    ignore: Iterable[str] | str | None = None,
    tolerance_deg: float = DEFAULT_TOLERANCE_DEG,
    rules: dict[str, Rule] | None = None,
    diagnostics: Diagnostics | None = None,
    source: str | None = None,
    max_findings_per_rule: int | None = None,
    severity: dict[str, Severity | str] | None = None,
    target: str | None = None,
    method: str = "dqs-bc",
) -> Report:
    """Check ``asset`` against the rules.

    Args:
        asset: the asset; None when the file's problems (in ``diagnostics``) left no model to build.
        axis: ``+x -x +y -y +z -z`` or ``auto``.
        order: ``depth`` (DQ001 and DQ002) or ``parents-first`` (DQ002 only).
        select: codes or code prefixes to run (comma-separated string or iterable); None runs all.
        ignore: codes or prefixes to leave out (applied after ``select``).
        tolerance_deg: largest angle between a limb axis and its limb.
        rules: rules by code instead of the registry's (for tests).
        diagnostics: what the lenient read (:func:`dqtool.io.files.load_leniently`) recorded of the file.
        source: the file, when ``asset`` is None (else the asset's ``source_path``).
        max_findings_per_rule: how many findings of each rule the report lists (the first ones; the others are
            counted in ``Report.omitted``); None or 0 lists all.
        severity: per rule code, the severity every finding of that rule gets instead of its own (the
            configuration's ``severity`` table).
        target: the runtime the asset is for (DQ016), one of ``dqtool.rig.rules.targets.RUNTIMES``, or None.
        method: the skinning method the asset is baked for (DQ017): ``lbs``, ``dqs`` or ``dqs-bc``.

    Returns:
        the :class:`Report`.

    Raises:
        UsageError: unknown axis, order, or a select/ignore entry that matches no rule.
        InputError: the asset is inconsistent beyond what the rules report (a cycle in the hierarchy, world
            transforms that overflow).  With ``diagnostics`` (a lenient validation) such a problem is recorded
            there instead (DQ104 reports it) and the rules that met it are listed as not run.
    """
    available = dict(sorted((rules if rules is not None else plugins.rules()).items()))
    chosen = _filter(available, select, ignore)
    cap = _cap(max_findings_per_rule)
    context = ValidationContext(asset, "+y" if axis == AUTO else axis_name(axis), order, float(tolerance_deg))
    context.max_findings_per_rule = cap
    context.target, context.method = _checked_target(target, method)
    fit: dict[str, float] = {}
    findings: dict[str, list[Finding]] = {}
    refused: dict[str, str] = {}  # a model rule that met a problem of the model -> the problem
    omitted: dict[tuple[str, Severity], int] = {}
    overrides = {code.upper(): Severity(level) for code, level in (severity or {}).items()}
    if asset is not None:
        fit = _detect_axis_or_refusal(context, axis, diagnostics, refused)
        for code, rule in chosen.items():
            if rule.needs_model and not refused.get("axis"):
                findings[code] = _run_or_refusal(rule, context, diagnostics, refused, omitted, overrides.get(code))
    context.problems = tuple(diagnostics.problems) if diagnostics is not None else ()
    for code, rule in chosen.items():  # after the model rules: they may have added a problem
        if not rule.needs_model:
            findings[code] = _run(rule, context, omitted, overrides.get(code))
    ran = [rule for code, rule in chosen.items() if code in findings and code not in refused]
    return Report(
        findings=[f for code in chosen if code in findings for f in findings[code]],
        rules=ran,
        skipped=[r for code, r in available.items() if code not in chosen],
        not_run=[r for code, r in chosen.items() if r not in ran],
        notes=_notes(asset, [r for r in chosen.values() if r not in ran], refused, diagnostics),
        axis=context.axis,
        axis_detected=axis == AUTO,
        axis_fit=fit,
        order=order,
        tolerance_deg=float(tolerance_deg),
        source=asset.source_path if asset is not None else source,
        omitted_severities=omitted,
        max_findings_per_rule=cap,
    )


def validate_path(path: str, read_options: ReadOptions = STRICT, **options) -> Report:
    """Read ``path`` leniently (:func:`dqtool.io.files.load_leniently`) and check it: what the input gate would
    refuse becomes findings of the input rules (DQ101-DQ105), every problem of the file at once, and the rules
    that need a model run when the file still gives one.

    Args:
        path: the file; the report's ``source``.
        read_options: the paths policy and memory ceiling (leniency is this function's).
        options: :func:`validate`'s options (``axis``, ``order``, ``select``, ``ignore``, ``tolerance_deg``).

    Raises:
        InputError: nothing could be checked: no such file, no reader, or a file that is not of its format at all
            (:class:`~dqtool.errors.UnparseableError`).
    """
    from ..io.files import load_leniently

    diagnostics = Diagnostics()
    asset = load_leniently(path, read_options, diagnostics)
    report = validate(asset, diagnostics=diagnostics, source=str(path), **options)
    report.source = str(path)
    return report


def _detect_axis_or_refusal(
    context: ValidationContext, axis: str, diagnostics: Diagnostics | None, refused: dict[str, str]
) -> dict[str, float]:
    """``--axis auto``: set ``context.axis``; the fit per candidate axis.  A problem of the model met on the way
    (lenient) goes to ``diagnostics`` and ``refused["axis"]``: no model rule can run then."""
    if axis != AUTO:
        return {}
    try:
        skins = [(context.limbs(s), np.asarray(skin.joints, np.int64)) for s, skin in enumerate(context.asset.skins)]
        context.axis, fit = detect_axis(skins, context.tolerance_deg)
    except InputError as error:
        if diagnostics is None:
            raise
        _record(diagnostics, error)
        refused["axis"] = error.message
        return {}
    return fit


def _run_or_refusal(
    rule: Rule,
    context: ValidationContext,
    diagnostics: Diagnostics | None,
    refused: dict[str, str],
    omitted: dict[tuple[str, Severity], int],
    override: Severity | None,
) -> list[Finding]:
    """:func:`_run`; in a lenient validation a problem of the model the rule meets (an overflowing world transform)
    is recorded once in ``diagnostics`` and the rule counts as not run."""
    try:
        return _run(rule, context, omitted, override)
    except InputError as error:
        if diagnostics is None:
            raise
        _record(diagnostics, error)
        refused[rule.code] = error.message
        return []


def _record(diagnostics: Diagnostics, error: InputError) -> None:
    if all(problem.message != error.message for problem in diagnostics.problems):
        diagnostics.problem(error.kind or "values", error)


def _notes(asset, not_run: list[Rule], refused: dict[str, str], diagnostics: Diagnostics | None) -> list[str]:
    notes = []
    codes = ", ".join(rule.code for rule in not_run)
    if asset is None and not_run:
        notes.append(f"the file's problems leave no model to build, so the rules that check one did not run: {codes}")
    elif not_run:
        reasons = "; ".join(dict.fromkeys(refused.values()))
        notes.append(f"the rules {codes} did not run: the model has a problem they cannot compute with ({reasons})")
    if diagnostics is not None and diagnostics.omitted:
        notes.append(f"{diagnostics.omitted} more problems of the file are not listed")
    return notes


def _checked_target(target: str | None, method: str) -> tuple[str | None, str]:
    from .rules.targets import RUNTIMES, USD_SKINNING_METHODS

    if target is not None and target not in RUNTIMES:
        raise UsageError(f"unknown target {target!r} (use one of {', '.join(RUNTIMES)})")
    if method not in USD_SKINNING_METHODS:
        raise UsageError(f"unknown method {method!r} for validation (use one of {', '.join(USD_SKINNING_METHODS)})")
    return target, method


def _cap(value: int | None) -> int | None:
    if value is None or value == 0:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise UsageError(f"the most findings per rule must be a whole number from 0 (no cap), got {value!r}")
    return value


def _run(
    rule: Rule, context: ValidationContext, omitted: dict[tuple[str, Severity], int], override: Severity | None
) -> list[Finding]:
    """The rule's first findings (up to the context's cap) with code, severity and fix filled in from the rule
    where the check left them out (the severity ``override`` replaces every finding's); the ones past the cap are
    counted into ``omitted`` by (code, severity)."""
    out: list[Finding] = []
    cap = context.max_findings_per_rule
    context.rule_code, context.rule_kept = rule.code, 0
    context.omitted.clear()
    try:
        for finding in rule.check(context):
            severity = override or Severity(finding.severity or rule.severity)
            if cap is not None and len(out) >= cap:
                key = (finding.code or rule.code, severity)
                omitted[key] = omitted.get(key, 0) + 1
                continue
            out.append(replace(finding, code=finding.code or rule.code, severity=severity, fix=finding.fix or rule.fix))
            context.rule_kept = len(out)
    finally:
        context.rule_code = None
    for (_, severity), n in context.omitted.items():
        key = (rule.code, override or Severity(severity or rule.severity))
        omitted[key] = omitted.get(key, 0) + n
    return out


def parse_codes(value: Iterable[str] | str | None) -> list[str]:
    """``"DQ001, DQ01"`` or ``["DQ001"]`` -> upper-case entries; None -> []."""
    if value is None:
        return []
    items = value.split(",") if isinstance(value, str) else [p for v in value for p in str(v).split(",")]
    return [item.strip().upper() for item in items if item.strip()]


def _filter(available: dict[str, Rule], select, ignore) -> dict[str, Rule]:
    selected, ignored = parse_codes(select), parse_codes(ignore)
    for entry in selected + ignored:
        if not any(code.upper().startswith(entry) for code in available):
            raise UsageError(f"no rule matches {entry!r} (rules: {', '.join(available)})")
    chosen = {c: r for c, r in available.items() if not selected or any(c.upper().startswith(s) for s in selected)}
    return {c: r for c, r in chosen.items() if not any(c.upper().startswith(i) for i in ignored)}
