"""Tests for the built-in template rigs (dqtool/individualize/templates.py, ``dqtool template``) and the Mixamo-named
fixture built with the same generator (fixtures/mixamo.py)."""

from __future__ import annotations

import copy
import functools

import numpy as np
import pytest
from gltf_validator import validate_many, validator_available

from dqtool import animation as anim
from dqtool.cli import template as template_command
from dqtool.individualize import templates
from dqtool.individualize.templates import skeleton_positions
from dqtool.io.files import load, save
from dqtool.model import hierarchy_depth
from dqtool.rig.validate import validate
from fixtures.mixamo import CENTIMETRES, REST_ARM_DROP_DEG, STOCKY, mixamo_character, mixamo_skeleton

needs_validator = pytest.mark.skipif(not validator_available(), reason="node or gltf-validator not installed")

NAMES = ("human", "arm", "leg", "mixamo")
HUMAN_JOINTS = {
    "pelvis",
    "spine",
    "chest",
    "neck",
    "head",
    "head_end",
    *(
        f"{j}_{s}"
        for s in "lr"
        for j in ("clavicle", "shoulder", "elbow", "wrist", "hand_end", "hip", "knee", "ankle", "foot", "toe_end")
    ),
}


@functools.cache
def built(name: str):
    return mixamo_character() if name == "mixamo" else getattr(templates, name)()  # not TEMPLATES: a test patches it


def asset_of(name: str):
    return copy.deepcopy(built(name))


def primitive_of(asset):
    return asset.meshes[asset.instances[0].mesh].primitives[0]


def edge_counts(triangles: np.ndarray) -> np.ndarray:
    pairs = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    return np.unique(pairs[:, 0] * (triangles.max() + 1) + pairs[:, 1], return_counts=True)[1]


def signed_volume(positions: np.ndarray, triangles: np.ndarray) -> float:
    p = positions.astype(np.float64)[triangles]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)


# --- girths: a tape round the loop of a plane section that winds round the bone --------------------------------------


def section(positions: np.ndarray, triangles: np.ndarray, origin: np.ndarray, normal: np.ndarray):
    """The plane's cut: oriented segments ``(S, 2, 3)`` and each segment's loop label ``(S,)``."""
    normal = normal / np.linalg.norm(normal)
    above = (positions - origin) @ normal >= 0
    side = above[triangles]
    cut = triangles[side.any(axis=1) & ~side.all(axis=1)]
    side = above[cut]
    rows = np.arange(len(cut))
    lone = np.where(side.sum(axis=1) == 1, np.argmax(side, axis=1), np.argmin(side, axis=1))
    a, b, c = cut[rows, lone], cut[rows, (lone + 1) % 3], cut[rows, (lone + 2) % 3]

    def crossing(u, v):
        du, dv = (positions[u] - origin) @ normal, (positions[v] - origin) @ normal
        return positions[u] + (du / (du - dv))[:, None] * (positions[v] - positions[u])

    ends = np.stack([crossing(a, b), crossing(a, c)], axis=1)
    ends = np.where(above[a][:, None, None], ends, ends[:, ::-1])  # every segment runs the same way round
    span = len(positions)
    keys = np.stack([np.minimum(a, b) * span + np.maximum(a, b), np.minimum(a, c) * span + np.maximum(a, c)], 1)
    node = np.unique(keys, return_inverse=True)[1].reshape(-1, 2)
    label = np.arange(node.max() + 1)
    while True:  # connected components by min-label propagation with pointer jumping
        low = np.minimum(label[node[:, 0]], label[node[:, 1]])
        new = label.copy()
        np.minimum.at(new, node[:, 0], low)
        np.minimum.at(new, node[:, 1], low)
        new = new[new]
        if np.array_equal(new, label):
            return ends, label[node[:, 0]]
        label = new


def girth(asset, origin: np.ndarray, normal: np.ndarray) -> tuple[float, float, int]:
    """(perimeter of the loops winding round ``origin``, their farthest point from it, how many loops wind)."""
    primitive = primitive_of(asset)
    positions = primitive.positions.astype(np.float64)
    ends, loop = section(positions, primitive.triangles(), origin, normal)
    n = normal / np.linalg.norm(normal)
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    flat = np.stack([(ends - origin) @ u, (ends - origin) @ np.cross(n, u)], axis=-1)
    turn = np.arctan2(flat[:, 1, 1], flat[:, 1, 0]) - np.arctan2(flat[:, 0, 1], flat[:, 0, 0])
    winding = np.bincount(loop, weights=(turn + np.pi) % (2 * np.pi) - np.pi) / (2 * np.pi)
    round_bone = (np.abs(np.round(winding)) >= 1)[loop]
    perimeter = np.linalg.norm(ends[round_bone, 1] - ends[round_bone, 0], axis=1).sum()
    reach = np.linalg.norm(flat[round_bone], axis=-1).max(initial=0.0)
    return float(perimeter), float(reach), int((np.abs(np.round(winding)) >= 1).sum())


def joint_positions(asset) -> dict[str, np.ndarray]:
    world = anim.rest_global_matrices(asset)
    return {name: world[i, :3, 3] for i, name in enumerate(asset.nodes.names)}


# --- the mesh --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_mesh_is_closed_watertight_outward_and_clean(name):
    primitive = primitive_of(built(name))
    triangles = primitive.triangles()
    assert len(built(name).meshes) == 1 and len(built(name).meshes[0].primitives) == 1
    assert np.all(edge_counts(triangles) == 2)  # closed and manifold along every edge
    edges = len(edge_counts(triangles))
    assert primitive.vertex_count - edges + len(triangles) == 2  # Euler characteristic: one closed sphere-like shell
    assert signed_volume(primitive.positions, triangles) > 0
    corners = primitive.positions.astype(np.float64)[triangles]
    face_normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    scale = np.ptp(primitive.positions, axis=0).max()
    assert np.linalg.norm(face_normals, axis=1).min() > 1e-9 * scale**2  # no degenerate triangle
    np.testing.assert_allclose(np.linalg.norm(primitive.normals, axis=1), 1.0, atol=1e-5)
    vertex_normals = primitive.normals[triangles].mean(axis=1)
    agreeing = np.einsum("ij,ij->i", face_normals, vertex_normals) > 0
    assert agreeing.all()  # the stored normals point out, as the winding does


def test_vertex_counts_are_in_the_target_range():
    assert 15_000 <= primitive_of(built("human")).vertex_count <= 60_000
    for limb in ("arm", "leg"):
        assert 3_000 <= primitive_of(built(limb)).vertex_count < primitive_of(built("human")).vertex_count


@pytest.mark.parametrize("name", NAMES)
def test_weights_and_uvs(name):
    primitive = primitive_of(built(name))
    assert primitive.weights.shape[1] == 4 and primitive.max_influences <= 4
    assert primitive.weights.min() >= 0
    np.testing.assert_allclose(primitive.weights.sum(axis=1), 1.0, atol=1e-6)
    assert np.all(primitive.joints[primitive.weights == 0] == 0)
    assert primitive.joints.max() < len(built(name).skins[0].joints)
    (uv,) = primitive.texcoords
    assert uv.shape == (primitive.vertex_count, 2) and uv.min() >= 0 and uv.max() <= 1
    assert np.ptp(uv, axis=0).min() > 0.99  # a projection over the whole body, not a constant


# --- the skeleton ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, joints", [("human", HUMAN_JOINTS), ("arm", set(templates.ARM_CHAIN)), ("leg", set(templates.LEG_CHAIN))]
)
def test_joint_names_depth_order_and_bind_pose(name, joints):
    asset = built(name)
    skin = asset.skins[0]
    assert set(skin.joint_names(asset.nodes)) == joints and len(skin.joints) == len(joints)
    depth = hierarchy_depth(skin.joint_parents(asset.nodes))
    assert depth[0] == 0 and np.all(np.diff(depth) >= 0)
    world = anim.rest_global_matrices(asset)[skin.joints]
    np.testing.assert_allclose(world @ skin.inverse_bind, np.broadcast_to(np.eye(4), world.shape), atol=1e-9)
    parents = skin.joint_parents(asset.nodes)
    for joint in range(len(parents)):
        children = np.flatnonzero(parents == joint)
        if len(children):  # local +Y points at the child (the mean of the children's directions)
            spans = world[children, :3, 3] - world[joint, :3, 3]
            mean = (spans / np.linalg.norm(spans, axis=1, keepdims=True)).mean(axis=0)
            np.testing.assert_allclose(world[joint, :3, 1], mean / np.linalg.norm(mean), atol=1e-9)


def test_human_hierarchy():
    asset = built("human")
    names = asset.skins[0].joint_names(asset.nodes)
    parents = asset.skins[0].joint_parents(asset.nodes)
    assert {n: (names[p] if p >= 0 else None) for n, p in zip(names, parents)} == templates.HUMAN_PARENTS
    assert templates.HUMAN_PARENTS["hand_end_l"] == "wrist_l" and templates.HUMAN_PARENTS["clavicle_r"] == "chest"


@pytest.mark.parametrize("name", ("arm", "leg"))  # the human: test_cli_writes_a_usd_template_that_loads_and_validates
def test_templates_validate_clean(name):
    report = validate(built(name))
    assert not report.has_errors, [f.message for f in report.findings]
    assert not {"DQ003", "DQ005", "DQ010", "DQ011"} & {f.code for f in report.findings}


def test_human_joints_sit_at_the_ansur_landmarks():
    p, at = templates.ADULT, joint_positions(built("human"))
    assert p.stature == pytest.approx((1755.0 + 1626.0) / 2000)
    assert at["head_end"][1] == pytest.approx(p.stature)
    assert at["knee_l"][1] == pytest.approx(p.kneeheightmidpatella)
    assert at["ankle_l"][1] == pytest.approx(p.lateralmalleolusheight)
    assert at["pelvis"][1] == pytest.approx(at["hip_l"][1])
    assert p.trochanterionheight - 0.03 < at["hip_l"][1] < p.trochanterionheight
    assert np.linalg.norm(at["elbow_l"] - at["shoulder_l"]) == pytest.approx(p.acromionradialelength)
    assert np.linalg.norm(at["wrist_l"] - at["elbow_l"]) == pytest.approx(p.radialestylionlength)
    assert np.linalg.norm(at["hand_end_l"] - at["wrist_l"]) == pytest.approx(p.handlength)
    assert at["shoulder_l"][0] > 0 and at["hip_l"][0] > 0 and at["toe_end_l"][2] > at["ankle_l"][2]  # left +X, +Z ahead
    np.testing.assert_allclose(at["knee_r"], at["knee_l"] * [-1, 1, 1])
    arm = at["elbow_l"] - at["shoulder_l"]
    assert np.degrees(np.arctan2(-arm[1], arm[0])) == pytest.approx(templates.ARM_DROP_DEG)


def test_limb_templates_are_the_human_limbs():
    human = joint_positions(built("human"))
    for limb, chain in (("arm", templates.ARM_CHAIN), ("leg", templates.LEG_CHAIN)):
        at = joint_positions(built(limb))
        for joint in chain:
            np.testing.assert_allclose(at[joint], human[joint], atol=1e-12)


# --- sizes -----------------------------------------------------------------------------------------------------------


def test_stature_and_soles():
    positions = primitive_of(built("human")).positions
    assert np.ptp(positions[:, 1]) == pytest.approx(templates.ADULT.stature, rel=0.01)
    assert abs(positions[:, 1].min()) < 0.002  # soles on y = 0
    assert np.ptp(positions[:, 2]) < 0.45  # one body facing +Z, arms in the frontal plane


@pytest.mark.parametrize("site", sorted(templates.GIRTH_SITES))
def test_limb_and_neck_girths_match_ansur(site):
    joint, child, fraction, variable = templates.GIRTH_SITES[site]
    at = joint_positions(built("human"))
    origin = at[joint] + fraction * (at[child] - at[joint])
    perimeter, reach, loops = girth(built("human"), origin, at[child] - at[joint])
    target = getattr(templates.ADULT, variable)
    assert loops == 1
    assert perimeter == pytest.approx(target, rel=0.10)
    assert reach < 1.25 * target / (2 * np.pi)  # a single loop round the bone, not round a neighbour too


@pytest.mark.parametrize("fraction", (0.1, 0.15))
def test_a_tape_round_the_upper_thigh_meets_only_that_thigh(fraction):
    at = joint_positions(built("human"))
    for side in "lr":
        hip, knee = at[f"hip_{side}"], at[f"knee_{side}"]
        perimeter, reach, loops = girth(built("human"), hip + fraction * (knee - hip), knee - hip)
        radius = templates.ADULT.thighcircumference / (2 * np.pi)
        assert loops == 1 and reach < 1.15 * radius
        assert perimeter == pytest.approx(templates.ADULT.thighcircumference, rel=0.10)


@pytest.mark.parametrize("level", sorted(templates.TRUNK_GIRTHS))
def test_trunk_girths_match_ansur(level):
    height = templates.TRUNK_LEVELS[level][0] * templates.ADULT.stature
    perimeter, _, loops = girth(built("human"), np.array([0.0, height, 0.0]), np.array([0.0, 1.0, 0.0]))
    assert loops == 1
    assert perimeter == pytest.approx(getattr(templates.ADULT, templates.TRUNK_GIRTHS[level]), rel=0.10)


# --- animation -------------------------------------------------------------------------------------------------------


def bone_angle(asset, time: float, joint: str, child: str, grandchild: str) -> float:
    """Degrees between the bones joint->child and child->grandchild at ``time``."""
    names = asset.nodes.names
    world = anim.global_matrices(asset, 0, np.array([time]))[0]
    a, b, c = (world[names.index(n), :3, 3] for n in (joint, child, grandchild))
    u, v = b - a, c - b
    return float(np.degrees(np.arccos(u @ v / np.linalg.norm(u) / np.linalg.norm(v))))


def test_human_walk_moves_forward_and_loops():
    asset = built("human")
    (walk,) = asset.animations
    assert walk.name == "walk" and walk.duration == pytest.approx(1.0)
    assert {c.interpolation for c in walk.channels} == {"LINEAR"}
    pelvis = asset.nodes.names.index("pelvis")
    (travel,) = [c for c in walk.channels if c.node == pelvis and c.path == "translation"]
    assert np.all(np.diff(travel.values[:, 2]) > 0) and np.ptp(travel.values[:, 2]) == pytest.approx(1.3)
    assert 0.005 < np.ptp(travel.values[:, 1]) < 0.03  # a vertical bob
    animated = {asset.nodes.names[c.node] for c in walk.channels if c.path == "rotation"}
    assert {"hip_l", "knee_r", "ankle_l", "shoulder_r", "elbow_l", "pelvis"} <= animated
    for channel in walk.channels:
        if channel.path == "rotation":
            np.testing.assert_allclose(np.linalg.norm(channel.values, axis=1), 1.0, atol=1e-12)
            np.testing.assert_allclose(channel.values[0], channel.values[-1], atol=1e-12)  # a loop
    knee = [bone_angle(asset, t, "hip_l", "knee_l", "ankle_l") for t in (0.0, 0.5)]
    assert knee[0] > 45 and knee[1] < 10  # the swing leg bends, the stance leg is nearly straight


@pytest.mark.parametrize(
    "name, chain, peak",
    [("arm", ("shoulder_l", "elbow_l", "wrist_l"), 120.0), ("leg", ("hip_l", "knee_l", "ankle_l"), 90.0)],
)
def test_flex_bends_the_middle_joint_and_returns(name, chain, peak):
    asset = built(name)
    (flex,) = asset.animations
    assert flex.name == "flex" and {c.interpolation for c in flex.channels} == {"LINEAR"}
    angles = [bone_angle(asset, t, *chain) for t in (0.0, flex.duration / 2, flex.duration)]
    assert angles[0] == pytest.approx(0.0, abs=1e-4) and angles[2] == pytest.approx(0.0, abs=1e-4)
    assert angles[1] == pytest.approx(peak, abs=1.0)
    world = anim.global_matrices(asset, 0, np.array([flex.duration / 2]))[0]
    rest = anim.rest_global_matrices(asset)
    middle = asset.nodes.names.index(chain[1])
    assert world[middle, 2, 3] > rest[middle, 2, 3] + 0.1  # the shoulder / hip swings it forward (+Z)


# --- files -----------------------------------------------------------------------------------------------------------


@needs_validator
def test_written_templates_pass_the_khronos_validator(tmp_path):
    paths = []
    for name in NAMES:
        paths.append(tmp_path / f"{name}.glb")
        save(built(name), paths[-1])
    for path, report in zip(paths, validate_many(paths)):
        assert (path.name, report["issues"]["numErrors"], report["issues"]["numWarnings"]) == (path.name, 0, 0)


def test_the_same_bytes_on_every_run(run_cli, tmp_path):
    save(built("arm"), tmp_path / "in-process.glb")  # built earlier in this session
    code, _, stderr = run_cli("template", "arm", "-o", tmp_path / "command.glb")
    assert code == 0 and "animation 'flex' (2 s)" in stderr
    assert (tmp_path / "in-process.glb").read_bytes() == (tmp_path / "command.glb").read_bytes()


def test_cli_writes_a_usd_template_that_loads_and_validates(run_cli, tmp_path, monkeypatch):
    monkeypatch.setitem(template_command.TEMPLATES, "human", lambda: asset_of("human"))  # built once per session
    code, _, stderr = run_cli("template", "human", "-o", tmp_path / "human.usda")
    assert code == 0, stderr
    assert stderr.strip() == (
        f"{tmp_path / 'human.usda'}: template human: {primitive_of(built('human')).vertex_count} "
        f"vertices, {len(primitive_of(built('human')).triangles())} triangles, 26 joints, "
        "animation 'walk' (1 s)"
    )
    back = load(tmp_path / "human.usda")
    report = validate(back)
    assert not report.has_errors and not {"DQ003", "DQ005", "DQ010"} & {f.code for f in report.findings}
    assert primitive_of(back).vertex_count == primitive_of(built("human")).vertex_count
    assert [a.name for a in back.animations] == ["walk"]


def test_cli_no_animation(run_cli, tmp_path):
    code, _, stderr = run_cli("template", "leg", "-o", tmp_path / "leg.gltf", "--no-animation")
    assert code == 0 and stderr.strip().endswith("5 joints, no animation")
    back = load(tmp_path / "leg.gltf")
    assert back.animations == [] and (tmp_path / "leg.bin").is_file()
    assert primitive_of(back).vertex_count == primitive_of(built("leg")).vertex_count


@pytest.mark.parametrize(
    "args",
    [
        ("template", "torso", "-o", "x.glb"),
        ("template", "arm", "-o", "x.obj"),
        ("template", "arm", "-o", "missing/x.glb"),
        ("template", "arm"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(run_cli, tmp_path, monkeypatch, args):
    monkeypatch.chdir(tmp_path)
    code, _, stderr = run_cli(*args)
    assert code == 2 and len(stderr.strip().splitlines()) == 1 and stderr.startswith("dqtool: ")
    assert not list(tmp_path.iterdir())


# --- the Mixamo-named fixture ----------------------------------------------------------------------------------------


def test_mixamo_fixture_validates_but_for_its_bind_pose():
    report = validate(built("mixamo"))
    assert not report.has_errors, [f.message for f in report.findings if f.severity.value == "error"]
    codes = {f.code for f in report.findings}
    assert not {"DQ003", "DQ005", "DQ010"} & codes
    assert "DQ011" in codes  # the T-pose bind differs from the A-pose rest, as in many real exports


def test_mixamo_fixture_layout():
    asset = built("mixamo")
    nodes, skin = asset.nodes, asset.skins[0]
    names = skin.joint_names(nodes)
    assert nodes.names[0] == "Armature" and "Armature" not in names
    np.testing.assert_allclose(nodes.scale[0], 0.01)
    assert names[0] == "mixamorig:Hips" and len(names) == 49
    depth = hierarchy_depth(skin.joint_parents(nodes))
    assert np.all(np.diff(depth) >= 0)
    parent = {names[j]: names[p] for j, p in enumerate(skin.joint_parents(nodes)) if p >= 0}
    for child, expected in [
        ("Spine2", "Spine1"),
        ("LeftShoulder", "Spine2"),
        ("LeftHandMiddle4", "LeftHandMiddle3"),
        ("LeftHandIndex1", "LeftHand"),
        ("RightHandThumb1", "RightHand"),
        ("LeftToe_End", "LeftToeBase"),
        ("RightUpLeg", "Hips"),
        ("HeadTop_End", "Head"),
    ]:
        assert parent["mixamorig:" + child] == "mixamorig:" + expected
    positions = primitive_of(asset).positions
    assert np.ptp(positions[:, 1]) == pytest.approx(STOCKY.stature * CENTIMETRES, rel=0.01)  # centimetres
    assert STOCKY.stature == pytest.approx(1.65)
    assert STOCKY.thighcircumference > 1.1 * templates.ADULT.thighcircumference


def test_mixamo_fixture_binds_in_a_t_pose_and_rests_in_an_a_pose():
    asset = built("mixamo")
    skin, names = asset.skins[0], asset.skins[0].joint_names(asset.nodes)
    bind = np.linalg.inv(skin.inverse_bind)[:, :3, 3]  # joint positions in the Armature's centimetres
    rest = anim.rest_global_matrices(asset)[skin.joints, :3, 3]
    shoulder, hand = names.index("mixamorig:LeftArm"), names.index("mixamorig:LeftHand")
    assert bind[hand, 1] == pytest.approx(bind[shoulder, 1])  # arms horizontal
    drop = rest[shoulder] - rest[hand]
    assert np.degrees(np.arctan2(drop[1], -drop[0])) == pytest.approx(REST_ARM_DROP_DEG, abs=1e-6)
    hips = names.index("mixamorig:Hips")
    np.testing.assert_allclose(rest[hips], bind[hips] / CENTIMETRES, atol=1e-12)  # the body stays where it was bound
    (walk,) = asset.animations
    (travel,) = [c for c in walk.channels if c.node == skin.joints[hips] and c.path == "translation"]
    assert np.ptp(travel.values[:, 2]) == pytest.approx(130.0)  # root motion in centimetres


def test_mixamo_prefix_is_optional():
    plain = mixamo_skeleton(skeleton_positions(STOCKY, arm_drop_deg=0.0), prefix="")
    prefixed = built("mixamo").skins[0].joint_names(built("mixamo").nodes)
    assert plain.names == [name.removeprefix("mixamorig:") for name in prefixed]
