"""``dqtool pose`` on real assets against UsdSkel.SkinPoints, and its output formats."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import GLTF_ASSETS, asset_id
from gltf_validator import errors, validate, validator_available

from dqtool import animation as anim
from dqtool.animation import model_size
from dqtool.io.gltf import read_gltf, write_gltf
from dqtool.skinning.pipeline import build_job, joint_transforms, pose_asset, skinned_primitives
from fixtures.rigs import bent_cylinder

pxr = pytest.importorskip("pxr")
from usdskel_oracle import skin_points  # noqa: E402

SKINNED_ASSETS = [p for p in GLTF_ASSETS if read_gltf(p).skinned_instances()]


def sample_times(asset, count: int = 5) -> tuple[int | None, np.ndarray]:
    if not asset.animations:
        return None, np.zeros(1)
    animation = asset.animations[0]
    return 0, np.linspace(animation.start, animation.end, count)


@pytest.mark.parametrize("method,token", [("lbs", "classicLinear"), ("dqs", "dualQuaternion")])
@pytest.mark.parametrize("path", SKINNED_ASSETS, ids=asset_id)
def test_pose_matches_usdskel_on_shared_assets(path, method, token):
    asset = read_gltf(path)
    animation_index, times = sample_times(asset)
    posed = pose_asset(asset, method, animation_index, times)
    size = model_size(asset)
    world = anim.global_matrices(asset, animation_index, times)
    for item, (instance, _, primitive) in zip(posed, skinned_primitives(asset)):
        transforms = joint_transforms(asset, instance.skin, world)
        job = build_job(asset, instance, primitive, animation_index, times, transforms)
        for frame in range(len(times)):
            expected = skin_points(job, frame, token)
            assert np.abs(item.deformed.positions[frame] - expected).max() <= 1e-5 * size


@pytest.fixture(scope="module")
def cylinder_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("pose") / "cylinder.glb"
    write_gltf(bent_cylinder(rings=20, segments=8), path)
    return path


def test_pose_npy_holds_world_positions_in_documented_order(cylinder_file, tmp_path, run_cli):
    out = tmp_path / "posed.npy"
    code, _, _ = run_cli("pose", cylinder_file, "--frame", "15", "--method", "dqs", "-o", out)
    assert code == 0
    points = np.load(out)
    asset = read_gltf(cylinder_file)
    time = anim.frame_times(asset.animations[0], 30.0)[15]
    expected = pose_asset(asset, "dqs", 0, [time])[0].deformed.positions[0]
    assert points.dtype == np.float32 and points.shape == expected.shape
    np.testing.assert_allclose(points, expected, atol=1e-6)


def test_pose_time_and_frame_agree(cylinder_file, tmp_path, run_cli):
    run_cli("pose", cylinder_file, "--frame", "6", "--fps", "12", "-o", tmp_path / "a.npy")
    run_cli("pose", cylinder_file, "--time", "0.5", "-o", tmp_path / "b.npy")
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), np.load(tmp_path / "b.npy"))


def test_pose_method_options_change_the_result(cylinder_file, tmp_path, run_cli):
    for name, extra in [("s0", ["--strength", "0"]), ("dqs", ["--method", "dqs"]), ("s1", [])]:
        code, _, err = run_cli("pose", cylinder_file, "--time", "1", *extra, "-o", tmp_path / f"{name}.npy")
        assert code == 0, err
    np.testing.assert_array_equal(np.load(tmp_path / "s0.npy"), np.load(tmp_path / "dqs.npy"))
    assert np.abs(np.load(tmp_path / "s1.npy") - np.load(tmp_path / "dqs.npy")).max() > 1e-3


def test_pose_refuses_bad_requests_with_one_line(cylinder_file, tmp_path, run_cli):
    cases = [
        (["--time", "1", "--frame", "2"], "exactly one of"),
        (["--time", "1", "--method", "nope"], "unknown skinning method"),
        (["--time", "1", "--method", "lbs", "--strength", "2"], "does not take"),
        (["--time", "1", "--polynomial", "1,2,3"], "polynomial"),
        (["--time", "1", "--animation", "walk"], "no animation named"),
    ]
    for args, message in cases:
        code, _, err = run_cli("pose", cylinder_file, *args, "-o", tmp_path / "x.npy")
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, (args, err)
    assert not (tmp_path / "x.npy").exists()


def test_pose_mesh_outputs(cylinder_file, tmp_path, run_cli):
    for suffix in (".obj", ".ply", ".glb"):
        code, _, err = run_cli("pose", cylinder_file, "--time", "1", "-o", tmp_path / f"posed{suffix}")
        assert code == 0, err
    obj_vertices = [line for line in (tmp_path / "posed.obj").read_text().splitlines() if line.startswith("v ")]
    asset = read_gltf(cylinder_file)
    count = asset.meshes[0].primitives[0].vertex_count
    assert len(obj_vertices) == count
    header = (tmp_path / "posed.ply").read_bytes().split(b"end_header\n")[0].decode()
    assert f"element vertex {count}" in header
    static = read_gltf(tmp_path / "posed.glb")
    assert not static.skins and not static.animations
    expected = pose_asset(asset, "dqs-bc", 0, [1.0])[0].deformed.positions[0]
    np.testing.assert_allclose(static.meshes[-1].primitives[0].positions, expected, atol=1e-5)
    if validator_available():
        assert errors(validate(tmp_path / "posed.glb")) == []
