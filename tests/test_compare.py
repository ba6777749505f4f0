"""``dqtool compare`` (the picture, the figures, the errors) and the branching scenes of fixtures/scenes.py."""

from __future__ import annotations

import json
import struct
import subprocess
import sys

import numpy as np
import pytest

from benchmarks import quality
from dqtool.compare.figures import is_closed, unique_edges
from dqtool.io.gltf import write_gltf
from dqtool.model import Asset, Instance, Mesh, Primitive
from dqtool.rig.validate import validate
from fixtures import scenes
from fixtures.rigs import bent_cylinder, cylinder_mesh, trs_nodes

pytest.importorskip("matplotlib")

from dqtool.compare import render  # noqa: E402

THREE = "lbs,dqs,dqs-bc"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A bent cylinder (90° at t = 1 s) and a file with a mesh but no skin."""
    folder = tmp_path_factory.mktemp("compare")
    write_gltf(bent_cylinder(rings=40, segments=16), folder / "cylinder.glb")
    positions, normals, triangles = cylinder_mesh(1.0, 2.0, 4, 8)
    static = Asset(
        nodes=trs_nodes(["mesh"], [-1], np.zeros(3), [0.0, 0.0, 0.0, 1.0]),
        skins=[],
        meshes=[
            Mesh(
                "mesh",
                [Primitive(positions.astype(np.float32), normals.astype(np.float32), indices=triangles.reshape(-1))],
            )
        ],
        instances=[Instance(node=0, mesh=0)],
        animations=[],
        scene_roots=[0],
        source_format="procedural",
    )
    write_gltf(static, folder / "static.glb")
    return folder


@pytest.fixture(scope="module")
def json_run(files):
    """``compare`` on the cylinder at the full bend with three methods, JSON out (timed)."""
    from click.testing import CliRunner

    from dqtool.cli.main import cli

    output = files / "three.png"
    result = CliRunner().invoke(
        cli,
        [
            "compare",
            str(files / "cylinder.glb"),
            "--time",
            "1",
            "--methods",
            THREE,
            "-o",
            str(output),
            "--format",
            "json",
        ],
    )
    return result, output


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_one_panel_per_method_of_the_expected_size(json_run):
    result, output = json_run
    assert result.exit_code == 0, result.stderr
    report = json.loads(result.stdout)
    width = round((3 * render.PANEL_WIDTH + render.BAR_WIDTH) * render.DPI)
    assert png_size(output) == (width, round(render.HEIGHT * render.DPI))
    assert (report["picture"]["width"], report["picture"]["height"]) == png_size(output)
    panels = report["picture"]["panels"]
    assert [p["method"] for p in panels] == THREE.split(",")
    from matplotlib.image import imread

    pixels = imread(output)[..., :3]
    top, bottom = (round((render.HEIGHT - m) * render.DPI) for m in (render.MESH_TOP, render.MESH_BOTTOM))
    for panel in panels:
        x0, _, x1, _ = panel["box"]
        area = pixels[top:bottom, x0:x1]
        drawn = np.any(np.abs(area - 1.0) > 0.05, axis=-1).mean()  # not white: the shaded surface
        assert 0.2 < drawn < 0.95, (panel["method"], drawn)
    assert "elbow" in result.stderr and result.stderr.count("\n") == 1


def test_figures_at_the_cylinders_90_degree_bend(json_run):
    report = json.loads(json_run[0].stdout)
    figures = {m["method"]: m for m in report["methods"]}
    assert figures["dqs"]["bulge_max"] > figures["dqs-bc"]["bulge_max"] > 0
    assert figures["lbs"]["volume_ratio"] < figures["dqs"]["volume_ratio"]
    assert all(m["ms_per_frame"] > 0 for m in report["methods"])
    assert report["joint"]["name"] == "elbow" and report["joint"]["chosen"] == "most bent"
    assert report["joint"]["bend_deg"] == pytest.approx(90.0)
    assert report["joint"]["radius"] == pytest.approx(1.0, abs=1e-6)
    low, high = report["picture"]["colour"]["range"]
    assert low < 0 < high == pytest.approx(figures["dqs"]["bulge_max"], rel=0.2)


def test_the_cylinder_figures_are_the_benchmarks(json_run):
    """In joint radii around the most bent joint (compare) = in the cylinder radius around the elbow (benchmark)."""
    report = json.loads(json_run[0].stdout)
    from dqtool import plugins

    methods = {name: plugins.skinning_methods()[name] for name in THREE.split(",")}
    expected = quality.pose_case({"bend_deg": 90.0, "rings": 40, "segments": 16}, methods)
    for row in report["methods"]:
        for key, value in expected[row["method"]].as_dict().items():
            assert row[key] == pytest.approx(value, abs=1e-6), (row["method"], key)


def test_a_named_joint_and_a_frame_number(run_cli, files, tmp_path):
    output = tmp_path / "root.png"
    code, out, err = run_cli(
        "compare",
        files / "cylinder.glb",
        "--frame",
        "15",
        "--fps",
        "30",
        "--joint",
        "root",
        "--methods",
        "dqs",
        "--no-timing",
        "-o",
        output,
        "--format",
        "json",
    )
    assert code == 0, err
    report = json.loads(out)
    assert report["time"] == pytest.approx(0.5)
    assert report["joint"] == {**report["joint"], "name": "root", "chosen": "given", "bend_deg": 0.0}
    assert report["methods"][0]["ms_per_frame"] is None
    code, out, err = run_cli(
        "compare", files / "cylinder.glb", "--time", "1", "--methods", "lbs", "--no-timing", "-o", output
    )
    assert code == 0 and out.splitlines()[0].split()[:3] == ["method", "volume", "bulge"]
    assert out.splitlines()[1].split()[0] == "lbs"


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--time", "1", "--methods", "lbs,nope"], "unknown skinning method 'nope'"),
        (["--time", "1", "--methods", "dqs,dqs"], "twice"),
        (["--time", "1", "--joint", "knee"], "no joint named 'knee'"),
        (["--time", "1", "--frame", "3"], "exactly one of --time or --frame"),
        ([], "exactly one of --time or --frame"),
        (["--time", "1", "--fps", "24"], "--fps goes with --frame"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(run_cli, files, tmp_path, arguments, message):
    output = tmp_path / "bad.png"
    code, out, err = run_cli("compare", files / "cylinder.glb", *arguments, "-o", output)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not output.exists() and not list(tmp_path.iterdir())


def test_an_asset_without_a_skinned_mesh(run_cli, files, tmp_path):
    output = tmp_path / "static.png"
    code, _, err = run_cli("compare", files / "static.glb", "--time", "0", "-o", output)
    assert code == 2 and "no skinned mesh" in err and len(err.strip().splitlines()) == 1
    assert not output.exists()
    code, _, err = run_cli("compare", files / "cylinder.glb", "--time", "0", "-o", tmp_path / "figure.jpg")
    assert code == 2 and ".png" in err and not list(tmp_path.iterdir())


def test_without_matplotlib_one_line_says_what_to_install(run_cli, files, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.delitem(sys.modules, "dqtool.compare.render")
    code, _, err = run_cli("compare", files / "cylinder.glb", "--time", "1", "-o", tmp_path / "x.png")
    assert code == 2 and "pip install 'dqtool[compare]'" in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_the_same_input_gives_the_same_bytes(run_cli, files, tmp_path):
    pictures = []
    for name in ("a.png", "b.png"):
        code, _, err = run_cli(
            "compare",
            files / "cylinder.glb",
            "--time",
            "0.7",
            "--methods",
            "dqs,lbs",
            "--no-timing",
            "-o",
            tmp_path / name,
        )
        assert code == 0, err
        pictures.append((tmp_path / name).read_bytes())
    assert pictures[0] == pictures[1]
    assert b"tIME" not in pictures[0] and b"Software" not in pictures[0]


def test_other_commands_never_import_matplotlib():
    script = (
        "import sys\nfrom click.testing import CliRunner\nfrom dqtool.cli.main import cli\n"
        "for args in (['methods'], ['compare', '--help'], ['pose', '--help']):\n"
        "    assert CliRunner().invoke(cli, args).exit_code == 0\n"
        "print('matplotlib' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


# --- the branching scenes --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(scenes.SCENES))
def test_scenes_are_closed_smooth_and_validate_clean(name):
    asset = scenes.SCENES[name]()
    primitive = asset.meshes[0].primitives[0]
    triangles = primitive.triangles()
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    assert np.all(np.unique(edges, axis=0, return_counts=True)[1] == 2)  # every edge shared by two triangles
    assert is_closed(triangles)  # ... and oriented consistently
    assert primitive.vertex_count - len(unique_edges(triangles)) + len(triangles) == 2  # genus 0
    assert np.allclose(primitive.weights.sum(axis=1), 1.0, atol=1e-6) and primitive.max_influences <= 3
    report = validate(asset)
    assert not report.has_errors, [f.message for f in report.findings]


def test_scene_known_answers():
    from dqtool import animation as anim

    world = anim.global_matrices(scenes.crotch(), 0, np.array([1.0]))[0]
    np.testing.assert_allclose(world[4, :3, 3], [-6.089, -1.241, 6.158], atol=2e-3)  # foot_l
    np.testing.assert_allclose(world[5, :3, 3], [6.089, -1.241, 6.158], atol=2e-3)  # foot_r, the mirror
    world = anim.global_matrices(scenes.shoulder(), 0, np.array([1.0]))[0]
    np.testing.assert_allclose(world[4, :3, 3], [-12.557, 4.078, 0.0], atol=2e-3)  # hand
    asset = scenes.knuckles()
    world = anim.global_matrices(asset, 0, np.array([1.0]))[0]
    np.testing.assert_allclose(world[5, :3, 3], [-5.205, 1.0, 6.847], atol=2e-3)  # index_tip
    from dqtool.compare import session

    choice = session.choose_joint(session.skin_poses(asset, 0, 1.0), None, None)
    assert (choice.name, round(choice.bend_deg, 1)) == ("index", 90.6)
