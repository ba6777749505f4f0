"""``reorder(asset, order)``: rewrite every skin's joint list into depth order (or parents-first), deformation kept.

A skin's joint order only names the joints; the deformation depends on which joint each influence points at.  So
the permutation is applied to everything that indexes a skin's joints: ``Skin.joints``, ``Skin.inverse_bind`` and
the ``joints`` array (all ``JOINTS_n`` sets) of every primitive a skinned instance of that skin draws.  Node indices
(``Skin.skeleton``, animation targets) and per-vertex attributes (``_DQ_RADIUS``) are untouched; USD
``skel:joints`` and ``jointIndices`` are written from the model, so they follow.

The order is stable: joints at the same depth (or, for parents-first, joints whose parents are already placed)
keep their old relative order, and a skin that is already in order is left exactly as it is.
"""

from __future__ import annotations

import copy
import heapq

import numpy as np

from ..errors import UsageError
from ..model import Asset, hierarchy_depth
from .rules import ORDERS


def joint_permutation(parents: np.ndarray, order: str = "depth") -> np.ndarray:
    """The new joint order of one skin.

    Args:
        parents: ``(J,)`` int64 parent joint index within the skin, -1 at its roots (``Skin.joint_parents``).
        order: ``"depth"`` (a stable sort by depth) or ``"parents-first"`` (each joint right after its parent is
            placed, earliest old index first).

    Returns:
        ``(J,)`` int64 ``new_to_old``: position i of the new list holds old joint ``new_to_old[i]``.
    """
    parents = np.asarray(parents, dtype=np.int64)
    if order == "depth":
        return np.argsort(hierarchy_depth(parents), kind="stable").astype(np.int64)
    if order != "parents-first":
        raise UsageError(f"unknown order {order!r} (use one of {', '.join(ORDERS)})")
    children: list[list[int]] = [[] for _ in parents]
    for child in np.flatnonzero(parents >= 0):
        children[parents[child]].append(int(child))
    ready = [int(j) for j in np.flatnonzero(parents < 0)]
    heapq.heapify(ready)
    placed = []
    while ready:
        joint = heapq.heappop(ready)
        placed.append(joint)
        for child in children[joint]:
            heapq.heappush(ready, child)
    return np.array(placed, dtype=np.int64)


def plan_reorder(asset: Asset, order: str = "depth") -> list[np.ndarray]:
    """``new_to_old`` (J,) int64 for every skin of ``asset`` (identity where already in order)."""
    return [joint_permutation(skin.joint_parents(asset.nodes), order) for skin in asset.skins]


def reorder(asset: Asset, order: str = "depth") -> Asset:
    """A copy of ``asset`` with each skin's joints in ``order`` and every joint index remapped.

    Raises:
        UsageError: unknown order, or one mesh is drawn by two skins that would need different permutations
            (its ``JOINTS_n`` values cannot follow both).
    """
    return permute_joints(asset, plan_reorder(asset, order))


def permute_joints(asset: Asset, plans: list[np.ndarray]) -> Asset:
    """A copy of ``asset`` whose skin ``s`` lists its old joints in the order ``plans[s]`` (``new_to_old`` (J,)).

    Inverse bind matrices and the ``joints`` of every primitive drawn by the skin follow, so the deformation is
    unchanged.

    Raises:
        UsageError: a mesh drawn by two skins whose plans differ.
    """
    out = copy.deepcopy(asset)
    for skin, new_to_old in zip(out.skins, plans):
        skin.joints = np.asarray(skin.joints)[new_to_old]
        skin.inverse_bind = np.asarray(skin.inverse_bind)[new_to_old]
    for mesh_index, old_to_new in _mesh_remaps(asset, plans).items():
        for primitive in out.meshes[mesh_index].primitives:
            if primitive.joints is not None:
                primitive.joints = remap_joints(primitive.joints, old_to_new)
    return out


def _mesh_remaps(asset: Asset, plans: list[np.ndarray]) -> dict[int, np.ndarray]:
    """``old_to_new`` (J,) int64 per mesh drawn by a skinned instance whose skin changes order."""
    remaps: dict[int, tuple[int, np.ndarray]] = {}
    for instance in asset.instances:
        if instance.skin is None:
            continue
        new_to_old = plans[instance.skin]
        old_to_new = np.empty_like(new_to_old)
        old_to_new[new_to_old] = np.arange(len(new_to_old))
        if instance.mesh in remaps:
            other_skin, other = remaps[instance.mesh]
            if not np.array_equal(other, old_to_new):
                raise UsageError(
                    f"mesh {instance.mesh} is drawn by skins {other_skin} and {instance.skin}, whose joints need "
                    f"different orders; give each skin its own copy of the mesh first"
                )
            continue
        remaps[instance.mesh] = (instance.skin, old_to_new)
    changed = {mesh: remap for mesh, (_, remap) in remaps.items() if np.any(remap != np.arange(len(remap)))}
    return changed


def remap_joints(joints: np.ndarray, old_to_new: np.ndarray) -> np.ndarray:
    """``(N, K)`` joint indices mapped through ``old_to_new`` (J,); indices outside ``0..J-1`` stay as they are.

    Returns:
        ``(N, K)`` array of the input's dtype.
    """
    joints = np.asarray(joints)
    inside = (joints >= 0) & (joints < len(old_to_new))
    mapped = old_to_new[np.where(inside, joints, 0)]
    return np.where(inside, mapped, joints).astype(joints.dtype)
