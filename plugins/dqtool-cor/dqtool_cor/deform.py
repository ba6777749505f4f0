"""Skinning with the optimized centres: ``v' = R_i S_i (v - p*_i) + LBS_i(p*_i)``, for F frames at once.

Per vertex and frame:

- ``R_i``: the rotation of the weighted blend of the influences' rotation quaternions, each first flipped into
  the hemisphere of the largest-weight influence's (as dqtool's dqs aligns its dual quaternions), normalised;
- ``LBS_i(p)``: the linear blend ``Σ_k w_k M_jk p`` of the skinning matrices applied to the centre;
- ``S_i``: ``Σ_k w_k S_jk``, the blended bind-space stretch of the joints (the polar split ``M = R S`` dqs uses)
  when some joint of the batch scales or shears, else the weight sum (1 for normalised weights).  On rigid rigs
  this is the paper's ``v' = R_i (v - p*_i) + LBS_i(p*_i)``; with scale it keeps a single-influence vertex (and
  the whole rest pose of a rig under a scaled root) exactly where linear skinning puts it.

Normals: ``R_i S_i^-T n``, tangents ``R_i S_i t`` (``R_i n`` and ``R_i t`` without stretch), renormalised.  A
vertex without a centre gets its own bind position as centre, which makes the formula linear skinning for it
(exactly so for one influence: ``R_j S_j = M_j``).  A vertex without any weight stays at its bind position, as
dqtool's dqs and UsdSkel leave it.
"""

from __future__ import annotations

import numpy as np

from dqtool.extension import Deformed, SkinningJob, empty_outputs, joint_dual_quaternions, top_joint

FRAME_CHUNK = 32
BLOCK_VERTEX_FRAMES = 1 << 15
"""Vertex-frames per block: each (f, n) component temporary holds 256 KiB."""
MIN_BLOCK = 256
TINY = 1e-300


def rest_skin_matrices(job: SkinningJob) -> np.ndarray:
    """``(J, 4, 4)`` the skin's ``global · inverseBind`` in the rest pose, from the job's matrices.

    ``inverseBind_j = joint_globals_j⁻¹ · skin_matrices_j`` at a frame where the joint's global is invertible
    (the identity for a joint singular in every frame of the batch).
    """
    globals_ = np.asarray(job.joint_globals, dtype=np.float64)
    mats = np.asarray(job.skin_matrices, dtype=np.float64)
    frames, joint_count = mats.shape[:2]
    det = np.abs(np.linalg.det(globals_[..., :3, :3]))  # (F, J)
    usable = det > 1e-12 * np.maximum(1.0, np.abs(globals_[..., :3, :3]).max(axis=(-2, -1)) ** 3)
    frame = np.argmax(usable, axis=0)
    joint = np.arange(joint_count)
    chosen = globals_[frame, joint].copy()
    chosen[~usable.any(axis=0)] = np.eye(4)
    inverse_bind = np.linalg.solve(chosen, mats[frame, joint])
    inverse_bind[~usable.any(axis=0)] = np.eye(4)
    return np.asarray(job.rest_globals, dtype=np.float64) @ inverse_bind


def bind_mesh(job: SkinningJob, joints: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """The unmorphed mesh in bind space (the space of ``job.positions``) and what identifies it for the disk cache.

    The centres belong to the mesh the weights were painted on, in the space the formula moves points from.
    Without animated morph targets that is ``job.positions`` itself, identified by itself.  With them (``(F, N, 3)``
    positions, morphed per frame) it is recovered from the unmorphed ``job.rest_positions`` through each vertex's
    rest blend matrix ``A_i = Σ_k w_k Mrest_jk`` (``rest_i = A_i bind_i``), and identified by the rest positions and
    the rest skinning matrices (rounded to float32, tiny entries to 0, so that the rounding noise of recovering them
    from a batch's frames does not change the key); without rest positions the first frame stands in, as
    :class:`~dqtool.extension.SkinningJob` says.

    Returns:
        (``(N, 3)`` float64 mesh, the arrays to hash for it).
    """
    positions = np.asarray(job.positions, dtype=np.float64)
    if positions.ndim == 2:
        return positions, [positions]
    if job.rest_positions is None:
        return positions[0], [positions[0]]
    rest = np.asarray(job.rest_positions, dtype=np.float64)
    rest_skin = rest_skin_matrices(job)
    blend = np.einsum("nk,nkab->nab", weights, rest_skin[joints][:, :, :3, :])  # (N, 3, 4)
    linear = blend[:, :, :3]
    scale = np.abs(linear).max(axis=(1, 2))
    ok = (scale > 0) & (np.abs(np.linalg.det(linear)) > 1e-12 * np.maximum(scale, TINY) ** 3)
    linear = np.where(ok[:, None, None], linear, np.eye(3))
    solved = np.linalg.solve(linear, (rest - blend[:, :, 3])[:, :, None])[:, :, 0]
    mesh = np.where(ok[:, None], solved, positions[0])
    identity = np.where(np.abs(rest_skin) < 1e-9 * max(1.0, np.abs(rest_skin).max()), 0.0, rest_skin)
    return mesh, [np.array([1.0]), rest, identity.astype(np.float32)]


def _blend(table: np.ndarray, joints: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``Σ_k w_k table[:, :, j_k]``: ``(C, f, J)`` per-joint components -> ``(C, f, n)`` per-vertex blend."""
    out = table[:, :, joints[:, 0]] * weights[:, 0]
    for k in range(1, joints.shape[1]):
        out += table[:, :, joints[:, k]] * weights[:, k]
    return out


def _rotation_rows(q: np.ndarray) -> tuple:
    """Rows of the rotation of unnormalised quaternions ``(4, f, n)`` (xyzw), each a tuple of 3 ``(f, n)``; a zero
    quaternion gives the identity."""
    x, y, z, w = q
    norm = x * x + y * y + z * z + w * w
    s = np.divide(2.0, norm, out=np.zeros_like(norm), where=norm > TINY)
    xs, ys, zs = x * s, y * s, z * s
    xx, yy, zz = x * xs, y * ys, z * zs
    xy, xz, yz = x * ys, x * zs, y * zs
    wx, wy, wz = w * xs, w * ys, w * zs
    return ((1 - (yy + zz), xy - wz, xz + wy), (xy + wz, 1 - (xx + zz), yz - wx), (xz - wy, yz + wx, 1 - (xx + yy)))


def _times(rows, v):
    """Matrix (rows of components) times vectors (3 components), broadcasting."""
    return tuple(r[0] * v[0] + r[1] * v[1] + r[2] * v[2] for r in rows)


def _symmetric_rows(c):
    """Rows of symmetric matrices from their components xx, xy, xz, yy, yz, zz."""
    return ((c[0], c[1], c[2]), (c[1], c[3], c[4]), (c[2], c[4], c[5]))


def _adjugate_rows(rows):
    """Rows of ``det · A⁻ᵀ`` (cofactors) and ``det`` of 3x3 matrices given by rows."""

    def cross(a, b):
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    r0, r1, r2 = rows
    c0, c1, c2 = cross(r1, r2), cross(r2, r0), cross(r0, r1)
    return (c0, c1, c2), r0[0] * c0[0] + r0[1] * c0[1] + r0[2] * c0[2]


def _unit(v):
    length = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    np.maximum(length, TINY, out=length)
    return np.stack([c / length for c in v], axis=-1)


def _components(array: np.ndarray | None, frames: slice, vertices: slice) -> np.ndarray | None:
    """``(3, F or 1, n)`` float64 from an ``(N, 3)`` or ``(F, N, 3)`` attribute."""
    if array is None:
        return None
    part = np.asarray(array[vertices] if np.ndim(array) == 2 else array[frames, vertices], dtype=np.float64)
    part = part[None] if part.ndim == 2 else part
    return np.moveaxis(part, -1, 0)


def cor_skin(job: SkinningJob, joints: np.ndarray, weights: np.ndarray, centres: np.ndarray) -> Deformed:
    """Skin the job with per-vertex centres of rotation.

    Args:
        job: the primitive and its F frames.
        joints, weights: ``(N, K)`` the job's influences (checked, as ``dqtool.extension.job_influences``).
        centres: ``(N, 3)`` float64 bind-space centres, finite (a vertex without a centre: its bind position).

    Returns:
        Deformed with ``(F, N, 3)`` float64 positions, normals and tangents (where the job has them).
    """
    mats = np.asarray(job.skin_matrices, dtype=np.float64)
    frame_count = mats.shape[0]
    dq, stretch, stretched = joint_dual_quaternions(mats)  # stretched: (F,) some joint scales or shears
    # per-joint tables, component-major (C, F, J)
    rotations = np.ascontiguousarray(dq[..., :4].transpose(2, 0, 1))
    affine = np.ascontiguousarray(mats[:, :, :3, :].reshape(frame_count, -1, 12).transpose(2, 0, 1))
    stretches = np.ascontiguousarray(stretch[..., [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]].transpose(2, 0, 1))
    pivot = top_joint(joints, weights)
    total = weights.sum(axis=1)
    positions, normals, tangents = empty_outputs(job)
    n_vertices = len(joints)
    block = max(MIN_BLOCK, BLOCK_VERTEX_FRAMES // max(1, min(frame_count, FRAME_CHUNK)))
    for f0 in range(0, frame_count, FRAME_CHUNK):
        fr = slice(f0, min(f0 + FRAME_CHUNK, frame_count))
        any_stretch = bool(stretched[fr].any())
        rot, aff, sym = rotations[:, fr], affine[:, fr], stretches[:, fr]
        for v0 in range(0, n_vertices, block):
            vs = slice(v0, min(v0 + block, n_vertices))
            j, w = joints[vs], weights[vs]
            # the rotation: quaternions flipped into the pivot's hemisphere, blended
            toward = rot[:, :, pivot[vs]]
            q = np.zeros_like(toward)
            for k in range(j.shape[1]):
                qk = rot[:, :, j[:, k]]
                dot = qk[0] * toward[0] + qk[1] * toward[1] + qk[2] * toward[2] + qk[3] * toward[3]
                q += qk * np.where(dot < 0, -w[:, k], w[:, k])
            rotation = _rotation_rows(q)
            # LBS of the centre
            a = _blend(aff, j, w)  # (12, f, n)
            centre = centres[vs].T  # (3, n)
            moved = _times(((a[0], a[1], a[2]), (a[4], a[5], a[6]), (a[8], a[9], a[10])), centre)
            moved = (moved[0] + a[3], moved[1] + a[7], moved[2] + a[11])
            p = _components(job.positions, fr, vs)
            offset = (p[0] - centre[0], p[1] - centre[1], p[2] - centre[2])
            rows = None
            if any_stretch:
                s = _blend(sym, j, w)  # (6, f, n)
                plain = total[vs] * np.array([1.0, 0.0, 0.0, 1.0, 0.0, 1.0])[:, None, None]
                s = np.where(stretched[fr][None, :, None], s, plain)
                rows = _symmetric_rows(s)
                offset = _times(rows, offset)
            else:
                offset = tuple(c * total[vs] for c in offset)
            turned = _times(rotation, offset)
            positions[fr, vs] = np.stack([turned[i] + moved[i] for i in range(3)], axis=-1)
            n = _components(job.normals, fr, vs)
            if n is not None:
                if rows is not None:
                    cofactors, det = _adjugate_rows(rows)
                    sign = np.where(det < 0, -1.0, 1.0)
                    n = tuple(c * sign for c in _times(cofactors, n))
                normals[fr, vs] = _unit(_times(rotation, n))
            t = _components(job.tangents, fr, vs)
            if t is not None:
                if rows is not None:
                    t = _times(rows, t)
                tangents[fr, vs] = _unit(_times(rotation, t))
    unweighted = ~(weights != 0).any(axis=1)
    if unweighted.any():
        for out, source in ((positions, job.positions), (normals, job.normals), (tangents, job.tangents)):
            if out is not None:
                bind = np.asarray(source, dtype=np.float64)
                out[:, unweighted] = bind[unweighted] if bind.ndim == 2 else bind[:, unweighted]
    return Deformed(positions, normals, tangents)
