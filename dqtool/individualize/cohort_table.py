"""Cohort files: many subjects' measurements, one row each (CSV, TSV, XLSX) or one mapping each (a YAML list).

A table's first row names the columns:

- ``subject``: a pseudonymous code (required, unique; letters, digits, ``.``, ``_``, ``-``: it names the files);
- ``units`` (optional): the unit of that row's values (``mm``, ``cm``, ``m``, ``in``);
- ``suppress`` (optional): plausibility checks left out for that subject, ``CHECK=REASON`` separated by ``;``;
- one column per measurement: ``thigh_girth`` (every side the profile defines) or ``thigh_girth.left`` /
  ``thigh_girth.right``, optionally with the unit in brackets: ``thigh_girth.left[cm]``.

A value's unit is its column's ``[unit]``, else its row's ``units``, else the command's ``--units``, else mm.  An
empty cell is a measurement not taken.  Every value is checked as in a measurement file (positive and finite, the
adult reference ranges, unit slips, plausibility across measurements).  Every problem is one line
``FILE:ROW:COLUMN: what is wrong`` (``ROW`` the spreadsheet's row number, the header being row 1); a YAML list's
items are read as measurement files (``schema`` optional), their problems ``FILE:LINE: ...``.

XLSX is read with openpyxl (the ``cohort`` extra), the first sheet, values as stored (formulas' cached results).
"""

from __future__ import annotations

import csv
import hashlib
import io
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from yaml.nodes import MappingNode, SequenceNode

from ..errors import InputError
from . import plausibility
from .measured_values import DECIMAL, reference_finding
from .measurement_model import MAX_FILE_BYTES, STANDARD_NAMES, UNITS, MeasurementErrors, MeasurementFile, Target
from .measurement_reader import MeasurementReader
from .measurement_writer import group_by_name, rounded_value
from .plausibility import Given
from .privacy import is_identifying, subject_looks_identifying
from .reference import REFERENCE
from .yaml_nodes import compose_document, decode_text, did_you_mean

TABLE_SUFFIXES = (".csv", ".tsv", ".xlsx")
YAML_SUFFIXES = (".yaml", ".yml")
SPECIAL_COLUMNS = ("subject", "units", "suppress")
SUBJECT_CODE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
HEADER = re.compile(r"\s*([A-Za-z0-9_]+)(?:\.(left|right))?\s*(?:\[\s*([A-Za-z]+)\s*\])?\s*")
MAX_COHORT_BYTES = 64 << 20


@dataclass
class Cohort:
    """A cohort file read: the subjects that passed every check, and every problem of the others.

    Attributes:
        path: the file.
        sha256: of its bytes.
        subjects: one :class:`MeasurementFile` per readable row (``row`` set), in file order.
        problems: one line each, ``FILE:ROW:COLUMN: what is wrong``.
        fatal: the file itself cannot be read (its header, its format): no row goes on.
    """

    path: str
    sha256: str
    subjects: list[MeasurementFile] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    fatal: bool = False


def is_cohort_file(path: str | os.PathLike) -> bool:
    """A table (by suffix), or a YAML file whose top level is a list."""
    suffix = Path(path).suffix.lower()
    if suffix in TABLE_SUFFIXES:
        return True
    if suffix not in YAML_SUFFIXES:
        return False
    try:
        with open(path, "rb") as handle:
            head = handle.read(MAX_FILE_BYTES).decode("utf-8-sig", errors="replace")
    except OSError:
        return False
    first = next((line for line in head.splitlines() if line.strip() and not line.lstrip().startswith("#")), "")
    return first.lstrip().startswith("- ") or first.strip() == "-"


def read_cohort(
    path: str | os.PathLike,
    known: dict[str, frozenset[str]],
    units: str | None = None,
    allow_outside_reference: str | None = None,
) -> Cohort:
    """Read a cohort file against a profile's measurement names and sides (``known``).

    Raises:
        InputError: the file cannot be read at all (missing, too large, not UTF-8, an XLSX without openpyxl).
    """
    path = os.fspath(path)
    data = _read(path)
    cohort = Cohort(path, hashlib.sha256(data).hexdigest())
    suffix = Path(path).suffix.lower()
    if suffix in YAML_SUFFIXES:
        _read_yaml_list(cohort, decode_text(data, path), known, allow_outside_reference)
    else:
        rows = _xlsx_rows(data, path) if suffix == ".xlsx" else _text_rows(decode_text(data, path), suffix)
        _TableReader(cohort, known, units, allow_outside_reference).read(rows)
    return cohort


def _read(path: str) -> bytes:
    try:
        size = os.path.getsize(path)
        if size > MAX_COHORT_BYTES:
            raise InputError(f"{size} bytes is too large for a cohort file (at most {MAX_COHORT_BYTES})", path)
        with open(path, "rb") as handle:
            return handle.read()
    except OSError as error:
        raise InputError(f"cannot read the cohort file: {error.strerror or error}", path) from None


def _text_rows(text: str, suffix: str) -> list[tuple[int, list[str]]]:
    """(row number, cells) of a CSV (comma or semicolon, as the first line shows) or TSV."""
    if suffix == ".tsv":
        delimiter = "\t"
    else:
        first = text.split("\n", 1)[0]
        delimiter = ";" if first.count(";") > first.count(",") else ","
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
    return [(reader.line_num, row) for row in reader]


def _xlsx_rows(data: bytes, path: str) -> list[tuple[int, list[str]]]:
    try:
        import openpyxl
    except ImportError:
        raise InputError(
            "reading .xlsx needs openpyxl: pip install 'dqtool[cohort]' (or save the sheet as CSV)", path
        ) from None
    try:
        book = openpyxl.load_workbook(io.BytesIO(data), read_only=True, data_only=True)
    except Exception as error:  # openpyxl raises zipfile, XML and its own errors for a damaged file
        raise InputError(f"not a readable .xlsx workbook: {error.__class__.__name__}: {error}", path) from None
    sheet = book.worksheets[0]
    rows = [
        (number, [_cell_text(v) for v in values]) for number, values in enumerate(sheet.iter_rows(values_only=True), 1)
    ]
    book.close()
    return rows


def _cell_text(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


@dataclass(frozen=True)
class _Column:
    """A measurement column: its header as written, the measurement, the side given (``both``: none), the unit
    in brackets (or None)."""

    header: str
    name: str
    side: str
    unit: str | None


class _TableReader:
    """Reads the rows of a table into subjects, collecting every problem."""

    def __init__(self, cohort: Cohort, known, units: str | None, allow: str | None):
        self.cohort, self.known, self.units, self.allow = cohort, known, units, allow
        self.first_row: dict[str, int] = {}  # subject code -> the row it was first given on

    def problem(self, row: int, column: str, text: str) -> None:
        self.cohort.problems.append(f"{self.cohort.path}:{row}:{column}: {text}")

    def read(self, rows: list[tuple[int, list[str]]]) -> None:
        rows = [(n, cells) for n, cells in rows if any(c.strip() for c in cells)]
        if not rows:
            self.cohort.problems.append(f"{self.cohort.path}: the file is empty (expected a header row)")
            self.cohort.fatal = True
            return
        header_row, header = rows[0]
        specials, columns = self.header(header_row, header)
        if self.cohort.problems:
            self.cohort.fatal = True
            return
        for number, cells in rows[1:]:
            cells = cells + [""] * (len(header) - len(cells))
            before = len(self.cohort.problems)
            if len(cells) > len(header) and any(c.strip() for c in cells[len(header) :]):
                self.problem(number, str(len(header) + 1), "more cells than the header names")
            subject = self.row(number, cells, specials, columns)
            if subject is not None and len(self.cohort.problems) == before:
                self.cohort.subjects.append(subject)

    def header(self, row: int, header: list[str]) -> tuple[dict[str, int], dict[int, _Column]]:
        specials: dict[str, int] = {}
        columns: dict[int, _Column] = {}
        seen: dict[tuple[str, str], str] = {}
        for index, raw in enumerate(header):
            text = raw.strip()
            where = (text if text.isprintable() else repr(text)) or str(index + 1)
            if not text:
                self.problem(row, where, "a column without a header")
                continue
            if is_identifying(text):
                self.problem(
                    row, where, "identifying data is refused: drop the column (use a pseudonymous subject code)"
                )
                continue
            if text in SPECIAL_COLUMNS:
                if text in specials:
                    self.problem(row, where, "duplicate column")
                specials[text] = index
                continue
            column = self.measurement_column(row, text, where)
            if column is None:
                continue
            for side in ("left", "right", "both"):
                clash = seen.get((column.name, side))
                if clash and (column.side == side or "both" in (side, column.side)):
                    self.problem(row, where, f"{column.name} is given twice (also in column {clash})")
                    break
            seen[(column.name, column.side)] = text
            columns[index] = column
        if "subject" not in specials:
            self.cohort.problems.append(f"{self.cohort.path}:{row}: no 'subject' column (a pseudonymous code per row)")
        if not columns:
            self.cohort.problems.append(f"{self.cohort.path}:{row}: no measurement column")
        return specials, columns

    def measurement_column(self, row: int, text: str, where: str) -> _Column | None:
        match = HEADER.fullmatch(text)
        if match is None:
            self.problem(row, where, "not a measurement column (NAME, NAME.left, NAME.right, optionally [UNIT])")
            return None
        name, side, unit = match[1], match[2] or "both", match[3]
        sides = self.known.get(name)
        if sides is None and name in STANDARD_NAMES:
            self.problem(
                row, text, f"{name}: the profile does not define this measurement (it defines: {', '.join(self.known)})"
            )
            return None
        if sides is None:
            self.problem(row, text, f"{name}: unknown measurement{did_you_mean(name, tuple(self.known))}")
            return None
        if side != "both" and side not in sides:
            defined = "no sides" if sides == {"both"} else f"{', '.join(sorted(sides))}"
            self.problem(row, text, f"{name}: side {side!r} is not defined by the profile (it defines {defined})")
            return None
        if unit is not None and unit not in UNITS:
            self.problem(row, text, f"units {unit!r} is not known (use one of {', '.join(UNITS)})")
            return None
        return _Column(text, name, side, unit)

    def row(self, number: int, cells: list[str], specials: dict[str, int], columns: dict[int, _Column]):
        subject = self.subject(number, cells[specials["subject"]].strip())
        units = self.row_units(number, cells, specials)
        suppress = self.suppressions(number, cells[specials["suppress"]]) if "suppress" in specials else {}
        targets: list[Target] = []
        given: dict[tuple[str, str], Given] = {}
        warnings: list[str] = []
        for index, column in columns.items():
            text = cells[index].strip()
            if not text:
                continue
            unit = column.unit or units
            value_mm = self.value(number, column, text, unit, warnings)
            if value_mm is None:
                continue
            for side in _target_sides(column.side, self.known[column.name]):
                targets.append(Target(column.name, side, value_mm, number))
                given[(column.name, side)] = Given(value_mm, f"column {column.header}", f"{self.cohort.path}:{number}")
        if not targets:
            self.problem(number, "subject", "no measurement given in this row")
        if subject is None or units is None:
            return None
        found, suppressions = plausibility.checked(given, suppress)
        return MeasurementFile(
            self.cohort.path,
            self.cohort.sha256,
            subject,
            units,
            None,
            targets,
            warnings + found,
            suppressions,
            row=number,
        )

    def subject(self, number: int, code: str) -> str | None:
        if not code:
            self.problem(number, "subject", "empty: every row needs a pseudonymous subject code")
            return None
        reason = subject_looks_identifying(code)
        if reason:
            self.problem(
                number, "subject", f"looks like {reason}: identifying data is refused (use a code such as P-0042)"
            )
            return None
        if not SUBJECT_CODE.fullmatch(code):
            self.problem(
                number, "subject", "a code of letters, digits, '.', '_' and '-' (it names the twin's files), at most 64"
            )
            return None
        if code in self.first_row:
            self.problem(number, "subject", f"{code!r} is given twice (first on row {self.first_row[code]})")
            return None
        self.first_row[code] = number
        return code

    def row_units(self, number: int, cells: list[str], specials: dict[str, int]) -> str | None:
        text = cells[specials["units"]].strip() if "units" in specials else ""
        if not text:
            return self.units or "mm"
        if text not in UNITS:
            self.problem(number, "units", f"units {text!r} is not known (use one of {', '.join(UNITS)})")
            return None
        return text

    def suppressions(self, number: int, text: str) -> dict[str, str]:
        out = {}
        for part in (p.strip() for p in text.split(";")):
            if not part:
                continue
            check, _, reason = (x.strip() for x in part.partition("="))
            problem = plausibility.unknown_suppression(check)
            if problem:
                self.problem(number, "suppress", problem)
            elif not reason:
                self.problem(number, "suppress", f"{check}: give the reason (CHECK=REASON)")
            else:
                out[check] = reason
        return out

    def value(self, number: int, column: _Column, text: str, unit: str, warnings: list[str]) -> float | None:
        if not DECIMAL.fullmatch(text):
            hint = " (use a point for decimals)" if re.fullmatch(r"\d+,\d+", text) else ""
            shown = repr(text if len(text) <= 40 else text[:37] + "...")
            self.problem(number, column.header, f"{shown} is not a number{hint}")
            return None
        number_value = float(text)
        if not number_value > 0 or number_value == float("inf"):
            self.problem(number, column.header, f"{text} must be a positive finite number")
            return None
        value_mm = number_value * UNITS[unit]
        reference = REFERENCE.get(column.name)
        if reference is not None:
            label = column.name if column.side == "both" else f"{column.name} ({column.side})"
            problem, warning = reference_finding(label, text, unit, value_mm, reference, self.allow)
            if problem:
                self.problem(number, column.header, problem)
            if warning:
                warnings.append(f"{self.cohort.path}:{number}:{column.header}: {warning}")
        return value_mm


def _target_sides(side: str, sides: frozenset[str]) -> list[str]:
    if side != "both":
        return [side]
    return ["both"] if "both" in sides or not sides & {"left", "right"} else sorted(sides & {"left", "right"})


def _read_yaml_list(cohort: Cohort, text: str, known, allow: str | None) -> None:

    try:
        root = compose_document(text, cohort.path)
    except MeasurementErrors as error:
        cohort.problems += error.lines()
        cohort.fatal = True
        return
    if not isinstance(root, SequenceNode):
        cohort.problems.append(f"{cohort.path}: a YAML cohort is a list of measurement mappings")
        cohort.fatal = True
        return
    first_line: dict[str, int] = {}
    for item in root.value:
        line = item.start_mark.line + 1
        if not isinstance(item, MappingNode):
            cohort.problems.append(f"{cohort.path}:{line}: each item is a measurement mapping (subject, measurements)")
            continue
        reader = MeasurementReader(cohort.path, known, allow, require_schema=False)
        result = reader.read(item)
        if reader.problems:
            cohort.problems += reader.sorted_problems()
            continue
        subject, units, profile, targets, suppress = result
        if profile is not None:
            cohort.problems.append(
                f"{cohort.path}:{line}: profile: give a cohort's profile with --profile, not per item"
            )
            continue
        if subject is None:
            cohort.problems.append(f"{cohort.path}:{line}: subject: missing (every item needs a pseudonymous code)")
            continue
        if not SUBJECT_CODE.fullmatch(subject):
            cohort.problems.append(
                f"{cohort.path}:{line}: subject: a code of letters, digits, '.', '_' and '-' (it names the files)"
            )
            continue
        if subject in first_line:
            cohort.problems.append(
                f"{cohort.path}:{line}: subject: {subject!r} is given twice (first on line {first_line[subject]})"
            )
            continue
        first_line[subject] = line
        given = {(t.name, t.side): Given(t.value_mm, f"line {t.line}", f"{cohort.path}:{t.line}") for t in targets}
        found, suppressions = plausibility.checked(given, suppress)
        cohort.subjects.append(
            MeasurementFile(
                cohort.path,
                cohort.sha256,
                subject,
                units,
                profile,
                targets,
                reader.warnings + found,
                suppressions,
                line,
            )
        )


def dump_cohort(rows: list[tuple[str, list[Target]]], units: str = "mm", delimiter: str = ",") -> str:
    """A cohort table's text: a ``subject`` and a ``units`` column, then one column per measurement and side
    (``NAME`` for an unsided one, ``NAME.left``/``NAME.right``), values to 0.1 mm in ``units`` (``dqtool measure
    --format csv``)."""

    grouped = [(subject, group_by_name(targets)) for subject, targets in rows]
    columns: list[tuple[str, str]] = []
    for _, by_name in grouped:
        for name, sides in by_name.items():
            for side in sorted(sides):
                if (name, side) not in columns:
                    columns.append((name, side))
    out = io.StringIO()
    writer = csv.writer(out, delimiter=delimiter, lineterminator="\n")
    writer.writerow(["subject", "units", *(name if side == "both" else f"{name}.{side}" for name, side in columns)])
    for subject, by_name in grouped:
        values = [by_name.get(name, {}).get(side) for name, side in columns]
        writer.writerow([subject, units, *("" if v is None else rounded_value(v, units) for v in values)])
    return out.getvalue()


def subject_code_for(path: str | os.PathLike) -> str:
    """A subject code from a file's stem (characters a code may not hold become ``-``)."""
    stem = re.sub(r"[^A-Za-z0-9._-]", "-", Path(path).stem).strip(".-_") or "subject"
    return stem[:64]
