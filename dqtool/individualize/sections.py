"""Cross-sections of a triangle mesh by a plane, and the tape-measure girth round one of its loops.

A girth (docs/individualize.md) is the perimeter of the convex hull of every loop of the mesh's cross-section
that encloses a given point of the plane: a tape measure round the limb, not round the other leg.  Everything here
is vectorised over triangles and section points; the only loops run over a handful of ray directions and over the
rounds of the connected-component labelling (logarithmic in the loop length).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HULL_DIRECTIONS = 1440
"""Directions sampled to find the convex hull's vertices; a hull vertex whose exterior angle is below a quarter
degree may be missed, which shortens the perimeter by a relative 3e-6 or less."""


@dataclass
class Section:
    """A plane's cut through a mesh.

    Attributes:
        segments: ``(S, 2, 2)`` float64, each segment's two ends in plane coordinates round the origin.
        component: ``(S,)`` int64 loop (connected component) of every segment, labels 0..C-1.
        count: C, the number of loops (or open chains).
    """

    segments: np.ndarray
    component: np.ndarray
    count: int
    edges: np.ndarray | None = None  # (S, 2, 2) int64: the mesh edge (two vertex indices) each segment end lies on


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """``(2, 3)`` float64: two unit vectors spanning the plane perpendicular to ``normal`` (3,)."""
    normal = np.asarray(normal, dtype=np.float64)
    normal = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    first = np.cross(normal, helper)
    first /= np.linalg.norm(first)
    return np.stack([first, np.cross(normal, first)])


def cut(points: np.ndarray, triangles: np.ndarray, origin: np.ndarray, normal: np.ndarray) -> Section:
    """The plane through ``origin`` perpendicular to ``normal`` cut through a mesh.

    Args:
        points: ``(N, 3)`` float64 vertex positions.
        triangles: ``(T, 3)`` int64 vertex indices.
        origin, normal: ``(3,)`` the plane.

    Returns:
        the section's segments, one per crossing triangle, grouped into loops by shared mesh edges.
        A vertex exactly on the plane counts as above it, so every crossing triangle has exactly two crossing
        edges.
    """
    normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    height = (np.asarray(points, dtype=np.float64) - origin) @ normal
    above = height >= 0
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    flags = above[tri]
    crossing = flags.any(axis=1) & ~flags.all(axis=1)
    tri, flags = tri[crossing], flags[crossing]
    if not len(tri):
        return Section(np.zeros((0, 2, 2)), np.zeros(0, dtype=np.int64), 0)
    starts, ends = tri, np.roll(tri, -1, axis=1)
    crosses = flags != np.roll(flags, -1, axis=1)  # (S, 3) exactly two True per row
    edge_a, edge_b = starts[crosses].reshape(-1, 2), ends[crosses].reshape(-1, 2)
    fraction = height[edge_a] / (height[edge_a] - height[edge_b])
    where = points[edge_a] + fraction[..., None] * (points[edge_b] - points[edge_a])  # (S, 2, 3)
    basis = plane_basis(normal)
    segments = (where - origin) @ basis.T
    low, high = np.minimum(edge_a, edge_b), np.maximum(edge_a, edge_b)  # (S, 2): the mesh edge of each end
    _, node = np.unique(low * len(points) + high, return_inverse=True)
    component = connected_components(node.reshape(-1, 2))
    return Section(segments, component, int(component.max()) + 1, np.stack([edge_a, edge_b], axis=-1))


def connected_components(links: np.ndarray) -> np.ndarray:
    """Component label (0..C-1) of every link of a graph given as ``(S, 2)`` int64 node pairs.

    Min-label propagation with pointer jumping, vectorised over links.
    """
    count = int(links.max()) + 1
    label = np.arange(count)
    while True:
        smaller = np.minimum(label[links[:, 0]], label[links[:, 1]])
        updated = label.copy()
        np.minimum.at(updated, links[:, 0], smaller)
        np.minimum.at(updated, links[:, 1], smaller)
        updated = updated[updated]  # pointer jumping
        if np.array_equal(updated, label):
            break
        label = updated
    _, dense = np.unique(label[links[:, 0]], return_inverse=True)
    return dense.reshape(-1)


def enclosing(section: Section, rays: int = 3) -> np.ndarray:
    """``(C,)`` bool: the loops that enclose the plane's origin (odd crossings of a ray from it, by majority over
    ``rays`` directions; orientation-free, so an inconsistently wound mesh still measures)."""
    if not section.count:
        return np.zeros(0, dtype=bool)
    a, b = section.segments[:, 0], section.segments[:, 1]
    votes = np.zeros(section.count, dtype=np.int64)
    for angle in np.linspace(0.1, np.pi - 0.1, rays):  # directions not aligned with a mesh's usual symmetry
        direction = np.array([np.cos(angle), np.sin(angle)])
        across = np.array([-direction[1], direction[0]])
        side_a, side_b = a @ across, b @ across
        straddles = (side_a >= 0) != (side_b >= 0)
        t = side_a / np.where(straddles, side_a - side_b, 1.0)
        hit = a + t[:, None] * (b - a)
        forward = straddles & (hit @ direction > 0)
        odd = np.bincount(section.component[forward], minlength=section.count) % 2 == 1
        votes += odd
    return votes * 2 > rays


def hull_perimeter(points: np.ndarray) -> float:
    """Perimeter of the convex hull of ``(P, 2)`` float64 points (0 for fewer than two distinct points).

    The hull's vertices are the points extreme in some direction; taken in the order of the directions they win,
    consecutive winners are consecutive hull vertices.
    """
    hull = hull_vertices(points)
    if len(hull) < 2:
        return 0.0
    return float(np.linalg.norm(hull - np.roll(hull, -1, axis=0), axis=1).sum())


def hull_vertices(points: np.ndarray) -> np.ndarray:
    """``(H, 2)`` float64: the convex hull's vertices of ``(P, 2)`` points, counter-clockwise (fewer than two
    distinct points: those)."""
    points = np.unique(points, axis=0)
    if len(points) < 2:
        return points
    angles = np.linspace(0.0, 2 * np.pi, HULL_DIRECTIONS, endpoint=False)
    directions = np.stack([np.cos(angles), np.sin(angles)])
    winners = np.argmax(points @ directions, axis=0)
    keep = winners != np.roll(winners, 1)
    return points[winners[keep]] if keep.any() else points[winners[:1]]


def tape_loop(points: np.ndarray, triangles: np.ndarray, origin: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``(H, 3)`` float64: the girth's tape in world space, the hull round its loops (empty when the plane does
    not cut the mesh)."""
    section = cut(points, triangles, origin, normal)
    if not section.count:
        return np.zeros((0, 3))
    chosen, _ = _tape_loops(section)
    hull = hull_vertices(section.segments[chosen[section.component]].reshape(-1, 2))
    return np.asarray(origin, dtype=np.float64) + hull @ plane_basis(normal)


def girth(points: np.ndarray, triangles: np.ndarray, origin: np.ndarray, normal: np.ndarray) -> tuple[float, str]:
    """The tape-measure girth round ``origin`` in the plane perpendicular to ``normal``.

    Args:
        points: ``(N, 3)`` float64; triangles: ``(T, 3)`` int64; origin, normal: ``(3,)``.

    Returns:
        ``(perimeter, note)``: the perimeter in the points' units, and "" or a note on how it was found (no loop
        enclosing the origin: the nearest loop was measured; no cross-section at all: 0).
    """
    section = cut(points, triangles, origin, normal)
    if not section.count:
        return 0.0, "the plane does not cut the mesh"
    chosen, note = _tape_loops(section)
    ends = section.segments[chosen[section.component]].reshape(-1, 2)
    return hull_perimeter(ends), note


def _tape_loops(section: Section) -> tuple[np.ndarray, str]:
    """``((C,) bool, note)``: the loops a girth measures round: those enclosing the origin, else the nearest."""
    chosen = enclosing(section)
    if chosen.any():
        return chosen, ""
    nearest = np.linalg.norm(section.segments, axis=-1).min(axis=1)
    closest = np.full(section.count, np.inf)
    np.minimum.at(closest, section.component, nearest)
    return np.arange(section.count) == int(np.argmin(closest)), (
        "no cross-section loop encloses the bone; measured the nearest loop"
    )


def tape_vertices(points: np.ndarray, triangles: np.ndarray, origin: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``(M,)`` int64: the mesh vertices at the ends of the edges the girth's tape loops cross (what moves the
    tape when the mesh deforms); empty when the plane does not cut the mesh."""
    section = cut(points, triangles, origin, normal)
    if not section.count:
        return np.zeros(0, dtype=np.int64)
    chosen, _ = _tape_loops(section)
    return np.unique(section.edges[chosen[section.component]])
