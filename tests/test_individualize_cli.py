"""``dqtool individualize``, ``measure`` and ``profiles`` as a user runs them: outputs, report, errors, privacy."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_individualize import BOX_ARM_PROFILE

from dqtool.individualize import fit
from dqtool.io.files import load, save
from fixtures.rigs import simple_arm

MEASUREMENTS = """\
schema: dqtool-measurements/1
subject: P-0042
units: cm
profile: boxarm.yaml
measurements:
  upper_arm_length: 150
  forearm_length: 180
  upper_arm_girth: 130
  wrist_girth: {value: 1600, units: mm}
"""
ALLOW = ("--allow-outside-reference", "a 6 m test arm")


@pytest.fixture
def arm_files(tmp_path):
    save(simple_arm(), tmp_path / "arm.glb")
    (tmp_path / "boxarm.yaml").write_text(BOX_ARM_PROFILE)
    (tmp_path / "patient.yaml").write_text(MEASUREMENTS)
    return tmp_path


def test_individualize_writes_a_twin_and_a_report(run_cli, arm_files):
    code, out, err = run_cli(
        "individualize",
        arm_files / "arm.glb",
        arm_files / "patient.yaml",
        "-o",
        arm_files / "twin.glb",
        "--report",
        arm_files / "report.json",
        *ALLOW,
    )
    assert code == 0, err
    report = json.loads((arm_files / "report.json").read_text())
    assert {"tool", "version", "template", "measurements_file", "profile", "units", "measurements", "warnings"} <= set(
        report
    )
    assert report["units"] == "mm" and report["subject"] == "P-0042"
    assert report["allow_outside_reference"] == "a 6 m test arm"
    rows = {r["name"]: r for r in report["measurements"]}
    assert rows["upper_arm_length"]["target"] == 1500.0 and rows["upper_arm_length"]["template"] == 2000.0
    assert all(r["within_tolerance"] for r in rows.values())
    assert rows["wrist_girth"]["achieved"] == pytest.approx(1600.0, rel=1e-3)
    assert "wrist_girth" in out
    code, out, _ = run_cli(
        "measure", arm_files / "twin.glb", "--profile", arm_files / "boxarm.yaml", "--format", "json"
    )
    measured = {m["name"]: m["value"] for m in json.loads(out)["measurements"]}
    assert measured["forearm_length"] == pytest.approx(1800.0) and measured["upper_arm_girth"] == pytest.approx(
        1300, 1e-3
    )


def test_the_twin_holds_no_subject_no_file_name_unless_asked(run_cli, arm_files):
    for suffix in (".glb", ".usda"):
        twin = arm_files / f"twin{suffix}"
        run_cli("individualize", arm_files / "arm.glb", arm_files / "patient.yaml", "-o", twin, *ALLOW)
        data = twin.read_bytes()
        assert b"P-0042" not in data and b"patient" not in data and b"boxarm" not in data, suffix
        embedded = arm_files / f"embedded{suffix}"
        run_cli(
            "individualize",
            arm_files / "arm.glb",
            arm_files / "patient.yaml",
            "-o",
            embedded,
            *ALLOW,
            "--embed-measurements",
        )
        assert b"P-0042" in embedded.read_bytes(), suffix


def test_identical_inputs_give_identical_outputs(run_cli, arm_files):
    for name in ("a", "b"):
        run_cli(
            "individualize",
            arm_files / "arm.glb",
            arm_files / "patient.yaml",
            "-o",
            arm_files / f"{name}.glb",
            "--report",
            arm_files / f"{name}.json",
            *ALLOW,
        )
    assert (arm_files / "a.glb").read_bytes() == (arm_files / "b.glb").read_bytes()
    report_a = json.loads((arm_files / "a.json").read_text())
    report_b = json.loads((arm_files / "b.json").read_text())
    report_a["output"].pop("path"), report_b["output"].pop("path")
    assert report_a == report_b


def test_bad_measurements_get_every_problem_one_line_each_and_no_output(run_cli, arm_files):
    (arm_files / "bad.yaml").write_text(
        MEASUREMENTS.replace("upper_arm_length", "uper_arm_length")
        .replace("forearm_length: 180", "forearm_length: -3")
        .replace("units: cm", "units: furlong")
    )
    code, out, err = run_cli(
        "individualize",
        arm_files / "arm.glb",
        arm_files / "bad.yaml",
        "-o",
        arm_files / "twin.glb",
        "--report",
        arm_files / "r.json",
        *ALLOW,
    )
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) >= 3 and all(line.startswith("dqtool: ") for line in lines)
    assert any("did you mean upper_arm_length" in line for line in lines)
    assert any("furlong" in line for line in lines) and any("forearm_length" in line for line in lines)
    assert "Traceback" not in err and not (arm_files / "twin.glb").exists() and not (arm_files / "r.json").exists()


def test_a_profile_joint_the_template_lacks_is_named_with_close_matches(run_cli, arm_files):
    (arm_files / "boxarm.yaml").write_text(BOX_ARM_PROFILE.replace("to: hand_end", "to: hand_ends"))
    (arm_files / "p.yaml").write_text(MEASUREMENTS + "  hand_length: 20\n  uper_arm_girth: 30\n")
    code, _, err = run_cli(
        "individualize", arm_files / "arm.glb", arm_files / "p.yaml", "-o", arm_files / "twin.glb", *ALLOW
    )
    assert code == 2 and "no joint 'hand_ends'" in err and "hand_end" in err.split("close matches:")[1]
    assert "did you mean upper_arm_girth" in err  # the file's own problems in the same run


def test_a_measurement_outside_tolerance_exits_1_and_says_which(run_cli, arm_files, monkeypatch):
    monkeypatch.setattr(fit, "MAX_ROUNDS", 1)
    (arm_files / "p.yaml").write_text(MEASUREMENTS.replace("1600", "1000"))
    code, _, err = run_cli(
        "individualize", arm_files / "arm.glb", arm_files / "p.yaml", "-o", arm_files / "twin.glb", *ALLOW
    )
    assert code == 1 and "outside tolerance: wrist_girth" in err and (arm_files / "twin.glb").exists()


def test_usd_template_in_usd_twin_out(run_cli, arm_files):
    save(simple_arm(), arm_files / "arm.usda")
    code, _, err = run_cli(
        "individualize",
        arm_files / "arm.usda",
        arm_files / "patient.yaml",
        "-o",
        arm_files / "twin.usda",
        "--format",
        "json",
        *ALLOW,
    )
    assert code == 0, err
    twin = load(arm_files / "twin.usda")
    joints = twin.skins[0].joints
    world = np.linalg.inv(twin.skins[0].inverse_bind)[:, :3, 3]
    assert np.linalg.norm(world[1] - world[0]) * 1000 == pytest.approx(1500.0, rel=1e-5)
    assert len(joints) == 4


def test_measure_writes_a_file_individualize_reads_back(run_cli, arm_files):
    code, _, err = run_cli(
        "measure",
        arm_files / "arm.glb",
        "--profile",
        arm_files / "boxarm.yaml",
        "-o",
        arm_files / "own.yaml",
        "--units",
        "cm",
    )
    assert code == 0, err
    text = (arm_files / "own.yaml").read_text()
    assert "schema: dqtool-measurements/1" in text and "upper_arm_length: 200" in text
    code, out, err = run_cli(
        "individualize",
        arm_files / "arm.glb",
        arm_files / "own.yaml",
        "-o",
        arm_files / "same.glb",
        "--format",
        "json",
        *ALLOW,
    )
    assert code == 0, err
    assert all(abs(r["residual"]) < 0.01 for r in json.loads(out)["measurements"])


def test_profiles_lists_and_shows(run_cli):
    code, out, _ = run_cli("profiles", "--format", "json")
    names = [p["name"] for p in json.loads(out)]
    assert code == 0 and {"human", "arm", "leg", "mixamo"} <= set(names)
    code, out, _ = run_cli("profiles", "show", "mixamo")
    assert code == 0 and "schema: dqtool-profile/1" in out and "LeftForeArm" in out
    code, _, err = run_cli("profiles", "show", "mixamoo")
    assert code == 2 and "did you mean mixamo" in err
