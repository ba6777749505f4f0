"""The precompute of dqtool-cor: the integral against a direct evaluation, chunking, subdivision, memory."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

pytest.importorskip("dqtool_cor")

from dqtool_cor.centres import (
    canonical_influences,
    optimized_centres,
    subdivision_barycentrics,
    subdivision_levels,
    weight_distances,
)

from fixtures.rigs import bent_cylinder, cylinder_mesh, random_rig


def direct_centres(positions, triangles, joints, weights, sigma=0.1, epsilon=0.1):
    """The paper's formula written out plainly: dense weights, every sub-triangle, every ordered joint pair."""
    joint_count = int(joints.max()) + 1
    dense = np.zeros((len(positions), joint_count))
    for i in range(len(positions)):
        for k in range(joints.shape[1]):
            if weights[i, k] > 0:
                dense[i, joints[i, k]] += weights[i, k]
    dense /= dense.sum(axis=1, keepdims=True)
    sample_w, sample_c, sample_a = [], [], []
    for triangle in triangles:
        w, p = dense[triangle], positions[triangle]
        largest = max(np.linalg.norm(w[a] - w[b]) for a, b in ((0, 1), (1, 2), (2, 0)))
        n = max(1, int(np.ceil(largest / epsilon - 1e-9)))
        # an independent sub-triangulation: corners of the n-grid, then every small triangle's centroid
        grid = {(i, j): np.array([i / n, j / n, 1 - (i + j) / n]) for i in range(n + 1) for j in range(n + 1 - i)}
        small = [((i, j), (i + 1, j), (i, j + 1)) for i in range(n) for j in range(n - i)]
        small += [((i + 1, j), (i + 1, j + 1), (i, j + 1)) for i in range(n) for j in range(n - i - 1)]
        area = 0.5 * np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0]))
        for corners in small:
            bary = np.mean([grid[c] for c in corners], axis=0)
            sample_w.append(bary @ w)
            sample_c.append(bary @ p)
            sample_a.append(area / n**2)
    sample_w, sample_c, sample_a = map(np.array, (sample_w, sample_c, sample_a))
    out = np.full((len(positions), 3), np.nan)
    for i in range(len(positions)):
        s = np.zeros(len(sample_w))
        for j in range(joint_count):
            for k in range(joint_count):
                if j != k:
                    wp, wv = dense[i], sample_w
                    s += (
                        wp[j]
                        * wp[k]
                        * wv[:, j]
                        * wv[:, k]
                        * np.exp(-((wp[j] * wv[:, k] - wp[k] * wv[:, j]) ** 2) / sigma**2)
                    )
        if (s * sample_a).sum() > 0:
            out[i] = (s * sample_a) @ sample_c / (s * sample_a).sum()
    return out


def mesh_of(asset):
    primitive = asset.meshes[0].primitives[0]
    return (
        np.asarray(primitive.positions, np.float64),
        primitive.triangles(),
        np.asarray(primitive.joints, np.int64),
        np.asarray(primitive.weights, np.float64),
    )


@pytest.mark.parametrize(
    "asset",
    [bent_cylinder(rings=8, segments=6), random_rig(seed=3, joints=5, vertices=90, influences=3)],
    ids=["cylinder", "random"],
)
def test_centres_are_the_papers_integral(asset):
    positions, triangles, joints, weights = mesh_of(asset)
    expected = direct_centres(positions, triangles, joints, weights)
    got = optimized_centres(positions, triangles, joints, weights)
    assert np.array_equal(np.isnan(got), np.isnan(expected))
    assert np.isfinite(got).all(axis=1).sum() > len(got) // 3
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * np.abs(positions).max())


def tube_with_painted_weights(rings=60, segments=24, joint_count=8, seed=0):
    """A tube with four smooth, slightly noisy weights per vertex (no two vertices alike, as painted weights)."""
    positions, _, triangles = cylinder_mesh(1.0, 20.0, rings, segments)
    rng = np.random.default_rng(seed)
    distance = np.abs(positions[:, 1:2] - np.linspace(0.0, 20.0, joint_count)[None])
    joints = np.argsort(distance, axis=1)[:, :4]
    weights = np.exp(-((np.take_along_axis(distance, joints, 1) / 2.0) ** 2)) * (1 + 0.05 * rng.random(joints.shape))
    return positions, triangles, joints, weights / weights.sum(axis=1, keepdims=True)


def test_chunked_threaded_and_unchunked_precompute_agree():
    positions, triangles, joints, weights = tube_with_painted_weights(rings=10, segments=8)
    whole = optimized_centres(positions, triangles, joints, weights, vertex_chunk=10**6, sample_chunk=10**6, workers=1)
    small = optimized_centres(positions, triangles, joints, weights, vertex_chunk=16, sample_chunk=40, workers=1)
    threaded = optimized_centres(positions, triangles, joints, weights, vertex_chunk=16, sample_chunk=40, workers=3)
    assert np.isfinite(whole).all()
    np.testing.assert_allclose(small, whole, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(threaded, small)  # same sums in the same order, whatever the threads


def test_precompute_memory_is_bounded_by_the_chunks():
    positions, triangles, joints, weights = tube_with_painted_weights()
    n, t, k = len(positions), len(triangles), joints.shape[1]
    tracemalloc.start()
    try:
        optimized_centres(positions, triangles, joints, weights, workers=1)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 24e6  # N·T·K·K float64 would be n * t * k * k * 8 bytes
    assert n * t * k * k * 8 > 100 * peak


def test_subdivision_brings_neighbouring_weights_within_epsilon():
    joints = np.array([[0, 1], [0, 1], [0, 1]])
    weights = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    influences = canonical_influences(joints, weights)
    np.testing.assert_allclose(
        weight_distances(influences, np.array([0, 0]), np.array([1, 2])), [np.sqrt(2), np.sqrt(0.5)]
    )
    (n,) = subdivision_levels(influences, np.array([[0, 1, 2]]), 0.1)
    assert n == 15  # ceil(sqrt(2) / 0.1)
    bary = subdivision_barycentrics(n)
    assert bary.shape == (n * n, 3) and (bary > 0).all()
    np.testing.assert_allclose(bary.sum(axis=1), 1.0)
    np.testing.assert_allclose(bary.mean(axis=0), 1 / 3)  # equal areas: the samples keep the centroid
    # the sub-triangle corners are the n-grid: weights of neighbouring grid points differ by edge / n <= epsilon
    dense = bary @ np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    gaps = np.linalg.norm(dense[:, None] - dense[None], axis=2)
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min(axis=1).max() <= 0.1 + 1e-12


def test_repeated_joints_and_unnormalised_weights_count_once_and_normalise():
    influences = canonical_influences(np.array([[2, 2, 5, 0]]), np.array([[0.2, 0.2, 0.4, 0.0]]))
    assert influences.column(2)[0] == pytest.approx(0.5)
    assert influences.column(5)[0] == pytest.approx(0.5)
    assert influences.column(0)[0] == 0.0


def test_single_influence_vertices_and_meshes_without_triangles_have_no_centre():
    positions, triangles, joints, weights = mesh_of(random_rig(seed=1, influences=1, vertices=30))
    assert np.isnan(optimized_centres(positions, triangles, joints, weights)).all()
    positions, _, joints, weights = mesh_of(bent_cylinder(rings=4, segments=4))
    assert np.isnan(optimized_centres(positions, np.zeros((0, 3), np.int64), joints, weights)).all()
