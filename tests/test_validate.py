"""``dqtool validate``: every rule fires on its broken variant and stays quiet on clean rigs; verdicts on the shared
assets; the four output formats; exit codes; select/ignore; a plugin's rule."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from broken_rigs import (
    BREAKERS,
    RULE_OPTIONS,
    joint_outside_hierarchy,
    non_uniform_scale_key,
    shuffled_joints,
    unaligned_axis,
    unnormalised_weights,
)
from conftest import GLTF_ASSETS, USD_ASSETS, asset_id, registered_plugin

import dqtool
from dqtool import plugins
from dqtool.errors import UsageError
from dqtool.rig.align import align
from dqtool.rig.report_formats import to_json, to_junit, to_sarif
from dqtool.rig.rules import Finding, Rule, Severity, all_rules
from dqtool.rig.rules.bones import weight_change
from dqtool.rig.validate import validate as validate_with_registry
from fixtures.rigs import bent_cylinder, simple_arm
from fuzz.lenient import sarif_errors

CODES = [rule.code for rule in all_rules()]
MODEL_CODES = [rule.code for rule in all_rules() if rule.needs_model]  # the input rules: tests/test_lenient_validate.py
BUILTIN = {rule.code: rule for rule in all_rules()}


def validate(asset, **options):
    """The built-in rules only, whatever plugins are installed (the plugin test calls the registry itself)."""
    return validate_with_registry(asset, rules=BUILTIN, **options)


@cache
def shared(stem: str):
    from dqtool.io.files import load

    return load(next(p for p in GLTF_ASSETS if p.stem == stem))


@cache
def clean(name: str):
    return {"cylinder": bent_cylinder, "arm": simple_arm}[name]()


def codes(report) -> set[str]:
    return {f.code for f in report.findings}


# --- every rule: quiet on clean rigs, fires on its broken variant ---------------------------------------------------


@pytest.mark.parametrize("name", ["cylinder", "arm"])
def test_clean_rigs_have_no_findings(name):
    report = validate(clean(name))
    assert report.findings == []
    assert report.exit_code == 0


@pytest.mark.parametrize("code", MODEL_CODES)
def test_each_rule_fires_on_its_broken_cylinder(code):
    broken = BREAKERS[code](clean("cylinder"))
    report = validate(broken, select=code, **RULE_OPTIONS.get(code, {}))
    assert codes(report) == {code}
    finding = report.findings[0]
    assert finding.message and finding.fix and finding.severity in Severity
    assert finding.location(), "a finding names where the problem is"


# The five broken variants of the shared assets the issue names, and the rule each must trigger.
SHARED_BREAKS = {
    "shuffled": (shuffled_joints, "DQ002"),
    "unaligned": (unaligned_axis, "DQ003"),
    "unnormalised": (unnormalised_weights, "DQ004"),
    "scale_key": (non_uniform_scale_key, "DQ006"),
    "outside_hierarchy": (joint_outside_hierarchy, "DQ012"),
}


@pytest.mark.parametrize("stem", [p.stem for p in GLTF_ASSETS])
@pytest.mark.parametrize("variant", list(SHARED_BREAKS))
def test_broken_shared_assets_trigger_their_rule(stem, variant):
    breaker, code = SHARED_BREAKS[variant]
    base = shared(stem)
    axis = validate(base, axis="auto", select="DQ003").axis  # the axis the rig has, so DQ003 sees the turn
    if code == "DQ003":  # CesiumMan and RiggedFigure are not aligned to begin with
        base = align(base, axis)
    before = validate(base, axis=axis, select=code).findings
    after = validate(breaker(base), axis=axis, select=code).findings
    assert not before, f"{stem} is clean for {code}"
    assert after and all(f.code == code for f in after)
    if Severity.ERROR in {f.severity for f in after}:
        assert validate(breaker(base), axis=axis, select=code).exit_code == 1


def test_shuffling_a_depth_sorted_rig_breaks_depth_order_and_says_which_rule():
    report = validate(shuffled_joints(clean("cylinder")))
    assert {"DQ001", "DQ002"} <= codes(report)
    parents_first_only = validate(shared("CesiumMan"), select="DQ001,DQ002")
    (depth,) = parents_first_only.findings
    assert depth.code == "DQ001" and "parents-first, not depth-sorted" in depth.message
    assert validate(shared("CesiumMan"), order="parents-first", select="DQ001,DQ002").findings == []


# --- verdicts on the shared assets ----------------------------------------------------------------------------------

# With --axis auto: the axis found (None: no consistent axis) and the codes reported, by severity.
VERDICTS = {
    "CesiumMan": (None, {"error": {"DQ001", "DQ003"}, "warning": {"DQ010"}, "info": {"DQ009"}}),
    "character-female-a": ("+y", {"info": {"DQ014"}}),
    "RecursiveSkeletons": ("+y", {"info": {"DQ014"}}),
    "RiggedFigure": ("+y", {"error": {"DQ001", "DQ003"}, "warning": {"DQ010"}, "info": {"DQ009"}}),
    "RiggedSimple": ("+z", {}),
    "SimpleSkin": ("+y", {}),
}


@pytest.mark.parametrize("path", GLTF_ASSETS, ids=asset_id)
def test_verdict_on_shared_asset(path):
    report = validate(shared(path.stem), axis="auto")
    axis, expected = VERDICTS[path.stem]
    found = {str(s): {f.code for f in report.findings if f.severity == s} for s in Severity}
    assert {k: v for k, v in found.items() if v} == expected
    if axis is None:
        assert max(report.axis_fit.values()) < 0.5, "CesiumMan's joint frames follow no common axis"
    else:
        assert report.axis == axis and report.axis_fit[axis] > 0.5
    assert report.exit_code == (1 if "error" in expected else 0)


# The UsdSkel test files of OpenUSD: (axis found, codes).  None: unreadable on purpose (exit 2).  DQ017: the
# linear samples' skel:skinningMethod (classicLinear) disagrees with the default --method dqs-bc.
USD_VERDICTS = {
    "testUsdImagingGLSkelSkinning__test_dqs": ("+x", set()),
    "testUsdImagingGLSkelSkinning__test_lbs": ("+x", {"DQ017"}),
    "testUsdImagingGLUsdSkel__arm": ("+z", {"DQ014", "DQ017"}),
    "testUsdImagingGLUsdSkel__twoBends": ("+x", {"DQ005", "DQ009", "DQ017"}),
    "doxygen__skinnedArm": ("+z", {"DQ014", "DQ017"}),
    "baseline__dqs.baked": ("+y", set()),
    "baseline__lbs.baked": ("+y", set()),
    "testUsdSkelBakeSkinning__blendshapesWithNormals": ("+y", set()),
    "testUsdSkelBakeSkinning__dqs": ("+x", {"DQ005"}),
    "testUsdSkelBakeSkinning__lbs": ("+x", {"DQ005", "DQ017"}),
    "testUsdSkelCache__populate": ("+y", set()),
    "testUsdSkelRoot__root": ("+x", {"DQ017"}),
    "testUsdSkelSkinningQuery__jointInfluences": None,
}


@pytest.mark.parametrize("path", USD_ASSETS, ids=asset_id)
def test_verdict_on_shared_usd_asset(path, run_cli):
    (expected,) = [v for key, v in USD_VERDICTS.items() if path.stem.endswith(key)]
    code, out, err = run_cli("validate", path, "--axis", "auto", "--format", "json", "--select", "DQ")
    report = json.loads(out)
    if expected is None:  # what the reader refuses is validate's finding
        assert code == 1 and err == "", err
        assert [f["code"] for f in report["findings"] if "jointIndices interpolation" in f["message"]] == ["DQ101"]
        return
    assert (report["axis"], {f["code"] for f in report["findings"]}) == expected
    assert code == 0, "no USD sample has an error-level finding"


@pytest.mark.parametrize("method, flagged", [("dqs-bc", "test_lbs"), ("dqs", "test_lbs"), ("lbs", "test_dqs")])
def test_usd_skinning_method_agrees_with_the_method_the_asset_is_for(method, flagged, run_cli):
    for path in [p for p in USD_ASSETS if "testUsdImagingGLSkelSkinning" in p.stem]:
        code, out, _ = run_cli(
            "validate", path, "--isolated", "--format", "json", "--select", "DQ017", "--method", method
        )
        findings = json.loads(out)["findings"]
        assert bool(findings) == path.stem.endswith(flagged), (path.stem, method)
        for finding in findings:
            assert finding["data"]["expected"] == ("classicLinear" if method == "lbs" else "dualQuaternion")


def test_rigged_simple_is_z_aligned_not_y():
    report = validate(shared("RiggedSimple"), axis="+y", select="DQ003")
    assert [f.joint for f in report.findings] == [0]
    assert report.findings[0].data["angle_deg"] == pytest.approx(90.0, abs=1.0)


def test_auto_axis_finds_the_rigs_axis():
    for axis in ("+x", "-z"):
        report = validate(bent_cylinder(axis=axis), axis="auto")
        assert report.axis == axis and report.findings == []
        assert report.axis_fit[axis] == 1.0


def test_tolerance_decides_the_limb_axis_verdict():
    turned = unaligned_axis(clean("arm"), degrees=20.0, about=(0.0, 0.0, 1.0))
    assert codes(validate(turned, select="DQ003", tolerance_deg=10)) == {"DQ003"}
    assert codes(validate(turned, select="DQ003", tolerance_deg=25)) == set()


def test_weight_change_counts_joints_not_slots():
    joints = np.array([[0, 1], [1, 0], [2, 3]])
    weights = np.array([[0.7, 0.3], [0.3, 0.7], [1.0, 0.0]])
    change = weight_change(joints, weights, np.array([[0, 1], [0, 2]]))
    np.testing.assert_allclose(change, [0.0, 1.0])


# --- options --------------------------------------------------------------------------------------------------------


def test_select_and_ignore_take_codes_and_prefixes():
    report = validate(shared("CesiumMan"), select="DQ00", ignore=["DQ003", "DQ009"])
    assert [r.code for r in report.rules] == ["DQ001", "DQ002", "DQ004", "DQ005", "DQ006", "DQ007", "DQ008"]
    assert codes(report) == {"DQ001"}
    with pytest.raises(UsageError, match="no rule matches"):
        validate(shared("CesiumMan"), select="DQ9")


def test_bad_options_are_usage_errors():
    with pytest.raises(UsageError, match="unknown axis"):
        validate(clean("arm"), axis="+w")
    assert validate(clean("arm"), axis="Y").axis == "+y"  # axis names as every command parses them
    with pytest.raises(UsageError):
        validate(clean("arm"), order="breadth")
    with pytest.raises(UsageError):
        validate(clean("arm"), tolerance_deg=-1)


# --- output formats and exit codes through the CLI -------------------------------------------------------------------


def asset_path(stem: str) -> Path:
    return next(p for p in GLTF_ASSETS if p.stem == stem)


def test_json_output(run_cli):
    path = asset_path("RiggedFigure")
    code, out, _ = run_cli("validate", path, "--axis", "auto", "--format", "json", "--select", "DQ")
    assert code == 1
    report = json.loads(out)
    assert report["axis"] == "+y" and report["axis_detected"] is True
    assert report["summary"]["error"] == sum(f["severity"] == "error" for f in report["findings"]) > 0
    for finding in report["findings"]:
        assert {"code", "severity", "message", "fix"} <= set(finding)
        assert finding["severity"] in ("error", "warning", "info")
    axis = [f for f in report["findings"] if f["code"] == "DQ003"]
    assert {f["name"] for f in axis} == {"torso_joint_1", "torso_joint_3", "leg_joint_L_3", "leg_joint_R_3"}
    assert all(f["pointer"] == f"/skins/0/joints/{f['joint']}" for f in axis)


def test_sarif_output(run_cli):
    code, out, _ = run_cli("validate", asset_path("CesiumMan"), "--format", "sarif", "--select", "DQ")
    assert code == 1
    assert sarif_errors(out) == []
    log = json.loads(out)
    assert log["version"] == "2.1.0" and log["$schema"].endswith("sarif-2.1.0.json")
    (run,) = log["runs"]
    rules = run["tool"]["driver"]["rules"]
    assert [r["id"] for r in rules] == CODES
    assert {r["defaultConfiguration"]["level"] for r in rules} == {"error", "warning", "note"}
    for result in run["results"]:
        assert rules[result["ruleIndex"]]["id"] == result["ruleId"]
        assert result["level"] in ("error", "warning", "note") and result["message"]["text"]
        assert result["locations"][0]["physicalLocation"]["artifactLocation"]["uri"].endswith("CesiumMan.glb")
    assert {"error", "warning", "note"} == {r["level"] for r in run["results"]}


def test_junit_output(run_cli):
    path = asset_path("CesiumMan")
    code, out, _ = run_cli("validate", path, "--format", "junit", "--select", "DQ", "--ignore", "DQ014")
    assert code == 1
    suites = ET.fromstring(out)
    (suite,) = suites.findall("testsuite")
    cases = {case.get("name").split()[0]: case for case in suite.findall("testcase")}
    assert set(CODES) <= set(cases)
    skipped = {c for c, case in cases.items() if case.find("skipped") is not None}
    assert skipped == set(cases) - set(CODES) | {"DQ014"}, "plugin rules left out by --select are skipped too"
    assert {c for c, case in cases.items() if case.find("failure") is not None} == {"DQ001", "DQ003"}
    assert cases["DQ010"].find("system-out") is not None
    assert suite.get("failures") == "2" and suite.get("skipped") == str(len(skipped))
    assert suite.get("tests") == str(len(cases))


def test_text_output_and_exit_codes(run_cli, tmp_path):
    code, out, _ = run_cli("validate", asset_path("SimpleSkin"), "--select", "DQ")
    assert code == 0 and "OK 0 errors" in out
    code, out, _ = run_cli("validate", asset_path("RiggedSimple"), "--axis", "+y")
    assert code == 1 and "DQ003 error" in out and "dqtool align" in out
    assert run_cli("validate", asset_path("RiggedSimple"), "--axis", "+z")[0] == 0
    garbage = tmp_path / "broken.glb"
    garbage.write_bytes(b"not a glb file at all")
    code, _, err = run_cli("validate", garbage)
    assert code == 2 and err.count("\n") == 1 and "broken.glb" in err
    assert run_cli("validate", tmp_path / "missing.gltf")[0] == 2
    assert run_cli("validate", asset_path("SimpleSkin"), "--select", "XY")[0] == 2


def test_formats_render_a_report_with_every_severity():
    report = validate(BREAKERS["DQ004"](BREAKERS["DQ014"](clean("cylinder"))))
    assert {f.severity for f in report.findings} == {Severity.WARNING, Severity.INFO}
    assert to_json(report)["exit_code"] == 0
    assert len(to_sarif(report)["runs"][0]["results"]) == len(report.findings)
    assert "<failure" not in to_junit(report)


# --- a plugin's rule ------------------------------------------------------------------------------------------------


def _long_bones(context):
    """Test rule: every bone longer than 3 units (the cylinder's bones are 4 long)."""
    for s in range(len(context.asset.skins)):
        limbs = context.limbs(s)
        lengths = np.linalg.norm(limbs.origins[limbs.edge_child] - limbs.origins[limbs.edge_parent], axis=1)
        for parent, length in zip(limbs.edge_parent, lengths):
            if length > 3.0:
                yield Finding(
                    f"{context.joint_label(s, int(parent))}: bone {length:.1f} long", skin=s, joint=int(parent)
                )


class _RulePlugin:
    __name__ = "dqtool-test-rule-plugin"

    @dqtool.hookimpl
    def register_rules(self, register):
        register(Rule("XT001", "long-bone", Severity.ERROR, "a bone is longer than 3 units", "shorten it", _long_bones))


@pytest.fixture
def rule_plugin():
    with registered_plugin(_RulePlugin(), "dqtool-test-rule-plugin") as plugin:
        yield plugin


def test_a_plugin_rule_fires(rule_plugin, run_cli, tmp_path):
    assert "XT001" in plugins.rules()
    report = validate_with_registry(clean("cylinder"), select="DQ,XT")
    assert [(f.code, f.joint, f.severity, f.fix) for f in report.findings] == [
        ("XT001", 0, Severity.ERROR, "shorten it"),
        ("XT001", 1, Severity.ERROR, "shorten it"),
    ]
    assert validate_with_registry(clean("cylinder"), select="DQ,XT", ignore="XT").findings == []
    code, out, _ = run_cli("validate", asset_path("SimpleSkin"), "--select", "XT001", "--format", "json")
    assert code == 0 and json.loads(out)["rules"][0]["code"] == "XT001"


def test_the_plugin_rule_is_gone_after_unregistering():
    assert "XT001" not in plugins.rules()


def test_the_default_axis_is_detected_as_pose_and_bake_detect_it(run_cli):
    """RiggedSimple's bones run along +z: pose and bake use +z without a flag, so validate says OK without one."""
    code, out, _ = run_cli("validate", asset_path("RiggedSimple"), "--select", "DQ003")
    assert code == 0 and "limb axis +z (detected" in out, out


def test_singular_means_a_flat_linear_part_whatever_the_scale_or_the_translation():
    import copy

    from dqtool.mathx.matrices import singular_transforms

    def transform(scale, translation=(0.0, 0.0, 0.0)):
        m = np.diag([*scale, 1.0])
        m[:3, 3] = translation
        return m

    cases = {
        "millimetres": (transform([1e-3] * 3), False),
        "far from the origin": (transform([1.0] * 3, [1e7, 0.0, 0.0]), False),  # its condition number is 1e14
        "flat": (transform([1.0, 1.0, 0.0]), True),
        "nearly flat": (transform([1.0, 1.0, 1e-13]), True),
        "zero": (np.zeros((4, 4)), True),
        "NaN": (np.full((4, 4), np.nan), True),
    }
    got = singular_transforms(np.stack([m for m, _ in cases.values()]))
    assert dict(zip(cases, got.tolist())) == {name: expected for name, (_, expected) in cases.items()}

    asset = copy.deepcopy(clean("arm"))  # DQ011 reports what the readers refuse, and nothing else as singular
    asset.skins[0].inverse_bind = np.asarray(asset.skins[0].inverse_bind, np.float64).copy()
    asset.skins[0].inverse_bind[1, :3, 3] += 1e7
    asset.skins[0].inverse_bind[2, :3, :3] = np.diag([1.0, 1.0, 0.0])
    singular = [f.joint for f in validate(asset, select="DQ011").findings if "singular" in f.message]
    assert singular == [2]


def test_joint_scale_names_the_scaled_joint_not_its_descendants_and_passes_a_scaled_armature():
    from broken_rigs import scaled_joint

    from fixtures.mixamo import mixamo_character

    character = mixamo_character()  # its armature node is scaled 0.01, the joints are not
    assert validate(character, select="DQ015").findings == []
    broken = scaled_joint(character)
    findings = validate(broken, select="DQ015").findings
    joints = np.asarray(broken.skins[0].joints)
    assert [f.node for f in findings] == [int(joints[len(joints) // 2])]
    assert findings[0].data["pose"] == "rest" and max(findings[0].data["scale"]) == pytest.approx(1.2)


@pytest.mark.parametrize("target, fires", [("three", True), ("unity", True), ("babylon", False), ("godot", False)])
def test_target_influences_use_each_runtimes_limit(target, fires):
    from broken_rigs import many_influences

    from dqtool.rig.rules.targets import RUNTIMES

    broken = many_influences(clean("cylinder"))  # up to 6 weighted influences
    findings = validate(broken, select="DQ016", target=target).findings
    assert bool(findings) == fires
    for finding in findings:
        assert finding.data["limit"] == RUNTIMES[target].influences and RUNTIMES[target].link in finding.message
        assert finding.fix.endswith(f"--max-influences {RUNTIMES[target].influences}")
    assert validate(broken, select="DQ016").findings == [], "without a target DQ016 does not run"
