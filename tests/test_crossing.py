"""The self-intersection figure (dqtool/compare/crossing.py) on meshes with a known answer."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from dqtool.compare.crossing import crossing_share, solid_angle_winding, winding_numbers
from fixtures.rigs import bent_cylinder


def box_soup(xs, ys, zs) -> tuple[np.ndarray, np.ndarray]:
    """A box's surface gridded at the given coordinates (each increasing), as outward triangles of a soup."""
    coordinates = [np.asarray(c, dtype=np.float64) for c in (xs, ys, zs)]
    centre = np.array([(c[0] + c[-1]) / 2 for c in coordinates])
    vertices, triangles = [], []
    for axis, side in itertools.product(range(3), (0, -1)):
        u, v = [a for a in range(3) if a != axis]
        for i, j in itertools.product(range(len(coordinates[u]) - 1), range(len(coordinates[v]) - 1)):
            corners = []
            for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                point = np.zeros(3)
                point[axis] = coordinates[axis][side]
                point[u], point[v] = coordinates[u][i + du], coordinates[v][j + dv]
                corners.append(point)
            base = len(vertices)
            vertices.extend(corners)
            for tri in ((0, 1, 2), (0, 2, 3)):
                a, b, c = (corners[k] for k in tri)
                outward = np.dot(np.cross(b - a, c - a), (a + b + c) / 3 - centre) > 0
                triangles.append([base + k for k in (tri if outward else tri[::-1])])
    return np.array(vertices), np.array(triangles, dtype=np.int64)


def two_boxes():
    """A = [0,1]³ and B = [0.5,1.5] x [0.25,0.75]², gridded so that no triangle straddles the other's surface:
    inside the other lie B's face x = 0.5 and half of each of its four sides (1.25) and A's face x = 1 where B
    crosses it (0.25), of a total area of 6 + 2.5."""
    a = box_soup([0, 0.5, 1], [0, 0.25, 0.75, 1], [0, 0.25, 0.75, 1])
    b = box_soup([0.5, 1, 1.5], [0.25, 0.75], [0.25, 0.75])
    return np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1] + len(a[0])])


def test_a_surface_that_does_not_cross_itself_has_none():
    asset = bent_cylinder(rings=12, segments=8)
    primitive = asset.meshes[0].primitives[0]
    assert crossing_share(primitive.positions, primitive.triangles(), use_igl=False) == 0.0
    assert crossing_share(*box_soup([0, 1], [0, 2], [0, 3]), use_igl=False) == 0.0


def test_two_overlapping_boxes_give_the_area_inside():
    vertices, triangles = two_boxes()
    assert crossing_share(vertices, triangles, use_igl=False) == pytest.approx(1.5 / 8.5, abs=1e-12)


def test_winding_numbers_inside_outside_and_libigl_agrees():
    vertices, triangles = box_soup([0, 1], [0, 1], [0, 1])
    points = np.array([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5], [0.1, 0.9, 0.2]])
    np.testing.assert_allclose(solid_angle_winding(vertices, triangles, points), [1.0, 0.0, 1.0], atol=1e-12)
    pytest.importorskip("igl")
    overlapping = two_boxes()
    np.testing.assert_allclose(
        winding_numbers(*overlapping, points, use_igl=True),
        winding_numbers(*overlapping, points, use_igl=False),
        atol=1e-12,
    )
    assert crossing_share(*overlapping, use_igl=True) == crossing_share(*overlapping, use_igl=False)
