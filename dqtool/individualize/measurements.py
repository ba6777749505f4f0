"""Measurement files (``schema: dqtool-measurements/1``): one patient's measured sizes, read strictly.

A measurement file is YAML (read with the safe loader only)::

    schema: dqtool-measurements/1   # required
    subject: P-0042                 # optional pseudonymous code (text); never a name, date, e-mail or phone number
    units: cm                       # optional: mm | cm | m | in, the unit of every value that names none; default mm
    profile: mixamo                 # optional: a built-in profile name or a path to a profile YAML; default: detected
    measurements:                   # required: measurement name -> value
      stature: 171.0                              # a bare number: every side the profile defines
      upper_arm_length: {left: 30.9, right: 31.3} # per side; either may be missing
      thigh_girth: {value: 55, units: cm}         # a value in its own unit
      forearm_length: {left: {value: 258, units: mm}, right: 25.9}
      hand_length: {left: 18.6, right: 18.9, units: cm}  # 'units' beside left/right applies to both

Every value is converted to millimetres. :func:`read_measurements` reports every problem of a file at once, one
line each as ``FILE:LINE: what is wrong``, in a :class:`MeasurementErrors`:

- YAML that is not UTF-8, not YAML, empty or not a mapping; duplicate keys (PyYAML would keep the last);
- tags other than YAML's plain ones (``!!python/object...``, ``!!binary``, any ``!custom`` tag): refused unbuilt;
- a missing ``schema``, or another version (then that is the only problem reported: the file follows other rules);
- unknown keys and measurement names, with the nearest valid one; a side the profile does not define;
- values that are not positive finite numbers (booleans, quoted numbers, ``.nan``, ``.inf``, 0, negatives);
- unknown units; probable unit slips (far outside the reference range in its unit, inside it in another);
- identifying keys anywhere (``name``, ``date_of_birth``, ``email``, ``mrn`` ... in any case, with ``-``, ``_``,
  space or nothing between the words); a ``subject`` that looks like an e-mail address, a date or a phone number;
- values far outside the adult reference range (see :mod:`.reference`): below ``FAR_BELOW`` (0.6) times its low
  end or above ``FAR_ABOVE`` (1.6) times its high end, unless ``allow_outside_reference`` gives the reason. Values
  merely outside the range, or far outside when allowed, become warnings in :attr:`MeasurementFile.warnings`.

No message echoes the value of an identifying key or subject.
"""

from __future__ import annotations

import codecs
import difflib
import hashlib
import math
import os
import re
from dataclasses import dataclass, field

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from ..errors import InputErrors, UsageError
from . import plausibility
from .plausibility import Given
from .reference import FAR_ABOVE, FAR_BELOW, REFERENCE, Range
from .yaml_depth import MAX_DEPTH, too_deep

UNITS: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}  # millimetres per unit
STANDARD_NAMES: tuple[str, ...] = (
    "stature",
    "upper_arm_length",
    "forearm_length",
    "hand_length",
    "thigh_length",
    "shank_length",
    "foot_length",
    "upper_arm_girth",
    "forearm_girth",
    "wrist_girth",
    "thigh_girth",
    "knee_girth",
    "calf_girth",
    "ankle_girth",
    "neck_girth",
)
UNSIDED_STANDARD_NAMES = frozenset({"stature", "neck_girth"})
STANDARD_SIDES: dict[str, frozenset[str]] = {
    name: frozenset({"both"}) if name in UNSIDED_STANDARD_NAMES else frozenset({"left", "right"})
    for name in STANDARD_NAMES
}
SCHEMA = "dqtool-measurements/1"
TOP_LEVEL_KEYS = ("schema", "subject", "units", "profile", "measurements", "suppress")
VALUE_KEYS = ("left", "right", "value", "units")
MAX_FILE_BYTES = 1 << 20

IDENTIFYING_KEYS = frozenset(
    re.sub(r"[^a-z0-9]", "", key)
    for key in (
        "name",
        "first_name",
        "last_name",
        "surname",
        "forename",
        "given_name",
        "family_name",
        "full_name",
        "middle_name",
        "maiden_name",
        "patient_name",
        "initials",
        "birth_date",
        "date_of_birth",
        "dob",
        "birthday",
        "birthdate",
        "birth_place",
        "place_of_birth",
        "address",
        "street",
        "street_address",
        "home_address",
        "postcode",
        "post_code",
        "postal_code",
        "zip",
        "zip_code",
        "phone",
        "phone_number",
        "telephone",
        "telephone_number",
        "mobile",
        "mobile_number",
        "cell_phone",
        "fax",
        "email",
        "email_address",
        "e_mail",
        "mrn",
        "medical_record_number",
        "record_number",
        "hospital_number",
        "patient_id",
        "patient_number",
        "insurance_number",
        "insurance_id",
        "policy_number",
        "ssn",
        "social_security_number",
        "nhs_number",
        "national_id",
        "passport_number",
    )
)
IDENTIFYING_PREFIXES = ("patient", "subject", "client", "person")

PLAIN_TAGS = frozenset(
    f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "map", "seq", "timestamp", "merge")
)  # merge keys: refused apart
DECIMAL = re.compile(r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?")
NOT_FINITE = re.compile(r"[-+]?\.(?:nan|inf)", re.IGNORECASE)
EMAIL_LIKE = re.compile(r"[^@\s]+@[^@\s]+")
DATE_LIKE = re.compile(r"(?<!\d)(?:\d{4}[-/.]\d{1,2}[-/.]\d{1,2}|\d{1,2}[-/.]\d{1,2}[-/.]\d{2,4})(?!\d)")
PHONE_LIKE = re.compile(r"\+?[\d\s().-]{7,}")


@dataclass(frozen=True)
class Target:
    """One measured value: a measurement name, the side it is for, its value in millimetres, its YAML line."""

    name: str
    side: str  # "left" | "right" | "both"
    value_mm: float
    line: int | None = None  # 1-based line in the YAML file


@dataclass
class MeasurementFile:
    """A measurement file that passed every check (warnings aside)."""

    path: str
    sha256: str  # of the file's bytes
    subject: str | None
    units: str  # the file's default unit
    profile: str | None  # as written (a built-in name or a path); None: detect
    targets: list[Target]
    warnings: list[str] = field(default_factory=list)  # one line each, "FILE:LINE: ..."
    suppressions: list[dict] = field(default_factory=list)  # plausibility checks suppressed: check, reason, ...
    row: int | None = None  # a cohort's row (its line in a YAML list)


class MeasurementErrors(InputErrors):
    """Every problem of a measurement file, one line each (``FILE:LINE: what is wrong``), and the warnings found
    on the way."""

    def __init__(self, problems: list[str], path: str | None = None, warnings: list[str] | None = None):
        super().__init__(problems, path)
        self.warnings = list(warnings or [])


# --- reading ----------------------------------------------------------------------------------------------------------


def read_measurements(
    path, known: dict[str, frozenset[str]] | None = None, allow_outside_reference: str | None = None
) -> MeasurementFile:
    """Read and check a measurement file.

    Args:
        path: the YAML file.
        known: the measurement names the chosen profile defines -> the sides it defines for each (``{"both"}`` for an
            unsided one). None: :data:`STANDARD_SIDES`.
        allow_outside_reference: the reason values far outside the adult reference ranges are right (a child, a
            limb difference...): they become warnings that name it instead of errors.

    Returns:
        The file's targets, one per side: a bare number gives one target per side the profile defines.

    Raises:
        MeasurementErrors: every problem found, one line each.
    """
    path = os.fspath(path)
    data = _read_bytes(path)
    text = decode_text(data, path)
    return _parse(text, path, hashlib.sha256(data).hexdigest(), known, allow_outside_reference)


def parse_measurements(
    text: str,
    path: str = "<string>",
    known: dict[str, frozenset[str]] | None = None,
    allow_outside_reference: str | None = None,
) -> MeasurementFile:
    """:func:`read_measurements` on a string (``sha256`` is that of its UTF-8 bytes)."""
    return _parse(text, path, hashlib.sha256(text.encode("utf-8")).hexdigest(), known, allow_outside_reference)


def peek_profile(path) -> str | None:
    """The ``profile`` a measurement file names, without checking the rest (to choose ``known`` for
    :func:`read_measurements`); None when it names none or cannot be read (the full read reports why)."""
    value = _peek(path, "profile")
    return value.value if value is not None and _is_text(value) and value.value.strip() else None


def peek_measurement_names(path) -> list[str]:
    """The measurement names a file gives, without checking them (so a caller can report what else is wrong
    with them, such as joints the template lacks, beside the file's own problems); [] when unreadable."""
    value = _peek(path, "measurements")
    if not isinstance(value, MappingNode):
        return []
    return [key.value for key, _ in value.value if isinstance(key, ScalarNode)]


def _peek(path, top_level_key: str) -> Node | None:
    try:
        text = decode_text(_read_bytes(os.fspath(path)), os.fspath(path))
        root = None if too_deep(text) else yaml.compose(text, Loader=yaml.SafeLoader)
    except (MeasurementErrors, yaml.YAMLError, RecursionError):
        return None
    if not isinstance(root, MappingNode):
        return None
    return next(
        (value for key, value in root.value if isinstance(key, ScalarNode) and key.value == top_level_key), None
    )


def _read_bytes(path: str) -> bytes:
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise MeasurementErrors(
                [f"{path}: {size} bytes is too large for a measurement file (at most {MAX_FILE_BYTES} bytes)"], path
            )
        with open(path, "rb") as handle:
            return handle.read()
    except OSError as error:
        raise MeasurementErrors(
            [f"{path}: cannot read the measurement file: {error.strerror or error}"], path
        ) from None


def decode_text(data: bytes, path: str) -> str:
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        raise MeasurementErrors([f"{path}: the file is UTF-16 text; save it as UTF-8"], path)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = data[: error.start].count(b"\n") + 1
        raise MeasurementErrors(
            [f"{path}:{line}: not UTF-8 text (byte 0x{data[error.start]:02x}); save the file as UTF-8"], path
        ) from None


def _parse(text: str, path: str, sha256: str, known, allow_outside_reference) -> MeasurementFile:
    root = compose_document(text, path)
    reader = MeasurementReader(path, STANDARD_SIDES if known is None else known, allow_outside_reference)
    result = reader.read(root)
    if reader.problems:
        raise MeasurementErrors(reader.sorted_problems(), path, reader.warnings)
    subject, units, profile, targets, suppress = result
    given = {(t.name, t.side): Given(t.value_mm, f"line {t.line}", f"{path}:{t.line}") for t in targets}
    warnings, suppressions = plausibility.checked(given, suppress)
    return MeasurementFile(path, sha256, subject, units, profile, targets, reader.warnings + warnings, suppressions)


def compose_document(text: str, path: str) -> Node:
    if too_deep(text):
        raise MeasurementErrors([f"{path}: not a measurement file: nested deeper than {MAX_DEPTH} levels"], path)
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        where = f"{path}:{mark.line + 1}" if mark else path
        what = error.problem or error.context
        if error.context and what.startswith("but "):  # "expected a single document in the stream, but found ..."
            what = f"{error.context}, {what}"
        raise MeasurementErrors([f"{where}: not valid YAML: {what}"], path) from None
    except yaml.reader.ReaderError as error:
        line = text[: error.position].count("\n") + 1
        code = error.character if isinstance(error.character, int) else ord(error.character)
        raise MeasurementErrors([f"{path}:{line}: not valid YAML: {error.reason} (U+{code:04X})"], path) from None
    except yaml.YAMLError as error:
        raise MeasurementErrors([f"{path}: not valid YAML: {str(error).splitlines()[0]}"], path) from None
    except RecursionError:
        raise MeasurementErrors([f"{path}: not a measurement file: nested too deeply"], path) from None
    if root is None or (isinstance(root, ScalarNode) and root.tag.endswith(":null")):
        raise MeasurementErrors([f"{path}: the file is empty (expected 'schema: {SCHEMA}' and 'measurements:')"], path)
    return root


@dataclass
class _Value:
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
        line = node if isinstance(node, int) else _line(node)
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
                f"'measurements:', found {_found(root)}",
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
            node, f"YAML tag {_short_tag(node.tag)!r} is refused: a measurement file holds plain numbers and text only"
        )

    def check_keys(self, mapping: MappingNode) -> None:
        first_line: dict[str, int] = {}
        for key, _ in mapping.value:
            if not isinstance(key, ScalarNode):
                self.problem(key, f"keys must be plain text, found {_found(key)}")
            elif key.tag.endswith(":merge"):
                self.problem(key, "YAML merge keys (<<) are not supported in measurement files")
            elif is_identifying(key.value):
                self.problem(
                    key,
                    f"{_key(key)}: identifying data is refused: keep it out of measurement files "
                    "(use a pseudonymous subject code)",
                )
            elif key.value in first_line:
                self.problem(key, f"{_key(key)}: duplicate key (first given at line {first_line[key.value]})")
            else:
                first_line[key.value] = _line(key)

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
                self.problem(key, f"{_key(key)}: unknown {what}{did_you_mean(key.value, valid)}")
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
        if _is_text(node) and node.value == SCHEMA:
            return True
        shown = repr(node.value) if isinstance(node, ScalarNode) else _found(node)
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
        if _is_text(node) and node.value in UNITS:
            return node.value
        shown = node.value if isinstance(node, ScalarNode) else _found(node)
        self.problem(node, f"units {shown!r} is not known (use one of {', '.join(UNITS)})")
        return None

    def subject(self, entry) -> str | None:
        if entry is None:
            return None
        _, node = entry
        if id(node) in self.refused:
            return None
        if not _is_text(node):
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
            elif not _is_text(value) or not value.value.strip():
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
        if not _is_text(node) or not node.value.strip():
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
            self.problem(node, f"measurements: expected a mapping of measurement names to values, found {_found(node)}")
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

    def sided_values(self, name: str, node: Node, units: str | None) -> list[tuple[str, _Value]]:
        """[(side, value)]: side "both" for a bare number or {value, units}."""
        if isinstance(node, MappingNode) and id(node) not in self.refused:
            return self.mapping_values(name, node, units)
        value = self.single_value(name, node, units)
        return [("both", value)] if value else []

    def mapping_values(self, name: str, node: MappingNode, units: str | None) -> list[tuple[str, _Value]]:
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

    def single_value(self, label: str, node: Node, units: str | None) -> _Value | None:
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

    def number(self, label: str, node: Node, units: str | None) -> _Value | None:
        if id(node) in self.refused:
            return None
        problem = _not_a_positive_number(node)
        if problem:
            self.problem(node, f"{label}: {problem}")
            return None
        return _Value(label, node.value, float(node.value), units, _line(node))

    # -- reference ranges and unit slips

    def check_reference(self, value: _Value, value_mm: float, reference: Range) -> None:
        problem, warning = reference_finding(value.label, value.raw, value.unit, value_mm, reference, self.allow)
        if problem:
            self.problem(value.line, problem)
        if warning:
            self.warn(value.line, warning)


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
    in_mm = "" if unit == "mm" else f" = {_mm(value_mm)} mm"
    range_text = f"the adult reference range {_mm(reference.low_mm)}-{_mm(reference.high_mm)} mm"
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
        return f"{written}: did you mean {slip}? ({_mm(value_mm)} mm is far {where} {range_text})", None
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


def _not_a_positive_number(node: Node) -> str | None:
    """What is wrong with a node as a measured value, or None when it is a positive finite number."""
    if not isinstance(node, ScalarNode):
        return f"expected a number, found {_found(node)}"
    text = node.value.strip()
    if node.tag.endswith(":null"):
        return "no value given"
    if node.tag.endswith(":bool"):
        return f"{text} is not a number"
    if node.style in ("'", '"'):
        return f"{_shown(text)} is quoted text, not a number (remove the quotes)"
    if NOT_FINITE.fullmatch(text):
        return f"{text} is not a finite number"
    if not DECIMAL.fullmatch(text):
        with_unit = re.fullmatch(r"([-+]?[\d.]+)\s*([A-Za-z]+)", text)
        if with_unit:
            return (
                f"{_shown(text)} is not a number (give the unit apart: "
                f"{{value: {with_unit[1]}, units: {with_unit[2]}}})"
            )
        return f"{_shown(text)} is not a number"
    if float(text) <= 0:
        return f"{text} must be positive"
    if not math.isfinite(float(text)):
        return f"{text} is not a finite number"
    return None


# --- privacy ----------------------------------------------------------------------------------------------------------


def is_identifying(key: str) -> bool:
    """Whether a key names identifying data (``Date of Birth``, ``patient-name``, ``EMAIL``, ``mrn`` ...)."""
    folded = re.sub(r"[^a-z0-9]", "", key.lower())
    if folded in IDENTIFYING_KEYS:
        return True
    return any(folded.startswith(p) and folded[len(p) :] in IDENTIFYING_KEYS for p in IDENTIFYING_PREFIXES)


def subject_looks_identifying(subject: str) -> str | None:
    """ "an e-mail address", "a date" or "a phone number" when the subject code looks like one, else None."""
    text = subject.strip()
    if EMAIL_LIKE.search(text):
        return "an e-mail address"
    if DATE_LIKE.search(text):
        return "a date"
    if PHONE_LIKE.fullmatch(text) and sum(c.isdigit() for c in text) >= 7:
        return "a phone number"
    return None


# --- writing ----------------------------------------------------------------------------------------------------------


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


# --- helpers ----------------------------------------------------------------------------------------------------------


def _key(node: ScalarNode) -> str:
    """A key as shown in a problem line: as written when short and printable, quoted and escaped otherwise."""
    return node.value if node.value.isprintable() and 0 < len(node.value) <= 60 else _shown(node.value)


def _line(node: Node) -> int:
    return node.start_mark.line + 1


def _is_text(node: Node) -> bool:
    return isinstance(node, ScalarNode) and node.tag.endswith(":str")


def _found(node: Node) -> str:
    if isinstance(node, MappingNode):
        return "a mapping"
    if isinstance(node, SequenceNode):
        return "a list"
    if node.tag.endswith(":null"):
        return "nothing"
    if node.tag.endswith((":int", ":float")):
        return "a number"
    if node.tag.endswith(":bool"):
        return "true/false"
    return "text"


def _shown(text: str) -> str:
    return repr(text if len(text) <= 40 else text[:37] + "...")


def _short_tag(tag: str) -> str:
    return "!!" + tag[len("tag:yaml.org,2002:") :] if tag.startswith("tag:yaml.org,2002:") else tag


def did_you_mean(name: str, valid) -> str:
    close = difflib.get_close_matches(name.lower(), list(valid), n=1, cutoff=0.6)
    return f"; did you mean {close[0]}?" if close else f" (known: {', '.join(valid)})"


def _mm(value_mm: float) -> str:
    return f"{value_mm:.1f}".rstrip("0").rstrip(".")
