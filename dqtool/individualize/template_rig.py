"""Skeletons and skinned assets from joint positions: frames, local transforms, inverse bind matrices, skin
weights, and the ``walk`` and ``flex`` animations (the rigging half of the template rigs; the geometry is
:mod:`.template_mesh`).

Joint frames follow one rule: local +Y points from a joint to its child (to the mean direction of its children when
it has several), a leaf keeps its parent's frame, and local +Z is as close to world +Z (the facing direction) as
that allows (world +Y for bones that run along z, such as the foot).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..animation import rest_global_matrices
from ..mathx import quat
from ..model import Animation, Asset, Channel, Instance, Mesh, Nodes, Primitive, Skin, hierarchy_depth
from ..skinning.radii import distance_to_segments

FORWARD = np.array([0.0, 0.0, 1.0])
UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class Skeleton:
    """Joints in depth order (root first).

    Attributes:
        names: ``J`` joint names.
        parents: ``(J,)`` int64 parent joint index, -1 at the root; every parent comes before its children.
        heads: ``(J, 3)`` float64 bind-pose world positions.
    """

    names: list[str]
    parents: np.ndarray
    heads: np.ndarray

    @classmethod
    def from_tree(cls, parent_of: dict[str, str | None], heads: dict[str, np.ndarray]) -> Skeleton:
        """From ``{joint: parent or None}`` and ``{joint: (3,) position}``; joints sorted by depth (stable)."""
        names = list(parent_of)
        parents = np.array([names.index(p) if p is not None else -1 for p in parent_of.values()], dtype=np.int64)
        order = np.argsort(hierarchy_depth(parents), kind="stable")
        position = np.empty_like(order)
        position[order] = np.arange(len(order))
        sorted_parents = np.where(parents[order] >= 0, position[np.maximum(parents[order], 0)], -1)
        return cls([names[i] for i in order], sorted_parents, np.array([heads[names[i]] for i in order]))

    def limb_directions(self) -> np.ndarray:
        """``(J, 3)`` unit direction from each joint to its child (mean of the children's unit directions); zero
        for leaves."""
        directions = np.zeros_like(self.heads)
        for joint in range(len(self.names)):
            children = np.flatnonzero(self.parents == joint)
            if len(children):
                spans = self.heads[children] - self.heads[joint]
                mean = (spans / np.linalg.norm(spans, axis=1, keepdims=True)).mean(axis=0)
                directions[joint] = mean / np.linalg.norm(mean)
        return directions


def frame_rotation(direction: np.ndarray) -> np.ndarray:
    """``(4,)`` quaternion of the frame whose +Y is unit ``direction`` ``(3,)`` and whose +Z is nearest world +Z
    (world +Y when the bone runs within 37 degrees of z)."""
    reference = FORWARD if abs(direction @ FORWARD) < 0.8 else UP
    x_axis = np.cross(direction, reference)
    x_axis /= np.linalg.norm(x_axis)
    return quat.from_matrix3(np.stack([x_axis, direction, np.cross(x_axis, direction)], axis=1))


def world_rotations(skeleton: Skeleton) -> np.ndarray:
    """``(J, 4)`` rest world rotations by the rule of the module docstring."""
    directions = skeleton.limb_directions()
    rotations = np.tile([0.0, 0.0, 0.0, 1.0], (len(skeleton.names), 1))
    for joint, parent in enumerate(skeleton.parents):
        if np.any(directions[joint]):
            rotations[joint] = frame_rotation(directions[joint])
        elif parent >= 0:
            rotations[joint] = rotations[parent]
    return rotations


def skeleton_nodes(skeleton: Skeleton, rotations: np.ndarray, extra: Sequence[str] = ()) -> Nodes:
    """Joint nodes (indices 0..J-1, TRS local to their parent joint) followed by root nodes named ``extra``."""
    count = len(skeleton.names)
    parents = skeleton.parents
    parent_rotation = np.where((parents >= 0)[:, None], rotations[np.maximum(parents, 0)], [0.0, 0.0, 0.0, 1.0])
    parent_head = np.where((parents >= 0)[:, None], skeleton.heads[np.maximum(parents, 0)], 0.0)
    inverse = quat.conjugate(parent_rotation)
    total = count + len(extra)
    translation, rotation = np.zeros((total, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (total, 1))
    translation[:count] = quat.rotate(inverse, skeleton.heads - parent_head)
    rotation[:count] = quat.normalize(quat.multiply(inverse, rotations))
    return Nodes(
        names=list(skeleton.names) + list(extra),
        parents=np.concatenate([parents, -np.ones(len(extra), np.int64)]),
        translation=translation,
        rotation=rotation,
        scale=np.ones((total, 3)),
        extras=[{} for _ in range(total)],
    )


def rigid_inverse(matrices: np.ndarray) -> np.ndarray:
    """Exact inverse of rotation + translation (+ uniform scale) matrices ``(..., 4, 4)``."""
    linear = matrices[..., :3, :3]
    scale2 = np.einsum("...ij,...ij->...j", linear, linear)[..., :1, None]  # squared column length
    inverse_linear = np.swapaxes(linear, -1, -2) / scale2
    out = np.zeros_like(matrices)
    out[..., :3, :3] = inverse_linear
    out[..., :3, 3] = -(inverse_linear @ matrices[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def skinned_primitive(
    positions: np.ndarray,
    normals: np.ndarray,
    triangles: np.ndarray,
    joints: np.ndarray,
    weights: np.ndarray,
    texcoords: np.ndarray,
) -> Primitive:
    """A triangle primitive: positions, normals ``(N, 3)``, texcoords ``(N, 2)``, joints/weights ``(N, 4)``."""
    return Primitive(
        positions=positions.astype(np.float32),
        normals=normals.astype(np.float32),
        texcoords=[texcoords.astype(np.float32)],
        joints=joints,
        weights=weights,
        indices=triangles.reshape(-1).astype(np.int64),
    )


def skinned_asset(
    name: str,
    nodes: Nodes,
    joint_nodes: np.ndarray,
    inverse_bind: np.ndarray,
    primitive: Primitive,
    mesh_node: int,
    roots: list[int],
    animations: list[Animation],
) -> Asset:
    """One skin, one skinned mesh on node ``mesh_node``."""
    skin = Skin(name, np.asarray(joint_nodes, dtype=np.int64), inverse_bind, skeleton=int(joint_nodes[0]))
    return Asset(
        nodes=nodes,
        skins=[skin],
        meshes=[Mesh(name, [primitive])],
        instances=[Instance(node=mesh_node, mesh=0, skin=0)],
        animations=animations,
        scene_roots=roots,
        source_format="procedural",
    )


def rest_world(nodes: Nodes) -> np.ndarray:
    """``(Nn, 4, 4)`` rest world transforms."""
    return rest_global_matrices(Asset(nodes=nodes))


def axis_angle(axis: np.ndarray, degrees: np.ndarray) -> np.ndarray:
    """``(T,)`` angles about unit ``axis`` ``(3,)`` -> ``(T, 4)`` quaternions."""
    half = np.radians(np.asarray(degrees, dtype=np.float64))[:, None] / 2
    return np.concatenate([np.sin(half) * axis, np.cos(half)], axis=1)


def swing_axis(world: np.ndarray, node: int, child: int) -> np.ndarray:
    """The world axis about which a positive angle swings the bone ``node``->``child`` toward +Z (forward)."""
    bone = world[child, :3, 3] - world[node, :3, 3]
    axis = np.cross(bone, FORWARD)
    return axis / np.linalg.norm(axis)


def rotation_keys(
    nodes: Nodes, world: np.ndarray, node: int, turns: Sequence[tuple[np.ndarray, np.ndarray]]
) -> np.ndarray:
    """``(T, 4)`` local rotation keys of ``node``: its rest rotation followed by each ``(world axis (3,), degrees
    (T,))`` turn in order, the axes taken in the node's rest world frame (so they mean the same whatever the
    frame)."""
    rest_world_rotation = quat.from_matrix3(world[node, :3, :3] / np.linalg.norm(world[node, :3, 0]))
    keys = np.broadcast_to(nodes.rotation[node], (len(turns[0][1]), 4))
    for axis, degrees in turns:
        local_axis = quat.rotate(quat.conjugate(rest_world_rotation), axis)
        keys = quat.multiply(keys, axis_angle(local_axis / np.linalg.norm(local_axis), degrees))
    return quat.normalize(keys)


def animation(
    name: str, times: np.ndarray, rotations: dict[int, np.ndarray], translations: dict[int, np.ndarray]
) -> Animation:
    """LINEAR channels: rotation keys ``(T, 4)`` and translation keys ``(T, 3)`` by node."""
    channels = [Channel(n, "translation", times.copy(), v, "LINEAR") for n, v in translations.items()]
    channels += [Channel(n, "rotation", times.copy(), v, "LINEAR") for n, v in rotations.items()]
    return Animation(name, channels)


# --- animations ----------------------------------------------------------------------------------------------------

WALK_KEYS, WALK_SECONDS = 31, 1.0  # one gait cycle (two steps), 30 keys a second
WALK_SPEED = 1.3  # m/s along +Z: the pelvis translation carries the root motion
WALK_BOB = 0.01  # m: the pelvis drops this much twice a cycle
FLEX_KEYS, FLEX_SECONDS = 25, 2.0


def walk(nodes: Nodes, roles: dict[str, str], unit: float = 1.0) -> Animation:
    """``walk``: a loop of one gait cycle.  ``roles`` maps the human template's joint names (pelvis, hip_l, knee_l,
    ankle_l, foot_l, shoulder_l, elbow_l, wrist_l and _r) to the nodes that play them; ``unit`` is the root
    translation's length unit per metre (100 for a rig in centimetres)."""
    index = {name: i for i, name in enumerate(nodes.names)}
    node = {role: index[name] for role, name in roles.items()}
    world = rest_world(nodes)
    times = np.linspace(0.0, WALK_SECONDS, WALK_KEYS)
    phase = 2 * np.pi * times / WALK_SECONDS
    rotations = {}
    for side, offset in (("l", 0.0), ("r", np.pi)):
        step = phase + offset
        hip, knee, ankle, foot = (node[f"{j}_{side}"] for j in ("hip", "knee", "ankle", "foot"))
        shoulder, elbow, wrist = (node[f"{j}_{side}"] for j in ("shoulder", "elbow", "wrist"))
        swings = {  # node -> (bone end, degrees toward +Z): legs swing, knees bend in swing, arms counter-swing
            hip: (knee, 3.0 + 22.0 * np.sin(step)),
            knee: (ankle, -(5.0 + 27.5 * (1.0 + np.cos(step)))),
            ankle: (foot, 8.0 * np.sin(step)),
            shoulder: (elbow, -15.0 * np.sin(step)),
            elbow: (wrist, 20.0 - 10.0 * np.sin(step)),
        }
        for joint, (child, degrees) in swings.items():
            rotations[joint] = rotation_keys(nodes, world, joint, [(swing_axis(world, joint, child), degrees)])
    pelvis = node["pelvis"]
    rotations[pelvis] = rotation_keys(nodes, world, pelvis, [(np.array([0.0, 1.0, 0.0]), 4.0 * np.sin(phase))])
    travel = np.stack([np.zeros_like(times), -WALK_BOB * (1 - np.cos(2 * phase)) / 2, WALK_SPEED * times], axis=1)
    translations = {pelvis: nodes.translation[pelvis] + unit * travel}
    return animation("walk", times, rotations, translations)


def flex(nodes: Nodes, chain: Sequence[str], degrees: Sequence[float]) -> Animation:
    """``flex``: each joint of ``chain`` (with the next as its bone's end) swings 0 -> ``degrees`` -> 0 toward +Z
    over FLEX_SECONDS."""
    index = {name: i for i, name in enumerate(nodes.names)}
    world = rest_world(nodes)
    times = np.linspace(0.0, FLEX_SECONDS, FLEX_KEYS)
    ease = (1.0 - np.cos(2 * np.pi * times / FLEX_SECONDS)) / 2
    rotations = {}
    for joint, child, peak in zip(chain, chain[1:], degrees):
        axis = swing_axis(world, index[joint], index[child])
        rotations[index[joint]] = rotation_keys(nodes, world, index[joint], [(axis, peak * ease)])
    return animation("flex", times, rotations, {})


# --- skin weights --------------------------------------------------------------------------------------------------

# A joint's weight falls as exp(-(d - d_nearest) / (BLEND_SHARPNESS * d_nearest)) with its bone's distance d: along a
# straight limb at the surface (radius r) this hands over from one bone to the next over about ±0.6 r round the
# joint, close to the paper's profile Φ(x / 0.63 r), and the nearest bone always weighs most.
BLEND_SHARPNESS = 0.1
# Weights below this (after keeping the top four) are dropped and the rest renormalised.
MIN_WEIGHT = 1e-3


def bone_distances(points: np.ndarray, heads: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """``(N, J)`` float64 distance from each point to each joint's bones (the segments to its children; inf for a
    joint without children)."""
    distance = np.full((len(points), len(heads)), np.inf)
    for joint in np.unique(parents[parents >= 0]):
        children = np.flatnonzero(parents == joint)
        starts = np.repeat(heads[joint][None], len(children), axis=0)
        distance[:, joint] = distance_to_segments(points, starts, heads[children])
    return distance


def bone_weights(
    points: np.ndarray, heads: np.ndarray, parents: np.ndarray, influences: int = 4, min_falloff: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Smooth skin weights from the distances to the bone segments.

    Args:
        points: ``(N, 3)`` bind positions; heads: ``(J, 3)`` joint positions; parents: ``(J,)`` int64 (-1 root).
        influences: kept per vertex.
        min_falloff: the least distance over which a weight falls by 1/e; bones running side by side close under
            the surface (finger chains inside a mitten) need about an edge length, or their hand-over is a seam.

    Returns:
        joints ``(N, influences)`` int64 and weights ``(N, influences)`` float32 summing to 1, heaviest first;
        unused slots have weight 0 and name joint 0.
    """
    distance = bone_distances(points, heads, parents)
    nearest = distance.min(axis=1, keepdims=True)
    falloff = np.maximum(BLEND_SHARPNESS * nearest, max(min_falloff, 1e-9))
    raw = np.exp(-(distance - nearest) / falloff)
    order = np.argsort(-raw, axis=1, kind="stable")[:, :influences]
    kept = np.take_along_axis(raw, order, axis=1)
    kept = kept / kept.sum(axis=1, keepdims=True)
    kept = np.where(kept < MIN_WEIGHT, 0.0, kept)
    weights = (kept / kept.sum(axis=1, keepdims=True)).astype(np.float32)
    weights /= weights.sum(axis=1, keepdims=True)
    return np.where(weights > 0, order, 0).astype(np.int64), weights
