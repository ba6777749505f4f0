"""Bulge compensation past the paper's limits (method ``dqs-bcx``); docs/compensation-beyond.md has the model,
its measurements and what was tried and dropped.

``dqs-bc`` (:mod:`dqtool.skinning.compensation`) stays the paper-exact method; ``dqs-bcx`` adds, per vertex and
frame, after DQS:

1. **Soft rigid groups.**  Each influence is linked to its nearest influencing ancestor among the vertex's own
   influences.  A link's membership ``m = 1 - smoothstep((θ - θ_lo) / (θ_hi - θ_lo))`` comes from the angle ``θ``
   of the relative rotation of the two skinning transforms in that frame (1 below ``θ_lo``, 0 above ``θ_hi``).
   Every combination ``c`` of merged/unmerged links is a grouping: merged influences form one group with their
   weights summed, represented (limb direction, sign rule, rotation) by its member nearest the root.  The offset
   is the expectation ``Σ_c P_c · offset_c`` with ``P_c = Π m (merged) · Π (1 - m) (not merged)``: each
   ``offset_c`` is ``dqs-bc``'s step on the grouped influences, so the result is continuous through any switch
   and depends on the frame alone (never on how frames are batched).
2. **Swing-twist.**  For a group pair, parent ``P`` and child ``C`` by the depth order, ``R = q_C · conj(q_P)``
   splits as ``R = T · S`` with ``T`` a twist about the child's posed limb direction ``d_C`` and ``S`` the swing
   (axis perpendicular to ``d_C``).  The paper's ``v_axis`` and angle factor use ``S`` instead of ``R``; and, where
   ``P`` is an ancestor of ``C``, a correction replaces DQS's blend of the whole relative rotation by the product
   of the blended swing and the blended twist:
   ``Δ = [n(S, t) · n(T', t) - n(R, t)] · A_P (p - j_C)``, ``t = W_C / (W_P + W_C)``, ``n(q, t) =
   normalize((1 - t) + t q)`` (DQS's own blend of two rotations), ``T' = conj(S) T S`` (the same twist about the
   parent-carried axis), ``A_P`` the 3x3 of the parent's skinning matrix, ``p`` the bind-space vertex, ``j_C`` the
   child joint in bind space.  ``Δ`` is scaled by ``(W1 + W2) (1 - W3 / W2) s`` like the paper's length.
   Without twist ``Δ = 0`` and ``S = R``.

With every group a singleton (no two influences within ``θ_lo`` of each other) and no twist, the offsets are
``dqs-bc``'s (to rounding).  At rest every offset is zero; ``strength = 0`` is plain :func:`dqs`.  Normals and
tangents are the DQS ones, as in ``dqs-bc``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import UsageError
from ..mathx import quat
from ..model import hierarchy_depth
from .base import Deformed, Param, SkinningJob, check_job, check_options, job_influences
from .compensation import (
    AXIS_EPSILON,
    COMPENSATION_PARAMS,
    bend_offsets,
    check_rig,
    checked_strength,
    depth_order_rank,
    job_radii,
    limb_directions,
    polynomial_coefficients,
    ranked_influences,
    resolved_axis,
    uncompensated,
    vertex_factors,
)
from .dqs import dqs, joint_dual_quaternions
from .limbs import parse_axis

GROUP_LOW = 2.0
"""Degrees of relative rotation below which two linked influences count as one rigid group."""
GROUP_HIGH = 6.0
"""Degrees above which they are separate; between the two the membership is a smoothstep."""


def smoothstep(t: np.ndarray) -> np.ndarray:
    """``3t² - 2t³`` of ``t`` clipped to [0, 1]."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def membership(angle_deg: np.ndarray, low: float, high: float) -> np.ndarray:
    """Rigid-group membership from a relative rotation angle: 1 at or below ``low``, 0 above ``high``, smooth in
    between (a hard step at ``low`` when ``high <= low``)."""
    if high > low:
        return 1.0 - smoothstep((angle_deg - low) / (high - low))
    return (angle_deg <= low).astype(np.float64)


def sorted_influences(joints: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(N, K)`` joints and weights with a joint listed twice merged, sorted by weight (ties: lower joint first),
    the order :func:`ranked_influences` ranks in."""
    joints = np.asarray(joints, dtype=np.int64)
    weights = np.array(weights, dtype=np.float64)
    k = joints.shape[1]
    for a in range(k):
        for b in range(a + 1, k):
            same = (joints[:, a] == joints[:, b]) & (weights[:, b] != 0)
            weights[same, a] += weights[same, b]
            weights[same, b] = 0.0
    order = np.lexsort((joints, -weights), axis=-1)
    return np.take_along_axis(joints, order, axis=1), np.take_along_axis(weights, order, axis=1)


def ancestor_table(parents: np.ndarray) -> np.ndarray:
    """``(J, J)`` bool: ``[a, b]`` is True when joint ``b`` is a proper ancestor of joint ``a``."""
    count = len(parents)
    table = np.zeros((count, count), dtype=bool)
    current = parents.copy()
    for _ in range(count):
        has = current >= 0
        if not has.any():
            break
        table[np.flatnonzero(has), current[has]] = True
        current = np.where(has, parents[np.maximum(current, 0)], -1)
    return table


def rotation_angle(q: np.ndarray) -> np.ndarray:
    """Angle in radians of unit quaternions ``(..., 4)`` (either sign)."""
    return 2.0 * np.arccos(np.clip(np.abs(q[..., 3]), 0.0, 1.0))


def blend_from_identity(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``normalize((1 - t)·1 + t·q)`` for ``q`` ``(..., 4)`` with ``w >= 0`` and ``t`` ``(...)``: DQS's blend of
    the identity and ``q`` with weights ``1 - t`` and ``t``."""
    out = q * t[..., None]
    out[..., 3] += 1.0 - t
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def swing_twist(relative: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split ``relative = twist · swing`` with the twist about ``direction`` (unit, ``(..., 3)``).

    Returns:
        (swing, twist about ``direction``, the same twist about ``conj(swing)·direction`` so that
        ``relative = swing · twist_before``), all ``(..., 4)`` with ``w >= 0``.
    """
    along = np.sum(relative[..., :3] * direction, axis=-1, keepdims=True)
    twist = quat.normalize(np.concatenate([along * direction, relative[..., 3:]], axis=-1))
    swing = quat.multiply(quat.conjugate(twist), relative)
    before = quat.multiply(quat.multiply(quat.conjugate(swing), twist), swing)
    signs = [np.where(q[..., 3:] < 0, -1.0, 1.0) for q in (swing, twist, before)]
    return swing * signs[0], twist * signs[1], before * signs[2]


class PairFrames:
    """What the offsets of each group pair need, per frame.

    Args:
        job: the job; split: ``joint_dual_quaternions(job.skin_matrices)``.
        first, second: ``(P,)`` int64 top and second group representatives of each pair.
        rank: ``(J,)`` depth-order rank; ancestors: :func:`ancestor_table`; axis: ``(3,)`` local limb axis.
        twist: use the swing-twist split (else the paper's ``RQ`` and no correction).

    Attributes:
        offset: ``(F, P, 3)`` the paper's ``v_off · min(1, 2 sqrt(1 - w))`` (with the swing's axis and ``w``).
        relative, swing, twist: ``(F, P, 4)`` ``q_C conj(q_P)``, its swing, its twist about the parent-carried axis.
        corrected: ``(F, P)`` bool, pairs that get the swing-twist correction (lineal, twisted).
        linear: ``(F, P, 3, 3)`` the parent's skinning 3x3; joint_bind: ``(F, P, 3)`` child joint in bind space.
    """

    def __init__(
        self,
        job: SkinningJob,
        split,
        first: np.ndarray,
        second: np.ndarray,
        rank: np.ndarray,
        ancestors: np.ndarray,
        axis: np.ndarray,
        twist: bool,
    ):
        rotations = split[0][..., :4]
        directions = limb_directions(job.joint_globals, axis)
        deeper = rank[first] > rank[second]
        child = np.where(deeper, first, second)
        parent = np.where(deeper, second, first)
        distinct = (first != second)[None, :, None]
        relative = quat.multiply(rotations[:, child], quat.conjugate(rotations[:, parent]))
        relative *= np.where(relative[..., 3:] < 0, -1.0, 1.0)
        if twist:
            swing, _, before = swing_twist(relative, directions[:, child])
        else:
            swing, before = relative, np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), relative.shape)
        self.relative, self.swing, self.twist = relative, swing, before
        lineal = ancestors[child, parent] & (first != second)
        self.corrected = (np.linalg.norm(before[..., :3], axis=-1) > AXIS_EPSILON) & lineal[None]

        offset, active = bend_offsets(swing, directions, first, second, rank)
        self.offset = np.where(active & distinct, offset, 0.0)

        matrices = np.asarray(job.skin_matrices, dtype=np.float64)
        self.linear = matrices[:, parent][..., :3, :3]
        inverse = np.linalg.inv(matrices[:, child])
        joint_posed = np.asarray(job.joint_globals, dtype=np.float64)[:, child][..., :3, 3]
        self.joint_bind = np.einsum("fpab,fpb->fpa", inverse[..., :3, :3], joint_posed) + inverse[..., :3, 3]


class GroupedCompensation:
    """The ``dqs-bcx`` offsets of one job, ready to be added block by block (the ``offsets`` hook of
    :func:`dqtool.skinning.dqs.dqs`).

    Args:
        job: the job.
        strength, polynomial, axis: as ``dqs-bc``.
        group_low, group_high: the membership's angles in degrees (:func:`membership`).
        twist: the swing-twist split and correction on (True) or off.
        split: ``joint_dual_quaternions(job.skin_matrices)`` when the caller has it.
    """

    def __init__(
        self,
        job: SkinningJob,
        strength: float = 1.0,
        polynomial: str | tuple[float, float] = "paper",
        axis: str = "+y",
        group_low: float = GROUP_LOW,
        group_high: float = GROUP_HIGH,
        twist: bool = True,
        split=None,
    ):
        coefficients = polynomial_coefficients(polynomial)
        joints, weights = job_influences(job)
        check_rig(job)
        strength = float(strength)
        radii = job_radii(job, joints, weights, axis)
        split = joint_dual_quaternions(job.skin_matrices) if split is None else split
        rotations = split[0][..., :4]
        joint_count = job.skin_matrices.shape[1]
        parents = np.asarray(job.joint_parents, dtype=np.int64)
        rank = depth_order_rank(parents)
        depth = hierarchy_depth(parents)
        ancestors = ancestor_table(parents)
        self.job = job
        self.twist = bool(twist)

        # each influence's link: its nearest influencing ancestor among the vertex's influences
        sj, sw = sorted_influences(joints, weights)
        n, k = sj.shape
        link = np.full((n, k), -1, dtype=np.int64)
        link_depth = np.full((n, k), -1, dtype=np.int64)
        for a in range(k):
            for b in range(k):
                if a != b:
                    ok = (
                        (sw[:, a] > 0)
                        & (sw[:, b] > 0)
                        & ancestors[sj[:, a], sj[:, b]]
                        & (depth[sj[:, b]] > link_depth[:, a])
                    )
                    link[ok, a] = b
                    link_depth[ok, a] = depth[sj[ok, b]]
        has_link = link >= 0
        codes = sj * joint_count + np.take_along_axis(sj, np.maximum(link, 0), axis=1)
        link_codes, inverse = np.unique(codes[has_link], return_inverse=True)
        self.link_of = np.full((n, k), len(link_codes), dtype=np.int64)  # the last column: no link, m = 0
        self.link_of[has_link] = inverse
        below, above = np.divmod(link_codes, joint_count)
        relative = quat.multiply(rotations[:, below], quat.conjugate(rotations[:, above]))
        member = membership(np.degrees(rotation_angle(relative)), float(group_low), float(group_high))
        self.member = np.concatenate([member, np.zeros((len(member), 1))], axis=1)  # (F, L + 1)

        # every grouping (merged links) a vertex can have, with its static per-vertex factors
        self.groupings = []
        slots = np.arange(k)
        all_pairs = []
        for mask in range(1 << k):
            merged = np.array([(mask >> s) & 1 for s in range(k)], dtype=bool)
            candidates = np.flatnonzero(np.all(~merged[None, :] | has_link, axis=1))
            if not len(candidates):
                continue
            cj, cw, clink = sj[candidates], sw[candidates], link[candidates]
            root = np.tile(slots, (len(candidates), 1))
            for _ in range(k):
                up = np.take_along_axis(clink, root, axis=1)
                root = np.where(merged[root] & (up >= 0), up, root)
            group_weights = np.zeros((len(candidates), k))
            for s in range(k):
                group_weights += np.where(root[:, s : s + 1] == slots[None, :], cw[:, s : s + 1], 0.0)
            group_weights = np.where(root == slots[None, :], group_weights, 0.0)
            g1, g2, w1, w2, w3 = ranked_influences(cj, group_weights)
            factor = vertex_factors(w1, w2, w3, radii[candidates], coefficients, strength)
            active = (w2 > 0) & (g1 != g2)
            safe = np.where(active, w2, 1.0)
            confidence = np.where(active, (w1 + w2) * (1.0 - w3 / safe) * strength, 0.0)
            share = np.where(rank[g1] > rank[g2], w1, w2) / np.where(active, w1 + safe, 1.0)
            keep = np.flatnonzero(active & ((factor != 0) | (confidence != 0)))
            if not len(keep):
                continue
            where = np.full(n, -1, dtype=np.int64)
            where[candidates[keep]] = np.arange(len(keep))
            self.groupings.append(
                {
                    "merged": merged,
                    "where": where,
                    "vertices": candidates[keep],
                    "factor": factor[keep],
                    "confidence": confidence[keep],
                    "share": share[keep],
                    "pair": g1[keep] * joint_count + g2[keep],
                }
            )
            all_pairs.append(g1[keep] * joint_count + g2[keep])
        pairs = np.unique(np.concatenate(all_pairs)) if all_pairs else np.zeros(0, dtype=np.int64)
        for grouping in self.groupings:
            grouping["pair"] = np.searchsorted(pairs, grouping["pair"])
        first, second = np.divmod(pairs, joint_count)
        self.pairs = PairFrames(job, split, first, second, rank, ancestors, parse_axis(axis), self.twist)
        self.compensated = np.zeros(n, dtype=bool)
        for grouping in self.groupings:
            self.compensated[grouping["vertices"]] = True
        self.max_offset = 0.0

    def __call__(self, frames: slice, vertices: np.ndarray | slice) -> np.ndarray:
        """``(3, F, n)`` float64 offsets of the given frames and vertices."""
        vertex_ids = np.arange(len(self.compensated))[vertices]
        member = self.member[frames]
        out = np.zeros((member.shape[0], len(vertex_ids), 3))
        positions = np.asarray(self.job.positions, dtype=np.float64)
        pairs = self.pairs
        for grouping in self.groupings:
            local = grouping["where"][vertex_ids]
            inside = np.flatnonzero(local >= 0)
            if not len(inside):
                continue
            entry = local[inside]
            links = self.link_of[vertex_ids[inside]]
            probability = np.ones((member.shape[0], len(inside)))
            for s, merged in enumerate(grouping["merged"]):
                m = member[:, links[:, s]]
                probability *= m if merged else 1.0 - m
            live = probability.any(axis=0)
            if not live.all():
                if not live.any():
                    continue
                inside, entry, probability = inside[live], entry[live], probability[:, live]
            pair = grouping["pair"][entry]
            term = pairs.offset[frames][:, pair] * (probability * grouping["factor"][entry])[..., None]
            if self.twist:
                corrected = pairs.corrected[frames][:, pair]
                if corrected.any():
                    p = (
                        positions[vertex_ids[inside]]
                        if positions.ndim == 2
                        else positions[frames][:, vertex_ids[inside]]
                    )
                    arm = np.einsum(
                        "fnab,fnb->fna", pairs.linear[frames][:, pair], p - pairs.joint_bind[frames][:, pair]
                    )
                    t = np.broadcast_to(grouping["share"][entry], probability.shape)
                    dqs_blend = blend_from_identity(pairs.relative[frames][:, pair], t)
                    factored = quat.multiply(
                        blend_from_identity(pairs.swing[frames][:, pair], t),
                        blend_from_identity(pairs.twist[frames][:, pair], t),
                    )
                    delta = quat.rotate(factored, arm) - quat.rotate(dqs_blend, arm)
                    weight = np.where(corrected, probability * grouping["confidence"][entry], 0.0)
                    term += delta * weight[..., None]
            out[:, inside] += term
        if out.size:
            self.max_offset = max(self.max_offset, float(np.sqrt((out**2).sum(axis=-1)).max()))
        return np.ascontiguousarray(out.transpose(2, 0, 1))

    def stats(self) -> dict[str, Any]:
        """``compensated_vertices`` (a grouping with a non-zero factor) and ``max_offset`` (largest offset length
        added, world units)."""
        return {"compensated_vertices": int(self.compensated.sum()), "max_offset": self.max_offset}


def dqs_bcx(
    job: SkinningJob,
    strength: float = 1.0,
    polynomial: str | tuple[float, float] = "paper",
    axis: str = "+y",
    group_low: float = GROUP_LOW,
    group_high: float = GROUP_HIGH,
    twist: bool = True,
) -> Deformed:
    """DQS plus the extended compensation; ``strength == 0`` returns plain :func:`dqs` untouched.

    Returns:
        Deformed with ``(F, N, 3)`` float64 arrays; normals and tangents are the DQS ones; stats as
        :meth:`GroupedCompensation.stats` plus the limb axis used (as :func:`dqtool.skinning.compensation.dqs_bc`).
    """
    axis, axis_stats = resolved_axis(job, axis)
    if strength == 0:
        return uncompensated(job, axis_stats)
    check_job(job)
    split = joint_dual_quaternions(job.skin_matrices)
    compensation = GroupedCompensation(job, strength, polynomial, axis, group_low, group_high, twist, split)
    deformed = dqs(job, offsets=compensation, split=split)
    deformed.stats = {**compensation.stats(), **axis_stats}
    return deformed


def parse_switch(text: str) -> bool:
    """Param parser: ``on``/``off`` (also true/false, yes/no, 1/0) -> bool."""
    if isinstance(text, bool):
        return text
    value = str(text).strip().lower()
    if value in ("on", "true", "yes", "1"):
        return True
    if value in ("off", "false", "no", "0"):
        return False
    raise ValueError(f"expected on or off, got {text!r}")


def parse_angle(text: str) -> float:
    """Param parser: a finite, non-negative angle in degrees."""
    value = float(text)
    if not np.isfinite(value) or value < 0:
        raise ValueError(f"angle must be finite and >= 0 degrees, got {text!r}")
    return value


class ExtendedCompensatedDqs:
    """The ``dqs-bcx`` method."""

    name = "dqs-bcx"
    description = (
        "dqs-bc extended past the paper's limits: soft rigid groups of bones and a swing-twist "
        "aware offset (docs/compensation-beyond.md)."
    )
    params = (
        *COMPENSATION_PARAMS,
        Param(
            "group_low",
            GROUP_LOW,
            "degrees of relative rotation below which a bone and its nearest weighted "
            "ancestor move as one rigid group (weights summed)",
            parse_angle,
        ),
        Param(
            "group_high",
            GROUP_HIGH,
            "degrees above which they are separate bones (smooth in between; equal to group_low for a hard switch)",
            parse_angle,
        ),
        Param(
            "twist",
            "on",
            "on: swing-twist split of the relative rotation (bend offset from the swing, "
            "DQS's blend of the twist corrected); off: the paper's RQ",
            parse_switch,
        ),
    )

    def deform(self, job: SkinningJob, **options: Any) -> Deformed:
        values = check_options(self, options)
        strength = checked_strength(self.name, values)
        try:
            low, high = parse_angle(values["group_low"]), parse_angle(values["group_high"])
            twist = parse_switch(values["twist"])
        except (TypeError, ValueError) as error:
            raise UsageError(f"dqs-bcx: {error}") from None
        return dqs_bcx(job, strength, values["polynomial"], values["axis"], low, high, twist)
