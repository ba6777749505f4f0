"""Joint radii (method.md section 3): rest world distance from each vertex to the nearest bone segment."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dqtool.errors import InputError
from dqtool.mathx import quat
from dqtool.skinning.radii import bone_segments, distance_to_segments, joint_radii, parse_axis


def frame(position, rotation=(0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    return quat.compose(np.asarray(position, float), quat.normalize(np.asarray(rotation, float)), np.ones(3))


def cylinder(radius: float, start, direction, length: float, rings: int = 41, segments: int = 16) -> np.ndarray:
    """``(rings · segments, 3)`` points on a cylinder of ``radius`` around the segment start -> start + l·dir."""
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    side = np.cross(direction, [0.0, 0.0, 1.0] if abs(direction[2]) < 0.9 else [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    up = np.cross(direction, side)
    t = np.linspace(0.0, length, rings)[:, None, None]
    a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)[None, :, None]
    ring = radius * (np.cos(a) * side + np.sin(a) * up)
    return (np.asarray(start, float) + t * direction + ring).reshape(-1, 3)


def chain_weights(points: np.ndarray, heads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each point fully weighted to the last joint it has passed along the chain (one influence)."""
    along = np.linalg.norm(points[:, None, :] - heads[None, :, :], axis=-1)
    owner = np.clip(np.argmin(along, axis=1), 0, len(heads) - 1)
    return owner[:, None], np.ones((len(points), 1))


@pytest.mark.parametrize("end_joint", [True, False])
def test_cylinder_rig_radii_equal_the_cylinder_radius(end_joint):
    """Two bones along +y; without an end joint the last joint's segment runs along its +y axis as far as the
    vertices it dominates reach."""
    heads = np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 4.0, 0.0]])[: 3 if end_joint else 2]
    bind = np.stack([frame(h) for h in heads])
    points = cylinder(0.3, heads[0], [0, 1, 0], 4.0)
    joints, weights = chain_weights(points, heads)
    parents = np.arange(len(heads)) - 1
    radii = joint_radii(points, joints, weights, bind, parents)
    np.testing.assert_allclose(radii, 0.3, rtol=1e-9)


def test_leaf_segment_follows_the_joint_frame_and_axis():
    """Joint frames rotated so that local +y (and local -z for the second case) is world +x."""
    to_x_from_y = quat.normalize(np.array([0.0, 0.0, -math.sin(math.pi / 4), math.cos(math.pi / 4)]))
    to_x_from_minus_z = quat.normalize(np.array([0.0, -math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)]))
    points = cylinder(0.5, [1.0, 2.0, 3.0], [1, 0, 0], 3.0)
    for rotation, axis in ((to_x_from_y, "+y"), (to_x_from_minus_z, "-z")):
        bind = frame([1.0, 2.0, 3.0], rotation)[None]
        radii = joint_radii(
            points, np.zeros((len(points), 1), int), np.ones((len(points), 1)), bind, np.array([-1]), axis=axis
        )
        np.testing.assert_allclose(radii, 0.5, rtol=1e-9)
        wrong = joint_radii(
            points,
            np.zeros((len(points), 1), int),
            np.ones((len(points), 1)),
            bind,
            np.array([-1]),
            axis="+z" if axis == "+y" else "+y",
        )
        assert wrong.max() > 2.0  # a leaf segment pointing elsewhere leaves the far vertices far away


def test_radii_are_in_world_units():
    """A centimetre rig under a 0.01 root scale: positions and bind globals are both world space."""
    heads = np.array([[0.0, 0.0, 0.0], [0.0, 200.0, 0.0], [0.0, 400.0, 0.0]])
    points = cylinder(30.0, heads[0], [0, 1, 0], 400.0)
    joints, weights = chain_weights(points, heads)
    world = np.diag([0.01, 0.01, 0.01, 1.0])
    bind = np.stack([world @ frame(h) for h in heads])
    radii = joint_radii(points * 0.01, joints, weights, bind, np.array([-1, 0, 1]))
    np.testing.assert_allclose(radii, 0.3, rtol=1e-9)


def test_nearest_segment_of_any_joint_counts():
    """A vertex weighted to one bone but closer to another bone's segment gets the smaller distance."""
    bind = np.stack([frame([0, 0, 0]), frame([0, 1, 0]), frame([0, 0, 0]), frame([1, 0, 0])])
    parents = np.array([-1, 0, -1, 2])
    points = np.array([[0.5, 0.2, 0.0], [0.1, 0.5, 0.0]])
    radii = joint_radii(points, np.array([[0], [2]]), np.ones((2, 1)), bind, parents)
    np.testing.assert_allclose(radii, [0.2, 0.1], rtol=1e-12)


def test_bone_segments_of_a_small_tree():
    bind = np.stack([frame([0, 0, 0]), frame([0, 1, 0]), frame([1, 1, 0]), frame([-1, 1, 0])])
    parents = np.array([-1, 0, 1, 1])
    points = np.array([[1.0, 1.7, 0.0], [-1.0, 1.2, 0.0]])
    starts, ends, _ = bone_segments(points, np.array([[2], [3]]), np.ones((2, 1)), bind, parents)
    segments = {(tuple(a), tuple(b)) for a, b in zip(starts.round(12), ends.round(12))}
    assert segments == {
        ((0, 0, 0), (0, 1, 0)),
        ((0, 1, 0), (1, 1, 0)),
        ((0, 1, 0), (-1, 1, 0)),
        ((1, 1, 0), (1, 1.7, 0)),
        ((-1, 1, 0), (-1, 1.2, 0)),
    }


def test_distance_to_segments_matches_brute_force():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(500, 3)) * 3 + 1000.0
    starts = rng.normal(size=(40, 3)) * 3 + 1000.0
    ends = starts + rng.normal(size=(40, 3))
    ends[:4] = starts[:4]  # points, not segments
    span = ends - starts
    t = np.einsum("nsa,sa->ns", points[:, None] - starts, span) / np.maximum((span * span).sum(1), 1e-300)
    closest = starts + np.clip(t, 0, 1)[..., None] * span
    expected = np.linalg.norm(points[:, None] - closest, axis=-1).min(axis=1)
    np.testing.assert_allclose(distance_to_segments(points, starts, ends), expected, rtol=1e-9)


def test_axis_names_and_bad_input():
    np.testing.assert_array_equal(parse_axis("-x"), [-1, 0, 0])
    np.testing.assert_array_equal(parse_axis("z"), [0, 0, 1])
    with pytest.raises(ValueError, match="axis"):
        parse_axis("+q")
    bind = frame([0, 0, 0])[None]
    with pytest.raises(InputError, match="vertex 1"):
        joint_radii(np.zeros((2, 3)), np.array([[0], [3]]), np.ones((2, 1)), bind, np.array([-1]))
    with pytest.raises(InputError):
        joint_radii(np.zeros((2, 2)), np.array([[0], [0]]), np.ones((2, 1)), bind, np.array([-1]))
