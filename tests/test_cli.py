"""CLI conventions: exit codes, one-line errors, --version, atomic outputs, inspect on every shared asset."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pygltflib
import pytest
from conftest import GLTF_ASSETS, asset_id

import dqtool


def test_version(run_cli):
    code, out, _ = run_cli("--version")
    assert code == 0 and dqtool.__version__ in out


def test_missing_file_is_one_line_and_exit_2(run_cli, tmp_path):
    code, out, err = run_cli("inspect", tmp_path / "nope.glb")
    assert code == 2
    assert err.strip().count("\n") == 0 and "nope.glb" in err and "no such file" in err


def test_garbage_file_is_one_line_and_exit_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    result = subprocess.run([sys.executable, "-m", "dqtool", "inspect", str(bad)], capture_output=True, text=True)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and "bad.glb" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_debug_shows_the_traceback(tmp_path):
    bad = tmp_path / "bad.gltf"
    bad.write_text("{not json")
    result = subprocess.run(
        [sys.executable, "-m", "dqtool", "--debug", "inspect", str(bad)], capture_output=True, text=True
    )
    assert result.returncode == 2 and "Traceback" in result.stderr


def test_unknown_option_value_exits_2(run_cli):
    code, _, err = run_cli("plugins", "--format", "yaml")
    assert code == 2 and "--format" in err


@pytest.mark.parametrize("path", GLTF_ASSETS, ids=asset_id)
def test_inspect_json_matches_the_file(path, run_cli):
    code, out, _ = run_cli("inspect", path, "--format", "json")
    assert code == 0
    report = json.loads(out)
    document = pygltflib.GLTF2().load(str(path))
    assert [s["joint_count"] for s in report["skins"]] == [len(s.joints) for s in document.skins]
    for skin_report, skin in zip(report["skins"], document.skins):
        children = {c: n for n, node in enumerate(document.nodes) for c in (node.children or [])}
        for joint in skin_report["joints"]:
            parent_node = children.get(joint["node"])
            while parent_node is not None and parent_node not in skin.joints:
                parent_node = children.get(parent_node)
            expected = None if parent_node is None else skin.joints.index(parent_node)
            assert joint["parent"] == expected
            assert joint["depth"] == (0 if expected is None else skin_report["joints"][expected]["depth"] + 1)
    for mesh_report, mesh in zip(report["meshes"], document.meshes):
        counts = [document.accessors[p.attributes.POSITION].count for p in mesh.primitives]
        assert [p["vertex_count"] for p in mesh_report["primitives"]] == counts
        targets = [len(p.targets or []) for p in mesh.primitives]
        assert [p["morph_target_count"] for p in mesh_report["primitives"]] == targets
    assert [a["channel_count"] for a in report["animations"]] == [len(a.channels) for a in document.animations]
    for anim_report, animation in zip(report["animations"], document.animations):
        inputs = [document.accessors[s.input] for s in animation.samplers]
        assert anim_report["duration"] == pytest.approx(max(a.max[0] for a in inputs) - min(a.min[0] for a in inputs))


@pytest.mark.parametrize("path", GLTF_ASSETS, ids=asset_id)
def test_inspect_text_names_every_joint(path, run_cli):
    code, out, _ = run_cli("inspect", path)
    assert code == 0
    document = pygltflib.GLTF2().load(str(path))
    for skin in document.skins:
        for joint in skin.joints[:5]:
            name = document.nodes[joint].name
            if name:
                assert name[:20] in out


def _cylinder(tmp_path):
    from dqtool.io.gltf import write_gltf
    from fixtures.rigs import bent_cylinder

    path = tmp_path / "cylinder.glb"
    write_gltf(bent_cylinder(rings=10, segments=6), path)
    return path


def test_a_failed_write_leaves_no_output_and_no_staging_files(tmp_path, run_cli, monkeypatch):
    source = _cylinder(tmp_path)
    import dqtool.io.gltf as gltf

    def half_write(asset, path, **options):
        path.write_bytes(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(gltf, "write_gltf", half_write)
    code, _, err = run_cli("radii", source, "-o", tmp_path / "out.glb")
    assert code == 2 and "disk full" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cylinder.glb"]


def test_the_input_is_not_overwritten_through_another_name(tmp_path, run_cli):
    source = _cylinder(tmp_path)
    before = source.read_bytes()
    alias = tmp_path / "alias.glb"
    alias.symlink_to(source)
    code, _, err = run_cli("radii", source, "-o", alias)
    assert code == 2 and "refusing to overwrite the input" in err
    assert source.read_bytes() == before
    code, _, _ = run_cli("radii", source, "-o", source)  # named as the output explicitly: allowed
    assert code == 0 and source.read_bytes() != before


def test_unknown_output_suffix_is_a_usage_error(tmp_path, run_cli):
    code, _, err = run_cli("radii", _cylinder(tmp_path), "-o", tmp_path / "out.fbx")
    assert code == 2 and "no writer for .fbx" in err


def test_non_finite_input_and_options_are_one_line_errors(tmp_path, run_cli):
    from dqtool.io.gltf import write_gltf
    from fixtures.rigs import bent_cylinder

    bad = tmp_path / "nan.gltf"
    write_gltf(bent_cylinder(rings=10, segments=6), bad)
    document = json.loads(bad.read_text())
    accessor = document["accessors"][document["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    view = document["bufferViews"][accessor["bufferView"]]
    data = bytearray((tmp_path / "nan.bin").read_bytes())
    at = view.get("byteOffset", 0) + accessor.get("byteOffset", 0) + 7 * view.get("byteStride", 12) + 4
    data[at : at + 4] = np.float32(np.nan).tobytes()  # vertex 7, y
    (tmp_path / "nan.bin").write_bytes(bytes(data))
    code, _, err = run_cli("inspect", bad)
    assert code == 2 and "non-finite value at vertex 7" in err and len(err.strip().splitlines()) == 1
    good = _cylinder(tmp_path)
    for option in (["--time", "nan"], ["--frame", "1", "--fps", "inf"]):
        code, _, err = run_cli("pose", good, *option, "-o", tmp_path / "x.npy")
        assert code == 2 and len(err.strip().splitlines()) == 1, err


def test_a_point_cache_refuses_morph_target_options(tmp_path, run_cli):
    code, _, err = run_cli("bake", _cylinder(tmp_path), "-o", tmp_path / "c.usda", "--mode", "corrective")
    assert code == 2 and "--mode shape glTF morph targets" in err
    assert not (tmp_path / "c.usda").exists()
