"""lbs and dqs against UsdSkel.SkinPoints / SkinNormals (usd-core) on random rigs, plus their own contracts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dqtool import plugins
from dqtool.errors import InputError, UsageError
from dqtool.mathx import dualquat, quat
from dqtool.skinning import lbs as lbs_module
from dqtool.skinning.base import SkinningJob
from dqtool.skinning.dqs import dqs
from dqtool.skinning.lbs import lbs

pxr = pytest.importorskip("pxr")
from usdskel_oracle import skin_normals, skin_points  # noqa: E402

F32 = np.float32


def f32(array: np.ndarray) -> np.ndarray:
    """Round to float32 and back, so that UsdSkel (float32 points/weights) and dqtool see the same inputs."""
    return np.asarray(array, dtype=F32).astype(np.float64)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_job(
    seed: int,
    vertices: int = 400,
    influences: int = 4,
    joints: int = 12,
    frames: int = 2,
    stretch: bool = False,
    zero_fraction: float = 0.3,
    weight_sum: float = 1.0,
) -> SkinningJob:
    """Random rotations (any angle, so relative rotations past 180 degrees), optional scale, shear and a
    mirrored joint."""
    rng = np.random.default_rng(seed)
    rotations = quat.normalize(rng.normal(size=(frames, joints, 4)))
    scale = np.exp(rng.normal(scale=0.4, size=(frames, joints, 3))) if stretch else np.ones((frames, joints, 3))
    skin = quat.compose(rng.normal(size=(frames, joints, 3)), rotations, scale)
    if stretch:
        shear = np.tile(np.eye(4), (frames, joints, 1, 1))
        shear[..., :3, :3] += rng.normal(scale=0.2, size=(frames, joints, 3, 3))
        skin = skin @ shear
        skin[:, 0, :3, 0] *= -1.0  # joint 0 mirrored: negative determinant
    weights = rng.random((vertices, influences))
    weights[rng.random((vertices, influences)) < zero_fraction] = 0.0
    weights[np.arange(vertices), rng.integers(0, influences, vertices)] += 0.05
    weights = f32(weights / weights.sum(axis=1, keepdims=True) * weight_sum)
    normals = f32(unit(rng.normal(size=(vertices, 3))))
    tangents = f32(unit(np.cross(normals, rng.normal(size=(vertices, 3)))))
    bind = np.tile(np.eye(4), (joints, 1, 1))
    return SkinningJob(
        positions=f32(rng.normal(scale=2.0, size=(vertices, 3))),
        normals=normals,
        tangents=tangents,
        joints=rng.integers(0, joints, (vertices, influences)),
        weights=weights,
        skin_matrices=skin,
        joint_globals=skin @ bind,
        joint_parents=np.full(joints, -1),
        rest_globals=bind,
    )


def assert_close_to_usd(ours: np.ndarray, theirs: np.ndarray) -> None:
    scale = max(1.0, float(np.abs(theirs).max()))
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-5 * scale)


# ------------------------------------------------------------------------------------------ against UsdSkel
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("influences", [1, 3, 8])
def test_lbs_matches_usdskel(seed, influences):
    job = random_job(seed, influences=influences, stretch=seed == 2)
    result = lbs(job)
    for frame in range(job.frame_count):
        assert_close_to_usd(result.positions[frame], skin_points(job, frame, "classicLinear"))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("influences", [1, 2, 4, 8])
@pytest.mark.parametrize("stretch", [False, True])
def test_dqs_matches_usdskel(seed, influences, stretch):
    job = random_job(seed, influences=influences, stretch=stretch)
    result = dqs(job)
    for frame in range(job.frame_count):
        assert_close_to_usd(result.positions[frame], skin_points(job, frame, "dualQuaternion"))


def test_dqs_matches_usdskel_in_both_block_plans():
    """Random influences force pivot-grouped blocks (scattered output), sorted ones index-order blocks."""
    scattered = random_job(5, vertices=4000, joints=40, zero_fraction=0.0)
    ordered = dataclasses.replace(scattered, joints=np.sort(scattered.joints // 8, axis=0) % 40)
    for job, kind in ((scattered, np.ndarray), (ordered, slice)):
        joints, weights = lbs_module.job_influences(job)
        pivot = lbs_module.top_joint(joints, weights)
        blocks = lbs_module.plan_blocks(pivot[:, None] * 40 + joints, weights, pivot, job.frame_count)
        assert isinstance(blocks[0].vertices, kind)
        result = dqs(job)
        for frame in range(job.frame_count):
            assert_close_to_usd(result.positions[frame], skin_points(job, frame, "dualQuaternion"))


def test_dqs_two_phase_scale_per_frame_like_usdskel():
    """Weights summing to 0.9: phase one (Σ w S p) shrinks the point, so it must run exactly on the frames
    with a stretch, as UsdSkel decides per call."""
    job = random_job(7, weight_sum=0.9, frames=2, stretch=True)
    skin = job.skin_matrices.copy()
    rigid, _ = dualquat.polar_decompose(skin[0, :, :3, :3])
    skin[0, :, :3, :3] = rigid  # frame 0 rigid, frame 1 stretched
    job = dataclasses.replace(job, skin_matrices=skin)
    result = dqs(job)
    for frame in range(2):
        assert_close_to_usd(result.positions[frame], skin_points(job, frame, "dualQuaternion"))


def test_dqs_hemisphere_fix_past_180_degrees():
    """Joints at 170 and 190 degrees about z: the blend takes the short way, through 180.

    The matrices' quaternions (w >= 0) are 170 and -170 degrees, in opposite hemispheres: blended without the
    fix they would give the identity."""
    angles = np.radians([170.0, 190.0])
    rotations = np.stack([np.zeros(2), np.zeros(2), np.sin(angles / 2), np.cos(angles / 2)], axis=1)
    skin = quat.compose(np.zeros((1, 2, 3)), rotations[None], np.ones(3))
    job = SkinningJob(
        positions=np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.5]]),
        normals=None,
        tangents=None,
        joints=np.array([[0, 1], [1, 0]]),
        weights=np.array([[0.5, 0.5], [0.5, 0.5]]),
        skin_matrices=skin,
        joint_globals=skin,
        joint_parents=np.array([-1, -1]),
        rest_globals=np.tile(np.eye(4), (2, 1, 1)),
    )
    result = dqs(job).positions[0]
    np.testing.assert_allclose(result, [[-1.0, 0.0, 0.0], [0.0, -2.0, 0.5]], atol=1e-12)
    assert_close_to_usd(result, skin_points(job, 0, "dualQuaternion"))
    dq, _ = dualquat.from_matrices(skin[0])
    assert np.dot(dq[0, :4], dq[1, :4]) < 0


def test_dqs_independent_of_influence_order():
    job = random_job(11, influences=6, zero_fraction=0.2)
    rng = np.random.default_rng(0)
    permutation = np.argsort(rng.random(job.joints.shape), axis=1)
    shuffled = dataclasses.replace(
        job,
        joints=np.take_along_axis(job.joints, permutation, 1),
        weights=np.take_along_axis(job.weights, permutation, 1),
    )
    a, b = dqs(job), dqs(shuffled)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.normals, b.normals, rtol=0, atol=1e-12)


def test_dqs_pivot_tie_does_not_depend_on_order():
    """Two equal top weights and a third influence: the tie goes to the lower joint index either way."""
    rotations = quat.normalize(np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.8, -0.6], [0.6, 0.0, 0.6, 0.5]]))
    skin = quat.compose(np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]]), rotations[None], np.ones(3))
    base = dict(
        positions=np.array([[0.3, 0.2, 0.1]] * 2),
        normals=None,
        tangents=None,
        skin_matrices=skin,
        joint_globals=skin,
        joint_parents=np.full(3, -1),
        rest_globals=np.tile(np.eye(4), (3, 1, 1)),
    )
    job = SkinningJob(
        joints=np.array([[0, 1, 2], [2, 1, 0]]), weights=np.array([[0.4, 0.4, 0.2], [0.2, 0.4, 0.4]]), **base
    )
    result = dqs(job).positions[0]
    np.testing.assert_allclose(result[0], result[1], atol=1e-12)


# ------------------------------------------------------------------------------------------ normals, tangents
def test_dqs_normals_match_usdskel_on_rigid_rigs():
    job = random_job(3, influences=4)
    result = dqs(job)
    for frame in range(job.frame_count):
        np.testing.assert_allclose(result.normals[frame], skin_normals(job, frame, "dualQuaternion"), atol=2e-6)


def test_lbs_normals_match_usdskel_on_rigid_rigs():
    """On rigid joints the blend of normal matrices is the blend of rotations, which is what UsdSkel does."""
    job = random_job(4, influences=3, zero_fraction=0.0)
    for frame in range(job.frame_count):
        np.testing.assert_allclose(lbs(job).normals[frame], skin_normals(job, frame, "classicLinear"), atol=2e-6)


def test_normals_use_the_inverse_transpose_under_non_uniform_scale():
    """UsdSkel moves normals by the scale matrix itself, not its inverse transpose: with non-uniform scale
    ours stay perpendicular to the moved tangent plane and UsdSkel's do not."""
    job = random_job(6, influences=1, stretch=True, zero_fraction=0.0)
    m3 = job.skin_matrices[0][job.joints[:, 0], :3, :3]
    expected = unit(np.einsum("nba,nb->na", np.linalg.inv(m3), job.normals))  # M^-T n
    tangent_moved = np.einsum("nab,nb->na", m3, job.tangents)
    for method in (lbs, dqs):
        result = method(job)
        np.testing.assert_allclose(result.normals[0], expected, atol=1e-9)
        # n and t were rounded to float32 separately, so n . t is ~1e-8 before skinning
        np.testing.assert_allclose(np.einsum("na,na->n", result.normals[0], unit(tangent_moved)), 0.0, atol=1e-6)
        np.testing.assert_allclose(result.tangents[0], unit(tangent_moved), atol=1e-9)
    for token in ("dualQuaternion", "classicLinear"):
        theirs = skin_normals(job, 0, token)
        assert np.abs(theirs - expected).max() > 0.05
        assert np.abs(np.einsum("na,na->n", theirs, unit(tangent_moved))).max() > 0.05


def test_lbs_normals_blend_the_joint_normal_matrices_and_tangents_the_joint_matrices():
    job = random_job(8, influences=3, stretch=True)
    upper = job.skin_matrices[1][job.joints][..., :3, :3]  # (N, K, 3, 3)
    blended = np.einsum("nk,nkab->nab", job.weights, upper)
    normal_matrices = np.einsum("nk,nkba->nab", job.weights, np.linalg.inv(upper))  # sum_k w_k M_k^-T
    result = lbs(job)
    expected = unit(np.einsum("nab,nb->na", normal_matrices, job.normals))
    np.testing.assert_allclose(result.normals[1], expected, atol=1e-8)
    np.testing.assert_allclose(result.tangents[1], unit(np.einsum("nab,nb->na", blended, job.tangents)), atol=1e-8)


# ------------------------------------------------------------------------------------------ batching, inputs
def test_positions_with_a_frame_axis_skin_each_frame_with_its_matrices():
    job = random_job(9, frames=3, stretch=True)
    rng = np.random.default_rng(1)
    morphed = job.positions[None] + rng.normal(scale=0.1, size=(3,) + job.positions.shape)
    animated = dataclasses.replace(job, positions=morphed, normals=None, tangents=None)
    for method in (lbs, dqs):
        batch = method(animated).positions
        for frame in range(3):
            single = dataclasses.replace(
                animated, positions=morphed[frame], skin_matrices=job.skin_matrices[frame : frame + 1]
            )
            np.testing.assert_allclose(batch[frame], method(single).positions[0], atol=1e-12)


def test_more_frames_than_one_chunk(monkeypatch):
    monkeypatch.setattr(lbs_module, "FRAME_CHUNK", 4)
    job = random_job(10, frames=9, stretch=True)
    for method, token in ((lbs, "classicLinear"), (dqs, "dualQuaternion")):
        result = method(job)
        for frame in (0, 4, 8):
            assert_close_to_usd(result.positions[frame], skin_points(job, frame, token))


def test_zero_weight_slots_may_hold_any_joint_index():
    job = random_job(12, influences=4, zero_fraction=0.5)
    joints = job.joints.copy()
    joints[job.weights == 0] = 99
    joints[0, job.weights[0] == 0] = -1
    garbage = dataclasses.replace(job, joints=joints)
    for method in (lbs, dqs):
        np.testing.assert_allclose(method(garbage).positions, method(job).positions, atol=1e-12)


def test_bad_inputs_raise_input_error():
    job = random_job(13)
    joints = job.joints.copy()
    joints[5, 1] = 12
    weights = job.weights.copy()
    weights[5, 1] = 0.5
    with pytest.raises(InputError, match="vertex 5 influence 1: joint index 12"):
        dqs(dataclasses.replace(job, joints=joints, weights=weights))
    with pytest.raises(InputError, match="positions"):
        lbs(dataclasses.replace(job, positions=job.positions[:-1]))
    with pytest.raises(InputError, match="weights"):
        lbs(dataclasses.replace(job, weights=job.weights[:, :2]))


def test_methods_are_registered_and_check_options():
    methods = plugins.skinning_methods()
    assert {"lbs", "dqs", "dqs-bc"} <= set(methods)
    job = random_job(14, vertices=50)
    np.testing.assert_array_equal(methods["dqs"].deform(job).positions, dqs(job).positions)
    with pytest.raises(UsageError, match="does not take strength"):
        methods["lbs"].deform(job, strength=1.0)


def test_vertices_without_weight_like_usdskel():
    """All-zero weights: lbs sums nothing (the origin), dqs leaves the vertex at its bind position."""
    job = random_job(15, vertices=60, influences=2)
    weights = job.weights.copy()
    weights[:10] = 0.0
    job = dataclasses.replace(job, weights=weights)
    for method, token in ((lbs, "classicLinear"), (dqs, "dualQuaternion")):
        result = method(job)
        for frame in range(job.frame_count):
            assert_close_to_usd(result.positions[frame], skin_points(job, frame, token))
    np.testing.assert_array_equal(dqs(job).positions[:, :10], np.broadcast_to(job.positions[:10], (2, 10, 3)))


# ------------------------------------------------------------------------------------------ dual quaternions
def test_dual_quaternion_algebra():
    rng = np.random.default_rng(16)
    q = quat.normalize(rng.normal(size=(5, 4)))
    t = rng.normal(size=(5, 3))
    p = rng.normal(size=(5, 3))
    dq = dualquat.from_rotation_translation(q, t)
    np.testing.assert_allclose(dualquat.transform_points(dq, p), quat.rotate(q, p) + t, atol=1e-12)
    rotation, translation = dualquat.to_rotation_translation(3.0 * dq)  # normalised on the way
    np.testing.assert_allclose(rotation, q, atol=1e-12)
    np.testing.assert_allclose(translation, t, atol=1e-12)
    composed = dualquat.multiply(dq, dq[::-1])
    np.testing.assert_allclose(
        dualquat.transform_points(composed, p),
        dualquat.transform_points(dq, dualquat.transform_points(dq[::-1], p)),
        atol=1e-12,
    )
    identity = dualquat.multiply(dq, dualquat.conjugate(dq))
    np.testing.assert_allclose(identity, np.tile([0, 0, 0, 1, 0, 0, 0, 0], (5, 1)), atol=1e-12)


def test_polar_split_of_matrices():
    rng = np.random.default_rng(17)
    m = np.tile(np.eye(4), (6, 1, 1))
    m[:, :3, :] = rng.normal(size=(6, 3, 4))
    m[0, :3, :3] = 0.0  # a joint scaled to nothing still splits: R · S = 0
    dq, stretch = dualquat.from_matrices(m)
    rotation = quat.to_matrix3(dq[:, :4])
    np.testing.assert_allclose(rotation @ stretch, m[:, :3, :3], atol=1e-12)
    np.testing.assert_allclose(stretch, np.swapaxes(stretch, 1, 2), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rotation), 1.0, atol=1e-12)
    np.testing.assert_allclose(dualquat.to_rotation_translation(dq)[1], m[:, :3, 3], atol=1e-12)
    assert dualquat.has_stretch(stretch).all()
    assert not dualquat.has_stretch(np.eye(3) + 1e-8).any()
