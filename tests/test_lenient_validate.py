"""``validate`` reads leniently: what the input gate refuses in every other command becomes a finding (DQ101-DQ105,
or the model rule written for it: DQ004, DQ007, DQ008, DQ011, DQ013), all of a file's problems at once, in every
output format; only a file that is not JSON or GLB at all is an error, and SARIF and JUnit still say so."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from dqtool.errors import InputError, ModelSkipped
from dqtool.io import files
from dqtool.io.gltf import read_gltf
from dqtool.io.options import MAX_PROBLEMS, Diagnostics, ReadOptions
from dqtool.rig.rules.input import RULES as INPUT_RULES
from dqtool.rig.validate import validate_path
from fuzz.corpus import Gltf
from fuzz.lenient import sarif_errors


def build(tmp_path, edit) -> str:
    gltf = Gltf(tmp_path)
    text = edit(gltf)
    return str(gltf.save(text if isinstance(text, str) else None))


def negative_weight(gltf: Gltf) -> None:
    weights = gltf.array(gltf.accessor("WEIGHTS_0"))
    weights[3, 1] = -0.25


def zero_weights(gltf: Gltf) -> None:
    gltf.array(gltf.accessor("WEIGHTS_0"))[:5] = 0.0


def nan_inverse_bind(gltf: Gltf) -> None:
    gltf.array(gltf.accessor("ibm"))[1, 5] = np.nan


def singular_inverse_bind(gltf: Gltf) -> None:
    gltf.array(gltf.accessor("ibm"))[1] = 0.0


def duplicate_joint(gltf: Gltf) -> None:
    joints = gltf.doc["skins"][0]["joints"]
    joints[1] = joints[0]


def joint_out_of_range(gltf: Gltf) -> None:
    gltf.array(gltf.accessor("JOINTS_0"))[0, 0] = 9


# Each problem the reader refuses that a model rule is written for, and that rule.
LEFT_TO_RULES = {
    "negative weight": (negative_weight, "DQ007", "negative weights"),
    "vertices without weight": (zero_weights, "DQ004", "have no weight"),
    "NaN inverse bind": (nan_inverse_bind, "DQ011", "holds NaN or infinity"),
    "singular inverse bind": (singular_inverse_bind, "DQ011", "is singular"),
    "duplicate joint": (duplicate_joint, "DQ013", "listed 2 times"),
    "joint index out of range": (joint_out_of_range, "DQ008", "outside skin 0"),
}


@pytest.mark.parametrize("problem", LEFT_TO_RULES)
def test_what_the_reader_refuses_is_the_finding_of_its_rule(run_cli, tmp_path, problem):
    edit, code, said = LEFT_TO_RULES[problem]
    path = build(tmp_path, edit)
    refused, _, stderr = run_cli("inspect", path)
    assert refused == 2 and len(stderr.strip().splitlines()) == 1, "the other commands still refuse it"
    exit_code, out, stderr = run_cli("validate", "--format", "sarif", path)
    assert (exit_code, stderr) == (1, "")
    assert sarif_errors(out) == []
    results = json.loads(out)["runs"][0]["results"]
    ours = [r for r in results if r["ruleId"] == code]
    assert ours and any(said in r["message"]["text"] for r in ours), results
    assert ours[0]["level"] == "error"
    assert not [r for r in results if r["ruleId"].startswith("DQ1")], "the model rule says it, not an input rule"


def test_every_problem_of_a_file_is_a_finding_at_once(run_cli, tmp_path):
    def three_problems(gltf: Gltf) -> None:
        gltf.doc["nodes"][0]["mesh"] = 7  # DQ102
        gltf.doc["nodes"][1]["rotation"] = "turned"  # DQ101
        gltf.doc["meshes"][0]["primitives"][0]["mode"] = 99  # DQ101

    path = build(tmp_path, three_problems)
    code, out, stderr = run_cli("validate", "--format", "json", path)
    assert (code, stderr) == (1, "")
    report = json.loads(out)
    found = [(f["code"], f.get("pointer") or f["data"]["pointer"]) for f in report["findings"]]
    assert sorted(found) == [("DQ101", "/meshes/0/primitives/0"), ("DQ101", "/nodes/1"), ("DQ102", "/nodes/0")]
    assert "DQ001" in report["not_run_rules"] and report["notes"], "the model rules are said not to have run"


def test_a_finding_says_what_the_strict_refusal_says(tmp_path):
    path = build(tmp_path, lambda g: g.doc["accessors"][g.accessor("POSITION")].update(byteOffset=-4))
    with pytest.raises(InputError) as refusal:
        read_gltf(path)
    report = validate_path(path)
    assert [(f.code, f.message) for f in report.findings] == [("DQ103", refusal.value.message)]


def test_a_broken_mesh_is_left_out_and_the_rest_is_checked(tmp_path):
    def nan_normal(gltf: Gltf) -> None:
        gltf.array(gltf.accessor("NORMAL"))[2, 0] = np.nan
        joints = gltf.doc["skins"][0]["joints"]
        joints[1] = joints[0]

    report = validate_path(build(tmp_path, nan_normal))
    assert {f.code for f in report.findings} >= {"DQ104", "DQ013"}
    (value,) = report.findings_of("DQ104")
    assert "NORMAL" in value.message and value.mesh == 0 and report.not_run == []


def test_the_strict_reader_refuses_the_first_problem_and_the_lenient_one_records_all(tmp_path):
    def two_problems(gltf: Gltf) -> None:
        gltf.doc["nodes"][0]["mesh"] = 7
        gltf.doc["nodes"][2]["mesh"] = 8

    path = build(tmp_path, two_problems)
    with pytest.raises(InputError, match="mesh 7 does not exist"):
        files.load(path)
    diagnostics = Diagnostics()
    with pytest.raises(ModelSkipped):
        read_gltf(path, ReadOptions(lenient=True), diagnostics)
    assert [(p.kind, p.pointer) for p in diagnostics.problems] == [
        ("references", "/nodes/0"),
        ("references", "/nodes/2"),
    ]


def test_problems_past_the_cap_are_counted_not_listed(tmp_path):
    def many_bad_nodes(gltf: Gltf) -> None:
        gltf.doc["nodes"] += [{"name": 5} for _ in range(MAX_PROBLEMS + 20)]

    report = validate_path(build(tmp_path, many_bad_nodes))
    assert len(report.findings_of("DQ101")) == MAX_PROBLEMS
    assert any("20 more problems" in note for note in report.notes)


@pytest.mark.parametrize("output_format", ["sarif", "junit", "text", "json"])
def test_a_file_that_is_not_json_is_still_exit_2_and_sarif_and_junit_say_why(run_cli, tmp_path, output_format):
    path = tmp_path / "broken.gltf"
    path.write_text('{"asset": {"version": "2.0"}, "nodes": [')
    code, out, stderr = run_cli("validate", "--format", output_format, path)
    lines = stderr.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith(f"dqtool: {path}: invalid JSON")
    message = lines[0].removeprefix(f"dqtool: {path}: ")
    if output_format == "sarif":
        assert sarif_errors(out) == []
        (invocation,) = json.loads(out)["runs"][0]["invocations"]
        assert invocation["executionSuccessful"] is False
        assert invocation["toolExecutionNotifications"][0]["message"]["text"] == message
    elif output_format == "junit":
        error = ET.fromstring(out.split("\n", 1)[1]).find(".//testcase/error")
        assert error is not None and error.get("message") == message
    else:
        assert out == ""


def test_junit_lists_the_rules_that_did_not_run_as_skipped(run_cli, tmp_path):
    path = build(tmp_path, lambda g: g.doc["nodes"][0].update(mesh=7))
    code, out, _ = run_cli("validate", "--format", "junit", path)
    root = ET.fromstring(out.split("\n", 1)[1])
    cases = {c.get("name").split()[0]: c for c in root.iter("testcase")}
    assert code == 1 and cases["DQ102"].find("failure") is not None
    assert cases["DQ001"].find("skipped").get("message").startswith("not run")


def test_sarif_schema_check_catches_an_invalid_log():
    assert sarif_errors(json.dumps({"version": "2.1.0", "runs": [{"results": []}]}))  # no tool
    assert sarif_errors("not json")


def test_input_rules_need_no_model_and_cover_every_kind():
    from dqtool.io.options import KINDS

    assert [rule.code for rule in INPUT_RULES] == ["DQ101", "DQ102", "DQ103", "DQ104", "DQ105"]
    assert all(not rule.needs_model and rule.severity == "error" for rule in INPUT_RULES)
    assert len(KINDS) == len(INPUT_RULES)


def test_several_files_are_validated_leniently_in_the_workers(run_cli, tmp_path):
    first = build(tmp_path / "a", duplicate_joint)
    second = build(tmp_path / "b", lambda g: g.doc["nodes"][0].update(mesh=7))
    code, out, stderr = run_cli("validate", "--format", "json", "--jobs", "2", first, second)
    reports = {json.loads(line)["source"]: json.loads(line) for line in out.splitlines()}  # in finishing order
    assert code == 1 and stderr == ""
    codes = {source: {f["code"] for f in report["findings"]} for source, report in reports.items()}
    assert codes[str(first)] >= {"DQ013"} and codes[str(second)] >= {"DQ102"}


@pytest.mark.parametrize(("name", "code"), [("usd-zero-weights-to-gltf", "DQ004"), ("usd-sublayer-climbing", "DQ102")])
def test_a_usd_file_s_problem_is_a_finding(run_cli, tmp_path, name, code):
    from fuzz.corpus import CASES

    (case,) = [c for c in CASES if c.name == name]
    path = case.build(tmp_path)
    assert run_cli("inspect", path)[0] == 2, "the other commands refuse it"
    exit_code, out, stderr = run_cli("validate", "--format", "sarif", path)
    assert (exit_code, stderr) == (1, "") and sarif_errors(out) == []
    assert code in {r["ruleId"] for r in json.loads(out)["runs"][0]["results"]}


def test_a_file_that_is_no_usd_layer_is_exit_2(run_cli, tmp_path):
    path = tmp_path / "broken.usda"
    path.write_text("#usda 1.0\ndef Xform (\n")
    code, out, stderr = run_cli("validate", "--format", "sarif", path)
    assert code == 2 and len(stderr.strip().splitlines()) == 1 and "cannot open as USD" in stderr
    assert sarif_errors(out) == [] and json.loads(out)["runs"][0]["invocations"][0]["executionSuccessful"] is False
