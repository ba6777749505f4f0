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
    lines = dict(line.split(": ", 1) for line in out.splitlines())  # in the order they finished
    assert code == 2  # the worst: the unreadable file
    assert sorted(lines) == sorted([str(SMALL[0]), str(SMALL[1])])
    assert lines[str(SMALL[0])] == "ok (0 errors, 0 warnings, 0 info)"
    assert "problems" in lines[str(SMALL[1])]  # RiggedSimple, a +z rig, has an error finding against +y
    assert err.count("\n") == 1 and err.startswith(str(broken))


def test_validate_many_as_json_lines(run_cli):
    code, out, _ = run_cli("validate", SMALL[0], SMALL[1], "--format", "json", "--jobs", "1", "--axis", "+y")
    reports = sorted((json.loads(line) for line in out.splitlines()), key=lambda r: r["source"] != str(SMALL[0]))
    assert [r["source"] for r in reports] == [str(SMALL[0]), str(SMALL[1])]
    assert [r["exit_code"] for r in reports] == [0, 1]
    assert code == 1


def test_validate_many_refuses_single_file_formats(run_cli):
    code, _, err = run_cli("validate", SMALL[0], SMALL[1], "--format", "sarif")
    assert code == 2 and "--format sarif takes one ASSET" in err


def test_bake_many_into_a_folder(run_cli, tmp_path):
    missing = GLTF / "missing.glb"
    out_dir = tmp_path / "baked"
    code, out, err = run_cli(
        "bake", SMALL[0], missing, SMALL[2], "--out-dir", out_dir, "--format", "json", "--jobs", "2"
    )
    order = [str(SMALL[0]), str(missing), str(SMALL[2])]
    results = sorted((json.loads(line) for line in out.splitlines()), key=lambda r: order.index(r["source"]))
    assert code == 2
    assert [r["source"] for r in results] == order
    assert [r["exit_code"] for r in results] == [0, 2, 0]
    assert "no such file" in results[1]["error"]
    # each at its path under the folder the inputs share
    assert (out_dir / "SimpleSkin" / "SimpleSkin.gltf").exists()
    assert (out_dir / "RiggedFigure" / "RiggedFigure.glb").exists()
    assert results[2]["frames"] and results[2]["vertices"] == 370


def test_bake_many_needs_a_folder_and_never_overwrites_an_input(run_cli, tmp_path):
    code, _, err = run_cli("bake", SMALL[0], SMALL[1], "-o", tmp_path / "x.glb")
    assert code == 2 and "use --out-dir" in err
    copy = tmp_path / "RiggedSimple.glb"
    copy.write_bytes(SMALL[1].read_bytes())
    code, _, err = run_cli("bake", copy, "--out-dir", tmp_path, "--jobs", "1")
    assert code == 2 and "would be overwritten" in err
    assert copy.read_bytes() == SMALL[1].read_bytes()
