"""The optimized centres of rotation of Le and Hodgins (2016), precomputed from the bind mesh and the weights.

For vertex i the centre is the similarity-weighted mean of the surface::

    p*_i = Σ_t s(w_i, w_t) · A_t · c_t / Σ_t s(w_i, w_t) · A_t

over the triangles t of the mesh subdivided until the weights of neighbouring vertices differ by at most ε
(Euclidean distance of the weight vectors), with A_t the area, c_t the centroid and w_t the mean of the vertex
weights of t, and the weight similarity::

    s(w_p, w_v) = Σ_{j≠k} w_pj w_pk w_vj w_vk exp(-(w_pj w_vk - w_pk w_vj)² / σ²)

How it is evaluated (all numpy, no loop per vertex):

- Subdivision: weights are linear over a triangle, so splitting triangle t uniformly into n_t² sub-triangles with
  ``n_t = ceil(largest weight distance of its edges / ε)`` brings every sub-edge within ε.  A sub-triangle's mean
  vertex weight is the weight at its centroid and its area is A_t / n_t², so the subdivided mesh is never built:
  each sub-triangle is a *sample* (centroid, area, weights) made from a barycentric template per n.
- The similarity is a sum over joint pairs and a pair (j, k) only contributes where the vertex *and* the sample
  both carry j and k.  So the integral is accumulated pair by pair: for each unordered pair (the two orders give
  equal terms), the vertices that carry both joints against the samples of the triangles that touch both.
- Within a pair a term depends only on the two weights (w_j, w_k) of each side, so vertices (and, within a chunk,
  samples) with exactly equal weight pairs are merged before the kernel: exact, and on procedural rigs (a ring
  of vertices shares its weights) it removes most of the work.
- The kernel is evaluated on blocks of at most ``vertex_chunk × sample_chunk`` values (two reused 1 MiB
  buffers by default, small enough to stay in cache), then one matrix product per block accumulates ``Σ s·A·c``
  and ``Σ s·A`` together; memory stays bounded whatever the mesh size (samples are generated per chunk too).

Weights are clipped at 0, a joint named twice in a vertex's slots counts once (weights summed), and each vertex's
weights are normalised to sum to 1 (the paper's weights are a partition of unity).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

SIGMA = 0.1
"""Width of the similarity kernel (the paper's σ)."""

EPSILON = 0.1
"""Largest weight distance between neighbouring vertices after subdivision (the paper's ε)."""

MIN_EPSILON = 0.01
"""Smallest ε accepted: a triangle then splits into at most ceil(√2 / 0.01)² ≈ 20 000 samples."""

VERTEX_CHUNK = 128
SAMPLE_CHUNK = 1024
"""Kernel block size: at most VERTEX_CHUNK × SAMPLE_CHUNK float64 values (1 MiB) per buffer (two per thread)."""

GROUP_SAMPLES = 1 << 16
"""Samples generated and held at once per joint pair (a few MiB), shared by the threads."""


@dataclass
class Influences:
    """Canonical per-vertex influences: each joint at most once per vertex, weights >= 0 summing to 1.

    Attributes:
        joints: ``(N, K)`` int64, -1 in empty slots.
        weights: ``(N, K)`` float64, 0 in empty slots.
    """

    joints: np.ndarray
    weights: np.ndarray

    def column(self, joint: int) -> np.ndarray:
        """``(N,)`` float64: every vertex's weight on ``joint``."""
        return np.where(self.joints == joint, self.weights, 0.0).sum(axis=1)


def canonical_influences(joints: np.ndarray, weights: np.ndarray) -> Influences:
    """Merge repeated joints of a vertex, drop non-positive weights, normalise each vertex to a sum of 1.

    Args:
        joints: ``(N, K)`` int joint indices; weights: ``(N, K)`` float weights as stored.
    """
    weights = np.clip(np.asarray(weights, dtype=np.float64), 0.0, None)
    joints = np.where(weights > 0, np.asarray(joints, dtype=np.int64), -1)
    weights = np.where(joints >= 0, weights, 0.0)
    for k in range(1, joints.shape[1]):
        for m in range(k):
            same = (joints[:, k] == joints[:, m]) & (joints[:, k] >= 0)
            weights[same, m] += weights[same, k]
            weights[same, k] = 0.0
            joints[same, k] = -1
    total = weights.sum(axis=1, keepdims=True)
    weights = np.divide(weights, total, out=np.zeros_like(weights), where=total > 0)
    return Influences(joints, weights)


# ------------------------------------------------------------------------------------------------ subdivision
def weight_distances(influences: Influences, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(E,)`` float64 Euclidean distance between the weight vectors of vertices ``a[e]`` and ``b[e]``."""
    ja, wa = influences.joints[a], influences.weights[a]
    jb, wb = influences.joints[b], influences.weights[b]
    squared = (wa * wa).sum(axis=1) + (wb * wb).sum(axis=1)
    for k in range(ja.shape[1]):
        for m in range(jb.shape[1]):
            squared -= 2.0 * np.where((ja[:, k] == jb[:, m]) & (ja[:, k] >= 0), wa[:, k] * wb[:, m], 0.0)
    return np.sqrt(np.maximum(squared, 0.0))


def subdivision_levels(influences: Influences, triangles: np.ndarray, epsilon: float) -> np.ndarray:
    """``(T,)`` int64 n_t >= 1: splitting triangle t into n_t² brings every sub-edge's weight distance within ε."""
    if len(triangles) == 0:
        return np.zeros(0, dtype=np.int64)
    largest = np.zeros(len(triangles))
    for u, v in ((0, 1), (1, 2), (2, 0)):
        largest = np.maximum(largest, weight_distances(influences, triangles[:, u], triangles[:, v]))
    return np.maximum(1, np.ceil(largest / epsilon - 1e-9)).astype(np.int64)


def subdivision_barycentrics(n: int) -> np.ndarray:
    """``(n², 3)`` float64 barycentric coordinates of the centroids of a triangle's uniform n-subdivision."""
    i, j = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(n), indexing="ij"))
    up = i + j <= n - 1
    down = i + j <= n - 2
    alpha = np.concatenate([i[up] + 1 / 3, i[down] + 2 / 3]) / n
    beta = np.concatenate([j[up] + 1 / 3, j[down] + 2 / 3]) / n
    return np.stack([alpha, beta, 1.0 - alpha - beta], axis=1)


def triangle_areas(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


# ------------------------------------------------------------------------------------------------- the pairs
def joint_pairs(influences: Influences) -> np.ndarray:
    """``(P, 2)`` int64 distinct unordered joint pairs (lower first) that some vertex carries both of."""
    joints = influences.joints
    pairs = []
    for k in range(joints.shape[1]):
        for m in range(k + 1, joints.shape[1]):
            both = (joints[:, k] >= 0) & (joints[:, m] >= 0)
            pairs.append(np.sort(np.stack([joints[both, k], joints[both, m]], axis=1), axis=1))
    if not pairs:
        return np.zeros((0, 2), dtype=np.int64)
    return np.unique(np.concatenate(pairs), axis=0)


@dataclass
class PairWork:
    """One joint pair's share of the integral: the vertices and triangles it involves."""

    pair: tuple[int, int]
    vertices: np.ndarray  # (V,) int64 vertices carrying both joints
    triangles: np.ndarray  # (Tp,) int64 triangles touching both joints
    samples: int  # sub-triangle count of those triangles


def plan_pairs(influences: Influences, triangles: np.ndarray, levels: np.ndarray) -> list[PairWork]:
    """Each joint pair's vertices (carrying both joints) and triangles (touching both), with their sample count."""
    work = []
    columns: dict[int, np.ndarray] = {}
    for j, k in joint_pairs(influences):
        for joint in (j, k):
            if joint not in columns:
                columns[joint] = influences.column(int(joint))
        wj, wk = columns[j], columns[k]
        vertices = np.flatnonzero((wj > 0) & (wk > 0))
        touching = (wj[triangles] > 0).any(axis=1) & (wk[triangles] > 0).any(axis=1)
        tris = np.flatnonzero(touching)
        work.append(PairWork((int(j), int(k)), vertices, tris, int((levels[tris] ** 2).sum())))
    return work


def pair_samples(
    pair_work: PairWork,
    wj: np.ndarray,
    wk: np.ndarray,
    positions: np.ndarray,
    triangles: np.ndarray,
    areas: np.ndarray,
    levels: np.ndarray,
    sample_chunk: int,
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """The pair's samples in chunks of at most ``sample_chunk`` (or one triangle's n² when that is more).

    Yields:
        (wj ``(m,)``, wk ``(m,)``, mass ``(m, 4)``: ``A·cx, A·cy, A·cz, A``, count), with samples of exactly equal
        (wj, wk) merged (their masses added); ``count`` is the chunk's sample count before merging.
    """
    tris = pair_work.triangles
    tri_levels = levels[tris]
    for n in np.unique(tri_levels):
        n = int(n)
        template = subdivision_barycentrics(n)  # (n², 3)
        group = tris[tri_levels == n]
        per_batch = max(1, sample_chunk // (n * n))
        for start in range(0, len(group), per_batch):
            batch = group[start : start + per_batch]
            corners = triangles[batch]  # (b, 3)
            sample_wj = (wj[corners] @ template.T).ravel()  # (b·n²,)
            sample_wk = (wk[corners] @ template.T).ravel()
            centroids = np.einsum("sc,bcx->bsx", template, positions[corners]).reshape(-1, 3)
            area = np.repeat(areas[batch] / (n * n), n * n)
            mass = np.concatenate([centroids * area[:, None], area[:, None]], axis=1)
            yield (*merge_equal(sample_wj, sample_wk, mass), len(area))


def merge_equal(a: np.ndarray, b: np.ndarray, mass: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows with exactly equal ``(a, b)`` merged, their ``mass`` rows added."""
    keys, inverse = np.unique(a + 1j * b, return_inverse=True)
    if len(keys) == len(a):
        return a, b, mass
    inverse = inverse.ravel()
    merged = np.stack(
        [np.bincount(inverse, weights=mass[:, c], minlength=len(keys)) for c in range(mass.shape[1])], axis=1
    )
    return keys.real.copy(), keys.imag.copy(), merged


class Kernel:
    """The pair kernel on blocks of vertices × samples, in two reused buffers.

    Blocks are kept small (1 MiB each by default) so that the elementwise passes run in cache.
    """

    def __init__(self, sigma: float):
        self.scale = 1.0 / sigma
        self.first = self.second = np.empty(0)

    def __call__(self, pj, pk, vj, vk, mass) -> np.ndarray:
        """``(r, 4)``: Σ over the samples of the pair's similarity term (both orders of j, k) times their mass.

        Args:
            pj, pk: ``(r,)`` the vertices' weights on the pair; vj, vk ``(c,)`` the samples'; mass ``(c, 4)``.
        """
        r, c = len(pj), len(vj)
        if self.first.size < r * c:  # grown to the largest block seen, then reused
            self.first, self.second = np.empty(r * c), np.empty(r * c)
        first = self.first[: r * c].reshape(r, c)
        second = self.second[: r * c].reshape(r, c)
        np.multiply((pj * self.scale)[:, None], vk[None, :], out=first)
        np.multiply((pk * self.scale)[:, None], vj[None, :], out=second)
        np.subtract(first, second, out=first)
        np.multiply(first, first, out=first)
        np.negative(first, out=first)
        np.exp(first, out=first)
        summed = first @ (mass * (vj * vk)[:, None])
        summed *= (2.0 * pj * pk)[:, None]
        return summed


# ------------------------------------------------------------------------------------------------ the centres
def optimized_centres(
    positions: np.ndarray,
    triangles: np.ndarray,
    joints: np.ndarray,
    weights: np.ndarray,
    sigma: float = SIGMA,
    epsilon: float = EPSILON,
    vertex_chunk: int = VERTEX_CHUNK,
    sample_chunk: int = SAMPLE_CHUNK,
    progress: Callable[[int, int], None] | None = None,
    workers: int | None = None,
) -> np.ndarray:
    """Every vertex's optimized centre of rotation (the integral in the module docstring).

    Args:
        positions: ``(N, 3)`` bind positions (the mesh the weights belong to); triangles ``(T, 3)`` int (may be empty).
        joints, weights: ``(N, K)`` as stored.
        sigma, epsilon: the paper's σ and ε.
        vertex_chunk, sample_chunk: kernel block size (the result does not depend on it beyond rounding).
        progress: called as ``progress(done, total)`` in samples of the subdivided surface (over all pairs).
        workers: threads evaluating blocks of vertices side by side (numpy releases the GIL in its loops);
            default :func:`default_workers`.  The result does not depend on it (same sums in the same order).

    Returns:
        ``(N, 3)`` float64; NaN rows for vertices without a centre (the similarity is 0 over the whole surface:
        a single influence, no triangles, or no other surface sharing the vertex's joint pairs).
    """
    positions = np.asarray(positions, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    influences = canonical_influences(joints, weights)
    levels = subdivision_levels(influences, triangles, epsilon)
    areas = triangle_areas(positions, triangles)
    work = plan_pairs(influences, triangles, levels)
    total = sum(w.samples for w in work)
    done = 0
    if progress is not None:
        progress(0, total)
    sums = np.zeros((len(positions), 4))  # Σ s·A·c (3) and Σ s·A
    vertex_chunk, sample_chunk = max(1, int(vertex_chunk)), max(1, int(sample_chunk))
    workers = default_workers() if workers is None else max(1, int(workers))
    local = threading.local()

    def rows_task(pj, pk, group):
        """One block of vertices against a group of sample chunks: ``(r, 4)`` sums, in a fixed order."""
        kernel = getattr(local, "kernel", None)
        if kernel is None:
            kernel = local.kernel = Kernel(sigma)
        out = np.zeros((len(pj), 4))
        for vj, vk, mass, _ in group:
            for s0 in range(0, len(vj), sample_chunk):
                cols = slice(s0, s0 + sample_chunk)
                out += kernel(pj, pk, vj[cols], vk[cols], mass[cols])
        return out

    from concurrent.futures import ThreadPoolExecutor  # here: a command that never precomputes skips its import

    pool = ThreadPoolExecutor(workers) if workers > 1 else None
    try:
        for pair_work in work:
            wj, wk = (influences.column(joint) for joint in pair_work.pair)
            vertices = pair_work.vertices
            # vertices with exactly equal weight pairs get equal contributions: compute them once
            keys, inverse = np.unique(wj[vertices] + 1j * wk[vertices], return_inverse=True)
            pj, pk = keys.real.copy(), keys.imag.copy()
            starts = range(0, len(keys), vertex_chunk)
            acc = np.zeros((len(keys), 4))
            chunks = pair_samples(pair_work, wj, wk, positions, triangles, areas, levels, sample_chunk)
            for group in _groups(chunks, GROUP_SAMPLES):
                args = [(pj[a : a + vertex_chunk], pk[a : a + vertex_chunk], group) for a in starts]
                results = (pool.map if pool is not None else map)(lambda task: rows_task(*task), args)
                for a, result in zip(starts, results):
                    acc[a : a + vertex_chunk] += result
                done += sum(chunk[3] for chunk in group)
                if progress is not None:
                    progress(done, total)
            sums[vertices] += acc[inverse.ravel()]
    finally:
        if pool is not None:
            pool.shutdown()
    centres = np.full((len(positions), 3), np.nan)
    has = sums[:, 3] > 0
    centres[has] = sums[has, :3] / sums[has, 3:4]
    return centres


def default_workers() -> int:
    """Threads for the precompute: ``$DQTOOL_COR_THREADS``, else the usable CPUs, at most 8."""
    value = os.environ.get("DQTOOL_COR_THREADS", "").strip()
    if value:
        try:
            return max(1, int(value))
        except ValueError:
            pass
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    return max(1, min(8, cpus))


def _groups(chunks, limit: int):
    """Consecutive chunks gathered until they hold ``limit`` samples (bounds the samples held at once)."""
    group, held = [], 0
    for chunk in chunks:
        group.append(chunk)
        held += len(chunk[0])
        if held >= limit:
            yield group
            group, held = [], 0
    if group:
        yield group
