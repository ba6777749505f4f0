"""Broken variants of a rig, each breaking what one validation rule checks (and, where it can, nothing else).

Every helper takes an :class:`~dqtool.model.Asset` and returns a changed deep copy; the input is left alone.
``BREAKERS`` maps each rule code to the helper that should make it fire.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np

from dqtool.model import Animation, Asset, Channel, hierarchy_depth
from dqtool.rig.align import reorient
from dqtool.rig.reorder import permute_joints


def shuffled_joints(asset: Asset, seed: int = 0) -> Asset:
    """Every skin's joints in a random order that breaks parents-first (deformation unchanged).

    Skins of the same size get the same permutation, so a mesh shared by several skins stays consistent.
    """
    rng = np.random.default_rng(seed)
    by_size: dict[int, np.ndarray] = {}
    plans = []
    for skin in asset.skins:
        size = len(skin.joints)
        if size not in by_size:
            by_size[size] = _order_breaking_permutation(rng, skin.joint_parents(asset.nodes))
        plans.append(by_size[size])
    return permute_joints(asset, plans)


def _order_breaking_permutation(rng: np.random.Generator, parents: np.ndarray) -> np.ndarray:
    """A ``new_to_old`` permutation (J,) that puts some joint before its parent (reversed order if random fails)."""
    for _ in range(20):
        new_to_old = rng.permutation(len(parents))
        old_to_new = np.argsort(new_to_old)
        has_parent = parents >= 0
        if np.any(old_to_new[parents[has_parent]] > old_to_new[has_parent]):
            return new_to_old
    return np.arange(len(parents))[::-1].copy()


def unaligned_axis(asset: Asset, degrees: float = 90.0, about=(1.0, 0.0, 0.0)) -> Asset:
    """Every joint frame turned by ``degrees`` about a local axis, compensated (deformation unchanged).

    A quarter turn about a coordinate axis also works on joints with a non-uniform scale.
    """
    half = np.radians(degrees) / 2
    turn = np.append(np.sin(half) * np.asarray(about, dtype=np.float64), np.cos(half))
    corrections = np.tile([0.0, 0.0, 0.0, 1.0], (len(asset.nodes), 1))
    for skin in asset.skins:
        corrections[np.asarray(skin.joints, dtype=np.int64)] = turn
    return reorient(asset, corrections)


def _first_skinned(asset: Asset):
    """The first primitive with joints and weights drawn by a skinned instance."""
    for instance in asset.skinned_instances():
        for primitive in asset.meshes[instance.mesh].primitives:
            if primitive.weights is not None:
                return instance, primitive
    raise ValueError("no skinned primitive")


def _vertices(primitive, share: float, seed: int) -> np.ndarray:
    """A random ``share`` of the vertices (at least one) carrying weight, as indices."""
    rng = np.random.default_rng(seed)
    weighted = np.flatnonzero(np.asarray(primitive.weights).sum(axis=1) > 0)
    return rng.choice(weighted, size=max(1, int(share * len(weighted))), replace=False)


def unnormalised_weights(asset: Asset, share: float = 0.2, factor: float = 0.8, seed: int = 0) -> Asset:
    """``share`` of the first skinned primitive's vertices get weights summing to ``factor``."""
    out = copy.deepcopy(asset)
    _, primitive = _first_skinned(out)
    chosen = _vertices(primitive, share, seed)
    primitive.weights[chosen] *= np.float32(factor)
    return out


def negative_weight(asset: Asset, seed: int = 0) -> Asset:
    """One vertex gets a negative weight on an extra influence slot (its sum stays 1)."""
    out = copy.deepcopy(asset)
    _, primitive = _first_skinned(out)
    vertex = int(_vertices(primitive, 0.0, seed)[0])
    slot = int(np.argmin(primitive.weights[vertex]))
    top = int(np.argmax(primitive.weights[vertex]))
    primitive.weights[vertex, slot] -= np.float32(0.1)
    primitive.weights[vertex, top] += np.float32(0.1)
    return out


def joint_index_out_of_range(asset: Asset, seed: int = 0) -> Asset:
    """One vertex puts its weight on a joint index past the end of its skin."""
    out = copy.deepcopy(asset)
    instance, primitive = _first_skinned(out)
    vertex = int(_vertices(primitive, 0.0, seed)[0])
    top = int(np.argmax(primitive.weights[vertex]))
    primitive.joints[vertex, top] = len(out.skins[instance.skin].joints) + 3
    return out


def many_influences(asset: Asset) -> Asset:
    """Every vertex of the first skinned primitive spreads a fifth of its weight over four more joints."""
    out = copy.deepcopy(asset)
    instance, primitive = _first_skinned(out)
    count = len(out.skins[instance.skin].joints)
    n, k = primitive.weights.shape
    extra_joints = (np.asarray(primitive.joints)[:, :1] + np.arange(1, 5)) % max(count, 1)
    primitive.joints = np.concatenate([primitive.joints, extra_joints], axis=1).astype(primitive.joints.dtype)
    primitive.weights = np.concatenate([primitive.weights * 0.8, np.full((n, 4), 0.05, np.float32)], axis=1)
    return out


def hard_weights(asset: Asset) -> Asset:
    """Every vertex of the first skinned primitive follows its top-weighted joint alone (seams at every boundary)."""
    out = copy.deepcopy(asset)
    _, primitive = _first_skinned(out)
    rows = np.arange(primitive.vertex_count)
    top = np.argmax(primitive.weights, axis=1)
    weights = np.zeros_like(primitive.weights)
    weights[rows, top] = 1.0
    primitive.weights = weights
    return out


def far_top_joint(asset: Asset) -> Asset:
    """Blended vertices get the joint whose bone is farthest from them as their top joint (weights swapped)."""
    from dqtool.rig.rules import SkinnedPrimitive, ValidationContext
    from dqtool.rig.rules.bones import bone_distances

    out = copy.deepcopy(asset)
    instance, primitive = _first_skinned(out)
    mesh_primitives = out.meshes[instance.mesh].primitives
    item = SkinnedPrimitive(instance.skin, instance.node, instance.mesh, mesh_primitives.index(primitive), primitive)
    farthest = np.argmax(bone_distances(ValidationContext(out), item), axis=1)
    rows = np.arange(primitive.vertex_count)
    top = np.argmax(primitive.weights, axis=1)
    primitive.joints[rows, top] = farthest
    if primitive.weights.shape[1] > 1:  # keep the vertex blended: the second slot gets a share
        second = (top + 1) % primitive.weights.shape[1]
        primitive.weights[rows, second] = np.maximum(primitive.weights[rows, second], np.float32(0.1))
        primitive.weights /= primitive.weights.sum(axis=1, keepdims=True)
    return out


def non_uniform_scale_key(asset: Asset, scale=(1.0, 1.5, 1.0)) -> Asset:
    """The first joint gets a non-uniform scale at the last key of a scale channel (one is added if needed)."""
    out = copy.deepcopy(asset)
    node = int(out.skins[0].joints[0])
    if not out.animations:
        out.animations.append(Animation("broken", []))
    animation = out.animations[0]
    for channel in animation.channels:
        if channel.node == node and channel.path == "scale":
            values = np.array(channel.values, dtype=np.float64)
            if channel.interpolation == "CUBICSPLINE":
                values[-1, 1] = scale
            else:
                values[-1] = scale
            channel.values = values
            return out
    times = np.array([animation.start, max(animation.end, animation.start + 1.0)])
    rest = np.asarray(out.nodes.scale[node], dtype=np.float64)
    animation.channels.append(Channel(node, "scale", times, np.stack([rest, rest * scale]), "LINEAR"))
    return out


def joint_outside_hierarchy(asset: Asset) -> Asset:
    """A new root node, apart from the skeleton's tree, is appended to skin 0's joints (weighted by nothing)."""
    out = copy.deepcopy(asset)
    nodes = out.nodes
    nodes.names.append("stray_joint")
    nodes.parents = np.append(nodes.parents, -1)
    nodes.translation = np.vstack([nodes.translation, [[0.0, 0.0, 0.0]]])
    nodes.rotation = np.vstack([nodes.rotation, [[0.0, 0.0, 0.0, 1.0]]])
    nodes.scale = np.vstack([nodes.scale, [[1.0, 1.0, 1.0]]])
    if nodes.matrix is not None:
        nodes.matrix = np.concatenate([nodes.matrix, np.eye(4)[None]])
    if nodes.has_matrix is not None:
        nodes.has_matrix = np.append(nodes.has_matrix, False)
    nodes.extras.append({})
    out.scene_roots.append(len(nodes) - 1)
    skin = out.skins[0]
    skin.joints = np.append(skin.joints, len(nodes) - 1)
    skin.inverse_bind = np.concatenate([skin.inverse_bind, np.eye(4)[None]])
    return out


def moved_bind_pose(asset: Asset, share_of_size: float = 0.05) -> Asset:
    """Skin 0's deepest joint gets an inverse bind matrix moved by ``share_of_size`` of the joints' extent."""
    out = copy.deepcopy(asset)
    skin = out.skins[0]
    joint = int(np.argmax(hierarchy_depth(skin.joint_parents(out.nodes))))
    positions = np.linalg.inv(skin.inverse_bind)[:, :3, 3]
    extent = float(np.linalg.norm(np.ptp(positions, axis=0))) or 1.0
    shift = np.eye(4)
    shift[:3, 3] = share_of_size * extent * np.array([1.0, 0.5, 0.25])
    skin.inverse_bind = np.array(skin.inverse_bind)
    skin.inverse_bind[joint] = skin.inverse_bind[joint] @ shift
    return out


def duplicate_joint(asset: Asset) -> Asset:
    """Skin 0 lists its first joint a second time, at the end."""
    out = copy.deepcopy(asset)
    skin = out.skins[0]
    skin.joints = np.append(skin.joints, skin.joints[0])
    skin.inverse_bind = np.concatenate([skin.inverse_bind, skin.inverse_bind[:1]])
    return out


def scaled_joint(asset: Asset) -> Asset:
    """The first skin's middle joint gets a rest scale of 1.2 along x (its bind pose, the inverse bind matrices,
    unchanged)."""
    out = copy.deepcopy(asset)
    joints = np.asarray(out.skins[0].joints)
    node = int(joints[len(joints) // 2])
    out.nodes.scale = np.array(out.nodes.scale, dtype=np.float64)
    out.nodes.scale[node] = (1.2, 1.0, 1.0)
    return out


def linear_usd_skinning_method(asset: Asset) -> Asset:
    """Every skinned primitive says ``skel:skinningMethod = classicLinear``, as a USD skin read without the
    attribute does."""
    out = copy.deepcopy(asset)
    for instance in out.skinned_instances():
        for primitive in out.meshes[instance.mesh].primitives:
            primitive.extras["usd:skinningMethod"] = "classicLinear"
    return out


BREAKERS: dict[str, Callable[[Asset], Asset]] = {
    "DQ001": shuffled_joints,
    "DQ002": shuffled_joints,
    "DQ003": unaligned_axis,
    "DQ004": unnormalised_weights,
    "DQ005": far_top_joint,
    "DQ006": non_uniform_scale_key,
    "DQ007": negative_weight,
    "DQ008": joint_index_out_of_range,
    "DQ009": many_influences,
    "DQ010": hard_weights,
    "DQ011": moved_bind_pose,
    "DQ012": joint_outside_hierarchy,
    "DQ013": duplicate_joint,
    "DQ014": hard_weights,
    "DQ015": scaled_joint,
    "DQ016": many_influences,  # with --target three (4 influences)
    "DQ017": linear_usd_skinning_method,
}
# Options a rule needs to run at all.
RULE_OPTIONS: dict[str, dict] = {"DQ016": {"target": "three"}}
