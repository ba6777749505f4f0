"""How much of a closed triangle mesh lies inside itself: the share of its surface that crosses through it.

A surface that does not cross itself bounds its inside everywhere from outside: just off any of its triangles, on
the side its normal points to, the winding number of the mesh is 0.  Where the surface has passed through another
part of the mesh (the inner side of a strongly bent limb folding into the other bone's side), or has folded over
so that its normal points inward, that point is inside: winding number 1 (or more).  The figure is the area of the
triangles whose centroid, nudged off the triangle along its normal by a thousandth of the triangle's size, has a
winding number above one half, over the area of the whole mesh.

The generalised winding number (Jacobson et al. 2013: the sum over triangles of the signed solid angle they
subtend, over 4π; exact for a closed mesh) comes from libigl (``igl.winding_number``, the ``compare`` extra) when
it is installed, else from the same formula in numpy (Van Oosterom and Strackee's solid angle), chunked: O(T²)
work, about a second for 10,000 triangles.
"""

from __future__ import annotations

import numpy as np

NUDGE = 1e-3
"""The query point sits this many triangle sizes (square root of twice the area) off the centroid."""
INSIDE = 0.5
"""A winding number above this counts as inside."""
PAIRS_PER_CHUNK = 1 << 19
"""Point-triangle solid angles evaluated at once by the numpy path."""


def solid_angle_winding(vertices: np.ndarray, triangles: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Generalised winding number of ``(Q, 3)`` points for the ``(T, 3)`` triangles of ``(N, 3)`` vertices, in
    numpy: ``Σ_t Ω_t / 4π``, ``tan(Ω/2) = a·(b×c) / (|a||b||c| + (a·b)|c| + (b·c)|a| + (c·a)|b|)`` with ``a, b,
    c`` the corners relative to the point.

    Returns:
        ``(Q,)`` float64.
    """
    corners = [vertices[triangles[:, k]] for k in range(3)]
    out = np.empty(len(points))
    chunk = max(1, PAIRS_PER_CHUNK // max(1, len(triangles)))
    for begin in range(0, len(points), chunk):
        p = points[begin : begin + chunk, None, :]
        a, b, c = (corner[None] - p for corner in corners)
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        numerator = np.einsum("qti,qti->qt", a, np.cross(b, c))
        denominator = (
            la * lb * lc
            + np.einsum("qti,qti->qt", a, b) * lc
            + np.einsum("qti,qti->qt", b, c) * la
            + np.einsum("qti,qti->qt", c, a) * lb
        )
        out[begin : begin + chunk] = np.arctan2(numerator, denominator).sum(axis=1) / (2.0 * np.pi)
    return out


def winding_numbers(vertices: np.ndarray, triangles: np.ndarray, points: np.ndarray, use_igl: bool | None = None):
    """``(Q,)`` float64 winding numbers: libigl's when it is installed (or ``use_igl`` is True), else numpy's."""
    if use_igl is not False:
        try:
            import igl
        except ImportError:
            if use_igl:
                raise
        else:
            return np.asarray(
                igl.winding_number(
                    np.ascontiguousarray(vertices, dtype=np.float64),
                    np.ascontiguousarray(triangles, dtype=np.int64),
                    np.ascontiguousarray(points, dtype=np.float64),
                ),
                dtype=np.float64,
            )
    return solid_angle_winding(vertices, triangles, points)


def inside_triangles(vertices: np.ndarray, triangles: np.ndarray, use_igl: bool | None = None) -> np.ndarray:
    """``(T,)`` bool: the triangle lies inside the mesh (its nudged centroid's winding number is above
    :data:`INSIDE`); degenerate triangles never count.

    Args:
        vertices: ``(N, 3)`` float; triangles: ``(T, 3)`` int, a closed outward-oriented mesh.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    twice_area = np.linalg.norm(normal, axis=1)
    usable = twice_area > 0
    unit = normal / np.where(usable, twice_area, 1.0)[:, None]
    points = (a + b + c) / 3.0 + unit * (NUDGE * np.sqrt(twice_area))[:, None]
    inside = np.zeros(len(triangles), dtype=bool)
    if usable.any():
        inside[usable] = winding_numbers(vertices, triangles, points[usable], use_igl) > INSIDE
    return inside


def crossing_share(vertices: np.ndarray, triangles: np.ndarray, use_igl: bool | None = None) -> float:
    """Share of the surface area of a closed mesh that lies inside it (0 for a surface that does not cross
    itself).

    Args:
        vertices: ``(N, 3)`` float; triangles: ``(T, 3)`` int.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    total = float(area.sum())
    if total == 0:
        return 0.0
    return float(area[inside_triangles(vertices, triangles, use_igl)].sum() / total)
