"""The bulgefree method: no outward bulge on the bent cylinder, nothing else changed, options, batching, the CLI.

These tests assume the package is installed (``pip install plugins/dqtool-bulgefree``); the root test suite
collects them too, and skips them when it is not.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("dqtool_bulgefree")

import dqtool_bulgefree  # noqa: E402

from benchmarks.scene import bone_segments as posed_skeleton  # noqa: E402
from benchmarks.scene import distance_to_segments, scene_figures  # noqa: E402
from dqtool import plugins  # noqa: E402
from dqtool.errors import UsageError  # noqa: E402
from dqtool.skinning.base import SkinningJob  # noqa: E402
from dqtool.skinning.pipeline import build_job  # noqa: E402
from fixtures.rigs import bent_cylinder  # noqa: E402

RADIUS = 1.0
ELBOW = 1


def cylinder_job(times=None, **options):
    """The bent cylinder's job (default: its 11 keys, rest pose first, the full bend last) and the primitive."""
    asset = bent_cylinder(radius=RADIUS, **options)
    instance = asset.skinned_instances()[0]
    primitive = asset.meshes[instance.mesh].primitives[0]
    times = np.linspace(0.0, asset.animations[0].end, 11) if times is None else np.asarray(times, dtype=float)
    return build_job(asset, instance, primitive, 0, times), primitive


def method(name):
    return plugins.skinning_methods()[name]


def radial_error(job, positions, frame):
    """``(N,)`` distance to the nearest segment of the posed skeleton minus r, in r (benchmarks/scene.py)."""
    segments = posed_skeleton(job.joint_globals[frame, :, :3, 3], job.joint_parents)
    return (distance_to_segments(positions, segments) - RADIUS) / RADIUS


# ------------------------------------------------------------------------------------------- the bent cylinder
def test_no_outward_bulge_at_90_degrees_and_never_worse_than_dqs():
    job, primitive = cylinder_job()
    dqs = method("dqs").deform(job)
    free = method("bulgefree").deform(job)
    rest = np.asarray(primitive.positions, dtype=np.float64)
    figures = {
        name: scene_figures(
            rest,
            result.positions[-1],
            primitive.triangles(),
            job.joint_globals[-1, :, :3, 3],
            job.joint_parents,
            job.rest_globals[ELBOW, :3, 3],
            RADIUS,
        )
        for name, result in (("dqs", dqs), ("bulgefree", free))
    }
    assert figures["dqs"].bulge_max > 0.1  # the scene bulges: DQS is 0.118 r out at 90°
    assert figures["bulgefree"].bulge_max < 1e-6
    assert figures["bulgefree"].bulge_mean < 1e-7
    assert figures["bulgefree"].mean_error < 0.7 * figures["dqs"].mean_error
    assert figures["bulgefree"].collapse == pytest.approx(figures["dqs"].collapse, abs=1e-9)  # inside: untouched
    for frame in range(job.frame_count):  # every vertex, every frame: never farther out than with dqs
        outward_dqs = np.maximum(radial_error(job, dqs.positions[frame], frame), 0.0)
        outward_free = np.maximum(radial_error(job, free.positions[frame], frame), 0.0)
        assert np.all(outward_free <= outward_dqs + 1e-12)
    assert free.stats["pulled_vertices"] > 500
    assert free.stats["max_pull"] == pytest.approx(figures["dqs"].bulge_max * RADIUS, rel=0.05)


def test_three_bone_scene_loses_its_bulge_too():
    job, _ = cylinder_job(times=[1.0], three_bone=True)
    free = method("bulgefree").deform(job)
    dqs = method("dqs").deform(job)
    assert radial_error(job, dqs.positions[0], 0).max() > 0.1
    assert radial_error(job, free.positions[0], 0).max() < 1e-6


def test_rest_pose_equals_dqs_exactly():
    job, _ = cylinder_job(times=[0.0])
    dqs = method("dqs").deform(job)
    free = method("bulgefree").deform(job)
    np.testing.assert_array_equal(free.positions, dqs.positions)
    np.testing.assert_array_equal(free.normals, dqs.normals)
    assert free.stats["pulled_vertices"] == 0


def test_only_vertices_beyond_their_rest_distance_move_and_they_land_on_it():
    """Independent check on the cylinder: a vertex top-weighted to the root belongs to the static segment
    root-elbow, one top-weighted to the elbow to the elbow-tip segment, at rest and posed."""
    job, primitive = cylinder_job(times=[1.0])
    dqs = method("dqs").deform(job).positions[0]
    free = method("bulgefree").deform(job).positions[0]
    rest = np.asarray(primitive.positions, dtype=np.float64)
    weights = np.asarray(primitive.weights, dtype=np.float64)
    root_side = weights[:, 0] >= weights[:, 1]

    def own_distance(points, heads):
        return np.where(
            root_side,
            distance_to_segments(points, heads[None, [0, 1]]),
            distance_to_segments(points, heads[None, [1, 2]]),
        )

    rest_distance = own_distance(rest, job.rest_globals[:, :3, 3])
    posed = job.joint_globals[0, :, :3, 3]
    tolerance = dqtool_bulgefree.RELATIVE_TOLERANCE * np.linalg.norm(np.ptp(rest, axis=0))
    excess = own_distance(dqs, posed) - rest_distance
    inside, outside = excess <= 0, excess > 2 * tolerance
    assert inside.sum() > 1000 and outside.sum() > 500
    np.testing.assert_array_equal(free[inside], dqs[inside])
    np.testing.assert_allclose(own_distance(free, posed)[outside], rest_distance[outside], rtol=0, atol=1e-12)


def test_the_reference_is_the_bind_pose_when_the_rest_pose_differs():
    """Bound straight, resting bent: posed straight (the bind pose) nothing is pulled, although the rest pose
    (and its linearly skinned rest positions) is the bent one."""
    straight, _ = cylinder_job(times=[0.0])
    bent, _ = cylinder_job(times=[1.0])
    job = dataclasses.replace(
        straight, rest_globals=bent.joint_globals[0], rest_positions=method("lbs").deform(bent).positions[0], cache={}
    )
    dqs = method("dqs").deform(job)
    free = method("bulgefree").deform(job)
    np.testing.assert_array_equal(free.positions, dqs.positions)
    np.testing.assert_allclose(free.positions[0], np.asarray(straight.positions), atol=1e-6)


def test_strength_blends_between_dqs_and_the_full_pull():
    job, _ = cylinder_job(times=[0.5, 1.0])
    dqs = method("dqs").deform(job)
    none = method("bulgefree").deform(job, strength=0.0)
    half = method("bulgefree").deform(job, strength=0.5)
    full = method("bulgefree").deform(job, strength=1.0)
    np.testing.assert_array_equal(none.positions, dqs.positions)
    np.testing.assert_array_equal(none.normals, dqs.normals)
    assert none.stats["pulled_vertices"] == 0
    np.testing.assert_allclose(half.positions, (dqs.positions + full.positions) / 2, rtol=0, atol=1e-12)
    assert not np.allclose(full.positions, dqs.positions)
    np.testing.assert_array_equal(full.normals, dqs.normals)  # normals stay the DQS ones


def test_a_batch_of_frames_equals_one_call_per_frame():
    times = np.linspace(0.0, 1.0, 7)
    job, _ = cylinder_job(times=times, bend_deg=120.0, twist_deg=45.0)
    batch = method("bulgefree").deform(job)
    pulled = 0
    for f, t in enumerate(times):
        single_job, _ = cylinder_job(times=[t], bend_deg=120.0, twist_deg=45.0)
        single = method("bulgefree").deform(single_job)
        np.testing.assert_allclose(batch.positions[f], single.positions[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.normals[f], single.normals[0], rtol=0, atol=1e-12)
        pulled += single.stats["pulled_vertex_frames"]
    assert batch.stats["pulled_vertex_frames"] == pulled


def test_runs_of_vertices_and_scattered_vertices_give_the_same_result(monkeypatch):
    results = []
    for run in (1, 10**9):  # every vertex in a slice / every vertex gathered
        monkeypatch.setattr(dqtool_bulgefree, "MIN_RUN", run)
        job, _ = cylinder_job(times=[0.5, 1.0], three_bone=True)
        results.append(method("bulgefree").deform(job))
    np.testing.assert_allclose(results[0].positions, results[1].positions, rtol=0, atol=1e-12)
    assert results[0].stats == results[1].stats


def test_rest_data_is_computed_once_per_primitive():
    job, _ = cylinder_job(times=[1.0])
    method("bulgefree").deform(job)
    (key,) = [k for k in job.cache if k[0] == "bulgefree rest bones"]
    cached = job.cache[key]
    method("bulgefree").deform(job)
    assert job.cache[key] is cached


# ------------------------------------------------------------------------------------------ small hand-made rigs
def hand_job(positions, joints, weights, motions, parents, rest_heads, frames=1):
    """A job whose joints sit at ``rest_heads`` (J, 3) with identity rotation; ``motions`` (F, J, 4, 4) are the
    joints' moves from rest (so skin matrices = motions, bind = rest world)."""
    rest = np.eye(4)[None].repeat(len(rest_heads), 0)
    rest[:, :3, 3] = rest_heads
    motions = np.asarray(motions, dtype=np.float64)
    return SkinningJob(
        positions=np.asarray(positions, dtype=np.float64),
        normals=None,
        tangents=None,
        joints=np.asarray(joints),
        weights=np.asarray(weights, dtype=np.float64),
        skin_matrices=motions,
        joint_globals=motions @ rest,
        joint_parents=np.asarray(parents),
        rest_globals=rest,
    )


def translation(x, y, z):
    m = np.eye(4)
    m[:3, 3] = [x, y, z]
    return m


def test_pull_back_along_the_perpendicular_to_exactly_the_rest_distance():
    """Joint 0 at the origin with child joint 1 at (0, 2, 0): segment 0 runs up the y axis.  Joint 2 (its own
    root) slides by -0.5 x and carries 40% of two vertices at distance 1 either side of the segment: the one at
    +x comes in to 0.8 (untouched), the one at -x goes out to 1.2 and is pulled back to 1.0, along -x."""
    positions = [[1.0, 1.0, 0.0], [-1.0, 1.0, 0.0], [0.0, 5.0, 0.0]]
    joints = [[0, 2], [0, 2], [1, 0]]
    weights = [[0.6, 0.4], [0.6, 0.4], [0.0, 0.0]]  # the third vertex has no weight: it never moves
    motions = np.stack([np.eye(4), np.eye(4), translation(-0.5, 0.0, 0.0)])[None]
    job = hand_job(positions, joints, weights, motions, [-1, 0, -1], [[0, 0, 0], [0, 2, 0], [0, 0, 0]])
    dqs = method("dqs").deform(job).positions[0]
    np.testing.assert_allclose(dqs[:2], [[0.8, 1.0, 0.0], [-1.2, 1.0, 0.0]], atol=1e-12)
    result = method("bulgefree").deform(job)
    free = result.positions[0]
    np.testing.assert_array_equal(free[0], dqs[0])
    np.testing.assert_allclose(free[1], [-1.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(free[2], [0.0, 5.0, 0.0])
    assert result.stats["pulled_vertices"] == 1
    assert result.stats["max_pull"] == pytest.approx(0.2)
    half = method("bulgefree").deform(job, strength=0.5).positions[0]
    np.testing.assert_allclose(half[1], [-1.1, 1.0, 0.0], atol=1e-12)


def test_animated_morph_targets_are_kept():
    """A morph moves the vertex at -x out to distance 1.3 (frame 1 only); joint 2 then drags it out to 1.5:
    it is pulled back to 1.3, where its morphed self sits, not to its unmorphed 1.0."""
    bind = np.array([[1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]])
    morphed = np.stack([bind, bind + [[0.0, 0.0, 0.0], [-0.3, 0.0, 0.0]]])  # (F, N, 3)
    still = np.stack([np.eye(4)] * 3)
    moved = np.stack([np.eye(4), np.eye(4), translation(-0.5, 0.0, 0.0)])
    job = hand_job(
        morphed,
        [[0, 2], [0, 2]],
        [[0.6, 0.4], [0.6, 0.4]],
        np.stack([still, moved]),
        [-1, 0, -1],
        [[0, 0, 0], [0, 2, 0], [0, 0, 0]],
    )
    job.rest_positions = bind
    free = method("bulgefree").deform(job).positions
    np.testing.assert_allclose(free[0], bind, atol=1e-12)  # frame 0: no morph, no motion
    np.testing.assert_allclose(free[1], [[0.8, 1.0, 0.0], [-1.3, 1.0, 0.0]], atol=1e-12)


def test_a_vertex_without_weight_stays_at_its_bind_position():
    """Joint 0 turns 90° about z, its segment now runs along -x: the unweighted vertex at (1, 1, 0), left in
    place as DQS leaves it, is farther from that segment than at rest but is not pulled."""
    turn = np.eye(4)
    turn[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]
    job = hand_job(
        [[1.0, 1.0, 0.0], [1.0, 1.0, 0.0]],
        [[0, 1], [0, 1]],
        [[0.0, 0.0], [1.0, 0.0]],
        np.stack([turn, turn])[None],
        [-1, 0],
        [[0, 0, 0], [0, 2, 0]],
    )
    free = method("bulgefree").deform(job).positions[0]
    np.testing.assert_array_equal(free[0], [1.0, 1.0, 0.0])
    np.testing.assert_allclose(free[1], [-1.0, 1.0, 0.0], atol=1e-12)  # the weighted one turns rigidly


def test_a_uniformly_scaled_limb_is_not_flattened_back():
    """Scaling joint 0 by 2 doubles every distance: the target distance scales with it, nothing is pulled."""
    positions = [[1.0, 1.0, 0.0], [-1.0, 0.5, 0.0], [0.0, 1.5, 1.0]]
    joints = [[0, 1]] * 3
    weights = [[1.0, 0.0]] * 3
    scaled = np.diag([2.0, 2.0, 2.0, 1.0])
    job = hand_job(positions, joints, weights, np.stack([scaled, scaled])[None], [-1, 0], [[0, 0, 0], [0, 2, 0]])
    dqs = method("dqs").deform(job)
    free = method("bulgefree").deform(job)
    np.testing.assert_allclose(dqs.positions[0], 2 * np.asarray(positions), atol=1e-12)
    np.testing.assert_array_equal(free.positions, dqs.positions)
    assert free.stats["pulled_vertices"] == 0


def test_a_leaf_joint_gets_a_segment_along_its_limb_axis():
    """Joint 1 (a leaf at (0, 2, 0)) owns the vertices up to y = 3: its segment runs 1 along +y.  Turned 90°
    about z it points along -x; a vertex 0.5 from it at rest, dragged farther by joint 2, lands 0.5 from it."""
    turn = np.eye(4)
    turn[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]
    about_head = translation(0.0, 2.0, 0.0) @ turn @ translation(0.0, -2.0, 0.0)  # skin matrix: turn about it
    positions = [[0.5, 2.8, 0.0], [0.0, 3.0, 0.2], [0.2, 2.5, 0.0]]
    joints = [[1, 2], [1, 0], [1, 0]]
    weights = [[0.7, 0.3], [1.0, 0.0], [1.0, 0.0]]
    motions = np.stack([np.eye(4), about_head, translation(0.0, 1.0, 0.0)])[None]
    job = hand_job(positions, joints, weights, motions, [-1, 0, -1], [[0, 0, 0], [0, 2, 0], [0, 0, 0]])
    leg = np.array([[[0.0, 2.0, 0.0], [-1.0, 2.0, 0.0]]])
    dqs = method("dqs").deform(job).positions[0]
    assert distance_to_segments(dqs[:1], leg)[0] > 0.6
    free = method("bulgefree").deform(job).positions[0]
    assert distance_to_segments(free[:1], leg)[0] == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_array_equal(free[1:], dqs[1:])


def test_a_joint_with_two_children_gives_each_vertex_its_nearest_segment():
    """A pelvis at the origin with legs to (±1, -2, 0): a vertex beside the right leg belongs to that segment."""
    rest = np.array([[1.5, -1.0, 0.2], [-1.5, -1.0, 0.2]])
    job = hand_job(
        rest,
        [[0, 1]] * 2,
        [[1.0, 0.0]] * 2,
        np.eye(4)[None, None].repeat(3, 1),
        [-1, 0, 0],
        [[0, 0, 0], [1, -2, 0], [-1, -2, 0]],
    )
    joints, weights = np.asarray(job.joints), np.asarray(job.weights)
    bones = dqtool_bulgefree.RestBones(job, joints, weights, "+y")
    for vertex, (child, leg_end) in enumerate(((1, [1.0, -2.0, 0.0]), (2, [-1.0, -2.0, 0.0]))):
        np.testing.assert_array_equal(bones.ends[bones.segment[vertex]], leg_end)
        assert bones.child[bones.segment[vertex]] == child


def test_options_are_checked():
    job, _ = cylinder_job(times=[1.0])
    with pytest.raises(UsageError, match="between 0 and 1"):
        method("bulgefree").deform(job, strength=1.5)
    with pytest.raises(UsageError, match="does not take"):
        method("bulgefree").deform(job, polynomial="paper")
    with pytest.raises(UsageError, match="axis"):
        method("bulgefree").deform(job, axis="+w")


# --------------------------------------------------------------------------------------------------- the CLI
@pytest.fixture
def run_cli():
    """Run ``dqtool ARGS`` in-process; returns (exit code, stdout, stderr)."""
    from click.testing import CliRunner

    from dqtool.cli.main import cli

    def run(*args):
        result = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
        return result.exit_code, result.stdout, result.stderr

    return run


def test_methods_lists_it_from_its_plugin(run_cli):
    code, out, _ = run_cli("methods", "--format", "json")
    assert code == 0
    (entry,) = [m for m in json.loads(out) if m["name"] == "bulgefree"]
    assert entry["plugin"] == "dqtool-bulgefree"
    assert [p["name"] for p in entry["parameters"]] == ["strength", "axis"]
    assert all(p["help"] for p in entry["parameters"])


def test_pose_with_bulgefree_from_the_command_line(run_cli, tmp_path):
    from dqtool.io.gltf import write_gltf

    asset_path = tmp_path / "cylinder.glb"
    write_gltf(bent_cylinder(radius=RADIUS), asset_path)
    out = tmp_path / "posed.npy"
    code, _, err = run_cli("pose", asset_path, "--time", "1", "--method", "bulgefree", "--strength", "0.5", "-o", out)
    assert code == 0, err
    job, _ = cylinder_job(times=[1.0])
    expected = method("bulgefree").deform(job, strength=0.5).positions[0]
    np.testing.assert_allclose(np.load(out), expected, atol=1e-5)  # .npy holds float32
