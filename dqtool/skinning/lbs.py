"""Linear blend skinning (method ``lbs``, glTF's skinning) and the blending machinery dqs shares.

Blending per-joint data with per-vertex weights is a sparse product.  Vertices are cut into blocks; within a
block the distinct influence keys (joints, or (pivot, joint) pairs for dqs) become the columns of a small dense
weight matrix ``(m, n)``, and one matrix product ``table (C·F, m) @ weights (m, n)`` blends C components of a
per-joint table for F frames at once.  Everything after that is elementwise on ``(F, n)`` arrays, one array per
component, sized to stay in cache.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import accel
from .base import Deformed, Param, SkinningJob, check_options, empty_outputs, job_influences, top_joint

FRAME_CHUNK = 32
"""Frames blended together (the matrix product's C·F rows)."""

BLOCK_VERTEX_FRAMES = 1 << 15
"""Target vertex-frames per block: ``n = BLOCK_VERTEX_FRAMES // frames`` vertices (at least MIN_BLOCK)."""

MIN_BLOCK = 256

MAX_COLUMNS = 64
"""Columns (distinct keys) up to which consecutive groups share a block."""

SCATTER_COST = 4
"""Writing a block's vertices out of index order costs about as much as this many more columns."""

DENSE_CODES = 1 << 22
"""Up to this many (block, key) codes, distinct columns are found with a lookup table instead of a sort."""

TINY = 1e-300


# ---------------------------------------------------------------------------------------------- the blocks
@dataclass
class InfluenceBlock:
    """Some vertices and their influences, with the distinct influence keys as dense columns.

    Attributes:
        vertices: ``(n,)`` int64 vertex indices, or a slice when they are contiguous.
        columns: ``(m,)`` int64 distinct keys of the block's influences.
        local: ``(n, K)`` int64 position of each influence's key in ``columns``.
        weights: ``(n, K)`` float64 weights.
    """

    vertices: np.ndarray | slice
    columns: np.ndarray
    local: np.ndarray
    weights: np.ndarray

    def dense_weights(self) -> np.ndarray:
        """``(m, n)`` float64: weight of column key i on the block's vertex v (repeated keys add up)."""
        n = self.local.shape[0]
        flat = (self.local * n + np.arange(n)[:, None]).ravel()
        dense = np.bincount(flat, weights=self.weights.ravel(), minlength=len(self.columns) * n)
        return dense.reshape(len(self.columns), n)


def block_size(frames: int, vertices: int) -> int:
    """Vertices per block for a batch of ``frames`` frames: about BLOCK_VERTEX_FRAMES vertex-frames, and at
    most a seventh of the vertices, so a block's temporaries stay small next to the output."""
    target = max(MIN_BLOCK, BLOCK_VERTEX_FRAMES // max(1, min(frames, FRAME_CHUNK)))
    return max(MIN_BLOCK // 4, min(target, -(-vertices // 7)))


def plan_blocks(keys: np.ndarray, weights: np.ndarray, groups: np.ndarray, frames: int) -> list[InfluenceBlock]:
    """Blocks for blending: in index order, or by group, whichever needs fewer dense weights.

    Index order suits exported meshes (a run of vertices shares its joints) and writes contiguous output.
    Otherwise vertices are sorted by ``groups`` (for dqs the pivot, which the column keys depend on) and
    consecutive groups share a block while it has at most MAX_COLUMNS columns.

    Args:
        keys: ``(N, K)`` int64 column key of each influence (>= 0 where the weight is not zero).
        weights: ``(N, K)`` float64.
        groups: ``(N,)`` int64 group of each vertex (keys of different groups rarely coincide).
        frames: frames per batch (sets the block size).

    Returns:
        the blocks; an influence with zero weight borrows its vertex's first key so it adds no column.
    """
    first = np.argmax(weights != 0, axis=1)
    keys = np.where(weights != 0, keys, keys[np.arange(len(keys)), first][:, None])
    size = block_size(frames, len(keys))
    starts = np.arange(0, len(keys), size)
    in_order = BlockPlan(keys, None, np.append(starts, len(keys)))
    if in_order.cost <= (MAX_COLUMNS // 2) * len(keys):
        return in_order.blocks(weights)
    order = np.argsort(groups, kind="stable")
    grouped = BlockPlan(keys[order], order, _group_runs(keys, groups[order], order, size))
    if in_order.cost <= grouped.cost + SCATTER_COST * len(keys):
        return in_order.blocks(weights)
    return grouped.blocks(weights)


class BlockPlan:
    """Vertices cut into consecutive runs of an order, with each run's distinct keys.

    Args:
        keys: ``(N, K)`` int64 keys in the plan's order.
        order: ``(N,)`` int64 vertex of each position, or None for index order.
        bounds: ``(B + 1,)`` int64 run boundaries (positions in the order).
    """

    def __init__(self, keys: np.ndarray, order: np.ndarray | None, bounds: np.ndarray):
        self.keys, self.order, self.bounds = keys, order, np.asarray(bounds, dtype=np.int64)
        runs = len(self.bounds) - 1
        run_of_vertex = np.repeat(np.arange(runs), np.diff(self.bounds))
        span = int(keys.max(initial=0)) + 1
        codes = run_of_vertex[:, None] * span + keys
        if runs * span <= DENSE_CODES:
            present = np.zeros(runs * span, dtype=bool)
            present[codes] = True
            self.codes = np.flatnonzero(present)
            rank = np.cumsum(present, dtype=np.int64) - 1
            self.inverse = rank[codes]
        else:
            self.codes, inverse = np.unique(codes, return_inverse=True)
            self.inverse = inverse.reshape(codes.shape)
        self.first = np.searchsorted(self.codes, np.arange(runs + 1) * span)
        self.span = span
        self.cost = int(np.sum(np.diff(self.first) * np.diff(self.bounds)))

    def blocks(self, weights: np.ndarray) -> list[InfluenceBlock]:
        """The blocks; ``weights`` ``(N, K)`` in index order."""
        columns = self.codes % self.span
        out = []
        for run in range(len(self.bounds) - 1):
            a, b = int(self.bounds[run]), int(self.bounds[run + 1])
            c0, c1 = int(self.first[run]), int(self.first[run + 1])
            vertices = slice(a, b) if self.order is None else self.order[a:b]
            out.append(InfluenceBlock(vertices, columns[c0:c1], self.inverse[a:b] - c0, weights[vertices]))
        return out


def _group_runs(keys: np.ndarray, sorted_groups: np.ndarray, order: np.ndarray, size: int) -> np.ndarray:
    """Run boundaries in the sorted order: whole groups merged while small, big groups cut into equal parts."""
    edges = np.flatnonzero(np.diff(sorted_groups)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(sorted_groups)]])
    span = int(keys.max(initial=0)) + 1
    pairs = np.sort((sorted_groups[:, None] * span + keys[order]).ravel())
    pairs = pairs[np.append(True, pairs[1:] != pairs[:-1])]
    group_values = sorted_groups[starts]
    columns = np.searchsorted(pairs, (group_values + 1) * span) - np.searchsorted(pairs, group_values * span)
    runs: list[tuple[int, int]] = []
    open_start, open_columns = None, 0
    for start, end, count in zip(starts.tolist(), ends.tolist(), columns.tolist()):
        if open_start is not None and (end - open_start > size or open_columns + count > MAX_COLUMNS):
            runs.append((open_start, start))
            open_start = None
        if end - start > size:
            parts = -(-(end - start) // size)
            cuts = np.linspace(start, end, parts + 1).round().astype(int)
            runs.extend(zip(cuts[:-1].tolist(), cuts[1:].tolist()))
            continue
        if open_start is None:
            open_start, open_columns = start, 0
        open_columns += count
    if open_start is not None:
        runs.append((open_start, len(sorted_groups)))
    return np.array([a for a, _ in runs] + [len(sorted_groups)], dtype=np.int64)


def frame_ranges(frames: int) -> Iterator[slice]:
    """Consecutive slices of at most FRAME_CHUNK frames covering ``range(frames)``."""
    for start in range(0, frames, FRAME_CHUNK):
        yield slice(start, min(start + FRAME_CHUNK, frames))


@functools.cache
def _prepare_blas() -> None:
    """One 128³ product, once per process: OpenBLAS sets up its GEMM buffer on the first large product, and
    until then runs small products like the blocks' (e.g. 360x19 @ 19x468) about three times slower."""
    square = np.ones((128, 128))
    square @ square


def blend(table: np.ndarray, dense: np.ndarray) -> np.ndarray:
    """Weighted sums of per-key data.

    Args:
        table: ``(C, F, m)`` float64, the block's columns' data (C components, F frames).
        dense: ``(m, n)`` the block's dense weights.

    Returns:
        ``(C, F, n)`` float64.
    """
    _prepare_blas()
    c, f, m = table.shape
    return (table.reshape(c * f, m) @ dense).reshape(c, f, dense.shape[1])


def vertex_components(array: np.ndarray | None, frames: slice, vertices: np.ndarray | slice) -> np.ndarray | None:
    """A block's x, y, z as ``(3, F or 1, n)`` contiguous float64 from ``(N, 3)`` or ``(F, N, 3)`` (None stays)."""
    if array is None:
        return None
    part = array[vertices] if array.ndim == 2 else array[frames, vertices]
    part = np.asarray(part, dtype=np.float64)
    if part.ndim == 2:
        part = part[None]
    return np.ascontiguousarray(np.moveaxis(part, -1, 0))


def store(out: np.ndarray | None, frames: slice, vertices: np.ndarray | slice, x, y, z) -> None:
    """Write component arrays ``(F, n)`` into ``out[frames, vertices, :]``."""
    if out is None:
        return
    target = out[frames]
    if isinstance(vertices, slice):
        for axis, values in enumerate((x, y, z)):
            target[:, vertices, axis] = values
        return
    # scattering whole 24-byte xyz records is faster than three strided scatters
    f, n = np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(z))
    packed = np.empty((f, n, 3))
    for axis, values in enumerate((x, y, z)):
        packed[:, :, axis] = values
    record = np.dtype((np.void, 24))
    target.view(record)[..., 0][:, vertices] = packed.view(record)[..., 0]


def normalized(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit vectors from components (same shapes); a zero vector stays zero."""
    length = np.sqrt(x * x + y * y + z * z)
    np.maximum(length, TINY, out=length)
    return x / length, y / length, z / length


def as_frames(array: np.ndarray | None) -> np.ndarray:
    """``(N, 3)`` or ``(F, N, 3)`` -> contiguous float64 ``(1 or F, N, 3)`` for the kernels; None -> ``(0, 0, 3)``."""
    if array is None:
        return np.zeros((0, 0, 3))
    array = np.asarray(array, dtype=np.float64)
    return np.ascontiguousarray(array[None] if array.ndim == 2 else array)


# ------------------------------------------------------------------------------------------------------ lbs
def cofactor_rows(r0, r1, r2):
    """Rows of ``det(A) · A^-T`` for a 3x3 matrix given by its rows (each a tuple of 3 arrays), and ``det(A)``."""
    c0 = cross(r1, r2)
    c1 = cross(r2, r0)
    c2 = cross(r0, r1)
    det = r0[0] * c0[0] + r0[1] * c0[1] + r0[2] * c0[2]
    return (c0, c1, c2), det


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def matrix_times(rows, v):
    """``A @ v`` for A given by rows and v by components."""
    return tuple(r[0] * v[0] + r[1] * v[1] + r[2] * v[2] for r in rows)


def normal_transform(rows, normal):
    """Unit ``A^-T n`` (A by rows, n by components), with the sign of the inverse kept for mirrored A."""
    cofactors, det = cofactor_rows(*rows)
    nx, ny, nz = matrix_times(cofactors, normal)
    sign = np.where(det < 0, -1.0, 1.0)
    return normalized(nx * sign, ny * sign, nz * sign)


def joint_normal_matrices(mats: np.ndarray) -> np.ndarray:
    """Each joint's normal matrix ``M^-T`` (upper 3x3), rows component-major: ``(9, F, J)`` float64.

    A singular joint (scaled to zero) gets its cofactor matrix, which still points normals the right way where
    the surface has one.
    """
    upper = mats[..., :3, :3]
    rows = tuple(tuple(upper[..., i, k] for k in range(3)) for i in range(3))
    cofactors, det = cofactor_rows(*rows)
    scale = np.where(np.abs(det) > TINY, 1.0 / np.where(np.abs(det) > TINY, det, 1.0), 1.0)
    return np.stack([c * scale for row in cofactors for c in row])


def lbs(job: SkinningJob) -> Deformed:
    """Linear blend skinning: ``p' = Σ_k w_k M_jk p``.

    Normals move by the blend of the joints' normal matrices, ``Σ_k w_k M_jk^-T n`` (the glTF Sample Viewer's rule;
    on rigid joints it is UsdSkel's and three.js's ``Σ_k w_k R_jk n``), tangents by the blended 3x3; both
    renormalised.  Weights are used as stored.

    Args:
        job: positions ``(N, 3)`` or ``(F, N, 3)``; skin matrices ``(F, J, 4, 4)``.

    Returns:
        Deformed with ``(F, N, 3)`` float64 arrays.
    """
    joints, weights = job_influences(job)
    mats = np.asarray(job.skin_matrices, dtype=np.float64)
    frames = mats.shape[0]
    positions, normals, tangents = empty_outputs(job)
    if accel.use_kernels(frames * len(joints), job.cache):
        rows = np.ascontiguousarray(mats[:, :, :3, :].reshape(frames, -1, 12))
        normal_rows = (
            np.zeros((0, 0, 9))
            if job.normals is None
            else np.ascontiguousarray(joint_normal_matrices(mats).transpose(1, 2, 0))
        )
        kernels = accel.kernels()
        kernels.run(
            kernels.lbs_kernel,
            len(joints),
            as_frames(job.positions),
            as_frames(job.normals),
            as_frames(job.tangents),
            np.ascontiguousarray(joints),
            np.ascontiguousarray(weights),
            rows,
            normal_rows,
            positions,
            as_frames(normals),
            as_frames(tangents),
        )
        return Deformed(positions, normals, tangents)
    blocks = plan_blocks(joints, weights, top_joint(joints, weights), frames)
    # rows 0..2 of every matrix, component-major: (12, F, J) with component index 4*row + column
    table = np.ascontiguousarray(mats[:, :, :3, :].reshape(frames, -1, 12).transpose(2, 0, 1))
    normal_table = None if job.normals is None else joint_normal_matrices(mats)
    for fr in frame_ranges(frames):
        for block in blocks:
            dense = block.dense_weights()
            a = blend(np.ascontiguousarray(table[:, fr][:, :, block.columns]), dense)
            rows = tuple((a[4 * i], a[4 * i + 1], a[4 * i + 2]) for i in range(3))
            p = vertex_components(job.positions, fr, block.vertices)
            moved = matrix_times(rows, p)
            store(positions, fr, block.vertices, *(moved[i] + a[4 * i + 3] for i in range(3)))
            n = vertex_components(job.normals, fr, block.vertices)
            if n is not None:
                b = blend(np.ascontiguousarray(normal_table[:, fr][:, :, block.columns]), dense)
                normal_rows = tuple((b[3 * i], b[3 * i + 1], b[3 * i + 2]) for i in range(3))
                store(normals, fr, block.vertices, *normalized(*matrix_times(normal_rows, n)))
            t = vertex_components(job.tangents, fr, block.vertices)
            if t is not None:
                store(tangents, fr, block.vertices, *normalized(*matrix_times(rows, t)))
    return Deformed(positions, normals, tangents)


class LinearBlendSkinning:
    """The ``lbs`` method."""

    name = "lbs"
    description = "Linear blend skinning (glTF's reference skinning)."
    params: tuple[Param, ...] = ()

    def deform(self, job: SkinningJob, **options: Any) -> Deformed:
        check_options(self, options)
        return lbs(job)
