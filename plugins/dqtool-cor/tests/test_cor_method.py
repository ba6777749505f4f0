"""The ``cor`` method through dqtool's hooks: what it keeps of LBS, what it fixes, its caches."""

from __future__ import annotations

import copy
import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("dqtool_cor")

import dqtool_cor
from dqtool_cor import cache

from benchmarks.scene import distance_to_segments, scene_figures
from dqtool import plugins
from dqtool.errors import UsageError
from dqtool.model import Nodes
from dqtool.skinning.base import SkinningJob
from dqtool.skinning.lbs import lbs
from dqtool.skinning.pipeline import build_job
from fixtures.rigs import bent_cylinder, random_rig


@pytest.fixture(autouse=True)
def cache_dir(tmp_path, monkeypatch):
    """Every test gets its own empty disk cache."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("DQTOOL_CACHE_DIR", str(folder))
    return folder / "cor"


@pytest.fixture
def run_cli():
    """Run ``dqtool ARGS`` in-process; returns (exit code, stdout, stderr)."""
    from click.testing import CliRunner

    from dqtool.cli.main import cli

    def run(*args):
        result = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
        return result.exit_code, result.stdout, result.stderr

    return run


def cor():
    return plugins.skinning_methods()["cor"]


def job_at(asset, times, animation=0):
    instance = asset.skinned_instances()[0]
    primitive = asset.meshes[instance.mesh].primitives[0]
    return build_job(asset, instance, primitive, animation, np.atleast_1d(np.asarray(times, dtype=np.float64)))


def last_key(asset):
    return job_at(asset, [asset.animations[0].end])


def test_the_method_comes_from_the_installed_plugin(run_cli):
    assert isinstance(cor(), dqtool_cor.CentresOfRotationSkinning)
    code, out, _ = run_cli("plugins", "--format", "json")
    assert code == 0
    entry = next(p for p in json.loads(out) if p["name"] == "dqtool-cor")
    assert entry["provides"]["skinning_methods"] == ["cor"]
    code, out, _ = run_cli("methods", "--format", "json")
    listed = next(m for m in json.loads(out) if m["name"] == "cor")
    assert [p["name"] for p in listed["parameters"]] == ["sigma", "epsilon"]


def test_a_rigid_rig_is_linear_blend_skinning():
    """One influence per vertex: no centre anywhere, and the formula is LBS (scaled joints included)."""
    asset = random_rig(seed=4, influences=1, vertices=120, frames=4)
    job = job_at(asset, np.linspace(0.0, asset.animations[0].end, 4))
    assert job.normals is not None
    result = cor().deform(job)
    expected = lbs(job)
    scale = np.abs(expected.positions).max()
    np.testing.assert_allclose(result.positions, expected.positions, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(result.normals, expected.normals, rtol=0, atol=1e-10)
    assert result.stats["centred_vertices"] == 0 and result.stats["linear_vertices"] == 120


def test_the_rest_pose_reproduces_the_rest_mesh():
    asset = random_rig(seed=5, influences=4, vertices=150)
    job = job_at(asset, [0.0], animation=None)
    result = cor().deform(job)
    assert result.stats["centred_vertices"] > 100
    np.testing.assert_allclose(
        result.positions[0], job.rest_positions, rtol=0, atol=1e-9 * np.abs(job.rest_positions).max()
    )
    cylinder = bent_cylinder()
    result = cor().deform(job_at(cylinder, [0.0]))
    np.testing.assert_allclose(result.positions[0], cylinder.meshes[0].primitives[0].positions, rtol=0, atol=1e-6)


def in_centimetres_under_a_scaled_root(asset):
    """The same rig authored in centimetres below a root scaled by 0.01 (rest skinning matrices: 0.01 I)."""
    out = copy.deepcopy(asset)
    nodes, skin = out.nodes, out.skins[0]
    root = len(nodes)
    parents = np.append(nodes.parents, -1)
    parents[[j for j in skin.joints if parents[j] < 0]] = root
    translation = np.vstack([nodes.translation, np.zeros((1, 3))])
    translation[skin.joints] *= 100.0
    out.nodes = Nodes(
        names=nodes.names + ["centimetres"],
        parents=parents,
        translation=translation,
        rotation=np.vstack([nodes.rotation, [[0.0, 0.0, 0.0, 1.0]]]),
        scale=np.vstack([nodes.scale, [[0.01, 0.01, 0.01]]]),
        extras=(nodes.extras or [{} for _ in range(root)]) + [{}],
    )
    skin.inverse_bind = np.diag([100.0, 100.0, 100.0, 1.0]) @ skin.inverse_bind @ np.diag([0.01, 0.01, 0.01, 1.0])
    primitive = out.meshes[0].primitives[0]
    primitive.positions = (np.asarray(primitive.positions, np.float64) * 100.0).astype(np.float32)
    out.scene_roots = [root if r in skin.joints else r for r in out.scene_roots]
    return out


def test_a_centimetre_rig_under_a_scaled_root_deforms_like_the_metre_rig():
    metres = bent_cylinder(rings=20, segments=12)
    centimetres = in_centimetres_under_a_scaled_root(metres)
    times = [0.0, 0.5, 1.0]
    expected = cor().deform(job_at(metres, times)).positions
    job = job_at(centimetres, times)
    got = cor().deform(job).positions
    np.testing.assert_allclose(got, expected, rtol=0, atol=2e-5)  # float32 positions scaled by 100
    np.testing.assert_allclose(got[0], job.rest_positions, rtol=0, atol=1e-9)


def test_centres_of_two_joint_vertices_lie_on_the_bone_axis():
    """The cylinder is symmetric about its axis, so the centre of a vertex weighted to root and elbow is on it."""
    asset = bent_cylinder()
    job = job_at(asset, [0.0])
    centres, _ = dqtool_cor.job_centres(job)
    weights = job.weights
    blended = (weights > 1e-3).sum(axis=1) == 2
    assert blended.sum() >= 10 * 32
    assert np.isfinite(centres.centres[blended]).all()
    radial = np.linalg.norm(centres.centres[blended][:, [0, 2]], axis=1)
    assert radial.max() < 1e-9
    # and near the vertex's own ring: within the weight transition around the elbow (y = 4)
    heights = centres.centres[blended, 1]
    assert np.abs(heights - job.positions[blended, 1]).max() < 1.0
    assert np.abs(heights - 4.0).max() < 2.0


@pytest.fixture
def bend_figures():
    asset = bent_cylinder(bend_deg=90.0)
    job = last_key(asset)
    rest = np.asarray(asset.meshes[0].primitives[0].positions, np.float64)
    triangles = asset.meshes[0].primitives[0].triangles()
    figures = {}
    for name in ("lbs", "dqs", "cor"):
        posed = plugins.skinning_methods()[name].deform(job).positions[0]
        figures[name] = scene_figures(
            rest, posed, triangles, job.joint_globals[0, :, :3, 3], job.joint_parents, job.rest_globals[1, :3, 3], 1.0
        )
    return figures


def test_a_90_degree_bend_keeps_volume_and_does_not_collapse_like_lbs(bend_figures):
    lbs_, dqs_, cor_ = bend_figures["lbs"], bend_figures["dqs"], bend_figures["cor"]
    assert abs(cor_.volume_ratio - 1.0) <= 0.01 < abs(lbs_.volume_ratio - 1.0)
    assert cor_.collapse > lbs_.collapse + 0.1  # the inside of the elbow does not sink like LBS's
    assert cor_.bulge_max < 0.8 * dqs_.bulge_max  # and the outside bulges less than DQS
    assert cor_.mean_error < min(lbs_.mean_error, dqs_.mean_error)


def test_a_90_degree_twist_does_not_candy_wrap():
    asset = bent_cylinder(bend_deg=0.0, twist_deg=90.0)
    job = last_key(asset)
    rest = np.asarray(asset.meshes[0].primitives[0].positions, np.float64)
    near_elbow = (np.abs(rest[:, 1] - 4.0) < 2.0) & (np.linalg.norm(rest[:, [0, 2]], axis=1) > 0.5)
    segments = np.stack([job.joint_globals[0, :-1, :3, 3], job.joint_globals[0, 1:, :3, 3]], axis=1)
    radius = {
        name: distance_to_segments(plugins.skinning_methods()[name].deform(job).positions[0][near_elbow], segments)
        for name in ("lbs", "cor")
    }
    assert radius["lbs"].min() < 0.75  # LBS pinches to cos(45°) r at the middle of the twist
    assert radius["cor"].min() > 0.99
    triangles = asset.meshes[0].primitives[0].triangles()
    figures = scene_figures(
        rest,
        cor().deform(job).positions[0],
        triangles,
        job.joint_globals[0, :, :3, 3],
        job.joint_parents,
        job.rest_globals[1, :3, 3],
        1.0,
    )
    assert abs(figures.volume_ratio - 1.0) < 0.005


def test_frames_at_once_equal_frame_by_frame_with_normals_and_tangents():
    asset = random_rig(seed=6, influences=3, vertices=200, frames=5)
    times = np.linspace(0.0, asset.animations[0].end, 5)
    job = job_at(asset, times)
    rng = np.random.default_rng(0)
    tangents = rng.normal(size=(len(job.joints), 3))
    job = dataclasses.replace(job, tangents=tangents / np.linalg.norm(tangents, axis=1, keepdims=True))
    together = cor().deform(job)
    for f, t in enumerate(times):
        one = cor().deform(dataclasses.replace(job_at(asset, [t]), tangents=job.tangents))
        np.testing.assert_allclose(together.positions[f], one.positions[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(together.normals[f], one.normals[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(together.tangents[f], one.tangents[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(together.normals, axis=-1), 1.0)


def test_normals_turn_with_the_blended_rotation():
    """Side normals of the bent cylinder are radial at rest and stay perpendicular to the limb after the bend."""
    asset = bent_cylinder(rings=20, segments=12)
    job = last_key(asset)
    result = cor().deform(job)
    far = job.positions[:, 1] > 7.0  # the forearm, rigid with the elbow: turned by 90° about z
    side = far & (np.abs(job.normals[:, 1]) < 1e-6)
    turned = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) @ job.normals[side].T
    np.testing.assert_allclose(result.normals[0, side], turned.T, atol=1e-6)


def test_the_disk_cache_is_hit_then_invalidated_by_a_weight_change(cache_dir, monkeypatch):
    asset = bent_cylinder(rings=20, segments=12)
    first = cor().deform(last_key(asset))
    assert first.stats["centres"] == "computed"
    files = sorted(cache_dir.glob("*.npy"))
    assert len(files) == 1 and not list(cache_dir.glob("*.tmp"))

    def no_precompute(*args, **kwargs):
        raise AssertionError("the centres should have come from the cache")

    monkeypatch.setattr(dqtool_cor, "optimized_centres", no_precompute)
    job = last_key(asset)  # a new command: a fresh job cache
    second = cor().deform(job)
    assert second.stats["centres"] == "disk"
    np.testing.assert_array_equal(second.positions, first.positions)
    assert cor().deform(job).stats["centres"] == "memory"  # the next frame batch of the same command

    monkeypatch.undo()
    monkeypatch.setenv("DQTOOL_CACHE_DIR", str(cache_dir.parent))
    primitive = asset.meshes[0].primitives[0]
    vertex = int(np.argmin(np.abs(primitive.weights[:, 0] - 0.5)))
    primitive.weights[vertex, :2] = [0.4, 0.6]
    third = cor().deform(last_key(asset))
    assert third.stats["centres"] == "computed"
    assert len(list(cache_dir.glob("*.npy"))) == 2
    assert not np.array_equal(third.positions, first.positions)


def test_a_damaged_cache_file_is_recomputed_and_replaced(cache_dir):
    asset = bent_cylinder(rings=10, segments=8)
    expected = cor().deform(last_key(asset)).positions
    (path,) = cache_dir.glob("*.npy")
    path.write_bytes(b"not a numpy file")
    result = cor().deform(last_key(asset))
    assert result.stats["centres"] == "computed"
    np.testing.assert_array_equal(result.positions, expected)
    assert np.load(path).shape == (len(expected[0]), 3)


def test_the_key_covers_every_input():
    positions = np.zeros((3, 3))
    triangles = np.array([[0, 1, 2]])
    joints = np.array([[0, 1]] * 3)
    weights = np.full((3, 2), 0.5)
    base = cache.content_key(positions, triangles, joints, weights, 0.1, 0.1)
    changed = [
        cache.content_key(positions + 1e-9, triangles, joints, weights, 0.1, 0.1),
        cache.content_key(positions, triangles[:, ::-1], joints, weights, 0.1, 0.1),
        cache.content_key(positions, triangles, joints[:, ::-1], weights, 0.1, 0.1),
        cache.content_key(positions, triangles, joints, weights * 0.9, 0.1, 0.1),
        cache.content_key(positions, triangles, joints, weights, 0.2, 0.1),
        cache.content_key(positions, triangles, joints, weights, 0.1, 0.2),
    ]
    assert len({base, *changed}) == 7


def test_options_are_checked():
    job = last_key(bent_cylinder(rings=4, segments=4))
    with pytest.raises(UsageError, match="sigma"):
        cor().deform(job, sigma=0.0)
    with pytest.raises(UsageError, match="epsilon"):
        cor().deform(job, epsilon=0.001)
    with pytest.raises(UsageError, match="does not take"):
        cor().deform(job, strength=1.0)


def test_pose_command_with_cor(run_cli, tmp_path):
    from dqtool.io.gltf import write_gltf

    path = tmp_path / "cylinder.glb"
    write_gltf(bent_cylinder(rings=20, segments=12), path)
    out = tmp_path / "posed.npy"
    code, _, err = run_cli(
        "pose", str(path), "--frame", "10", "--method", "cor", "--option", "sigma=0.1", "-o", str(out)
    )
    assert code == 0, err
    posed = np.load(out)
    assert posed.shape[-1] == 3 and np.isfinite(posed).all()


def rotation_z(degrees, translation):
    angle = np.radians(degrees)
    m = np.eye(4)
    m[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
    m[:3, 3] = translation
    return m


def test_rotations_are_blended_in_one_hemisphere():
    """Joints turned by 179° and 181° about z: their quaternions are nearly opposite, the blend is 180°."""
    positions = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    triangles = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    mats = np.stack([rotation_z(179.0, [0.1, 0.0, 0.0]), rotation_z(181.0, [0.0, 0.2, 0.0])])[None]
    job = SkinningJob(
        positions=positions,
        normals=None,
        tangents=None,
        joints=np.tile([0, 1], (4, 1)),
        weights=np.full((4, 2), 0.5),
        skin_matrices=mats,
        joint_globals=mats,
        joint_parents=np.array([-1, 0]),
        rest_globals=np.tile(np.eye(4), (2, 1, 1)),
        triangles=triangles,
    )
    result = cor().deform(job)
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    centre = (areas[:, None] * positions[triangles].mean(axis=1)).sum(axis=0) / areas.sum()  # equal similarities
    half_turn = rotation_z(180.0, [0.0, 0.0, 0.0])[:3, :3]
    moved_centre = 0.5 * (
        mats[0, 0, :3, :3] @ centre + mats[0, 0, :3, 3] + mats[0, 1, :3, :3] @ centre + mats[0, 1, :3, 3]
    )
    expected = (positions - centre) @ half_turn.T + moved_centre
    np.testing.assert_allclose(result.positions[0], expected, rtol=0, atol=1e-12)


def test_animated_morph_targets_keep_the_centres_of_the_unmorphed_bind_mesh(cache_dir):
    """With (F, N, 3) morphed positions the centres still come from the unmorphed bind mesh (recovered from the
    rest positions), and batches of other frames find them on disk."""
    centimetres = in_centimetres_under_a_scaled_root(bent_cylinder(rings=20, segments=12))

    def morphed(times):
        job = job_at(centimetres, times)
        offsets = np.zeros((len(times),) + job.positions.shape)
        offsets[-1, :, 0] = 50.0  # a morph target moving every vertex by +0.5 m along x in the last frame
        return dataclasses.replace(job, positions=job.positions + offsets)

    plain = job_at(centimetres, [0.5, 1.0])
    reference = cor().deform(plain)
    first = morphed([0.5, 1.0])
    result = cor().deform(first)
    assert result.stats["centres"] == "computed"
    np.testing.assert_allclose(
        dqtool_cor.job_centres(first)[0].centres, dqtool_cor.job_centres(plain)[0].centres, rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(result.positions[0], reference.positions[0], rtol=0, atol=1e-9)
    assert not np.allclose(result.positions[1], reference.positions[1])
    assert cor().deform(morphed([0.2, 0.7, 0.9])).stats["centres"] == "disk"  # other frames, same key
    assert len(list(cache_dir.glob("*.npy"))) == 2  # the plain bind mesh's and the recovered one's


def test_centres_belong_to_the_bind_mesh_when_the_rest_pose_differs():
    """A rig bound straight but resting bent: the centres are those of the straight (bind) mesh."""
    straight = bent_cylinder(rings=20, segments=12)
    resting_bent = copy.deepcopy(straight)
    resting_bent.nodes.rotation[1] = [0.0, 0.0, np.sin(np.radians(20)), np.cos(np.radians(20))]  # elbow at rest
    bind = dqtool_cor.job_centres(job_at(straight, [0.0]))[0]
    job = job_at(resting_bent, [0.0], animation=None)
    assert not np.allclose(job.rest_positions, job.positions, atol=1e-3)  # the rest pose is bent
    rest = dqtool_cor.job_centres(job)[0]
    np.testing.assert_allclose(rest.centres, bind.centres, rtol=0, atol=0)
