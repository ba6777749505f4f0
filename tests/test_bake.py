"""Baking into morph targets: frame by frame against pose, in both modes; validity; size; morphs folded in."""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest
from conftest import SHARED_ASSETS
from gltf_validator import errors, validate_many, validator_available

from dqtool import animation as anim
from dqtool.animation import model_size
from dqtool.bake.morph import bake
from dqtool.bake.sampling import BakeOptions
from dqtool.bake.sizes import accessor_views
from dqtool.io.gltf import read_gltf, read_json, write_gltf
from dqtool.model import Channel, TargetSelection
from dqtool.skinning.pipeline import morphed_attributes, pose_asset
from fixtures.rigs import bent_cylinder

CESIUM = SHARED_ASSETS / "gltf" / "CesiumMan" / "CesiumMan.glb"
FIGURE = SHARED_ASSETS / "gltf" / "RiggedFigure" / "RiggedFigure.glb"
FPS = 10.0


def with_animated_morph(asset):
    """The cylinder with one input morph target (a bulge of the tip) whose weight is animated 0 -> 1."""
    primitive = asset.meshes[0].primitives[0]
    delta = np.zeros_like(primitive.positions)
    delta[:, 0] = 0.2 * (primitive.positions[:, 1] > 6.0)
    primitive.targets = [{"POSITION": delta.astype(np.float32)}]
    asset.meshes[0].weights = np.zeros(1)
    node = asset.instances[0].node
    channel = Channel(node=node, path="weights", times=np.array([0.0, 1.0]), values=np.array([[0.0], [1.0]]))
    asset.animations[0].channels.append(channel)
    return asset


def reference_frames(asset, animation_index, method="dqs-bc", options=None):
    times = anim.frame_times(asset.animations[animation_index], FPS)
    posed = pose_asset(asset, method, animation_index, times, options)
    return times, np.concatenate([p.deformed.positions for p in posed], axis=1)


def shown_by_viewer_full(baked, times):
    """What a glTF viewer shows of a full bake: the static baked meshes with their morph weights applied."""
    frames = []
    for instance in baked.instances:
        if not baked.meshes[instance.mesh].name.endswith("_baked"):
            continue
        for primitive in baked.meshes[instance.mesh].primitives:
            positions, _, _ = morphed_attributes(baked, instance, primitive, 0, times)
            frames.append(np.broadcast_to(positions, (len(times),) + primitive.positions.shape))
    return np.concatenate(frames, axis=1)


@pytest.fixture(scope="module")
def cylinder():
    return with_animated_morph(bent_cylinder(rings=40, segments=16))


@pytest.mark.parametrize("interpolation", ["step", "linear"])
def test_full_bake_reproduces_pose_at_every_frame(cylinder, tmp_path, interpolation):
    baked, summary = bake(cylinder, BakeOptions(fps=FPS, animations=[0], interpolation=interpolation))
    path = tmp_path / "full.glb"
    write_gltf(baked, path)
    reread = read_gltf(path)
    times, expected = reference_frames(cylinder, 0)
    shown = shown_by_viewer_full(reread, times)
    assert np.abs(shown - expected).max() < 1e-5 * model_size(cylinder)
    assert summary.targets == len(times) and not reread.skins


def test_full_bake_blends_adjacent_frames_with_linear_interpolation(cylinder):
    baked, _ = bake(cylinder, BakeOptions(fps=FPS, animations=[0], interpolation="linear"))
    node = baked.instances[-1].node
    middle = anim.morph_weights(baked, node, 0, np.array([0.25]))[0]
    np.testing.assert_allclose(middle[2:4], [0.5, 0.5], atol=1e-6)  # key times are float32
    assert np.count_nonzero(middle) == 2
    step, _ = bake(cylinder, BakeOptions(fps=FPS, animations=[0], interpolation="step"))
    held = anim.morph_weights(step, step.instances[-1].node, 0, np.array([0.25]))[0]
    assert held[2] == 1.0 and np.count_nonzero(held) == 1


def test_corrective_bake_makes_linear_skinning_show_the_compensated_pose(cylinder, tmp_path):
    baked, summary = bake(cylinder, BakeOptions(fps=FPS, animations=[0], mode="corrective"))
    path = tmp_path / "corrective.glb"
    write_gltf(baked, path)
    reread = read_gltf(path)
    assert len(reread.skins) == 1
    times, expected = reference_frames(cylinder, 0)
    _, shown = reference_frames(reread, 0, method="lbs")
    assert np.abs(shown - expected).max() < 1e-5 * model_size(cylinder)
    _, plain_lbs = reference_frames(cylinder, 0, method="lbs")
    assert np.abs(plain_lbs - expected).max() > 1e-2  # the correction is not trivially zero
    assert summary.fallback_vertex_frames == 0


@pytest.mark.skipif(not FIGURE.exists(), reason="shared assets not present")
def test_corrective_deltas_are_zero_where_one_bone_drives_the_vertex():
    source = read_gltf(FIGURE)
    baked, summary = bake(source, BakeOptions(fps=FPS, animations=[0], mode="corrective"))
    instance = baked.skinned_instances()[0]
    primitive = baked.meshes[instance.mesh].primitives[0]
    single = (primitive.weights > 0).sum(axis=1) == 1
    assert single.any()
    for target in primitive.targets:
        assert not target["POSITION"][single].any()
    assert summary.zero_delta_share >= single.mean()


@pytest.mark.skipif(not CESIUM.exists(), reason="shared assets not present")
def test_corrective_bake_of_a_real_asset_matches_pose(tmp_path):
    source = read_gltf(CESIUM)
    baked, _ = bake(source, BakeOptions(fps=5.0, animations=[0], mode="corrective"))
    path = tmp_path / "cesium.glb"
    write_gltf(baked, path)
    reread = read_gltf(path)
    times = anim.frame_times(source.animations[0], 5.0)
    expected = pose_asset(source, "dqs-bc", 0, times)[0].deformed.positions
    shown = pose_asset(reread, "lbs", 0, times)[0].deformed.positions
    assert np.abs(shown - expected).max() < 1e-5 * model_size(source)


def test_the_weights_animation_is_stored_sparse(cylinder, tmp_path):
    baked, _ = bake(cylinder, BakeOptions(fps=FPS, animations=[0], mode="corrective"))
    path = tmp_path / "sparse.glb"
    write_gltf(baked, path, sparse=True)
    document = read_json(path)
    samplers = document["animations"][0]["samplers"]
    outputs = [
        samplers[c["sampler"]]["output"]
        for c in document["animations"][0]["channels"]
        if c["target"]["path"] == "weights"
    ]
    assert outputs and all(document["accessors"][i]["sparse"]["count"] == 11 for i in outputs)


@pytest.mark.skipif(not FIGURE.exists(), reason="shared assets not present")
def test_sparse_targets_are_smaller_and_read_back_equal(tmp_path):
    baked, _ = bake(read_gltf(FIGURE), BakeOptions(fps=FPS, animations=[0], mode="corrective"))
    dense, sparse = tmp_path / "dense.glb", tmp_path / "sparse.glb"
    write_gltf(baked, dense, sparse=False)
    write_gltf(baked, sparse, sparse=True)
    assert sparse.stat().st_size < 0.9 * dense.stat().st_size
    mesh = baked.skinned_instances()[0].mesh
    for got, want in zip(
        read_gltf(sparse).meshes[mesh].primitives[0].targets, read_gltf(dense).meshes[mesh].primitives[0].targets
    ):
        np.testing.assert_array_equal(got["POSITION"], want["POSITION"])


def test_quantized_targets_stay_within_quantization_error(cylinder, tmp_path):
    baked, _ = bake(cylinder, BakeOptions(fps=FPS, animations=[0], mode="corrective"))
    path = tmp_path / "quantized.glb"
    write_gltf(baked, path, quantize_targets=True)
    assert "KHR_mesh_quantization" in read_json(path)["extensionsRequired"]
    got = read_gltf(path).meshes[0].primitives[0].targets[5]["POSITION"]
    want = baked.meshes[0].primitives[0].targets[5]["POSITION"]
    assert np.abs(got - want).max() <= 1.0 / 32767 + 1e-7


@pytest.mark.skipif(not validator_available(), reason="gltf-validator not installed (npm install)")
def test_every_bake_output_passes_the_khronos_validator(cylinder, tmp_path):
    paths = []
    for mode in ("full", "corrective"):
        baked, _ = bake(cylinder, BakeOptions(fps=FPS, animations=[0], mode=mode))
        for sparse in (True, False):
            for quantize in (False, True):
                path = tmp_path / f"{mode}-{sparse}-{quantize}.glb"
                write_gltf(baked, path, sparse=sparse, quantize_targets=quantize)
                paths.append(path)
    if CESIUM.exists():
        source = read_gltf(CESIUM)
        for mode in ("full", "corrective"):
            baked, _ = bake(source, BakeOptions(fps=5.0, animations=[0], mode=mode))
            path = tmp_path / f"cesium-{mode}.gltf"
            write_gltf(baked, path)
            paths.append(path)
    if FIGURE.exists():
        baked, _ = bake(read_gltf(FIGURE), BakeOptions(fps=FPS, animations=[0], mode="corrective"))
        path = tmp_path / "figure-corrective.glb"
        write_gltf(baked, path)
        assert any("sparse" in a and "bufferView" not in a for a in read_json(path)["accessors"])
        paths.append(path)
    for path, report in zip(paths, validate_many(paths)):
        assert errors(report) == [], path.name


def test_bake_cli_writes_a_summary_and_refuses_an_asset_without_skin(run_cli, tmp_path):
    source = tmp_path / "cylinder.glb"
    write_gltf(bent_cylinder(rings=20, segments=8), source)
    code, _, err = run_cli("bake", source, "-o", tmp_path / "baked.glb", "--fps", "10", "--mode", "corrective")
    assert code == 0
    assert "11 frames" in err and "morph targets:" in err
    static = tmp_path / "static.glb"
    run_cli("pose", source, "--frame", "0", "-o", static)
    code, _, err = run_cli("bake", static, "-o", tmp_path / "again.glb")
    assert code == 2 and "no skinned mesh" in err
    assert not (tmp_path / "again.glb").exists()


def test_joint_radii_are_computed_once_per_primitive_across_frame_batches(cylinder, monkeypatch):
    import dqtool.skinning.compensation as compensation

    calls = []
    real = compensation.joint_radii
    monkeypatch.setattr(compensation, "joint_radii", lambda *a, **k: calls.append(1) or real(*a, **k))
    bake(cylinder, BakeOptions(fps=FPS, animations=[0], batch_frames=3))
    assert len(calls) == 1


def test_corrective_normals_make_linear_skinning_show_the_compensated_normals(cylinder):
    baked, _ = bake(cylinder, BakeOptions(fps=FPS, animations=[0], mode="corrective"))
    times = anim.frame_times(cylinder.animations[0], FPS)
    expected = pose_asset(cylinder, "dqs-bc", 0, times)[0].deformed.normals
    shown = pose_asset(baked, "lbs", 0, times)[0].deformed.normals
    assert np.abs(shown - expected).max() < 1e-5


def test_all_animations_bake_into_one_target_list_with_a_clip_each(cylinder, tmp_path):
    two = two_clips(cylinder)
    baked, summary = bake(two, BakeOptions(fps=FPS, animations=[0, 1]))
    assert summary.frames == {"bend": 11, "unbend": 11} and summary.targets == 22
    path = tmp_path / "two.glb"
    write_gltf(baked, path)
    reread = read_gltf(path)
    assert [a.name for a in reread.animations] == ["bend", "unbend"]
    times, expected = reference_frames(two, 1)
    node = reread.instances[-1].node
    weights = anim.morph_weights(reread, node, 1, times)
    assert np.all(weights[:, :11] == 0) and np.allclose(weights[:, 11:], np.eye(11))
    instance = reread.instances[-1]
    shown, _, _ = morphed_attributes(reread, instance, reread.meshes[instance.mesh].primitives[0], 1, times)
    assert np.abs(shown - expected).max() < 1e-5 * model_size(two)


def two_clips(cylinder):
    """The cylinder with a second clip, its bend played backwards."""
    two = copy.deepcopy(cylinder)
    back = copy.deepcopy(two.animations[0])
    back.name = "unbend"
    for channel in back.channels:
        channel.values = channel.values[::-1].copy()
    two.animations.append(back)
    return two


@pytest.mark.parametrize("sparse", [True, False], ids=["sparse", "dense"])
def test_a_baked_weights_animation_is_written_as_its_dense_array_would_be(cylinder, tmp_path, sparse):
    baked, _ = bake(two_clips(cylinder), BakeOptions(fps=FPS, animations=[0, 1]))
    held = copy.deepcopy(baked)
    for clip, animation in enumerate(held.animations):
        for channel in animation.channels:
            if channel.path == "weights":
                assert isinstance(channel.values, TargetSelection)
                channel.values = np.asarray(channel.values)
                assert channel.values.shape == (11, 22)
                np.testing.assert_array_equal(channel.values[:, 11 * clip : 11 * clip + 11], np.eye(11))
                assert channel.values.sum() == 11
    write_gltf(baked, tmp_path / "selection.glb", sparse=sparse)
    write_gltf(held, tmp_path / "array.glb", sparse=sparse)
    assert (tmp_path / "selection.glb").read_bytes() == (tmp_path / "array.glb").read_bytes()


def test_writing_a_bake_takes_memory_in_proportion_to_the_clip_not_its_square(tmp_path):
    """The weights animation of F frames is F x F numbers (3,001 frames: 36 MB as float32); writing a clip
    twice as long takes twice the memory (the targets), not four times."""
    import tracemalloc

    peaks = []
    for seconds in (50.0, 100.0):  # 1,501 and 3,001 frames at 30 fps
        rig = bent_cylinder(rings=4, segments=4)
        for channel in rig.animations[0].channels:
            channel.times = channel.times * seconds
        baked, _ = bake(rig, BakeOptions(fps=30.0, animations=[0]))
        tracemalloc.start()
        try:
            write_gltf(baked, tmp_path / "long.glb")
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
    assert peaks[1] < 2.5 * peaks[0]
    assert read_json(tmp_path / "long.glb")["accessors"][-1]["sparse"]["count"] == 3001


def test_the_size_breakdown_counts_the_bytes_a_compressed_file_holds(run_cli, tmp_path):
    source = tmp_path / "cylinder.glb"
    write_gltf(bent_cylinder(rings=20, segments=8), source)
    reported = {}
    for compress in ("none", "meshopt"):
        out = tmp_path / f"{compress}.glb"
        extra = () if compress == "none" else ("--compress", compress)
        code, _, err = run_cli("bake", source, "-o", out, "--fps", "10", "--mode", "corrective", *extra)
        assert code == 0
        reported[compress] = {part: int(size) for part, size in re.findall(r"^  ([a-z ]+): (\d+) bytes$", err, re.M)}
    plain, packed = reported["none"], reported["meshopt"]
    assert packed["file"] < plain["file"] and packed["morph targets"] < plain["morph targets"]
    for parts in (plain, packed):
        assert sum(size for part, size in parts.items() if part != "file") <= parts["file"]
    document = read_json(tmp_path / "meshopt.glb")
    target_views = {
        view
        for target in document["meshes"][0]["primitives"][0]["targets"]
        for accessor in target.values()
        for view in accessor_views(document["accessors"][accessor])
    }
    views = [document["bufferViews"][v] for v in target_views]
    stored = [view.get("extensions", {}).get("EXT_meshopt_compression", view) for view in views]
    assert any(s is not v for s, v in zip(stored, views))  # the codec shrank some (it leaves others plain)
    assert packed["morph targets"] == sum(s["byteLength"] for s in stored)
