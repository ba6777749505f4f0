"""Figures of the bent-cylinder benchmark scene (method.md section 5), for any posed closed mesh and skeleton.

All functions are plain numpy on world-space arrays so they can be checked on analytic inputs:

- radial error ``d - r``, with ``d`` the distance from a posed vertex to the nearest segment of the posed skeleton
  (one segment from each joint to each of its children);
- signed volume of a closed, outward-oriented triangle mesh;
- seam: the largest difference of edge strain (posed length / rest length - 1) between two edges sharing a vertex.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class SceneFigures:
    """One posed mesh's figures.  Lengths are in units of the cylinder radius r.

    Attributes:
        bulge_max: max of ``d - r`` over the region (outward bulge).
        bulge_mean: mean of ``max(d - r, 0)`` over the region (outward part only).
        collapse: min of ``d - r`` over the region (negative: the surface sinks toward the skeleton).
        mean_error: mean of ``|d - r|`` over the region.
        volume_ratio: posed / rest signed volume of the whole closed mesh.
        seam: largest edge-strain difference at a region vertex (unitless).
        vertices: how many vertices the region holds.
    """

    bulge_max: float
    bulge_mean: float
    collapse: float
    mean_error: float
    volume_ratio: float
    seam: float
    vertices: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def bone_segments(joint_positions: np.ndarray, joint_parents: np.ndarray) -> np.ndarray:
    """Segments from each joint to each of its children.

    Args:
        joint_positions: ``(J, 3)`` float world positions.
        joint_parents: ``(J,)`` int parent joint index or -1.

    Returns:
        ``(S, 2, 3)`` float64 (parent end, child end); S = number of joints with a parent.
    """
    joint_positions = np.asarray(joint_positions, dtype=np.float64)
    parents = np.asarray(joint_parents, dtype=np.int64)
    children = np.flatnonzero(parents >= 0)
    return np.stack([joint_positions[parents[children]], joint_positions[children]], axis=1)


def distance_to_segments(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest segment.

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


def scene_figures(
    rest: np.ndarray,
    posed: np.ndarray,
    triangles: np.ndarray,
    joint_positions: np.ndarray,
    joint_parents: np.ndarray,
    center: np.ndarray,
    radius: float,
    region: float = 2.0,
) -> SceneFigures:
    """The benchmark figures of one posed mesh.

    Args:
        rest: ``(N, 3)`` rest (bind) world positions.
        posed: ``(N, 3)`` posed world positions.
        triangles: ``(T, 3)`` int, a closed outward-oriented mesh.
        joint_positions: ``(J, 3)`` posed world joint positions (the bent skeleton).
        joint_parents: ``(J,)`` int parent joint index or -1.
        center: ``(3,)`` rest world position of the joint the region is centred on.
        radius: the cylinder radius r.
        region: the region holds the vertices within ``region * r`` of ``center`` in the rest pose.

    Returns:
        the figures; lengths in units of r.
    """
    rest = np.asarray(rest, dtype=np.float64)
    posed = np.asarray(posed, dtype=np.float64)
    inside = np.linalg.norm(rest - np.asarray(center, dtype=np.float64), axis=1) <= region * radius
    if not inside.any():
        raise ValueError(f"no vertex lies within {region} r of the joint")
    segments = bone_segments(joint_positions, joint_parents)
    error = (distance_to_segments(posed[inside], segments) - radius) / radius
    edges = unique_edges(triangles)
    spread = vertex_strain_spread(edge_strain(rest, posed, edges), edges, len(rest))
    return SceneFigures(
        bulge_max=float(error.max()),
        bulge_mean=float(np.maximum(error, 0.0).mean()),
        collapse=float(error.min()),
        mean_error=float(np.abs(error).mean()),
        volume_ratio=float(signed_volume(posed, triangles) / signed_volume(rest, triangles)),
        seam=float(spread[inside].max()),
        vertices=int(inside.sum()),
    )
