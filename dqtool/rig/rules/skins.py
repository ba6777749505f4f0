"""Skins (DQ011 bind pose, DQ012 common root, DQ013 duplicate joints): what a skin's joint list and inverse bind
matrices must agree on."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ...mathx.matrices import singular_transforms
from ...model import nearest_ancestor_in
from .core import Finding, Rule, Severity, ValidationContext

# DQ015: a joint's own scale (its transform relative to its parent joint) may differ from 1 by this much (relative),
# a skin root's from the scale most of the skin's joints share.
JOINT_SCALE_TOLERANCE = 1e-3
# DQ011: an inverse bind matrix matches the rest pose when it moves no vertex it weights by more than this share of the
# model size (both in world space, rest pose).
BIND_POSE_TOLERANCE = 1e-3
# DQ011: the common rest skin matrix is chosen among at most this many joints' (every joint when fewer).
REFERENCE_CANDIDATES = 64


def check_bind_pose(context: ValidationContext) -> Iterator[Finding]:
    """DQ011: inverse bind matrices agree with the rest pose (every joint's rest skin matrix is the same).

    At rest each joint's skinning matrix ``G · IBM`` should be one common matrix (the identity, or one transform
    for the whole skin, such as the scale of a centimetre mesh under a 0.01-scaled root); a joint whose matrix
    differs moves its vertices at rest: its bind pose is not the rest pose.  The move is the largest over the
    vertices the joint weights (over its own bind position when it weights none); it and the model size are both
    measured in world space in the rest pose (:attr:`ValidationContext.world_model_size`), in metres.  Singular
    inverse bind matrices are errors.
    """
    size = context.world_model_size
    for s, skin in enumerate(context.asset.skins):
        inverse_bind = np.asarray(skin.inverse_bind, dtype=np.float64)
        finite = np.isfinite(inverse_bind).all(axis=(1, 2))
        for j in context.first(np.flatnonzero(singular_transforms(inverse_bind) | ~finite), Severity.ERROR):
            node = int(skin.joints[j])
            problem = "is singular" if finite[j] else "holds NaN or infinity"
            yield Finding(
                f"{context.joint_label(s, int(j))}: the inverse bind matrix {problem}",
                severity=Severity.ERROR,
                skin=s,
                joint=int(j),
                node=node,
                name=context.node_name(node),
            )
        if len(skin.joints) == 0:
            continue
        rest = context.joint_rest_globals(s) @ np.where(finite[:, None, None], inverse_bind, np.eye(4))
        corners = _skin_corners(context, s)
        bound = _bound_joints(context, s)
        reference = _reference_matrix(rest, corners, size, bound)
        heads = np.concatenate([context.bind_globals(s)[:, :3, 3], np.ones((len(rest), 1))], axis=1)
        deviation = np.linalg.norm(np.einsum("jab,jb->ja", (rest - reference)[:, :3], heads), axis=1)
        deviation[bound] = _vertex_deviation(context, s, rest - reference)[bound]
        deviation[~finite] = 0.0  # reported above
        yield from _bind_pose_findings(context, s, deviation, bound, size)


def _bind_pose_findings(context: ValidationContext, s: int, deviation: np.ndarray, bound: np.ndarray, size: float):
    """DQ011 findings of skin ``s`` from each joint's world move at rest ``deviation (J,)`` (model units)."""
    skin, metres = context.asset.skins[s], context.metres_per_unit
    for j in context.first(np.flatnonzero(deviation / size > BIND_POSE_TOLERANCE)):
        node, share = int(skin.joints[j]), float(deviation[j] / size)
        moved = "its vertices" if bound[j] else "itself (it weights no vertex)"
        yield Finding(
            f"{context.joint_label(s, int(j))}: the inverse bind matrix does not match the rest pose (at rest the "
            f"joint moves {moved} by up to {deviation[j] * metres:.3g} m, {share:.1%} of the model size, "
            f"{size * metres:.3g} m; world space, rest pose)",
            skin=s,
            joint=int(j),
            node=node,
            name=context.node_name(node),
            data={
                "deviation_share": share,
                "deviation_m": float(deviation[j] * metres),
                "model_size_m": float(size * metres),
                "space": "world, rest pose",
            },
        )


def _bound_joints(context: ValidationContext, skin: int) -> np.ndarray:
    """``(J,)`` bool: the joints of the skin that carry weight on a vertex of one of its primitives."""
    count = len(context.asset.skins[skin].joints)
    bound = np.zeros(count, dtype=bool)
    for item in context.skinned_primitives:
        if item.skin == skin:
            joints, weights = item.weights()
            bound[joints[(weights > 0) & (joints >= 0) & (joints < count)]] = True
    return bound


def _vertex_deviation(context: ValidationContext, skin: int, difference: np.ndarray) -> np.ndarray:
    """``(J,)`` float64 per joint the largest ``|difference_j · v|`` over the bind positions v it weights.

    Args:
        difference: ``(J, 4, 4)`` each joint's rest skin matrix minus the reference.
    """
    count = len(difference)
    out = np.zeros(count)
    for item in context.skinned_primitives:
        if item.skin != skin:
            continue
        joints, weights = item.weights()
        positions = np.asarray(item.primitive.positions, dtype=np.float64)
        for k in range(joints.shape[1]):
            used = (weights[:, k] > 0) & (joints[:, k] >= 0) & (joints[:, k] < count)
            rows = difference[joints[used, k], :3]
            moved = np.einsum("nab,nb->na", rows[:, :, :3], positions[used]) + rows[:, :, 3]
            np.maximum.at(out, joints[used, k], np.linalg.norm(moved, axis=1))
    return out


def _skin_corners(context: ValidationContext, skin: int) -> np.ndarray:
    """``(8, 4)`` float64 homogeneous corners of the bind-space box of the skin's vertices (or its joints)."""
    points = [np.asarray(p.primitive.positions, dtype=np.float64) for p in context.skinned_primitives if p.skin == skin]
    stacked = np.concatenate(points) if points else context.bind_globals(skin)[:, :3, 3]
    low, high = stacked.min(axis=0), stacked.max(axis=0)
    pick = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=bool)
    corners = np.where(pick, high, low)
    return np.concatenate([corners, np.ones((8, 1))], axis=1)


def _bind_deviation(matrices: np.ndarray, reference: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """``(...)`` float64 largest distance between ``matrices (..., 4, 4)`` and ``reference`` on ``corners (8, 4)``."""
    moved = (matrices - reference) @ corners.T
    return np.linalg.norm(moved[..., :3, :], axis=-2).max(axis=-1)


def _reference_matrix(rest: np.ndarray, corners: np.ndarray, size: float, bound: np.ndarray) -> np.ndarray:
    """The rest skinning matrix most of the joints that weight vertices share (all joints when none does): the
    identity when at least half do, else the one that the most agree with among REFERENCE_CANDIDATES of them,
    evenly spread (so the choice costs linear time, however many joints)."""
    voters = rest[bound] if bound.any() else rest
    identity = np.eye(4)
    close = _bind_deviation(voters, identity, corners) / size <= BIND_POSE_TOLERANCE
    if 2 * close.sum() >= len(voters):
        return identity
    candidates = voters[np.unique(np.linspace(0, len(voters) - 1, REFERENCE_CANDIDATES).astype(np.int64))]
    agree = [int((_bind_deviation(voters, c, corners) / size <= BIND_POSE_TOLERANCE).sum()) for c in candidates]
    return candidates[int(np.argmax(agree))]


DQ011_DETAILS = """\
Each joint's rest skinning matrix `G·IBM` (its rest world transform times its inverse bind matrix) maps the bind
mesh to where the joint holds it at rest.  The reference is the identity when at least half the joints that weight
vertices have it, else the matrix most of them share (chosen among 64 of them, evenly spread, so a skin of 60,000
joints costs linear time); a centimetre mesh under a 0.01-scaled root has a reference of that scale and no finding.
A joint's move is the largest `|(G·IBM - reference) · v|` over the bind positions `v` it weights (over its own bind
position when it weights none), in world space; the model size is the diagonal of the box of every skinned vertex
skinned with the rest pose, in world space too, so neither a scaled root nor the mesh's own units change the
share.  The message gives the move and the size in metres (USD: the stage's `metersPerUnit` applied) and
`data` has `deviation_share`, `deviation_m`, `model_size_m` and `space`.
"""

BIND_POSE = Rule(
    "DQ011",
    "bind-pose",
    Severity.WARNING,
    "an inverse bind matrix does not match the rest pose",
    "apply the bind pose as rest pose in the DCC tool and re-export (skinning itself uses the inverse bind "
    "matrices either way)",
    check_bind_pose,
    help=(
        "dqtool skins with the inverse bind matrices either way, but a bind pose that differs from the rest "
        "pose moves the mesh at rest, and the compensation's bone segments (from the inverse bind matrices) "
        "no longer sit in the mesh. Joints that weight no vertex (IK targets, helpers) count too."
    ),
    example=(
        "RobotExpressive gives 77 of these for joints that weight no vertex (IK targets): `joint J 'NAME': the "
        "inverse bind matrix does not match the rest pose (at rest the joint moves itself (it weights no vertex) by "
        "up to ... m, ...% of the model size, ... m; world space, rest pose)`."
    ),
    details=DQ011_DETAILS,
)


def check_common_root(context: ValidationContext) -> Iterator[Finding]:
    """DQ012: a skin's joints share one root, and the skin's ``skeleton`` node is an ancestor of all of them."""
    nodes = context.asset.nodes
    parents = np.asarray(nodes.parents, dtype=np.int64)
    _ = context.node_depth  # raises InputError on a cycle
    top = nearest_ancestor_in(parents, parents < 0)  # the root each node hangs under (itself for a root)
    top = np.where(parents < 0, np.arange(len(parents)), top)
    for s, skin in enumerate(context.asset.skins):
        joints = np.asarray(skin.joints, dtype=np.int64)
        if not len(joints):
            continue
        roots, counts = np.unique(top[joints], return_counts=True)
        main = int(roots[np.argmax(counts)])
        for j in context.first(np.flatnonzero(top[joints] != main)):
            yield Finding(
                f"skin {s}: its joints have no common root: {context.joint_label(s, int(j))} hangs under root "
                f"{context.node_name(int(top[joints[j]]))!r}, the others under {context.node_name(main)!r}",
                skin=s,
                joint=int(j),
                node=int(joints[j]),
                name=context.node_name(int(joints[j])),
            )
        if skin.skeleton is not None:
            yield from _skeleton_root_findings(context, s, joints, parents)


def _skeleton_root_findings(context: ValidationContext, s: int, joints: np.ndarray, parents: np.ndarray):
    """Findings for the joints (J,) of skin ``s`` that are neither its ``skeleton`` node nor below it."""
    skeleton = int(context.asset.skins[s].skeleton)
    if not 0 <= skeleton < len(parents):
        yield Finding(f"skin {s}: its skeleton root, node {skeleton}, does not exist", skin=s)
        return
    is_skeleton = np.arange(len(parents)) == skeleton
    under = (joints == skeleton) | (nearest_ancestor_in(parents, is_skeleton)[joints] == skeleton)
    for j in context.first(np.flatnonzero(~under)):
        yield Finding(
            f"skin {s}: its skeleton root {context.node_name(skeleton)!r} (node {skeleton}) is not an ancestor of "
            f"{context.joint_label(s, int(j))}",
            skin=s,
            joint=int(j),
            node=int(joints[j]),
            name=context.node_name(int(joints[j])),
        )


COMMON_ROOT = Rule(
    "DQ012",
    "common-root",
    Severity.ERROR,
    "a skin's joints have no common root, or its skeleton root is not one",
    "parent every joint under one root (and name it as the skin's skeleton) in the DCC tool and re-export",
    check_common_root,
    help=(
        "The compensation's sign rule and DQ001's depth order need one joint hierarchy per skin; glTF asks "
        "the `skeleton` node to be the common root of the joints."
    ),
    example=(
        "`skin 0: its joints have no common root: joint 12 'Prop' hangs under root 'Scene', the others under "
        "'Armature'`."
    ),
)


def check_duplicate_joints(context: ValidationContext) -> Iterator[Finding]:
    """DQ013: no node is listed twice in one skin."""
    for s, skin in enumerate(context.asset.skins):
        joints = np.asarray(skin.joints, dtype=np.int64)
        unique, first, counts = np.unique(joints, return_index=True, return_counts=True)
        repeated = context.first(np.flatnonzero(counts > 1))
        for node, j, n in zip(unique[repeated], first[repeated], counts[repeated]):
            yield Finding(
                f"skin {s}: node {int(node)} {context.node_name(int(node))!r} is listed {int(n)} times as a joint",
                skin=s,
                joint=int(j),
                node=int(node),
                name=context.node_name(int(node)),
            )


DUPLICATE_JOINT = Rule(
    "DQ013",
    "duplicate-joint",
    Severity.ERROR,
    "a node is listed twice as a joint of one skin",
    "re-export the skin with each joint once",
    check_duplicate_joints,
    help=(
        "A node listed twice in one skin gets two inverse bind matrices and two indices; depth order and the "
        "compensation's parent/child pairs are ambiguous."
    ),
    example=("`skin 0: node 7 'Spine' is listed 2 times as a joint`."),
)


def check_joint_scale(context: ValidationContext) -> Iterator[Finding]:
    """DQ015: no joint carries a scale of its own in the rest pose or the bind pose.

    A joint's own scale is that of its transform relative to its parent joint (the singular values of the 3x3);
    for a skin's root joints, relative to the scale most joints of the skin share in world space, so a whole
    skeleton in other units (a 0.01-scaled armature) passes.
    """
    for s, skin in enumerate(context.asset.skins):
        if not len(skin.joints):
            continue
        parents = context.joint_parents(s)
        for pose, matrices in (("rest", context.joint_rest_globals(s)), ("bind", context.bind_globals(s))):
            scales = own_scales(matrices, parents)
            off = ~(np.abs(scales - 1.0).max(axis=1) <= JOINT_SCALE_TOLERANCE)
            for j in context.first(np.flatnonzero(off)):
                node = int(skin.joints[j])
                shown = ", ".join(f"{v:.4g}" for v in scales[j])
                yield Finding(
                    f"{context.joint_label(s, int(j))}: scaled in the {pose} pose (its own scale: {shown}); DQS "
                    f"represents rotation and translation only",
                    skin=s,
                    joint=int(j),
                    node=node,
                    name=context.node_name(node),
                    data={"pose": pose, "scale": [float(v) for v in scales[j]]},
                )


def own_scales(matrices: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """``(J, 3)`` float64 singular values of each joint's transform relative to its parent joint, descending.

    Args:
        matrices: ``(J, 4, 4)`` world transforms of the joints; parents: ``(J,)`` int64 (-1 at roots).

    Roots are measured against the median world scale of the skin's joints.
    """
    world = np.linalg.svd(matrices[:, :3, :3], compute_uv=False)
    finite = np.isfinite(world).all(axis=1)
    reference = float(np.median(world[finite])) if finite.any() else 1.0
    has_parent = parents >= 0
    local = matrices[:, :3, :3] / (reference if reference > 0 else 1.0)
    parent_linear = matrices[np.where(has_parent, parents, 0), :3, :3]
    usable = has_parent & (np.abs(np.linalg.det(parent_linear)) > 0)
    local[usable] = np.linalg.solve(parent_linear[usable], matrices[usable, :3, :3])
    return np.linalg.svd(local, compute_uv=False)


JOINT_SCALE = Rule(
    "DQ015",
    "joint-scale",
    Severity.WARNING,
    "a joint is scaled in the rest or bind pose",
    "apply the scale in the DCC tool (Blender: Apply > Scale on the armature and its bones) and re-export",
    check_joint_scale,
    help=(
        "A dual quaternion represents rotation and translation only: runtimes that skin with DQS drop a joint's "
        "scale, and dqtool's two-phase blend (Kavan et al. 2008) carries it apart from the dual quaternions, which "
        "the bulge compensation does not see. A scale common to the whole skin (a centimetre skeleton under a "
        "0.01-scaled root) is fine: each root joint is measured against the scale the skin's joints share."
    ),
    example=(
        "a forearm exported with a leftover scale of 1.2 along its bone: `joint 3 'ForeArm': scaled in the rest "
        "pose (its own scale: 1.2, 1, 1); DQS represents rotation and translation only`."
    ),
)

RULES = (BIND_POSE, COMMON_ROOT, DUPLICATE_JOINT, JOINT_SCALE)
