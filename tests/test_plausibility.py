"""Plausibility across one subject's measurements: girth order, left/right differences, segments against stature,
and suppressions with a reason."""

from __future__ import annotations

import json

import pytest

from dqtool.individualize.measurements import MeasurementErrors, parse_measurements
from dqtool.individualize.plausibility import STATURE_RATIOS, check_ids

HEADER = "schema: dqtool-measurements/1\n"
HEALTHY = """\
measurements:
  stature: 1700
  forearm_girth: 260
  wrist_girth: 160
  thigh_length: {left: 400, right: 404}
  calf_girth: 360
  thigh_girth: 560
"""


def read(body: str):
    return parse_measurements(HEADER + body, "m.yaml")


def across(result) -> list[str]:
    """The plausibility warnings (the range warnings left out)."""
    return [w for w in result.warnings if "reference range" not in w]


def test_a_healthy_subject_gets_no_plausibility_warning():
    assert read(HEALTHY).warnings == []
    assert read(HEALTHY).suppressions == []


def test_a_wrist_larger_than_the_forearm_gets_one_warning_naming_both_and_their_lines():
    result = read(HEALTHY.replace("wrist_girth: 160", "wrist_girth: 270"))
    assert across(result) == [
        "m.yaml:5: wrist_girth 270.0 mm (line 5) is not smaller than forearm_girth 260.0 mm (line 4): "
        "a limb's girths shrink toward its end"
    ]


def test_sides_that_differ_give_the_ordering_per_side():
    result = read(HEALTHY.replace("wrist_girth: 160", "wrist_girth: {left: 160, right: 265}"))
    ordering, sides = across(result)
    assert ordering.startswith(
        "m.yaml:5: wrist_girth (right) 265.0 mm (line 5) is not smaller than forearm_girth (right)"
    )
    assert sides.startswith("m.yaml:5: wrist_girth: left 160.0 mm (line 5) and right 265.0 mm (line 5) differ by")


def test_a_20_percent_left_right_length_difference_gets_one_warning_naming_both_sides():
    result = read(HEALTHY.replace("{left: 400, right: 404}", "{left: 380, right: 463}"))
    assert result.warnings == [
        "m.yaml:6: thigh_length: left 380.0 mm (line 6) and right 463.0 mm (line 6) differ by 19.7% "
        "(more than 6% of their mean)"
    ]


def test_a_calf_above_the_thigh_and_a_segment_out_of_proportion_to_stature():
    result = read(HEALTHY.replace("calf_girth: 360", "calf_girth: 580").replace("stature: 1700", "stature: 2400"))
    low, high = STATURE_RATIOS["thigh_length"]
    assert across(result) == [
        "m.yaml:7: calf_girth 580.0 mm (line 7) is not smaller than thigh_girth 560.0 mm (line 8): "
        "a limb's girths shrink toward its end",
        f"m.yaml:6: thigh_length (left) 400.0 mm (line 6) is {400 / 2400:.3f} of the stature 2400.0 mm (line 3); "
        f"ANSUR II shows {low:.3f}-{high:.3f} (approximate)",
        f"m.yaml:6: thigh_length (right) 404.0 mm (line 6) is {404 / 2400:.3f} of the stature 2400.0 mm (line 3); "
        f"ANSUR II shows {low:.3f}-{high:.3f} (approximate)",
    ]


def test_a_suppressed_check_gives_no_warning_and_its_reason_goes_to_the_report():
    body = HEALTHY.replace("{left: 400, right: 404}", "{left: 380, right: 463}")
    body += "suppress:\n  sides:thigh_length: congenital leg length difference, left\n"
    result = read(body)
    assert result.warnings == []
    (record,) = result.suppressions
    assert record["check"] == "sides:thigh_length"
    assert record["reason"] == "congenital leg length difference, left"
    assert record["suppressed"] and "differ by 19.7%" in record["suppressed"][0]


def test_a_suppression_needs_a_known_check_and_a_reason():
    with pytest.raises(MeasurementErrors) as caught:
        read(HEALTHY + "suppress:\n  sides:thigh_lenght: a reason\n  wrist_girth<forearm_girth: ''\n")
    assert caught.value.lines() == [
        "m.yaml:10: suppress: 'sides:thigh_lenght' is not a plausibility check; did you mean sides:thigh_length?",
        "m.yaml:11: suppress: wrist_girth<forearm_girth: give the reason (a limb difference, an amputation ...)",
    ]


def test_check_ids_are_documented():
    from pathlib import Path

    docs = (Path(__file__).parents[1] / "docs" / "individualize.md").read_text(encoding="utf-8")
    for check in (
        "wrist_girth<forearm_girth",
        "ankle_girth<calf_girth",
        "knee_girth<thigh_girth",
        "calf_girth<thigh_girth",
    ):
        assert check in check_ids() and check in docs
    assert "sides:NAME" in docs and "stature:NAME" in docs


def test_a_suppression_goes_into_the_report_of_a_single_run(run_cli, tmp_path):
    from dqtool.individualize.templates import TEMPLATES
    from dqtool.io.files import save

    save(TEMPLATES["arm"](), tmp_path / "arm.glb")
    (tmp_path / "p.yaml").write_text(
        HEADER + "measurements: {forearm_girth: 240, wrist_girth: 250}\n"
        "suppress: {wrist_girth<forearm_girth: lymphoedema of the left hand}\n"
    )
    code, _, err = run_cli(
        "individualize",
        tmp_path / "arm.glb",
        tmp_path / "p.yaml",
        "-o",
        tmp_path / "t.glb",
        "--report",
        tmp_path / "r.json",
    )
    assert code in (0, 1), err
    report = json.loads((tmp_path / "r.json").read_text())
    assert not [w for w in report["warnings"] if "not smaller than" in w] and "not smaller than" not in err
    (record,) = report["suppressed_checks"]
    assert record["check"] == "wrist_girth<forearm_girth" and record["reason"] == "lymphoedema of the left hand"
    assert "wrist_girth (left) 250.0 mm (line 2)" in record["suppressed"][0]
