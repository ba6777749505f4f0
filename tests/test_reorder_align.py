"""``reorder`` and ``align``: they repair what validate reports without moving a vertex, at every key time, and their
output written as glTF passes the Khronos validator with materials and extras kept."""

from __future__ import annotations

import copy
from functools import cache

import numpy as np
import pytest
from broken_rigs import shuffled_joints, unaligned_axis
from conftest import GLTF_ASSETS, USD_ASSETS
from gltf_validator import errors, validate_many, validator_available

from dqtool.animation import global_matrices, skin_matrices
from dqtool.errors import UsageError
from dqtool.io.files import load
from dqtool.io.gltf import read_gltf, write_gltf
from dqtool.model import model_size
from dqtool.rig.align import align, joint_corrections
from dqtool.rig.reorder import joint_permutation, permute_joints, plan_reorder, reorder
from dqtool.rig.rules import all_rules
from dqtool.rig.validate import validate as validate_with_registry
from dqtool.skinning.pipeline import pose_asset
from fixtures.rigs import bent_cylinder, random_rig, simple_arm

BUILTIN = {rule.code: rule for rule in all_rules()}
TOLERANCE = 1e-5  # of the model size


def validate(asset, **options):
    return validate_with_registry(asset, rules=BUILTIN, **options)


@cache
def shared(stem: str):
    return load(next(p for p in GLTF_ASSETS if p.stem == stem))


def key_times(asset, animation_index) -> np.ndarray:
    """``(T,)`` every key time of the animation (``[0]`` for the rest pose)."""
    if animation_index is None:
        return np.zeros(1)
    return np.unique(np.concatenate([c.times for c in asset.animations[animation_index].channels]))


def lbs_positions(asset, animation_index, times) -> np.ndarray:
    """``(F, V, 3)`` linear-blend positions of every skinned primitive (node order, then primitive order).

    Node transforms are composed once for all skins; each skin's matrices are ``G · IBM`` as in
    :func:`dqtool.animation.skin_matrices` (checked against it on the first skin).
    """
    world = global_matrices(asset, animation_index, times)
    out = []
    for instance in asset.skinned_instances():
        skin = asset.skins[instance.skin]
        mats = world[:, np.asarray(skin.joints)] @ skin.inverse_bind
        if instance is asset.skinned_instances()[0] and len(asset.skins) < 10:
            np.testing.assert_allclose(mats, skin_matrices(asset, instance.skin, animation_index, times)[0])
        for primitive in asset.meshes[instance.mesh].primitives:
            if primitive.weights is None:
                continue
            points = np.concatenate([primitive.positions, np.ones((primitive.vertex_count, 1))], axis=1)
            blended = np.einsum("nk,fnkij->fnij", primitive.weights.astype(np.float64), mats[:, primitive.joints])
            out.append(np.einsum("fnij,nj->fni", blended, points)[..., :3])
    return np.concatenate(out, axis=1)


def assert_same_lbs(before, after, animations=None):
    """LBS positions agree to TOLERANCE of the model size at every key time of every animation and at rest."""
    size = model_size(before)
    indices = [None] + list(range(len(before.animations)) if animations is None else animations)
    for index in indices:
        times = key_times(before, index)
        difference = np.abs(lbs_positions(before, index, times) - lbs_positions(after, index, times)).max()
        assert difference <= TOLERANCE * size, f"animation {index}: vertices moved by {difference / size:.2e}"


def assert_same_pose(before, after, method, options=None, before_options=None, vertices=None):
    """``method`` (through the pipeline) agrees at every key time of the first animation (on ``vertices`` (V,) bool
    when given)."""
    index = 0 if before.animations else None
    times = key_times(before, index)
    first = pose_asset(before, method, index, times, before_options or options)
    second = pose_asset(after, method, index, times, options)
    a = np.concatenate([p.deformed.positions for p in first], axis=1)
    b = np.concatenate([p.deformed.positions for p in second], axis=1)
    size = float(np.linalg.norm(np.ptp(a.reshape(-1, 3), axis=0)))
    if vertices is not None:
        a, b = a[:, vertices], b[:, vertices]
    assert np.abs(a - b).max(initial=0.0) <= TOLERANCE * size, method


def top_two_at_different_depths(asset) -> np.ndarray:
    """``(V,)`` bool, pipeline vertex order: the two largest weights sit on joints of different skin depth."""
    from dqtool.model import hierarchy_depth
    from dqtool.skinning.pipeline import skinned_primitives

    masks = []
    for instance, _, primitive in skinned_primitives(asset):
        depth = hierarchy_depth(asset.skins[instance.skin].joint_parents(asset.nodes))
        ranked = np.argsort(-primitive.weights, axis=1, kind="stable")[:, :2]
        top = np.take_along_axis(primitive.joints, ranked, axis=1)
        masks.append(depth[top[:, 0]] != depth[top[:, 1]])
    return np.concatenate(masks)


def fixture_rigs():
    return {"cylinder": bent_cylinder(), "arm": simple_arm(), "random": random_rig()}


ALL = [p.stem for p in GLTF_ASSETS] + ["cylinder", "arm", "random"]


def rig(name):
    return fixture_rigs()[name] if name in ("cylinder", "arm", "random") else shared(name)


def rig_axis(asset) -> str:
    return validate(asset, axis="auto", select="DQ003").axis


# --- reorder -------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ALL)
def test_reorder_repairs_a_shuffled_rig_without_moving_a_vertex(name):
    original = rig(name)
    shuffled = shuffled_joints(original)
    assert validate(shuffled, select="DQ002").findings, "the shuffle broke the order"
    repaired = reorder(shuffled)
    assert validate(repaired, select="DQ001,DQ002").findings == []
    assert_same_lbs(shuffled, repaired)
    assert_same_lbs(original, repaired)
    assert_same_pose(shuffled, repaired, "dqs")
    # dqs-bc reads the joint order (its sign rule): compared between depth-ordered versions, where the order of
    # two joints differs only when they sit at the same depth.
    ordered = reorder(original)
    axis = {"axis": rig_axis(original)}
    assert_same_pose(ordered, repaired, "dqs-bc", axis, vertices=top_two_at_different_depths(ordered))


def test_reorder_is_stable_and_keeps_ordered_skins():
    cylinder = bent_cylinder()
    assert np.array_equal(reorder(cylinder).skins[0].joints, cylinder.skins[0].joints)
    cesium = shared("CesiumMan")
    parents = cesium.skins[0].joint_parents(cesium.nodes)
    np.testing.assert_array_equal(joint_permutation(parents, "parents-first"), np.arange(len(parents)))
    new_to_old = joint_permutation(parents, "depth")
    depth = validate(cesium).findings  # DQ001 before
    assert "DQ001" in {f.code for f in depth}
    from dqtool.model import hierarchy_depth

    levels = hierarchy_depth(parents)[new_to_old]
    assert np.all(np.diff(levels) >= 0)
    for level in np.unique(levels):  # ties keep their old order
        assert np.all(np.diff(new_to_old[levels == level]) > 0)


def test_parents_first_reorder_moves_only_what_it_must():
    shuffled = shuffled_joints(bent_cylinder())
    repaired = reorder(shuffled, "parents-first")
    assert validate(repaired, order="parents-first", select="DQ00").findings == []
    assert_same_lbs(shuffled, repaired)


def test_reorder_refuses_a_mesh_shared_by_skins_that_disagree():
    asset = shared("RecursiveSkeletons")  # one mesh drawn by 84 skins
    plans = [np.arange(len(s.joints)) for s in asset.skins]
    plans[1] = plans[1][::-1].copy()
    with pytest.raises(UsageError, match="drawn by skins"):
        permute_joints(asset, plans)


def test_reorder_leaves_out_of_range_indices_alone():
    asset = bent_cylinder()
    asset.meshes[0].primitives[0].joints[0, 3] = 99  # zero weight, outside the skin
    shuffled = shuffled_joints(asset)
    assert shuffled.meshes[0].primitives[0].joints[0, 3] == 99
    assert plan_reorder(shuffled)[0].tolist() != [0, 1, 2]


# --- align ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [p.stem for p in GLTF_ASSETS] + ["cylinder", "arm"])
@pytest.mark.parametrize("axis", ["+y", "-z"])
def test_align_makes_the_axis_rule_pass_without_moving_a_vertex(name, axis):
    original = rig(name)
    aligned = align(original, axis)
    assert validate(aligned, axis=axis, select="DQ003,DQ011").findings == []
    assert_same_lbs(original, aligned)
    joints = np.unique(np.concatenate([s.joints for s in original.skins]))
    times = key_times(original, 0 if original.animations else None)
    index = 0 if original.animations else None
    before = global_matrices(original, index, times)[:, joints, :3, 3]
    after = global_matrices(aligned, index, times)[:, joints, :3, 3]
    np.testing.assert_allclose(after, before, atol=TOLERANCE * model_size(original))
    if axis == "+y":
        assert_same_pose(original, aligned, "dqs")


@pytest.mark.parametrize("name", ["CesiumMan", "RiggedFigure", "cylinder", "arm"])
def test_align_repairs_an_unaligned_rig(name):
    original = align(rig(name), "+y")
    broken = unaligned_axis(original, degrees=35.0, about=(0.6, 0.0, 0.8))
    assert validate(broken, select="DQ003").findings
    repaired = align(broken, "+y")
    assert validate(repaired, select="DQ003").findings == []
    assert_same_lbs(original, repaired)


@pytest.mark.parametrize("interpolation", ["CUBICSPLINE", "STEP", "LINEAR"])
def test_align_compensates_every_interpolation_between_keys(interpolation):
    rig_ = random_rig(seed=3, interpolation=interpolation, scale_range=(1.0, 1.0))
    animation = rig_.animations[0]
    animation.channels = [c for c in animation.channels if c.path != "scale"]
    aligned = align(rig_, "+z")
    assert validate(aligned, axis="+z", select="DQ003").findings == []
    times = np.linspace(animation.start - 0.1, animation.end + 0.1, 57)
    size = model_size(rig_)
    difference = np.abs(lbs_positions(rig_, 0, times) - lbs_positions(aligned, 0, times)).max()
    assert difference <= TOLERANCE * size
    if interpolation == "CUBICSPLINE":
        changed = [c for c in aligned.animations[0].channels if c.path == "rotation"]
        assert all(c.values.shape[1] == 3 for c in changed), "tangents kept with the values"


def test_align_refuses_what_needs_a_shear():
    with pytest.raises(UsageError, match="non-uniform scale"):
        align(random_rig())  # random per-axis rest scales
    animated = random_rig(seed=2, interpolation="CUBICSPLINE", scale_range=(1.0, 1.0))
    with pytest.raises(UsageError, match="animation 0 channel .* non-uniform scale"):
        align(animated, "+z")  # unit scale keys but random (non-uniform) tangents


def test_align_handles_non_uniform_scale_with_a_quarter_turn():
    cylinder = bent_cylinder(axis="+x")
    cylinder.nodes.scale[1] = (1.0, 2.0, 3.0)  # the elbow; its +x -> +y correction is a quarter turn
    aligned = align(cylinder, "+y")
    np.testing.assert_allclose(aligned.nodes.scale[1], (2.0, 1.0, 3.0))
    assert_same_lbs(cylinder, aligned)


def test_aligned_rig_compensates_like_the_original_with_its_axis():
    """dqs-bc depends on world limb directions only: the +x rig with axis +x equals its +y alignment with +y."""
    original = bent_cylinder(axis="+x")
    aligned = align(original, "+y")
    assert_same_pose(original, aligned, "dqs-bc", {"axis": "+y"}, before_options={"axis": "+x"})


def test_leaf_joints_take_their_parents_correction():
    broken = unaligned_axis(bent_cylinder(), degrees=40.0, about=(0.0, 0.0, 1.0))
    corrections = joint_corrections(broken, "+y")
    tip, elbow = 2, 1
    np.testing.assert_allclose(corrections[tip], corrections[elbow])
    aligned = align(broken, "+y")
    world = global_matrices(aligned, None, np.zeros(1))[0]
    np.testing.assert_allclose(world[tip, :3, 1], world[elbow, :3, 1], atol=1e-12)  # the tip continues the limb


def test_align_refuses_a_joint_carrying_a_rigid_mesh():
    broken = unaligned_axis(bent_cylinder(), degrees=40.0)
    broken.instances.append(copy.copy(broken.instances[0]))
    broken.instances[-1].node, broken.instances[-1].skin = 1, None
    with pytest.raises(UsageError, match="rigid mesh"):
        align(broken, "+y")


# --- written files ---------------------------------------------------------------------------------------------------


@pytest.mark.skipif(not validator_available(), reason="Khronos glTF validator not installed (npm install)")
def test_repaired_files_pass_the_khronos_validator_and_keep_the_rest(tmp_path):
    outputs, sources = [], []
    for path in GLTF_ASSETS:
        original = shared(path.stem)
        for label, repaired in (("reordered", reorder(shuffled_joints(original))), ("aligned", align(original))):
            out = tmp_path / f"{path.stem}.{label}{path.suffix}"
            write_gltf(repaired, out)
            outputs.append(out)
            sources.append((original, repaired))
    reports = validate_many(outputs + list(GLTF_ASSETS))
    known = {path.stem: _where(report) for path, report in zip(GLTF_ASSETS, reports[len(outputs) :])}
    for out, report in zip(outputs, reports):
        assert _where(report) <= known[out.name.split(".")[0]], out.name  # no error the input did not have
    for out, (original, _) in zip(outputs, sources):
        back = read_gltf(out)
        for key in ("materials", "textures", "images", "extras"):
            assert back.passthrough["gltf"].get(key) == original.passthrough["gltf"].get(key), (out.name, key)
        assert [e.get("extras") for e in back.nodes.extras] == [e.get("extras") for e in original.nodes.extras]
        assert [m.extras for m in back.meshes] == [m.extras for m in original.meshes]
        assert_same_lbs(original, back, animations=[0] if original.animations else [])


def test_repairs_survive_a_usd_round_trip(tmp_path):
    from dqtool.io.files import save

    path = next(p for p in USD_ASSETS if p.stem.endswith("twoBends"))
    original = load(path)
    repairs = {"DQ001,DQ002": reorder(shuffled_joints(original)), "DQ003": align(original, "+y")}
    for rules, repaired in repairs.items():
        out = tmp_path / f"{rules[:5]}.usda"
        save(repaired, out)
        back = load(out)
        assert validate(back, select=rules).findings == [], rules
        assert_same_lbs(original, back)


def _where(report) -> set[str]:
    """``CODE at POINTER`` of each error (the input's missing texture is reported with its own folder)."""
    return {message.partition(":")[0] for message in errors(report)}


def test_cli_reorder_and_align(run_cli, tmp_path):
    shuffled = tmp_path / "shuffled.glb"
    write_gltf(shuffled_joints(shared("RiggedSimple")), shuffled)
    assert run_cli("validate", shuffled, "--axis", "+z", "--select", "DQ")[0] == 1
    code, _, err = run_cli("reorder", shuffled, "-o", tmp_path / "ordered.glb")
    assert code == 0 and "joints moved" in err
    assert run_cli("validate", tmp_path / "ordered.glb", "--axis", "+z", "--select", "DQ")[0] == 0
    code, _, err = run_cli("align", tmp_path / "ordered.glb", "-o", tmp_path / "aligned.gltf", "--axis", "+y")
    assert code == 0 and "aligned.gltf: " in err and "re-oriented" in err
    assert run_cli("validate", tmp_path / "aligned.gltf", "--select", "DQ")[0] == 0
    assert_same_lbs(shared("RiggedSimple"), read_gltf(tmp_path / "aligned.gltf"))
    scaled = tmp_path / "scaled.glb"
    write_gltf(random_rig(), scaled)
    code, _, err = run_cli("align", scaled, "-o", tmp_path / "never.glb")
    assert code == 2 and "non-uniform scale" in err and not (tmp_path / "never.glb").exists()
    assert run_cli("align", scaled, "-o", tmp_path / "x.glb", "--axis", "y")[0] == 2
