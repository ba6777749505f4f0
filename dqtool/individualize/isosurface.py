"""Marching tetrahedra: the zero level of a sampled field as a closed, manifold, outward triangle mesh.

Every grid cube is split into the six tetrahedra of the Freudenthal (Kuhn) triangulation; neighbouring cubes split
their shared face the same way and every surface vertex is keyed by the grid edge it lies on, so the surface is
closed and manifold by construction (the piecewise-linear level set of a field that is never exactly zero at a
grid point).  Everything is vectorised over the cubes the surface crosses.
"""

from __future__ import annotations

import numpy as np

# Cube corner c sits at offset ((c >> 2) & 1, (c >> 1) & 1, c & 1).  The six tetrahedra of the Freudenthal split
# walk from corner 0 to corner 7 one axis at a time, in every axis order; all share the main diagonal 0-7.
CORNER_OFFSETS = np.array([[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)], dtype=np.int64)
TETRAHEDRA = np.array([[0, 4, 6, 7], [0, 4, 5, 7], [0, 2, 6, 7], [0, 2, 3, 7], [0, 1, 5, 7], [0, 1, 3, 7]])


def marching_tetrahedra(origin: np.ndarray, spacing: float, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The zero level of grid ``values`` ``(nx, ny, nz)`` (negative inside) as a closed, outward triangle mesh.

    The field must be positive on the grid's border.  A value of exactly 0 counts as outside.

    Returns:
        positions ``(V, 3)`` float64 and triangles ``(T, 3)`` int64, counter-clockwise seen from outside.
    """
    strides = np.array([values.shape[1] * values.shape[2], values.shape[2], 1], dtype=np.int64)
    corner_ids = (_active_cubes(values < 0) @ strides)[:, None] + CORNER_OFFSETS @ strides  # (C, 8)
    tet_ids = corner_ids[:, TETRAHEDRA].reshape(-1, 4)  # (C*6, 4) grid point ids
    flat_values = values.reshape(-1)
    tet_inside = flat_values[tet_ids] < 0
    count = tet_inside.sum(axis=1)
    cut = (count > 0) & (count < 4)
    tet_ids, tet_inside, count = tet_ids[cut], tet_inside[cut], count[cut]
    outward = _inside_to_outside(values.shape, tet_ids, tet_inside, count) * spacing
    ranked = np.take_along_axis(tet_ids, np.argsort(tet_inside, axis=1, kind="stable"), axis=1)  # outside first

    edges, directions = [], []
    for n_inside, lone, others in ((1, 3, (0, 1, 2)), (3, 0, (1, 2, 3))):
        group = ranked[count == n_inside]
        edges.append(np.stack([np.stack([group[:, lone], group[:, k]], 1) for k in others], 1))
        directions.append(outward[count == n_inside])
    group = ranked[count == 2]
    c, d, a, b = (group[:, k] for k in range(4))  # c, d outside; a, b inside
    quad = [np.stack(pair, 1) for pair in ((a, c), (a, d), (b, d), (b, c))]
    edges += [np.stack([quad[0], quad[1], quad[2]], 1), np.stack([quad[0], quad[2], quad[3]], 1)]
    directions += [outward[count == 2]] * 2

    positions, triangles = _edge_vertices(origin, spacing, values.shape, flat_values, np.concatenate(edges))
    return positions, _orient(positions, triangles, np.concatenate(directions))


def _active_cubes(inside: np.ndarray) -> np.ndarray:
    """``(C, 3)`` int64 lower-corner grid indices of the cubes whose corners are not all on one side."""
    nx, ny, nz = inside.shape
    views = [inside[dx : nx - 1 + dx, dy : ny - 1 + dy, dz : nz - 1 + dz] for dx, dy, dz in CORNER_OFFSETS]
    return np.argwhere(np.logical_or.reduce(views) & ~np.logical_and.reduce(views)).astype(np.int64)


def _inside_to_outside(shape, tet_ids: np.ndarray, tet_inside: np.ndarray, count: np.ndarray) -> np.ndarray:
    """``(M, 3)`` float64: from the mean inside corner to the mean outside corner of each cut tetrahedron, in grid
    steps (the iso-triangles of a tetrahedron separate the two, so their normals must point this way)."""
    corners = np.stack(np.unravel_index(tet_ids, shape), axis=-1).astype(np.float64)  # (M, 4, 3)
    inside_mean = (corners * tet_inside[..., None]).sum(axis=1) / count[:, None]
    outside_mean = (corners * ~tet_inside[..., None]).sum(axis=1) / (4 - count)[:, None]
    return outside_mean - inside_mean


def _orient(positions: np.ndarray, triangles: np.ndarray, outward: np.ndarray) -> np.ndarray:
    """``triangles`` ``(T, 3)`` with the last two vertices swapped where the normal opposes ``outward`` ``(T, 3)``."""
    p = positions[triangles]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    flip = np.einsum("ij,ij->i", normal, outward) < 0
    return np.where(flip[:, None], triangles[:, [0, 2, 1]], triangles)


def _edge_vertices(origin, spacing, shape, flat_values, triangle_edges) -> tuple[np.ndarray, np.ndarray]:
    """One vertex per grid edge crossed (shared by every triangle on it), placed by linear interpolation."""
    pairs = np.sort(triangle_edges.reshape(-1, 2), axis=1)
    span = int(np.prod(shape))
    keys, vertex_of = np.unique(pairs[:, 0] * span + pairs[:, 1], return_inverse=True)
    lo, hi = keys // span, keys % span
    f_lo, f_hi = flat_values[lo], flat_values[hi]
    t = np.clip(f_lo / (f_lo - f_hi), 1e-3, 1 - 1e-3)
    p_lo, p_hi = _grid_points(origin, spacing, shape, lo), _grid_points(origin, spacing, shape, hi)
    return p_lo + t[:, None] * (p_hi - p_lo), vertex_of.reshape(-1, 3).astype(np.int64)


def _grid_points(origin, spacing, shape, ids) -> np.ndarray:
    return origin + spacing * np.stack(np.unravel_index(ids, shape), axis=1).astype(np.float64)
