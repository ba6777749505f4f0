"""dqs-tube (dqtool/skinning/tube.py, docs/compensation-beyond.md): its limiting cases, continuity in the angle,
batch independence, the targets on hold-out cylinders and on the branching scenes, and its place on the CLI."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from benchmarks import quality
from dqtool import plugins
from dqtool.compare import session
from dqtool.errors import UsageError
from dqtool.skinning.dqs import dqs
from dqtool.skinning.pipeline import build_job
from dqtool.skinning.tube import TubeDqs, dqs_tube
from fixtures import scenes
from fixtures.rigs import bent_cylinder

HOLDOUT = {"radius": 0.7, "length": 5.6, "rings": 56, "segments": 28, "sigma": 0.55}
"""A cylinder no figure of dqs-tube was tuned on (nor is it one of the benchmark's)."""


def cylinder_job(times, **options):
    """``bent_cylinder(**options)`` posed at ``times`` (its animation runs over one second)."""
    asset = bent_cylinder(**options)
    instance = asset.skinned_instances()[0]
    primitive = asset.meshes[instance.mesh].primitives[0]
    return build_job(asset, instance, primitive, 0, np.asarray(times, dtype=np.float64))


def test_registered_with_its_options():
    method = plugins.skinning_methods()["dqs-tube"]
    assert {p.name for p in method.params} == {"strength", "softness", "relax", "tension", "swell", "axis"}


def test_strength_zero_is_dqs_and_the_rest_pose_is_kept():
    job = cylinder_job([0.0, 1.0], rings=20, segments=8)
    np.testing.assert_array_equal(dqs_tube(job, strength=0.0).positions, dqs(job).positions)
    rest = dqs_tube(job).positions[0]
    np.testing.assert_allclose(rest, dqs(job).positions[0], atol=1e-12)
    assert np.abs(dqs_tube(job).positions[1] - dqs(job).positions[1]).max() > 0.05  # it does move the bend


def test_a_rigid_motion_of_the_whole_skeleton_changes_nothing():
    job = cylinder_job([0.0], rings=20, segments=8)
    angle = np.radians(40.0)
    motion = np.eye(4)
    motion[:3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    motion[:3, 3] = [1.0, -2.0, 0.5]
    moved = dataclasses.replace(
        job, skin_matrices=motion @ job.skin_matrices, joint_globals=motion @ job.joint_globals, cache={}
    )
    expected = job.rest_positions @ motion[:3, :3].T + motion[:3, 3]
    np.testing.assert_allclose(dqs(moved).positions[0], expected, atol=1e-6)  # (float32 rest positions)
    np.testing.assert_allclose(dqs_tube(moved).positions[0], dqs(moved).positions[0], atol=1e-9)


def test_frames_in_one_batch_equal_single_frames():
    job = cylinder_job(np.linspace(0.0, 1.0, 4), rings=24, segments=10, twist_deg=30.0)
    batch = dqs_tube(job).positions
    for f in range(job.frame_count):
        single = dataclasses.replace(
            job, skin_matrices=job.skin_matrices[f : f + 1], joint_globals=job.joint_globals[f : f + 1], cache={}
        )
        np.testing.assert_allclose(dqs_tube(single).positions[0], batch[f], atol=1e-12)


def test_continuous_in_the_angle():
    """Bent from 0° to 120° in n steps: the largest move of any vertex from one step to the next halves when the
    steps do (a jump would stay the same whatever the step)."""
    largest = []
    for steps in (40, 80, 160):
        job = cylinder_job(np.linspace(0.0, 1.0, steps + 1), rings=24, segments=10, bend_deg=120.0, frames=2)
        positions = dqs_tube(job).positions
        largest.append(np.linalg.norm(np.diff(positions, axis=0), axis=-1).max())
    assert largest[1] / largest[0] < 0.6 and largest[2] / largest[1] < 0.6, largest


@pytest.mark.parametrize("bend", [45.0, 90.0, 120.0])
def test_hold_out_cylinder_targets(bend):
    """On a cylinder it was not tuned on: bulge <= 0.01 r and no more self-intersection than dqs at every bend;
    volume within 1% at 45° and 90°.  At 120° the 1% target is out of reach of a surface that neither bulges nor
    crosses itself (the tube of radius r around the bent skeleton holds 0.963 of the rest volume:
    docs/compensation-beyond.md); dqs-tube keeps about that, with less of its surface crossing than dqs-bc's."""
    figures = quality.pose_case({**HOLDOUT, "bend_deg": bend}, plugins.skinning_methods())
    tube, reference = figures["dqs-tube"], figures["dqs"]
    assert tube.bulge_max <= 0.01 + 1e-9
    assert tube.self_intersection <= reference.self_intersection
    if bend < 100:
        assert abs(tube.volume_ratio - 1.0) <= 0.01
    else:
        assert tube.volume_ratio >= 0.96
        assert tube.self_intersection < figures["dqs-bc"].self_intersection / 3
    assert tube.mean_error < figures["dqs-bc"].mean_error / 2


@pytest.mark.parametrize("scene", ["crotch", "knuckles", "shoulder"])
def test_branching_scenes_halve_the_bulge(scene):
    """Siblings and a parent with two children: the largest bulge at most half of dqs's, volume within 1%, the
    seam no worse than dqs's."""
    asset = scenes.SCENES[scene]()
    methods = {name: plugins.skinning_methods()[name] for name in ("dqs", "dqs-tube")}
    comparison = session.compare(asset, asset.animations[0].end, 0, methods, timing=False)
    reference, tube = (r.figures for r in comparison.results)
    assert tube.bulge_max <= reference.bulge_max / 2
    assert abs(tube.volume_ratio - 1.0) <= 0.01
    assert tube.seam <= reference.seam
    assert tube.self_intersection <= reference.self_intersection + 1e-4


def test_an_open_mesh_gets_the_projection_without_the_volume_step():
    job = cylinder_job([1.0], rings=20, segments=8)
    open_job = dataclasses.replace(job, triangles=job.triangles[:-4], cache={})
    deformed = dqs_tube(open_job)
    assert deformed.stats["volume_term"] is False and deformed.stats["max_offset"] > 0.01
    assert dqs_tube(job).stats["volume_term"] is True


@pytest.mark.parametrize(
    "option, message",
    [
        ({"strength": "2"}, "between 0 and 1"),
        ({"relax": "1.5"}, "relax must be a whole number"),
        ({"tension": "101"}, "tension must be a whole number"),
        ({"swell": "-1"}, ">= 0"),
        ({"softness": "0"}, "softness must be > 0"),
        ({"axis": "+w"}, "axis"),
    ],
)
def test_bad_options_are_usage_errors(option, message):
    job = cylinder_job([1.0], rings=10, segments=6)
    with pytest.raises(UsageError, match=message):
        TubeDqs().deform(job, **option)


def test_reachable_from_pose_bake_and_compare(tmp_path, run_cli):
    from dqtool.io.gltf import write_gltf

    source = tmp_path / "cylinder.glb"
    write_gltf(bent_cylinder(rings=12, segments=8), source)
    code, _, err = run_cli("pose", source, "--time", "1", "--method", "dqs-tube", "-o", tmp_path / "p.npy")
    assert code == 0, err
    posed = np.load(tmp_path / "p.npy")
    assert np.isfinite(posed).all()
    code, _, err = run_cli("bake", source, "--method", "dqs-tube", "--option", "relax=5", "-o", tmp_path / "b.glb")
    assert code == 0, err
    code, out, err = run_cli(
        "compare", source, "--time", "1", "--methods", "dqs,dqs-tube", "--no-timing", "-o", tmp_path / "c.png"
    )
    assert code == 0, err
    assert "dqs-tube" in out and "self-int" in out
    code, _, err = run_cli("pose", source, "--time", "1", "--method", "dqs-tube", "--option", "relax=x", "-o", "x.npy")
    assert code == 2 and len(err.strip().splitlines()) == 1, err


def test_random_rigs_give_finite_results_and_strength_blends_linearly():
    from test_compensation import random_job

    job = random_job(3, vertices=120, joints=6, frames=2)
    weights = job.weights.copy()
    weights[:7] = 0.0
    job = dataclasses.replace(job, weights=weights)
    full, half, plain = (dqs_tube(dataclasses.replace(job, cache={}), strength=s).positions for s in (1.0, 0.5, 0.0))
    assert np.isfinite(full).all()
    np.testing.assert_allclose(full[:, :7], np.broadcast_to(job.positions[:7], (2, 7, 3)))  # no weight: bind pose
    np.testing.assert_allclose(half, (full + plain) / 2, atol=1e-12)


def test_compiled_kernels_agree_with_numpy(monkeypatch):
    pytest.importorskip("numba")
    from dqtool.skinning import accel

    job = cylinder_job(np.linspace(0.0, 1.0, 3), rings=24, segments=10, bend_deg=120.0, twist_deg=20.0)
    open_job = dataclasses.replace(job, triangles=job.triangles[:-4])
    for case in (job, open_job):
        results = []
        for mode in ("numpy", "numba"):
            monkeypatch.setenv(accel.ENV, mode)
            results.append(dqs_tube(dataclasses.replace(case, cache={})).positions)
        np.testing.assert_allclose(results[1], results[0], atol=1e-12)


def test_tension_pulls_along_stretched_edges_only():
    """Two triangles sharing an edge, one vertex moved away (its two edges stretched) and one moved closer (its
    edges compressed): the first is pulled back toward its neighbours, the second is not pushed."""
    from dqtool.skinning.tube import MeshSums

    rest = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    mesh = MeshSums(np.array([[0, 1, 2], [1, 3, 2]]), rest)
    posed = rest.copy()
    posed[0] = [-1.0, -1.0, 0.0]  # its edges to 1 and 2 stretched to sqrt(5)
    posed[3] = [0.9, 0.9, 0.0]  # edges to 1 and 2 compressed to about 0.9
    pull = mesh.tension(posed[:, None])[:, 0]
    stretch = 1.0 - 1.0 / np.sqrt(5.0)
    expected = ((posed[1] - posed[0]) + (posed[2] - posed[0])) * stretch / 2
    np.testing.assert_allclose(pull[0], expected, atol=1e-12)
    assert pull[0] @ (posed[1] + posed[2] - 2 * posed[0]) > 0
    np.testing.assert_allclose(pull[3], 0.0, atol=1e-12)


@pytest.mark.parametrize("bend", [90.0, 120.0])
def test_the_tube_volume_bound_has_its_closed_form(bend):
    """The volume a surface within r of the bent cylinder's skeleton can hold: the miter joint less its outer
    corner, (4/3) r³ (tan(θ/2) - θ/2), agrees with the Monte Carlo estimate of benchmarks/tradeoff.py (1M points,
    standard error about 0.0008); at 120° it is below 0.99 by far more than the 1.01 r widening can give back."""
    from benchmarks.tradeoff import closed_form_ratio, tube_volume_ratio

    assert abs(closed_form_ratio(bend) - tube_volume_ratio(bend, samples=1_000_000)) < 0.003
    if bend > 100:
        assert closed_form_ratio(bend, 0.01) < 0.975
