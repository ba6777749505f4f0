"""Figures of a posed closed mesh against its rest pose (method.md section 5), for any skeleton.

All functions are plain numpy on world-space arrays so they can be checked on analytic inputs:

- radial error ``(d - r) / r``: ``d`` the distance from a posed vertex to the nearest segment of the posed skeleton,
  ``r`` its rest distance to the nearest segment of the rest skeleton (its joint radius) or, in the benchmarks'
  cylinder scenes, the cylinder radius;
- signed volume of a closed, outward-oriented triangle mesh (a volume ratio only when the mesh is closed);
- seam: the largest difference of edge strain (posed length / rest length - 1) between two edges sharing a vertex;
- self-intersection: the share of a closed mesh's surface area that lies inside the mesh
  (:mod:`dqtool.compare.crossing`).

A skeleton's segments run from each joint to each of its children (:func:`bone_segments`); ``dqtool compare`` adds
a point for every joint without children (``leaves=True``) so that a skin with a single joint still has one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .crossing import crossing_share

REGION = 2.0
"""The figures cover the vertices within this many joint radii of the joint (rest pose)."""
ON_BONE = 0.1
"""Vertices closer to the rest skeleton than this share of the joint radius have no radius to compare against."""


@dataclass(frozen=True)
class SceneFigures:
    """One posed mesh's figures.  Lengths are in radii (the cylinder radius, or each vertex's joint radius).

    Attributes:
        bulge_max: max of ``(d - r) / r`` over the region (outward bulge).
        bulge_mean: mean of ``max((d - r) / r, 0)`` over the region (outward part only).
        collapse: min of ``(d - r) / r`` over the region (negative: the surface sinks toward the skeleton).
        mean_error: mean of ``|d - r| / r`` over the region.
        volume_ratio: posed / rest signed volume of the whole mesh; None when the mesh is not closed.
        seam: largest edge-strain difference at a region vertex (unitless).
        vertices: how many vertices the region holds.
        collapse_mean: mean of ``min((d - r) / r, 0)`` over the region (inward part only, <= 0).
        self_intersection: share of the whole posed surface's area lying inside the posed mesh
            (:func:`dqtool.compare.crossing.crossing_share`); None when the mesh is not closed.
    """

    bulge_max: float
    bulge_mean: float
    collapse: float
    mean_error: float
    volume_ratio: float | None
    seam: float
    vertices: int
    collapse_mean: float = 0.0
    self_intersection: float | None = None

    def as_dict(self) -> dict[str, float | int | None]:
        return asdict(self)


def bone_segments(joint_positions: np.ndarray, joint_parents: np.ndarray, leaves: bool = False) -> np.ndarray:
    """Segments from each joint to each of its children, then (with ``leaves``) a point at each childless joint.

    Args:
        joint_positions: ``(J, 3)`` float world positions.
        joint_parents: ``(J,)`` int parent joint index or -1.
        leaves: add a zero-length segment at every joint without children.

    Returns:
        ``(S, 2, 3)`` float64 (parent end, child end); S = number of joints with a parent (+ leaf count).
    """
    joint_positions = np.asarray(joint_positions, dtype=np.float64)
    parents = np.asarray(joint_parents, dtype=np.int64)
    children = np.flatnonzero(parents >= 0)
    ends = [np.stack([joint_positions[parents[children]], joint_positions[children]], axis=1)]
    if leaves:
        childless = np.setdiff1d(np.arange(len(parents)), parents[children])
        ends.append(np.repeat(joint_positions[childless, None], 2, axis=1))
    return np.concatenate(ends)


def distance_to_segments(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest segment (one vectorised pass per segment).

    Args:
        points: ``(N, 3)`` float.
        segments: ``(S, 2, 3)`` float, S >= 1 (a zero-length segment counts as a point).

    Returns:
        ``(N,)`` float64.
    """
    points = np.asarray(points, dtype=np.float64)
    nearest = np.full(len(points), np.inf)
    for start, end in np.asarray(segments, dtype=np.float64):
        direction = end - start
        length2 = float(direction @ direction)
        along = (points - start) @ direction / length2 if length2 > 0 else np.zeros(len(points))
        closest = start + np.clip(along, 0.0, 1.0)[:, None] * direction
        nearest = np.minimum(nearest, np.linalg.norm(points - closest, axis=1))
    return nearest


def signed_volume(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Signed volume enclosed by a closed triangle mesh (positive when the triangles face outward, CCW).

    Args:
        positions: ``(N, 3)`` or ``(F, N, 3)`` float.
        triangles: ``(T, 3)`` int.

    Returns:
        float64 scalar array ``()`` or ``(F,)``.
    """
    positions = np.asarray(positions, dtype=np.float64)
    a, b, c = (positions[..., triangles[:, k], :] for k in range(3))
    return np.einsum("...ti,...ti->...", a, np.cross(b, c)) / 6.0


def is_closed(triangles: np.ndarray) -> bool:
    """True when every directed edge of ``(T, 3)`` triangles occurs once and its reverse once (a closed,
    consistently oriented surface: the volume is defined)."""
    triangles = np.asarray(triangles, dtype=np.int64)
    if not len(triangles):
        return False
    heads = triangles.reshape(-1)
    tails = triangles[:, [1, 2, 0]].reshape(-1)
    span = int(triangles.max()) + 1
    forward, backward = heads * span + tails, tails * span + heads
    unique = np.unique(forward)
    return len(unique) == len(forward) and np.array_equal(unique, np.unique(backward))


def unique_edges(triangles: np.ndarray) -> np.ndarray:
    """``(E, 2)`` int64 undirected edges of ``(T, 3)`` triangles, each once, lower index first."""
    triangles = np.asarray(triangles, dtype=np.int64)
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    return np.unique(np.sort(edges, axis=1), axis=0)


def edge_strain(rest: np.ndarray, posed: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``(E,)`` float64 posed length / rest length - 1 of each edge; ``rest``/``posed`` ``(N, 3)``."""
    rest_length = np.linalg.norm(rest[edges[:, 1]] - rest[edges[:, 0]], axis=1)
    posed_length = np.linalg.norm(posed[edges[:, 1]] - posed[edges[:, 0]], axis=1)
    return posed_length / rest_length - 1.0


def vertex_strain_spread(strain: np.ndarray, edges: np.ndarray, vertex_count: int) -> np.ndarray:
    """``(N,)`` float64: per vertex, largest minus smallest strain of its edges (0 for a vertex without edges)."""
    high = np.full(vertex_count, -np.inf)
    low = np.full(vertex_count, np.inf)
    for end in (0, 1):
        np.maximum.at(high, edges[:, end], strain)
        np.minimum.at(low, edges[:, end], strain)
    return np.where(np.isfinite(high), high - low, 0.0)


def radial_figures(
    rest: np.ndarray,
    posed: np.ndarray,
    triangles: np.ndarray,
    distance: np.ndarray,
    radius: np.ndarray | float,
    inside: np.ndarray,
) -> SceneFigures:
    """The figures of one posed mesh over a region.

    Args:
        rest, posed: ``(N, 3)`` float64 rest and posed world positions.
        triangles: ``(T, 3)`` int; the volume ratio needs them closed (:func:`is_closed`), else it is None.
        distance: ``(N,)`` float64 posed distance to the nearest posed segment.
        radius: ``(N,)`` float64 rest radius per vertex, or one radius for all.
        inside: ``(N,)`` bool, the region.

    Raises:
        ValueError: the region is empty.
    """
    if not inside.any():
        raise ValueError("no vertex lies in the region")
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), inside.shape)[inside]
    error = (distance[inside] - radius) / radius
    edges = unique_edges(triangles)
    spread = vertex_strain_spread(edge_strain(rest, posed, edges), edges, len(rest))
    closed = is_closed(triangles)
    volume = float(signed_volume(posed, triangles) / signed_volume(rest, triangles)) if closed else None
    return SceneFigures(
        bulge_max=float(error.max()),
        bulge_mean=float(np.maximum(error, 0.0).mean()),
        collapse=float(error.min()),
        mean_error=float(np.abs(error).mean()),
        volume_ratio=volume,
        seam=float(spread[inside].max()),
        vertices=int(inside.sum()),
        collapse_mean=float(np.minimum(error, 0.0).mean()),
        self_intersection=crossing_share(posed, triangles) if closed else None,
    )


def scene_figures(
    rest: np.ndarray,
    posed: np.ndarray,
    triangles: np.ndarray,
    joint_positions: np.ndarray,
    joint_parents: np.ndarray,
    center: np.ndarray,
    radius: float,
    region: float = REGION,
) -> SceneFigures:
    """The benchmark figures of one posed mesh around a cylinder joint, lengths in the one radius r.

    Args:
        rest: ``(N, 3)`` rest (bind) world positions.
        posed: ``(N, 3)`` posed world positions.
        triangles: ``(T, 3)`` int, a closed outward-oriented mesh.
        joint_positions: ``(J, 3)`` posed world joint positions (the bent skeleton).
        joint_parents: ``(J,)`` int parent joint index or -1.
        center: ``(3,)`` rest world position of the joint the region is centred on.
        radius: the cylinder radius r.
        region: the region holds the vertices within ``region * r`` of ``center`` in the rest pose.

    Raises:
        ValueError: no vertex lies within ``region * r`` of ``center``.
    """
    rest = np.asarray(rest, dtype=np.float64)
    posed = np.asarray(posed, dtype=np.float64)
    inside = np.linalg.norm(rest - np.asarray(center, dtype=np.float64), axis=1) <= region * radius
    if not inside.any():
        raise ValueError(f"no vertex lies within {region} r of the joint")
    distance = distance_to_segments(posed, bone_segments(joint_positions, joint_parents))
    return radial_figures(rest, posed, triangles, distance, radius, inside)


@dataclass(frozen=True)
class JointRegion:
    """The vertices a joint's figures cover.

    Attributes:
        radius: ``(N,)`` float64 rest distance of each vertex to the nearest rest segment (leaves included).
        joint_radius: the joint's radius: the median ``radius`` of the vertices whose top joint it is (of the
            vertices it influences when it is nobody's top joint; of all vertices when it influences none).
        inside: ``(N,)`` bool: within ``REGION`` joint radii of the joint in the rest pose, and not on a bone
            (``radius >= ON_BONE * joint_radius``).
    """

    radius: np.ndarray
    joint_radius: float
    inside: np.ndarray


def joint_region(
    rest: np.ndarray,
    rest_joints: np.ndarray,
    joint_parents: np.ndarray,
    top: np.ndarray,
    influenced: np.ndarray,
    joint: int,
    region: float = REGION,
) -> JointRegion:
    """The region and radii around ``joint``.

    Args:
        rest: ``(N, 3)`` float64 rest world positions.
        rest_joints: ``(J, 3)`` float64 rest world joint positions.
        joint_parents: ``(J,)`` int64.
        top: ``(N,)`` int64 each vertex's top-weighted joint.
        influenced: ``(N,)`` bool, the vertices with a non-zero weight on ``joint``.
        joint: the joint index within the skin.
    """
    radius = distance_to_segments(rest, bone_segments(rest_joints, joint_parents, leaves=True))
    joint_radius = 0.0
    for pick in (top == joint, influenced, radius > 0):
        if pick.any():
            joint_radius = float(np.median(radius[pick]))
        if joint_radius > 0:
            break
    near = np.linalg.norm(rest - rest_joints[joint], axis=1) <= region * joint_radius
    return JointRegion(radius, joint_radius, near & (radius >= ON_BONE * joint_radius))


def joint_figures(
    rest: np.ndarray,
    posed: np.ndarray,
    triangles: np.ndarray,
    posed_joints: np.ndarray,
    joint_parents: np.ndarray,
    region: JointRegion,
) -> tuple[SceneFigures, np.ndarray]:
    """The figures of one posed mesh around a joint, in joint radii, and its radial change.

    Args:
        rest, posed: ``(N, 3)`` float64 world positions.
        triangles: ``(T, 3)`` int64.
        posed_joints: ``(J, 3)`` float64 posed world joint positions.
        region: from :func:`joint_region`.

    Returns:
        (figures, ``(N,)`` float64 radial change ``d - r`` of every vertex, in the asset's units).

    Raises:
        ValueError: the region is empty.
    """
    distance = distance_to_segments(posed, bone_segments(posed_joints, joint_parents, leaves=True))
    figures = radial_figures(rest, posed, triangles, distance, region.radius, region.inside)
    return figures, distance - region.radius
