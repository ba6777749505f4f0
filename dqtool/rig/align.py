"""``align(asset, axis)``: re-orient joint frames so the chosen local axis runs along every limb, deformation kept.

Each joint node ``n`` gets a correction rotation ``X_n`` in its own frame: its new world transform is
``G'_n = G_n · X_n`` at every time.  Keeping every other transform in the world where it was gives:

- local transforms ``L'_n = X_parent⁻¹ · L_n · X_n`` (rest TRS, matrices and every animation key; for a node that
  is not a joint ``X_n`` is the identity), so translations rotate by ``X_parent⁻¹`` and rotations become
  ``X_parent⁻¹ · r · X_n``.  Both maps are linear and orthogonal, so they apply to CUBICSPLINE tangents as they
  are, and spherical interpolation between two rotated keys is the rotated interpolation: the animation is
  unchanged at every time, not only at the keys;
- inverse bind matrices ``IBM'_j = X_n⁻¹ · IBM_j``, so every skinning matrix ``G'_n · IBM'_j = G_n · IBM_j`` is
  unchanged: LBS and DQS give the same vertices, and the mesh (in bind space) is not touched;
- scale: ``X_n⁻¹ · S · X_n`` is a scale again only when ``S`` is uniform or ``X_n`` is a quarter-turn axis
  permutation; otherwise it needs a shear that TRS cannot hold, and align refuses with :class:`UsageError`.

Which correction each joint gets (directions from the rest pose, in world space):

- one child: the shortest rotation taking the axis onto the direction to the child (exact alignment);
- several children: none when the axis already passes the DQ003 check (within the tolerance of their mean
  direction or of one child: Blender's hips point at the spine, not between spine and legs); otherwise onto their
  mean direction, or, when the children spread so evenly that the mean points nowhere, onto the child with the
  largest subtree;
- no child (a leaf, or children sitting on the joint): the correction of its nearest ancestor joint, so its frame
  keeps its relation to the parent's (an end joint that continued its parent's limb still does); a leaf root
  stays as it is.
"""

from __future__ import annotations

import copy

import numpy as np

from ..errors import UsageError
from ..mathx import quat
from ..model import Asset, Channel, levels, nearest_ancestor_in
from ..skinning.limbs import parse_axis
from .rules import DEFAULT_TOLERANCE_DEG, MIN_MEAN_LENGTH, Limbs, ValidationContext, angle_degrees

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
# Corrections below this angle (degrees) are left out: the joint already runs along its limb.
NEGLIGIBLE_DEG = 1e-7
# Off-diagonal terms of X⁻¹·S·X up to this share of the largest scale are dropped (float noise in exported scales).
SHEAR_TOLERANCE = 1e-6


def align(asset: Asset, axis: str = "+y", tolerance_deg: float = DEFAULT_TOLERANCE_DEG) -> Asset:
    """A copy of ``asset`` whose joints' local ``axis`` runs toward their children, deforming exactly as before.

    Args:
        asset: the asset.
        axis: ``+x -x +y -y +z -z``.
        tolerance_deg: the DQ003 tolerance, deciding whether a joint with several children already passes.

    Raises:
        UsageError: unknown axis; a joint that must turn carries a non-uniform scale (rest or animated), a rigid
            mesh, a camera or a light.
    """
    return reorient(asset, joint_corrections(asset, axis, tolerance_deg))


def joint_corrections(asset: Asset, axis: str = "+y", tolerance_deg: float = DEFAULT_TOLERANCE_DEG) -> np.ndarray:
    """The correction rotation of every node (identity for nodes that are not joints or need none).

    Returns:
        ``(Nn, 4)`` float64 unit quaternions ``xyzw``, each in its node's own frame.
    """
    context = ValidationContext(asset, axis, tolerance_deg=tolerance_deg)
    local_axis = parse_axis(axis)
    corrections = np.tile(IDENTITY, (len(asset.nodes), 1))
    decided = np.zeros(len(asset.nodes), dtype=bool)
    for s, skin in enumerate(asset.skins):
        limbs = context.limbs(s)
        nodes = np.asarray(skin.joints, dtype=np.int64)
        first = np.zeros(len(nodes), dtype=bool)
        first[np.unique(nodes, return_index=True)[1]] = True  # a node listed twice is decided once
        deciding = first & ~decided[nodes] & (limbs.child_count > 0)
        decided[nodes[deciding]] = True
        targets, turn = _targets(limbs, limbs.off_axis_degrees(local_axis), context.joint_parents(s), tolerance_deg)
        chosen = np.flatnonzero(deciding & turn)
        if len(chosen):
            to_local = np.linalg.inv(context.rest_globals[nodes[chosen]][:, :3, :3])
            in_frames = np.einsum("jab,jb->ja", to_local, targets[chosen])
            corrections[nodes[chosen]] = rotations_between(local_axis, in_frames)
    _inherit_for_leaves(asset, corrections, decided)
    return corrections


def _targets(
    limbs: Limbs, angles: np.ndarray, parents: np.ndarray, tolerance_deg: float
) -> tuple[np.ndarray, np.ndarray]:
    """The world direction each joint's axis should take: ``(J, 3)`` float64, and ``(J,)`` bool where it turns.

    One child: toward it.  Several: none within the tolerance; else their mean direction, or when that points
    nowhere, the child with the largest subtree (the first such bone on a tie).
    """
    count = len(angles)
    targets, turn = np.zeros((count, 3)), np.zeros(count, dtype=bool)
    first_edge = np.full(count, -1, dtype=np.int64)
    first_edge[limbs.edge_parent[::-1]] = np.arange(len(limbs.edge_parent))[::-1]
    single = limbs.child_count == 1
    targets[single], turn[single] = limbs.edge_direction[first_edge[single]], True
    several = (limbs.child_count > 1) & (angles > tolerance_deg)
    mean_length = np.linalg.norm(limbs.mean_direction, axis=1)
    agreeing = several & (mean_length >= MIN_MEAN_LENGTH)
    targets[agreeing] = limbs.mean_direction[agreeing] / mean_length[agreeing, None]
    spread = np.flatnonzero(several & ~agreeing)
    if len(spread):
        edges = np.flatnonzero(np.isin(limbs.edge_parent, spread))
        sizes = subtree_sizes(parents)[limbs.edge_child[edges]]
        order = np.lexsort((edges, -sizes, limbs.edge_parent[edges]))  # by joint, largest subtree first
        owners = limbs.edge_parent[edges[order]]
        firsts = edges[order][np.r_[True, owners[1:] != owners[:-1]]]
        targets[limbs.edge_parent[firsts]] = limbs.edge_direction[firsts]
    turn |= several
    return targets, turn


def _inherit_for_leaves(asset: Asset, corrections: np.ndarray, decided: np.ndarray) -> None:
    """Give each leaf joint (a joint no skin decided) the correction of its nearest ancestor joint, in place; through
    ancestor leaves, that is the nearest decided one (none: the leaf keeps its frame)."""
    joints = np.zeros(len(asset.nodes), dtype=bool)
    for skin in asset.skins:
        joints[np.asarray(skin.joints, dtype=np.int64)] = True
    leaves = np.flatnonzero(joints & ~decided)
    ancestor = nearest_ancestor_in(asset.nodes.parents, decided)[leaves]
    inherit = ancestor >= 0
    corrections[leaves[inherit]] = corrections[ancestor[inherit]]


def subtree_sizes(parents: np.ndarray) -> np.ndarray:
    """``(J,)`` int64 number of joints in each joint's subtree (itself included) from a parent array ``(J,)``."""
    parents = np.asarray(parents, dtype=np.int64)
    sizes = np.ones(len(parents), dtype=np.int64)
    for level in levels(parents)[:0:-1]:  # deepest first
        np.add.at(sizes, parents[level], sizes[level])
    return sizes


def rotations_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The shortest rotations ``(M, 4)`` taking direction ``a`` (3,) onto each direction ``b`` (M, 3); identity
    where the angle is negligible, a half turn about an axis perpendicular to ``a`` where they are opposite."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    out = np.tile(IDENTITY, (len(b), 1))
    dot = b @ a
    turning = angle_degrees(a, b) >= NEGLIGIBLE_DEG
    opposite = turning & (dot < -1.0 + 1e-12)
    if opposite.any():
        helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
        perpendicular = np.cross(a, helper)
        out[opposite] = np.append(perpendicular / np.linalg.norm(perpendicular), 0.0)
    usual = turning & ~opposite
    out[usual] = quat.normalize(np.concatenate([np.cross(a, b[usual]), 1.0 + dot[usual, None]], axis=1))
    return out


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The shortest rotation ``(4,)`` taking direction ``a`` (3,) onto direction ``b`` (3,); identity if negligible."""
    return rotations_between(a, np.asarray(b, dtype=np.float64)[None])[0]


# --- applying corrections ------------------------------------------------------------------------------------------


def reorient(asset: Asset, corrections: np.ndarray) -> Asset:
    """A copy of ``asset`` with node ``n``'s frame turned by ``corrections[n]``, every world transform of the
    skinning kept (see the module docstring).

    Args:
        asset: the asset.
        corrections: ``(Nn, 4)`` unit quaternions ``xyzw``; identity rows leave a node's own frame alone.

    Raises:
        UsageError: a node that turns has a non-uniform scale that would need a shear, or carries a rigid mesh, a
            camera or a light (their world placement would turn with it).
    """
    corrections = quat.normalize(np.asarray(corrections, dtype=np.float64))
    turning = np.abs(corrections[:, 3]) < 1.0 - 1e-15
    corrections[~turning] = IDENTITY
    _refuse_attachments(asset, turning)
    parents = np.asarray(asset.nodes.parents, dtype=np.int64)
    parent_corrections = np.where((parents >= 0)[:, None], corrections[np.maximum(parents, 0)], IDENTITY)
    out = copy.deepcopy(asset)
    _reorient_nodes(out, corrections, parent_corrections, turning)
    for skin in out.skins:
        joints = np.asarray(skin.joints, dtype=np.int64)
        skin.inverse_bind = _rotation_matrices(quat.conjugate(corrections[joints])) @ skin.inverse_bind
    # a channel changes only when its node or the node's parent turns: 200,000 channels of nodes that stay cost a
    # lookup each, and keep their exact values
    moved = turning | np.any(parent_corrections != IDENTITY, axis=1)
    for a, animation in enumerate(out.animations):
        for c, channel in enumerate(animation.channels):
            if 0 <= channel.node < len(moved) and not moved[channel.node]:
                continue
            where = f"in animation {a} channel {c} (scale key or tangent)"
            _reorient_channel(out, channel, corrections, parent_corrections, where)
    return out


def _reorient_nodes(asset: Asset, corrections: np.ndarray, parent_corrections: np.ndarray, turning: np.ndarray):
    """Rest TRS and matrices, ``L' = X_parent⁻¹ · L · X``, in place (unaffected nodes keep their exact bits)."""
    nodes = asset.nodes
    affected = turning | np.any(parent_corrections != IDENTITY, axis=1)
    has_matrix = np.zeros(len(nodes), dtype=bool) if nodes.has_matrix is None else np.asarray(nodes.has_matrix, bool)
    for node in np.flatnonzero(turning & ~has_matrix):
        nodes.scale[node] = turned_scale(corrections[node], nodes.scale[node], _label(asset, node, "in its rest pose"))
    undo_parent = quat.conjugate(parent_corrections[affected])
    nodes.translation[affected] = quat.rotate(undo_parent, nodes.translation[affected])
    turned = quat.multiply(quat.multiply(undo_parent, nodes.rotation[affected]), corrections[affected])
    nodes.rotation[affected] = quat.normalize(turned)
    changed = affected & has_matrix
    if changed.any():
        undo = _rotation_matrices(quat.conjugate(parent_corrections[changed]))
        matrices = undo @ nodes.matrix[changed] @ _rotation_matrices(corrections[changed])
        nodes.matrix[changed] = matrices
        nodes.translation[changed], nodes.rotation[changed], nodes.scale[changed] = quat.decompose(matrices)


def _reorient_channel(
    asset: Asset, channel: Channel, corrections: np.ndarray, parent_corrections: np.ndarray, where: str
) -> None:
    """One channel's values (and CUBICSPLINE tangents, which transform like them), in place."""
    node = channel.node
    values = np.asarray(channel.values, dtype=np.float64)
    undo_parent = quat.conjugate(parent_corrections[node])
    if channel.path == "translation":
        channel.values = quat.rotate(undo_parent, values)
    elif channel.path == "rotation":
        channel.values = quat.multiply(quat.multiply(undo_parent, values), corrections[node])
    elif channel.path == "scale" and np.any(corrections[node] != IDENTITY):
        flat = values.reshape(-1, 3)
        channel.values = turned_scale(corrections[node], flat, _label(asset, node, where)).reshape(values.shape)


def turned_scale(correction: np.ndarray, scale: np.ndarray, label: str) -> np.ndarray:
    """The scale ``s'`` with ``diag(s') = X⁻¹ · diag(s) · X`` for rotation ``correction`` (4,).

    Args:
        scale: ``(3,)`` or ``(M, 3)`` scales (or scale tangents).
        label: who owns the scale, for the error message.

    Returns:
        same shape as ``scale``, float64.

    Raises:
        UsageError: the turned scale has off-diagonal terms (non-uniform scale and a turn that is not a quarter
            turn permutation of the axes): it would need a shear.
    """
    rotation = quat.to_matrix3(correction)
    scale = np.asarray(scale, dtype=np.float64)
    flat = scale.reshape(-1, 3)
    turned = np.einsum("ki,mk,kj->mij", rotation, flat, rotation)
    diagonal = np.einsum("mii->mi", turned)
    off = np.abs(turned - diagonal[:, :, None] * np.eye(3)).max(axis=(1, 2))
    bad = off > SHEAR_TOLERANCE * np.maximum(np.abs(flat).max(axis=1), 1e-30)
    if bad.any():
        first = flat[int(np.argmax(bad))]
        angle = 2 * np.degrees(np.arccos(min(1.0, abs(float(correction[3])))))
        raise UsageError(
            f"{label} has non-uniform scale ({', '.join(f'{v:.6g}' for v in first)}): turning its frame by "
            f"{angle:.1f} degrees to align the limb axis would need a shear, which translation/rotation/scale cannot "
            f"store; remove the non-uniform scale first (or align to an axis that needs only quarter turns)"
        )
    return diagonal.reshape(scale.shape)


def _refuse_attachments(asset: Asset, turning: np.ndarray) -> None:
    """A turning node must not carry what would turn with it in the world: a rigid mesh, a camera, a light."""
    for instance in asset.instances:
        if instance.skin is None and turning[instance.node]:
            raise UsageError(
                f"{_label(asset, instance.node, '')} carries rigid mesh {instance.mesh}, which would "
                f"turn with the joint's frame; move the mesh to a child node first"
            )
    for node in np.flatnonzero(turning):
        extras = asset.nodes.extras[node] if node < len(asset.nodes.extras) else {}
        lights = isinstance(extras.get("extensions"), dict) and "KHR_lights_punctual" in extras["extensions"]
        if "camera" in extras or lights:
            raise UsageError(
                f"{_label(asset, int(node), '')} carries a {'camera' if 'camera' in extras else 'light'}, "
                f"which would turn with the joint's frame; move it to a child node first"
            )


def _label(asset: Asset, node: int, where: str) -> str:
    name = asset.nodes.names[node] if node < len(asset.nodes.names) else ""
    text = f"joint {name!r} (node {node})" if name else f"joint node {node}"
    return f"{text} {where}".strip()


def _rotation_matrices(rotations: np.ndarray) -> np.ndarray:
    """``(..., 4)`` unit quaternions -> ``(..., 4, 4)`` rotation matrices."""
    rotations = np.asarray(rotations, dtype=np.float64)
    return quat.compose(np.zeros(rotations.shape[:-1] + (3,)), rotations, np.ones(rotations.shape[:-1] + (3,)))
