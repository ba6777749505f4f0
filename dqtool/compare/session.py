"""Pose one skin of an asset at one time with several skinning methods and measure each around one joint.

The skin is the one holding the chosen joint; its skinned primitives (every instance) are merged into one mesh in
world space.  The joint is named by the caller or, by default, the most bent one: the joint whose rotation relative
to its parent changed most from the rest pose (:func:`bend_angles`; root joints count as unbent, ties go to the
lower joint index, over the skins in order).
"""

from __future__ import annotations

import time as clock
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .. import animation as anim
from .. import plugins
from ..errors import UsageError
from ..model import Asset
from ..skinning import pipeline
from ..skinning.base import SkinningJob, top_joint
from . import figures as fig

TIMING_FRAMES = 8
"""The timing batch: this many copies of the frame in one ``deform`` call ..."""
TIMING_REPEATS = 3
"""... called this many times after the first (untimed) call; the best call counts."""


@dataclass
class SkinPose:
    """One skin's skinned primitives at one time, merged.

    Attributes:
        skin: the skin index.
        jobs: one single-frame :class:`SkinningJob` per skinned primitive of the skin.
        rest: ``(N, 3)`` float64 rest world positions of the merged primitives.
        triangles: ``(T, 3)`` int64 triangles into ``rest``.
        top: ``(N,)`` int64 top-weighted joint per vertex; joints, weights ``(N, K)`` merged influences.
        rest_globals, posed_globals: ``(J, 4, 4)`` float64 joint world transforms at rest and at the time.
        parents: ``(J,)`` int64 joint parents; names: the joint names.
    """

    skin: int
    jobs: list[SkinningJob]
    rest: np.ndarray
    triangles: np.ndarray
    top: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    rest_globals: np.ndarray
    posed_globals: np.ndarray
    parents: np.ndarray
    names: list[str]


@dataclass
class JointChoice:
    """The joint the comparison is framed on: its skin, index and name, its bend (degrees) and its world bend
    axis ``(3,)`` (unit, zero when unbent), its joint radius, and whether the user named it."""

    skin: int
    index: int
    name: str
    bend_deg: float
    bend_axis: np.ndarray
    radius: float
    given: bool


@dataclass
class MethodResult:
    """One method's posed mesh ``(N, 3)`` float64, radial change ``(N,)`` float64 (asset units), figures and
    milliseconds per frame (None when not timed)."""

    name: str
    posed: np.ndarray
    radial_change: np.ndarray
    figures: fig.SceneFigures
    ms_per_frame: float | None


@dataclass
class Comparison:
    """Everything ``dqtool compare`` prints and draws."""

    source: str | None
    time: float
    animation: str | None
    joint: JointChoice
    pose: SkinPose
    region: fig.JointRegion
    results: list[MethodResult]


def resolve_methods(text: str | None) -> dict[str, Any]:
    """``"lbs,dqs"`` -> ``{"lbs": method, "dqs": method}`` from the registry; None -> every registered method, in
    registration order.

    Raises:
        UsageError: an unknown or repeated name, or an empty list.
    """
    if text is None:
        return dict(plugins.skinning_methods())
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise UsageError("--methods names no method")
    for name in names:
        if names.count(name) > 1:
            raise UsageError(f"--methods lists {name!r} twice")
    return {name: pipeline.get_method(name) for name in names}


def skin_poses(asset: Asset, animation_index: int | None, when: float) -> dict[int, SkinPose]:
    """Every skin with a skinned primitive, posed at ``when`` seconds, by skin index.

    Raises:
        UsageError: the asset has no skinned mesh.
    """
    times = np.array([when], dtype=np.float64)
    world = anim.global_matrices(asset, animation_index, times)
    rest_world = anim.global_matrices(asset, None, np.zeros(1))
    grouped: dict[int, list] = {}
    for instance, _, primitive in pipeline.skinned_primitives(asset):
        transforms = pipeline.joint_transforms(asset, instance.skin, world)
        rest = tuple(m[0] for m in pipeline.joint_transforms(asset, instance.skin, rest_world))
        job = pipeline.build_job(asset, instance, primitive, animation_index, times, transforms, None, rest)
        grouped.setdefault(instance.skin, []).append((job, primitive.triangles()))
    if not grouped:
        raise UsageError("the asset has no skinned mesh", asset.source_path)
    return {skin: merged_pose(asset, skin, items) for skin, items in grouped.items()}


def merged_pose(asset: Asset, skin: int, items: list[tuple[SkinningJob, np.ndarray]]) -> SkinPose:
    """The :class:`SkinPose` of one skin from its primitives' jobs and triangles."""
    jobs = [job for job, _ in items]
    offsets = np.cumsum([0] + [len(job.joints) for job in jobs])
    slots = max(job.joints.shape[1] for job in jobs)
    joints = np.concatenate([np.pad(job.joints, ((0, 0), (0, slots - job.joints.shape[1]))) for job in jobs])
    weights = np.concatenate([np.pad(job.weights, ((0, 0), (0, slots - job.weights.shape[1]))) for job in jobs])
    triangles = np.concatenate([t + offset for (_, t), offset in zip(items, offsets)]).astype(np.int64)
    return SkinPose(
        skin=skin,
        jobs=jobs,
        rest=np.concatenate([job.rest_positions for job in jobs]),
        triangles=triangles.reshape(-1, 3),
        top=top_joint(joints, weights),
        joints=joints,
        weights=weights,
        rest_globals=jobs[0].rest_globals,
        posed_globals=jobs[0].joint_globals[0],
        parents=jobs[0].joint_parents,
        names=asset.skins[skin].joint_names(asset.nodes),
    )


def unit_rotations(matrices: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` linear parts with their scale taken out (columns normalised)."""
    return matrices / np.maximum(np.linalg.norm(matrices, axis=-2, keepdims=True), 1e-300)


def bend_rotations(rest_globals: np.ndarray, posed_globals: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """``(J, 3, 3)`` world rotation of each joint relative to its parent, posed against rest.

    ``B = (R_j R_j0^T)(R_p R_p0^T)^T``: how far the joint turned beyond what its parent carried it; its angle is
    the angle between the joint's posed and rest rotation relative to its parent.  Roots get the identity.
    """
    rest = unit_rotations(rest_globals[:, :3, :3])
    posed = unit_rotations(posed_globals[:, :3, :3])
    change = posed @ np.swapaxes(rest, -1, -2)
    parent_change = np.where((parents >= 0)[:, None, None], change[np.maximum(parents, 0)], np.eye(3))
    bends = change @ np.swapaxes(parent_change, -1, -2)
    return np.where((parents >= 0)[:, None, None], bends, np.eye(3))


def bend_angles(rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angles ``(J,)`` float64 degrees and unit axes ``(J, 3)`` float64 (zero when unbent) of ``(J, 3, 3)``."""
    trace = np.trace(rotations, axis1=-2, axis2=-1)
    angles = np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))
    skew = np.stack(
        [
            rotations[:, 2, 1] - rotations[:, 1, 2],
            rotations[:, 0, 2] - rotations[:, 2, 0],
            rotations[:, 1, 0] - rotations[:, 0, 1],
        ],
        axis=1,
    )
    length = np.linalg.norm(skew, axis=1, keepdims=True)
    axes = np.where(length > 1e-12, skew / np.maximum(length, 1e-300), 0.0)
    return angles, axes


def choose_joint(poses: dict[int, SkinPose], name: str | None, source: str | None) -> JointChoice:
    """The named joint (first skin holding it) or the most bent one.

    Raises:
        UsageError: no joint of a posed skin has that name.
    """
    candidates = []
    for skin, pose in poses.items():
        angles, axes = bend_angles(bend_rotations(pose.rest_globals, pose.posed_globals, pose.parents))
        for index, joint_name in enumerate(pose.names):
            if name is None or joint_name == name:
                candidates.append((skin, index, joint_name, float(angles[index]), axes[index]))
    if not candidates:
        known = sorted({n for pose in poses.values() for n in pose.names})
        shown = ", ".join(known[:12]) + (", ..." if len(known) > 12 else "")
        raise UsageError(f"no joint named {name!r} in a skinned mesh's skin (joints: {shown})", source)
    best = candidates[0] if name is not None else max(candidates, key=lambda c: c[3])  # max keeps the first tie
    skin, index, joint_name, angle, axis = best
    return JointChoice(skin, index, joint_name, angle, axis, 0.0, name is not None)


def pose_method(pose: SkinPose, method) -> np.ndarray:
    """``(N, 3)`` float64 world positions of the merged primitives posed with ``method`` (default options, a fresh
    method cache per primitive)."""
    return np.concatenate([method.deform(replace(job, cache={})).positions[0] for job in pose.jobs])


def time_method(pose: SkinPose, method) -> float:
    """Milliseconds per frame of ``method`` on the merged primitives: the best of ``TIMING_REPEATS`` calls on a
    batch of ``TIMING_FRAMES`` copies of the frame, each primitive's method cache warmed by a first call."""
    batches = [batch_job(job, TIMING_FRAMES) for job in pose.jobs]
    for job in batches:
        with method.deform(job):
            pass  # each result goes back to the output pool, so the timed calls reuse memory as a bake does
    best = np.inf
    for _ in range(TIMING_REPEATS):
        start = clock.perf_counter()
        for job in batches:
            with method.deform(job):
                pass
        best = min(best, clock.perf_counter() - start)
    return 1000.0 * best / TIMING_FRAMES


def batch_job(job: SkinningJob, frames: int) -> SkinningJob:
    """A copy of a single-frame job holding ``frames`` copies of its frame, with its own empty cache."""

    def repeat(array):
        return None if array is None or array.ndim < 3 else np.repeat(array, frames, axis=0)

    return replace(
        job,
        skin_matrices=np.repeat(job.skin_matrices, frames, axis=0),
        joint_globals=np.repeat(job.joint_globals, frames, axis=0),
        positions=job.positions if job.positions.ndim == 2 else repeat(job.positions),
        normals=job.normals if job.normals is None or job.normals.ndim == 2 else repeat(job.normals),
        tangents=job.tangents if job.tangents is None or job.tangents.ndim == 2 else repeat(job.tangents),
        cache={},
    )


def compare(
    asset: Asset,
    when: float,
    animation_index: int | None,
    methods: dict[str, Any],
    joint: str | None = None,
    timing: bool = True,
) -> Comparison:
    """Pose, measure and (optionally) time every method of ``methods`` (name -> method, :func:`resolve_methods`)
    on the skin of the chosen joint, with default options.

    Raises:
        UsageError: no skinned mesh, an unknown joint, or no vertex near the joint.
    """
    poses = skin_poses(asset, animation_index, when)
    choice = choose_joint(poses, joint, asset.source_path)
    pose = poses[choice.skin]
    influenced = ((pose.joints == choice.index) & (pose.weights > 0)).any(axis=1)
    region = fig.joint_region(pose.rest, pose.rest_globals[:, :3, 3], pose.parents, pose.top, influenced, choice.index)
    if not region.inside.any():
        raise UsageError(
            f"no vertex lies within {fig.REGION:g} joint radii of joint {choice.name!r}", asset.source_path
        )
    choice.radius = region.joint_radius
    results = []
    for name, method in methods.items():
        posed = pose_method(pose, method)
        figures, change = fig.joint_figures(
            pose.rest, posed, pose.triangles, pose.posed_globals[:, :3, 3], pose.parents, region
        )
        results.append(MethodResult(name, posed, change, figures, time_method(pose, method) if timing else None))
    animation = None if animation_index is None else asset.animations[animation_index].name
    return Comparison(asset.source_path, float(when), animation, choice, pose, region, results)
