"""Corrective morph deltas: the bind-space offsets that make a viewer's linear skinning show another method's pose.

Positions: ``delta = A^-1 (p* - b) - p`` with ``[A | b] = sum_k w_k M_k`` the vertex's blended linear-skinning
matrix.  Normals: a viewer moves ``n + delta_n`` by ``B = sum_k w_k M_k^-T`` (:func:`dqtool.skinning.lbs.lbs`), so
``delta_n = normalize(B^-1 n*) - n``.  When every joint's upper 3x3 is a rotation (:data:`ROTATION_TOLERANCE`), ``M^-T
= M`` and ``B = A``: the normals reuse the positions' blend and inverse.

On numpy the work goes block by block in the layout of :func:`dqtool.skinning.lbs.lbs` (the blend as one matrix
product per block, then elementwise on one ``(F, n)`` array per component, sized to stay in cache); on the compiled
kernels (:mod:`dqtool.skinning.accel`) in one pass over the vertices.  Where ``A`` is singular or ill-conditioned
(``det(A)^2 < (1e-9)^2 (|A|_F^2 / 3)^3``) the fallback is the least-squares solution through the pseudo-inverse.
"""

from __future__ import annotations

import numpy as np

from ..model import Primitive
from ..skinning import accel
from ..skinning.base import top_joint
from ..skinning.lbs import (
    blend,
    cofactor_rows,
    frame_ranges,
    joint_normal_matrices,
    normalized,
    plan_blocks,
    store,
    vertex_components,
)
from ..skinning.pipeline import PosedPrimitive

ZERO_DELTA = 1e-7  # of the model size
ZERO_NORMAL_DELTA = 1e-7
ILL_CONDITIONED = 1e-9
ROTATION_TOLERANCE = 1e-9
"""Largest ``|R^T R - I|`` (any entry) for which a joint's upper 3x3 counts as a rotation; the normal deltas then
differ from those of the exact ``M^-T`` blend by about that.  Matrices made in float64 from rotations pass (about
1e-15 off); a glTF's float32 inverse bind matrices leave about 3e-6 (CesiumMan) and take the exact blend."""


def corrective_deltas(primitive: Primitive, posed: PosedPrimitive, size: float, compiled: bool = False):
    """Bind-space deltas that make linear skinning of ``base + delta`` reproduce ``posed`` (F frames).

    Deltas of vertices driven by one bone are exactly zero, and deltas shorter than ``1e-7`` of ``size`` (positions)
    or ``1e-7`` (normals) are set to zero, so sparse storage pays off.

    Args:
        size: the model size the position threshold is relative to.
        compiled: on the compiled kernel (float32 results, the same to rounding).

    Returns:
        ``(positions (F, N, 3), normals (F, N, 3) | None, fallback count)``: float64 on numpy, float32 compiled;
        the count is of vertex-frames whose ``A`` took the pseudo-inverse.
    """
    if compiled:
        return _corrective_compiled(primitive, posed, size)
    joints = np.asarray(primitive.joints, np.int64)
    weights = np.asarray(primitive.weights, np.float64)
    skin_mats = np.asarray(posed.skin_matrices, np.float64)  # (F, J, 4, 4)
    frames = len(skin_mats)
    with_normals = primitive.normals is not None and posed.deformed.normals is not None
    solver = _BlockSolver(primitive, posed, size, with_normals)
    blocks = plan_blocks(joints, weights, top_joint(joints, weights), frames)
    # rows 0..2 of every matrix, component-major: (12, F, J) with component index 4*row + column
    table = np.ascontiguousarray(skin_mats[:, :, :3, :].reshape(frames, -1, 12).transpose(2, 0, 1))
    normal_table = None if not with_normals or all_rotations(skin_mats) else joint_normal_matrices(skin_mats)
    dense_weights = [block.dense_weights() for block in blocks]
    for fr in frame_ranges(frames):
        for block, dense in zip(blocks, dense_weights):
            a = blend(np.ascontiguousarray(table[:, fr][:, :, block.columns]), dense)
            b = (
                None
                if normal_table is None
                else blend(np.ascontiguousarray(normal_table[:, fr][:, :, block.columns]), dense)
            )
            solver.solve(fr, block.vertices, a, b)
    single = (weights > 0).sum(axis=1) <= 1
    positions, normals = solver.positions, solver.normals
    fallback = _Fallback(primitive, posed, skin_mats, joints, weights, size, normal_table is not None)
    fallback.positions(positions, *solver.bad_positions(single))
    if normals is not None:
        fallback.normals(normals, *solver.bad_normals(single))
    positions[:, single] = 0.0
    if normals is not None:
        normals[:, single] = 0.0
    return positions, normals, int(solver.bad.sum())


def all_rotations(skin_mats: np.ndarray) -> bool:
    """Whether every ``(F, J, 4, 4)`` matrix's upper 3x3 is a rotation to :data:`ROTATION_TOLERANCE` (orthonormal,
    determinant +1): then each joint's normal matrix ``M^-T`` is ``M`` itself."""
    upper = skin_mats[..., :3, :3]
    gram = np.einsum("...ki,...kj->...ij", upper, upper)
    if np.abs(gram - np.eye(3)).max(initial=0.0) > ROTATION_TOLERANCE:
        return False
    return bool((np.linalg.det(upper) > 0).all())


class _BlockSolver:
    """The numpy path's per-block arithmetic, filling ``(F, N, 3)`` float64 ``positions`` and ``normals``."""

    def __init__(self, primitive: Primitive, posed: PosedPrimitive, size: float, with_normals: bool):
        frames, n = np.shape(posed.deformed.positions)[:2]
        self.base = np.asarray(primitive.positions, np.float64)
        self.base_normals = np.asarray(primitive.normals, np.float64) if with_normals else None
        self.posed_positions = posed.deformed.positions
        self.posed_normals = posed.deformed.normals if with_normals else None
        self.zero_squared = (ZERO_DELTA * size) ** 2
        self.positions = np.empty((frames, n, 3))
        self.normals = np.empty((frames, n, 3)) if with_normals else None
        self.bad = np.zeros((frames, n), bool)
        self.bad_normal = np.zeros((frames, n), bool) if with_normals else None

    def solve(self, fr: slice, vertices, a: np.ndarray, b: np.ndarray | None) -> None:
        """One block: ``a`` ``(12, f, n)`` blended matrix rows (component ``4*row + column``), ``b`` ``(9, f, n)``
        the blended normal matrices (None: the same as ``a``'s 3x3, rotations only)."""
        rows = tuple((a[4 * i], a[4 * i + 1], a[4 * i + 2]) for i in range(3))
        cofactors, det = cofactor_rows(*rows)
        self.bad[fr, vertices] = _ill_conditioned(rows, det)
        p = vertex_components(self.posed_positions, fr, vertices)
        base = vertex_components(self.base, fr, vertices)
        offset = [p[i] - a[4 * i + 3] for i in range(3)]
        # the fallback replaces the bad ones; det = 0 and not bad: A = 0, a weightless vertex (zeroed after)
        with np.errstate(divide="ignore", invalid="ignore"):
            inverse_det = 1.0 / np.where(self.bad[fr, vertices], 1.0, det)
            delta = [_combined(cofactors, offset, j) * inverse_det - base[j] for j in range(3)]
        _zero_short(delta, self.zero_squared)
        store(self.positions, fr, vertices, *delta)
        if self.normals is None:
            return
        if b is not None:
            rows = tuple((b[3 * i], b[3 * i + 1], b[3 * i + 2]) for i in range(3))
            cofactors, det = cofactor_rows(*rows)
            self.bad_normal[fr, vertices] = _ill_conditioned(rows, det)
        else:
            self.bad_normal[fr, vertices] = self.bad[fr, vertices]
        wanted = vertex_components(self.posed_normals, fr, vertices)
        sign = np.sign(det)  # normalize(B^-1 n*) without the division: only the determinant's sign matters
        unit = normalized(*(_combined(cofactors, wanted, j) * sign for j in range(3)))
        base = vertex_components(self.base_normals, fr, vertices)
        delta = [unit[j] - base[j] for j in range(3)]
        _zero_short(delta, ZERO_NORMAL_DELTA**2)
        store(self.normals, fr, vertices, *delta)

    def bad_positions(self, single: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.nonzero(self.bad & ~single)

    def bad_normals(self, single: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.nonzero(self.bad_normal & ~single)


def _combined(cofactors, v, j: int) -> np.ndarray:
    """Component ``j`` of ``sum_i v_i c_i`` (``c_i`` the cofactor rows): ``det(A) A^-1 v``."""
    return cofactors[0][j] * v[0] + cofactors[1][j] * v[1] + cofactors[2][j] * v[2]


def _ill_conditioned(rows, det: np.ndarray) -> np.ndarray:
    """``|det A| < 1e-9 (|A|_F / sqrt 3)^3``, squared on both sides (no square roots)."""
    frobenius = sum(r[k] * r[k] for r in rows for k in range(3))
    return det * det < ILL_CONDITIONED**2 * (frobenius / 3.0) ** 3


def _zero_short(delta: list[np.ndarray], squared: float) -> None:
    """Set the vectors (given by their component arrays) shorter than ``sqrt(squared)`` to zero, in place."""
    short = delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2] < squared
    for component in delta:
        component[short] = 0.0


class _Fallback:
    """The pseudo-inverse for the few ill-conditioned vertex-frames, on either path."""

    def __init__(self, primitive, posed, skin_mats, joints, weights, size: float, own_normal_matrices: bool):
        self.primitive, self.posed, self.skin_mats = primitive, posed, skin_mats
        self.joints, self.weights, self.size = joints, weights, size
        self.own_normal_matrices = own_normal_matrices

    def positions(self, out: np.ndarray, f_idx: np.ndarray, v_idx: np.ndarray) -> None:
        """Overwrite ``out[f_idx, v_idx]`` with the least-squares deltas."""
        if not len(f_idx):
            return
        blended = self._blended(self.skin_mats[..., :3, :], f_idx, v_idx)
        posed = np.asarray(self.posed.deformed.positions, np.float64)[f_idx, v_idx]
        delta = np.einsum("bij,bj->bi", np.linalg.pinv(blended[..., :3]), posed - blended[..., 3])
        delta -= np.asarray(self.primitive.positions, np.float64)[v_idx]
        delta[np.einsum("bi,bi->b", delta, delta) < (ZERO_DELTA * self.size) ** 2] = 0.0
        out[f_idx, v_idx] = delta

    def normals(self, out: np.ndarray, f_idx: np.ndarray, v_idx: np.ndarray) -> None:
        """Overwrite ``out[f_idx, v_idx]`` with the normal deltas through the pseudo-inverse of ``B``."""
        if not len(f_idx):
            return
        if self.own_normal_matrices:
            frames, joint_count = self.skin_mats.shape[:2]
            per_joint = joint_normal_matrices(self.skin_mats).transpose(1, 2, 0).reshape(frames, joint_count, 3, 3)
        else:
            per_joint = self.skin_mats[..., :3, :3]
        blended = self._blended(per_joint, f_idx, v_idx)
        wanted = np.einsum("bij,bj->bi", np.linalg.pinv(blended), np.asarray(self.posed.deformed.normals)[f_idx, v_idx])
        wanted /= np.maximum(np.sqrt(np.einsum("bi,bi->b", wanted, wanted)), 1e-30)[:, None]
        delta = wanted - np.asarray(self.primitive.normals, np.float64)[v_idx]
        delta[np.einsum("bi,bi->b", delta, delta) < ZERO_NORMAL_DELTA**2] = 0.0
        out[f_idx, v_idx] = delta

    def _blended(self, per_joint: np.ndarray, f_idx: np.ndarray, v_idx: np.ndarray) -> np.ndarray:
        """``(F, J, a, b)`` per-joint matrices -> ``(S, a, b)`` blended for the vertex-frames ``(f_idx, v_idx)``."""
        return np.einsum("bk,bkij->bij", self.weights[v_idx], per_joint[f_idx[:, None], self.joints[v_idx]])


def _corrective_compiled(primitive: Primitive, posed: PosedPrimitive, size: float):
    """:func:`corrective_deltas` in one pass over the vertices; the few ill-conditioned vertex-frames get the
    pseudo-inverse here, and with rotations only the normals share the positions' inverse, as on the numpy path."""
    kernels = accel.kernels()
    joints = np.ascontiguousarray(primitive.joints, dtype=np.int64)
    weights = np.ascontiguousarray(primitive.weights, dtype=np.float64)
    skin_mats = np.asarray(posed.skin_matrices, dtype=np.float64)
    frames, joint_count = skin_mats.shape[:2]
    n = len(joints)
    with_normals = primitive.normals is not None and posed.deformed.normals is not None
    rows = np.ascontiguousarray(skin_mats[:, :, :3, :].reshape(frames, joint_count, 12))
    shared_inverse = with_normals and all_rotations(skin_mats)
    normal_rows = (
        np.ascontiguousarray(joint_normal_matrices(skin_mats).transpose(1, 2, 0))
        if with_normals and not shared_inverse
        else np.zeros((0, 0, 9))
    )
    base = np.ascontiguousarray(primitive.positions, dtype=np.float64)
    base_normals = np.ascontiguousarray(primitive.normals, dtype=np.float64) if with_normals else np.zeros((0, 3))
    posed_p = np.ascontiguousarray(posed.deformed.positions, dtype=np.float64)
    posed_n = np.ascontiguousarray(posed.deformed.normals, dtype=np.float64) if with_normals else np.zeros((0, 0, 3))
    out_p = np.empty((frames, n, 3), np.float32)
    out_n = np.empty((frames, n, 3), np.float32) if with_normals else np.zeros((0, 0, 3), np.float32)
    bad = np.empty((frames, n, 2), bool)
    kernels.run(
        kernels.corrective_kernel,
        n,
        joints,
        weights,
        rows,
        normal_rows,
        base,
        base_normals,
        posed_p,
        posed_n,
        ZERO_DELTA * size,
        ILL_CONDITIONED,
        shared_inverse,
        out_p,
        out_n,
        bad,
    )
    if not bad.any():  # the usual case: one pass over the flags instead of two searches through them
        return out_p, (out_n if with_normals else None), 0
    single = (weights > 0).sum(axis=1) <= 1
    fallback = _Fallback(primitive, posed, skin_mats, joints, weights, size, own_normal_matrices=not shared_inverse)
    fallback.positions(out_p, *np.nonzero(bad[..., 0] & ~single))
    if with_normals:
        fallback.normals(out_n, *np.nonzero(bad[..., 1] & ~single))
    return out_p, (out_n if with_normals else None), int(bad[..., 0].sum())
