"""What commands write: inputs and the files they refer to stay untouched, references stay valid, static poses
are the whole scene at that time."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from conftest import SHARED_ASSETS

from dqtool import animation as anim
from dqtool.bake.morph import bake
from dqtool.bake.sampling import BakeOptions
from dqtool.io import files
from dqtool.io.gltf import read_gltf, read_json, write_gltf
from dqtool.model import Instance, Mesh, Primitive
from dqtool.skinning.pipeline import pose_asset
from fixtures.rigs import bent_cylinder

PNG = bytes.fromhex(
    "89504e470d0a1a0a0000000d4948445200000001000000010806000000"
    "1f15c4890000000d49444154789c6360000002000154a24f5d0000000049454e44ae426082"
)


def cylinder_with_texture(folder):
    """A .gltf cylinder with its buffer in data.bin and an external texture tex.png."""
    asset = bent_cylinder(rings=10, segments=6)
    asset.passthrough["gltf"] = {
        "images": [{"uri": "tex.png"}],
        "textures": [{"source": 0}],
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
    }
    asset.meshes[0].primitives[0].material = 0
    (folder / "tex.png").write_bytes(PNG)
    path = folder / "rig.gltf"
    write_gltf(asset, path)
    document = json.loads(path.read_text())
    (folder / "rig.bin").rename(folder / "data.bin")
    document["buffers"][0]["uri"] = "data.bin"
    path.write_text(json.dumps(document))
    return path


def test_an_output_never_replaces_a_file_an_input_refers_to(tmp_path, run_cli):
    source = cylinder_with_texture(tmp_path)
    before = (tmp_path / "data.bin").read_bytes()
    code, _, err = run_cli("radii", source, "-o", tmp_path / "data.gltf")  # would write data.bin
    assert code == 2 and "refusing to overwrite" in err and "data.bin" in err
    assert (tmp_path / "data.bin").read_bytes() == before and not (tmp_path / "data.gltf").exists()


def test_image_uris_follow_the_output_to_another_folder(tmp_path, run_cli):
    source = cylinder_with_texture(tmp_path)
    (tmp_path / "out").mkdir()
    assert run_cli("radii", source, "-o", tmp_path / "out" / "rig.gltf")[0] == 0
    uri = read_json(tmp_path / "out" / "rig.gltf")["images"][0]["uri"]
    assert uri == "../tex.png" and (tmp_path / "out" / uri).read_bytes() == PNG


def with_rigid_prop(asset):
    """A rigid mesh (a copy of the cylinder's first ten vertices) parented to the animated elbow joint."""
    out = copy.deepcopy(asset)
    elbow = out.nodes.names.index("elbow")
    from dqtool.posed import append_root_node

    prop = append_root_node(out, "prop")
    out.nodes.parents[prop] = elbow
    out.scene_roots.remove(prop)
    source = out.meshes[0].primitives[0]
    out.meshes.append(Mesh(name="prop", primitives=[Primitive(positions=source.positions[:10].copy())]))
    out.instances.append(Instance(node=prop, mesh=len(out.meshes) - 1))
    return out, prop


def test_a_static_pose_puts_rigid_meshes_where_the_animation_has_them(tmp_path, run_cli):
    asset, prop = with_rigid_prop(bent_cylinder(rings=10, segments=6))
    source = tmp_path / "rig.glb"
    write_gltf(asset, source)
    assert run_cli("pose", source, "--time", "1", "-o", tmp_path / "posed.glb")[0] == 0
    static = read_gltf(tmp_path / "posed.glb")
    assert not static.animations and not static.skins
    moved = anim.global_matrices(static, None, np.zeros(1))[0, prop]
    expected = anim.global_matrices(read_gltf(source), 0, np.array([1.0]))[0, prop]
    np.testing.assert_allclose(moved, expected, atol=1e-6)
    assert not np.allclose(expected, anim.rest_global_matrices(read_gltf(source))[prop])


def test_a_static_pose_of_a_usd_rig_leaves_no_skeleton_behind(tmp_path, run_cli):
    pxr = pytest.importorskip("pxr")
    source = SHARED_ASSETS / "usd" / "usdImaging__usdImagingGL__testenv__testUsdImagingGLUsdSkel__arm.usda"
    out = tmp_path / "posed.usda"
    code, _, err = run_cli("pose", source, "--frame", "5", "-o", out)
    assert code == 0, err
    stage = pxr.Usd.Stage.Open(str(out))
    assert not [p for p in stage.Traverse() if p.IsA(pxr.UsdSkel.Skeleton) or p.HasAPI(pxr.UsdSkel.BindingAPI)]
    points = np.concatenate(
        [np.array(pxr.UsdGeom.Mesh(p).GetPointsAttr().Get()) for p in stage.Traverse() if p.IsA(pxr.UsdGeom.Mesh)]
    )
    expected = np.concatenate(
        [
            p.deformed.positions[0]
            for p in pose_asset(
                files.load(source), "dqs-bc", 0, [5 / pxr.Usd.Stage.Open(str(source)).GetTimeCodesPerSecond()]
            )
        ]
    )
    np.testing.assert_allclose(np.sort(points, axis=0), np.sort(expected, axis=0), atol=1e-5)


def test_corrective_bake_of_a_two_primitive_mesh_shared_by_two_skinned_nodes():
    asset = bent_cylinder(rings=10, segments=6)
    mesh = asset.meshes[0]
    mesh.primitives.append(copy.deepcopy(mesh.primitives[0]))
    from dqtool.posed import append_root_node

    second = append_root_node(asset, "second")
    asset.instances.append(Instance(node=second, mesh=0, skin=0))
    baked, summary = bake(asset, BakeOptions(fps=5.0, animations=[0], mode="corrective"))
    meshes = {i.node: i.mesh for i in baked.instances}
    assert len(set(meshes.values())) == 2  # each skinned node got its own copy
    for index in meshes.values():
        assert all(len(p.targets) == summary.targets for p in baked.meshes[index].primitives)
