"""Blender 3.x as an outside oracle for dqtool (one headless Blender run serves every test here).

1. Baked files: the bent cylinder baked by ``dqtool.bake.morph.bake`` (full and corrective, float and quantized
   targets) imports with one shape key per frame, an action on the shape keys and, in corrective mode, its armature
   modifier; at frame k Blender's evaluated mesh is dqtool's ``dqs-bc`` pose of frame k.  In corrective mode that
   is Blender's own linear skinning plus the shape keys: the proof that a plain viewer shows the compensated pose.
2. DQS peer: Blender's "Preserve Volume" against ``dqs`` and plain armature deform against ``lbs``, on the bent
   cylinder, a rigid random rig and CesiumMan, at key times (Blender interpolates quaternion keys per component,
   glTF by slerp, so only key times are a fair comparison).

Blender's hemisphere rule differs from dqtool's: it flips each influence against the running blended sum in
vertex-group order (glTF slot order), dqtool against the largest-weight influence.  Both agree wherever a
vertex's rotations fit in one hemisphere, which real rigs satisfy; the random rig, with arbitrary relative
rotations, does not, so it is checked against dqtool on the unambiguous vertices and against a numpy model of
Blender's rule everywhere.

Time mapping found empirically (see tests/blender_oracle.py): glTF time ``t`` is Blender frame
``t * scene fps`` (the scene's fps at import, no +1 offset).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from blender_oracle import importer_vertex_order, run_blender
from conftest import SHARED_ASSETS

from dqtool import animation as anim
from dqtool.animation import model_size
from dqtool.bake.morph import BakeSummary, bake
from dqtool.bake.sampling import BakeOptions
from dqtool.io.gltf import read_gltf, write_gltf
from dqtool.mathx import dualquat
from dqtool.model import Asset
from dqtool.skinning.pipeline import pose_asset
from fixtures.rigs import bent_cylinder, random_rig

pytestmark = pytest.mark.skipif(shutil.which("blender") is None, reason="blender is not on PATH")

CESIUM = SHARED_ASSETS / "gltf" / "CesiumMan" / "CesiumMan.glb"
BAKE_FPS = 10
SCENE_FPS = 24
# Relative to the model size; measured (Blender 3.4.1): float targets 2.7e-7, quantized 2.5e-6, skinning 8e-7.
FLOAT_TOLERANCE = 1e-6
QUANTIZED_TOLERANCE = 1e-5
SKINNING_TOLERANCE = 5e-6
BAKE_CASES = ["full", "full-quantized", "corrective", "corrective-quantized"]
SKINNED_CASES = ["cylinder", "random", "cesium"]


@dataclass
class Case:
    """One Blender import: the file, what dqtool poses as the reference, and the job entry."""

    name: str
    path: Path
    reference: Asset  # the asset dqtool poses (the original rig for bakes, the file itself for skinned imports)
    mesh_indices: list[np.ndarray]  # index arrays of the primitives Blender builds its mesh from
    times: np.ndarray  # (F,) seconds of the job frames
    spec: dict[str, Any]
    baked: Asset | None = None
    summary: BakeSummary | None = None
    result: dict[str, Any] = field(default_factory=dict)


def mesh_indices(asset: Asset, mesh_index: int) -> list[np.ndarray]:
    return [np.asarray(p.indices) for p in asset.meshes[mesh_index].primitives]


def bake_cases(folder: Path) -> list[Case]:
    cylinder = bent_cylinder(rings=20, segments=8)
    times = anim.frame_times(cylinder.animations[0], BAKE_FPS)
    cases = []
    for name in BAKE_CASES:
        mode = name.split("-")[0]
        baked, summary = bake(cylinder, BakeOptions(fps=BAKE_FPS, animations=[0], mode=mode))
        path = folder / f"cylinder_{name}.glb"
        write_gltf(baked, path, quantize_targets=name.endswith("quantized"))
        spec = {"path": str(path), "fps": BAKE_FPS, "frames": list(range(len(times)))}
        cases.append(
            Case(name, path, cylinder, mesh_indices(baked, baked.instances[-1].mesh), times, spec, baked, summary)
        )
    # The same full bake at another scene fps, sampled at fractional frames t * fps: pins the time mapping.
    full = cases[0]
    spec = {"path": str(full.path), "fps": SCENE_FPS, "frames": (times * SCENE_FPS).tolist()}
    cases.append(Case("full-at-24fps", full.path, cylinder, full.mesh_indices, times, spec, full.baked, full.summary))
    return cases


def key_times(asset: Asset, count: int) -> np.ndarray:
    """``count`` of the animation's key times, spread over the clip, as float32 seconds in float64."""
    keys = np.unique(np.concatenate([c.times for c in asset.animations[0].channels]).astype(np.float32))
    return keys[np.linspace(0, len(keys) - 1, min(count, len(keys))).round().astype(int)].astype(np.float64)


def skinned_cases(folder: Path) -> list[Case]:
    files = {"cylinder": folder / "cylinder.glb", "random": folder / "random.glb", "cesium": CESIUM}
    write_gltf(bent_cylinder(rings=20, segments=8), files["cylinder"])
    write_gltf(random_rig(seed=0, scale_range=(1.0, 1.0)), files["random"])  # unit scales: a rigid rig
    cases = []
    for name, path in files.items():
        asset = read_gltf(path)
        times = key_times(asset, 11 if name == "cylinder" else 6)
        for preserve_volume in (True, False):
            spec = {
                "path": str(path),
                "fps": SCENE_FPS,
                "frames": (times * SCENE_FPS).tolist(),
                "preserve_volume": preserve_volume,
            }
            label = f"{name}-{'dqs' if preserve_volume else 'lbs'}"
            cases.append(Case(label, path, asset, mesh_indices(asset, asset.instances[0].mesh), times, spec))
    return cases


@pytest.fixture(scope="module")
def cases(tmp_path_factory) -> dict[str, Case]:
    cases = bake_cases(tmp_path_factory.mktemp("blender")) + skinned_cases(tmp_path_factory.mktemp("skinned"))
    results = run_blender({"imports": [case.spec for case in cases]})["imports"]
    for case, result in zip(cases, results):
        case.result = result
    return {case.name: case for case in cases}


# --- helpers -----------------------------------------------------------------------------------------------------


def only_mesh(case: Case) -> dict[str, Any]:
    meshes = case.result["meshes"]
    assert len(meshes) == 1, f"{case.name}: expected one mesh object, Blender built {[m['name'] for m in meshes]}"
    return meshes[0]


def blender_frames(case: Case) -> np.ndarray:
    """Blender's evaluated vertices ``(F, N, 3)`` float64, world space, glTF axes."""
    mesh = only_mesh(case)
    return np.asarray(mesh["frames"], dtype=np.float64).reshape(len(case.times), mesh["vertex_count"], 3)


def in_blender_order(case: Case, per_primitive: list[np.ndarray]) -> np.ndarray:
    """Per-primitive arrays ``(..., N_p, 3)`` reordered and concatenated as Blender's importer builds the mesh."""
    orders = importer_vertex_order(case.mesh_indices)
    return np.concatenate([values[..., order, :] for values, order in zip(per_primitive, orders)], axis=-2)


def dqtool_pose(case: Case, method: str) -> np.ndarray:
    """dqtool's pose of the reference asset at the case's times, ``(F, N, 3)`` float64 in Blender's vertex order."""
    posed = pose_asset(case.reference, method, 0, case.times)
    return in_blender_order(case, [p.deformed.positions for p in posed])


def relative_error(case: Case, a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b, axis=-1).max() / model_size(case.reference))


def blender_hemisphere_dqs(asset: Asset, times: np.ndarray) -> np.ndarray:
    """Rigid DQS with Blender's sign rule: each influence flipped against the running weighted sum, slot order.

    Returns:
        ``(F, N, 3)`` float64 posed positions of the first skinned primitive.
    """
    primitive = asset.meshes[asset.instances[0].mesh].primitives[0]
    skin_matrices, _ = anim.skin_matrices(asset, asset.instances[0].skin, 0, times)
    dq, _ = dualquat.from_matrices(skin_matrices)  # (F, J, 8)
    joints = np.asarray(primitive.joints, np.int64)
    weights = np.asarray(primitive.weights, np.float64)
    blended = np.zeros((len(times), len(joints), 8))
    for slot in range(joints.shape[1]):
        influence = dq[:, joints[:, slot]]
        sign = np.where(np.sum(influence[..., :4] * blended[..., :4], axis=-1) < 0, -1.0, 1.0)
        blended += (sign * weights[:, slot])[..., None] * influence
    return dualquat.transform_points(blended, np.asarray(primitive.positions, np.float64)[None])


def one_hemisphere(asset: Asset, times: np.ndarray) -> np.ndarray:
    """``(F, N)`` bool: the vertex's influence rotations, aligned with its largest-weight one, pairwise agree in
    sign, so every hemisphere rule gives the same blend."""
    primitive = asset.meshes[asset.instances[0].mesh].primitives[0]
    skin_matrices, _ = anim.skin_matrices(asset, asset.instances[0].skin, 0, times)
    dq, _ = dualquat.from_matrices(skin_matrices)
    weights = np.asarray(primitive.weights, np.float64)
    rotations = dq[:, np.asarray(primitive.joints, np.int64), :4]  # (F, N, K, 4)
    pivot = np.take_along_axis(rotations, np.argmax(weights, axis=1)[None, :, None, None], axis=2)
    aligned = rotations * np.where(np.sum(rotations * pivot, axis=-1) < 0, -1.0, 1.0)[..., None]
    dots = np.einsum("fnki,fnli->fnkl", aligned, aligned)
    used = (weights[:, :, None] > 0) & (weights[:, None, :] > 0)
    return np.all((dots > 0) | ~used[None], axis=(-2, -1))


# --- 1. baked files ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", BAKE_CASES)
def test_baked_file_has_a_shape_key_per_frame_and_their_action(cases, name):
    case = cases[name]
    mesh = only_mesh(case)
    target_names = case.baked.meshes[case.baked.instances[-1].mesh].target_names
    assert len(target_names) == case.summary.targets == len(case.times)
    assert mesh["shape_keys"] == ["Basis"] + target_names
    assert mesh["shape_key_action"] is not None and mesh["shape_key_action_root"] == "KEY"
    assert sorted(mesh["shape_key_fcurves"]) == sorted(f'key_blocks["{n}"].value' for n in target_names)
    assert mesh["shape_key_interpolations"] == ["CONSTANT"]  # the bake's default STEP


@pytest.mark.parametrize("name", BAKE_CASES)
def test_only_the_corrective_bake_keeps_an_armature_modifier(cases, name):
    modifiers = only_mesh(cases[name])["modifiers"]
    if name.startswith("corrective"):
        assert [(m["type"], m["preserve_volume"]) for m in modifiers] == [("ARMATURE", False)]
    else:
        assert modifiers == []


@pytest.mark.parametrize("name", BAKE_CASES + ["full-at-24fps"])
def test_blender_shows_dqtools_compensated_pose_at_every_frame(cases, name):
    case = cases[name]
    expected = dqtool_pose(case, "dqs-bc")
    tolerance = QUANTIZED_TOLERANCE if name.endswith("quantized") else FLOAT_TOLERANCE
    assert relative_error(case, blender_frames(case), expected) < tolerance
    if name.startswith("corrective"):  # the shape keys matter: plain linear skinning is far off
        assert relative_error(case, dqtool_pose(case, "lbs"), expected) > 100 * tolerance


def test_importer_time_mapping_is_seconds_times_scene_fps(cases):
    at_24 = cases["full-at-24fps"]
    assert at_24.result["scene_fps"] == SCENE_FPS and cases["full"].result["scene_fps"] == BAKE_FPS
    np.testing.assert_allclose(blender_frames(at_24), blender_frames(cases["full"]), rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", BAKE_CASES + [f"{n}-lbs" for n in SKINNED_CASES])
def test_importer_keeps_referenced_vertices_in_index_order(cases, name):
    case = cases[name]
    asset = case.baked or case.reference
    mesh = asset.meshes[asset.instances[-1 if case.baked else 0].mesh]
    expected = in_blender_order(case, [np.asarray(p.positions, np.float64) for p in mesh.primitives])
    rest = np.asarray(only_mesh(case)["rest"]).reshape(-1, 3)
    assert relative_error(case, rest, expected) < FLOAT_TOLERANCE


# --- 2. dual quaternion skinning peer --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SKINNED_CASES)
def test_weights_are_normalised_as_blender_assumes(cases, name):
    for primitive in cases[f"{name}-dqs"].reference.meshes[0].primitives:
        np.testing.assert_allclose(np.asarray(primitive.weights, np.float64).sum(axis=1), 1.0, atol=1e-6)


@pytest.mark.parametrize("name", ["cylinder", "cesium"])
def test_preserve_volume_is_dqs_on_real_rigs(cases, name):
    case = cases[f"{name}-dqs"]
    blender, dqs, lbs = blender_frames(case), dqtool_pose(case, "dqs"), dqtool_pose(case, "lbs")
    assert relative_error(case, blender, dqs) < SKINNING_TOLERANCE
    assert relative_error(case, blender, lbs) > 100 * SKINNING_TOLERANCE  # the modifier did switch to DQS


@pytest.mark.parametrize("name", SKINNED_CASES)
def test_plain_armature_deform_is_lbs(cases, name):
    case = cases[f"{name}-lbs"]
    assert relative_error(case, blender_frames(case), dqtool_pose(case, "lbs")) < SKINNING_TOLERANCE


def test_preserve_volume_on_a_random_rigid_rig_differs_only_in_the_hemisphere_rule(cases):
    case = cases["random-dqs"]
    blender, dqs = blender_frames(case), dqtool_pose(case, "dqs")
    unambiguous = one_hemisphere(case.reference, case.times)
    assert unambiguous.mean() > 0.2  # 30% here: enough vertex-frames to make the first check meaningful
    assert relative_error(case, blender[unambiguous], dqs[unambiguous]) < SKINNING_TOLERANCE
    blender_rule = in_blender_order(case, [blender_hemisphere_dqs(case.reference, case.times)])
    assert relative_error(case, blender, blender_rule) < SKINNING_TOLERANCE
