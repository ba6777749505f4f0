"""Weights against the bones (DQ005 nearest bone, DQ010 weight seams) and the vertex-to-bone distances they share.

Both measure every vertex against every bone segment of its skin (method.md section 3), in chunks that bound the
memory, and skip a primitive whose vertex-segment pairs exceed MAX_BONE_PAIRS (one warning finding instead)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ...skinning.lbs import top_joint
from ...skinning.radii import bone_segments
from .core import Finding, Rule, Severity, SkinnedPrimitive, ValidationContext

# DQ005 warns when more than this share of the blended vertices have a top joint that is not their nearest bone.
NEAREST_BONE_MAX_SHARE = 0.05
# DQ005: a top joint still counts as nearest when its bone is at most this much farther (relative) than the nearest.
NEAREST_BONE_SLACK = 0.10
# DQ010: an edge is a seam when more than this share of the weight changes joint between its two ends ...
SHARP_EDGE_CHANGE = 0.5
# ... and it changes this many times as steeply as the paper's weight profile Φ(x / (σ r)), σ = 0.63, whose
# steepest gradient is PAPER_GRADIENT / r.
SEAM_STEEPNESS = 2.0
PAPER_GRADIENT = 1.0 / (0.63 * np.sqrt(2.0 * np.pi))
# Vertices processed at once by the distance computations (bounds the (n, segments, 3) temporaries).
CHUNK = 4096
# DQ005 and DQ010: vertex-segment distances held in memory at once ...
PAIRS_PER_CHUNK = 1 << 18
MIN_CHUNK = 16  # vertices: fewer make the per-chunk overhead dominate on skins of many joints
# ... and at most this many per primitive: beyond it (a mesh of 100,000 vertices on a skin of 5,000 joints) the rule
# reports that it did not check the primitive instead of running for minutes.
MAX_BONE_PAIRS = 500_000_000


def check_nearest_bone(context: ValidationContext) -> Iterator[Finding]:
    """DQ005: a blended vertex's top-weighted joint owns its nearest bone (warns above a share of vertices).

    Only vertices with at least two influences count: the compensation leaves the others alone, so their radius
    does not matter.  A vertex breaks the assumption when the nearest segment of its top joint is more than
    ``NEAREST_BONE_SLACK`` farther than the nearest segment of all.
    """
    for item in context.skinned_primitives:
        joints, weights = item.weights()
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
            **item.location(),
        )


DQ005_DETAILS = """\
Bone segments run in bind space (the inverses of the inverse bind matrices) from each joint to each child joint; a
leaf gets a segment along its limb axis, as long as the extent of the vertices it dominates (method.md section 3).
A vertex breaks the assumption when the nearest segment of its top-weighted joint is more than 10% farther than the
nearest segment of all.  Vertices with a single influence are not counted: the compensation leaves them alone.

DQ005 and DQ010 measure every vertex against every bone segment of its skin.  Past 500,000,000 vertex-segment
pairs in one primitive (a 100,000-vertex mesh on a skin of 5,000 joints) they do not measure it and say so in one
warning finding per primitive (`data.skipped`), instead of running for minutes; below that, the work is linear in
the pairs and its memory bounded (a quarter of a million distances at a time).
"""

NEAREST_BONE = Rule(
    "DQ005",
    "nearest-bone",
    Severity.WARNING,
    f"the top-weighted joint is not the nearest bone for over {NEAREST_BONE_MAX_SHARE:.0%} of blended vertices",
    "repaint the weights so that each vertex's strongest joint is the bone it sits on (or accept a weaker "
    "compensation there); dqtool does not change weights",
    check_nearest_bone,
    "The compensation measures the joint radius to the nearest bone and assumes it belongs to the "
    "top-weighted joint. Only vertices with two or more influences count: the others are not compensated.",
    example=(
        "an arm whose elbow vertices are painted to the upper arm: `mesh 0 primitive 0: for 212 of 1400 "
        "blended vertices (15%) the top-weighted joint is not the nearest bone (most often top 'UpperArm', "
        "nearest 'ForeArm'; ...)`."
    ),
    details=DQ005_DETAILS,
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
        joints, weights = item.weights()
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
            **item.location(),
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


DQ010_DETAILS = """\
The share of weight an edge hands to other joints is half the L1 distance between the weight vectors of its two
ends (compared by joint, whatever slot a joint sits in).  An edge is a seam when that share is above 50% **and**
the change is more than twice as steep as the paper's weight profile `Φ(x / (0.63 r))` (steepest gradient
`0.633 / r`), with `r` the larger distance of the edge's ends to their nearest bone.  So a coarse mesh whose
weights change a lot per edge but slowly per unit of length (RiggedSimple: three rings over nine units) is smooth,
and a dense mesh with a hard step is not.
"""

WEIGHT_SMOOTHNESS = Rule(
    "DQ010",
    "weight-smoothness",
    Severity.WARNING,
    "weights jump across mesh edges",
    "smooth the weights across the seam in the DCC tool (Blender: Weights > Smooth)",
    check_weight_smoothness,
    "The paper assumes weights vary smoothly over the surface. An edge is a seam when it hands more than half "
    "the weight to other joints, more than twice as steeply as the paper's weight profile at that distance "
    "from the bone.",
    example=(
        "a sleeve whose vertices switch from the upper arm to the forearm in one edge: `mesh 0 primitive 0: "
        "40 of 9000 edges (0.4%) hand more than 50% of the weight to other joints, over 2x steeper than the "
        "paper's weight profile ...`."
    ),
    details=DQ010_DETAILS,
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
    joints, weights = item.weights()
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
        **item.location(),
    )


def nearest_bones(context: ValidationContext, item: SkinnedPrimitive) -> NearestBones:
    """The :class:`NearestBones` of a skinned primitive (memoised in the context), in chunks of vertices that hold
    about PAIRS_PER_CHUNK vertex-segment distances: memory bounded whatever the joint count."""
    key = ("nearest_bones", item.skin, item.mesh, item.index, context.axis)
    if key in context.cache:
        return context.cache[key]
    joints, weights = item.weights()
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
    joints, weights = item.weights()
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


RULES = (NEAREST_BONE, WEIGHT_SMOOTHNESS)
