"""The built-in rules of ``dqtool validate``: what the compensated skinning needs from a rig (method.md section 4).

Each ``check_*`` function is one rule's check: it reads a :class:`~dqtool.rig.rules.ValidationContext` and yields
findings; :data:`BUILTIN_RULES` ties each to its code, severity, summary and fix.  The thresholds are module
constants, named where they are used.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np

from ..model import levels
from ..skinning.lbs import top_joint
from ..skinning.radii import bone_segments
from .rules import (
    Finding, Limbs, Rule, Severity, SkinnedPrimitive, ValidationContext, singular_matrices,
)

# DQ004: a vertex's weights may miss 1 by this much (float and 8/16-bit normalised storage stay well inside it).
WEIGHT_SUM_TOLERANCE = 1e-3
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
# DQ011: an inverse bind matrix matches the rest pose when it moves no bound vertex by more than this share of the
# model size.
BIND_POSE_TOLERANCE = 1e-3
# DQ014: a mesh counts as rigidly bound when at least this share of its vertices has a single influence.
RIGID_SHARE = 0.9
# Vertices processed at once by the distance computations (bounds the (n, segments, 3) temporaries).
CHUNK = 4096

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
            skin=s, joint=j, node=int(skin.joints[j]), name=context.node_name(int(skin.joints[j])),
            data={"count": int(late.size), "joints": len(depth), "parents_first": parents_first},
        )  # fmt: skip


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
            skin=s, joint=j, node=node, name=context.node_name(node),
            data={"count": int(early.size), "joints": [int(k) for k in early], "parent_joint": int(parents[j])},
        )  # fmt: skip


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
                skin=s, joint=int(j), node=node, name=context.node_name(node),
                data={"angle_deg": round(float(angles[j]), 3), "children": int(limbs.child_count[j])},
            )  # fmt: skip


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
        off = (np.abs(total - 1.0) > WEIGHT_SUM_TOLERANCE) & ~empty
        label = context.primitive_label(item)
        if empty.any():
            first = int(np.argmax(empty))
            yield Finding(
                f"{label}: {int(empty.sum())} of {len(total)} vertices have no weight (first: vertex {first}); "
                f"linear skinning collapses them to the origin (DQS leaves them at rest)",
                severity=Severity.ERROR, vertex=first, data={"count": int(empty.sum())}, **_where(item),
            )  # fmt: skip
        if off.any():
            worst = int(np.argmax(np.where(off, np.abs(total - 1.0), -1.0)))
            yield Finding(
                f"{label}: {int(off.sum())} of {len(total)} vertices have weights not summing to 1 "
                f"(worst: vertex {worst}, sum {total[worst]:.4f})",
                vertex=worst, data={"count": int(off.sum()), "worst_sum": float(total[worst])},
                **_where(item),
            )  # fmt: skip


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
                vertex=first, data={"count": int(negative.sum()), "min_weight": float(weights.min())},
                **_where(item),
            )  # fmt: skip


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
            message = (f"{int(rows.sum())} vertices put weight on joints outside skin {item.skin}'s {count} joints "
                       f"(first: vertex {first}, joint index {joints[first, slot]}, weight {weights[first, slot]:.4g})")
            severity = Severity.ERROR
        else:
            message = (f"{int(rows.sum())} vertices carry joint indices outside skin {item.skin}'s {count} joints "
                       f"with zero weight (first: vertex {first}, index {joints[first, slot]})")
            severity = Severity.WARNING
        yield Finding(
            f"{context.primitive_label(item)}: {message}", severity=severity, vertex=first,
            data={"count": int(rows.sum()), "joints": count}, **_where(item),
        )  # fmt: skip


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
            data={"count": int(many.sum()), "share": float(many.mean()), "max_influences": int(used.max()),
                  "max_ignored_weight": float(ignored[first])},
            **_where(item),
        )  # fmt: skip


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
        radius = bone_distances(context, item).min(axis=1, initial=np.inf)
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
            data={"count": int(seam.sum()), "edges": len(edges), "share": float(seam.mean()),
                  "worst_edge": [a, b], "worst_change": float(change[worst])},
            **_where(item),
        )  # fmt: skip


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
        distance = bone_distances(context, item)
        nearest = np.argmin(distance, axis=1)
        rows = np.arange(len(top))
        to_top = distance[rows, np.maximum(top, 0)]
        breaks = blended & (to_top > distance[rows, nearest] * (1 + NEAREST_BONE_SLACK) + 1e-6 * context.model_size)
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
            vertex=first, data={"count": int(breaks.sum()), "blended": int(blended.sum()), "share": float(share)},
            **_where(item),
        )  # fmt: skip


def check_rigid_binding(context: ValidationContext) -> Iterator[Finding]:
    """DQ014: a mesh whose vertices nearly all follow one joint, where the compensation has nothing to do."""
    for item in context.weighted_primitives:
        _, weights = _weights(item)
        single = (weights > 0).sum(axis=1) <= 1
        if single.mean() >= RIGID_SHARE:
            yield Finding(
                f"{context.primitive_label(item)}: {single.mean():.0%} of its {len(single)} vertices follow a single "
                f"joint; DQS and its compensation equal linear skinning there",
                data={"share": float(single.mean())}, **_where(item),
            )  # fmt: skip


def _top_joints(joints: np.ndarray, weights: np.ndarray, count: int) -> np.ndarray:
    """``(N,)`` int64 the top-weighted joint of each vertex (ties as dqs-bc breaks them), -1 where it has no
    weight or names no joint."""
    top = top_joint(joints, weights)
    valid = (weights.max(axis=1, initial=0.0) > 0) & (top >= 0) & (top < count)
    return np.where(valid, top, -1)


def bone_distances(context: ValidationContext, item: SkinnedPrimitive) -> np.ndarray:
    """Bind-space distance of each vertex to each joint's nearest bone segment (memoised in the context).

    Bone segments (method.md section 3) run from each joint to each child joint; a joint without children gets a
    segment along its limb axis as long as the extent of the vertices it dominates along that axis.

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
        usable = np.where((joints >= 0) & (joints < count), joints, 0)
        starts, ends, owners = bone_segments(positions, usable, np.where(usable == joints, weights, 0.0),
                                             context.bind_globals(item.skin), context.joint_parents(item.skin),
                                             context.axis)
        order = np.argsort(owners, kind="stable")
        starts, ends, owners = starts[order], ends[order], owners[order]
        group_starts = np.searchsorted(owners, np.arange(count))
        for lo in range(0, len(positions), CHUNK):
            distance = segment_distances(positions[lo : lo + CHUNK], starts, ends)
            per_joint[lo : lo + CHUNK] = np.minimum.reduceat(distance, group_starts, axis=1)
    context.cache[key] = per_joint
    return per_joint


def segment_distances(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """``(n, S)`` float64 distance from each point ``(n, 3)`` to each segment ``starts (S, 3)``-``ends (S, 3)``."""
    span = ends - starts
    length2 = np.einsum("ij,ij->i", span, span)
    relative = points[:, None, :] - starts[None, :, :]
    t = np.einsum("nsj,sj->ns", relative, span) / np.where(length2 > 0, length2, 1.0)
    t = np.clip(np.where(length2 > 0, t, 0.0), 0.0, 1.0)
    return np.linalg.norm(relative - t[..., None] * span[None], axis=-1)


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
                animation=a, channel=c, node=channel.node, name=context.node_name(channel.node),
                time=float(channel.times[k]), data={"keys": int(uneven.sum())},
            )  # fmt: skip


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
    for the whole skin); a joint whose matrix differs moves its vertices at rest: its bind pose is not the rest
    pose.  Singular inverse bind matrices are errors.
    """
    for s, skin in enumerate(context.asset.skins):
        inverse_bind = np.asarray(skin.inverse_bind, dtype=np.float64)
        for j in np.flatnonzero(singular_matrices(inverse_bind)):
            node = int(skin.joints[j])
            yield Finding(
                f"{context.joint_label(s, int(j))}: the inverse bind matrix is singular",
                severity=Severity.ERROR, skin=s, joint=int(j), node=node, name=context.node_name(node),
            )  # fmt: skip
        if len(skin.joints) == 0:
            continue
        rest = context.joint_rest_globals(s) @ inverse_bind
        corners = _skin_corners(context, s)
        deviation = _bind_deviation(rest, _reference_matrix(rest, corners, context.model_size), corners)
        deviation /= context.model_size
        for j in np.flatnonzero(deviation > BIND_POSE_TOLERANCE):
            node = int(skin.joints[j])
            yield Finding(
                f"{context.joint_label(s, int(j))}: the inverse bind matrix does not match the rest pose (at rest "
                f"the joint moves its vertices by up to {deviation[j]:.1%} of the model size)",
                skin=s, joint=int(j), node=node, name=context.node_name(node),
                data={"deviation_share": float(deviation[j])},
            )  # fmt: skip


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


def _reference_matrix(rest: np.ndarray, corners: np.ndarray, size: float) -> np.ndarray:
    """The rest skinning matrix most joints share: the identity when at least half do, else the most agreed one."""
    identity = np.eye(4)
    close = _bind_deviation(rest, identity, corners) / size <= BIND_POSE_TOLERANCE
    if 2 * close.sum() >= len(rest):
        return identity
    pairwise = _bind_deviation(rest[:, None], rest[None, :], corners) / size <= BIND_POSE_TOLERANCE
    return rest[int(np.argmax(pairwise.sum(axis=1)))]


def check_common_root(context: ValidationContext) -> Iterator[Finding]:
    """DQ012: a skin's joints share one root, and the skin's ``skeleton`` node is an ancestor of all of them."""
    nodes = context.asset.nodes
    parents = np.asarray(nodes.parents, dtype=np.int64)
    context.node_depth  # raises InputError on a cycle
    top = np.arange(len(parents))  # the root each node hangs under
    for level in levels(parents)[1:]:
        top[level] = top[parents[level]]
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
                skin=s, joint=int(j), node=int(joints[j]), name=context.node_name(int(joints[j])),
            )  # fmt: skip
        if skin.skeleton is not None:
            yield from _skeleton_root_findings(context, s, joints, parents)


def _skeleton_root_findings(context: ValidationContext, s: int, joints: np.ndarray, parents: np.ndarray):
    """Findings for the joints (J,) of skin ``s`` that are neither its ``skeleton`` node nor below it."""
    skeleton = int(context.asset.skins[s].skeleton)
    if not 0 <= skeleton < len(parents):
        yield Finding(f"skin {s}: its skeleton root, node {skeleton}, does not exist", skin=s)
        return
    under = joints == skeleton
    ancestor = joints.copy()
    for _ in range(int(context.node_depth.max(initial=0))):
        ancestor = np.where(ancestor >= 0, parents[np.maximum(ancestor, 0)], -1)
        under |= ancestor == skeleton
    for j in np.flatnonzero(~under):
        yield Finding(
            f"skin {s}: its skeleton root {context.node_name(skeleton)!r} (node {skeleton}) is not an ancestor of "
            f"{context.joint_label(s, int(j))}",
            skin=s, joint=int(j), node=int(joints[j]), name=context.node_name(int(joints[j])),
        )  # fmt: skip


def check_duplicate_joints(context: ValidationContext) -> Iterator[Finding]:
    """DQ013: no node is listed twice in one skin."""
    for s, skin in enumerate(context.asset.skins):
        joints = np.asarray(skin.joints, dtype=np.int64)
        unique, first, counts = np.unique(joints, return_index=True, return_counts=True)
        for node, j, n in zip(unique[counts > 1], first[counts > 1], counts[counts > 1]):
            yield Finding(
                f"skin {s}: node {int(node)} {context.node_name(int(node))!r} is listed {int(n)} times as a joint",
                skin=s, joint=int(j), node=int(node), name=context.node_name(int(node)),
            )  # fmt: skip


BUILTIN_RULES: tuple[Rule, ...] = (
    Rule("DQ001", "joint-depth-order", Severity.ERROR,
         "joints are not in depth order (a joint farther from the root must have the larger index)",
         REORDER_FIX, check_depth_order,
         "The paper's compensation picks its sign from the joint indices: the joint farther from the root must have "
         "the larger index. dqtool's own dqs-bc derives that order from the hierarchy, but runtimes that implement "
         "the paper on the GPU read the indices as stored. Checked as depth order within each skin (ties in any "
         "order). Not checked with --order parents-first."),
    Rule("DQ002", "parent-before-child", Severity.ERROR, "a joint comes before its parent joint",
         "dqtool reorder ASSET -o OUT (--order parents-first is enough for this rule)", check_parents_first,
         "Parents before children is the weaker order the compensation strictly needs for parent/child pairs."),
    Rule("DQ003", "limb-axis", Severity.ERROR, "a joint's limb axis does not run toward its child",
         "dqtool align ASSET -o OUT --axis AXIS", check_limb_axis,
         "The compensation needs one signed local axis that runs from every joint toward its child. A joint with "
         "several children passes when the axis is within the tolerance of their mean direction or of one child; "
         "joints without children (leaves) have no limb and are not checked."),
    Rule("DQ004", "weight-sum", Severity.WARNING, "a vertex's weights do not sum to 1",
         "renormalise the weights in the DCC tool (Blender: Weights > Normalize All) and re-export; dqtool does not "
         "change weights", check_weight_sum),
    Rule("DQ005", "nearest-bone", Severity.WARNING,
         f"the top-weighted joint is not the nearest bone for over {NEAREST_BONE_MAX_SHARE:.0%} of blended vertices",
         "repaint the weights so that each vertex's strongest joint is the bone it sits on (or accept a weaker "
         "compensation there); dqtool does not change weights", check_nearest_bone,
         "The compensation measures the joint radius to the nearest bone and assumes it belongs to the "
         "top-weighted joint. Only vertices with two or more influences count: the others are not compensated."),
    Rule("DQ006", "animated-scale", Severity.WARNING, "an animation scales a joint non-uniformly",
         "remove the scale keys or bake them into the mesh in the DCC tool; DQS and its compensation are rigid",
         check_animated_scale),
    Rule("DQ007", "negative-weight", Severity.ERROR, "a weight is negative",
         "clean the weights in the DCC tool (Blender: Weights > Clean) and re-export", check_negative_weights),
    Rule("DQ008", "joint-index-range", Severity.ERROR, "a JOINTS_n index is outside the skin's joints",
         "re-export the skin so that every JOINTS_n index is a joint of the skin", check_joint_range),
    Rule("DQ009", "influence-count", Severity.INFO,
         f"vertices have more influences than the compensation reads (the top {COMPENSATED_INFLUENCES})",
         f"limit influences to {COMPENSATED_INFLUENCES} in the DCC tool (Blender: Weights > Limit Total) where the "
         "compensation matters", check_influence_count),
    Rule("DQ010", "weight-smoothness", Severity.WARNING, "weights jump across mesh edges",
         "smooth the weights across the seam in the DCC tool (Blender: Weights > Smooth)", check_weight_smoothness,
         "The paper assumes weights vary smoothly over the surface. An edge is a seam when it hands more than half "
         "the weight to other joints, more than twice as steeply as the paper's weight profile at that distance "
         "from the bone."),
    Rule("DQ011", "bind-pose", Severity.WARNING, "an inverse bind matrix does not match the rest pose",
         "apply the bind pose as rest pose in the DCC tool and re-export (skinning itself uses the inverse bind "
         "matrices either way)", check_bind_pose),
    Rule("DQ012", "common-root", Severity.ERROR, "a skin's joints have no common root, or its skeleton root is not one",
         "parent every joint under one root (and name it as the skin's skeleton) in the DCC tool and re-export",
         check_common_root),
    Rule("DQ013", "duplicate-joint", Severity.ERROR, "a node is listed twice as a joint of one skin",
         "re-export the skin with each joint once", check_duplicate_joints),
    Rule("DQ014", "rigid-binding", Severity.INFO, "nearly every vertex follows a single joint",
         "nothing to repair for skinning; blend the weights over the joints in the DCC tool if the mesh should "
         "bend smoothly", check_rigid_binding),
)  # fmt: skip
