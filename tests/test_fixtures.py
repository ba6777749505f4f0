"""Tests for the procedural rigs (fixtures/rigs.py) and the benchmark scene figures (benchmarks/)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks import quality
from benchmarks.results import replace_section
from benchmarks.scene import (
    bone_segments,
    distance_to_segments,
    scene_figures,
    signed_volume,
    unique_edges,
)
from dqtool import animation as anim
from dqtool.io.gltf import read_gltf
from dqtool.mathx import quat
from dqtool.model import hierarchy_depth
from dqtool.skinning.base import Deformed
from fixtures import rigs


def primitive_of(asset):
    return asset.meshes[asset.instances[0].mesh].primitives[0]


def polygon_cylinder_volume(radius, length, segments):
    return 0.5 * segments * radius**2 * math.sin(2 * math.pi / segments) * length


def edge_use_counts(triangles):
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    return np.unique(edges, axis=0, return_counts=True)[1]


# --- bent cylinder -------------------------------------------------------------------------------------------------


def test_cylinder_is_closed_and_outward():
    asset = rigs.bent_cylinder(radius=0.5, length=3.0, rings=12, segments=10)
    primitive = primitive_of(asset)
    triangles = primitive.triangles()
    assert primitive.vertex_count == 13 * 10 + 2
    assert np.all(edge_use_counts(triangles) == 2)
    volume = signed_volume(primitive.positions, triangles)
    assert volume == pytest.approx(polygon_cylinder_volume(0.5, 3.0, 10), rel=1e-6)


def test_cylinder_weights_follow_the_normal_cdf():
    asset = rigs.bent_cylinder(radius=2.0, length=10.0, sigma=0.63)
    primitive = primitive_of(asset)
    x = primitive.positions[:, 1].astype(np.float64) - 5.0
    for v in np.linspace(0, primitive.vertex_count - 1, 40).astype(int):
        expected = 0.5 * math.erfc(-x[v] / (0.63 * 2.0) / math.sqrt(2))
        assert primitive.weights[v, 1] == pytest.approx(expected, abs=2e-7)
        assert primitive.weights[v, 0] == pytest.approx(1 - expected, abs=2e-7)
    np.testing.assert_array_equal(primitive.joints[:, :2], np.broadcast_to([0, 1], (primitive.vertex_count, 2)))
    np.testing.assert_allclose(primitive.weights.sum(axis=1), 1.0, atol=2e-7)


def test_three_bone_weights():
    asset = rigs.bent_cylinder(three_bone=True)
    primitive = primitive_of(asset)
    assert primitive.max_influences == 3
    np.testing.assert_allclose(primitive.weights.sum(axis=1), 1.0, atol=3e-7)
    rest = anim.rest_global_matrices(asset)
    np.testing.assert_allclose(rest[asset.skins[0].joints, :3, 3], [[0, 0, 0], [0, 4, 0], [0, 5, 0], [0, 8, 0]])
    at_forearm = np.isclose(primitive.positions[:, 1], 5.0)
    assert np.allclose(primitive.weights[at_forearm, 1], primitive.weights[at_forearm, 2])


@pytest.mark.parametrize("three_bone", [False, True])
def test_cylinder_joints_are_depth_sorted_with_exact_bind(three_bone):
    asset = rigs.bent_cylinder(three_bone=three_bone, axis="-z")
    skin = asset.skins[0]
    depth = hierarchy_depth(skin.joint_parents(asset.nodes))
    assert np.all(np.diff(depth) >= 0)
    rest_mats, _ = anim.skin_matrices(asset, 0, None, [0.0])
    np.testing.assert_allclose(rest_mats[0], np.broadcast_to(np.eye(4), rest_mats[0].shape), atol=1e-14)


@pytest.mark.parametrize("bend", [45.0, 90.0, 120.0])
def test_cylinder_bends_the_tip_to_a_known_place(bend):
    asset = rigs.bent_cylinder(bend_deg=bend, twist_deg=30.0, frames=5)
    _, joint_globals = anim.skin_matrices(asset, 0, 0, [0.0, asset.animations[0].end])
    theta = math.radians(bend)
    np.testing.assert_allclose(joint_globals[0, :, :3, 3], [[0, 0, 0], [0, 4, 0], [0, 8, 0]], atol=1e-12)
    np.testing.assert_allclose(
        joint_globals[1, :, :3, 3],
        [[0, 0, 0], [0, 4, 0], [-4 * math.sin(theta), 4 + 4 * math.cos(theta), 0]],
        atol=1e-12,
    )
    expected = quat.to_matrix3(quat.multiply(rigs.axis_angle([0, 0, 1], bend), rigs.axis_angle([0, 1, 0], 30.0)))
    np.testing.assert_allclose(joint_globals[1, 1, :3, :3], expected, atol=1e-12)


@pytest.mark.parametrize("axis", ["+x", "-x", "-y", "+z", "-z"])
def test_cylinder_limb_axis_changes_frames_not_deformation(axis):
    reference = rigs.bent_cylinder(bend_deg=70.0, twist_deg=20.0, rings=8, segments=6, frames=3)
    other = rigs.bent_cylinder(bend_deg=70.0, twist_deg=20.0, rings=8, segments=6, frames=3, axis=axis)
    times = [0.0, 0.6, 1.0]
    mats, globals_ = anim.skin_matrices(other, 0, 0, times)
    np.testing.assert_allclose(mats, anim.skin_matrices(reference, 0, 0, times)[0], atol=1e-12)
    local_axis = np.array(rigs.AXES[axis])
    child_direction = globals_[:, 2, :3, 3] - globals_[:, 1, :3, 3]
    np.testing.assert_allclose(globals_[:, 1, :3, :3] @ local_axis * 4.0, child_direction, atol=1e-12)


def test_cylinder_bad_arguments():
    with pytest.raises(ValueError):
        rigs.bent_cylinder(frames=1)
    with pytest.raises(ValueError):
        rigs.bent_cylinder(axis="y")


def test_normal_cdf_against_math_erfc():
    x = np.linspace(-9.0, 9.0, 181)
    expected = np.array([0.5 * math.erfc(-v / math.sqrt(2)) for v in x])
    lower = x <= 0
    np.testing.assert_allclose(rigs.normal_cdf(x)[lower], expected[lower], rtol=2e-7)
    np.testing.assert_allclose(rigs.normal_cdf(x) + rigs.normal_cdf(-x), 1.0, atol=1e-15)


# --- random rig and simple arm ----------------------------------------------------------------------------------


def test_random_rig_is_reproducible_and_well_formed():
    a = rigs.random_rig(seed=11, joints=9, vertices=120, influences=4)
    b = rigs.random_rig(seed=11, joints=9, vertices=120, influences=4)
    pa, pb = primitive_of(a), primitive_of(b)
    np.testing.assert_array_equal(pa.positions, pb.positions)
    np.testing.assert_array_equal(pa.weights, pb.weights)
    np.testing.assert_allclose(pa.weights.sum(axis=1), 1.0, atol=3e-7)
    assert np.all(np.diff(np.sort(pa.joints, axis=1), axis=1) > 0)  # distinct joints per vertex
    parents = a.skins[0].joint_parents(a.nodes)
    assert np.all(parents < np.arange(9))
    assert np.any(a.nodes.rotation[1:10, 3] < 0)
    assert not np.allclose(a.nodes.scale[1:10], 1.0)
    rest_mats, _ = anim.skin_matrices(a, 0, None, [0.0])
    np.testing.assert_allclose(rest_mats[0], np.broadcast_to(np.eye(4), (9, 4, 4)), atol=1e-9)


def test_random_rig_pads_influences_beyond_the_joint_count():
    primitive = primitive_of(rigs.random_rig(seed=2, joints=3, vertices=30, influences=5))
    assert primitive.weights.shape == (30, 5)
    assert np.all(primitive.weights[:, 3:] == 0)


@pytest.mark.parametrize("interpolation", ["STEP", "LINEAR", "CUBICSPLINE"])
def test_random_rig_animates_with_every_interpolation(interpolation):
    asset = rigs.random_rig(seed=5, joints=5, vertices=30, frames=4, interpolation=interpolation)
    times = anim.frame_times(asset.animations[0], 10)
    _, r, _ = anim.local_trs(asset, 0, times)
    np.testing.assert_allclose(np.linalg.norm(r, axis=-1), 1.0, atol=1e-12)
    key_times = asset.animations[0].channels[0].times
    _, at_keys, _ = anim.local_trs(asset, 0, key_times)
    keys = asset.animations[0].channels[0].key_values
    dots = np.abs(np.sum(at_keys[:, 1] * quat.normalize(keys), axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-12)


def test_simple_arm_known_joint_positions():
    asset = rigs.simple_arm()
    _, joint_globals = anim.skin_matrices(asset, 0, 0, [0.0, 0.5, 1.0, 2.0])
    positions = joint_globals[..., :3, 3]
    h = math.sqrt(0.5)
    expected = [
        [[0, 0, 0], [2, 0, 0], [4, 0, 0], [6, 0, 0]],
        [[0, 0.25, 0], [2, 0.25, 0], [2 + 2 * h, 0.25 + 2 * h, 0], [2 + 4 * h, 0.25 + 4 * h, 0]],
        [[0, 0.5, 0], [2, 0.5, 0], [2, 2.5, 0], [2, 4.5, 0]],
        [[0, 1, 0], [2, 1, 0], [4, 1, 0], [6, 1, 0]],
    ]
    np.testing.assert_allclose(positions, expected, atol=1e-12)
    twisted = joint_globals[2, 2, :3, :3] @ [1.0, 0.0, 0.0]  # wrist local x after the 45 degree STEP twist
    np.testing.assert_allclose(twisted, [h, 0, -h], atol=1e-12)


def test_simple_arm_mesh_is_a_closed_box():
    primitive = primitive_of(rigs.simple_arm())
    triangles = primitive.triangles()
    assert np.all(edge_use_counts(triangles) == 2)
    assert signed_volume(primitive.positions, triangles) == pytest.approx(0.5 * 0.5 * 6.0)
    np.testing.assert_allclose(primitive.weights.sum(axis=1), 1.0, atol=1e-7)


def test_write_fixtures_round_trip(tmp_path):
    written = rigs.write_fixtures(tmp_path)
    assert {p.name for p in written} == set(rigs.fixture_assets())
    back = read_gltf(tmp_path / "cylinder.glb")
    original = rigs.bent_cylinder()
    np.testing.assert_array_equal(primitive_of(back).positions, primitive_of(original).positions)
    np.testing.assert_allclose(back.skins[0].inverse_bind, original.skins[0].inverse_bind, atol=1e-7)
    end = original.animations[0].end
    np.testing.assert_allclose(
        anim.skin_matrices(back, 0, 0, [end])[0], anim.skin_matrices(original, 0, 0, [end])[0], atol=1e-6
    )


def test_written_fixtures_pass_the_khronos_validator(tmp_path):
    from gltf_validator import validate_many, validator_available

    if not validator_available():
        pytest.skip("node or the gltf-validator npm package is missing")
    paths = rigs.write_fixtures(tmp_path)
    for path, report in zip(paths, validate_many(paths)):
        issues = report["issues"]
        assert (path.name, issues["numErrors"], issues["numWarnings"]) == (path.name, 0, 0), issues["messages"][:3]


# --- scene figures ---------------------------------------------------------------------------------------------------


def test_distance_to_segments_analytic():
    segments = np.array([[[0.0, 0, 0], [0, 2, 0]], [[0, 2, 0], [-2, 2, 0]]])
    points = np.array([[1.0, 1, 0], [0, -3, 0], [-1, 3.5, 0], [0.6, 2.8, 0], [0, 2, 0], [-4, 2, 0]])
    np.testing.assert_allclose(distance_to_segments(points, segments), [1, 3, 1.5, 1.0, 0, 2])
    np.testing.assert_allclose(distance_to_segments(points[:1], np.zeros((1, 2, 3))), [math.sqrt(2)])


def test_bone_segments_follow_children():
    positions = np.array([[0.0, 0, 0], [0, 1, 0], [1, 1, 0], [-1, 1, 0]])
    segments = bone_segments(positions, np.array([-1, 0, 1, 1]))
    np.testing.assert_array_equal(segments[:, 0], positions[[0, 1, 1]])
    np.testing.assert_array_equal(segments[:, 1], positions[[1, 2, 3]])


def test_volume_of_a_fine_cylinder_approaches_pi_r2_l():
    positions, _, triangles = rigs.cylinder_mesh(1.5, 4.0, rings=3, segments=512)
    assert signed_volume(positions, triangles) == pytest.approx(math.pi * 1.5**2 * 4.0, rel=1e-4)
    flipped = triangles[:, ::-1]
    assert signed_volume(positions, flipped) == pytest.approx(-math.pi * 1.5**2 * 4.0, rel=1e-4)
    batch = signed_volume(np.stack([positions, 2 * positions]), triangles)
    np.testing.assert_allclose(batch / batch[0], [1.0, 8.0])


def cylinder_scene(**options):
    asset = rigs.bent_cylinder(**options)
    primitive = primitive_of(asset)
    rest = primitive.positions.astype(np.float64)
    return asset, primitive, rest


def test_rest_pose_figures_are_zero():
    asset, primitive, rest = cylinder_scene()
    joints = anim.rest_global_matrices(asset)[asset.skins[0].joints, :3, 3]
    parents = asset.skins[0].joint_parents(asset.nodes)
    figures = scene_figures(rest, rest, primitive.triangles(), joints, parents, joints[1], 1.0)
    assert abs(figures.bulge_max) < 1e-6 and abs(figures.collapse) < 1e-6 and figures.mean_error < 1e-6
    assert figures.seam == 0.0 and figures.volume_ratio == 1.0
    assert figures.vertices == 32 * len(np.flatnonzero(np.abs(rest[::32, 1] - 4.0) <= math.sqrt(3) + 1e-6))


def test_rigid_motion_has_no_seam_bulge_or_volume_change():
    asset, primitive, rest = cylinder_scene(rings=40, segments=16)
    joints = anim.rest_global_matrices(asset)[asset.skins[0].joints, :3, 3]
    parents = asset.skins[0].joint_parents(asset.nodes)
    motion = quat.compose([3.0, -1.0, 2.0], rigs.axis_angle([1, 2, 3], 250.0), [1.0, 1.0, 1.0])
    moved = rest @ motion[:3, :3].T + motion[:3, 3]
    moved_joints = joints @ motion[:3, :3].T + motion[:3, 3]
    figures = scene_figures(rest, moved, primitive.triangles(), moved_joints, parents, joints[1], 1.0)
    assert figures.seam < 1e-6 and abs(figures.volume_ratio - 1) < 1e-6
    assert abs(figures.bulge_max) < 1e-6 and abs(figures.collapse) < 1e-6


def test_stretch_along_the_limb_gives_a_seam_of_one():
    asset, primitive, rest = cylinder_scene(rings=20, segments=12)
    stretched = rest * [1.0, 2.0, 1.0]
    joints = anim.rest_global_matrices(asset)[asset.skins[0].joints, :3, 3] * [1.0, 2.0, 1.0]
    parents = asset.skins[0].joint_parents(asset.nodes)
    figures = scene_figures(rest, stretched, primitive.triangles(), joints, parents, [0, 4, 0], 1.0)
    assert figures.seam == pytest.approx(1.0, abs=1e-6)
    assert figures.volume_ratio == pytest.approx(2.0, rel=1e-6)
    triangles = primitive.triangles()
    assert primitive.vertex_count - len(unique_edges(triangles)) + len(triangles) == 2  # Euler: a closed sphere


class RigidTopInfluence:
    """Test method: every vertex follows its top-weighted joint rigidly (hard skinning)."""

    name = "rigid-top"
    params = ()

    def deform(self, job, **options):
        top = job.joints[np.arange(len(job.joints)), np.argmax(job.weights, axis=1)]
        matrices = job.skin_matrices[:, top]  # (F, N, 4, 4)
        positions = np.einsum("fnij,nj->fni", matrices[..., :3, :3], job.positions) + matrices[..., :3, 3]
        return Deformed(positions)


def test_hard_skinning_never_bulges_out_but_collapses_inside():
    figures = quality.pose_case({"bend_deg": 90.0, "rings": 40, "segments": 16}, {"rigid": RigidTopInfluence()})
    rigid = figures["rigid"]
    assert abs(rigid.bulge_max) < 1e-6 and rigid.collapse < -0.5
    assert rigid.volume_ratio < 1.0


def test_required_checks_compare_dqs_bc_with_dqs():
    def figures(bulge, error, volume, seam):
        return scene_figures_stub(bulge, error, volume, seam)

    rows = [
        quality.Row("90°", "dqs", figures(0.12, 0.05, 1.0, 1.0)),
        quality.Row("90°", "dqs-bc", figures(0.01, 0.03, 0.99, 0.9)),
    ]
    assert all(ok for _, ok in quality.required_checks(rows))
    rows[1] = quality.Row("90°", "dqs-bc", figures(0.03, 0.03, 0.97, 1.1))
    assert [ok for _, ok in quality.required_checks(rows)] == [False, True, False, False]
    assert not quality.required_checks(rows[:1])[0][1]


def scene_figures_stub(bulge, error, volume, seam):
    from benchmarks.scene import SceneFigures

    return SceneFigures(bulge, bulge / 5, -0.3, error, volume, seam, 100)


def test_replace_section_keeps_other_sections():
    document = "# Benchmark results\n\n## Speed\n\nfast\n\n## Quality\n\nold table\n\n## Notes\n\nkeep\n"
    replaced = replace_section(document, "## Quality\n\nnew table\n", "## Quality")
    assert replaced == "# Benchmark results\n\n## Speed\n\nfast\n\n## Quality\n\nnew table\n\n## Notes\n\nkeep\n"
    appended = replace_section("# Benchmark results\n\n## Speed\n\nfast\n", "## Quality\n\nnew\n", "## Quality")
    assert appended.endswith("## Speed\n\nfast\n\n## Quality\n\nnew\n")
    assert replace_section("", "## Quality\n\nx\n", "## Quality") == "# Benchmark results\n\n## Quality\n\nx\n"


def test_registered_methods_behave_as_method_md_says_at_90_degrees():
    from dqtool import plugins

    figures = quality.pose_case(quality.CASES["90°"], plugins.skinning_methods())
    rows = [quality.Row("90°", name, f) for name, f in figures.items()]
    failed = [text for text, ok in quality.required_checks(rows) if not ok]
    assert not failed
    assert figures["lbs"].volume_ratio < 0.97  # linear skinning loses volume
    assert abs(figures["dqs"].volume_ratio - 1) < 0.002 and figures["dqs"].bulge_max > 0.1  # DQS keeps it, bulges


def test_targets_and_the_best_method_per_case():
    from dataclasses import replace

    def figures(bulge, error, volume, seam, crossing):
        return replace(scene_figures_stub(bulge, error, volume, seam), self_intersection=crossing)

    dqs = figures(0.12, 0.05, 1.0, 1.0, 0.002)
    rows = [
        quality.Row("90°", "dqs", dqs),
        quality.Row("90°", "dqs-bc", figures(0.008, 0.03, 0.991, 0.9, 0.03)),  # crosses itself more than dqs
        quality.Row("90°", "dqs-tube", figures(0.009, 0.005, 0.993, 1.2, 0.001)),  # seam worse than dqs
        quality.Row("crotch: hip_l 77°", "dqs", figures(0.9, 0.08, 1.06, 2.7, 0.0)),
        quality.Row("crotch: hip_l 77°", "lbs", figures(0.6, 0.1, 1.011, 2.3, 0.0)),  # above half of dqs's bulge
        quality.Row("crotch: hip_l 77°", "rigid", figures(0.0, 0.0, 1.0, 0.1, 0.0)),  # not a candidate
    ]
    assert quality.targets("90°", rows[1].figures, dqs) == {
        "bulge": True,
        "volume": True,
        "seam": True,
        "self-int": False,
    }
    assert quality.targets("crotch: hip_l 77°", figures(0.45, 0, 1.0, 2.7, 0.0), rows[3].figures)["bulge"]
    assert not quality.targets("crotch: hip_l 77°", rows[4].figures, rows[3].figures)["bulge"]
    best = {case: name for case, name, _ in quality.best_methods(rows)}
    assert best["90°"] == "dqs-tube"  # three targets each; dqs-tube's mean abs(d-r) is the smaller
    assert best["crotch: hip_l 77°"] == "dqs"  # nobody meets the bulge target; dqs meets its own seam and volume
