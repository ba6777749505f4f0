"""The built-in rules of ``dqtool validate``: what the compensated skinning needs from a rig (method.md section 4).

Each ``check_*`` function is one rule's check: it reads a :class:`~dqtool.rig.rules.ValidationContext` and yields
findings; :data:`BUILTIN_RULES` ties each to its code, severity, summary and fix.  The thresholds are module
constants, named where they are used.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ..mathx.matrices import singular_transforms
from ..model import nearest_ancestor_in
from ..skinning.base import top_joint
from ..skinning.radii import bone_segments
from .rules import (
    Finding,
    Limbs,
    Rule,
    Severity,
    SkinnedPrimitive,
    ValidationContext,
)

# DQ004 reports a vertex whose weights miss 1 by more than this (float and 8/16-bit normalised storage stay well
# inside it; readers renormalise more closely, see dqtool.io.usd.reader.WEIGHT_SUM_RENORMALISED_BEYOND).
WEIGHT_SUM_REPORTED_BEYOND = 1e-3
# DQ004: below this total a vertex has no weight at all.
NO_WEIGHT = 1e-6
# DQ005 warns when more than this share of the blended vertices have a top joint that is not their nearest bone.
NEAREST_BONE_MAX_SHARE = 0.05
# DQ005: a top joint still counts as nearest when its bone is at most this much farther (relative) than the nearest.
NEAREST_BONE_SLACK = 0.10
# DQ006: scale components differing by more than this (relative to the largest) make a scale key non-uniform.
UNIFORM_SCALE_TOLERANCE = 1e-4
# DQ009: the compensation reads the three largest weights of a vertex.
COMPENSATED_INFLUENCES = 3
# DQ010: an edge is a seam when more than this share of the weight changes joint between its two ends ...
SHARP_EDGE_CHANGE = 0.5
# ... and it changes this many times as steeply as the paper's weight profile Φ(x / (σ r)), σ = 0.63, whose
# steepest gradient is PAPER_GRADIENT / r.
SEAM_STEEPNESS = 2.0
PAPER_GRADIENT = 1.0 / (0.63 * np.sqrt(2.0 * np.pi))
# DQ011: an inverse bind matrix matches the rest pose when it moves no vertex it weights by more than this share of the
# model size (both in world space, rest pose).
BIND_POSE_TOLERANCE = 1e-3
# DQ011: the common rest skin matrix is chosen among at most this many joints' (every joint when fewer).
REFERENCE_CANDIDATES = 64
# DQ014: a mesh counts as rigidly bound when at least this share of its vertices has a single influence.
RIGID_SHARE = 0.9
# Vertices processed at once by the distance computations (bounds the (n, segments, 3) temporaries).
CHUNK = 4096
# DQ005 and DQ010: vertex-segment distances held in memory at once ...
PAIRS_PER_CHUNK = 1 << 18
MIN_CHUNK = 16  # vertices: fewer make the per-chunk overhead dominate on skins of many joints
# ... and at most this many per primitive: beyond it (a mesh of 100,000 vertices on a skin of 5,000 joints) the rule
# reports that it did not check the primitive instead of running for minutes.
MAX_BONE_PAIRS = 500_000_000

REORDER_FIX = "dqtool reorder ASSET -o OUT --order depth"


# --- joint order ---------------------------------------------------------------------------------------------------


def check_depth_order(context: ValidationContext) -> Iterator[Finding]:
    """DQ001: within each skin, a joint's index grows with its depth (skipped with ``--order parents-first``)."""
    if context.order != "depth":
        return
    for s, skin in enumerate(context.asset.skins):
        depth = context.skin_depth(s)
        if len(depth) < 2:
            continue
        late = np.flatnonzero(depth[1:] < np.maximum.accumulate(depth)[:-1]) + 1
        if not late.size:
            continue
        j = int(late[0])
        deeper = int(np.argmax(depth[:j]))
        parents = context.joint_parents(s)
        parents_first = bool(np.all(parents < np.arange(len(parents))))
        note = " (parents do come first: the skin is parents-first, not depth-sorted)" if parents_first else ""
        yield Finding(
            f"skin {s}: {late.size} of {len(depth)} joints come after a deeper joint, first "
            f"{context.joint_label(s, j)} (depth {depth[j]}) after {context.joint_label(s, deeper)} "
            f"(depth {depth[deeper]}){note}",
            skin=s,
            joint=j,
            node=int(skin.joints[j]),
            name=context.node_name(int(skin.joints[j])),
            data={"count": int(late.size), "joints": len(depth), "parents_first": parents_first},
        )


def check_parents_first(context: ValidationContext) -> Iterator[Finding]:
    """DQ002: within each skin, every joint comes after its parent joint (one finding per skin)."""
    for s, skin in enumerate(context.asset.skins):
        parents = context.joint_parents(s)
        early = np.flatnonzero(parents > np.arange(len(parents)))
        if not early.size:
            continue
        j = int(early[0])
        node = int(skin.joints[j])
        yield Finding(
            f"skin {s}: {early.size} of {len(parents)} joints come before their parent, first "
            f"{context.joint_label(s, j)} before its parent {context.joint_label(s, int(parents[j]))}",
            skin=s,
            joint=j,
            node=node,
            name=context.node_name(node),
            data={"count": int(early.size), "joints": [int(k) for k in early], "parent_joint": int(parents[j])},
        )


# --- limb axis -----------------------------------------------------------------------------------------------------


def check_limb_axis(context: ValidationContext) -> Iterator[Finding]:
    """DQ003: every joint's local limb axis runs toward its child (mean or nearest of several; leaves skipped)."""
    axis = context.axis_vector
    reported: set[int] = set()
    for s, skin in enumerate(context.asset.skins):
        limbs = context.limbs(s)
        angles = limbs.off_axis_degrees(axis)
        for j in np.flatnonzero(angles > context.tolerance_deg):
            node = int(skin.joints[j])
            if node in reported:  # a node shared by several skins is reported once
                continue
            reported.add(node)
            yield Finding(
                f"{context.joint_label(s, int(j))}: local {context.axis} is {angles[j]:.1f} degrees off "
                f"{_limb_target(context, s, int(j), limbs)} (tolerance {context.tolerance_deg:g})",
                fix=f"dqtool align ASSET -o OUT --axis {context.axis}",
                skin=s,
                joint=int(j),
                node=node,
                name=context.node_name(node),
                data={"angle_deg": round(float(angles[j]), 3), "children": int(limbs.child_count[j])},
            )


def _limb_target(context: ValidationContext, skin: int, joint: int, limbs: Limbs) -> str:
    """What the joint's axis should point at, for the message."""
    children = limbs.edge_child[limbs.edge_parent == joint]
    if len(children) == 1:
        child = int(context.asset.skins[skin].joints[children[0]])
        return f"the direction to its child {context.node_name(child)!r}"
    return f"the directions to its {len(children)} children (their mean and each one)"


# --- weights -------------------------------------------------------------------------------------------------------


def _weights(item: SkinnedPrimitive) -> tuple[np.ndarray, np.ndarray]:
    """``(joints (N, K) int64, weights (N, K) float64)`` of a skinned primitive."""
    return np.asarray(item.primitive.joints, dtype=np.int64), np.asarray(item.primitive.weights, dtype=np.float64)


def _where(item: SkinnedPrimitive) -> dict:
    return {"skin": item.skin, "mesh": item.mesh, "primitive": item.index}


def check_weight_sum(context: ValidationContext) -> Iterator[Finding]:
    """DQ004: each vertex's weights sum to 1 (a vertex with no weight at all is an error)."""
    for item in context.weighted_primitives:
        _, weights = _weights(item)
        total = weights.sum(axis=1)
        empty = np.abs(total) <= NO_WEIGHT
        off = (np.abs(total - 1.0) > WEIGHT_SUM_REPORTED_BEYOND) & ~empty
        label = context.primitive_label(item)
        if empty.any():
            first = int(np.argmax(empty))
            yield Finding(
                f"{label}: {int(empty.sum())} of {len(total)} vertices have no weight (first: vertex {first}); "
                f"linear skinning collapses them to the origin (DQS leaves them at rest)",
                severity=Severity.ERROR,
                vertex=first,
                data={"count": int(empty.sum())},
                **_where(item),
            )
        if off.any():
            worst = int(np.argmax(np.where(off, np.abs(total - 1.0), -1.0)))
            yield Finding(
                f"{label}: {int(off.sum())} of {len(total)} vertices have weights not summing to 1 "
                f"(worst: vertex {worst}, sum {total[worst]:.4f})",
                vertex=worst,
                data={"count": int(off.sum()), "worst_sum": float(total[worst])},
                **_where(item),
            )


def check_negative_weights(context: ValidationContext) -> Iterator[Finding]:
    """DQ007: no weight is negative."""
    for item in context.weighted_primitives:
        _, weights = _weights(item)
        negative = (weights < 0).any(axis=1)
        if negative.any():
            first = int(np.argmax(negative))
            yield Finding(
                f"{context.primitive_label(item)}: {int(negative.sum())} vertices have negative weights "
                f"(first: vertex {first}, weight {weights[first].min():.4g})",
                vertex=first,
                data={"count": int(negative.sum()), "min_weight": float(weights.min())},
                **_where(item),
            )


def check_joint_range(context: ValidationContext) -> Iterator[Finding]:
    """DQ008: every JOINTS_n index names a joint of the skin (an index out of range with zero weight: warning)."""
    for item in context.skinned_primitives:
        joints, weights = _weights(item)
        count = len(context.asset.skins[item.skin].joints)
        outside = (joints < 0) | (joints >= count)
        weighted = outside & (weights != 0)
        if not outside.any():
            continue
        rows = weighted.any(axis=1) if weighted.any() else outside.any(axis=1)
        first = int(np.argmax(rows))
        slot = int(np.argmax(weighted[first] if weighted.any() else outside[first]))
        if weighted.any():
            message = (
                f"{int(rows.sum())} vertices put weight on joints outside skin {item.skin}'s {count} joints "
                f"(first: vertex {first}, joint index {joints[first, slot]}, weight {weights[first, slot]:.4g})"
            )
            severity = Severity.ERROR
        else:
            message = (
                f"{int(rows.sum())} vertices carry joint indices outside skin {item.skin}'s {count} joints "
                f"with zero weight (first: vertex {first}, index {joints[first, slot]})"
            )
            severity = Severity.WARNING
        yield Finding(
            f"{context.primitive_label(item)}: {message}",
            severity=severity,
            vertex=first,
            data={"count": int(rows.sum()), "joints": count},
            **_where(item),
        )


def check_influence_count(context: ValidationContext) -> Iterator[Finding]:
    """DQ009: how many vertices have more influences than the compensation reads (the top 3)."""
    for item in context.weighted_primitives:
        _, weights = _weights(item)
        used = (weights > 0).sum(axis=1)
        many = used > COMPENSATED_INFLUENCES
        if not many.any():
            continue
        ranked = -np.sort(-weights, axis=1)
        ignored = ranked[:, COMPENSATED_INFLUENCES:].sum(axis=1)
        first = int(np.argmax(ignored))
        yield Finding(
            f"{context.primitive_label(item)}: {int(many.sum())} of {len(used)} vertices ({many.mean():.0%}) have "
            f"more than {COMPENSATED_INFLUENCES} influences (up to {int(used.max())}); the compensation reads the top "
            f"{COMPENSATED_INFLUENCES} only (largest weight left out: {ignored[first]:.3f} at vertex {first})",
            vertex=first,
            data={
                "count": int(many.sum()),
                "share": float(many.mean()),
                "max_influences": int(used.max()),
                "max_ignored_weight": float(ignored[first]),
            },
            **_where(item),
        )


def check_weight_smoothness(context: ValidationContext) -> Iterator[Finding]:
    """DQ010: weights vary smoothly across mesh edges.

    An edge is a seam when it hands more than half the weight to other joints and does so more than
    ``SEAM_STEEPNESS`` times as steeply as the paper's weight profile (``Φ(x / (0.63 r))``, steepest gradient
    ``PAPER_GRADIENT / r``), with ``r`` the distance of its ends to the nearest bone.  Coarse meshes whose
    weights change a lot per edge but slowly per unit of length are smooth by this measure.
    """
    for item in context.weighted_primitives:
        edges = mesh_edges(item.primitive.triangles())
        if not len(edges):
            continue
        joints, weights = _weights(item)
        change = weight_change(joints, weights, edges)
        positions = np.asarray(item.primitive.positions, dtype=np.float64)
        length = np.linalg.norm(positions[edges[:, 0]] - positions[edges[:, 1]], axis=1)
        if (skipped := _pairs_beyond_ceiling(context, item, "DQ010")) is not None:
            yield skipped
            continue
        radius = nearest_bones(context, item).distance
        radius = np.maximum(np.maximum(radius[edges[:, 0]], radius[edges[:, 1]]), 1e-6 * context.model_size)
        steepness = change * radius / np.maximum(length, 1e-12) / PAPER_GRADIENT
        seam = (change > SHARP_EDGE_CHANGE) & (steepness > SEAM_STEEPNESS)
        if not seam.any():
            continue
        worst = int(np.argmax(np.where(seam, change, -1.0)))
        a, b = (int(v) for v in edges[worst])
        yield Finding(
            f"{context.primitive_label(item)}: {int(seam.sum())} of {len(edges)} edges ({seam.mean():.1%}) hand more "
            f"than {SHARP_EDGE_CHANGE:.0%} of the weight to other joints, over {SEAM_STEEPNESS:g}x steeper than the "
            f"paper's weight profile (worst: vertices {a}-{b}, {change[worst]:.0%})",
            vertex=a,
            data={
                "count": int(seam.sum()),
                "edges": len(edges),
                "share": float(seam.mean()),
                "worst_edge": [a, b],
                "worst_change": float(change[worst]),
            },
            **_where(item),
        )


def mesh_edges(triangles: np.ndarray) -> np.ndarray:
    """Unique undirected edges ``(E, 2)`` int64 (smaller index first) of triangles ``(T, 3)`` int64."""
    triangles = np.asarray(triangles, dtype=np.int64)
    pairs = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    pairs = np.sort(pairs, axis=1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    return np.unique(pairs, axis=0) if len(pairs) else pairs.reshape(0, 2)


def weight_change(joints: np.ndarray, weights: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Share of the weight that changes joint along each edge: half the L1 distance of the two weight vectors.

    Influences are compared by joint, whatever slot they sit in (a joint listed twice counts once, summed).

    Args:
        joints: ``(N, K)`` int64; weights: ``(N, K)`` float64; edges: ``(E, 2)`` int64 vertex pairs.

    Returns:
        ``(E,)`` float64 in [0, 1] for normalised weights (0: same weights, 1: disjoint joints).
    """
    a, b = edges[:, 0], edges[:, 1]
    slot_joints = np.concatenate([joints[a], joints[b]], axis=1)
    slot_weights = np.concatenate([weights[a], -weights[b]], axis=1)
    span = int(slot_joints.max() - slot_joints.min()) + 1
    edge_ids = np.repeat(np.arange(len(edges), dtype=np.int64), slot_joints.shape[1])
    keys = edge_ids * span + (slot_joints - slot_joints.min()).ravel()
    unique_keys, group = np.unique(keys, return_inverse=True)
    difference = np.bincount(group.ravel(), weights=slot_weights.ravel())
    return np.bincount(unique_keys // span, weights=np.abs(difference), minlength=len(edges)) / 2.0


# --- nearest bone --------------------------------------------------------------------------------------------------


def check_nearest_bone(context: ValidationContext) -> Iterator[Finding]:
    """DQ005: a blended vertex's top-weighted joint owns its nearest bone (warns above a share of vertices).

    Only vertices with at least two influences count: the compensation leaves the others alone, so their radius
    does not matter.  A vertex breaks the assumption when the nearest segment of its top joint is more than
    ``NEAREST_BONE_SLACK`` farther than the nearest segment of all.
    """
    for item in context.skinned_primitives:
        joints, weights = _weights(item)
        count = len(context.asset.skins[item.skin].joints)
        top = _top_joints(joints, weights, count)
        blended = (top >= 0) & ((weights > 0).sum(axis=1) > 1)
        if not blended.any():
            continue
        if (skipped := _pairs_beyond_ceiling(context, item, "DQ005")) is not None:
            yield skipped
            continue
        bones = nearest_bones(context, item)
        nearest = bones.joint
        breaks = blended & (bones.to_top > bones.distance * (1 + NEAREST_BONE_SLACK) + 1e-6 * context.model_size)
        share = breaks.sum() / blended.sum()
        if share <= NEAREST_BONE_MAX_SHARE:
            continue
        first = int(np.argmax(breaks))
        pairs, counts = np.unique(np.stack([top[breaks], nearest[breaks]], axis=1), axis=0, return_counts=True)
        common_top, common_nearest = (int(v) for v in pairs[np.argmax(counts)])
        names = context.asset.skins[item.skin].joint_names(context.asset.nodes)
        yield Finding(
            f"{context.primitive_label(item)}: for {int(breaks.sum())} of {int(blended.sum())} blended vertices "
            f"({share:.0%}) the top-weighted joint is not the nearest bone (most often top {names[common_top]!r}, "
            f"nearest {names[common_nearest]!r}; first: vertex {first})",
            vertex=first,
            data={"count": int(breaks.sum()), "blended": int(blended.sum()), "share": float(share)},
            **_where(item),
        )


def check_rigid_binding(context: ValidationContext) -> Iterator[Finding]:
    """DQ014: a mesh whose vertices nearly all follow one joint, where the compensation has nothing to do."""
    for item in context.weighted_primitives:
        _, weights = _weights(item)
        single = (weights > 0).sum(axis=1) <= 1
        if single.mean() >= RIGID_SHARE:
            yield Finding(
                f"{context.primitive_label(item)}: {single.mean():.0%} of its {len(single)} vertices follow a single "
                f"joint; DQS and its compensation equal linear skinning there",
                data={"share": float(single.mean())},
                **_where(item),
            )


def _top_joints(joints: np.ndarray, weights: np.ndarray, count: int) -> np.ndarray:
    """``(N,)`` int64 the top-weighted joint of each vertex (ties as dqs-bc breaks them), -1 where it has no
    weight or names no joint."""
    top = top_joint(joints, weights)
    valid = (weights.max(axis=1, initial=0.0) > 0) & (top >= 0) & (top < count)
    return np.where(valid, top, -1)


@dataclass(frozen=True)
class NearestBones:
    """Per vertex of a skinned primitive, bind space: the nearest bone segment and the top joint's nearest one.

    Attributes:
        distance: ``(N,)`` float64 distance to the nearest segment of the skin (inf when the skin has none).
        joint: ``(N,)`` int64 the joint owning that segment (-1 when none).
        to_top: ``(N,)`` float64 distance to the nearest segment of the vertex's top-weighted joint (inf when that
            joint owns none or the vertex has no top joint).
    """

    distance: np.ndarray
    joint: np.ndarray
    to_top: np.ndarray


def _segments(context: ValidationContext, item: SkinnedPrimitive) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``bone_segments`` of the primitive's skin in bind space, by owner: starts, ends ``(S, 3)`` float64, owners
    ``(S,)`` int64."""
    joints, weights = _weights(item)
    count = len(context.asset.skins[item.skin].joints)
    positions = np.asarray(item.primitive.positions, dtype=np.float64)
    usable = np.where((joints >= 0) & (joints < count), joints, 0)
    starts, ends, owners = bone_segments(
        positions,
        usable,
        np.where(usable == joints, weights, 0.0),
        context.bind_globals(item.skin),
        context.joint_parents(item.skin),
        context.axis,
    )
    order = np.argsort(owners, kind="stable")  # ties between joints go to the lower joint index
    return starts[order], ends[order], owners[order]


def segment_count(parents: np.ndarray) -> int:
    """How many bone segments ``bone_segments`` makes for a joint parent array ``(J,)``: one per child, one per
    leaf."""
    parents = np.asarray(parents, dtype=np.int64)
    return int((parents >= 0).sum()) + len(parents) - len(np.unique(parents[parents >= 0]))


def _pairs_beyond_ceiling(context: ValidationContext, item: SkinnedPrimitive, code: str) -> Finding | None:
    """A finding saying rule ``code`` skips the primitive when its vertex-segment pairs exceed MAX_BONE_PAIRS."""
    pairs = item.primitive.vertex_count * segment_count(context.joint_parents(item.skin))
    if pairs <= MAX_BONE_PAIRS:
        return None
    return Finding(
        f"{context.primitive_label(item)}: not checked: its {item.primitive.vertex_count:,} vertices and "
        f"{pairs // max(item.primitive.vertex_count, 1):,} bone segments make {pairs:,} distances, more than the "
        f"{MAX_BONE_PAIRS:,} {code} measures",
        severity=Severity.WARNING,
        data={"pairs": pairs, "ceiling": MAX_BONE_PAIRS, "skipped": True},
        **_where(item),
    )


def nearest_bones(context: ValidationContext, item: SkinnedPrimitive) -> NearestBones:
    """The :class:`NearestBones` of a skinned primitive (memoised in the context), in chunks of vertices that hold
    about PAIRS_PER_CHUNK vertex-segment distances: memory bounded whatever the joint count."""
    key = ("nearest_bones", item.skin, item.mesh, item.index, context.axis)
    if key in context.cache:
        return context.cache[key]
    joints, weights = _weights(item)
    count = len(context.asset.skins[item.skin].joints)
    positions = np.asarray(item.primitive.positions, dtype=np.float64)
    n = len(positions)
    distance, joint, to_top = np.full(n, np.inf), np.full(n, -1, dtype=np.int64), np.full(n, np.inf)
    if count:
        starts, ends, owners = _segments(context, item)
        top = _top_joints(joints, weights, count)
        step = max(MIN_CHUNK, PAIRS_PER_CHUNK // max(len(starts), 1))
        table = SegmentTable(starts, ends)
        for lo in range(0, n if len(starts) else 0, step):
            d = table.distances(positions[lo : lo + step])
            nearest = np.argmin(d, axis=1)
            distance[lo : lo + step] = d[np.arange(len(d)), nearest]
            joint[lo : lo + step] = owners[nearest]
            own = owners[None, :] == top[lo : lo + step, None]
            to_top[lo : lo + step] = np.where(own, d, np.inf).min(axis=1)
    context.cache[key] = result = NearestBones(distance, joint, to_top)
    return result


def bone_distances(context: ValidationContext, item: SkinnedPrimitive) -> np.ndarray:
    """Bind-space distance of each vertex to each joint's nearest bone segment (memoised in the context).

    Bone segments (method.md section 3) run from each joint to each child joint; a joint without children gets a
    segment along its limb axis as long as the extent of the vertices it dominates along that axis.

    The whole ``(N, J)`` table (tests build rigs from it); the rules read :func:`nearest_bones`, which keeps only
    what they need.

    Returns:
        ``(N, J)`` float64.
    """
    key = ("bone_distances", item.skin, item.mesh, item.index, context.axis)
    if key in context.cache:
        return context.cache[key]
    joints, weights = _weights(item)
    count = len(context.asset.skins[item.skin].joints)
    positions = np.asarray(item.primitive.positions, dtype=np.float64)
    per_joint = np.full((len(positions), count), np.inf)
    if count:
        starts, ends, owners = _segments(context, item)
        group_starts = np.searchsorted(owners, np.arange(count))
        table = SegmentTable(starts, ends)
        for lo in range(0, len(positions), CHUNK):
            distance = table.distances(positions[lo : lo + CHUNK])
            per_joint[lo : lo + CHUNK] = np.minimum.reduceat(distance, group_starts, axis=1)
    context.cache[key] = per_joint
    return per_joint


def segment_distances(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """``(n, S)`` float64 distance from each point ``(n, 3)`` to each segment ``starts (S, 3)``-``ends (S, 3)``."""
    return SegmentTable(starts, ends).distances(points)


class SegmentTable:
    """Bone segments ready for many distance queries: what depends on the segments alone is computed once.

    With ``r = p - a`` and ``D`` the span, ``|r - t D|² = |r|² - t (2 r·D - t |D|²)``; ``r·D`` and ``|r|²`` come
    from matrix products (``(n, 3) @ (3, S)``), so no ``(n, S, 3)`` temporary is made.  Coordinates are centred on the
    segments, which keeps the expansion accurate.
    """

    def __init__(self, starts: np.ndarray, ends: np.ndarray) -> None:
        self.centre = starts.mean(axis=0) if len(starts) else np.zeros(3)
        self.starts = starts - self.centre
        self.span = ends - starts
        self.length2 = np.einsum("ij,ij->i", self.span, self.span)
        self.inverse_length2 = np.where(self.length2 > 0, 1.0 / np.where(self.length2 > 0, self.length2, 1.0), 0.0)
        self.start_along = np.einsum("ij,ij->i", self.starts, self.span)
        self.start_square = np.einsum("ij,ij->i", self.starts, self.starts)
        self.starts_t, self.span_t = np.ascontiguousarray(self.starts.T), np.ascontiguousarray(self.span.T)

    def distances(self, points: np.ndarray) -> np.ndarray:
        """``(n, S)`` float64 distance from each point ``(n, 3)`` to each segment."""
        points = points - self.centre
        along = points @ self.span_t
        along -= self.start_along
        t = np.clip(along * self.inverse_length2, 0.0, 1.0)
        square = points @ self.starts_t
        square *= -2.0
        square += self.start_square
        square += np.einsum("ij,ij->i", points, points)[:, None]
        along *= 2.0
        along -= t * self.length2
        square -= t * along
        return np.sqrt(np.maximum(square, 0.0, out=square), out=square)


# --- animation -----------------------------------------------------------------------------------------------------


def check_animated_scale(context: ValidationContext) -> Iterator[Finding]:
    """DQ006: no animation scales a joint (or an ancestor of one) non-uniformly."""
    relevant = _joints_and_ancestors(context)
    for a, animation in enumerate(context.asset.animations):
        for c, channel in enumerate(animation.channels):
            if channel.path != "scale" or channel.node not in relevant:
                continue
            keys = np.asarray(channel.key_values, dtype=np.float64).reshape(len(channel.times), -1)
            magnitude = np.maximum(np.abs(keys).max(axis=1), 1e-12)
            uneven = (keys.max(axis=1) - keys.min(axis=1)) / magnitude > UNIFORM_SCALE_TOLERANCE
            if not uneven.any():
                continue
            k = int(np.argmax(uneven))
            value = ", ".join(f"{v:.4g}" for v in keys[k])
            title = f" {animation.name!r}" if animation.name else ""
            yield Finding(
                f"animation {a}{title} scales {relevant[channel.node]} non-uniformly at {int(uneven.sum())} of "
                f"{len(keys)} keys (first at {float(channel.times[k]):.3f} s: ({value}))",
                animation=a,
                channel=c,
                node=channel.node,
                name=context.node_name(channel.node),
                time=float(channel.times[k]),
                data={"keys": int(uneven.sum())},
            )


def _joints_and_ancestors(context: ValidationContext) -> dict[int, str]:
    """Label of every node whose transform moves a joint: the joints and their ancestors."""
    nodes = context.asset.nodes
    joints = {int(n) for skin in context.asset.skins for n in skin.joints}
    labels = {}
    for node in joints:
        labels[node] = f"joint {context.node_name(node)!r} (node {node})"
        ancestor = int(nodes.parents[node])
        while ancestor >= 0 and ancestor not in labels:
            if ancestor not in joints:
                labels[ancestor] = f"node {ancestor} {context.node_name(ancestor)!r} (an ancestor of the skeleton)"
            ancestor = int(nodes.parents[ancestor])
    return labels


# --- skins ---------------------------------------------------------------------------------------------------------


def check_bind_pose(context: ValidationContext) -> Iterator[Finding]:
    """DQ011: inverse bind matrices agree with the rest pose (every joint's rest skin matrix is the same).

    At rest each joint's skinning matrix ``G · IBM`` should be one common matrix (the identity, or one transform
    for the whole skin, such as the scale of a centimetre mesh under a 0.01-scaled root); a joint whose matrix
    differs moves its vertices at rest: its bind pose is not the rest pose.  The move is the largest over the
    vertices the joint weights (over its own bind position when it weights none); it and the model size are both
    measured in world space in the rest pose (:attr:`ValidationContext.world_model_size`), in metres.  Singular
    inverse bind matrices are errors.
    """
    size = context.world_model_size
    for s, skin in enumerate(context.asset.skins):
        inverse_bind = np.asarray(skin.inverse_bind, dtype=np.float64)
        for j in np.flatnonzero(singular_transforms(inverse_bind)):
            node = int(skin.joints[j])
            yield Finding(
                f"{context.joint_label(s, int(j))}: the inverse bind matrix is singular",
                severity=Severity.ERROR,
                skin=s,
                joint=int(j),
                node=node,
                name=context.node_name(node),
            )
        if len(skin.joints) == 0:
            continue
        rest = context.joint_rest_globals(s) @ inverse_bind
        corners = _skin_corners(context, s)
        bound = _bound_joints(context, s)
        reference = _reference_matrix(rest, corners, size, bound)
        heads = np.concatenate([context.bind_globals(s)[:, :3, 3], np.ones((len(rest), 1))], axis=1)
        deviation = np.linalg.norm(np.einsum("jab,jb->ja", (rest - reference)[:, :3], heads), axis=1)
        deviation[bound] = _vertex_deviation(context, s, rest - reference)[bound]
        yield from _bind_pose_findings(context, s, deviation, bound, size)


def _bind_pose_findings(context: ValidationContext, s: int, deviation: np.ndarray, bound: np.ndarray, size: float):
    """DQ011 findings of skin ``s`` from each joint's world move at rest ``deviation (J,)`` (model units)."""
    skin, metres = context.asset.skins[s], context.metres_per_unit
    for j in np.flatnonzero(deviation / size > BIND_POSE_TOLERANCE):
        node, share = int(skin.joints[j]), float(deviation[j] / size)
        moved = "its vertices" if bound[j] else "itself (it weights no vertex)"
        yield Finding(
            f"{context.joint_label(s, int(j))}: the inverse bind matrix does not match the rest pose (at rest the "
            f"joint moves {moved} by up to {deviation[j] * metres:.3g} m, {share:.1%} of the model size, "
            f"{size * metres:.3g} m; world space, rest pose)",
            skin=s,
            joint=int(j),
            node=node,
            name=context.node_name(node),
            data={
                "deviation_share": share,
                "deviation_m": float(deviation[j] * metres),
                "model_size_m": float(size * metres),
                "space": "world, rest pose",
            },
        )


def _bound_joints(context: ValidationContext, skin: int) -> np.ndarray:
    """``(J,)`` bool: the joints of the skin that carry weight on a vertex of one of its primitives."""
    count = len(context.asset.skins[skin].joints)
    bound = np.zeros(count, dtype=bool)
    for item in context.skinned_primitives:
        if item.skin == skin:
            joints, weights = _weights(item)
            bound[joints[(weights > 0) & (joints >= 0) & (joints < count)]] = True
    return bound


def _vertex_deviation(context: ValidationContext, skin: int, difference: np.ndarray) -> np.ndarray:
    """``(J,)`` float64 per joint the largest ``|difference_j · v|`` over the bind positions v it weights.

    Args:
        difference: ``(J, 4, 4)`` each joint's rest skin matrix minus the reference.
    """
    count = len(difference)
    out = np.zeros(count)
    for item in context.skinned_primitives:
        if item.skin != skin:
            continue
        joints, weights = _weights(item)
        positions = np.asarray(item.primitive.positions, dtype=np.float64)
        for k in range(joints.shape[1]):
            used = (weights[:, k] > 0) & (joints[:, k] >= 0) & (joints[:, k] < count)
            rows = difference[joints[used, k], :3]
            moved = np.einsum("nab,nb->na", rows[:, :, :3], positions[used]) + rows[:, :, 3]
            np.maximum.at(out, joints[used, k], np.linalg.norm(moved, axis=1))
    return out


def _skin_corners(context: ValidationContext, skin: int) -> np.ndarray:
    """``(8, 4)`` float64 homogeneous corners of the bind-space box of the skin's vertices (or its joints)."""
    points = [np.asarray(p.primitive.positions, dtype=np.float64) for p in context.skinned_primitives if p.skin == skin]
    stacked = np.concatenate(points) if points else context.bind_globals(skin)[:, :3, 3]
    low, high = stacked.min(axis=0), stacked.max(axis=0)
    pick = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=bool)
    corners = np.where(pick, high, low)
    return np.concatenate([corners, np.ones((8, 1))], axis=1)


def _bind_deviation(matrices: np.ndarray, reference: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """``(...)`` float64 largest distance between ``matrices (..., 4, 4)`` and ``reference`` on ``corners (8, 4)``."""
    moved = (matrices - reference) @ corners.T
    return np.linalg.norm(moved[..., :3, :], axis=-2).max(axis=-1)


def _reference_matrix(rest: np.ndarray, corners: np.ndarray, size: float, bound: np.ndarray) -> np.ndarray:
    """The rest skinning matrix most of the joints that weight vertices share (all joints when none does): the
    identity when at least half do, else the one that the most agree with among REFERENCE_CANDIDATES of them,
    evenly spread (so the choice costs linear time, however many joints)."""
    voters = rest[bound] if bound.any() else rest
    identity = np.eye(4)
    close = _bind_deviation(voters, identity, corners) / size <= BIND_POSE_TOLERANCE
    if 2 * close.sum() >= len(voters):
        return identity
    candidates = voters[np.unique(np.linspace(0, len(voters) - 1, REFERENCE_CANDIDATES).astype(np.int64))]
    agree = [int((_bind_deviation(voters, c, corners) / size <= BIND_POSE_TOLERANCE).sum()) for c in candidates]
    return candidates[int(np.argmax(agree))]


def check_common_root(context: ValidationContext) -> Iterator[Finding]:
    """DQ012: a skin's joints share one root, and the skin's ``skeleton`` node is an ancestor of all of them."""
    nodes = context.asset.nodes
    parents = np.asarray(nodes.parents, dtype=np.int64)
    _ = context.node_depth  # raises InputError on a cycle
    top = nearest_ancestor_in(parents, parents < 0)  # the root each node hangs under (itself for a root)
    top = np.where(parents < 0, np.arange(len(parents)), top)
    for s, skin in enumerate(context.asset.skins):
        joints = np.asarray(skin.joints, dtype=np.int64)
        if not len(joints):
            continue
        roots, counts = np.unique(top[joints], return_counts=True)
        main = int(roots[np.argmax(counts)])
        for j in np.flatnonzero(top[joints] != main):
            yield Finding(
                f"skin {s}: its joints have no common root: {context.joint_label(s, int(j))} hangs under root "
                f"{context.node_name(int(top[joints[j]]))!r}, the others under {context.node_name(main)!r}",
                skin=s,
                joint=int(j),
                node=int(joints[j]),
                name=context.node_name(int(joints[j])),
            )
        if skin.skeleton is not None:
            yield from _skeleton_root_findings(context, s, joints, parents)


def _skeleton_root_findings(context: ValidationContext, s: int, joints: np.ndarray, parents: np.ndarray):
    """Findings for the joints (J,) of skin ``s`` that are neither its ``skeleton`` node nor below it."""
    skeleton = int(context.asset.skins[s].skeleton)
    if not 0 <= skeleton < len(parents):
        yield Finding(f"skin {s}: its skeleton root, node {skeleton}, does not exist", skin=s)
        return
    is_skeleton = np.arange(len(parents)) == skeleton
    under = (joints == skeleton) | (nearest_ancestor_in(parents, is_skeleton)[joints] == skeleton)
    for j in np.flatnonzero(~under):
        yield Finding(
            f"skin {s}: its skeleton root {context.node_name(skeleton)!r} (node {skeleton}) is not an ancestor of "
            f"{context.joint_label(s, int(j))}",
            skin=s,
            joint=int(j),
            node=int(joints[j]),
            name=context.node_name(int(joints[j])),
        )


def check_duplicate_joints(context: ValidationContext) -> Iterator[Finding]:
    """DQ013: no node is listed twice in one skin."""
    for s, skin in enumerate(context.asset.skins):
        joints = np.asarray(skin.joints, dtype=np.int64)
        unique, first, counts = np.unique(joints, return_index=True, return_counts=True)
        for node, j, n in zip(unique[counts > 1], first[counts > 1], counts[counts > 1]):
            yield Finding(
                f"skin {s}: node {int(node)} {context.node_name(int(node))!r} is listed {int(n)} times as a joint",
                skin=s,
                joint=int(j),
                node=int(node),
                name=context.node_name(int(node)),
            )


BUILTIN_RULES: tuple[Rule, ...] = (
    Rule(
        "DQ001",
        "joint-depth-order",
        Severity.ERROR,
        "joints are not in depth order (a joint farther from the root must have the larger index)",
        REORDER_FIX,
        check_depth_order,
        "The paper's compensation picks its sign from the joint indices: the joint farther from the root must have "
        "the larger index. dqtool's own dqs-bc derives that order from the hierarchy, but runtimes that implement "
        "the paper on the GPU read the indices as stored. Checked as depth order within each skin (ties in any "
        "order). Not checked with --order parents-first.",
    ),
    Rule(
        "DQ002",
        "parent-before-child",
        Severity.ERROR,
        "a joint comes before its parent joint",
        "dqtool reorder ASSET -o OUT (--order parents-first is enough for this rule)",
        check_parents_first,
        "Parents before children is the weaker order the compensation strictly needs for parent/child pairs.",
    ),
    Rule(
        "DQ003",
        "limb-axis",
        Severity.ERROR,
        "a joint's limb axis does not run toward its child",
        "dqtool align ASSET -o OUT --axis AXIS",
        check_limb_axis,
        "The compensation needs one signed local axis that runs from every joint toward its child. A joint with "
        "several children passes when the axis is within the tolerance of their mean direction or of one child; "
        "joints without children (leaves) have no limb and are not checked.",
    ),
    Rule(
        "DQ004",
        "weight-sum",
        Severity.WARNING,
        "a vertex's weights do not sum to 1",
        "renormalise the weights in the DCC tool (Blender: Weights > Normalize All) and re-export; dqtool does not "
        "change weights",
        check_weight_sum,
    ),
    Rule(
        "DQ005",
        "nearest-bone",
        Severity.WARNING,
        f"the top-weighted joint is not the nearest bone for over {NEAREST_BONE_MAX_SHARE:.0%} of blended vertices",
        "repaint the weights so that each vertex's strongest joint is the bone it sits on (or accept a weaker "
        "compensation there); dqtool does not change weights",
        check_nearest_bone,
        "The compensation measures the joint radius to the nearest bone and assumes it belongs to the "
        "top-weighted joint. Only vertices with two or more influences count: the others are not compensated.",
    ),
    Rule(
        "DQ006",
        "animated-scale",
        Severity.WARNING,
        "an animation scales a joint non-uniformly",
        "remove the scale keys or bake them into the mesh in the DCC tool; DQS and its compensation are rigid",
        check_animated_scale,
    ),
    Rule(
        "DQ007",
        "negative-weight",
        Severity.ERROR,
        "a weight is negative",
        "clean the weights in the DCC tool (Blender: Weights > Clean) and re-export",
        check_negative_weights,
    ),
    Rule(
        "DQ008",
        "joint-index-range",
        Severity.ERROR,
        "a JOINTS_n index is outside the skin's joints",
        "re-export the skin so that every JOINTS_n index is a joint of the skin",
        check_joint_range,
    ),
    Rule(
        "DQ009",
        "influence-count",
        Severity.INFO,
        f"vertices have more influences than the compensation reads (the top {COMPENSATED_INFLUENCES})",
        f"limit influences to {COMPENSATED_INFLUENCES} in the DCC tool (Blender: Weights > Limit Total) where the "
        "compensation matters",
        check_influence_count,
    ),
    Rule(
        "DQ010",
        "weight-smoothness",
        Severity.WARNING,
        "weights jump across mesh edges",
        "smooth the weights across the seam in the DCC tool (Blender: Weights > Smooth)",
        check_weight_smoothness,
        "The paper assumes weights vary smoothly over the surface. An edge is a seam when it hands more than half "
        "the weight to other joints, more than twice as steeply as the paper's weight profile at that distance "
        "from the bone.",
    ),
    Rule(
        "DQ011",
        "bind-pose",
        Severity.WARNING,
        "an inverse bind matrix does not match the rest pose",
        "apply the bind pose as rest pose in the DCC tool and re-export (skinning itself uses the inverse bind "
        "matrices either way)",
        check_bind_pose,
    ),
    Rule(
        "DQ012",
        "common-root",
        Severity.ERROR,
        "a skin's joints have no common root, or its skeleton root is not one",
        "parent every joint under one root (and name it as the skin's skeleton) in the DCC tool and re-export",
        check_common_root,
    ),
    Rule(
        "DQ013",
        "duplicate-joint",
        Severity.ERROR,
        "a node is listed twice as a joint of one skin",
        "re-export the skin with each joint once",
        check_duplicate_joints,
    ),
    Rule(
        "DQ014",
        "rigid-binding",
        Severity.INFO,
        "nearly every vertex follows a single joint",
        "nothing to repair for skinning; blend the weights over the joints in the DCC tool if the mesh should "
        "bend smoothly",
        check_rigid_binding,
    ),
)
