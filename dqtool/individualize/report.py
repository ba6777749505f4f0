"""The individualization report: what was asked, what the template had, what the twin re-measures (all in mm).

Top-level keys: ``tool``, ``version``, ``template`` (``path``, ``sha256``), ``measurements_file`` (``path``,
``sha256``), ``subject``, ``profile`` (``name``, ``source``), ``units`` (always ``mm``), ``measurements`` (one entry
per measurement and side: ``name``, ``side``, ``kind``, ``target``, ``template``, ``achieved``, ``residual``
(achieved - target), ``residual_percent``, ``tolerance``, ``within_tolerance``, ``joints``), ``fit`` (``k``, the
global factor, and ``rounds``), ``allow_outside_reference`` (the reason given, or null), ``output`` (``path``,
``sha256``), ``warnings``, ``suppressed_checks`` (per plausibility check the subject suppressed: ``check``,
``reason``, ``suppressed``: the warnings it left out).  A cohort's report names its row in ``measurements_file``.

Tolerances (each kind's, :mod:`.kinds`): lengths and extents 0.5% or 1 mm, girths 2% or 3 mm (whichever is
larger), heights 1%.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from .. import __version__
from ..model import Asset
from .fit import FitResult
from .kinds import kind_of
from .measurement_model import MeasurementFile
from .profiles import Profile
from .segments import Goal


def tolerance_mm(kind: str, target_mm: float) -> float:
    """The larger of the kind's relative and absolute tolerance (:attr:`dqtool.individualize.kinds.Kind.tolerance`)."""
    return kind_of(kind).tolerance_mm(target_mm)


def sha256_of(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def measurement_rows(result: FitResult) -> list[dict[str, Any]]:
    return [_row(goal, achieved) for goal, achieved in zip(result.goals, result.achieved_mm)]


def _row(goal: Goal, achieved: float) -> dict[str, Any]:
    residual = achieved - goal.target_mm
    tolerance = tolerance_mm(goal.kind, goal.target_mm)
    return {
        "name": goal.name,
        "side": goal.side,
        "kind": goal.kind,
        "target": round(goal.target_mm, 3),
        "template": round(goal.template_mm, 3),
        "achieved": round(achieved, 3),
        "residual": round(residual, 3),
        "residual_percent": round(100.0 * residual / goal.target_mm, 4),
        "tolerance": round(tolerance, 3),
        "within_tolerance": abs(residual) <= tolerance,
        "joints": list(goal.joints),
    }


def subject_report(
    template: str,
    patient: MeasurementFile,
    profile: Profile,
    result: FitResult,
    *,
    output: str | None,
    allow_outside_reference: str | None,
    output_sha256: str | None = None,
) -> dict[str, Any]:
    """One subject's report as a JSON-ready dict, as ``dqtool individualize`` writes it for a measurement file and
    for each subject of a cohort (no timestamps: identical inputs give an identical report).

    Args:
        template: the template file (hashed).
        patient: the subject's checked measurements: its file (hashed) and cohort row, subject code, warnings and
            suppressed checks.
        profile: the measurement definitions used.
        result: the fit.
        output: where the twin is written; None: no twin.
        allow_outside_reference: the reason far-outside values were accepted, or None.
        output_sha256: the twin's hash when it is not at ``output`` yet (else the file there is hashed).
    """
    return {
        "tool": "dqtool",
        "version": __version__,
        "template": {"path": str(template), "sha256": sha256_of(template)},
        "measurements_file": {
            "path": str(patient.path),
            "sha256": sha256_of(patient.path),
            **({"row": patient.row} if patient.row is not None else {}),
        },
        "subject": patient.subject,
        "profile": {"name": profile.name, "source": profile.source},
        "units": "mm",
        "measurements": measurement_rows(result),
        "fit": {"k": round(result.k, 6), "rounds": result.rounds},
        "allow_outside_reference": allow_outside_reference,
        "output": {"path": str(output), "sha256": output_sha256 or sha256_of(output)} if output else None,
        "warnings": list(patient.warnings) + list(result.warnings),
        "suppressed_checks": list(patient.suppressions),
    }


def missed(report: dict[str, Any]) -> list[dict[str, Any]]:
    return [row for row in report["measurements"] if not row["within_tolerance"]]


def embed_measurements(asset: Asset, payload: dict[str, Any]) -> None:
    """Record ``payload`` (subject, profile, targets) in the asset's own metadata: glTF ``asset.extras.dqtool``,
    USD ``customLayerData["dqtool:individualize"]`` (JSON text).  Only on ``--embed-measurements``."""
    gltf = asset.passthrough.setdefault("gltf", {})
    info = gltf.setdefault("asset", {})
    extras = info.setdefault("extras", {}) if isinstance(info.get("extras", {}), dict) else {}
    info["extras"] = extras
    extras["dqtool"] = {"individualize": payload}
    asset.passthrough["usd_custom_layer_data"] = {"dqtool:individualize": json.dumps(payload, sort_keys=True)}
