"""dqs-bcx (docs/compensation-beyond.md): its limiting cases, continuity through a grouping switch, batch
independence, and dqs-bcx's targets on the benchmark scenes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_compensation import random_job, rotate_z, translate

from benchmarks import quality
from dqtool import plugins
from dqtool.errors import UsageError
from dqtool.mathx import quat
from dqtool.skinning.base import SkinningJob
from dqtool.skinning.compensation import dqs_bc
from dqtool.skinning.compensation_x import ExtendedCompensatedDqs, dqs_bcx, membership, swing_twist
from dqtool.skinning.dqs import dqs
from dqtool.skinning.pipeline import build_job
from fixtures.rigs import bent_cylinder


def cylinder_job(times, **options) -> SkinningJob:
    """``fixtures.rigs.bent_cylinder(**options)`` posed at ``times`` (its animation runs over one second)."""
    asset = bent_cylinder(**options)
    instance = asset.skinned_instances()[0]
    primitive = asset.meshes[instance.mesh].primitives[0]
    return build_job(asset, instance, primitive, 0, np.asarray(times, dtype=np.float64))


def forearm_job(forearm_deg: np.ndarray, elbow_deg: float = 60.0) -> SkinningJob:
    """The three-bone cylinder with the elbow bent ``elbow_deg`` and the forearm joint (one radius past the elbow)
    bent a further ``forearm_deg[f]`` about the same axis in frame f: the elbow-forearm group comes apart as the
    forearm angle crosses the membership window."""
    base = cylinder_job([0.0], three_bone=True)
    rest = np.stack([translate((0, 0, 0)), translate((0, 4, 0)), translate((0, 5, 0)), translate((0, 8, 0))])
    posed = []
    for angle in np.atleast_1d(forearm_deg):
        elbow = translate((0, 4, 0)) @ rotate_z(elbow_deg)
        forearm = elbow @ translate((0, 1, 0)) @ rotate_z(angle)
        posed.append(np.stack([np.eye(4), elbow, forearm, forearm @ translate((0, 3, 0))]))
    posed = np.array(posed)
    return dataclasses.replace(
        base, skin_matrices=posed @ np.linalg.inv(rest), joint_globals=posed, rest_globals=rest, cache={}
    )


def single_frames(job: SkinningJob) -> list[SkinningJob]:
    return [
        dataclasses.replace(
            job, skin_matrices=job.skin_matrices[f : f + 1], joint_globals=job.joint_globals[f : f + 1], cache={}
        )
        for f in range(job.frame_count)
    ]


# ------------------------------------------------------------------------------------------ limiting cases
def test_registered_next_to_dqs_bc_with_its_options():
    methods = plugins.skinning_methods()
    assert {"dqs-bc", "dqs-bcx"} <= set(methods)
    names = [p.name for p in methods["dqs-bcx"].params]
    assert names[:3] == [p.name for p in methods["dqs-bc"].params]
    assert {"group_low", "group_high", "twist"} <= set(names)
    assert all(p.help for p in methods["dqs-bcx"].params)


def test_strength_zero_is_dqs_bit_for_bit():
    job = random_job(0)
    np.testing.assert_array_equal(dqs_bcx(job, strength=0.0).positions, dqs(job).positions)


def test_normals_are_the_dqs_normals():
    job = random_job(1)
    np.testing.assert_allclose(ExtendedCompensatedDqs().deform(job).normals, dqs(job).normals, atol=1e-12)


@pytest.mark.parametrize("options", [{}, {"three_bone": True}, {"twist_deg": 45.0}])
def test_no_compensation_at_rest(options):
    job = cylinder_job([0.0], **options)
    np.testing.assert_allclose(dqs_bcx(job).positions, dqs(job).positions, atol=1e-12)


@pytest.mark.parametrize("bend", [45.0, 90.0, 120.0])
def test_equal_to_dqs_bc_with_two_bones_and_no_twist(bend):
    """Past the membership window (the bend above group_high = 6°) the two bones are separate groups."""
    job = cylinder_job(np.linspace(0.5, 1.0, 3), bend_deg=bend)
    np.testing.assert_allclose(dqs_bcx(job).positions, dqs_bc(job).positions, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_equal_to_dqs_bc_when_groups_are_singletons_and_twist_is_off(seed):
    """Random rigs: four influences, random rotations; with groups only for exactly equal rotations (none here)
    and the twist handling off, dqs-bcx is dqs-bc."""
    job = random_job(seed, frames=3)
    got = dqs_bcx(job, group_low=0.0, group_high=0.0, twist=False).positions
    np.testing.assert_allclose(got, dqs_bc(job).positions, atol=1e-12)


def test_three_bones_moving_rigidly_act_as_the_two_bone_cylinder():
    """The forearm joint moves with the elbow, so {elbow, forearm} is one group with the summed weight: the
    result is the two-bone cylinder's (to the float32 rounding of the stored weights)."""
    three = dqs_bcx(cylinder_job([1.0], three_bone=True)).positions
    two = dqs_bcx(cylinder_job([1.0])).positions
    np.testing.assert_allclose(three, two, atol=1e-6)
    assert np.abs(three - dqs_bc(cylinder_job([1.0], three_bone=True)).positions).max() > 0.05


def test_swing_twist_split():
    rng = np.random.default_rng(4)
    q = quat.normalize(rng.normal(size=(50, 4)))
    q *= np.where(q[:, 3:] < 0, -1.0, 1.0)
    d = rng.normal(size=(50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    swing, twist, before = swing_twist(q, d)
    np.testing.assert_allclose(np.abs(np.sum(quat.multiply(twist, swing) * q, axis=1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(quat.multiply(swing, before) * q, axis=1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(swing[:, :3] * d, axis=1), 0.0, atol=1e-12)  # swing axis ⟂ d
    np.testing.assert_allclose(np.linalg.norm(np.cross(twist[:, :3], d), axis=1), 0.0, atol=1e-12)


def test_membership_is_smooth_and_bounded():
    angles = np.linspace(0.0, 30.0, 301)
    m = membership(angles, 5.0, 15.0)
    assert m[angles <= 5.0].min() == 1.0 and m[angles >= 15.0].max() == 0.0
    assert np.all(np.diff(m) <= 0) and np.abs(np.diff(m)).max() < 0.02
    np.testing.assert_array_equal(membership(angles, 10.0, 10.0), (angles <= 10.0).astype(float))


def test_bad_options_are_usage_errors():
    method = ExtendedCompensatedDqs()
    job = random_job(0)
    for options in (
        {"twist": "maybe"},
        {"group_low": -1.0},
        {"strength": float("nan")},
        {"polynomial": "x"},
        {"axis": "+w"},
        {"sharpness": 1.0},
    ):
        with pytest.raises(UsageError):
            method.deform(job, **options)


# ------------------------------------------------------------------------------------------ continuity, batches
def largest_steps(positions: np.ndarray) -> float:
    """Largest displacement of any vertex between neighbouring frames."""
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=-1).max())


@pytest.mark.parametrize(
    "name, make, window",
    [
        ("forearm comes apart from the elbow", lambda a: forearm_job(a), (0.0, 10.0)),
        (
            "elbow comes apart from the root",
            lambda a: cylinder_job(a / 90.0, bend_deg=90.0, three_bone=True),
            (0.0, 10.0),
        ),
    ],
)
def test_continuous_through_the_grouping_switch(name, make, window):
    """Pose at finely spaced angles through the membership window (2° to 6°): the largest step of any vertex
    halves when the angle step halves (Lipschitz, no jump); a hard switch at 4° jumps by a step that does not."""
    coarse, fine = np.linspace(*window, 101), np.linspace(*window, 201)
    smooth_coarse = largest_steps(dqs_bcx(make(coarse)).positions)
    smooth_fine = largest_steps(dqs_bcx(make(fine)).positions)
    assert smooth_fine < 0.6 * smooth_coarse
    assert smooth_coarse < 0.01  # below 1% of the radius per tenth of a degree: the bend's own motion
    hard_coarse = largest_steps(dqs_bcx(make(coarse), group_low=4.0, group_high=4.0).positions)
    hard_fine = largest_steps(dqs_bcx(make(fine), group_low=4.0, group_high=4.0).positions)
    assert hard_fine > 0.8 * hard_coarse  # the jump stays: the test can see one


@pytest.mark.parametrize(
    "make",
    [
        lambda: forearm_job(np.linspace(0.0, 25.0, 9)),
        lambda: cylinder_job(np.linspace(0.0, 1.0, 7), bend_deg=90.0, twist_deg=45.0, three_bone=True),
        lambda: random_job(5, frames=4),
    ],
)
def test_frames_in_one_call_equal_single_frame_calls(make):
    job = make()
    together = dqs_bcx(job).positions
    apart = np.concatenate([dqs_bcx(single).positions for single in single_frames(job)])
    np.testing.assert_allclose(together, apart, atol=1e-12)


# ------------------------------------------------------------------------------------------ the targets
@pytest.fixture(scope="module")
def figures():
    methods = {name: plugins.skinning_methods()[name] for name in ("dqs", "dqs-bc", "dqs-bcx")}
    return {case: quality.pose_case(options, methods) for case, options in quality.CASES.items()}


@pytest.mark.parametrize("case", ["three-bone 90°", "90° + 45° twist"])
def test_bulge_at_most_two_percent_of_the_radius_where_the_paper_fails(figures, case):
    assert figures[case]["dqs-bc"].bulge_max > 0.04
    assert figures[case]["dqs-bcx"].bulge_max <= 0.02


@pytest.mark.parametrize("case", ["45°", "90°", "120°"])
def test_two_bone_results_no_worse_than_dqs_bc(figures, case):
    bc, bcx = figures[case]["dqs-bc"], figures[case]["dqs-bcx"]
    assert bcx.bulge_max <= bc.bulge_max + 1e-9
    assert bcx.mean_error <= bc.mean_error + 1e-9
    assert bcx.seam <= bc.seam + 1e-9


def test_volume(figures):
    """Within 1% of rest at 90°; at 120° the target (0.99) is not met: dqs-bcx keeps dqs-bc's 0.984 (every volume
    term tried traded bulge, collapse or |d - r| for it, docs/compensation-beyond.md)."""
    assert abs(figures["90°"]["dqs-bcx"].volume_ratio - 1.0) <= 0.01
    assert figures["120°"]["dqs-bcx"].volume_ratio >= figures["120°"]["dqs-bc"].volume_ratio - 1e-9
