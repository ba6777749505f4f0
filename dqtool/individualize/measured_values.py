"""Checks on one measured value: is it a positive finite number, and is it plausible for an adult.

A value far outside the adult reference range (see :mod:`.reference`) is a problem unless the user gives the
reason; merely outside it, a warning. Either way, when another unit would put the number inside the range, the
message asks whether that unit was meant (a probable unit slip).
"""

from __future__ import annotations

import math
import re

from yaml.nodes import Node, ScalarNode

from .measurement_model import UNITS
from .reference import FAR_ABOVE, FAR_BELOW, Range
from .yaml_nodes import kind_of, shown

DECIMAL = re.compile(r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?")
NOT_FINITE = re.compile(r"[-+]?\.(?:nan|inf)", re.IGNORECASE)


def reference_finding(
    label: str, raw: str, unit: str, value_mm: float, reference: Range, allow: str | None
) -> tuple[str | None, str | None]:
    """``(problem, warning)`` for a value against its adult reference range (either or both None): a warning
    outside the range, naming the percentile it sits at for each sex; a problem far outside it unless ``allow``
    gives the reason, or when another unit would put it inside (a probable slip)."""
    if reference.contains(value_mm):
        return None, None
    written = f"{label} {raw} {unit}"
    slip = _unit_slip(float(raw), unit, reference)
    hint = f"did you mean {slip}? " if slip else ""
    where = "below" if value_mm < reference.low_mm else "above"
    far = reference.is_far_outside(value_mm)
    in_mm = "" if unit == "mm" else f" = {mm_text(value_mm)} mm"
    range_text = f"the adult reference range {mm_text(reference.low_mm)}-{mm_text(reference.high_mm)} mm"
    percentiles = reference.percentile_text(value_mm)
    if not far:
        return None, f"{written}{in_mm} is {where} {range_text} ({percentiles})" + (
            f" ({hint.strip()})" if slip else ""
        )
    if allow is not None:
        return None, (
            f"{written}{in_mm} is far {where} {range_text} ({percentiles})"
            + (f" ({hint.strip()})" if slip else "")
            + f"; allowed: {allow}"
        )
    if slip:
        return f"{written}: did you mean {slip}? ({mm_text(value_mm)} mm is far {where} {range_text})", None
    limit = f"below {FAR_BELOW:g}x its low end" if where == "below" else f"above {FAR_ABOVE:g}x its high end"
    return (
        f"{written}{in_mm} is far {where} {range_text} ({limit}); if it is right, pass --allow-outside-reference REASON",
        None,
    )


def _unit_slip(number: float, unit: str, reference: Range) -> str | None:
    """The unit in which the number would be inside the reference range (nearest the median), or None."""
    median = math.sqrt(reference.median_male_mm * reference.median_female_mm)
    fits = [u for u in UNITS if u != unit and reference.contains(number * UNITS[u])]
    return min(fits, key=lambda u: abs(math.log(number * UNITS[u] / median)), default=None)


def not_a_positive_number(node: Node) -> str | None:
    """What is wrong with a node as a measured value, or None when it is a positive finite number."""
    if not isinstance(node, ScalarNode):
        return f"expected a number, found {kind_of(node)}"
    text = node.value.strip()
    if node.tag.endswith(":null"):
        return "no value given"
    if node.tag.endswith(":bool"):
        return f"{text} is not a number"
    if node.style in ("'", '"'):
        return f"{shown(text)} is quoted text, not a number (remove the quotes)"
    if NOT_FINITE.fullmatch(text):
        return f"{text} is not a finite number"
    if not DECIMAL.fullmatch(text):
        with_unit = re.fullmatch(r"([-+]?[\d.]+)\s*([A-Za-z]+)", text)
        if with_unit:
            return (
                f"{shown(text)} is not a number (give the unit apart: {{value: {with_unit[1]}, units: {with_unit[2]}}})"
            )
        return f"{shown(text)} is not a number"
    if float(text) <= 0:
        return f"{text} must be positive"
    if not math.isfinite(float(text)):
        return f"{text} is not a finite number"
    return None


def mm_text(value_mm: float) -> str:
    """Millimetres to 0.1 mm, without trailing zeros (``1710``, ``25.5``)."""
    return f"{value_mm:.1f}".rstrip("0").rstrip(".")
