"""validate and bake over several files at once: one result per file, failures isolated, the worst exit code."""

from __future__ import annotations

import json

from conftest import SHARED_ASSETS

GLTF = SHARED_ASSETS / "gltf"
SMALL = [
    GLTF / "SimpleSkin" / "SimpleSkin.gltf",
    GLTF / "RiggedSimple" / "RiggedSimple.glb",
    GLTF / "RiggedFigure" / "RiggedFigure.glb",
]


def test_validate_many_in_a_process_pool(run_cli, tmp_path):
    broken = tmp_path / "broken.glb"
    broken.write_bytes(b"not a glb")
    paths = [SMALL[0], broken, SMALL[1]]
    code, out, err = run_cli("validate", *paths, "--jobs", "2", "--axis", "+y")
    lines = out.splitlines()
    assert code == 2  # the worst: the unreadable file
    assert [line.split(": ")[0] for line in lines] == [str(SMALL[0]), str(SMALL[1])]
    assert lines[0].endswith("ok (0 errors, 0 warnings, 0 info)")
    assert "problems" in lines[1]  # RiggedSimple, a +z rig, has an error finding against +y
    assert err.count("\n") == 1 and err.startswith(str(broken))


def test_validate_many_as_json_lines(run_cli):
    code, out, _ = run_cli("validate", SMALL[0], SMALL[1], "--format", "json", "--jobs", "1", "--axis", "+y")
    reports = [json.loads(line) for line in out.splitlines()]
    assert [r["source"] for r in reports] == [str(SMALL[0]), str(SMALL[1])]
    assert [r["exit_code"] for r in reports] == [0, 1]
    assert code == 1


def test_validate_many_as_one_sarif_run_and_one_junit_document(run_cli, tmp_path):
    import xml.etree.ElementTree as ET

    from test_pipelines import check_schema

    missing = tmp_path / "missing.glb"
    code, out, err = run_cli("validate", SMALL[0], missing, SMALL[1], "--format", "sarif", "--jobs", "2")
    assert code == 2 and err.count("\n") == 1 and str(missing) in err
    log = json.loads(out)
    check_schema(log)
    (run,) = log["runs"]
    assert [a["location"]["uri"].rsplit("/", 1)[-1] for a in run["artifacts"]] == [SMALL[0].name, SMALL[1].name]
    rules = [r["id"] for r in run["tool"]["driver"]["rules"]]
    assert rules == sorted(rules)
    for result in run["results"]:
        assert rules[result["ruleIndex"]] == result["ruleId"]
        assert result["locations"][0]["physicalLocation"]["artifactLocation"]["index"] in (0, 1)
    code, out, _ = run_cli("validate", SMALL[0], SMALL[1], "--format", "junit", "--axis", "+y")
    suites = ET.fromstring(out)
    assert [s.get("name") for s in suites.findall("testsuite")] == [SMALL[0].name, SMALL[1].name]
    assert int(suites.get("tests")) == sum(int(s.get("tests")) for s in suites.findall("testsuite"))
    assert code == 1


def test_bake_many_into_a_folder(run_cli, tmp_path):
    missing = tmp_path / "missing.glb"
    out_dir = tmp_path / "baked"
    code, out, err = run_cli(
        "bake", SMALL[0], missing, SMALL[2], "--out-dir", out_dir, "--format", "json", "--jobs", "2"
    )
    results = [json.loads(line) for line in out.splitlines()]
    assert code == 2
    assert [r["source"] for r in results] == [str(SMALL[0]), str(missing), str(SMALL[2])]
    assert [r["exit_code"] for r in results] == [0, 2, 0]
    assert "no such file" in results[1]["error"]
    assert (out_dir / "SimpleSkin.gltf").exists() and (out_dir / "RiggedFigure.glb").exists()
    assert results[2]["frames"] and results[2]["vertices"] == 370


def test_bake_many_needs_a_folder_and_never_overwrites_an_input(run_cli, tmp_path):
    code, _, err = run_cli("bake", SMALL[0], SMALL[1], "-o", tmp_path / "x.glb")
    assert code == 2 and "use --out-dir" in err
    copy = tmp_path / "RiggedSimple.glb"
    copy.write_bytes(SMALL[1].read_bytes())
    code, _, err = run_cli("bake", copy, "--out-dir", tmp_path, "--jobs", "1")
    assert code == 2 and "would be overwritten" in err
    assert copy.read_bytes() == SMALL[1].read_bytes()
