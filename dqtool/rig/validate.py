"""Run the validation rules on an asset: ``validate(asset, ...) -> Report``.

Rules come from the plugin registry (``dqtool.plugins.rules()``: the built-ins of
:mod:`dqtool.rig.rules` families plus any plugin's), filtered by ``select`` and ``ignore`` (codes or code prefixes,
as in ruff: ``DQ00`` selects DQ001-DQ009).  With ``axis="auto"`` the signed local axis that fits the most limbs is
detected first (:func:`detect_axis`) and the axis rule checks against it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from .. import __version__, plugins
from ..errors import UsageError
from ..model import Asset
from ..skinning.limbs import AUTO_AXIS_ORDER, choose_axis
from .rules import AXES, DEFAULT_TOLERANCE_DEG, Finding, Rule, Severity, ValidationContext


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

    def count(self, severity: Severity | str) -> int:
        return sum(1 for f in self.findings if f.severity == Severity(severity))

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

    Returns:
        the :class:`Report`.

    Raises:
        UsageError: unknown axis, order, or a select/ignore entry that matches no rule.
        InputError: the asset is inconsistent beyond what the rules report (a cycle in the hierarchy).
    """
    available = dict(sorted((rules if rules is not None else plugins.rules()).items()))
    chosen = _filter(available, select, ignore)
    if axis != "auto" and axis not in AXES:
        raise UsageError(f"unknown axis {axis!r} (use one of {', '.join(AXES)} or auto)")
    context = ValidationContext(asset, "+y" if axis == "auto" else axis, order, float(tolerance_deg))
    fit: dict[str, float] = {}
    if axis == "auto":
        context.axis, fit = detect_axis(context)
    findings = [f for rule in chosen.values() for f in _run(rule, context)]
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
    )


def _run(rule: Rule, context: ValidationContext) -> list[Finding]:
    """The rule's findings with code, severity and fix filled in from the rule where the check left them out."""
    out = []
    for finding in rule.check(context):
        out.append(
            replace(
                finding,
                code=finding.code or rule.code,
                severity=Severity(finding.severity or rule.severity),
                fix=finding.fix or rule.fix,
            )
        )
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


def detect_axis(context: ValidationContext) -> tuple[str, dict[str, float]]:
    """The signed local axis that runs along the most limbs of the asset's skins.

    Every joint with a child counts once (per node, whatever skin lists it); the choice is
    :func:`dqtool.skinning.limbs.choose_axis`'s.

    Returns:
        ``(axis, fit)``: the axis (``"+y"`` when no joint has a child) and, per candidate, the share of joints
        within the tolerance.
    """
    return choose_axis(
        {name: _limb_angles(context, np.array(AXES[name])) for name in AUTO_AXIS_ORDER}, context.tolerance_deg
    )


def _limb_angles(context: ValidationContext, axis: np.ndarray) -> np.ndarray:
    """``(M,)`` float64 off-axis angle of every node that is a joint with a child (first skin listing it wins)."""
    seen: dict[int, float] = {}
    for s, skin in enumerate(context.asset.skins):
        angles = context.limbs(s).off_axis_degrees(axis)
        for node, angle in zip(np.asarray(skin.joints, dtype=np.int64), angles):
            if not np.isnan(angle):
                seen.setdefault(int(node), float(angle))
    return np.array(list(seen.values()))
