"""The fit's deformation: each joint carries a scaling about its bone, blended over the mesh by the skin weights.

In a skin's bind space, joint ``j`` (bind position ``Q_j``) maps a point ``x`` (``d = x - Q_j``) to

    F_j(x) = Q'_j + s_j · u (u·d) + g_j(t) · (d - u (u·d))          along its bone u, t = u·d / L_j
    F_j(x) = Q'_j + σ_j · d                                       a joint without a measured bone

where ``Q'_j`` is the joint's new bind position, ``s_j`` the factor of its bone, ``g_j(t)`` the radial factor at
the fraction ``t`` along it (piecewise linear through the girths measured on the bone and on the bones before and
after it on the same chain, held constant past the last one; the global factor ``k`` on a bone with no girth), and
``σ_j`` the mean factor of the joint's segments.  A vertex moves to ``Σ w_k F_{j_k}(x)``: the skin weights are the
falloff, so neighbouring segments blend without a seam.  Normals, tangents and morph-target deltas go through the
blended linear part.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model import Asset, Primitive, levels
from .segments import Goal, SegmentPlan, chain_between


@dataclass
class Knots:
    """A bone's radial profile: ``values[goal]`` at fractions ``t`` (increasing) along the bone."""

    t: np.ndarray
    goal: np.ndarray


@dataclass
class SkinModel:
    """One skin's joints in bind space, as the deformation reads them.

    Attributes:
        bind: ``(J, 4, 4)`` float64 bind-pose joint transforms (inverse of the inverse bind matrices).
        positions: ``(J, 3)`` float64 bind positions ``Q``.
        parents: ``(J,)`` int64 joint parents (-1 at a root).
        nodes: ``(J,)`` int64 node of each joint.
        axis: ``(J, 3)`` float64 unit bone direction, zero for a joint without a measured bone.
        length: ``(J,)`` float64 bind length of that bone (1 where none).
        along_node: ``(J,)`` int64 node whose segment factor is the bone's ``s_j`` (-1 where none).
        knots: per joint with a girth, its radial profile.
    """

    bind: np.ndarray
    positions: np.ndarray
    parents: np.ndarray
    nodes: np.ndarray
    axis: np.ndarray
    length: np.ndarray
    along_node: np.ndarray
    knots: dict[int, Knots] = field(default_factory=dict)


def skin_model(asset: Asset, skin_index: int, plan: SegmentPlan, girths: list[Goal]) -> SkinModel:
    """The bind-space model of one skin for a fit with ``plan`` and the girth ``girths`` (goal order = the
    order of the radial values later passed to :func:`fit_primitive`)."""
    skin = asset.skins[skin_index]
    nodes = np.asarray(skin.joints, dtype=np.int64)
    bind = np.linalg.inv(np.asarray(skin.inverse_bind, dtype=np.float64))
    positions = bind[:, :3, 3].copy()
    position_of = {int(n): j for j, n in enumerate(nodes)}
    axis = np.zeros((len(nodes), 3))
    length = np.ones(len(nodes))
    along_node = np.full(len(nodes), -1, dtype=np.int64)
    targets = {int(plan_node): int(child) for plan_node, child in enumerate(plan.axis_child) if child >= 0}
    for goal in girths:  # a girth's bone sets the axis of its joint, over a length chain's
        targets[goal.nodes[0]] = goal.nodes[1]
    for start, end in targets.items():
        if start in position_of and end in position_of:
            j, e = position_of[start], position_of[end]
            bone = positions[e] - positions[j]
            if np.linalg.norm(bone) > 0:
                axis[j], length[j] = bone / np.linalg.norm(bone), np.linalg.norm(bone)
                along_node[j] = chain_between(asset.nodes.parents, start, end)[0][0]
    model = SkinModel(bind, positions, skin.joint_parents(asset.nodes), nodes, axis, length, along_node)
    model.knots = _knots(model, girths, position_of)
    return model


def _knots(model: SkinModel, girths: list[Goal], position_of: dict[int, int]) -> dict[int, Knots]:
    own: dict[int, list[tuple[float, int]]] = {}
    for g, goal in enumerate(girths):
        j = position_of.get(goal.nodes[0])
        if j is not None and np.any(model.axis[j]):
            own.setdefault(j, []).append((goal.at, g))
    child_of = {
        int(np.flatnonzero(model.nodes == model.along_node[j])[0]): j for j in own if model.along_node[j] in model.nodes
    }  # the next joint on the bone's chain -> the joint
    knots = {}
    for j, entries in own.items():
        points = list(entries)
        parent = child_of.get(j)
        if parent is not None and parent in own:
            points += [((at - 1.0) * model.length[parent] / model.length[j], g) for at, g in own[parent]]
        nxt = next((c for c, p in child_of.items() if p == j), None)
        if nxt is not None and nxt in own:
            points += [(1.0 + at * model.length[nxt] / model.length[j], g) for at, g in own[nxt]]
        points.sort()
        knots[j] = Knots(np.array([p[0] for p in points]), np.array([p[1] for p in points], dtype=np.int64))
    return knots


def new_bind_positions(model: SkinModel, factors: np.ndarray) -> np.ndarray:
    """``(J, 3)`` float64: each joint moved so its bone to its parent scales by the node's segment factor; roots
    stay."""
    out = model.positions.copy()
    for level in levels(model.parents)[1:]:
        parent = model.parents[level]
        out[level] = out[parent] + factors[model.nodes[level], None] * (
            model.positions[level] - model.positions[parent]
        )
    return out


def joint_factors(
    model: SkinModel, asset: Asset, factors: np.ndarray, k: float, top_joints: list[int]
) -> tuple[np.ndarray, np.ndarray]:
    """``(along (J,), isotropic (J,))`` float64: a bone's ``s_j``, and the geometric mean factor of each joint's
    segments (a leaf's own incoming one; ``k`` for a childless skeleton root)."""
    along = np.where(model.along_node >= 0, factors[np.maximum(model.along_node, 0)], 1.0)
    parents = asset.nodes.parents
    isotropic = np.empty(len(model.nodes))
    for j, node in enumerate(model.nodes):
        kids = np.flatnonzero(parents == node)
        if len(kids):
            isotropic[j] = float(np.exp(np.log(factors[kids]).mean()))
        else:
            isotropic[j] = k if node in top_joints else factors[node]
    return along, isotropic


def fit_primitive(
    primitive: Primitive,
    model: SkinModel,
    moved: np.ndarray,
    along: np.ndarray,
    isotropic: np.ndarray,
    radial: np.ndarray,
    k: float,
    positions_only: bool = False,
) -> Primitive:
    """A copy of ``primitive`` with bind-space positions, normals, tangents and morph deltas fitted.

    Args:
        moved: ``(J, 3)`` new bind positions; along, isotropic: ``(J,)`` from :func:`joint_factors`;
        radial: ``(G,)`` radial factor per girth goal; k: the global factor (radial default).
        positions_only: fit the positions alone (the re-measuring rounds need nothing else).
    """
    positions = np.asarray(primitive.positions, dtype=np.float64)
    joints = np.asarray(primitive.joints, dtype=np.int64)
    weights = np.asarray(primitive.weights, dtype=np.float64)
    total = weights.sum(axis=1, keepdims=True)
    weights = np.divide(weights, total, out=np.zeros_like(weights), where=total > 0)
    unweighted = total[:, 0] <= 0
    out = np.zeros_like(positions)
    linear = None if positions_only else np.zeros((len(positions), 3, 3))
    for slot in np.flatnonzero(weights.any(axis=0)):
        mapped, jacobian = _joint_map(
            positions, joints[:, slot], model, moved, along, isotropic, radial, k, with_jacobian=not positions_only
        )
        out += weights[:, slot, None] * mapped
        if linear is not None:
            linear += weights[:, slot, None, None] * jacobian
    out[unweighted] = positions[unweighted]
    if linear is None:
        fitted = Primitive(**{**primitive.__dict__})
        fitted.positions = out.astype(np.float32)
        return fitted
    linear[unweighted] = np.eye(3)
    return _with_linear_part(primitive, out, linear)


def _joint_map(
    points: np.ndarray,
    joint: np.ndarray,
    model: SkinModel,
    moved: np.ndarray,
    along: np.ndarray,
    isotropic: np.ndarray,
    radial: np.ndarray,
    k: float,
    with_jacobian: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    """``F_j(x)`` ``(N, 3)`` and its linear part ``(N, 3, 3)`` (or None) for one influence slot (joint ``(N,)``)."""
    offset = points - model.positions[joint]
    u = model.axis[joint]
    has_bone = np.any(u != 0, axis=1)
    projection = np.einsum("na,na->n", offset, u)
    radial_factor = np.full(len(points), k)
    for j, knots in model.knots.items():
        mine = joint == j
        if mine.any():
            radial_factor[mine] = np.interp(projection[mine] / model.length[j], knots.t, radial[knots.goal])
    along_factor = np.where(has_bone, along[joint], isotropic[joint])
    radial_factor = np.where(has_bone, radial_factor, isotropic[joint])
    lengthwise = projection[:, None] * u
    mapped = moved[joint] + along_factor[:, None] * lengthwise + radial_factor[:, None] * (offset - lengthwise)
    if not with_jacobian:
        return mapped, None
    outer = u[:, :, None] * u[:, None, :]
    jacobian = along_factor[:, None, None] * outer + radial_factor[:, None, None] * (np.eye(3) - outer)
    return mapped, jacobian


def _with_linear_part(primitive: Primitive, positions: np.ndarray, linear: np.ndarray) -> Primitive:
    inverse_transpose = _inverse_transpose(linear)
    fitted = Primitive(**{**primitive.__dict__})
    fitted.positions = positions.astype(np.float32)
    if primitive.normals is not None:
        fitted.normals = _unit(np.einsum("nab,nb->na", inverse_transpose, primitive.normals)).astype(np.float32)
    if primitive.tangents is not None:
        xyz = _unit(np.einsum("nab,nb->na", linear, primitive.tangents[:, :3]))
        fitted.tangents = np.concatenate([xyz, primitive.tangents[:, 3:]], axis=1).astype(np.float32)
    fitted.targets = [_fitted_target(target, linear, inverse_transpose) for target in primitive.targets]
    fitted.attributes = dict(primitive.attributes)
    return fitted


def _inverse_transpose(matrices: np.ndarray) -> np.ndarray:
    """``(N, 3, 3)`` inverse transposes by cofactors (an order faster than ``np.linalg.inv`` on many 3x3s)."""
    a, b, c = matrices[:, 0], matrices[:, 1], matrices[:, 2]
    cofactors = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=1)
    determinant = np.einsum("na,na->n", a, cofactors[:, 0])
    return cofactors / determinant[:, None, None]


def _fitted_target(target: dict[str, np.ndarray], linear: np.ndarray, inverse_transpose: np.ndarray) -> dict:
    out = dict(target)
    for key, matrix in (("POSITION", linear), ("TANGENT", linear), ("NORMAL", inverse_transpose)):
        if key in target:
            out[key] = np.einsum("nab,nb->na", matrix, np.asarray(target[key], np.float64)).astype(np.float32)
    return out


def _unit(vectors: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.divide(vectors, norms, out=np.zeros_like(vectors), where=norms > 0)
