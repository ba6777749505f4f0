"""DQ011 (bind pose vs rest pose) measures the move and the model size in one space: world, rest pose, metres.
Every expected figure is computed here from the file's own numbers, not by the rule's code:
a vertex's move is ``|(G_j · IBM_j - R) · v|`` over the bind positions ``v`` joint ``j`` weights, with ``R`` the rest
skin matrix of a joint known to sit in its bind pose; the model size is the diagonal of the box of the vertices
skinned linearly with the rest pose.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import SHARED_ASSETS

from dqtool.animation import rest_global_matrices
from dqtool.model import Nodes
from dqtool.rig.validate import validate
from fixtures.rigs import bent_cylinder

ROBOT = SHARED_ASSETS / "gltf" / "RobotExpressive" / "RobotExpressive.glb"


def rest_skin_matrices(asset, skin=0) -> np.ndarray:
    """``(J, 4, 4)`` each joint's world rest transform times its inverse bind matrix."""
    s = asset.skins[skin]
    return rest_global_matrices(asset)[s.joints] @ np.asarray(s.inverse_bind, np.float64)


def world_rest_size(asset) -> float:
    """Diagonal of the box of every skinned vertex, skinned linearly with the rest pose (world space)."""
    points = []
    for instance in asset.skinned_instances():
        matrices = rest_skin_matrices(asset, instance.skin)
        for primitive in asset.meshes[instance.mesh].primitives:
            v = np.c_[np.asarray(primitive.positions, np.float64), np.ones(primitive.vertex_count)]
            w = np.asarray(primitive.weights, np.float64)
            skinned = sum(
                w[:, k, None] * np.einsum("nab,nb->na", matrices[primitive.joints[:, k]], v) for k in range(w.shape[1])
            )
            points.append(skinned[:, :3] / w.sum(axis=1, keepdims=True))
    points = np.concatenate(points)
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def largest_move(asset, joint: int, reference: np.ndarray, skin=0) -> float:
    """The largest world move at rest of the bind positions joint ``joint`` weights, against ``reference`` (of its
    own bind position when it weights none)."""
    difference = rest_skin_matrices(asset, skin)[joint] - reference
    head = np.linalg.inv(asset.skins[skin].inverse_bind[joint]) @ [0.0, 0.0, 0.0, 1.0]
    moves = []
    for instance in asset.skinned_instances():
        if instance.skin != skin:
            continue
        for primitive in asset.meshes[instance.mesh].primitives:
            weighted = ((primitive.joints == joint) & (primitive.weights > 0)).any(axis=1)
            v = np.c_[np.asarray(primitive.positions, np.float64)[weighted], np.ones(int(weighted.sum()))]
            if weighted.any():
                moves.append(float(np.linalg.norm((v @ difference.T)[:, :3], axis=1).max()))
    return max(moves) if moves else float(np.linalg.norm((difference @ head)[:3]))


def dq011(asset):
    return {f.joint: f for f in validate(asset, select="DQ011").findings if f.skin == 0}


def under_scaled_armature(asset, scale: float):
    """The rig with a new root ``Armature`` of uniform ``scale`` above its joints; mesh and inverse binds as they
    were (so every rest skin matrix becomes that scale: bind space is not world space)."""
    out = copy.deepcopy(asset)
    nodes = out.nodes
    parents = np.where(nodes.parents >= 0, nodes.parents + 1, -1)
    joints = out.skins[0].joints
    parents[joints[nodes.parents[joints] < 0]] = 0  # the skeleton's root hangs under the Armature (new node 0)
    out.nodes = Nodes(
        ["Armature"] + nodes.names,
        np.concatenate([[-1], parents]),
        np.vstack([np.zeros(3), nodes.translation]),
        np.vstack([[0, 0, 0, 1.0], nodes.rotation]),
        np.vstack([np.full(3, scale), nodes.scale]),
        extras=[{}] + list(nodes.extras),
    )
    for skin in out.skins:
        skin.joints = skin.joints + 1
        skin.skeleton = None if skin.skeleton is None else skin.skeleton + 1
    for instance in out.instances:
        instance.node += 1
    for animation in out.animations:
        for channel in animation.channels:
            channel.node += 1
    out.scene_roots = [0] + [r + 1 for r in out.scene_roots if r + 1 not in out.skins[0].joints]
    return out


def with_rest_turned(asset, joint_name: str, degrees: float):
    """The rig with one joint's rest rotation turned ``degrees`` about z (its inverse bind matrix untouched)."""
    out = copy.deepcopy(asset)
    node = out.nodes.names.index(joint_name)
    half = np.radians(degrees) / 2
    turn = np.array([0.0, 0.0, np.sin(half), np.cos(half)])
    x1, y1, z1, w1 = out.nodes.rotation[node]
    x2, y2, z2, w2 = turn
    out.nodes.rotation[node] = [
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    ]
    return out


@pytest.mark.parametrize("scale", [1.0, 100.0, 0.01])
def test_a_scaled_armature_gives_the_same_share_as_the_unscaled_rig(scale):
    """A 20 degree rest/bind difference at the elbow of the bent cylinder: the same share of the model size
    whatever scale the Armature carries, and the move in metres scales with it."""
    rig = with_rest_turned(under_scaled_armature(bent_cylinder(rings=16, segments=8), scale), "elbow", 20.0)
    findings = dq011(rig)
    elbow = rig.skins[0].joints.tolist().index(rig.nodes.names.index("elbow"))
    tip = rig.skins[0].joints.tolist().index(rig.nodes.names.index("tip"))
    assert set(findings) == {elbow, tip}  # the tip weights nothing: its own rest position moved with the elbow
    root = rig.nodes.names.index("root")
    reference = rest_skin_matrices(rig)[rig.skins[0].joints.tolist().index(root)]
    np.testing.assert_allclose(reference[:3, :3], scale * np.eye(3), atol=1e-9 * scale)
    move, size = largest_move(rig, elbow, reference), world_rest_size(rig)
    finding = findings[elbow]
    assert finding.data["deviation_share"] == pytest.approx(move / size, rel=1e-9)
    assert finding.data["deviation_m"] == pytest.approx(move, rel=1e-9)
    assert finding.data["model_size_m"] == pytest.approx(size, rel=1e-9)
    # the elbow sits at the middle of an 8 m cylinder: turning it 20 degrees moves the far end by about
    # 2 * 4 m * sin 10 = 1.4 m (times the scale), of a box diagonal near 8.7 m: some 16%
    assert finding.data["deviation_m"] == pytest.approx(scale * 1.4, rel=0.05)
    assert 0.12 < finding.data["deviation_share"] < 0.2
    assert findings[tip].data["deviation_m"] == pytest.approx(largest_move(rig, tip, reference), rel=1e-9)
    assert "moves itself (it weights no vertex)" in findings[tip].message
    assert (
        f"by up to {move:.3g} m, {move / size:.1%} of the model size, {size:.3g} m; world space, rest pose)"
        in finding.message
    )


def test_the_share_does_not_depend_on_the_armature_scale():
    shares = [
        dq011(with_rest_turned(under_scaled_armature(bent_cylinder(rings=16, segments=8), scale), "elbow", 20.0))
        for scale in (1.0, 100.0)
    ]
    assert shares[0].keys() == shares[1].keys() and len(shares[0]) == 2
    for a, b in zip(shares[0].values(), shares[1].values()):
        assert a.data["deviation_share"] == pytest.approx(b.data["deviation_share"], rel=1e-6)
        assert b.data["deviation_m"] == pytest.approx(100 * a.data["deviation_m"], rel=1e-6)


def test_the_skinned_mesh_nodes_own_scale_changes_nothing():
    """glTF skins ignore the skinned mesh node's transform: scaling it by 100 leaves the verdict as it was."""
    rig = with_rest_turned(bent_cylinder(rings=16, segments=8), "elbow", 20.0)
    scaled = copy.deepcopy(rig)
    scaled.nodes.scale[scaled.instances[0].node] = 100.0
    a, b = dq011(rig), dq011(scaled)
    assert len(a) == 2 and [f.message for f in a.values()] == [f.message for f in b.values()]


def test_a_rig_whose_bind_pose_is_its_rest_pose_has_no_finding_at_any_armature_scale():
    for scale in (1.0, 100.0, 0.01):
        assert dq011(under_scaled_armature(bent_cylinder(rings=16, segments=8), scale)) == {}


def test_the_mixamo_fixture_reports_its_lowered_arms_in_metres():
    """Centimetres under a 0.01 Armature, bound in a T-pose, resting with the arms 40 degrees lower: the arm joints
    move their vertices by tens of centimetres, a share of the 1.6 m figure (not of 160 bind-space units)."""
    from fixtures.mixamo import mixamo_character

    asset = mixamo_character()
    findings = dq011(asset)
    names = [asset.nodes.names[int(n)] for n in asset.skins[0].joints]
    hips = names.index("mixamorig:Hips")
    reference = rest_skin_matrices(asset)[hips]
    np.testing.assert_allclose(reference[:3, :3], 0.01 * np.eye(3), atol=1e-12)
    size = world_rest_size(asset)
    assert 1.5 < size < 2.5  # metres: a 1.65 m character with its arms out
    arm = names.index("mixamorig:LeftForeArm")
    assert arm in findings and names.index("mixamorig:Spine") not in findings
    for joint, finding in findings.items():
        assert finding.data["deviation_share"] == pytest.approx(largest_move(asset, joint, reference) / size, rel=1e-9)
        assert "m; world space, rest pose)" in finding.message
    assert 0.1 < findings[arm].data["deviation_m"] < 1.0
    assert 0.05 < findings[arm].data["deviation_share"] < 0.6


@pytest.mark.skipif(not ROBOT.exists(), reason=f"{ROBOT} is not among the shared assets")
def test_robot_expressive_reports_its_bind_rest_difference_in_world_space():
    """RobotExpressive's joints carry a scale of 100 that its inverse bind matrices do not: in bind space its share
    came out in the thousands of percent; in world space it is the tens of percent the pose difference is."""
    from dqtool.io.files import load

    asset = load(ROBOT)
    size = world_rest_size(asset)
    bound_findings = [f for f in validate(asset, select="DQ011").findings if "moves its vertices" in f.message]
    assert bound_findings
    for finding in bound_findings:
        skin = finding.skin
        matrices = rest_skin_matrices(asset, skin)
        # the reference: the rest skin matrix the most weighted joints of this skin share exactly (to 1e-6)
        weighted = np.unique(
            np.concatenate(
                [
                    p.joints[p.weights > 0]
                    for i in asset.skinned_instances()
                    if i.skin == skin
                    for p in asset.meshes[i.mesh].primitives
                ]
            )
        )
        agree = [
            sum(np.allclose(matrices[j], matrices[k], atol=1e-6 * np.abs(matrices[k]).max()) for j in weighted)
            for k in weighted
        ]
        reference = matrices[weighted[int(np.argmax(agree))]]
        expected = largest_move(asset, finding.joint, reference, skin) / size
        assert finding.data["deviation_share"] == pytest.approx(expected, rel=1e-6)
        assert finding.data["deviation_share"] < 1.0
