"""USD through the commands: convert round trips, bake to point caches against UsdSkel's baselines, USD time."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import GLTF_ASSETS, SHARED_ASSETS, asset_id

from dqtool.animation import model_size
from dqtool.io import files
from dqtool.skinning.pipeline import pose_asset

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom, UsdValidation  # noqa: E402

USD = SHARED_ASSETS / "usd"
BAKE_SCENE = "usd__usdSkel__testenv__testUsdSkelBakeSkinning__{}.usda"
BASELINE = "usd__usdSkel__testenv__testUsdSkelBakeSkinning__baseline__{}.baked.usda"


def key_times(asset, animation_index: int) -> np.ndarray:
    return np.unique(np.concatenate([c.times for c in asset.animations[animation_index].channels]))


def posed_everywhere(asset, method: str = "lbs") -> list[np.ndarray]:
    """Positions of every skinned primitive at every key time of every animation (the rest pose if none)."""
    if not asset.animations:
        return [np.concatenate([p.deformed.positions for p in pose_asset(asset, method, None, [0.0])], axis=1)]
    return [
        np.concatenate([p.deformed.positions for p in pose_asset(asset, method, a, key_times(asset, a))], axis=1)
        for a in range(len(asset.animations))
    ]


@pytest.mark.parametrize("path", [p for p in GLTF_ASSETS if "RecursiveSkeletons" not in p.name], ids=asset_id)
def test_gltf_to_usd_to_gltf_keeps_the_deformation(path, tmp_path, run_cli):
    usd, back = tmp_path / "rig.usda", tmp_path / "back.glb"
    assert run_cli("convert", path, usd)[0] == 0
    assert run_cli("convert", usd, back)[0] == 0
    original, returned = files.load(path), files.load(back)
    assert [a.name for a in returned.animations] == [a.name for a in original.animations]
    size = model_size(original)
    for before, after in zip(posed_everywhere(original), posed_everywhere(returned), strict=True):
        assert np.abs(after - before).max() <= 1e-5 * size


def test_recursive_skeletons_round_trip_at_its_keys(tmp_path):
    path = SHARED_ASSETS / "gltf" / "RecursiveSkeletons" / "RecursiveSkeletons.glb"
    original = files.load(path)
    files.save(original, tmp_path / "rig.usdc")
    files.save(files.load(tmp_path / "rig.usdc"), tmp_path / "back.glb")
    returned = files.load(tmp_path / "back.glb")
    times = key_times(original, 0)[::4]
    before = pose_asset(original, "lbs", 0, times)
    after = pose_asset(returned, "lbs", 0, times)
    size = model_size(original)
    for a, b in zip(before, after, strict=True):
        assert np.abs(a.deformed.positions - b.deformed.positions).max() <= 1e-5 * size


def baked_points(path, prim_path: str, codes) -> np.ndarray:
    stage = Usd.Stage.Open(str(path))
    attr = UsdGeom.Mesh(stage.GetPrimAtPath(prim_path)).GetPointsAttr()
    return np.array([np.array(attr.Get(code), dtype=np.float64) for code in codes])


def baked_normals(path, prim_path: str, codes) -> np.ndarray:
    stage = Usd.Stage.Open(str(path))
    attr = UsdGeom.Mesh(stage.GetPrimAtPath(prim_path)).GetNormalsAttr()
    unit = [np.array(attr.Get(code), dtype=np.float64) for code in codes if attr.Get(code) is not None]
    return np.array([n / np.linalg.norm(n, axis=1, keepdims=True) for n in unit])


@pytest.mark.parametrize("method,scene", [("lbs", "lbs"), ("dqs", "dqs")])
def test_bake_to_a_point_cache_matches_usdskel_baseline(method, scene, tmp_path, run_cli):
    source, out = USD / BAKE_SCENE.format(scene), tmp_path / f"{scene}.usda"
    code, _, err = run_cli("bake", source, "-o", out, "--method", method)
    assert code == 0, err
    baseline = USD / BASELINE.format(scene)
    stage = Usd.Stage.Open(str(baseline))
    cache = Usd.Stage.Open(str(out))
    assert cache.GetTimeCodesPerSecond() == stage.GetTimeCodesPerSecond()
    compared = compared_normals = 0
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh) or not cache.GetPrimAtPath(prim.GetPath()):
            continue
        codes = UsdGeom.Mesh(prim).GetPointsAttr().GetTimeSamples()
        if not codes:
            continue
        want = baked_points(baseline, str(prim.GetPath()), codes)
        got = baked_points(out, str(prim.GetPath()), codes)
        assert np.abs(got - want).max() <= 1e-5 * max(np.ptp(want.reshape(-1, 3), axis=0).max(), 1.0)
        compared += 1
        if UsdGeom.Mesh(prim).GetNormalsInterpolation() == UsdGeom.Tokens.vertex:
            want_n = baked_normals(baseline, str(prim.GetPath()), codes)
            got_n = baked_normals(out, str(prim.GetPath()), codes)
            if len(want_n) and want_n.shape == got_n.shape:
                assert np.abs(got_n - want_n).max() <= 1e-5  # a rigid rig: UsdSkel and dqtool agree on normals
                compared_normals += 1
    assert compared >= 1 and compared_normals >= 1
    assert not any(p.HasAPI(pxr.UsdSkel.BindingAPI) for p in cache.Traverse())
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    found = UsdValidation.ValidationContext(validators).Validate(cache)
    assert [e.GetMessage() for e in found if e.GetType() == UsdValidation.ValidationErrorType.Error] == []


def test_gltf_bake_to_usd_uses_fps_as_time_codes(tmp_path, run_cli):
    from dqtool.io.gltf import write_gltf
    from fixtures.rigs import bent_cylinder

    source = tmp_path / "cylinder.glb"
    write_gltf(bent_cylinder(rings=20, segments=8), source)
    out = tmp_path / "cache.usdc"
    assert run_cli("bake", source, "-o", out, "--fps", "20")[0] == 0
    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == 20 and stage.GetFramesPerSecond() == 20
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, 20)
    mesh = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    assert mesh.GetPointsAttr().GetTimeSamples() == list(range(21))
    want = pose_asset(files.load(source), "dqs-bc", 0, [0.35])[0].deformed.positions[0]
    np.testing.assert_allclose(np.array(mesh.GetPointsAttr().Get(7)), want, atol=1e-5)


def test_pose_frame_on_usd_input_is_a_time_code(tmp_path, run_cli):
    source = USD / BAKE_SCENE.format("lbs")
    stage = Usd.Stage.Open(str(source))
    rate = stage.GetTimeCodesPerSecond()
    assert run_cli("pose", source, "--frame", "12", "--method", "lbs", "-o", tmp_path / "f.npy")[0] == 0
    assert run_cli("pose", source, "--time", str(12 / rate), "--method", "lbs", "-o", tmp_path / "t.npy")[0] == 0
    np.testing.assert_array_equal(np.load(tmp_path / "f.npy"), np.load(tmp_path / "t.npy"))


def test_a_point_cache_holds_one_animation(tmp_path, run_cli):
    path = SHARED_ASSETS / "gltf" / "KenneyMiniCharacterFemaleA" / "character-female-a.glb"
    code, _, err = run_cli("bake", path, "-o", tmp_path / "all.usda", "--animation", "all")
    assert code == 2 and "one animation" in err


def test_commands_say_what_the_reader_repaired(tmp_path, run_cli):
    source = USD / "usdImaging__usdImagingGL__testenv__testUsdImagingGLUsdSkel__arm.usda"
    code, _, err = run_cli("pose", source, "--frame", "3", "-o", tmp_path / "p.npy")
    assert code == 0 and "dqtool: warning:" in err and "not unit quaternions (normalised" in err


def test_a_prim_added_under_a_moved_source_root_lands_where_its_node_is(tmp_path):
    """The writer adds prims under the source's root prim; their transform is relative to that prim's world."""
    from dqtool.io.usd import write_usd
    from dqtool.posed import with_static_meshes

    stage = Usd.Stage.Open(str(USD / "usdImaging__usdImagingGL__testenv__testUsdImagingGLUsdSkel__arm.usda"))
    stage.GetRootLayer().Export(str(tmp_path / "arm.usda"))
    moved = Usd.Stage.Open(str(tmp_path / "arm.usda"))
    UsdGeom.Xformable(moved.GetPrimAtPath("/Model")).AddTranslateOp(UsdGeom.XformOp.PrecisionDouble, "moved").Set(
        (10, 0, 0)
    )
    moved.Save()
    asset = files.load(tmp_path / "arm.usda")
    posed = pose_asset(asset, "lbs", 0, [0.0])
    static, new_nodes = with_static_meshes(asset, posed, lambda item, p: p, "copy")  # rest-pose copies
    write_usd(static, tmp_path / "out.usda")
    out = Usd.Stage.Open(str(tmp_path / "out.usda"))
    cache = UsdGeom.XformCache()
    added = [p for p in out.Traverse() if p.GetName().endswith("_copy") and p.IsA(UsdGeom.Mesh)]
    assert added
    for prim in added:
        world = np.array(cache.GetLocalToWorldTransform(prim)).T  # column-vector convention
        np.testing.assert_allclose(world, np.eye(4), atol=1e-9)  # new root nodes are at the world origin
