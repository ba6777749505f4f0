"""Dual quaternion skinning (method ``dqs``), method.md section 1, matching ``UsdSkel.SkinPoints(dualQuaternion)``.

Per joint, the skinning matrix ``M_j = G_j · IBM_j`` splits into a rigid dual quaternion and a bind-space stretch
``S_j = R_j⁻¹ · upper3x3(M_j)`` (polar decomposition, as UsdSkel's ``GfMatrix4d::Factor``).  Per vertex the
dual quaternions are sign-aligned with the largest-weight influence (the pivot), blended with the weights and
divided by the norm of the blended real part.  When some joint of a frame has a stretch (beyond 1e-6, UsdSkel's
test), the bind-space point is first moved by ``Σ w_j S_j`` (Kavan et al. 2008's two-phase skinning).

Normals: inverse transpose of the blended stretch, then the blended rotation.  Tangents: the blended stretch, then
the blended rotation.  Both renormalised.

The hemisphere fix depends on the (pivot, joint) pair, so blocks use those pairs as their columns (see
:mod:`dqtool.skinning.lbs`): runs of vertices in index order where they share few pairs, else vertices sorted by
pivot.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..mathx import dualquat
from . import accel
from .base import Deformed, Param, SkinningJob, check_options, empty_outputs, job_influences, top_joint
from .lbs import (
    as_frames,
    blend,
    frame_ranges,
    matrix_times,
    normal_transform,
    normalized,
    plan_blocks,
    store,
    vertex_components,
)


def joint_dual_quaternions(skin_matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split skinning matrices into rigid and stretch parts.

    Args:
        skin_matrices: ``(F, J, 4, 4)`` float64.

    Returns:
        (dq ``(F, J, 8)`` unit dual quaternions, stretch ``(F, J, 3, 3)``, has_stretch ``(F,)`` bool: some joint
        of the frame has a stretch beyond :data:`dqtool.mathx.dualquat.STRETCH_TOLERANCE`), float64.
    """
    dq, stretch = dualquat.from_matrices(np.asarray(skin_matrices, dtype=np.float64))
    return dq, stretch, dualquat.has_stretch(stretch).any(axis=1)


def rotate_unnormalized(u, w, v):
    """``|q|² · rotate(q, v)`` for an unnormalised quaternion ``q = (u, w)``, all by components (for directions
    that are renormalised afterwards)."""
    ux, uy, uz = u
    vx, vy, vz = v
    c = w * w - (ux * ux + uy * uy + uz * uz)
    d = 2.0 * (ux * vx + uy * vy + uz * vz)
    w2 = 2.0 * w
    return (
        c * vx + d * ux + w2 * (uy * vz - uz * vy),
        c * vy + d * uy + w2 * (uz * vx - ux * vz),
        c * vz + d * uz + w2 * (ux * vy - uy * vx),
    )


def rigid_transform(u, w, e, we, p):
    """Points moved by unnormalised dual quaternions ``(u, w) + ε (e, we)``, all by components ``(F, n)``.

    With ``s = w p + e``, ``g = u·p - we`` and ``k = 2 / |q|²`` the normalised transform is
    ``k (w s + g u + u × s) - p``: the rotation ``(w² - u·u) p + 2 (u·p) u + 2 w u × p`` plus the translation
    ``2 (w e - we u + u × e)``, both over ``|q|²``, in fewer operations.  A zero real part gives ``-p``.

    Returns:
        a list of 3 ``(F, n)`` float64 arrays.
    """
    ux, uy, uz = u
    norm = ux * ux
    norm += uy * uy
    norm += uz * uz
    norm += w * w
    np.maximum(norm, 1e-300, out=norm)
    k = np.divide(2.0, norm, out=norm)
    g = ux * p[0]
    g += uy * p[1]
    g += uz * p[2]
    g -= we
    s = [w * p[i] + e[i] for i in range(3)]
    cross = (uy * s[2] - uz * s[1], uz * s[0] - ux * s[2], ux * s[1] - uy * s[0])
    out = []
    for i in range(3):
        value = w * s[i]
        value += g * u[i]
        value += cross[i]
        value *= k
        value -= p[i]
        out.append(value)
    return out


def dqs(
    job: SkinningJob,
    offsets: Callable[[slice, np.ndarray | slice], np.ndarray] | None = None,
    split: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    influences: tuple[np.ndarray, np.ndarray] | None = None,
) -> Deformed:
    """Dual quaternion skinning of a job (method.md section 1).

    Args:
        job: positions ``(N, 3)`` or ``(F, N, 3)``; joints/weights ``(N, K)``; skin matrices ``(F, J, 4, 4)``.
        offsets: optional ``offsets(frames, vertices) -> (3, F, n)`` float64 world-space displacements added to
            the skinned positions of those frames and vertices (the hook dqs-bc uses).
        split: ``joint_dual_quaternions(job.skin_matrices)`` when the caller has it already.
        influences: ``job_influences(job)`` when the caller has checked the job already.

    Returns:
        Deformed with ``(F, N, 3)`` float64 positions (and normals/tangents where the job has them).  A vertex
        whose weights are all zero stays at its bind position (UsdSkel does the same).
    """
    joints, weights = influences or job_influences(job)
    dq, stretch, frame_has_stretch = split or joint_dual_quaternions(job.skin_matrices)
    frames, joint_count = dq.shape[:2]
    # component-major tables (C, F, J)
    dq_table = np.ascontiguousarray(dq.transpose(2, 0, 1))
    # stretches are symmetric: xx, xy, xz, yy, yz, zz
    upper = stretch[..., [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]
    stretch_table = np.ascontiguousarray(upper.transpose(2, 0, 1))

    compiled_offsets = offsets is None or hasattr(offsets, "kernel_arrays")
    if compiled_offsets and accel.use_kernels(frames * len(joints), job.cache):
        pivot = accel.influence_cached(
            job.cache, ("dqs pivot",), (joints, weights), lambda: _compiled_top_joint(joints, weights)
        )
        return _dqs_compiled(job, joints, weights, pivot, dq, stretch, frame_has_stretch, offsets)
    pivot = top_joint(joints, weights)
    keys = pivot[:, None] * joint_count + joints
    blocks = plan_blocks(keys, weights, pivot, frames)
    positions, normals, tangents = empty_outputs(job)
    for fr in frame_ranges(frames):
        scaled = frame_has_stretch[fr]
        any_stretch = bool(scaled.any())
        for block in blocks:
            table = _block_table(
                dq_table[:, fr], stretch_table[:, fr] if any_stretch else None, block.columns, joint_count
            )
            b = blend(table, block.dense_weights())
            extra = None if offsets is None else offsets(fr, block.vertices)
            _skin_block(
                job, fr, block.vertices, b, scaled if any_stretch else None, extra, positions, normals, tangents
            )
    _keep_unweighted_in_place(job, ~(weights != 0).any(axis=1), positions, normals, tangents)
    return Deformed(positions, normals, tangents)


def _compiled_top_joint(joints, weights):
    pivot = np.empty(len(joints), np.int64)
    kernels = accel.kernels()
    kernels.run(
        kernels.top_joint_kernel, len(joints), np.ascontiguousarray(joints), np.ascontiguousarray(weights), pivot
    )
    return pivot


def _dqs_compiled(job, joints, weights, pivot, dq, stretch, frame_has_stretch, offsets) -> Deformed:
    """:func:`dqs` on the compiled kernel (same arithmetic, one pass over the vertices, all cores)."""
    kernels = accel.kernels()
    positions, normals, tangents = empty_outputs(job)
    upper = stretch[..., [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]
    if offsets is None:
        pair_of_vertex, directions, factors = np.zeros(0, np.int64), np.zeros((0, 0, 3)), np.zeros(0)
    else:
        pair_of_vertex, directions, factors = offsets.kernel_arrays()
    kernels.run(
        kernels.dqs_kernel,
        len(joints),
        as_frames(job.positions),
        as_frames(job.normals),
        as_frames(job.tangents),
        np.ascontiguousarray(joints),
        np.ascontiguousarray(weights),
        np.ascontiguousarray(pivot),
        np.ascontiguousarray(dq),
        np.ascontiguousarray(upper),
        np.ascontiguousarray(frame_has_stretch),
        pair_of_vertex,
        directions,
        factors,
        positions,
        as_frames(normals),
        as_frames(tangents),
    )
    return Deformed(positions, normals, tangents)


def _keep_unweighted_in_place(job, unweighted, positions, normals, tangents):
    """Vertices without any weight stay at their bind position, as UsdSkel leaves them."""
    if not unweighted.any():
        return
    for out, source in ((positions, job.positions), (normals, job.normals), (tangents, job.tangents)):
        if out is not None:
            bind = np.asarray(source, dtype=np.float64)
            out[:, unweighted] = bind[unweighted] if bind.ndim == 2 else bind[:, unweighted]


def _block_table(dq_table, stretch_table, columns, joint_count):
    """``(8 or 14, F, m)``: the columns' dual quaternions flipped into their pivot's hemisphere (+ stretches)."""
    pivots, joints = np.divmod(columns, joint_count)
    joint_dq = dq_table[:, :, joints]
    dots = np.einsum("cfm,cfm->fm", joint_dq[:4], dq_table[:4][:, :, pivots])
    joint_dq *= np.where(dots < 0, -1.0, 1.0)
    if stretch_table is None:
        return joint_dq
    return np.concatenate([joint_dq, stretch_table[:, :, joints]], axis=0)


def _skin_block(job, fr, vertices, b, scaled, extra, positions, normals, tangents):
    """Apply a block's blended dual quaternions ``b`` (8 or 14, F, n) to its points, normals and tangents, then
    add ``extra`` (3, F, n) (or None) to the points."""
    u, w, e, we = (b[0], b[1], b[2]), b[3], (b[4], b[5], b[6]), b[7]
    rows = None
    if scaled is not None:
        rows = ((b[8], b[9], b[10]), (b[9], b[11], b[12]), (b[10], b[12], b[13]))
        keep = ~scaled[:, None]  # frames without any stretch skip phase one, as UsdSkel does

    p = vertex_components(job.positions, fr, vertices)
    if rows is not None:
        p = tuple(np.where(keep, p[i], s) for i, s in enumerate(matrix_times(rows, p)))
    moved = rigid_transform(u, w, e, we, p)
    if extra is not None:
        for axis in range(3):
            moved[axis] += extra[axis]
    store(positions, fr, vertices, *moved)

    n = vertex_components(job.normals, fr, vertices)
    if n is not None:
        if rows is not None:
            n = tuple(np.where(keep, n[i], s) for i, s in enumerate(normal_transform(rows, n)))
        store(normals, fr, vertices, *normalized(*rotate_unnormalized(u, w, n)))
    t = vertex_components(job.tangents, fr, vertices)
    if t is not None:
        if rows is not None:
            t = tuple(np.where(keep, t[i], s) for i, s in enumerate(matrix_times(rows, t)))
        store(tangents, fr, vertices, *normalized(*rotate_unnormalized(u, w, t)))


class DualQuaternionSkinning:
    """The ``dqs`` method."""

    name = "dqs"
    description = "Dual quaternion skinning (UsdSkel's dualQuaternion; Blender's Preserve Volume)."
    params: tuple[Param, ...] = ()

    def deform(self, job: SkinningJob, **options: Any) -> Deformed:
        check_options(self, options)
        return dqs(job)
