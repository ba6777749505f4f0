"""Measurement files (dqtool-measurements/1), the ANSUR II reference ranges and the JSON schemas."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import click
import pytest

from dqtool.cli.main import DqtoolGroup
from dqtool.errors import DqtoolError, InputError
from dqtool.individualize import reference
from dqtool.individualize.measurements import (
    SCHEMA,
    STANDARD_NAMES,
    STANDARD_SIDES,
    UNITS,
    MeasurementErrors,
    Target,
    dump_measurements,
    is_identifying,
    parse_measurements,
    peek_profile,
    read_measurements,
)
from dqtool.individualize.reference import REFERENCE, percentile_targets

REPO = Path(__file__).resolve().parents[1]
ANSUR = REPO.parent / "shared" / "anthropometry" / "ansur2-percentiles.csv"
PACKAGE = REPO / "dqtool" / "individualize"

SPEC_EXAMPLE = """\
schema: dqtool-measurements/1
subject: P-0042                # pseudonymous code, optional; goes to the report, never into the asset
units: cm                      # mm | cm | m | in: the default for every value
profile: mixamo                # built-in profile name or a path to a profile YAML; default: detected
measurements:
  stature: 171.0
  upper_arm_length: {left: 30.9, right: 31.3}
  forearm_length: 25.8         # a bare number means both sides
  thigh_girth: {value: 55, units: cm}
"""


def measurements(body: str, header: str = "schema: dqtool-measurements/1\n", **kwargs):
    return parse_measurements(header + body, "m.yaml", **kwargs)


def problems(text: str, **kwargs) -> list[str]:
    with pytest.raises(MeasurementErrors) as caught:
        parse_measurements(text, "m.yaml", **kwargs)
    return caught.value.lines()


def one_problem(text: str, **kwargs) -> str:
    found = problems(text, **kwargs)
    assert len(found) == 1, found
    return found[0]


def values(result) -> dict[tuple[str, str], float]:
    return {(t.name, t.side): t.value_mm for t in result.targets}


# --- good files ---------------------------------------------------------------------------------------------------


def test_the_spec_example_reads_in_millimetres(tmp_path):
    path = tmp_path / "p0042.yaml"
    path.write_text(SPEC_EXAMPLE, encoding="utf-8")
    result = read_measurements(path)
    assert (result.path, result.subject, result.units, result.profile) == (str(path), "P-0042", "cm", "mixamo")
    assert result.warnings == []
    assert result.targets == [
        Target("stature", "both", 1710.0, 6),
        Target("upper_arm_length", "left", 309.0, 7),
        Target("upper_arm_length", "right", 313.0, 7),
        Target("forearm_length", "left", 258.0, 8),
        Target("forearm_length", "right", 258.0, 8),
        Target("thigh_girth", "left", 550.0, 9),
        Target("thigh_girth", "right", 550.0, 9),
    ]


def test_sha256_is_of_the_file_bytes(tmp_path):
    import hashlib

    path = tmp_path / "m.yaml"
    data = SPEC_EXAMPLE.replace("\n", "\r\n").encode("utf-8")
    path.write_bytes(data)
    assert read_measurements(path).sha256 == hashlib.sha256(data).hexdigest()


@pytest.mark.parametrize("unit, number", [("mm", 1710), ("cm", 171), ("m", 1.71), ("in", 67.32283464566929)])
def test_every_unit_converts_to_millimetres(unit, number):
    result = measurements(f"units: {unit}\nmeasurements:\n  stature: {number}\n")
    assert result.targets[0].value_mm == pytest.approx(1710.0)
    assert UNITS[unit] * number == pytest.approx(1710.0)


def test_units_default_to_millimetres():
    result = measurements("measurements:\n  stature: 1710\n")
    assert result.units == "mm" and result.targets == [Target("stature", "both", 1710.0, 3)]


def test_a_value_may_name_its_own_unit_and_left_right_may_share_one():
    result = measurements(
        "units: cm\nmeasurements:\n"
        "  hand_length: {left: 18.6, right: {value: 189, units: mm}}\n"
        "  wrist_girth: {left: 6.5, right: 6.6, units: in}\n"
        "  foot_length: {value: 0.26, units: m}\n"
        "  calf_girth: {left: {value: 15, units: in}, right: 38, units: cm}\n"
    )
    assert values(result) == pytest.approx(
        {
            ("hand_length", "left"): 186.0,
            ("hand_length", "right"): 189.0,
            ("wrist_girth", "left"): 165.1,
            ("wrist_girth", "right"): 167.64,
            ("foot_length", "left"): 260.0,
            ("foot_length", "right"): 260.0,
            ("calf_girth", "left"): 381.0,
            ("calf_girth", "right"): 380.0,
        }
    )


def test_a_bare_number_gives_every_side_the_profile_defines():
    known = {"stature": frozenset({"both"}), "forearm_length": frozenset({"left"}), "span": frozenset({"both"})}
    result = measurements("measurements:\n  stature: 1710\n  forearm_length: 258\n  span: 1800\n", known=known)
    assert [(t.name, t.side) for t in result.targets] == [
        ("stature", "both"),
        ("forearm_length", "left"),
        ("span", "both"),
    ]


def test_either_side_may_be_missing():
    result = measurements("measurements:\n  thigh_girth: {right: 600}\n")
    assert result.targets == [Target("thigh_girth", "right", 600.0, 3)]


def test_standard_sides():
    assert STANDARD_SIDES["stature"] == STANDARD_SIDES["neck_girth"] == {"both"}
    assert all(STANDARD_SIDES[n] == {"left", "right"} for n in STANDARD_NAMES if n not in ("stature", "neck_girth"))


def test_numbers_in_exponent_notation_and_with_a_byte_order_mark(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_bytes(
        b"\xef\xbb\xbf" + b"schema: dqtool-measurements/1\nmeasurements:\n  stature: 1.71e3\n  neck_girth: 38e1\n"
    )
    assert values(read_measurements(path)) == {("stature", "both"): 1710.0, ("neck_girth", "both"): 380.0}


def test_peek_profile(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(SPEC_EXAMPLE.replace("stature: 171.0", "stature: -1"), encoding="utf-8")
    assert peek_profile(path) == "mixamo"
    path.write_text("schema: dqtool-measurements/1\nmeasurements: {stature: 1710}\n", encoding="utf-8")
    assert peek_profile(path) is None
    assert peek_profile(tmp_path / "missing.yaml") is None


# --- bad files: every problem one line, "FILE:LINE: ..." ---------------------------------------------------------


def test_every_problem_is_reported_at_once_in_line_order():
    text = (
        "schema: dqtool-measurements/1\n"  # 1
        "units: inch\n"  # 2
        "colour: blue\n"  # 3
        "measurements:\n"  # 4
        "  uper_arm_length: 30\n"  # 5
        "  forearm_length: -3\n"  # 6
        "  hand_length: abc\n"  # 7
        "  neck_girth: {left: 38}\n"  # 8
        "  wrist_girth: {left: 16, rigth: 16}\n"  # 9
        "  stature: 170\n"
    )  # 10
    assert problems(text) == [
        "m.yaml:2: units 'inch' is not known (use one of mm, cm, m, in)",
        "m.yaml:3: colour: unknown key (known: schema, subject, units, profile, measurements, suppress)",
        "m.yaml:5: uper_arm_length: unknown measurement; did you mean upper_arm_length?",
        "m.yaml:6: forearm_length: -3 must be positive",
        "m.yaml:7: hand_length: 'abc' is not a number",
        "m.yaml:8: neck_girth: has no sides in this profile (give one value, not left)",
        "m.yaml:9: rigth: unknown key in wrist_girth; did you mean right?",
    ]


@pytest.mark.parametrize(
    "value, expected",
    [
        ("abc", "stature: 'abc' is not a number"),
        ("'1710'", "stature: '1710' is quoted text, not a number (remove the quotes)"),
        ("171 cm", "stature: '171 cm' is not a number (give the unit apart: {value: 171, units: cm})"),
        ("true", "stature: true is not a number"),
        ("yes", "stature: yes is not a number"),
        (".nan", "stature: .nan is not a finite number"),
        (".inf", "stature: .inf is not a finite number"),
        ("-.inf", "stature: -.inf is not a finite number"),
        ("1e999", "stature: 1e999 is not a finite number"),
        ("0", "stature: 0 must be positive"),
        ("-1710", "stature: -1710 must be positive"),
        ("", "stature: no value given"),
        ("[1710]", "stature: expected a number, found a list"),
        ("0x6BE", "stature: '0x6BE' is not a number"),
        ("{}", "stature: needs a number, {left: .., right: ..} or {value: .., units: ..}"),
        ("{units: cm}", "stature: needs a number, {left: .., right: ..} or {value: .., units: ..}"),
        ("{value: 171, left: 3}", "stature: give either 'value' or 'left'/'right', not both"),
        ("{value: 171, units: furlong}", "units 'furlong' is not known (use one of mm, cm, m, in)"),
        ("{valeu: 171}", "valeu: unknown key in stature; did you mean value?"),
    ],
)
def test_bad_values(value, expected):
    assert one_problem(f"schema: dqtool-measurements/1\nmeasurements:\n  stature: {value}\n") == f"m.yaml:3: {expected}"


def test_bad_side_values_name_the_side():
    assert (
        one_problem("schema: dqtool-measurements/1\nmeasurements:\n  hand_length: {left: 186, right: x}\n")
        == "m.yaml:3: hand_length (right): 'x' is not a number"
    )
    assert (
        one_problem("schema: dqtool-measurements/1\nmeasurements:\n  hand_length:\n    left: {units: cm}\n")
        == "m.yaml:4: hand_length (left): needs 'value' (and optionally 'units')"
    )


def test_a_side_the_profile_does_not_define():
    known = {"forearm_length": frozenset({"left"})}
    line = one_problem(
        "schema: dqtool-measurements/1\nmeasurements:\n  forearm_length: {left: 258, right: 260}\n", known=known
    )
    assert line == "m.yaml:3: forearm_length: side 'right' is not defined by the profile (it defines left)"


def test_odd_keys_stay_on_one_line_and_are_reported_once():
    text = 'schema: dqtool-measurements/1\n"two\\nlines": 1\ncolour: 1\ncolour: 2\nmeasurements: {stature: 1710}\n'
    assert problems(text) == [
        "m.yaml:2: 'two\\nlines': unknown key (known: schema, subject, units, profile, measurements, suppress)",
        "m.yaml:3: colour: unknown key (known: schema, subject, units, profile, measurements, suppress)",
        "m.yaml:4: colour: duplicate key (first given at line 3)",
    ]


def test_a_standard_name_the_profile_lacks_and_a_profile_specific_name():
    known = {"stature": frozenset({"both"}), "biacromial_breadth": frozenset({"both"})}
    found = problems(
        "schema: dqtool-measurements/1\nmeasurements:\n  stature: 1710\n  knee_girth: 380\n  biacromial_bredth: 400\n",
        known=known,
    )
    assert found == [
        "m.yaml:4: knee_girth: the profile does not define this measurement (it defines: stature, biacromial_breadth)",
        "m.yaml:5: biacromial_bredth: unknown measurement; did you mean biacromial_breadth?",
    ]


def test_unknown_top_level_key_with_the_nearest_valid_one():
    assert (
        one_problem("schema: dqtool-measurements/1\nunit: cm\nmeasurements: {stature: 1710}\n")
        == "m.yaml:2: unit: unknown key; did you mean units?"
    )


def test_line_numbers_point_at_each_value():
    result = measurements(
        "measurements:\n\n  upper_arm_length:\n    left: 309\n    # a comment\n    right: 313\n"
        "  neck_girth:\n    {value: 38, units: cm}\n"
    )
    assert [(t.side, t.line) for t in result.targets] == [("left", 5), ("right", 7), ("both", 9)]


def test_missing_keys():
    assert problems("subject: P-1\n") == [
        "m.yaml:1: schema: missing (start the file with 'schema: dqtool-measurements/1')",
        "m.yaml:1: measurements: missing (a mapping of measurement names to values)",
    ]
    assert (
        one_problem("schema: dqtool-measurements/1\nmeasurements: {}\n")
        == "m.yaml:2: measurements: empty (give at least one measurement)"
    )
    assert (
        one_problem("schema: dqtool-measurements/1\nmeasurements: [1, 2]\n")
        == "m.yaml:2: measurements: expected a mapping of measurement names to values, found a list"
    )


def test_subject_and_profile_must_be_text():
    assert problems("schema: dqtool-measurements/1\nsubject: 42\nprofile: [a]\nmeasurements: {stature: 1710}\n") == [
        "m.yaml:2: subject: must be a text code such as P-0042 (quote a code made of digits: '0042')",
        "m.yaml:3: profile: must be a built-in profile name or the path of a profile YAML file",
    ]


@pytest.mark.parametrize("version", ["dqtool-measurements/2", "dqtool-measurements/0", "1"])
def test_the_wrong_schema_version_is_named_and_nothing_else_checked(version):
    text = f"schema: {version}\nwhatever: 1\nmeasurements: {{stature: -1}}\n"
    assert problems(text) == [f"m.yaml:1: schema '{version}' is not supported (this dqtool reads {SCHEMA})"]


def test_a_profile_given_as_a_measurement_file():
    assert one_problem("schema: dqtool-profile/1\nname: x\n") == (
        "m.yaml:1: schema 'dqtool-profile/1' is not supported (this dqtool reads dqtool-measurements/1); "
        "this is a profile, not a measurement file"
    )


def test_duplicate_keys_are_refused_at_every_level():
    text = (
        "schema: dqtool-measurements/1\n"
        "units: cm\n"
        "measurements:\n"
        "  stature: 171\n"
        "  hand_length: {left: 18, left: 19}\n"
        "  stature: 172\n"
        "units: mm\n"
    )
    assert problems(text) == [
        "m.yaml:5: left: duplicate key (first given at line 5)",
        "m.yaml:6: stature: duplicate key (first given at line 4)",
        "m.yaml:7: units: duplicate key (first given at line 2)",
    ]


# --- file-level problems ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, expected",
    [
        ("", "m.yaml: the file is empty (expected 'schema: dqtool-measurements/1' and 'measurements:')"),
        (
            "# only a comment\n",
            "m.yaml: the file is empty (expected 'schema: dqtool-measurements/1' and 'measurements:')",
        ),
        ("---\n", "m.yaml: the file is empty (expected 'schema: dqtool-measurements/1' and 'measurements:')"),
        (
            "- stature\n- 1710\n",
            "m.yaml:1: not a measurement file: expected a mapping with "
            "'schema: dqtool-measurements/1' and 'measurements:', found a list",
        ),
        (
            "just text\n",
            "m.yaml:1: not a measurement file: expected a mapping with "
            "'schema: dqtool-measurements/1' and 'measurements:', found text",
        ),
        (
            "schema: dqtool-measurements/1\nmeasurements: {stature: [1\n",
            "m.yaml:3: not valid YAML: expected ',' or ']', but got '<stream end>'",
        ),
        (
            "schema: dqtool-measurements/1\n  measurements: x\n",
            "m.yaml:2: not valid YAML: mapping values are not allowed here",
        ),
        (
            "schema: dqtool-measurements/1\n---\nschema: dqtool-measurements/1\n",
            "m.yaml:2: not valid YAML: expected a single document in the stream, but found another document",
        ),
        (
            "schema: dqtool-measurements/1\nsubject: a\x07b\n",
            "m.yaml:2: not valid YAML: special characters are not allowed (U+0007)",
        ),
    ],
)
def test_file_level_problems(text, expected):
    assert problems(text) == [expected]


def test_a_file_that_is_not_utf8(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_bytes(b"schema: dqtool-measurements/1\nsubject: Z\xfcrich\n")
    with pytest.raises(MeasurementErrors) as caught:
        read_measurements(path)
    assert caught.value.lines() == [f"{path}:2: not UTF-8 text (byte 0xfc); save the file as UTF-8"]
    path.write_bytes("schema: dqtool-measurements/1\n".encode("utf-16"))
    with pytest.raises(MeasurementErrors, match="UTF-16 text; save it as UTF-8"):
        read_measurements(path)


def test_a_missing_file_and_a_huge_one(tmp_path):
    with pytest.raises(MeasurementErrors) as caught:
        read_measurements(tmp_path / "nope.yaml")
    assert caught.value.lines() == [
        f"{tmp_path / 'nope.yaml'}: cannot read the measurement file: No such file or directory"
    ]
    huge = tmp_path / "huge.yaml"
    huge.write_bytes(b"#" * (2 << 20))
    with pytest.raises(MeasurementErrors, match="too large for a measurement file"):
        read_measurements(huge)


def test_an_alias_bomb_is_walked_once_per_node():
    lines = ["schema: dqtool-measurements/1", "a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
    found = problems("\n".join(lines) + "\nmeasurements: {stature: 1710}\n")
    assert len(found) == 9 and all("unknown key" in line for line in found)


# --- tags ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "value, tag",
    [
        ("!!python/object/apply:os.system ['echo hi']", "!!python/object/apply:os.system"),
        ("!!python/object:collections.OrderedDict {}", "!!python/object:collections.OrderedDict"),
        ("!!python/name:os.system ''", "!!python/name:os.system"),
        ("!!binary aGVsbG8=", "!!binary"),
        ("!!set {a, b}", "!!set"),
        ("!custom 1710", "!custom"),
        ("!<tag:example.com,2024:length> 1710", "tag:example.com,2024:length"),
    ],
)
def test_tags_that_construct_objects_are_refused_with_their_line(value, tag):
    text = f"schema: dqtool-measurements/1\nmeasurements:\n  stature: 1710\n  neck_girth: {value}\n"
    assert one_problem(text) == (
        f"m.yaml:4: YAML tag '{tag}' is refused: a measurement file holds plain numbers and text only"
    )


def test_a_refused_tag_is_never_constructed(tmp_path):
    marker = tmp_path / "constructed"
    path = tmp_path / "m.yaml"
    path.write_text(
        f"schema: dqtool-measurements/1\nx: !!python/object/apply:os.system ['touch {marker}']\n"
        "measurements: {stature: 1710}\n",
        encoding="utf-8",
    )
    with pytest.raises(MeasurementErrors, match="refused"):
        read_measurements(path)
    assert not marker.exists()


def test_plain_tags_are_fine():
    result = measurements("measurements:\n  stature: !!float 1710\n  neck_girth: !!int 380\n")
    assert values(result) == {("stature", "both"): 1710.0, ("neck_girth", "both"): 380.0}


def test_merge_keys_are_refused():
    assert problems(
        "schema: dqtool-measurements/1\nbase: &b {left: 186}\nmeasurements:\n  hand_length: {<<: *b, right: 189}\n"
    ) == [
        "m.yaml:2: base: unknown key (known: schema, subject, units, profile, measurements, suppress)",
        "m.yaml:4: YAML merge keys (<<) are not supported in measurement files",
    ]


# --- privacy ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "key",
    [
        "name",
        "Name",
        "first_name",
        "First Name",
        "last-name",
        "surname",
        "patient_name",
        "Patient Name",
        "birth_date",
        "date_of_birth",
        "Date-Of-Birth",
        "DOB",
        "birthday",
        "address",
        "street",
        "postcode",
        "zip",
        "phone",
        "telephone",
        "mobile",
        "email",
        "E-Mail",
        "mrn",
        "MRN",
        "medical_record_number",
        "record_number",
        "insurance_number",
        "ssn",
        "nhs_number",
        "NHS number",
        "patient_dob",
        "subject_email",
    ],
)
def test_identifying_keys_are_refused_without_echoing_the_value(key):
    text = f"schema: dqtool-measurements/1\n{key}: Jane Q. Public 1980-01-01\nmeasurements: {{stature: 1710}}\n"
    line = one_problem(text)
    assert line == (
        f"m.yaml:2: {key}: identifying data is refused: keep it out of measurement files (use a "
        "pseudonymous subject code)"
    )
    assert "Jane" not in line and "1980" not in line


def test_identifying_keys_are_refused_anywhere():
    text = (
        "schema: dqtool-measurements/1\nmeasurements:\n  stature: 1710\n  name: 12\n"
        "  hand_length: {left: 186, email: x@y.org}\nnotes:\n  - {phone: 123}\n"
    )
    found = problems(text)
    assert [line.split(": ")[0:2] for line in found] == [
        ["m.yaml:4", "name"],
        ["m.yaml:5", "email"],
        ["m.yaml:6", "notes"],
        ["m.yaml:7", "phone"],
    ]
    assert "x@y.org" not in "".join(found)


def test_keys_that_only_resemble_identifying_ones_are_not_identifying():
    assert not any(
        is_identifying(k)
        for k in ("subject", "profile", "units", "hand_length", "neck_girth", "zipper", "names_of_bones", "patient")
    )


@pytest.mark.parametrize(
    "subject, what",
    [
        ("jane.doe@example.org", "an e-mail address"),
        ("1980-01-01", "a date"),  # YAML reads it as a date
        ("'1980-01-01'", "a date"),
        ("P-12/03/1980", "a date"),
        ("'+44 20 7946 0958'", "a phone number"),
        ("'(555) 123-4567'", "a phone number"),
    ],
)
def test_a_subject_that_looks_identifying_is_refused(subject, what):
    line = one_problem(f"schema: dqtool-measurements/1\nsubject: {subject}\nmeasurements: {{stature: 1710}}\n")
    assert line == (
        f"m.yaml:2: subject: looks like {what}: identifying data is refused (use a pseudonymous code such as P-0042)"
    )
    assert subject.strip("'") not in line


@pytest.mark.parametrize("subject", ["P-0042", "'0042'", "S01-A", "trial-7/site-3/subject-12"])
def test_pseudonymous_subject_codes_are_kept(subject):
    result = measurements(f"subject: {subject}\nmeasurements: {{stature: 1710}}\n")
    assert result.subject == subject.strip("'")


# --- reference ranges and unit slips -------------------------------------------------------------------------------


def test_the_spec_unit_slip():
    line = one_problem("schema: dqtool-measurements/1\nunits: cm\nmeasurements:\n  stature: 1.71\n")
    assert line == (
        "m.yaml:4: stature 1.71 cm: did you mean m? (17.1 mm is far below the adult reference range 1482.6-1927 mm)"
    )


@pytest.mark.parametrize(
    "body, expected",
    [
        ("measurements:\n  hand_length: 19\n", "m.yaml:3: hand_length 19 mm: did you mean cm? (19 mm is far below"),
        (
            "units: m\nmeasurements:\n  thigh_girth: {left: 60, right: 0.6}\n",
            "m.yaml:4: thigh_girth (left) 60 m: did you mean cm? (60000 mm is far above",
        ),
        (
            "units: in\nmeasurements:\n  stature: 171\n",
            "m.yaml:4: stature 171 in: did you mean cm? (4343.4 mm is far above",
        ),
        (
            "measurements:\n  foot_length: {value: 10.5, units: cm}\n",
            "m.yaml:3: foot_length 10.5 cm: did you mean in? (105 mm is far below",
        ),
    ],
)
def test_unit_slips(body, expected):
    assert one_problem("schema: dqtool-measurements/1\n" + body).startswith(expected)


def test_outside_the_range_is_a_warning():
    result = measurements("measurements:\n  stature: 1450\n  thigh_girth: {left: 800, right: 760}\n")
    assert result.warnings == [
        "m.yaml:3: stature 1450 mm is below the adult reference range 1482.6-1927 mm "
        "(women's percentile 0.2, men's percentile < 0.1)",
        "m.yaml:4: thigh_girth (left) 800 mm is above the adult reference range 495-774 mm "
        "(women's percentile 99.8, men's percentile 99.6)",
    ]
    assert values(result)[("thigh_girth", "left")] == 800.0


def test_a_warning_carries_a_unit_hint_when_another_unit_fits():
    result = measurements("units: in\nmeasurements:\n  knee_girth: 38\n")
    assert result.warnings == [
        "m.yaml:4: knee_girth 38 in = 965.2 mm is above the adult reference range 312.7-620.5 mm "
        "(women's percentile > 99.9, men's percentile > 99.9) (did you mean cm?)"
    ]


def test_far_outside_the_range_is_an_error():
    text = "schema: dqtool-measurements/1\nmeasurements:\n  stature: 850\n  neck_girth: 800\n"
    assert problems(text) == [
        "m.yaml:3: stature 850 mm is far below the adult reference range 1482.6-1927 mm (below 0.6x its low end); "
        "if it is right, pass --allow-outside-reference REASON",
        "m.yaml:4: neck_girth 800 mm is far above the adult reference range 291-467.2 mm (above 1.6x its high end); "
        "if it is right, pass --allow-outside-reference REASON",
    ]


def test_a_range_warning_names_the_percentile_for_each_sex():
    stature = REFERENCE["stature"]
    for sex in ("female", "male"):
        for p, z in (("p1", 1.0), ("p5", 5.0), ("p50", 50.0), ("p95", 95.0), ("p99", 99.0)):
            assert stature.percentile(sex, stature.percentiles[sex][p]) == pytest.approx(z, abs=1e-3)
    just_below = stature.low_mm - 5.0  # below the women's 1st percentile, but not by much
    assert 0.5 < stature.percentile("female", just_below) < 1.0
    (warning,) = measurements(f"measurements:\n  stature: {just_below}\n").warnings
    assert f"women's percentile {stature.percentile('female', just_below):.1f}, men's percentile < 0.1" in warning


def test_the_far_limits():
    stature = REFERENCE["stature"]
    assert not stature.is_far_outside(0.6 * stature.low_mm) and stature.is_far_outside(0.6 * stature.low_mm - 0.1)
    assert not stature.is_far_outside(1.6 * stature.high_mm) and stature.is_far_outside(1.6 * stature.high_mm + 0.1)


def test_allow_outside_reference_turns_errors_into_warnings_that_name_the_reason():
    body = "units: cm\nmeasurements:\n  stature: 85\n  hand_length: 7.5\n"
    result = measurements(body, allow_outside_reference="paediatric patient, age 2")
    assert result.warnings[2].startswith("m.yaml:5: hand_length 75.0 mm (line 5) is 0.088 of the stature")
    assert result.warnings[:2] == [
        "m.yaml:4: stature 85 cm = 850 mm is far below the adult reference range 1482.6-1927 mm "
        "(women's percentile < 0.1, men's percentile < 0.1); allowed: paediatric patient, age 2",
        "m.yaml:5: hand_length 7.5 cm = 75 mm is far below the adult reference range 160-218 mm "
        "(women's percentile < 0.1, men's percentile < 0.1) (did you mean in?); allowed: paediatric patient, age 2",
    ]
    assert values(result)[("stature", "both")] == 850.0


def test_a_bare_number_for_two_sides_is_checked_once():
    assert len(measurements("measurements:\n  hand_length: 150\n").warnings) == 1


def test_profile_specific_names_have_no_range():
    known = {"span": frozenset({"both"})}
    assert measurements("measurements:\n  span: 5\n", known=known).warnings == []


# --- errors and the CLI ---------------------------------------------------------------------------------------------


def test_measurement_errors_are_input_errors_with_one_line_per_problem():
    error = MeasurementErrors(["a.yaml:1: one", "a.yaml:2: two"], "a.yaml", ["a.yaml:3: w"])
    assert isinstance(error, InputError)
    assert error.lines() == error.problems == ["a.yaml:1: one", "a.yaml:2: two"]
    assert str(error) == "a.yaml:1: one\na.yaml:2: two" and error.warnings == ["a.yaml:3: w"]
    assert DqtoolError("bad", "x.glb").lines() == ["x.glb: bad"]


def test_the_cli_prints_every_line_of_an_error(capsys):
    @click.group(cls=DqtoolGroup)
    def group():
        pass

    @group.command()
    def fail():
        raise MeasurementErrors(["m.yaml:2: first", "m.yaml:5: second"], "m.yaml")

    with pytest.raises(SystemExit) as done:
        group.main(["fail"], prog_name="dqtool")
    assert done.value.code == 2
    assert capsys.readouterr().err == "dqtool: m.yaml:2: first\ndqtool: m.yaml:5: second\n"


# --- writing ------------------------------------------------------------------------------------------------------


TEMPLATE_VALUES = [
    Target("forearm_length", "left", 258.04),
    Target("forearm_length", "right", 257.96),
    Target("stature", "both", 1755.0),
    Target("hand_length", "right", 193.0),
    Target("upper_arm_length", "left", 309.0),
    Target("upper_arm_length", "right", 313.26),
    Target("biacromial_breadth", "both", 415.0),
    Target("arm_span", "both", 1812.0),
]


def test_dump_writes_the_schema_in_a_fixed_order():
    text = dump_measurements(TEMPLATE_VALUES, profile="mixamo", subject="P-0042")
    assert text == (
        "# dqtool measurement file: values in mm; a bare number means both sides.\n"
        "schema: dqtool-measurements/1\n"
        "subject: P-0042\n"
        "units: mm\n"
        "profile: mixamo\n"
        "measurements:\n"
        "  stature: 1755.0\n"
        "  upper_arm_length: {left: 309.0, right: 313.3}\n"
        "  forearm_length: 258.0\n"
        "  hand_length: {right: 193.0}\n"
        "  arm_span: 1812.0\n"
        "  biacromial_breadth: 415.0\n"
    )
    assert dump_measurements(list(reversed(TEMPLATE_VALUES)), profile="mixamo", subject="P-0042") == text


@pytest.mark.parametrize("units", list(UNITS))
def test_dump_then_read_round_trips_to_a_tenth_of_a_millimetre(units):
    known = {**STANDARD_SIDES, "biacromial_breadth": frozenset({"both"}), "arm_span": frozenset({"both"})}
    text = dump_measurements(TEMPLATE_VALUES, units=units, profile="my profiles/rig.yaml", subject="P 42")
    result = parse_measurements(text, "m.yaml", known=known)
    assert (result.units, result.profile, result.subject) == (units, "my profiles/rig.yaml", "P 42")
    expected = {(t.name, t.side): t.value_mm for t in TEMPLATE_VALUES}
    expected[("forearm_length", "left")] = expected[("forearm_length", "right")] = 258.0
    got = values(result)
    assert got.keys() == expected.keys()
    assert all(abs(got[k] - expected[k]) <= 0.05 + 1e-9 for k in expected), (got, expected)


def test_dump_of_a_percentile_person_reads_back_without_warnings():
    targets = [
        Target(name, side, value)
        for name, value in percentile_targets("female", "p5").items()
        for side in sorted(STANDARD_SIDES[name])
    ]
    result = parse_measurements(dump_measurements(targets, units="cm", profile=None), "m.yaml")
    assert result.warnings == [] and result.profile is None and result.subject is None
    assert values(result) == pytest.approx({(t.name, t.side): t.value_mm for t in targets}, abs=0.05)


def test_dump_quotes_text_that_yaml_would_read_otherwise():
    text = dump_measurements([Target("stature", "both", 1710)], profile="yes", subject="0042")
    assert 'subject: "0042"' in text and 'profile: "yes"' in text


def test_dump_refuses_contradictions():
    with pytest.raises(ValueError, match="twice"):
        dump_measurements([Target("stature", "both", 1), Target("stature", "both", 2)], profile=None)
    with pytest.raises(ValueError, match="with and without sides"):
        dump_measurements([Target("hand_length", "left", 1), Target("hand_length", "both", 2)], profile=None)
    with pytest.raises(DqtoolError, match="units 'ft' is not known"):
        dump_measurements([], units="ft", profile=None)


# --- reference ranges -------------------------------------------------------------------------------------------------


def test_reference_covers_exactly_the_standard_names():
    assert tuple(REFERENCE) == STANDARD_NAMES == tuple(reference.DERIVATIONS)


def test_stature_reference_matches_ansur():
    stature = REFERENCE["stature"]
    assert (stature.median_male_mm, stature.median_female_mm) == (1755.0, 1626.0)
    assert (stature.low_mm, stature.high_mm) == (1482.6, 1927.0)
    assert "ANSUR II" in stature.source


def test_every_range_is_ordered():
    for name, r in REFERENCE.items():
        assert (
            0
            < r.low_mm
            < min(r.median_female_mm, r.median_male_mm)
            <= max(r.median_female_mm, r.median_male_mm)
            < r.high_mm
        ), name


@pytest.mark.skipif(not ANSUR.is_file(), reason="the shared ANSUR II percentiles are not here")
def test_the_packaged_table_matches_ansur_ii():
    derived = reference.derive_reference_table(ANSUR.read_text(encoding="utf-8"))
    assert reference.load_reference_table() == derived, (
        "regenerate: python -m dqtool.individualize.reference ../shared/anthropometry/ansur2-percentiles.csv "
        "> dqtool/individualize/data/reference_ranges.yaml"
    )
    packaged = (PACKAGE / "data" / "reference_ranges.yaml").read_text(encoding="utf-8")
    assert reference.render_reference_yaml(derived) == packaged


@pytest.mark.skipif(not ANSUR.is_file(), reason="the shared ANSUR II percentiles are not here")
def test_low_is_the_womens_p1_and_high_the_mens_p99():
    ansur = reference.read_ansur_percentiles(ANSUR.read_text(encoding="utf-8"))
    for name, (variable, minus) in reference.DERIVATIONS.items():
        if minus is None and name != "knee_girth":
            assert REFERENCE[name].low_mm == ansur[variable, "female"]["p1"], name
            assert REFERENCE[name].high_mm == ansur[variable, "male"]["p99"], name
    thigh = REFERENCE["thigh_length"]
    assert thigh.median_male_mm == pytest.approx(
        ansur["trochanterionheight", "male"]["p50"] - ansur["kneeheightmidpatella", "male"]["p50"]
    )
    knee = REFERENCE["knee_girth"]
    assert knee.low_mm == REFERENCE["calf_girth"].low_mm
    assert REFERENCE["calf_girth"].high_mm < knee.high_mm < REFERENCE["thigh_girth"].high_mm


def test_percentile_targets():
    small, large = percentile_targets("female", "p5"), percentile_targets("male", "p95")
    assert tuple(small) == tuple(large) == STANDARD_NAMES
    assert (small["stature"], large["stature"]) == (1525.0, 1870.0)
    assert all(small[n] < percentile_targets("female", "p50")[n] < large[n] for n in STANDARD_NAMES)
    assert all(REFERENCE[n].contains(small[n]) and REFERENCE[n].contains(large[n]) for n in STANDARD_NAMES)
    with pytest.raises(ValueError, match="sex"):
        percentile_targets("other", "p5")
    with pytest.raises(ValueError, match="percentile"):
        percentile_targets("male", "p42")


# --- schemas and packaging ----------------------------------------------------------------------------------------


def test_the_measurement_json_schema_describes_the_file():
    schema = json.loads((PACKAGE / "schemas" / "measurements.schema.json").read_text(encoding="utf-8"))
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["properties"]["schema"]["const"] == SCHEMA
    assert tuple(schema["properties"]) == ("schema", "subject", "units", "profile", "measurements", "suppress")
    assert schema["required"] == ["schema", "measurements"]
    assert schema["$defs"]["units"]["enum"] == list(UNITS)
    names = schema["properties"]["measurements"]["properties"]
    assert tuple(names) == STANDARD_NAMES
    assert {n for n, ref in names.items() if ref["$ref"].endswith("unsidedValue")} == {"stature", "neck_girth"}
    assert _refs_resolve(schema)


def test_the_profile_json_schema():
    schema = json.loads((PACKAGE / "schemas" / "profile.schema.json").read_text(encoding="utf-8"))
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["properties"]["schema"]["const"] == "dqtool-profile/1"
    assert set(schema["properties"]) == {"schema", "name", "description", "up", "joint_prefixes", "measurements"}
    from dqtool.individualize.kinds import kind_names

    assert schema["$defs"]["definition"]["properties"]["kind"]["enum"] == list(kind_names())
    assert _refs_resolve(schema)


def _refs_resolve(schema: dict) -> bool:
    def walk(node):
        if isinstance(node, dict):
            ref = node.get("$ref")
            if ref is not None:
                assert ref.startswith("#/$defs/") and ref.split("/")[-1] in schema["$defs"], ref
            for child in node.values():
                walk(child)
        elif isinstance(node, list):
            for child in node:
                walk(child)

    walk(schema)
    return True


def test_the_data_files_are_packaged():
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = pyproject["tool"]["setuptools"]["package-data"]["dqtool.individualize"]
    assert {"data/*", "schemas/*"} <= set(patterns)
    for folder in ("data", "schemas"):
        assert any((PACKAGE / folder).iterdir())
