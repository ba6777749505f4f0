"""The checks of a measurement file's content: :class:`MeasurementReader` walks its composed YAML document and
collects every problem (``FILE:LINE: what is wrong``) and warning, and the targets of the values that pass.

It refuses tags other than YAML's plain ones, duplicate and identifying keys anywhere; checks the schema, the
units, the subject code, the profile, the ``suppress`` mapping; and every measurement against the profile's names
and sides, as a positive number and against its reference range (:mod:`.measured_values`).
"""

from __future__ import annotations

from dataclasses import dataclass

from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from . import plausibility
from .measured_values import not_a_positive_number, reference_finding
from .measurement_model import SCHEMA, STANDARD_NAMES, TOP_LEVEL_KEYS, UNITS, VALUE_KEYS, Target
from .privacy import DATE_LIKE, is_identifying, subject_looks_identifying
from .reference import REFERENCE, Range
from .yaml_nodes import PLAIN_TAGS, did_you_mean, is_text, key_text, kind_of, line_of, short_tag


@dataclass
class WrittenValue:
    """One number of the file, before conversion: what it was written as, in which unit, where."""

    label: str  # "stature", "upper_arm_length (left)"
    raw: str
    number: float
    unit: str | None  # None: an unknown unit (already reported): no target
    line: int


class MeasurementReader:
    """Walks a composed YAML document, collecting problems and warnings."""

    def __init__(
        self,
        path: str,
        known: dict[str, frozenset[str]],
        allow_outside_reference: str | None,
        require_schema: bool = True,
    ):
        self.path = path
        self.require_schema = require_schema  # False: an item of a cohort's YAML list, where schema is optional
        self.known = {name: frozenset(sides) for name, sides in known.items()}
        self.allow = allow_outside_reference
        self.problems: list[tuple[int, str]] = []
        self.warnings: list[str] = []
        self.refused: set[int] = set()  # ids of nodes already reported (refused tags)

    # -- reporting

    def problem(self, node: Node | int, text: str) -> None:
        line = node if isinstance(node, int) else line_of(node)
        self.problems.append((line, f"{self.path}:{line}: {text}"))

    def warn(self, line: int, text: str) -> None:
        self.warnings.append(f"{self.path}:{line}: {text}")

    def sorted_problems(self) -> list[str]:
        return [text for _, text in sorted(self.problems, key=lambda p: p[0])]

    # -- the document

    def read(self, root: Node):
        self.check_every_node(root)
        if not isinstance(root, MappingNode):
            self.problem(
                root,
                f"not a measurement file: expected a mapping with 'schema: {SCHEMA}' and "
                f"'measurements:', found {kind_of(root)}",
            )
            return None
        if not self.schema_is_supported(root, self.entries(root, None, "key")):
            return None
        entries = self.entries(root, TOP_LEVEL_KEYS, "key")
        units = self.default_units(entries.get("units"))
        subject = self.subject(entries.get("subject"))
        profile = self.profile(entries.get("profile"))
        targets = self.measurements(root, entries.get("measurements"), units)
        return subject, units or "mm", profile, targets, self.suppress(entries.get("suppress"))

    def check_every_node(self, root: Node) -> None:
        """Tags, duplicate keys, non-text keys and identifying keys, anywhere in the document (each node once)."""
        seen: set[int] = set()
        stack = [root]
        while stack:
            node = stack.pop()
            if id(node) in seen:
                continue
            seen.add(id(node))
            self.check_tag(node)
            if isinstance(node, MappingNode):
                self.check_keys(node)
                stack.extend(child for pair in reversed(node.value) for child in reversed(pair))
            elif isinstance(node, SequenceNode):
                stack.extend(reversed(node.value))

    def check_tag(self, node: Node) -> None:
        if node.tag in PLAIN_TAGS:
            return
        self.refused.add(id(node))
        self.problem(
            node, f"YAML tag {short_tag(node.tag)!r} is refused: a measurement file holds plain numbers and text only"
        )

    def check_keys(self, mapping: MappingNode) -> None:
        first_line: dict[str, int] = {}
        for key, _ in mapping.value:
            if not isinstance(key, ScalarNode):
                self.problem(key, f"keys must be plain text, found {kind_of(key)}")
            elif key.tag.endswith(":merge"):
                self.problem(key, "YAML merge keys (<<) are not supported in measurement files")
            elif is_identifying(key.value):
                self.problem(
                    key,
                    f"{key_text(key)}: identifying data is refused: keep it out of measurement files "
                    "(use a pseudonymous subject code)",
                )
            elif key.value in first_line:
                self.problem(key, f"{key_text(key)}: duplicate key (first given at line {first_line[key.value]})")
            else:
                first_line[key.value] = line_of(key)

    def entries(self, mapping: MappingNode, valid: tuple[str, ...] | None, what: str) -> dict[str, tuple[Node, Node]]:
        """Key text -> (key node, value node), first occurrence, skipping keys already reported; with ``valid``,
        reports unknown keys with the nearest valid one."""
        found: dict[str, tuple[Node, Node]] = {}
        seen: set[str] = set()
        for key, value in mapping.value:
            if not isinstance(key, ScalarNode) or key.tag.endswith(":merge") or is_identifying(key.value):
                continue
            if key.value in seen:  # a duplicate: reported already
                continue
            seen.add(key.value)
            if valid is not None and key.value not in valid:
                self.problem(key, f"{key_text(key)}: unknown {what}{did_you_mean(key.value, valid)}")
                continue
            found[key.value] = (key, value)
        return found

    def schema_is_supported(self, root: MappingNode, entries) -> bool:
        if "schema" not in entries and not self.require_schema:
            return True
        if "schema" not in entries:
            self.problem(root, f"schema: missing (start the file with 'schema: {SCHEMA}')")
            return True  # probably just forgotten: check the rest as version 1
        _, node = entries["schema"]
        if id(node) in self.refused:
            return True
        if is_text(node) and node.value == SCHEMA:
            return True
        shown = repr(node.value) if isinstance(node, ScalarNode) else kind_of(node)
        hint = "; this is a profile, not a measurement file" if str(node.value).startswith("dqtool-profile/") else ""
        self.problems.clear()  # the file follows another version's rules: report only that
        self.problem(node, f"schema {shown} is not supported (this dqtool reads {SCHEMA}){hint}")
        return False

    def default_units(self, entry) -> str | None:
        if entry is None:
            return "mm"
        return self.unit(entry[1])

    def unit(self, node: Node) -> str | None:
        if id(node) in self.refused:
            return None
        if is_text(node) and node.value in UNITS:
            return node.value
        shown = node.value if isinstance(node, ScalarNode) else kind_of(node)
        self.problem(node, f"units {shown!r} is not known (use one of {', '.join(UNITS)})")
        return None

    def subject(self, entry) -> str | None:
        if entry is None:
            return None
        _, node = entry
        if id(node) in self.refused:
            return None
        if not is_text(node):
            if isinstance(node, ScalarNode) and DATE_LIKE.fullmatch(node.value.strip()):
                self.problem(
                    node,
                    "subject: looks like a date: identifying data is refused (use a pseudonymous code such as P-0042)",
                )
            else:
                self.problem(node, "subject: must be a text code such as P-0042 (quote a code made of digits: '0042')")
            return None
        reason = subject_looks_identifying(node.value)
        if reason:
            self.problem(
                node,
                f"subject: looks like {reason}: identifying data is refused (use a pseudonymous code such as P-0042)",
            )
            return None
        if not node.value.strip():
            self.problem(node, "subject: empty (leave it out or give a pseudonymous code such as P-0042)")
            return None
        return node.value

    def suppress(self, entry) -> dict[str, str]:
        """``suppress: {CHECK: REASON}``: plausibility checks left out for this subject, each with its reason."""
        if entry is None or id(entry[1]) in self.refused:
            return {}
        _, node = entry
        if not isinstance(node, MappingNode):
            self.problem(node, "suppress: expected a mapping of plausibility check ids to reasons")
            return {}
        out = {}
        for check, (key, value) in self.entries(node, None, "check").items():
            problem = plausibility.unknown_suppression(check)
            if problem:
                self.problem(key, f"suppress: {problem}")
            elif not is_text(value) or not value.value.strip():
                self.problem(value, f"suppress: {check}: give the reason (a limb difference, an amputation ...)")
            else:
                out[check] = value.value.strip()
        return out

    def profile(self, entry) -> str | None:
        if entry is None:
            return None
        _, node = entry
        if id(node) in self.refused:
            return None
        if not is_text(node) or not node.value.strip():
            self.problem(node, "profile: must be a built-in profile name or the path of a profile YAML file")
            return None
        return node.value

    # -- the measurements

    def measurements(self, root: MappingNode, entry, units: str | None) -> list[Target]:
        if entry is None:
            self.problem(root, "measurements: missing (a mapping of measurement names to values)")
            return []
        key, node = entry
        if id(node) in self.refused:
            return []
        if not isinstance(node, MappingNode):
            self.problem(
                node, f"measurements: expected a mapping of measurement names to values, found {kind_of(node)}"
            )
            return []
        named = self.entries(node, None, "measurement")
        if not named and not node.value:
            self.problem(key, "measurements: empty (give at least one measurement)")
        targets: list[Target] = []
        for name, (name_node, value_node) in named.items():
            targets += self.measurement(name, name_node, value_node, units)
        return targets

    def measurement(self, name: str, name_node: Node, node: Node, units: str | None) -> list[Target]:
        sides = self.known.get(name)
        if sides is None:
            self.report_unknown_name(name, name_node)
        values = self.sided_values(name, node, units)
        if sides is None:
            return []
        targets = []
        for side, value in values:
            target_sides = self.target_sides(name, side, sides, value.line)
            if value.unit is None or not target_sides:
                continue
            value_mm = value.number * UNITS[value.unit]
            if name in REFERENCE:
                self.check_reference(value, value_mm, REFERENCE[name])  # once, though a bare number gives two sides
            targets += [Target(name, target_side, value_mm, value.line) for target_side in target_sides]
        return targets

    def report_unknown_name(self, name: str, node: Node) -> None:
        if name in STANDARD_NAMES:
            self.problem(
                node,
                f"{name}: the profile does not define this measurement (it defines: "
                f"{', '.join(self.known) or 'nothing'})",
            )
        else:
            self.problem(node, f"{name}: unknown measurement{did_you_mean(name, tuple(self.known))}")

    def target_sides(self, name: str, side: str, sides: frozenset[str], line: int) -> list[str]:
        if side == "both":
            return ["both"] if "both" in sides or not sides & {"left", "right"} else sorted(sides & {"left", "right"})
        if side in sides:
            return [side]
        if sides == {"both"}:
            self.problem(line, f"{name}: has no sides in this profile (give one value, not {side})")
        else:
            self.problem(
                line, f"{name}: side {side!r} is not defined by the profile (it defines {', '.join(sorted(sides))})"
            )
        return []

    def sided_values(self, name: str, node: Node, units: str | None) -> list[tuple[str, WrittenValue]]:
        """[(side, value)]: side "both" for a bare number or {value, units}."""
        if isinstance(node, MappingNode) and id(node) not in self.refused:
            return self.mapping_values(name, node, units)
        value = self.single_value(name, node, units)
        return [("both", value)] if value else []

    def mapping_values(self, name: str, node: MappingNode, units: str | None) -> list[tuple[str, WrittenValue]]:
        parts = self.entries(node, VALUE_KEYS, f"key in {name}")
        if "value" in parts and ({"left", "right"} & parts.keys()):
            self.problem(node, f"{name}: give either 'value' or 'left'/'right', not both")
            return []
        if "units" in parts:
            units = self.unit(parts["units"][1])
        if "value" in parts:
            value = self.number(name, parts["value"][1], units)
            return [("both", value)] if value else []
        if not {"left", "right"} & parts.keys():
            if len(parts) == len(node.value):  # otherwise its unknown keys are reported already
                self.problem(node, f"{name}: needs a number, {{left: .., right: ..}} or {{value: .., units: ..}}")
            return []
        found = [
            (side, self.single_value(f"{name} ({side})", parts[side][1], units))
            for side in ("left", "right")
            if side in parts
        ]
        return [(side, value) for side, value in found if value]

    def single_value(self, label: str, node: Node, units: str | None) -> WrittenValue | None:
        """A number, or {value: x, units: u}."""
        if not isinstance(node, MappingNode) or id(node) in self.refused:
            return self.number(label, node, units)
        parts = self.entries(node, ("value", "units"), f"key in {label}")
        if "units" in parts:
            units = self.unit(parts["units"][1])
        if "value" not in parts:
            self.problem(node, f"{label}: needs 'value' (and optionally 'units')")
            return None
        return self.number(label, parts["value"][1], units)

    def number(self, label: str, node: Node, units: str | None) -> WrittenValue | None:
        if id(node) in self.refused:
            return None
        problem = not_a_positive_number(node)
        if problem:
            self.problem(node, f"{label}: {problem}")
            return None
        return WrittenValue(label, node.value, float(node.value), units, line_of(node))

    # -- reference ranges and unit slips

    def check_reference(self, value: WrittenValue, value_mm: float, reference: Range) -> None:
        problem, warning = reference_finding(value.label, value.raw, value.unit, value_mm, reference, self.allow)
        if problem:
            self.problem(value.line, problem)
        if warning:
            self.warn(value.line, warning)
