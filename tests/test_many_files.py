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


def studio(tmp_path, names=("fox", "robot")) -> list:
    """``characters/NAME/model.glb`` for each name (copies of small rigs), as a studio keeps its assets."""
    paths = []
    for name, source in zip(names, [SMALL[1], SMALL[2], SMALL[1]]):
        path = tmp_path / "characters" / name / "model.glb"
        path.parent.mkdir(parents=True)
        path.write_bytes(source.read_bytes())
        paths.append(path)
    return paths


def test_same_named_inputs_keep_their_folders_and_nothing_is_overwritten(run_cli, tmp_path):
    fox, robot = studio(tmp_path)
    out = tmp_path / "out"
    code, stdout, err = run_cli("bake", fox, robot, "--out-dir", out, "--jobs", "2", "--format", "json")
    assert code == 0, err
    written = sorted(r["output"][0] for r in map(json.loads, stdout.splitlines()))
    assert written == [str(out / "fox" / "model.glb"), str(out / "robot" / "model.glb")]
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == [
        "fox/model.glb",
        "robot/model.glb",
    ]
    for source in (fox, robot):  # each output is its own input's bake, as a bake of that file alone writes it
        alone = tmp_path / f"{source.parent.name}-alone.glb"
        assert run_cli("bake", source, "-o", alone)[0] == 0
        assert (out / source.parent.name / "model.glb").read_bytes() == alone.read_bytes()
    assert (out / "fox" / "model.glb").read_bytes() != (out / "robot" / "model.glb").read_bytes()


def test_two_inputs_mapping_to_one_output_are_refused_before_any_work(run_cli, tmp_path):
    (fox,) = studio(tmp_path, ("fox",))
    out = tmp_path / "out"
    code, stdout, err = run_cli(
        "bake", fox, tmp_path / "characters" / ".." / "characters" / "fox" / "model.glb", "--out-dir", out
    )
    assert code == 2 and stdout == ""
    assert err.count("\n") == 1 and "would both be written to" in err and err.count("model.glb") == 3
    assert not out.exists()  # refused before any output, the folder too


def test_a_folder_stands_for_every_asset_under_it(run_cli, tmp_path):
    fox, robot = studio(tmp_path)
    (fox.parent / "notes.txt").write_text("not an asset")
    (robot.parent / "model.usda").write_bytes(
        (SHARED_ASSETS / "usd" / "usd__usdSkel__doxygen__skinnedArm.usda").read_bytes()
    )
    out = tmp_path / "characters" / "baked"  # inside the folder given: its outputs are never taken as inputs
    code, stdout, err = run_cli("bake", tmp_path / "characters", "--out-dir", out, "--format", "json")
    assert code == 0, err
    results = [json.loads(line) for line in stdout.splitlines()]
    assert sorted(r["source"] for r in results) == sorted(
        str(tmp_path / "characters" / p) for p in ("fox/model.glb", "robot/model.glb", "robot/model.usda")
    )
    assert (out / "robot" / "model.usda").exists() and (out / "fox" / "model.glb").exists()
    code, stdout, err = run_cli("bake", tmp_path / "characters", "--out-dir", out, "--glob", "*.usda")
    assert code == 0, err
    assert len(stdout.splitlines()) == 1 and stdout.startswith(str(tmp_path / "characters" / "robot" / "model.usda"))


def test_validate_takes_a_folder_one_line_each_as_given(run_cli, tmp_path):
    studio(tmp_path)
    code, stdout, _ = run_cli("validate", tmp_path / "characters", "--axis", "+z", "--jobs", "1")
    assert sorted(line.split(": ")[0] for line in stdout.splitlines()) == [
        str(tmp_path / "characters" / "fox" / "model.glb"),
        str(tmp_path / "characters" / "robot" / "model.glb"),
    ]
    code, _, err = run_cli("validate", tmp_path / "characters", "--glob", "*.usdz")
    assert code == 2 and "no glTF or USD file matching --glob '*.usdz' in the folder" in err


def test_a_killed_worker_loses_no_file(tmp_path):
    """A worker killed mid-file: its files are tried again on a new pool, and every file has its result."""
    from dqtool.batch import FileJob, LocalPool, run_files

    marker = tmp_path / "killed"
    paths = [str(p) for p in SMALL * 3]
    job = FileJob(die_once, {"marker": str(marker)})
    results = list(run_files(job, paths, LocalPool(2)))
    assert marker.exists()  # a worker did die
    assert sorted(r.path for r in results) == sorted(paths)
    assert all(r.exit_code == 0 for r in results), [r.line for r in results]


def die_once(path: str, marker: str):
    """The task of the test above: the first worker process to run it kills itself (SIGKILL, no clean-up)."""
    import multiprocessing
    import os
    import signal

    from dqtool.batch import FileResult

    if multiprocessing.parent_process() is not None and not os.path.exists(marker):
        open(marker, "w").close()
        os.kill(os.getpid(), signal.SIGKILL)
    return FileResult(path, 0, f"{path}: ok")


def test_a_file_that_kills_every_worker_is_reported_and_the_others_go_on(tmp_path):
    from dask_tasks import kill_on_poison

    from dqtool.batch import FileJob, LocalPool, run_files

    paths = [str(tmp_path / f"file{i}.glb") for i in range(5)] + [str(tmp_path / "poison.glb")]
    results = {r.path: r for r in run_files(FileJob(kill_on_poison, {}), paths, LocalPool(2))}
    assert sorted(results) == sorted(paths)
    poisoned = results.pop(str(tmp_path / "poison.glb"))
    assert poisoned.exit_code == 2
    assert poisoned.line == f"{tmp_path / 'poison.glb'}: not done: the worker running it stopped (killed by SIGKILL)"
    assert all(r.exit_code == 0 for r in results.values())


def test_jobs_and_a_scheduler_are_not_given_together(run_cli):
    code, _, err = run_cli("validate", SMALL[0], SMALL[1], "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1")
    assert code == 2 and "--jobs counts processes on this machine" in err and err.count("\n") == 1
