"""Joint radii (method.md section 3): each vertex's rest-pose world distance to the nearest bone segment.

Everything is measured in world space with the skeleton at its rest pose, the space the compensation's offset is
added in: vertices are their rest-pose skinned positions and joint ``j`` sits at ``rest_globals[j][:3, 3]``
(``dqtool.skinning.pipeline.rest_pose`` makes both), so a centimetre mesh under a 0.01-scaled root gets radii in
metres.  A segment runs from each joint to each of its children; a joint without children gets a segment along
its limb axis (``rest_globals`` 3x3 applied to the signed local axis, normalised), as long as the farthest
projection on that axis of the vertices whose top weight is that joint (zero length when none).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from . import accel
from .base import top_joint
from .limbs import parse_axis

PAIRS_PER_CHUNK = 1 << 16
"""Vertex-segment distances held in memory at once."""


def bone_segments(
    positions: np.ndarray,
    joints: np.ndarray,
    weights: np.ndarray,
    rest_globals: np.ndarray,
    joint_parents: np.ndarray,
    axis: str = "+y",
    dominant: np.ndarray | None = None,
    compiled: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rest-pose bone segments of a skin (``dqtool validate``'s nearest-bone rule uses them too).

    Args:
        positions: ``(N, 3)`` float64 rest-pose world positions; joints, weights: ``(N, K)``.
        rest_globals: ``(J, 4, 4)`` float64 joint world transforms in the rest pose.
        joint_parents: ``(J,)`` int64 parent joint or -1.
        axis: signed local limb axis.
        dominant: ``(N,)`` each vertex's top joint (:func:`dqtool.skinning.base.top_joint`) when the caller has it.
        compiled: find the leaves' lengths on the compiled kernel.

    Returns:
        (starts ``(S, 3)``, ends ``(S, 3)``) float64 and owners ``(S,)`` int64, the joint each segment starts at.
    """
    heads = rest_globals[:, :3, 3]
    parents = np.asarray(joint_parents, dtype=np.int64)
    children = np.flatnonzero(parents >= 0)
    starts, ends, owners = [heads[parents[children]]], [heads[children]], [parents[children]]

    has_child = np.zeros(len(heads), dtype=bool)
    has_child[parents[children]] = True
    leaves = np.flatnonzero(~has_child)
    if len(leaves):
        direction = np.einsum("jab,b->ja", rest_globals[leaves, :3, :3], parse_axis(axis))
        direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-300)
        dominant = top_joint(joints, weights) if dominant is None else dominant
        slot = np.full(len(heads), -1)
        slot[leaves] = np.arange(len(leaves))
        length = _leaf_reach(positions, dominant, slot, heads[leaves], direction, compiled)
        starts.append(heads[leaves])
        ends.append(heads[leaves] + direction * length[:, None])
        owners.append(leaves)
    return np.concatenate(starts), np.concatenate(ends), np.concatenate(owners)


def _leaf_reach(
    positions: np.ndarray,
    dominant: np.ndarray,
    slot: np.ndarray,
    heads: np.ndarray,
    directions: np.ndarray,
    compiled: bool,
) -> np.ndarray:
    """``(L,)`` float64: per leaf joint the farthest projection on its axis of the vertices it dominates (0 if none).

    Args:
        positions: ``(N, 3)`` float64; dominant: ``(N,)`` int64 top joint per vertex.
        slot: ``(J,)`` int64 each joint's leaf number, -1 for a joint with children.
        heads, directions: ``(L, 3)`` float64 each leaf's position and unit axis.
    """
    length = np.zeros(len(heads))
    if compiled:
        accel.kernels().leaf_reach_kernel(positions, dominant, slot, heads, directions, length)
        return length
    owned = slot[dominant] >= 0
    owner = slot[dominant[owned]]
    reach = np.einsum("na,na->n", positions[owned] - heads[owner], directions[owner])
    np.maximum.at(length, owner, reach)
    return length


def distance_to_segments(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """``(N, 3)`` points, ``(S, 3)`` segments -> ``(N,)`` float64 distance to the nearest segment.

    With ``a`` a segment's start, ``D`` its span and ``t`` the clamped projection parameter,
    ``|p - a - t D|² = |p|² + (|a|² - 2 p·a) + t (t |D|² - 2 (p - a)·D)``; both dot products come from one matrix
    product each (points padded with a 1), the ``|p|²`` term is added after the minimum.  Coordinates are
    centred first to keep the expansion accurate.  Chunks hold about PAIRS_PER_CHUNK vertex-segment pairs (and at
    most a quarter of the vertices, so that small meshes need little memory).
    """
    centre = starts.mean(axis=0)
    points, starts, ends = points - centre, starts - centre, ends - centre
    span = ends - starts
    span_sq = np.einsum("sa,sa->s", span, span)
    inv_span_sq = np.where(span_sq > 0, 1.0 / np.where(span_sq > 0, span_sq, 1.0), 0.0)
    # padded point (x, y, z, 1) @ these: 2 (p - a)·D  and  |a|² - 2 p·a
    twice_along = np.vstack([2.0 * span.T, -2.0 * np.einsum("sa,sa->s", starts, span)])
    start_terms = np.vstack([-2.0 * starts.T, np.einsum("sa,sa->s", starts, starts)])
    half_inv = 0.5 * inv_span_sq
    out = np.empty(len(points))
    chunk = max(1, min(PAIRS_PER_CHUNK // max(1, len(starts)), -(-len(points) // 4)))
    for begin in range(0, len(points), chunk):
        p = points[begin : begin + chunk]
        padded = np.hstack([p, np.ones((len(p), 1))])
        along2 = padded @ twice_along
        t = np.multiply(along2, half_inv)
        np.maximum(t, 0.0, out=t)
        np.minimum(t, 1.0, out=t)
        term = np.multiply(t, span_sq)
        term -= along2
        term *= t
        term += padded @ start_terms
        out[begin : begin + chunk] = term.min(axis=1) + np.einsum("na,na->n", p, p)
    return np.sqrt(np.maximum(out, 0.0))


def joint_radii(
    positions: np.ndarray,
    joints: np.ndarray,
    weights: np.ndarray,
    rest_globals: np.ndarray,
    joint_parents: np.ndarray,
    axis: str = "+y",
    compiled: bool | None = None,
) -> np.ndarray:
    """Rest-pose world distance from each vertex to the nearest bone segment of the skin.

    Args:
        positions: ``(N, 3)`` float64 rest-pose world positions.
        joints: ``(N, K)`` int64; weights: ``(N, K)`` float64.
        rest_globals: ``(J, 4, 4)`` float64 joint world transforms in the rest pose.
        joint_parents: ``(J,)`` int64 parent joint index within the skin, or -1.
        axis: signed local limb axis for joints without children (``+y``...).
        compiled: measure on the compiled kernel (:mod:`dqtool.skinning.accel`); None: as it decides for N.

    Returns:
        ``(N,)`` float64.
    """
    positions = np.asarray(positions, dtype=np.float64)
    rest_globals = np.asarray(rest_globals, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.int64)
    weights = np.asarray(weights, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3 or joints.shape[0] != len(positions):
        raise InputError(f"radii need (N, 3) positions and (N, K) joints, got {positions.shape}, {joints.shape}")
    if len(rest_globals) == 0 or len(joint_parents) != len(rest_globals):
        raise InputError(f"{len(joint_parents)} joint parents for {len(rest_globals)} joints")
    if joints.size and (joints.min() < 0 or joints.max() >= len(rest_globals)):
        joints = _zero_weight_slots_to_joint_0(joints, weights, len(rest_globals))
    if not (accel.use_kernels(len(positions)) if compiled is None else compiled):
        starts, ends, _ = bone_segments(positions, joints, weights, rest_globals, joint_parents, axis)
        return distance_to_segments(positions, starts, ends)
    kernels, n = accel.kernels(), len(positions)
    joints, weights = np.ascontiguousarray(joints), np.ascontiguousarray(weights)
    positions = np.ascontiguousarray(positions)
    dominant = np.empty(n, np.int64)
    kernels.run(kernels.top_joint_kernel, n, joints, weights, dominant)
    starts, ends, _ = bone_segments(positions, joints, weights, rest_globals, joint_parents, axis, dominant, True)
    span = ends - starts
    span_sq = np.einsum("sa,sa->s", span, span)
    inverse = np.where(span_sq > 0, 1.0 / np.where(span_sq > 0, span_sq, 1.0), 0.0)
    segments = np.ascontiguousarray(np.vstack([starts.T, span.T, inverse]))
    out = np.empty(n)
    kernels.run(kernels.segment_distance_kernel, n, positions, segments, out)
    return out


def _zero_weight_slots_to_joint_0(joints: np.ndarray, weights: np.ndarray, joint_count: int) -> np.ndarray:
    """``(N, K)`` joints with out-of-range indices of zero weight set to 0.

    Raises:
        InputError: a slot with weight holds an index out of range.
    """
    in_range = (joints >= 0) & (joints < joint_count)
    if np.any(~in_range & (weights != 0)):
        bad = int(np.argmax((~in_range & (weights != 0)).any(axis=1)))
        raise InputError(f"vertex {bad}: joint index out of range (the skin has {joint_count} joints)")
    return np.where(in_range, joints, 0)
