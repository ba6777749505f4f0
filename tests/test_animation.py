"""Tests for dqtool.animation: interpolation, clamping, batching and transform composition."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dqtool import animation as anim
from dqtool.errors import InputError, UsageError
from dqtool.mathx import quat
from dqtool.model import Animation, Asset, Channel, Instance, Mesh, Nodes, Primitive, Skin


def axis_angle(axis, degrees):
    axis = np.asarray(axis, dtype=np.float64)
    half = np.radians(degrees) / 2
    return np.append(axis / np.linalg.norm(axis) * np.sin(half), np.cos(half))


def same_rotation(a, b, atol=1e-12):
    """Quaternions equal up to sign."""
    return np.allclose(a, b, atol=atol) or np.allclose(a, -b, atol=atol)


def scalar_channel(times, values, interpolation, path="translation"):
    return Channel(0, path, np.asarray(times, float), np.asarray(values, float), interpolation)


def small_asset(with_matrix=True):
    """Five nodes: 0 -> 1 -> 2, 0 -> 3, and 4 a separate root given by a sheared matrix; one skinned mesh on 4."""
    rng = np.random.default_rng(7)
    rotation = quat.normalize(rng.normal(size=(5, 4)))
    sheared = np.eye(4)
    sheared[:3, :3] = [[1.0, 0.4, 0.0], [0.0, 2.0, 0.3], [0.1, 0.0, 0.5]]
    sheared[:3, 3] = [1.0, -2.0, 3.0]
    nodes = Nodes(
        names=["a", "b", "c", "d", "m"],
        parents=np.array([-1, 0, 1, 0, -1]),
        translation=rng.normal(size=(5, 3)),
        rotation=rotation,
        scale=rng.uniform(0.5, 2.0, size=(5, 3)),
        matrix=np.broadcast_to(sheared, (5, 4, 4)).copy() if with_matrix else None,
        has_matrix=np.array([False, False, False, False, True]) if with_matrix else None,
        extras=[{} for _ in range(5)],
    )
    channels = [
        Channel(1, "rotation", np.array([0.0, 1.0]), np.stack([axis_angle([0, 0, 1], 0), axis_angle([0, 0, 1], 170)])),
        Channel(2, "translation", np.array([0.5, 2.0]), np.array([[0.0, 1.0, 0.0], [2.0, 1.0, 0.0]])),
        Channel(3, "scale", np.array([0.0, 1.0, 2.0]), np.array([[1, 1, 1], [2, 2, 2], [1, 3, 1.0]]), "STEP"),
        Channel(4, "weights", np.array([0.0, 2.0]), np.array([[0.0, 1.0], [1.0, 0.0]])),
    ]
    primitive = Primitive(
        positions=np.zeros((3, 3), np.float32),
        targets=[{"POSITION": np.zeros((3, 3), np.float32)}, {"POSITION": np.ones((3, 3), np.float32)}],
    )
    rest = naive_globals(nodes, local_rest(nodes))
    skin = Skin("s", np.array([0, 1, 2, 3]), np.linalg.inv(rest[:4]))
    return Asset(
        nodes=nodes,
        skins=[skin],
        meshes=[Mesh("m", [primitive], weights=np.array([0.25, 0.5]))],
        instances=[Instance(4, 0, 0)],
        animations=[Animation("clip", channels)],
        scene_roots=[0, 4],
    )


def local_rest(nodes):
    local = quat.compose(nodes.translation, quat.normalize(nodes.rotation), nodes.scale)
    if nodes.has_matrix is not None:
        local[nodes.has_matrix] = nodes.matrix[nodes.has_matrix]
    return local


def naive_globals(nodes, local):
    """World transforms by walking each node's ancestor chain (independent of the level-order composition)."""
    out = np.empty_like(local)
    for node in range(len(nodes)):
        matrix, current = local[node], int(nodes.parents[node])
        while current >= 0:
            matrix = local[current] @ matrix
            current = int(nodes.parents[current])
        out[node] = matrix
    return out


# --- sample_channel ---------------------------------------------------------------------------------------------


def test_step_holds_the_last_key_and_clamps():
    channel = scalar_channel([0.0, 1.0, 3.0], [[1.0], [2.0], [5.0]], "STEP")
    got = anim.sample_channel(channel, [-1.0, 0.0, 0.5, 1.0, 2.9, 3.0, 4.0])
    np.testing.assert_array_equal(got[:, 0], [1, 1, 1, 2, 2, 5, 5])


def test_linear_interpolates_and_clamps():
    channel = scalar_channel([0.0, 1.0, 3.0], [[1.0, 0.0], [2.0, 10.0], [5.0, 0.0]], "LINEAR")
    got = anim.sample_channel(channel, [-2.0, 0.25, 1.0, 2.0, 2.5, 9.0])
    expected = [[1.0, 0.0], [1.25, 2.5], [2.0, 10.0], [3.5, 5.0], [4.25, 2.5], [5.0, 0.0]]
    np.testing.assert_allclose(got, expected, atol=1e-14)


def test_linear_rotation_is_slerp():
    keys = np.stack([axis_angle([0, 0, 1], 0), axis_angle([0, 0, 1], 90)])
    got = anim.sample_channel(scalar_channel([0.0, 2.0], keys, "LINEAR", "rotation"), [0.5, 1.0, 1.5])
    for value, degrees in zip(got, (22.5, 45.0, 67.5)):
        assert same_rotation(value, axis_angle([0, 0, 1], degrees))


def test_linear_rotation_takes_the_short_way_for_negated_keys():
    target = axis_angle([1, 1, 0], 100)
    negated = np.stack([axis_angle([0, 0, 1], 0), -target])
    plain = np.stack([axis_angle([0, 0, 1], 0), target])
    a = anim.sample_channel(scalar_channel([0.0, 1.0], negated, "LINEAR", "rotation"), [0.5])[0]
    b = anim.sample_channel(scalar_channel([0.0, 1.0], plain, "LINEAR", "rotation"), [0.5])[0]
    assert same_rotation(a, b)
    assert same_rotation(a, axis_angle([1, 1, 0], 50))


def test_linear_rotation_past_180_degrees_goes_the_short_way():
    keys = np.stack([axis_angle([0, 0, 1], 0), axis_angle([0, 0, 1], 270)])  # same as -90 degrees
    got = anim.sample_channel(scalar_channel([0.0, 1.0], keys, "LINEAR", "rotation"), [0.5])[0]
    assert same_rotation(got, axis_angle([0, 0, 1], -45))


def bezier_hermite(p0, m0, p1, m1, u):
    """Independent scalar cubic Hermite: the same curve as a Bezier curve, by de Casteljau."""
    points = [p0, p0 + m0 / 3, p1 - m1 / 3, p1]
    while len(points) > 1:
        points = [(1 - u) * a + u * b for a, b in zip(points, points[1:])]
    return points[0]


def test_cubicspline_matches_scalar_hermite_with_non_uniform_keys():
    rng = np.random.default_rng(3)
    keys = np.array([0.0, 0.5, 2.0, 2.25])
    values = rng.normal(size=(4, 3, 2))  # in-tangent, value, out-tangent; 2 components
    times = np.linspace(-0.5, 2.75, 53)
    got = anim.sample_channel(scalar_channel(keys, values, "CUBICSPLINE"), times)
    for f, t in enumerate(times):
        for c in range(2):
            if t <= keys[0]:
                expected = values[0, 1, c]
            elif t >= keys[-1]:
                expected = values[-1, 1, c]
            else:
                k = int(np.flatnonzero(keys <= t)[-1])
                interval = keys[k + 1] - keys[k]
                u = (t - keys[k]) / interval
                expected = bezier_hermite(
                    values[k, 1, c], values[k, 2, c] * interval, values[k + 1, 1, c], values[k + 1, 0, c] * interval, u
                )
            assert got[f, c] == pytest.approx(expected, abs=1e-12)


def test_cubicspline_passes_through_keys():
    rng = np.random.default_rng(4)
    keys = np.array([0.0, 0.3, 1.7])
    values = rng.normal(size=(3, 3, 3))
    got = anim.sample_channel(scalar_channel(keys, values, "CUBICSPLINE"), keys)
    np.testing.assert_allclose(got, values[:, 1], atol=1e-14)


def test_cubicspline_rotation_is_renormalised():
    rng = np.random.default_rng(5)
    values = rng.normal(size=(3, 3, 4))
    values[:, 1] = quat.normalize(values[:, 1])
    got = anim.sample_channel(scalar_channel([0.0, 1.0, 4.0], values, "CUBICSPLINE", "rotation"), [0.3, 2.0])
    np.testing.assert_allclose(np.linalg.norm(got, axis=-1), 1.0, atol=1e-14)


@pytest.mark.parametrize("interpolation", ["STEP", "LINEAR", "CUBICSPLINE"])
def test_single_key_is_constant(interpolation):
    values = np.array([[[9.0, 9.0, 9.0], [1.0, 2.0, 3.0], [9.0, 9.0, 9.0]]])
    values = values if interpolation == "CUBICSPLINE" else values[:, 1]
    got = anim.sample_channel(scalar_channel([0.7], values, interpolation), [-1.0, 0.7, 5.0])
    np.testing.assert_array_equal(got, [[1.0, 2.0, 3.0]] * 3)


def test_channel_errors():
    with pytest.raises(InputError, match="do not fit"):
        anim.sample_channel(scalar_channel([0.0, 1.0], [[1.0, 2.0, 3.0]], "LINEAR"), [0.0])
    with pytest.raises(InputError, match="unknown interpolation"):
        anim.sample_channel(scalar_channel([0.0], [[1.0]], "BEZIER"), [0.0])
    with pytest.raises(InputError, match="not increasing"):
        anim.sample_channel(scalar_channel([1.0, 0.0], [[1.0], [2.0]], "LINEAR"), [0.0])


# --- frame_times ------------------------------------------------------------------------------------------------


def clip(start, end):
    return Animation("a", [scalar_channel([start, end], [[0.0], [1.0]], "LINEAR")])


def test_frame_times_end_on_a_step_is_not_duplicated():
    np.testing.assert_allclose(anim.frame_times(clip(0.0, 1.0), 4), [0, 0.25, 0.5, 0.75, 1.0])
    times = anim.frame_times(clip(0.0, 0.1 * 3), 10)  # 0.30000000000000004 * 10 is not exactly 3
    assert len(times) == 4 and times[-1] == 0.1 * 3


def test_frame_times_end_off_a_step_is_appended():
    times = anim.frame_times(clip(0.5, 1.6), 2)
    np.testing.assert_allclose(times, [0.5, 1.0, 1.5, 1.6])


def test_frame_times_edge_cases():
    np.testing.assert_array_equal(anim.frame_times(clip(2.0, 2.0), 30), [2.0])
    np.testing.assert_array_equal(anim.frame_times(None, 30), [0.0])
    with pytest.raises(UsageError):
        anim.frame_times(clip(0.0, 1.0), 0)


# --- transforms ---------------------------------------------------------------------------------------------------


def test_unanimated_nodes_keep_rest_trs():
    asset = small_asset()
    t, r, s = anim.local_trs(asset, 0, [0.0, 1.25, 3.0])
    nodes = asset.nodes
    np.testing.assert_array_equal(t[:, 0], np.broadcast_to(nodes.translation[0], (3, 3)))
    np.testing.assert_array_equal(s[:, 1], np.broadcast_to(nodes.scale[1], (3, 3)))
    np.testing.assert_allclose(r[:, 2], np.broadcast_to(nodes.rotation[2], (3, 4)), atol=1e-15)
    np.testing.assert_allclose(t[:, 2], [[0, 1, 0], [1, 1, 0], [2, 1, 0]])
    np.testing.assert_array_equal(s[:, 3], [[1, 1, 1], [2, 2, 2], [1, 3, 1]])


def test_rest_pose_ignores_animation():
    asset = small_asset()
    np.testing.assert_allclose(
        anim.rest_global_matrices(asset), naive_globals(asset.nodes, local_rest(asset.nodes)), atol=1e-12
    )


def test_matrix_node_keeps_its_matrix_exactly():
    asset = small_asset()
    local = anim.local_matrices(asset, 0, [0.0, 1.0])
    np.testing.assert_array_equal(local[:, 4], np.broadcast_to(asset.nodes.matrix[4], (2, 4, 4)))


def test_animated_matrix_node_uses_its_trs():
    asset = small_asset()
    asset.animations[0].channels.append(Channel(4, "translation", np.array([0.0]), np.array([[5.0, 6.0, 7.0]])))
    local = anim.local_matrices(asset, 0, [0.0])
    np.testing.assert_allclose(local[0, 4, :3, 3], [5.0, 6.0, 7.0])
    n = asset.nodes
    expected = quat.compose(n.translation[4], n.rotation[4], n.scale[4])[:3, :3]
    np.testing.assert_allclose(local[0, 4, :3, :3], expected, atol=1e-12)


def test_global_matrices_match_naive_recursion():
    asset = small_asset()
    times = np.array([-1.0, 0.0, 0.3, 0.75, 1.0, 1.9, 5.0])
    world = anim.global_matrices(asset, 0, times)
    local = anim.local_matrices(asset, 0, times)
    assert world.shape == (7, 5, 4, 4)
    for f in range(len(times)):
        np.testing.assert_allclose(world[f], naive_globals(asset.nodes, local[f]), atol=1e-12)


def test_batch_equals_one_time_at_a_time():
    asset = small_asset()
    times = np.linspace(-0.5, 2.5, 11)
    batch = anim.global_matrices(asset, 0, times)
    single = np.concatenate([anim.global_matrices(asset, 0, t) for t in times])
    np.testing.assert_array_equal(batch, single)


def test_hierarchy_cycle_is_an_input_error():
    asset = small_asset()
    asset.nodes.parents = np.array([3, 0, 1, 0, -1])
    with pytest.raises(InputError, match="cycle"):
        anim.global_matrices(asset, None, [0.0])


def test_skin_matrices_are_global_times_inverse_bind():
    asset = small_asset()
    times = [0.0, 1.0]
    skin_mats, joint_globals = anim.skin_matrices(asset, 0, 0, times)
    world = anim.global_matrices(asset, 0, times)
    np.testing.assert_array_equal(joint_globals, world[:, :4])
    np.testing.assert_allclose(skin_mats, world[:, :4] @ asset.skins[0].inverse_bind, atol=1e-14)
    rest_mats, _ = anim.skin_matrices(asset, 0, None, [0.0])
    np.testing.assert_allclose(rest_mats[0], np.broadcast_to(np.eye(4), (4, 4, 4)), atol=1e-12)
    with pytest.raises(UsageError):
        anim.skin_matrices(asset, 1, 0, times)


def test_bad_animation_index_and_target():
    asset = small_asset()
    with pytest.raises(UsageError):
        anim.local_trs(asset, 3, [0.0])
    asset.animations[0].channels.append(Channel(9, "scale", np.array([0.0]), np.ones((1, 3))))
    with pytest.raises(InputError, match="targets node 9"):
        anim.local_trs(asset, 0, [0.0])


# --- morph weights ------------------------------------------------------------------------------------------------


def test_morph_weights_default_and_animated():
    asset = small_asset()
    np.testing.assert_array_equal(anim.morph_weights(asset, 4, None, [0.0, 1.0]), [[0.25, 0.5], [0.25, 0.5]])
    np.testing.assert_allclose(anim.morph_weights(asset, 4, 0, [1.0, 3.0]), [[0.5, 0.5], [1.0, 0.0]])
    asset.nodes.extras[4] = {"weights": [0.75, 0.125]}
    np.testing.assert_array_equal(anim.morph_weights(asset, 4, None, [0.0]), [[0.75, 0.125]])


def test_morph_weights_errors():
    asset = small_asset()
    with pytest.raises(InputError, match="carries no mesh"):
        anim.morph_weights(asset, 0, None, [0.0])
    asset.nodes.extras[4] = {"weights": [1.0, 2.0, 3.0]}
    with pytest.raises(InputError, match="node weights of node 4 hold 3 values"):
        anim.morph_weights(asset, 4, None, [0.0])
    asset.nodes.extras[4] = {}
    asset.animations[0].channels[3] = Channel(4, "weights", np.array([0.0]), np.array([[1.0, 2.0, 3.0]]))
    with pytest.raises(InputError, match="2 morph targets"):
        anim.morph_weights(asset, 4, 0, [0.0])


# --- real assets --------------------------------------------------------------------------------------------------

SHARED_GLTF = Path(__file__).resolve().parents[1].parent / "shared" / "assets" / "gltf"
REAL_ASSETS = sorted(p for p in SHARED_GLTF.glob("*/*") if p.suffix in (".gltf", ".glb"))


@pytest.mark.parametrize("path", REAL_ASSETS, ids=lambda p: p.stem)
def test_real_assets_sample_their_keys_back(path):
    from dqtool.io.gltf import read_gltf

    asset = read_gltf(path)
    for index, animation in enumerate(asset.animations[:3]):
        for channel in animation.channels[:40]:
            got = anim.sample_channel(channel, channel.times)
            keys = channel.key_values.reshape(len(channel.times), -1)
            if channel.path == "rotation":
                assert np.allclose(np.abs(np.sum(got * quat.normalize(keys), axis=-1)), 1.0, atol=1e-6)
            else:
                np.testing.assert_allclose(got, keys, atol=1e-12)
        times = anim.frame_times(animation, 30)
        assert times[0] == animation.start and times[-1] == animation.end
        world = anim.global_matrices(asset, index, times)
        assert world.shape == (len(times), len(asset.nodes), 4, 4) and np.isfinite(world).all()
