"""``validate --fix``: the repairs a tool can make without changing the deformation, and the pose change of those
that do.

- **joint order** (DQ001, DQ002): every skin's joints into depth order (or parents-first), as ``dqtool reorder``
  does: inverse bind matrices and ``JOINTS_n`` follow, every pose is kept.
- **weight sums** (DQ004): a vertex whose weights sum to within :data:`RENORMALISE_TOLERANCE` of 1 (but further
  than DQ004's 0.001) is renormalised.  On a rigid skin DQS and dqs-bc normalise the blend, so they do not move;
  linear skinning moves such a vertex by its sum's error times its distance from the origin, and DQS too where a
  joint carries a scale (its two-phase blend ``Σ w S`` sums the weights): measured and reported.
- **zero weights** (DQ008's warning, DQ009): influences of weight zero that name no joint of the skin point at
  joint 0, and, where every vertex has room, the trailing groups of four influences that hold only zeros are
  dropped (the weighted influences move forward, in their order).  Every pose is kept.
- **influence limit** (``max_influences``): each vertex keeps its ``N`` largest weights (ties: the earlier slot),
  renormalised.  This changes poses; the largest change per method is measured and reported.
- **limb axis** (DQ003, only when asked: ``align_axis``): the joint frames are turned as ``dqtool align`` turns
  them.  Skinning matrices are kept, so lbs and dqs poses are; dqs-bc reads the frames, and its change is
  reported.

Each repair is a :class:`Change` naming the rule it answers.  :func:`fix_asset` measures the largest vertex move
of ``lbs``, ``dqs`` and ``dqs-bc`` between the input and the result, at rest and at every key time of every
animation, relative to the model size (:func:`pose_change`).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import UsageError
from ..model import Asset, Primitive, model_size
from .reorder import permute_joints, plan_reorder
from .rules import DEFAULT_TOLERANCE_DEG
from .rules.weights import NO_WEIGHT, WEIGHT_SUM_TOLERANCE

# DQ004's --fix renormalises a vertex whose weight sum is off 1 by at most this much: 8-bit normalised weights
# round to within 0.008 of 1; further off, the weights are wrong, not rounded, and are left for the DCC tool.
RENORMALISE_TOLERANCE = 0.01
# The methods whose poses --fix compares before and after.
POSE_METHODS = ("lbs", "dqs", "dqs-bc")
INFLUENCE_GROUP = 4  # JOINTS_n / WEIGHTS_n hold four influences each


@dataclass(frozen=True)
class Change:
    """One repair: the rule it answers, a one-line message naming what changed, and its figures."""

    code: str
    message: str
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class FixResult:
    """What :func:`fix_asset` did.

    Attributes:
        asset: the repaired copy (the input is not changed).
        changes: one :class:`Change` per repair, by rule.
        not_fixed: one line per repair that could not be made (why).
        pose_change: per method of :data:`POSE_METHODS`, the largest vertex move between input and result over
            rest and every key time, as a share of the model size; empty when nothing changed or not measured.
    """

    asset: Asset
    changes: list[Change]
    not_fixed: list[str] = field(default_factory=list)
    pose_change: dict[str, float] = field(default_factory=dict)

    @property
    def changed(self) -> bool:
        return bool(self.changes)


def fix_asset(
    asset: Asset,
    order: str = "depth",
    max_influences: int | None = None,
    measure: bool = True,
    align_axis: str | None = None,
    tolerance_deg: float = DEFAULT_TOLERANCE_DEG,
) -> FixResult:
    """A repaired copy of ``asset`` and what was repaired (see the module docstring).

    Args:
        order: ``depth`` or ``parents-first``: the joint order to put the skins in.
        max_influences: keep at most this many influences per vertex (None: as many as there are).
        measure: compare the poses of input and result (:func:`pose_change`).
        align_axis: also turn the joint frames so this axis (``auto``: the one detected) runs along each limb,
            as ``dqtool align`` does (DQ003; only when the configuration lists DQ003 as ``fixable``).
        tolerance_deg: DQ003's tolerance, for ``align_axis``.

    Raises:
        UsageError: ``max_influences`` below 1.
    """
    if max_influences is not None and (isinstance(max_influences, bool) or int(max_influences) < 1):
        raise UsageError(f"--max-influences must be 1 or more, got {max_influences!r}")
    changes: list[Change] = []
    not_fixed: list[str] = []
    out = asset if align_axis is None else _fix_axis(asset, align_axis, tolerance_deg, changes, not_fixed)
    out = _fix_order(out, order, changes, not_fixed)
    if out is asset:
        out = copy.deepcopy(asset)
    for (mesh_index, p), joint_count in _skinned_meshes(out).items():
        mesh = out.meshes[mesh_index]
        label = f"mesh {mesh_index}{f' {mesh.name!r}' if mesh.name else ''} primitive {p}"
        changes += _fix_weights(mesh.primitives[p], label, max_influences, joint_count)
    result = FixResult(out, changes, not_fixed)
    if measure and changes:
        result.pose_change = pose_change(asset, out)
    return result


def _fix_axis(asset: Asset, axis: str, tolerance_deg: float, changes: list[Change], not_fixed: list[str]) -> Asset:
    """``asset`` with its joint frames turned so ``axis`` runs along each limb (itself when none needs to turn)."""
    from .align import joint_corrections, reorient
    from .rules import ValidationContext
    from .validate import detect_axis

    if axis == "auto":
        axis, _ = detect_axis(ValidationContext(asset, tolerance_deg=tolerance_deg))
    try:
        corrections = joint_corrections(asset, axis, tolerance_deg)
        turned = int((np.abs(corrections[:, 3]) < 1.0 - 1e-15).sum())
        if not turned:
            return asset
        out = reorient(asset, corrections)
    except UsageError as error:
        not_fixed.append(f"DQ003: {error.message}")
        return asset
    message = f"{turned} joint frames turned so that {axis} runs along the limb"
    changes.append(Change("DQ003", message, {"axis": axis, "turned": turned}))
    return out


def _fix_order(asset: Asset, order: str, changes: list[Change], not_fixed: list[str]) -> Asset:
    """``asset`` with its skins in ``order`` (itself when they already are), the moves recorded in ``changes``."""
    plans = plan_reorder(asset, order)
    moved = [int(np.count_nonzero(p != np.arange(len(p)))) for p in plans]
    if not any(moved):
        return asset
    try:
        out = permute_joints(asset, plans)
    except UsageError as error:
        not_fixed.append(f"DQ001/DQ002: {error.message}")
        return asset
    code = "DQ001" if order == "depth" else "DQ002"
    for s, count in enumerate(moved):
        if count:
            changes.append(
                Change(
                    code,
                    f"skin {s}: {count} of {len(plans[s])} joints moved into {order} order (inverse bind matrices "
                    f"and JOINTS_n follow)",
                    {"skin": s, "moved": count, "joints": len(plans[s]), "new_to_old": plans[s].tolist()},
                )
            )
    return out


def _skinned_meshes(asset: Asset) -> dict[tuple[int, int], int]:
    """``{(mesh, primitive): joints}`` for every primitive with weights that a skin draws: the fewest joints among
    the skins drawing it (what its ``JOINTS_n`` indices must stay below)."""
    out: dict[tuple[int, int], int] = {}
    for instance in asset.skinned_instances():
        if not 0 <= instance.skin < len(asset.skins) or not 0 <= instance.mesh < len(asset.meshes):
            continue
        count = len(asset.skins[instance.skin].joints)
        for p, primitive in enumerate(asset.meshes[instance.mesh].primitives):
            if primitive.joints is not None and primitive.weights is not None:
                out[(instance.mesh, p)] = min(out.get((instance.mesh, p), count), count)
    return out


def _fix_weights(primitive: Primitive, label: str, max_influences: int | None, joint_count: int) -> list[Change]:
    """Renormalise, limit and compact the primitive's weights in place; the changes made."""
    joints = np.asarray(primitive.joints).copy()
    weights = np.asarray(primitive.weights, dtype=np.float64).copy()
    changes = []
    renormalised = renormalisable(weights)
    if renormalised.any():
        error = np.abs(weights[renormalised].sum(axis=1) - 1.0)
        weights[renormalised] /= weights[renormalised].sum(axis=1, keepdims=True)
        changes.append(
            Change(
                "DQ004",
                f"{label}: {int(renormalised.sum())} vertices renormalised (their sums were off 1 by up to "
                f"{error.max():.4f}, within {RENORMALISE_TOLERANCE:g})",
                {"vertices": int(renormalised.sum()), "max_sum_error": float(error.max())},
            )
        )
    if max_influences is not None:
        limited, dropped = limit_influences(weights, max_influences)
        if limited.any():
            changes.append(
                Change(
                    "DQ009",
                    f"{label}: {int(limited.sum())} vertices limited to {max_influences} influences and renormalised "
                    f"(largest weight dropped: {dropped:.4f})",
                    {"vertices": int(limited.sum()), "max_influences": max_influences, "max_dropped_weight": dropped},
                )
            )
    joints, weights, cleared, removed = drop_zero_weights(joints, weights, joint_count)
    if cleared:
        changes.append(
            Change(
                "DQ008",
                f"{label}: {cleared} zero-weight influences named joints outside the skin's {joint_count}; they "
                f"name joint 0 now",
                {"cleared": cleared, "joints": joint_count},
            )
        )
    if removed:
        changes.append(
            Change(
                "DQ009",
                f"{label}: {removed // INFLUENCE_GROUP} set(s) of JOINTS_n/WEIGHTS_n holding only zero weights "
                f"removed ({weights.shape[1]} influences per vertex now)",
                {"columns_removed": removed, "influences": int(weights.shape[1])},
            )
        )
    if changes:
        primitive.joints = joints.astype(np.asarray(primitive.joints).dtype)
        primitive.weights = weights.astype(np.asarray(primitive.weights).dtype)
    return changes


def renormalisable(weights: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: rows of ``weights (N, K)`` that DQ004 reports and ``--fix`` renormalises: off 1 by more than
    DQ004's tolerance and at most :data:`RENORMALISE_TOLERANCE`, with weight and no negative weight."""
    total = weights.sum(axis=1)
    off = np.abs(total - 1.0)
    return (off > WEIGHT_SUM_TOLERANCE) & (off <= RENORMALISE_TOLERANCE) & (total > NO_WEIGHT) & (weights >= 0).all(1)


def limit_influences(weights: np.ndarray, count: int) -> tuple[np.ndarray, float]:
    """Keep each row's ``count`` largest weights of ``weights (N, K)`` (ties: the earlier slot), renormalised, in
    place.

    Returns:
        ``(limited (N,) bool, the largest weight dropped)``.
    """
    if weights.shape[1] <= count:
        return np.zeros(len(weights), dtype=bool), 0.0
    rank = np.empty_like(weights, dtype=np.int64)
    order = np.argsort(-weights, axis=1, kind="stable")
    np.put_along_axis(rank, order, np.arange(weights.shape[1])[None, :].repeat(len(weights), 0), axis=1)
    drop = (rank >= count) & (weights != 0)
    limited = drop.any(axis=1)
    largest = float(np.abs(weights[drop]).max(initial=0.0))
    weights[drop] = 0.0
    total = weights[limited].sum(axis=1, keepdims=True)
    weights[limited] = np.divide(weights[limited], total, out=weights[limited], where=total > 0)
    return limited, largest


def drop_zero_weights(
    joints: np.ndarray, weights: np.ndarray, joint_count: int
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Zero-weight influences of ``joints``/``weights (N, K)`` naming no joint (outside ``0..joint_count-1``) point
    at joint 0; trailing groups of :data:`INFLUENCE_GROUP` columns are removed when every row's weighted
    influences fit in fewer (weighted influences move forward, in their order).

    Returns:
        ``(joints, weights, influences re-pointed, columns removed)``.
    """
    zero = weights == 0
    outside = zero & ((joints < 0) | (joints >= joint_count))
    cleared = int(np.count_nonzero(outside))
    joints = np.where(outside, 0, joints)
    used = int((~zero).sum(axis=1).max(initial=0))
    keep = max(INFLUENCE_GROUP, -(-used // INFLUENCE_GROUP) * INFLUENCE_GROUP)
    if keep >= weights.shape[1]:
        return joints, weights, cleared, 0
    order = np.argsort(zero, axis=1, kind="stable")  # weighted slots first, each group in its old order
    joints = np.take_along_axis(joints, order, axis=1)[:, :keep]
    weights = np.take_along_axis(weights, order, axis=1)[:, :keep]
    return joints, weights, cleared, len(order[0]) - keep if len(order) else 0


def pose_change(before: Asset, after: Asset, methods: tuple[str, ...] = POSE_METHODS) -> dict[str, float]:
    """Per method, the largest distance between a vertex of ``before`` and of ``after`` posed at rest and at
    every key time of every animation, as a share of ``before``'s model size.

    Both assets must have the same skinned primitives with the same vertices (``fix_asset`` keeps them).  A
    method that cannot pose the asset is left out.
    """
    from ..skinning.pipeline import pose_asset, skinned_primitives

    if not any(True for _ in skinned_primitives(before)):
        return {}
    size = model_size(before)
    out: dict[str, float] = {}
    for method in methods:
        worst = 0.0
        for index in [None, *range(len(before.animations))]:
            times = _key_times(before, index)
            first = pose_asset(before, method, index, times)
            second = pose_asset(after, method, index, times)
            for a, b in zip(first, second):
                difference = np.linalg.norm(a.deformed.positions - b.deformed.positions, axis=-1)
                worst = max(worst, float(difference.max(initial=0.0)))
        out[method] = worst / size
    return out


def _key_times(asset: Asset, index: int | None) -> np.ndarray:
    """``(T,)`` every key time of animation ``index`` (``[0]`` for the rest pose)."""
    if index is None or not asset.animations[index].channels:
        return np.zeros(1)
    return np.unique(np.concatenate([np.asarray(c.times, np.float64) for c in asset.animations[index].channels]))


def fix_lines(result: FixResult, source: str, verb: str = "fixed") -> list[str]:
    """What ``--fix`` says: one line per change (``SOURCE: fixed DQ001: ...``; ``verb`` "would fix" for
    ``--diff``), the repairs it could not make, and the largest pose change per method."""
    lines = [f"{source}: {verb} {c.code}: {c.message}" for c in result.changes]
    lines += [f"{source}: not fixed: {line}" for line in result.not_fixed]
    if not result.changes:
        lines.append(f"{source}: nothing to fix")
    elif result.pose_change:
        moves = ", ".join(f"{method} {share:.3g}" for method, share in result.pose_change.items())
        lines.append(f"{source}: largest pose change (share of the model size, rest and every key time): {moves}")
    return lines


def fix_dict(result: FixResult, output: str | None) -> dict[str, Any]:
    """The ``fixes`` object of ``--fix --format json``."""
    return {
        "output": output,
        "changes": [{"code": c.code, "message": c.message, "data": c.data} for c in result.changes],
        "not_fixed": result.not_fixed,
        "pose_change": result.pose_change,
    }
