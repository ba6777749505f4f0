"""Bulging-free dual quaternion skinning (method ``bulgefree``), after Kim and Han (2014).

YoungBeom Kim and JungHyun Han, "Bulging-free dual quaternion skinning", Computer Animation and Virtual Worlds
25(3-4), 2014 (CASA 2014), doi:10.1002/cav.1604.  The idea: DQS keeps volume at a bent joint by pushing the outer
side of the bend away from the bones; remember how far each vertex is from its bone when undeformed, and after
DQS pull every vertex that ended up farther than that back to that distance.

What this module computes, per vertex ``i`` (bind position ``p``, morphed when the job's morphs are animated) and
frame ``f``:

1. ``v = DQS(i, f)`` (:func:`dqtool.extension.dqs`: positions, normals, tangents).
2. Its bone: ``j`` = the top-weighted joint (:func:`dqtool.extension.top_joint`, ties: lowest joint).  The
   bone segments are those of :func:`dqtool.extension.bone_segments` (one from each joint to each child; a
   leaf joint gets one along its limb axis, option ``axis``, as long as its vertices reach); the vertex's segment
   is the one of ``j``'s segments nearest to it in the rest pose (``j`` owns one unless it has several children).
3. The posed segment: from joint ``j``'s posed position to its posed child's (``joint_globals``); a leaf's runs
   along its posed limb axis, its length scaled with the joint.  ``c`` = the segment's nearest point to ``v``,
   ``d = |v - c|``.
4. The rest distance ``d0``: the distance from the same posed segment to ``M_j p``, where the vertex would be
   if it followed its bone alone (``M_j`` = the joint's skinning matrix).  For a rig whose rest pose is its bind
   pose this is the rest-pose distance of the vertex to that segment; in general it is the bind-pose distance
   (the mesh as modelled), carried along with the bone's scale, and with the bone's current length if that is
   animated.
5. If ``d > d0`` (beyond a tolerance of :data:`RELATIVE_TOLERANCE` times the rest mesh's bounding-box diagonal,
   so rounding never moves a vertex): ``v' = c + (v - c) · d0 / d``: ``v`` moves toward its segment along the line
   through its nearest point of the segment (the perpendicular to the bone wherever that point lies inside the
   segment) until it is ``d0`` away.  Else ``v' = v``.
6. ``out = v + strength · (v' - v)``.

Only blended vertices are looked at: one whose non-zero weights all name a single joint moves rigidly with it
under DQS (``v = M_j p``, so ``d = d0``) and one without weights stays at its bind position; neither is ever
moved.  Normals and tangents are the DQS ones, unchanged: the pull runs along the direction from the bone, which
on a limb is close to the DQS normal, and recomputing normals from the triangles would discard authored normals
and hard edges (and split at UV seams).  Where a vertex's nearest point is the end of its segment (past a joint),
the pull runs toward that end, rounding the outside of a bend into a sphere about the joint.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import dqtool
from dqtool.extension import (
    Deformed,
    InputError,
    Param,
    SkinningJob,
    UsageError,
    bone_segments,
    check_axis,
    check_options,
    dqs,
    job_influences,
    parse_axis,
    resolve_axis,
    top_joint,
)

RELATIVE_TOLERANCE = 1e-9
"""A vertex is pulled back only when it lies farther than its rest distance ``d0`` by more than this fraction of the
rest mesh's bounding-box diagonal (the rounding of DQS against the rigid position stays far below it)."""

VERTEX_FRAMES_PER_CHUNK = 1 << 18
"""Vertex-frames corrected at once (bounds the temporaries of a long batch)."""

MIN_RUN = 1024
"""Consecutive vertices of one segment, from this many on, are corrected through a slice (a view, no gather);
at most ``N / MIN_RUN`` such runs, so the loop over them stays short."""


def parse_strength(text: str) -> float:
    """Param parser: a number in [0, 1]."""
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"strength must be between 0 and 1, got {text!r}")
    return value


def segment_distance(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Distance from each point to its own segment.

    Args:
        points, starts, ends: ``(..., 3)`` float64, broadcast together (one segment per point; a zero-length
            segment is a point).

    Returns:
        ``(...)`` float64.
    """
    span = ends - starts
    length_sq = np.einsum("...a,...a->...", span, span)
    along = np.einsum("...a,...a->...", points - starts, span)
    t = np.clip(along / np.where(length_sq > 0, length_sq, 1.0), 0.0, 1.0)
    return np.linalg.norm(points - starts - t[..., None] * span, axis=-1)


def rest_positions(job: SkinningJob, weights: np.ndarray) -> np.ndarray:
    """``(N, 3)`` float64 rest-pose world positions, for the bone segments (a leaf's length) and each vertex's
    choice among its joint's segments.

    ``job.rest_positions`` (the mesh skinned linearly with the rest-pose matrices) divided by each vertex's weight
    sum, as DQS normalises its blend (a rig whose weights sum to 0.9 would otherwise have its rest mesh shrunk
    toward the origin).  Without rest positions, the (first frame's) positions stand in, as the job contract
    says.

    Args:
        weights: ``(N, K)`` float64.
    """
    if job.rest_positions is None:
        positions = np.asarray(job.positions, dtype=np.float64)
        return positions[0] if positions.ndim == 3 else positions
    total = weights.sum(axis=1)
    divisor = np.where(total > 0, total, 1.0)
    return np.asarray(job.rest_positions, dtype=np.float64) / divisor[:, None]


class RestBones:
    """What the correction needs from the rest pose of one primitive (computed once, kept in ``job.cache``).

    Attributes:
        starts, ends: ``(S, 3)`` float64 rest-pose bone segments; owners: ``(S,)`` int64 joint of each.
        child: ``(S,)`` int64 the child joint each segment ends at, -1 for a leaf joint's segment.
        leaf_end: ``(S, 3)`` float64 a leaf segment's end in its joint's local frame (0 for the others).
        segment: ``(N,)`` int64 each vertex's segment (of its top-weighted joint, nearest at rest).
        blended: ``(N,)`` bool, the vertex has a non-zero weight on some joint besides its top one.  The others
            move rigidly with their bone under DQS (or stay put, without weights) and are never corrected.
        tolerance: float, world units (:data:`RELATIVE_TOLERANCE` times the rest bounding-box diagonal).
    """

    def __init__(self, job: SkinningJob, joints: np.ndarray, weights: np.ndarray, axis: str):
        rest = rest_positions(job, weights)
        self.starts, self.ends, self.owners = bone_segments(
            rest, joints, weights, job.rest_globals, job.joint_parents, axis
        )
        top = top_joint(joints, weights)
        joint_count = len(job.rest_globals)
        # table (J, M): the segments each joint owns, padded with -1 (M = most segments of one joint)
        order = np.argsort(self.owners, kind="stable")
        counts = np.bincount(self.owners, minlength=joint_count)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        rank = np.arange(len(order)) - first[self.owners[order]]
        table = np.full((joint_count, max(1, int(counts.max(initial=0)))), -1, dtype=np.int64)
        table[self.owners[order], rank] = order

        self.segment = np.full(len(rest), -1, dtype=np.int64)
        distance_at_rest = np.full(len(rest), np.inf)
        for k in range(table.shape[1]):  # loop over a joint's segments (children), vectorised over vertices
            candidate = table[top, k]
            usable = candidate >= 0
            safe = np.where(usable, candidate, 0)
            distance = segment_distance(rest, self.starts[safe], self.ends[safe])
            better = usable & (distance < distance_at_rest)
            self.segment[better] = candidate[better]
            distance_at_rest[better] = distance[better]
        others = (weights != 0) & (joints != top[:, None])
        self.blended = others.any(axis=1) & (self.segment >= 0)
        self.segment[self.segment < 0] = 0
        self.child, self.leaf_end = segment_ends(
            self.starts, self.ends, self.owners, job.rest_globals, job.joint_parents, axis
        )
        blended = np.flatnonzero(self.blended)
        by_segment = blended[np.argsort(self.segment[blended], kind="stable")]
        cuts = np.flatnonzero(np.diff(self.segment[by_segment])) + 1
        self._groups = [
            (int(self.segment[group[0]]), part)
            for group in np.split(by_segment, cuts)
            if len(group)
            for part in _runs(group)
        ]
        extent = float(np.linalg.norm(np.ptp(rest, axis=0))) if len(rest) else 0.0
        self.tolerance = RELATIVE_TOLERANCE * extent

    def blended_by_segment(self) -> list[tuple[int, np.ndarray | slice]]:
        """``(segment, vertices)`` covering every blended vertex once: a slice for each run of consecutive
        vertices of one segment (the correction then works on views, without gathering), an ``(n,)`` int64
        array for the segment's other vertices."""
        return self._groups


def segment_ends(
    starts: np.ndarray,
    ends: np.ndarray,
    owners: np.ndarray,
    rest_globals: np.ndarray,
    joint_parents: np.ndarray,
    axis: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Where each segment of :func:`dqtool.extension.bone_segments` ends, so that it can be posed.

    A joint with children owns one segment per child (matched here by the child's rest position); a leaf owns
    one along its limb axis, whose end is kept in the joint's local frame: ``axis · length / |R · axis|`` with
    ``R`` the joint's rest 3x3 (no inverse needed, so a zero-scale joint gives a zero-length segment).

    Args:
        starts, ends: ``(S, 3)`` float64; owners: ``(S,)`` int64; rest_globals ``(J, 4, 4)``; joint_parents
            ``(J,)``; axis: the signed local limb axis.

    Returns:
        (child ``(S,)`` int64, -1 for leaf segments; leaf_end ``(S, 3)`` float64, 0 for child segments).
    """
    heads = np.asarray(rest_globals, dtype=np.float64)[:, :3, 3]
    parents = np.asarray(joint_parents, dtype=np.int64)
    child = np.full(len(owners), -1, dtype=np.int64)
    leaf_end = np.zeros((len(owners), 3))
    local_axis = parse_axis(axis)
    for s, owner in enumerate(owners):  # loop over segments (joints)
        children = np.flatnonzero(parents == owner)
        if len(children):
            child[s] = children[np.argmin(np.linalg.norm(heads[children] - ends[s], axis=1))]
        else:
            stretch = np.linalg.norm(rest_globals[owner, :3, :3] @ local_axis)
            length = np.linalg.norm(ends[s] - starts[s])
            leaf_end[s] = local_axis * (length / stretch if stretch > 0 else 0.0)
    return child, leaf_end


def posed_segments(joint_globals: np.ndarray, bones: RestBones) -> tuple[np.ndarray, np.ndarray]:
    """``(F, J, 4, 4)`` joint globals -> the bone segments posed: (starts, ends), each ``(F, S, 3)`` float64."""
    globals_ = np.asarray(joint_globals, dtype=np.float64)
    owner = globals_[:, bones.owners]  # (F, S, 4, 4)
    starts = owner[..., :3, 3]
    leaf = np.einsum("fsab,sb->fsa", owner[..., :3, :3], bones.leaf_end) + starts
    child_heads = globals_[:, np.maximum(bones.child, 0)][..., :3, 3]  # (F, S, 3)
    ends = np.where((bones.child >= 0)[None, :, None], child_heads, leaf)
    return starts, ends


def _runs(indices: np.ndarray) -> list[np.ndarray | slice]:
    """Ascending ``(n,)`` indices as slices for their runs of at least :data:`MIN_RUN` consecutive indices, and
    one ``(m,)`` int64 array holding the rest (when there is any)."""
    bounds = np.concatenate([[0], np.flatnonzero(np.diff(indices) != 1) + 1, [len(indices)]])
    lengths = np.diff(bounds)
    long = lengths >= MIN_RUN
    parts: list[np.ndarray | slice] = [
        slice(int(indices[lo]), int(indices[lo]) + int(size)) for lo, size in zip(bounds[:-1][long], lengths[long])
    ]
    loose = indices[np.repeat(~long, lengths)]
    if len(loose):
        parts.append(loose)
    return parts


def rest_bones(job: SkinningJob, joints: np.ndarray, weights: np.ndarray, axis: str) -> RestBones:
    """The job's :class:`RestBones`, from ``job.cache`` when an earlier frame batch of the primitive made them."""
    key = ("bulgefree rest bones", axis)
    if key not in job.cache:
        job.cache[key] = RestBones(job, joints, weights, axis)
    return job.cache[key]


def check_rig(job: SkinningJob) -> None:
    """Raise InputError unless joint globals ``(F, J, 4, 4)``, rest globals ``(J, 4, 4)`` and parents ``(J,)``
    match the skin matrices."""
    frames, joint_count = np.shape(job.skin_matrices)[:2]
    expected = {
        "joint_globals": (frames, joint_count, 4, 4),
        "rest_globals": (joint_count, 4, 4),
        "joint_parents": (joint_count,),
    }
    for name, shape in expected.items():
        if np.shape(getattr(job, name)) != shape:
            raise InputError(f"{name} must be {shape} to match the skin matrices, got {np.shape(getattr(job, name))}")


def _segment_distance_sq(points: np.ndarray, start: np.ndarray, span: np.ndarray, inverse_length_sq: np.ndarray):
    """Points ``(f, n, 3)``, one segment per frame (start, span ``(f, 1, 3)``, ``1/|span|²`` ``(f, 1)``, 0 for a
    point) -> (from the nearest point to each point ``(f, n, 3)``, squared distance ``(f, n)``)."""
    offset = points - start
    t = np.matmul(offset, span[:, 0, :, None])[..., 0]
    t *= inverse_length_sq
    np.clip(t, 0.0, 1.0, out=t)
    radial = offset - t[..., None] * span
    return radial, np.einsum("fna,fna->fn", radial, radial)


def pull_back(positions: np.ndarray, job: SkinningJob, bones: RestBones, strength: float) -> dict[str, Any]:
    """Pull DQS positions back to their rest distance ``d0`` from their bone, in place.

    Only blended vertices (:attr:`RestBones.blended`) are looked at, one bone segment at a time (a loop over
    segments, i.e. over joints, vectorised over the segment's vertices and a chunk of frames of about
    :data:`VERTEX_FRAMES_PER_CHUNK` vertex-frames): the posed segment and the joint's skinning matrix are then
    broadcast, not gathered per vertex.

    Args:
        positions: ``(F, N, 3)`` float64 DQS positions of the job, corrected in place.
        job: the job (bind positions ``(N, 3)`` or ``(F, N, 3)``, skin matrices and joint globals
            ``(F, J, 4, 4)``).
        bones: the job's :class:`RestBones`.
        strength: in [0, 1].

    Returns:
        stats: ``pulled_vertices`` (vertices pulled back in at least one frame), ``pulled_vertex_frames``,
        ``max_pull`` (largest distance a vertex moved, world units).
    """
    frames, count = positions.shape[:2]
    bind = np.asarray(job.positions, dtype=np.float64)
    skin = np.asarray(job.skin_matrices, dtype=np.float64)
    starts, ends = posed_segments(job.joint_globals, bones)
    spans = ends - starts
    length_sq = np.einsum("fsa,fsa->fs", spans, spans)
    inverse_length_sq = np.where(length_sq > 0, 1.0 / np.where(length_sq > 0, length_sq, 1.0), 0.0)

    every = np.arange(count)
    ever = np.zeros(count, dtype=bool)
    pulled_frames = 0
    max_pull = 0.0
    for s, vertices in bones.blended_by_segment():  # loop over segments (joints)
        owner = bones.owners[s]
        index = every[vertices]
        step = max(1, VERTEX_FRAMES_PER_CHUNK // len(index))
        for begin in range(0, frames, step):  # frame chunks
            fr = slice(begin, min(frames, begin + step))
            start, span = starts[fr, s, None, :], spans[fr, s, None, :]
            inverse = inverse_length_sq[fr, s, None]
            radial, distance_sq = _segment_distance_sq(positions[fr, vertices], start, span, inverse)
            matrix = skin[fr, owner]  # (f, 4, 4): where the vertex would be, following its bone alone
            points = bind[vertices] if bind.ndim == 2 else bind[fr, vertices]
            rigid = np.matmul(points, np.swapaxes(matrix[:, :3, :3], -1, -2)) + matrix[:, None, :3, 3]
            target = np.sqrt(_segment_distance_sq(rigid, start, span, inverse)[1])  # d0, (f, n)
            pull = distance_sq > (target + bones.tolerance) ** 2
            if not pull.any():
                continue
            factor = np.where(pull, strength * (target / np.sqrt(np.where(pull, distance_sq, 1.0)) - 1.0), 0.0)
            touched = pull.any(axis=0)
            moved = index[touched]
            if touched.all():
                positions[fr, vertices] += factor[..., None] * radial
            else:
                positions[fr, moved] += factor[:, touched, None] * radial[:, touched]
            ever[moved] = True
            pulled_frames += int(np.count_nonzero(pull))
            max_pull = max(max_pull, float(np.max(np.abs(factor) * np.sqrt(distance_sq))))
    return {"pulled_vertices": int(np.count_nonzero(ever)), "pulled_vertex_frames": pulled_frames, "max_pull": max_pull}


def bulgefree(job: SkinningJob, strength: float = 1.0, axis: str = "+y") -> Deformed:
    """DQS, then the pull-back (see the module docstring); ``strength == 0`` is plain :func:`dqs`.

    Args:
        job: positions ``(N, 3)`` or ``(F, N, 3)``; joints/weights ``(N, K)``; skin matrices and joint globals
            ``(F, J, 4, 4)``; rest globals ``(J, 4, 4)``; parents ``(J,)``; rest positions ``(N, 3)`` or None.
        strength: blend between DQS (0) and the pulled-back result (1).
        axis: signed local limb axis of leaf joints (their segment), or ``auto``, as for ``dqs-bc``.

    Returns:
        Deformed with ``(F, N, 3)`` float64 positions; normals and tangents are the DQS ones; stats as
        :func:`pull_back`.
    """
    axis = resolve_axis(job, axis)[0]
    if strength == 0:
        deformed = dqs(job)
        deformed.stats = {"pulled_vertices": 0, "pulled_vertex_frames": 0, "max_pull": 0.0}
        return deformed
    joints, weights = job_influences(job)  # checks the job
    check_rig(job)
    bones = rest_bones(job, joints, weights, axis)
    deformed = dqs(job)
    deformed.stats = pull_back(deformed.positions, job, bones, float(strength))
    return deformed


class BulgingFreeDqs:
    """The ``bulgefree`` method."""

    name = "bulgefree"
    description = (
        "Bulging-free DQS (Kim & Han 2014): after DQS, vertices farther from their top-weighted bone "
        "than undeformed are pulled back to that distance."
    )
    params = (
        Param("strength", 1.0, "0..1: blend from plain dqs (0) to the fully pulled-back result (1)", parse_strength),
        Param(
            "axis",
            "auto",
            "signed local limb axis of leaf joints (their bone segment): +x -x +y -y +z -z, "
            "or auto (detected per skin)",
            check_axis,
        ),
    )

    def deform(self, job: SkinningJob, **options: Any) -> Deformed:
        values = check_options(self, options)
        try:
            strength = parse_strength(values["strength"])
            check_axis(values["axis"])
        except (TypeError, ValueError) as error:
            raise UsageError(f"bulgefree: {error}") from None
        return bulgefree(job, strength, values["axis"])


@dqtool.hookimpl
def register_skinning_methods(register):
    register(BulgingFreeDqs())
