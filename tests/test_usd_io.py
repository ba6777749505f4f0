"""USD in and out: OpenUSD's own UsdSkel test scenes read, posed and written, checked against usd-core itself.

Oracles: the arrays pxr reads directly, ``UsdSkel.BakeSkinning`` (run on the input and on what dqtool writes), the
checked-in BakeSkinning baselines, ``pxr.UsdValidation`` and ``UsdSkel.Topology.Validate``.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdSkel, UsdValidation, Vt

from dqtool import animation as anim
from dqtool.animation import model_size
from dqtool.errors import InputError, UsageError
from dqtool.io import files
from dqtool.io.options import Diagnostics
from dqtool.io.usd import CacheMesh, StageSettings, read_usd, write_point_cache, write_usd
from dqtool.io.usd.reader import matrix_from_gf

ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "assets"
USD = ASSETS / "usd"
GLTF = ASSETS / "gltf"
INVALID = "usd__usdSkel__testenv__testUsdSkelSkinningQuery__jointInfluences.usda"
SCENES = sorted(p for p in USD.glob("*.usda") if p.name != INVALID)
BAKE = "usd__usdSkel__testenv__testUsdSkelBakeSkinning__"
SKINNED_SCENES = [
    "usdImaging__usdImagingGL__testenv__testUsdImagingGLSkelSkinning__test_lbs.usda",
    "usdImaging__usdImagingGL__testenv__testUsdImagingGLSkelSkinning__test_dqs.usda",
    "usdImaging__usdImagingGL__testenv__testUsdImagingGLUsdSkel__arm.usda",
    "usdImaging__usdImagingGL__testenv__testUsdImagingGLUsdSkel__twoBends.usda",
    "usd__usdSkel__doxygen__skinnedArm.usda",
    BAKE + "lbs.usda",
    BAKE + "dqs.usda",
    "usd__usdSkel__testenv__testUsdSkelRoot__root.usda",
]
SMALL_GLTF = [
    "SimpleSkin/SimpleSkin.gltf",
    "RiggedSimple/RiggedSimple.glb",
    "RiggedFigure/RiggedFigure.glb",
    "CesiumMan/CesiumMan.glb",
    "KenneyMiniCharacterFemaleA/character-female-a.glb",
]
PREDICATE = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)


# ------------------------------------------------------------------------------------------------------- helpers


def linear_blend(asset, instance, animation_index, times) -> np.ndarray:
    """``(F, N, 3)`` world positions: sum_k w_k (G_j IBM_j) p, morph targets applied first (an independent LBS)."""
    primitive = asset.meshes[instance.mesh].primitives[0]
    skin_mats, _ = anim.skin_matrices(asset, instance.skin, animation_index, times)
    positions = np.broadcast_to(primitive.positions.astype(np.float64), (len(times), primitive.vertex_count, 3))
    if primitive.targets:
        weights = anim.morph_weights(asset, instance.node, animation_index, times)
        positions = positions + np.einsum("ft,tnc->fnc", weights, np.array([t["POSITION"] for t in primitive.targets]))
    homogeneous = np.concatenate([positions, np.ones(positions.shape[:2] + (1,))], axis=2)
    out = np.zeros(positions.shape)
    for k in range(primitive.joints.shape[1]):
        matrices = skin_mats[:, primitive.joints[:, k]]  # (F, N, 4, 4)
        out += primitive.weights[None, :, k, None] * np.einsum("fnij,fnj->fni", matrices, homogeneous)[..., :3]
    return out


def baked_world_points(stage, prim_path: str, code) -> np.ndarray:
    """``(N, 3)`` float64 world-space points of a mesh at a time code."""
    prim = stage.GetPrimAtPath(prim_path)
    world = matrix_from_gf(UsdGeom.XformCache(code).GetLocalToWorldTransform(prim))
    points = np.array(UsdGeom.Mesh(prim).GetPointsAttr().Get(code), dtype=np.float64)
    return points @ world[:3, :3].T + world[:3, 3]


def validation_errors(stage) -> set[tuple[str, str]]:
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    return {(e.GetName(), e.GetMessage()) for e in errors if e.GetType() == UsdValidation.ValidationErrorType.Error}


def force_linear_and_unit_quaternions(stage) -> None:
    """Edit a stage in memory so that BakeSkinning is the LBS of dqtool's repaired model: classicLinear everywhere,
    unit SkelAnimation rotations (UsdSkel does not normalise them; dqtool does)."""
    for prim in stage.Traverse():
        attr = prim.GetAttribute("primvars:skel:skinningMethod")
        if attr:
            attr.Set("classicLinear")
        if prim.IsA(UsdSkel.Animation):
            rotations = UsdSkel.Animation(prim).GetRotationsAttr()
            for code in rotations.GetTimeSamples() or [Usd.TimeCode.Default()]:
                q = np.array(rotations.Get(code), dtype=np.float64)
                q /= np.linalg.norm(q, axis=1, keepdims=True)
                rotations.Set(Vt.QuatfArray.FromNumpy(q.astype(np.float32)), code)


def bake_and_compare(asset, stage, pairs, animation_index, tolerance) -> int:
    """Bake ``stage`` with UsdSkel and compare each (instance, prim path) with the model LBS; returns codes checked."""
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    interval = Gf.Interval(start, end) if stage.HasAuthoredTimeCodeRange() else Gf.Interval(0, 0)
    before = {path: np.array(UsdGeom.Mesh(stage.GetPrimAtPath(path)).GetPointsAttr().Get()) for _, path in pairs}
    assert UsdSkel.BakeSkinning(stage.Traverse(), interval)
    checked = 0
    for instance, path in pairs:
        attr = UsdGeom.Mesh(stage.GetPrimAtPath(path)).GetPointsAttr()
        # A rigidly deformed mesh is baked into its transform, any other into its points.
        codes = attr.GetTimeSamples() or UsdGeom.Xformable(stage.GetPrimAtPath(path)).GetTimeSamples()
        if stage.HasAuthoredTimeCodeRange():
            # BakeSkinning returns True even when it wrote nothing: insist on samples over the whole range.
            assert len(codes) >= min(2, int(end - start) + 1), f"{path}: BakeSkinning wrote {len(codes)} samples"
            assert (codes[0], codes[-1]) == pytest.approx((start, end))
        else:
            codes = [Usd.TimeCode.Default()]
            assert not np.allclose(baked_world_points(stage, path, codes[0]), before[path]), (
                f"{path}: BakeSkinning changed nothing"
            )
        seconds = np.array([0.0 if c == Usd.TimeCode.Default() else c for c in codes]) / stage.GetTimeCodesPerSecond()
        ours = linear_blend(asset, instance, animation_index, seconds)
        for frame, code in enumerate(codes):
            np.testing.assert_allclose(
                ours[frame],
                baked_world_points(stage, path, code),
                atol=tolerance,
                err_msg=f"{path} at time code {code}",
            )
        checked += len(codes)
    return checked


def mesh_paths(asset, instances) -> list[str]:
    return [asset.meshes[i.mesh].extras["usd:path"] for i in instances]


def write_text(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text("#usda 1.0\n" + text)
    return path


ARM = """
(
    startTimeCode = 0
    endTimeCode = 10
    timeCodesPerSecond = 10
)
def SkelRoot "Model"
{
    def Skeleton "Skel" (prepend apiSchemas = ["SkelBindingAPI"])
    {
        uniform token[] joints = ["A", "A/B", "A/B/C"]
        uniform matrix4d[] bindTransforms = [((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,0,1)),
            ((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,2,1)), ((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,4,1))]
        uniform matrix4d[] restTransforms = [((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,0,1)),
            ((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,2,1)), ((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,2,1))]
        rel skel:animationSource = <Anim>
        def SkelAnimation "Anim"
        {
            uniform token[] joints = ["A/B/C", "A/B"]
            float3[] translations = [(0,0,2), (0,0,2)]
            quatf[] rotations.timeSamples = { 0: [(1,0,0,0), (1,0,0,0)], 10: [(1,0,0,0), (2,2,0,0)] }
            half3[] scales = [(1,1,1), (1.5,1.5,1.5)]
            uniform token[] blendShapes = ["bulge"]
            float[] blendShapeWeights.timeSamples = { 0: [0], 10: [1] }
        }
    }
    def Mesh "Arm" (prepend apiSchemas = ["SkelBindingAPI"])
    {
        int[] faceVertexCounts = [4]
        int[] faceVertexIndices = [0, 1, 2, 3]
        point3f[] points = [(0,0,0), (1,0,1), (1,0,3), (0,0,4)]
        rel skel:skeleton = </Model/Skel>
        uniform token[] skel:joints = ["A/B", "A/B/C", "A"]
        int[] primvars:skel:jointIndices = [2, 0, 2, 0, 0, 1, 1, 0] (interpolation = "vertex"
            elementSize = 2)
        float[] primvars:skel:jointWeights = [2, 0, 1, 1, 0.5, 0.5, 3, 1] (interpolation = "vertex"
            elementSize = 2)
        matrix4d primvars:skel:geomBindTransform = ((1,0,0,0),(0,1,0,0),(0,0,1,0),(0.5,0,0,1))
        uniform token[] skel:blendShapes = ["bulge"]
        rel skel:blendShapeTargets = [<bulge>]
        def BlendShape "bulge"
        {
            uniform vector3f[] offsets = [(0.25, 0, 0)]
            uniform int[] pointIndices = [2]
        }
    }
    def Mesh "Stone" (prepend apiSchemas = ["SkelBindingAPI"])
    {
        int[] faceVertexCounts = [3]
        int[] faceVertexIndices = [0, 1, 2]
        point3f[] points = [(0,0,0), (1,0,0), (0,1,0)]
        rel skel:skeleton = </Model/Skel>
        int[] primvars:skel:jointIndices = [2] (interpolation = "constant")
        float[] primvars:skel:jointWeights = [1] (interpolation = "constant")
    }
}
"""


@pytest.fixture(scope="module")
def arm_asset(tmp_path_factory):
    path = write_text(tmp_path_factory.mktemp("arm"), "arm.usda", ARM)
    return path, read_usd(path)


# --------------------------------------------------------------------------------------------------- reading


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.name.rsplit("__", 1)[-1])
def test_every_scene_loads_with_the_joint_and_point_counts_pxr_reads(scene):
    asset = files.load(scene)
    assert asset.source_format == "usd"
    stage = Usd.Stage.Open(str(scene))
    for skin in asset.skins:
        joints = UsdSkel.Skeleton(stage.GetPrimAtPath(skin.extras["usd:path"])).GetJointsAttr().Get()
        assert [asset.nodes.extras[n]["usd:joint"] for n in skin.joints] == list(joints)
        assert [asset.nodes.names[n] for n in skin.joints] == [j.rsplit("/", 1)[-1] for j in joints]
    read = {m.extras["usd:path"]: m.primitives[0] for m in asset.meshes}
    for prim in Usd.PrimRange.Stage(stage, PREDICATE):
        points = UsdGeom.Mesh(prim).GetPointsAttr().Get() if prim.IsA(UsdGeom.Mesh) else None
        points = (
            points
            if points is not None
            else (
                UsdGeom.Mesh(prim).GetPointsAttr().Get(Usd.TimeCode.EarliestTime()) if prim.IsA(UsdGeom.Mesh) else None
            )
        )
        if points is not None and len(points):
            assert read[str(prim.GetPath())].vertex_count == len(points)
    for primitive in read.values():
        if primitive.weights is not None:
            np.testing.assert_allclose(primitive.weights.sum(axis=1), 1.0, atol=1e-6)
    assert asset.passthrough["usd"]["timeCodesPerSecond"] == stage.GetTimeCodesPerSecond()


def test_the_invalid_scene_raises_one_line_naming_the_prim(capfd):
    with pytest.raises(InputError) as raised:
        files.load(USD / INVALID)
    message = str(raised.value)
    assert "\n" not in message
    assert "/JointInfluences/ErrorCases/MismatchedInterpolation" in message
    assert "interpolation" in message
    assert capfd.readouterr().err == ""  # usd-core's own C++ warnings do not reach the terminal


@pytest.mark.parametrize(
    "body, expected",
    [
        (
            (
                'def SkelRoot "R" {\ndef Skeleton "S" {\nuniform token[] joints = ["a/b", "a"]\n'
                "uniform matrix4d[] bindTransforms = [((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,0,1)),"
                "((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,0,1))]\n}\n}"
            ),
            "/R/S: invalid joint hierarchy",
        ),
        (
            'def SkelRoot "R" {\ndef Skeleton "S" {\nuniform token[] joints = ["a"]\n}\n}',
            "/R/S: skeleton has joints but",
        ),
        (
            (
                'def Mesh "M" {\nint[] faceVertexCounts = [3]\nint[] faceVertexIndices = [0, 1, 5]\n'
                "point3f[] points = [(0,0,0), (1,0,0), (0,1,0)]\n}"
            ),
            r"/M: faceVertexIndices\[2\] = 5 is outside 0..2",
        ),
        ('def Mesh "M" {\nint[] faceVertexCounts = [3\n}', "cannot open as USD: .*bad.usda:4:1: parse error"),
    ],
)
def test_bad_input_raises_one_line_naming_the_prim(tmp_path, body, expected):
    with pytest.raises(InputError, match=expected):
        read_usd(write_text(tmp_path, "bad.usda", body))


def test_influences_subsets_geom_bind_and_normalisation(arm_asset):
    _, asset = arm_asset
    arm = next(m.primitives[0] for m in asset.meshes if m.name == "Arm")
    # skel:joints ["A/B", "A/B/C", "A"] maps mesh joint k onto skeleton joints [1, 2, 0]; a zero-weight slot names 0.
    np.testing.assert_array_equal(arm.joints, [[0, 0], [0, 1], [1, 2], [2, 1]])
    np.testing.assert_allclose(arm.weights, [[1, 0], [0.5, 0.5], [0.5, 0.5], [0.75, 0.25]])
    np.testing.assert_allclose(arm.positions, [[0.5, 0, 0], [1.5, 0, 1], [1.5, 0, 3], [0.5, 0, 4]])
    assert arm.extras["usd:skinningMethod"] == "classicLinear"
    np.testing.assert_array_equal(arm.indices, [0, 1, 2, 0, 2, 3])
    stone = next(m.primitives[0] for m in asset.meshes if m.name == "Stone")
    np.testing.assert_array_equal(stone.joints, [[2], [2], [2]])  # constant: broadcast to every point
    warnings = asset.passthrough["warnings"]
    assert any("/Model/Arm" in w and "did not sum to 1" in w for w in warnings)
    assert any("/Model/Skel/Anim" in w and "not unit quaternions" in w for w in warnings)


def test_animation_channels_in_seconds_with_unit_rotations_and_half_scales(arm_asset):
    _, asset = arm_asset
    clip = asset.animations[0]
    assert clip.name == "Anim"
    joint_c = asset.skins[0].joints[2]
    by_key = {(c.node, c.path): c for c in clip.channels}
    rotation = by_key[(int(asset.skins[0].joints[1]), "rotation")]
    np.testing.assert_allclose(rotation.times, [0.0, 1.0])  # time code / timeCodesPerSecond
    np.testing.assert_allclose(rotation.values[1], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
    assert rotation.interpolation == "LINEAR"
    scale = by_key[(int(asset.skins[0].joints[1]), "scale")]
    assert scale.values.dtype == np.float64
    np.testing.assert_allclose(scale.values, [[1.5, 1.5, 1.5]])
    assert (int(joint_c), "translation") in by_key and (int(asset.skins[0].joints[0]), "rotation") not in by_key
    info = asset.passthrough["usd"]
    assert (info["timeCodesPerSecond"], info["startTimeCode"], info["endTimeCode"]) == (10.0, 0.0, 10.0)


def test_blend_shapes_become_dense_targets_with_their_weights(arm_asset):
    _, asset = arm_asset
    mesh = next(m for m in asset.meshes if m.name == "Arm")
    assert mesh.target_names == ["bulge"]
    delta = mesh.primitives[0].targets[0]["POSITION"]
    np.testing.assert_allclose(delta, [[0, 0, 0], [0, 0, 0], [0.25, 0, 0], [0, 0, 0]])
    node = next(i.node for i in asset.instances if asset.meshes[i.mesh] is mesh)
    weights = anim.morph_weights(asset, node, 0, np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(weights[:, 0], [0.0, 0.5, 1.0])


def test_blend_shape_scene_reads_inbetween_warning_and_weights():
    asset = read_usd(USD / (BAKE + "blendshapesWithNormals.usda"))
    mesh = asset.meshes[0]
    assert mesh.target_names == ["twirl_a", "twirl_b", "twirl_c", "twirl_d"]
    assert all("NORMAL" in t for t in mesh.primitives[0].targets)
    assert any("inbetweens" in w for w in asset.passthrough["warnings"])
    weights = anim.morph_weights(asset, asset.instances[0].node, 0, np.array([3, 9, 17]) / 24.0)
    np.testing.assert_allclose(weights, [[0.5, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


def test_face_varying_normals_become_per_point_means_with_a_warning():
    asset = read_usd(USD / (BAKE + "lbs.usda"))
    primitive = next(m.primitives[0] for m in asset.meshes if m.name == "MeshWithFaceVaryingNormals")
    np.testing.assert_allclose(np.linalg.norm(primitive.normals, axis=1), 1.0, atol=1e-6)
    assert primitive.extras["usd:normalsInterpolation"] == "faceVarying"
    assert any("MeshWithFaceVaryingNormals" in w and "faceVarying" in w for w in asset.passthrough["warnings"])


# ------------------------------------------------------------------------------------------ posing vs UsdSkel


@pytest.mark.parametrize("name", SKINNED_SCENES, ids=lambda n: n.rsplit("__", 1)[-1])
def test_model_lbs_matches_bake_skinning_at_every_time_code(name):
    asset = read_usd(USD / name)
    stage = Usd.Stage.Open(str(USD / name))
    force_linear_and_unit_quaternions(stage)
    instances = asset.skinned_instances()
    assert instances
    checked = bake_and_compare(
        asset, stage, list(zip(instances, mesh_paths(asset, instances))), 0 if asset.animations else None, 1e-5
    )
    assert checked >= len(instances)


def test_model_lbs_matches_the_checked_in_baseline():
    asset = read_usd(USD / (BAKE + "lbs.usda"))
    baseline = Usd.Stage.Open(str(USD / (BAKE + "baseline__lbs.baked.usda")))
    for instance, path in zip(asset.skinned_instances(), mesh_paths(asset, asset.skinned_instances())):
        codes = UsdGeom.Mesh(baseline.GetPrimAtPath(path)).GetPointsAttr().GetTimeSamples()
        assert len(codes) == 30
        ours = linear_blend(asset, instance, 0, np.array(codes) / 24.0)
        for frame, code in enumerate(codes):
            np.testing.assert_allclose(ours[frame], baked_world_points(baseline, path, code), atol=1e-5)


def test_synthetic_rig_with_subsets_geom_bind_and_blend_shapes_matches_bake_skinning(arm_asset):
    path, asset = arm_asset
    stage = Usd.Stage.Open(str(path))
    force_linear_and_unit_quaternions(stage)
    # dqtool normalises the weights; give UsdSkel the same ones.
    weights = stage.GetPrimAtPath("/Model/Arm").GetAttribute("primvars:skel:jointWeights")
    weights.Set(Vt.FloatArray([1, 0, 0.5, 0.5, 0.5, 0.5, 0.75, 0.25]))
    instances = asset.skinned_instances()
    bake_and_compare(asset, stage, list(zip(instances, mesh_paths(asset, instances))), 0, 1e-5)


MOVING = """
(
    startTimeCode = 0
    endTimeCode = 4
)
def Xform "World"
{
    double3 xformOp:translate = (10, 0, 0)
    uniform token[] xformOpOrder = ["xformOp:translate"]
    def SkelRoot "Root"
    {
        double3 xformOp:translate.timeSamples = { 0: (0, 0, 0), 4: (0, 8, 0) }
        float xformOp:rotateZ.timeSamples = { 0: 0, 4: 90 }
        uniform token[] xformOpOrder = ["xformOp:translate", "xformOp:rotateZ"]
        def Skeleton "Skel" (prepend apiSchemas = ["SkelBindingAPI"])
        {
            double3 xformOp:translate = (0, 5, 0)
            double3 xformOp:scale = (2, 2, 2)
            uniform token[] xformOpOrder = ["xformOp:translate", "xformOp:scale"]
            uniform token[] joints = ["A", "A/B"]
            uniform matrix4d[] bindTransforms = [((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,0,1)),
                ((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,2,1))]
            uniform matrix4d[] restTransforms = [((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,0,1)),
                ((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,2,1))]
            rel skel:animationSource = <Anim>
            def SkelAnimation "Anim"
            {
                uniform token[] joints = ["A/B"]
                float3[] translations = [(0, 0, 2)]
                quatf[] rotations.timeSamples = { 0: [(1,0,0,0)], 4: [(0.7071068, 0.7071068, 0, 0)] }
                half3[] scales = [(1, 1, 1)]
            }
        }
        def Mesh "M" (prepend apiSchemas = ["SkelBindingAPI"])
        {
            double3 xformOp:translate = (0, 0, 7)
            uniform token[] xformOpOrder = ["xformOp:translate"]
            int[] faceVertexCounts = [3]
            int[] faceVertexIndices = [0, 1, 2]
            point3f[] points = [(0,0,0), (1,0,3), (0,1,3)]
            rel skel:skeleton = </World/Root/Skel>
            int[] primvars:skel:jointIndices = [0, 1, 1] (interpolation = "vertex")
            float[] primvars:skel:jointWeights = [1, 1, 1] (interpolation = "vertex")
        }
    }
}
"""


def test_transformed_and_moving_skeleton_matches_bake_skinning(tmp_path):
    path = write_text(tmp_path, "moving.usda", MOVING)
    asset = read_usd(path)
    skeleton = asset.skins[0].skeleton
    world = anim.rest_global_matrices(asset)[skeleton]
    np.testing.assert_allclose(world[:3, 3], [10, 5, 0])
    points = np.array([(0, 0, 0), (1, 0, 3), (0, 1, 3)], dtype=np.float64)
    np.testing.assert_allclose(asset.meshes[0].primitives[0].positions, 2 * points + [10, 5, 0])  # world at rest
    rest_skinning, _ = anim.skin_matrices(asset, 0, None, np.zeros(1))
    np.testing.assert_allclose(rest_skinning[0], np.broadcast_to(np.eye(4), (2, 4, 4)), atol=1e-12)
    root = int(asset.nodes.parents[skeleton])
    assert {c.path for c in asset.animations[0].channels if c.node == root} == {"translation", "rotation"}
    instances = asset.skinned_instances()
    pairs = list(zip(instances, mesh_paths(asset, instances)))
    bake_and_compare(asset, Usd.Stage.Open(str(path)), pairs, 0, 1e-5)
    out = tmp_path / "again.usda"
    write_usd(asset, out)
    assert_same_model(asset, read_usd(out))


# ------------------------------------------------------------------------------------------------- writing


def assert_same_model(a, b) -> None:
    """Two assets hold the same rig: nodes, skins, primitives and animation channels, to float32 precision."""
    assert a.nodes.names == b.nodes.names
    np.testing.assert_array_equal(a.nodes.parents, b.nodes.parents)
    for field in ("translation", "rotation", "scale"):
        np.testing.assert_allclose(getattr(a.nodes, field), getattr(b.nodes, field), atol=1e-6)
    assert len(a.skins) == len(b.skins)
    for x, y in zip(a.skins, b.skins):
        np.testing.assert_array_equal(x.joints, y.joints)
        np.testing.assert_allclose(x.inverse_bind, y.inverse_bind, atol=1e-6)
    assert [m.name for m in a.meshes] == [m.name for m in b.meshes]
    for x, y in zip(a.meshes, b.meshes):
        p, q = x.primitives[0], y.primitives[0]
        np.testing.assert_allclose(p.positions, q.positions, atol=1e-5)
        np.testing.assert_array_equal(p.indices, q.indices)
        for field in ("normals", "joints", "weights"):
            if getattr(p, field) is None:
                assert getattr(q, field) is None
            else:
                np.testing.assert_allclose(getattr(p, field), getattr(q, field), atol=1e-5)
        assert len(p.targets) == len(q.targets) and x.target_names == y.target_names
        for s, t in zip(p.targets, q.targets):
            np.testing.assert_allclose(s["POSITION"], t["POSITION"], atol=1e-6)
    assert [c.name for c in a.animations] == [c.name for c in b.animations]
    for x, y in zip(a.animations, b.animations):
        assert [(c.node, c.path) for c in x.channels] == [(c.node, c.path) for c in y.channels]
        for c, d in zip(x.channels, y.channels):
            np.testing.assert_allclose(c.times, d.times, atol=1e-9)
            np.testing.assert_allclose(c.values, d.values, atol=1e-6)


def assert_valid_skeletons(stage) -> None:
    for prim in stage.Traverse():
        if prim.IsA(UsdSkel.Skeleton):
            valid, reason = UsdSkel.Topology(UsdSkel.Skeleton(prim).GetJointsAttr().Get() or []).Validate()
            assert valid, f"{prim.GetPath()}: {reason}"


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.name.rsplit("__", 1)[-1])
def test_usd_round_trip_rereads_to_equal_arrays_and_validates(scene, tmp_path):
    asset = read_usd(scene)
    out = tmp_path / "out.usdc"
    files.save(asset, out)
    again = read_usd(out)
    assert_same_model(asset, again)
    written = Usd.Stage.Open(str(out))
    assert validation_errors(written) <= validation_errors(Usd.Stage.Open(str(scene))) | set()
    assert not {
        e
        for e in validation_errors(written)
        if e[0] in ("MissingDefaultPrim", "MissingUpAxisMetadata", "MissingMetersPerUnitMetadata")
    }
    assert_valid_skeletons(written)
    for key in ("upAxis", "metersPerUnit", "timeCodesPerSecond", "startTimeCode", "endTimeCode"):
        assert again.passthrough["usd"].get(key) == asset.passthrough["usd"].get(key)


def test_normals_and_normal_offsets_survive_a_rotating_geom_bind_and_a_new_stage(arm_asset, tmp_path):
    asset = copy.deepcopy(arm_asset[1])
    asset.passthrough["usd"]["source"] = None  # no source to start from: a new stage
    primitive = next(m.primitives[0] for m in asset.meshes if m.name == "Arm")
    rng = np.random.default_rng(7)
    normals = rng.normal(size=(4, 3))
    primitive.normals = (normals / np.linalg.norm(normals, axis=1, keepdims=True)).astype(np.float32)
    primitive.targets[0]["NORMAL"] = rng.normal(size=(4, 3)).astype(np.float32) * 0.1
    primitive.extras["usd:geomBindTransform"] = np.array(
        [[0, 1, 0, 0.5], [0, 0, 2, 0], [1, 0, 0, 0], [0, 0, 0, 1]], dtype=np.float64
    )
    out = tmp_path / "fresh.usda"
    write_usd(asset, out)
    assert validation_errors(Usd.Stage.Open(str(out))) == set()
    again = next(m.primitives[0] for m in read_usd(out).meshes if m.name == "Arm")
    np.testing.assert_allclose(again.positions, primitive.positions, atol=1e-6)
    np.testing.assert_allclose(again.normals, primitive.normals, atol=1e-6)
    np.testing.assert_allclose(again.targets[0]["NORMAL"], primitive.targets[0]["NORMAL"], atol=1e-6)
    np.testing.assert_allclose(again.targets[0]["POSITION"], primitive.targets[0]["POSITION"], atol=1e-6)


def test_usd_round_trip_keeps_what_the_model_does_not_hold(tmp_path):
    scene = USD / (BAKE + "lbs.usda")
    out = tmp_path / "out.usda"
    write_usd(read_usd(scene), out)
    stage = Usd.Stage.Open(str(out))
    normals = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/MeshWithFaceVaryingNormals")).GetNormalsAttr()
    assert normals.GetMetadata("interpolation") == "faceVarying"  # authored, left in place
    assert stage.GetPrimAtPath("/Root/Sphere").IsA(UsdGeom.Sphere)
    assert UsdSkel.BindingAPI(stage.GetPrimAtPath("/Root/Cube")).GetJointsAttr().Get() is not None


@pytest.mark.parametrize("relative", SMALL_GLTF, ids=lambda r: r.split("/")[0])
def test_gltf_to_usd_validates_and_bake_skinning_reproduces_the_gltf_pose(relative, tmp_path):
    asset = files.load(GLTF / relative)
    out = tmp_path / "rig.usda"
    files.save(asset, out)
    stage = Usd.Stage.Open(str(out))
    assert validation_errors(stage) == set()
    assert_valid_skeletons(stage)
    assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 30.0
    again = read_usd(out)
    pairs = list(zip(asset.skinned_instances(), mesh_paths(again, again.skinned_instances())))
    assert len(pairs) == len(asset.skinned_instances())
    bake_and_compare(asset, stage, pairs, 0, 1e-5 * model_size(asset))
    size = model_size(asset)
    for a in range(len(asset.animations)):
        times = np.unique(np.concatenate([c.times for c in asset.animations[a].channels]))[:40]
        assert again.animations[a].name == asset.animations[a].name
        for original, reread in zip(asset.skinned_instances(), again.skinned_instances()):
            np.testing.assert_allclose(
                linear_blend(again, reread, a, times), linear_blend(asset, original, a, times), atol=1e-5 * size
            )


def test_recursive_skeletons_round_trip_with_exact_half_scales(tmp_path):
    asset = files.load(GLTF / "RecursiveSkeletons/RecursiveSkeletons.glb")
    out = tmp_path / "rig.usdc"
    files.save(asset, out)
    stage = Usd.Stage.Open(str(out))
    assert validation_errors(stage) == set()
    assert not any("half precision" in w for w in asset.passthrough["warnings"])
    again = read_usd(out)
    times = np.unique(np.concatenate([c.times for c in asset.animations[0].channels]))
    size = model_size(asset)
    for original, reread in list(zip(asset.skinned_instances(), again.skinned_instances()))[::20]:
        np.testing.assert_allclose(
            linear_blend(again, reread, 0, times), linear_blend(asset, original, 0, times), atol=1e-5 * size
        )


def test_a_skin_order_with_children_first_gets_skel_joints_and_keeps_the_deformation(tmp_path):
    asset = files.load(GLTF / "CesiumMan/CesiumMan.glb")
    skin = asset.skins[0]
    order = np.arange(len(skin))[::-1]  # children before parents: not a valid UsdSkel order
    position = np.argsort(order)
    skin.joints, skin.inverse_bind = skin.joints[order], skin.inverse_bind[order]
    for instance in asset.skinned_instances():
        primitive = asset.meshes[instance.mesh].primitives[0]
        primitive.joints = position[primitive.joints]
    out = tmp_path / "reordered.usda"
    files.save(asset, out)
    stage = Usd.Stage.Open(str(out))
    assert_valid_skeletons(stage)
    assert validation_errors(stage) == set()
    mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    assert len(UsdSkel.BindingAPI(mesh).GetJointsAttr().Get()) == len(skin)
    again = read_usd(out)
    times = np.linspace(asset.animations[0].start, asset.animations[0].end, 7)
    np.testing.assert_allclose(
        linear_blend(again, again.skinned_instances()[0], 0, times),
        linear_blend(asset, asset.skinned_instances()[0], 0, times),
        atol=1e-5 * model_size(asset),
    )


def test_joint_radius_primvar_round_trip_and_options(tmp_path):
    asset = files.load(GLTF / "SimpleSkin/SimpleSkin.gltf")
    primitive = asset.meshes[0].primitives[0]
    primitive.attributes["_DQ_RADIUS"] = np.linspace(0.1, 0.5, primitive.vertex_count).astype(np.float32)
    out = tmp_path / "radius.usda"
    write_usd(asset, out, time_codes_per_second=24, up_axis="Z", meters_per_unit=0.01, sparse=True)
    stage = Usd.Stage.Open(str(out))
    mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    primvar = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("dqtool:jointRadius")
    assert primvar.GetInterpolation() == "vertex"
    np.testing.assert_allclose(np.array(primvar.Get()), primitive.attributes["_DQ_RADIUS"])
    assert (UsdGeom.GetStageUpAxis(stage), UsdGeom.GetStageMetersPerUnit(stage)) == ("Z", 0.01)
    assert stage.GetTimeCodesPerSecond() == 24.0
    first_key = min(float(c.times[0]) for c in asset.animations[0].channels)
    assert stage.GetStartTimeCode() == pytest.approx(first_key * 24.0)
    np.testing.assert_allclose(
        read_usd(out).meshes[0].primitives[0].attributes["_DQ_RADIUS"], primitive.attributes["_DQ_RADIUS"]
    )
    with pytest.raises(UsageError, match="does not take"):
        write_usd(asset, tmp_path / "x.usda", colour="red")


def test_step_channels_are_resampled_at_every_time_code(tmp_path):
    asset = files.load(GLTF / "SimpleSkin/SimpleSkin.gltf")
    for channel in asset.animations[0].channels:
        channel.interpolation = "STEP"
    out = tmp_path / "step.usda"
    diagnostics = Diagnostics()
    write_usd(asset, out, diagnostics=diagnostics)
    assert any("resampled" in w for w in diagnostics.warnings)
    again = read_usd(out)
    codes = np.arange(np.ceil(asset.animations[0].start * 30), np.floor(asset.animations[0].end * 30) + 1)
    np.testing.assert_allclose(
        linear_blend(again, again.skinned_instances()[0], 0, codes / 30),
        linear_blend(asset, asset.skinned_instances()[0], 0, codes / 30),
        atol=1e-5,
    )


# ----------------------------------------------------------------------------------------------- point caches


def assert_clean_cache(stage, frames: int) -> None:
    for prim in stage.Traverse():
        assert str(prim.GetTypeName()) not in ("SkelRoot", "Skeleton", "SkelAnimation", "BlendShape")
        assert not prim.HasAPI(UsdSkel.BindingAPI)
        assert not [n for n in prim.GetPropertyNames() if n.startswith(("skel:", "primvars:skel:"))]
        if prim.IsA(UsdGeom.Mesh) and UsdGeom.Mesh(prim).GetPointsAttr().GetNumTimeSamples():
            mesh = UsdGeom.Mesh(prim)
            assert mesh.GetPointsAttr().GetNumTimeSamples() == frames
            assert mesh.GetExtentAttr().GetNumTimeSamples() == frames
    assert validation_errors(stage) == set()


def test_point_cache_from_usd_keeps_the_stage_and_matches_the_baseline(tmp_path):
    asset = read_usd(USD / (BAKE + "lbs.usda"))
    codes = np.arange(1.0, 31.0)
    meshes = [
        CacheMesh(
            asset.meshes[i.mesh].name, asset.meshes[i.mesh].primitives[0], linear_blend(asset, i, 0, codes / 24.0)
        )
        for i in asset.skinned_instances()
    ]
    out = tmp_path / "cache.usda"
    warnings = write_point_cache(out, StageSettings.for_asset(asset), meshes, codes / 24.0, 24.0)
    assert any("/Root/Sphere" in w for w in warnings)  # a skinned gprim that is not a mesh stops deforming
    stage = Usd.Stage.Open(str(out))
    assert_clean_cache(stage, 30)
    assert (
        stage.GetStartTimeCode(),
        stage.GetEndTimeCode(),
        stage.GetTimeCodesPerSecond(),
        stage.GetFramesPerSecond(),
    ) == (1.0, 30.0, 24.0, 24.0)
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    baseline = Usd.Stage.Open(str(USD / (BAKE + "baseline__lbs.baked.usda")))
    for path in ("/Root/Mesh", "/Root/MeshWithNormals"):
        ours, theirs = (UsdGeom.Mesh(s.GetPrimAtPath(path)).GetPointsAttr() for s in (stage, baseline))
        assert ours.GetTimeSamples() == theirs.GetTimeSamples()
        for code in theirs.GetTimeSamples():
            np.testing.assert_allclose(np.array(ours.Get(code)), np.array(theirs.Get(code)), atol=1e-5)
    assert not UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Mesh")).GetNormalsAttr().HasAuthoredValue()


def test_point_cache_from_gltf_is_a_new_stage_with_normals(tmp_path):
    asset = files.load(GLTF / "RiggedSimple/RiggedSimple.glb")
    times = anim.frame_times(asset.animations[0], 30.0)
    instance = asset.skinned_instances()[0]
    primitive = asset.meshes[instance.mesh].primitives[0]
    positions = linear_blend(asset, instance, 0, times)
    normals = np.broadcast_to(primitive.normals, positions.shape)
    out = tmp_path / "cache.usdc"
    write_point_cache(
        out, StageSettings.for_asset(asset), [CacheMesh("Body", primitive, positions, normals)], times, 30.0
    )
    stage = Usd.Stage.Open(str(out))
    assert_clean_cache(stage, len(times))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Body"))
    codes = mesh.GetPointsAttr().GetTimeSamples()
    np.testing.assert_allclose(codes, times * 30.0, atol=1e-6)  # glTF time 0 is time code 0
    assert stage.GetTimeCodesPerSecond() == 30.0 and stage.GetDefaultPrim().GetName() == "Root"
    np.testing.assert_allclose(np.array(mesh.GetPointsAttr().Get(codes[-1])), positions[-1], atol=1e-5)
    assert mesh.GetNormalsInterpolation() == "vertex" and mesh.GetNormalsAttr().GetNumTimeSamples() == len(times)
    assert len(mesh.GetFaceVertexIndicesAttr().Get()) == len(primitive.indices)
