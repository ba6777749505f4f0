"""Turn posed results into outputs: one point array, one triangle mesh, or an Asset with static meshes.

:func:`with_static_meshes` is the pass both ``pose`` (one frame) and ``bake --mode full`` (one morph target per
frame) build on: the skinned instances leave, each replaced by an unskinned copy of its mesh on a new root node.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np

from . import animation as anim
from .errors import InputError
from .model import Asset, Instance, Mesh, Nodes, Primitive
from .skinning.pipeline import PosedPrimitive


def check_posed_finite(asset: Asset, posed: list[PosedPrimitive], when: float) -> None:
    """Refuse posed points that are NaN or infinite (the input's transforms overflow or are degenerate there).

    Raises:
        InputError: naming the input, the time and the first such mesh.
    """
    for item in posed:
        if not np.isfinite(item.deformed.positions).all():
            mesh = asset.meshes[item.instance.mesh]
            raise InputError(
                f"posing at {when:.6g} s gives NaN or infinity on mesh {item.instance.mesh} "
                f"{mesh.name!r} primitive {item.primitive_index}; nothing written",
                asset.source_path,
            )


def stacked_points(posed: list[PosedPrimitive], frame: int = 0) -> np.ndarray:
    """``(N, 3)`` float32: every skinned primitive's world positions, node order, then primitive, then vertex."""
    return np.concatenate([p.deformed.positions[frame] for p in posed]).astype(np.float32)


def merged_mesh(asset: Asset, posed: list[PosedPrimitive], frame: int = 0):
    """All posed primitives as one triangle mesh: ``(positions (N, 3), triangles (T, 3), normals (N, 3) | None)``."""
    positions, triangles, normals, offset = [], [], [], 0
    for item in posed:
        primitive = asset.meshes[item.instance.mesh].primitives[item.primitive_index]
        positions.append(item.deformed.positions[frame])
        triangles.append(primitive.triangles() + offset)
        normals.append(None if item.deformed.normals is None else item.deformed.normals[frame])
        offset += primitive.vertex_count
    merged_normals = None if any(n is None for n in normals) else np.concatenate(normals)
    return np.concatenate(positions), np.concatenate(triangles), merged_normals


def static_asset(asset: Asset, posed: list[PosedPrimitive], animation_index: int | None, time: float) -> Asset:
    """``asset`` at one time as a static scene: posed meshes in world space on new root nodes, every other node
    at its animated transform of that time; no skins, no animations; materials and the rest kept."""

    def posed_copy(item: PosedPrimitive, primitive: Primitive) -> Primitive:
        primitive.positions = item.deformed.positions[0].astype(np.float32)
        primitive.normals = None if item.deformed.normals is None else item.deformed.normals[0].astype(np.float32)
        if primitive.tangents is not None:
            primitive.tangents = (
                None
                if item.deformed.tangents is None
                else np.concatenate([item.deformed.tangents[0], primitive.tangents[:, 3:4]], axis=1).astype(np.float32)
            )
        primitive.targets = []
        return primitive

    out, _ = with_static_meshes(asset, posed, posed_copy, "posed")
    translation, rotation, scale = (a[0] for a in anim.local_trs(asset, animation_index, np.array([time])))
    count = len(asset.nodes)
    out.nodes.translation[:count], out.nodes.rotation[:count], out.nodes.scale[:count] = translation, rotation, scale
    if out.nodes.has_matrix is not None and animation_index is not None:
        animated = [c.node for c in asset.animations[animation_index].channels if c.path != "weights"]
        out.nodes.has_matrix[animated] = False  # their matrix is the rest pose; the sampled TRS is this time's
    out.animations = []
    out.passthrough.get("usd", {}).pop("source", None)  # a USD writer must not start from the skinned source
    return out


def with_static_meshes(
    asset: Asset,
    posed: list,
    make: Callable[..., Primitive],
    suffix: str,
) -> tuple[Asset, dict[int, int]]:
    """A copy of ``asset`` whose posed skinned instances are replaced by static meshes on new root nodes.

    Args:
        posed: items with ``instance`` and ``primitive_index`` (``PosedPrimitive``, bake's tracks).
        make: ``make(item, primitive)`` fills a copy of the source primitive (joints, weights and ``_DQ_*``
            attributes already removed) from the item and returns it.
        suffix: appended to the new meshes' and nodes' names.

    Returns:
        ``(asset, {old node: new node})``; skins no instance uses any more are dropped.
    """
    out = copy.deepcopy(asset)
    groups: dict[tuple[int, int], list[Primitive]] = {}
    for item in posed:
        primitive = copy.copy(asset.meshes[item.instance.mesh].primitives[item.primitive_index])
        primitive.joints = primitive.weights = None
        primitive.attributes = {k: v for k, v in primitive.attributes.items() if not k.startswith("_DQ_")}
        groups.setdefault((item.instance.node, item.instance.mesh), []).append(make(item, primitive))
    out.instances = [i for i in out.instances if (i.node, i.mesh) not in groups]
    new_nodes = {}
    for (node, mesh_index), primitives in groups.items():
        source = asset.meshes[mesh_index]
        out.meshes.append(Mesh(name=f"{source.name or 'mesh'}_{suffix}", primitives=primitives))
        new_nodes[node] = append_root_node(out, f"{asset.nodes.names[node] or 'node'}_{suffix}")
        out.instances.append(Instance(node=new_nodes[node], mesh=len(out.meshes) - 1, skin=None))
    _drop_unused_skins(out)
    return out, new_nodes


def _drop_unused_skins(asset: Asset) -> None:
    used = sorted({i.skin for i in asset.instances if i.skin is not None})
    asset.skins = [asset.skins[k] for k in used]
    remap = {old: new for new, old in enumerate(used)}
    for instance in asset.instances:
        instance.skin = None if instance.skin is None else remap[instance.skin]


def append_root_node(asset: Asset, name: str) -> int:
    """Add an identity node at the scene root; returns its index."""
    nodes = asset.nodes
    index = len(nodes)
    asset.nodes = Nodes(
        names=nodes.names + [name],
        parents=np.append(nodes.parents, -1),
        translation=np.vstack([nodes.translation, np.zeros((1, 3))]),
        rotation=np.vstack([nodes.rotation, [[0.0, 0.0, 0.0, 1.0]]]),
        scale=np.vstack([nodes.scale, np.ones((1, 3))]),
        matrix=None if nodes.matrix is None else np.concatenate([nodes.matrix, np.eye(4)[None]]),
        has_matrix=None if nodes.has_matrix is None else np.append(nodes.has_matrix, False),
        extras=(nodes.extras or [{} for _ in range(index)]) + [{}],
    )
    asset.scene_roots = list(asset.scene_roots) + [index]
    return index
