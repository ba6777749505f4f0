"""Writing measurement files: the YAML text of a list of :class:`~.measurement_model.Target` values
(``dqtool measure -o OUT.yaml``), in a unit of the user's choice, rounded to 0.1 mm."""

from __future__ import annotations

import math
import re

import yaml

from ..errors import UsageError
from .measurement_model import SCHEMA, STANDARD_NAMES, UNITS, Target


def dump_measurements(
    values: list[Target], *, units: str = "mm", profile: str | None, subject: str | None = None
) -> str:
    """A measurement file's YAML text for ``values`` (``dqtool measure -o OUT.yaml``).

    A measurement whose left and right values are equal (after rounding) is written as a bare number, an unsided one
    too; others as ``{left: .., right: ..}``. Values are rounded to 0.1 mm in ``units``; names in
    :data:`STANDARD_NAMES` order, then the rest sorted.

    Raises:
        UsageError: unknown units.
        ValueError: the same name and side twice, or a name given both sided and unsided.
    """
    if units not in UNITS:
        raise UsageError(f"units {units!r} is not known (use one of {', '.join(UNITS)})")
    by_name = group_by_name(values)
    lines = [
        "# dqtool measurement file: values in " + units + "; a bare number means both sides.",
        f"schema: {SCHEMA}",
    ]
    if subject is not None:
        lines.append(f"subject: {_yaml_text(subject)}")
    lines.append(f"units: {units}")
    if profile is not None:
        lines.append(f"profile: {_yaml_text(profile)}")
    lines.append("measurements:")
    order = [n for n in STANDARD_NAMES if n in by_name] + sorted(n for n in by_name if n not in STANDARD_NAMES)
    lines += [f"  {_yaml_text(name)}: {_dumped_value(by_name[name], units)}" for name in order]
    return "\n".join(lines) + "\n"


def group_by_name(values: list[Target]) -> dict[str, dict[str, float]]:
    """Name -> side -> value in mm; ValueError for a name and side given twice, or given sided and unsided."""
    by_name: dict[str, dict[str, float]] = {}
    for target in values:
        sides = by_name.setdefault(target.name, {})
        if target.side in sides:
            raise ValueError(f"{target.name} ({target.side}) is given twice")
        if target.side not in ("left", "right", "both"):
            raise ValueError(f"{target.name}: side must be left, right or both, not {target.side!r}")
        sides[target.side] = target.value_mm
        if "both" in sides and len(sides) > 1:
            raise ValueError(f"{target.name} is given both with and without sides")
    return by_name


def _dumped_value(sides: dict[str, float], units: str) -> str:
    shown = {side: rounded_value(value_mm, units) for side, value_mm in sides.items()}
    if "both" in shown:
        return shown["both"]
    if shown.keys() == {"left", "right"} and shown["left"] == shown["right"]:
        return shown["left"]
    return "{" + ", ".join(f"{side}: {shown[side]}" for side in ("left", "right") if side in shown) + "}"


def rounded_value(value_mm: float, units: str) -> str:
    """The value in ``units`` to 0.1 mm (mm: 1 decimal, cm: 2, m: 4, in: 3), shortest form."""
    decimals = math.ceil(-math.log10(0.1 / UNITS[units]) - 1e-9)
    return repr(round(value_mm / UNITS[units], decimals))


def _yaml_text(text: str) -> str:
    """Plain when YAML reads it back as the same text, double-quoted otherwise."""
    if re.fullmatch(r"[A-Za-z0-9_./][A-Za-z0-9_./:-]*", text):
        try:
            if yaml.safe_load(text) == text:
                return text
        except yaml.YAMLError:
            pass
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t") + '"'
