"""dqs-bc: the compensation of method.md section 2, checked against its own formula and its limiting cases."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dqtool.errors import InputError, UsageError
from dqtool.mathx import dualquat, quat
from dqtool.skinning.base import SkinningJob
from dqtool.skinning.compensation import (
    BulgeCompensatedDqs,
    bulge_polynomial,
    dqs_bc,
    polynomial_coefficients,
)
from dqtool.skinning.dqs import dqs
from dqtool.skinning.radii import distance_to_segments, joint_radii

SIGMA = 0.63


def translate(t) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = t
    return m


def rotate_z(degrees: float) -> np.ndarray:
    m = np.eye(4)
    half = math.radians(degrees) / 2
    m[:3, :3] = quat.to_matrix3(np.array([0.0, 0.0, math.sin(half), math.cos(half)]))
    return m


def normal_cdf(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.vectorize(math.erf)(x / math.sqrt(2.0)))


def cylinder_job(
    bend: float = 90.0,
    radius: float = 1.0,
    length: float = 5.0,
    scale: float = 1.0,
    rings: int = 81,
    segments: int = 24,
) -> tuple[SkinningJob, tuple[np.ndarray, np.ndarray]]:
    """Two bones along +y (root, elbow at ``length``, end joint at the tip), bent about z at the elbow;
    weights ``Φ(y / (σ r))`` around the elbow.  Returns the job and the bent skeleton's segments."""
    y = np.linspace(0.0, 2.0 * length, rings)
    angle = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    yy, aa = np.meshgrid(y, angle, indexing="ij")
    positions = np.stack([radius * np.cos(aa), yy, radius * np.sin(aa)], axis=-1).reshape(-1, 3)
    child = normal_cdf((positions[:, 1] - length) / (SIGMA * radius))
    bind = np.stack([translate((0, 0, 0)), translate((0, length, 0)), translate((0, 2 * length, 0))])
    posed = np.stack(
        [
            translate((0, 0, 0)),
            translate((0, length, 0)) @ rotate_z(bend),
            translate((0, length, 0)) @ rotate_z(bend) @ translate((0, length, 0)),
        ]
    )
    world = np.diag([scale, scale, scale, 1.0])
    bind, posed, positions = world @ bind, world @ posed, positions * scale
    job = SkinningJob(
        positions=positions,
        normals=None,
        tangents=None,
        joints=np.tile([0, 1], (len(positions), 1)),
        weights=np.stack([1.0 - child, child], axis=1),
        skin_matrices=(posed @ np.linalg.inv(bind))[None],
        joint_globals=posed[None],
        joint_parents=np.array([-1, 0, 1]),
        rest_globals=bind,
    )
    return job, (posed[:2, :3, 3], posed[1:, :3, 3])


def random_job(seed: int, vertices: int = 300, joints: int = 6, frames: int = 2) -> SkinningJob:
    rng = np.random.default_rng(seed)
    parents = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, joints)])
    bind = quat.compose(rng.normal(size=(joints, 3)), quat.normalize(rng.normal(size=(joints, 4))), np.ones(3))
    globals_ = quat.compose(
        rng.normal(size=(frames, joints, 3)), quat.normalize(rng.normal(size=(frames, joints, 4))), np.ones(3)
    )
    weights = rng.random((vertices, 4)) ** 2
    weights /= weights.sum(axis=1, keepdims=True)
    return SkinningJob(
        positions=rng.normal(size=(vertices, 3)),
        normals=rng.normal(size=(vertices, 3)),
        tangents=None,
        joints=np.argsort(rng.random((vertices, joints)), axis=1)[:, :4],
        weights=weights,
        skin_matrices=globals_ @ np.linalg.inv(bind),
        joint_globals=globals_,
        joint_parents=parents,
        rest_globals=bind,
        radii=rng.uniform(0.5, 2.0, vertices),
    )


def offsets(job: SkinningJob, **options) -> np.ndarray:
    """``(F, N, 3)`` dqs-bc minus dqs."""
    return BulgeCompensatedDqs().deform(job, **options).positions - dqs(job).positions


# ------------------------------------------------------------------------------------------ the formula
def expected_offset(job: SkinningJob, frame: int, vertex: int, coefficients, strength: float, axis) -> np.ndarray:
    """method.md section 2, steps 1-8, for one vertex, written out directly."""
    order = sorted(range(job.joints.shape[1]), key=lambda k: (-job.weights[vertex, k], job.joints[vertex, k]))
    (i1, i2), (w1, w2, w3) = job.joints[vertex, order[:2]], job.weights[vertex, order[:3]]
    dq, _ = dualquat.from_matrices(job.skin_matrices[frame])
    q1, q2 = dq[i1, :4], dq[i2, :4]
    if np.dot(q1, q2) < 0:  # hemisphere fix (the sign rule below makes it irrelevant)
        q2 = -q2
    rq = quat.multiply(q1, quat.conjugate(q2))
    rq = -rq if rq[3] < 0 else rq
    if w2 == 0 or np.linalg.norm(rq[:3]) < 1e-6:
        return np.zeros(3)
    v_axis = rq[:3] / np.linalg.norm(rq[:3])
    d = [job.joint_globals[frame, k, :3, :3] @ axis for k in (i1, i2)]
    d = [v / np.linalg.norm(v) for v in d]
    v_bis = (d[0] + d[1]) / np.linalg.norm(d[0] + d[1])
    depth = [0] * len(job.joint_parents)
    for j, parent in enumerate(job.joint_parents):  # parents come first in these rigs
        depth[j] = 0 if parent < 0 else depth[parent] + 1
    depth_order = sorted(range(len(depth)), key=lambda j: (depth[j], j))
    v_bis = v_bis if depth_order.index(i1) < depth_order.index(i2) else -v_bis
    v_off = v_bis - v_axis * np.dot(v_axis, v_bis)
    c1, c2 = coefficients
    x = w2 / (w1 + w2)
    f = c1 * x + c2 * x**2 + (-4 * c1 - 2 * c2) * x**3
    length = f * job.radii[vertex] * min(1.0, 2 * math.sqrt(1 - rq[3])) * (w1 + w2) * (1 - w3 / w2) * strength
    return v_off * length


@pytest.mark.parametrize(
    "seed, strength, polynomial, axis",
    [
        (0, 1.0, "paper", "+y"),
        (1, 0.5, "errata", "-z"),
        (2, 2.0, "1.5,-4", "+x"),
    ],
)
def test_offsets_follow_the_formula(seed, strength, polynomial, axis):
    job = random_job(seed)
    got = offsets(job, strength=strength, polynomial=polynomial, axis=axis)
    coefficients = polynomial_coefficients(polynomial)[:2]
    axis_vector = {"+y": [0, 1, 0], "-z": [0, 0, -1], "+x": [1, 0, 0]}[axis]
    for frame in range(job.frame_count):
        for vertex in range(0, len(job.joints), 7):
            expected = expected_offset(job, frame, vertex, coefficients, strength, np.array(axis_vector, float))
            np.testing.assert_allclose(got[frame, vertex], expected, atol=1e-12)


def test_presets_and_custom_coefficients():
    assert polynomial_coefficients("paper") == pytest.approx((2.2, -8.1, 7.4))
    assert polynomial_coefficients("fit") == pytest.approx((2.29, -9.14, 9.12))
    assert polynomial_coefficients("errata") == pytest.approx((2.2, -9.6, 10.4))
    assert polynomial_coefficients(" 1, 2 ") == pytest.approx((1.0, 2.0, -8.0))
    np.testing.assert_allclose(bulge_polynomial([0.0, 0.5], polynomial_coefficients("fit")), 0.0, atol=1e-15)
    job = random_job(3)
    np.testing.assert_array_equal(offsets(job), offsets(job, polynomial="2.2,-8.1"))
    fit, errata = offsets(job, polynomial="fit"), offsets(job, polynomial="errata")
    assert np.abs(fit - errata).max() > 1e-3
    with pytest.raises(ValueError, match="preset"):
        polynomial_coefficients("steep")
    with pytest.raises(UsageError, match="dqs-bc"):
        BulgeCompensatedDqs().deform(job, polynomial="1,2,3")
    with pytest.raises(UsageError, match="axis"):
        BulgeCompensatedDqs().deform(job, axis="+w")


# ------------------------------------------------------------------------------------------ limiting cases
def test_strength_zero_is_dqs_bit_for_bit():
    job = random_job(4)
    plain = dqs(job)
    zero = BulgeCompensatedDqs().deform(job, strength=0.0)
    assert zero.positions.tobytes() == plain.positions.tobytes()
    assert zero.normals.tobytes() == plain.normals.tobytes()
    assert zero.stats["compensated_vertices"] == 0


def test_normals_are_the_dqs_normals():
    job = random_job(5)
    np.testing.assert_array_equal(dqs_bc(job).normals, dqs(job).normals)


def test_nothing_where_w2_is_zero():
    job, _ = cylinder_job()
    weights = job.weights.copy()
    weights[::3] = [1.0, 0.0]
    weights[1::3] = [0.0, 1.0]
    job = dataclasses.replace(job, weights=weights)
    delta = offsets(job)
    assert np.all(delta[:, ::3] == 0) and np.all(delta[:, 1::3] == 0)
    assert np.abs(delta[:, 2::3]).max() > 1e-3
    lower = weights.min(axis=1)
    # vertices at exactly 0.5 / 0.5 (the elbow ring) have f(0.5) = 0: not counted either
    assert dqs_bc(job).stats["compensated_vertices"] == np.count_nonzero((lower > 0) & (lower != 0.5))


def test_nothing_at_half_and_half_weights():
    job, _ = cylinder_job()
    job = dataclasses.replace(job, weights=np.full_like(job.weights, 0.5))
    assert np.abs(offsets(job)).max() < 1e-14


def test_nothing_when_the_top_two_bones_do_not_rotate_relative_to_each_other():
    job, _ = cylinder_job(bend=0.0)
    moved = np.eye(4)
    moved[:3, :3] = quat.to_matrix3(quat.normalize(np.array([0.3, -0.2, 0.5, 0.8])))
    moved[:3, 3] = [1.0, 2.0, 3.0]
    rigid = dataclasses.replace(job, skin_matrices=moved @ job.skin_matrices, joint_globals=moved @ job.joint_globals)
    for case in (job, rigid):
        assert np.all(offsets(case) == 0.0)


def test_continuous_where_second_and_third_bones_swap():
    """At w2 = w3 the factor (1 - w3/w2) is 0, so the offset goes to 0 from both sides of the swap."""
    job = random_job(6, vertices=1)
    gaps = []
    for eps in (1e-2, 1e-3, 1e-4):
        pair = []
        for sign in (1.0, -1.0):
            case = dataclasses.replace(
                job,
                joints=np.array([[0, 2, 3, 5]]),
                weights=np.array([[0.5, 0.25 + sign * eps, 0.25 - sign * eps, 0.0]]),
            )
            pair.append(offsets(case)[:, 0])
        gaps.append(np.abs(pair[0] - pair[1]).max())
        assert max(np.abs(pair[0]).max(), np.abs(pair[1]).max()) < 20 * eps
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-3


def test_offset_scales_with_the_model_through_the_radius():
    small, _ = cylinder_job(scale=1.0)
    large, _ = cylinder_job(scale=10.0)
    np.testing.assert_allclose(offsets(large), 10.0 * offsets(small), rtol=1e-9, atol=1e-12)


def test_stored_radii_are_used():
    job, _ = cylinder_job()
    computed = joint_radii(
        job.rest_positions if job.rest_positions is not None else job.positions,
        job.joints,
        job.weights,
        job.rest_globals,
        job.joint_parents,
    )
    doubled = dataclasses.replace(job, radii=2.0 * computed)
    np.testing.assert_allclose(offsets(doubled), 2.0 * offsets(job), atol=1e-12)
    assert np.abs(offsets(job)).max() > 1e-3


def test_strength_scales_linearly():
    job = random_job(7)
    np.testing.assert_allclose(offsets(job, strength=0.5), 0.5 * offsets(job), atol=1e-12)


# ------------------------------------------------------------------------------------------ what it is for
def test_removes_most_of_the_bulge_at_a_right_angle():
    """method.md: at 90 degrees DQS bulges about 0.12 r outward; the compensation leaves about 0.01 r."""
    job, (starts, ends) = cylinder_job(bend=90.0)
    near = np.abs(job.positions[:, 1] - 5.0) < 2.0
    bulge = {}
    for name, result in (("dqs", dqs(job)), ("dqs-bc", dqs_bc(job))):
        bulge[name] = (distance_to_segments(result.positions[0], starts, ends) - 1.0)[near].max()
    assert 0.10 < bulge["dqs"] < 0.14
    assert bulge["dqs-bc"] < 0.02


def test_rig_arrays_must_match_the_skin():
    job = random_job(8)
    with pytest.raises(InputError, match="joint_globals"):
        dqs_bc(dataclasses.replace(job, joint_globals=job.joint_globals[:, :3]))
    with pytest.raises(InputError, match="stored joint radii"):
        dqs_bc(dataclasses.replace(job, radii=job.radii[:-1]))


def test_the_sign_rule_follows_the_hierarchy_not_the_listed_order():
    """A rig listed child-first (here: every joint index reversed) compensates exactly like its depth-ordered self;
    comparing raw indices would double the bulge instead (method.md section 2, step 5)."""
    job, _ = cylinder_job()
    count = job.skin_matrices.shape[1]
    flip = np.arange(count)[::-1]  # new index of each old joint
    parents = np.full(count, -1)
    parents[flip[job.joint_parents >= 0]] = flip[job.joint_parents[job.joint_parents >= 0]]
    relabelled = dataclasses.replace(
        job,
        joints=flip[job.joints],
        skin_matrices=job.skin_matrices[:, ::-1],
        joint_globals=job.joint_globals[:, ::-1],
        joint_parents=parents,
        rest_globals=job.rest_globals[::-1],
    )
    np.testing.assert_allclose(offsets(relabelled), offsets(job), atol=1e-12)
