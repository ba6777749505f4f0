"""Run the validation rules on an asset: ``validate(asset, ...) -> Report``.

Rules come from the plugin registry (``dqtool.plugins.rules()``: the built-ins of
:mod:`dqtool.rig.rules` families plus any plugin's), filtered by ``select`` and ``ignore`` (codes or code prefixes,
as in ruff: ``DQ00`` selects DQ001-DQ009).  With ``axis="auto"`` the signed local axis that fits the most limbs is
detected first (:func:`dqtool.skinning.limbs.detect_axis`) and the axis rule checks against it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from .. import __version__, plugins
from ..errors import UsageError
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
    asset: Asset,
    axis: str = "+y",
    order: str = "depth",
    select: Iterable[str] | str | None = None,
    ignore: Iterable[str] | str | None = None,
    tolerance_deg: float = DEFAULT_TOLERANCE_DEG,
    rules: dict[str, Rule] | None = None,
    max_findings_per_rule: int | None = None,
    severity: dict[str, Severity | str] | None = None,
    target: str | None = None,
    method: str = "dqs-bc",
) -> Report:
    """Check ``asset`` against the rules.

    Args:
        asset: the asset.
        axis: ``+x -x +y -y +z -z`` or ``auto``.
        order: ``depth`` (DQ001 and DQ002) or ``parents-first`` (DQ002 only).
        select: codes or code prefixes to run (comma-separated string or iterable); None runs all.
        ignore: codes or prefixes to leave out (applied after ``select``).
        tolerance_deg: largest angle between a limb axis and its limb.
        rules: rules by code instead of the registry's (for tests).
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
        InputError: the asset is inconsistent beyond what the rules report (a cycle in the hierarchy).
    """
    available = dict(sorted((rules if rules is not None else plugins.rules()).items()))
    chosen = _filter(available, select, ignore)
    cap = _cap(max_findings_per_rule)
    context = ValidationContext(asset, "+y" if axis == AUTO else axis_name(axis), order, float(tolerance_deg))
    context.max_findings_per_rule = cap
    context.target, context.method = _checked_target(target, method)
    fit: dict[str, float] = {}
    if axis == AUTO:
        skins = [(context.limbs(s), np.asarray(skin.joints, np.int64)) for s, skin in enumerate(asset.skins)]
        context.axis, fit = detect_axis(skins, context.tolerance_deg)
    findings: list[Finding] = []
    omitted: dict[tuple[str, Severity], int] = {}
    overrides = {code.upper(): Severity(level) for code, level in (severity or {}).items()}
    for rule in chosen.values():
        findings += _run(rule, context, omitted, overrides.get(rule.code))
    return Report(
        findings=findings,
        rules=list(chosen.values()),
        skipped=[r for code, r in available.items() if code not in chosen],
        axis=context.axis,
        axis_detected=axis == "auto",
        axis_fit=fit,
        order=order,
        tolerance_deg=float(tolerance_deg),
        source=asset.source_path,
        omitted_severities=omitted,
        max_findings_per_rule=cap,
    )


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
