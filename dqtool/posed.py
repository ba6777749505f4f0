"""Turn the result of posing one frame into outputs: one point array, one triangle mesh, or a static Asset."""

from __future__ import annotations

import copy

import numpy as np

from .model import Asset, Instance, Mesh, Nodes, Primitive
from .skinning.pipeline import PosedPrimitive


def stacked_points(asset: Asset, posed: list[PosedPrimitive], frame: int = 0) -> np.ndarray:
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


def static_asset(asset: Asset, posed: list[PosedPrimitive], frame: int = 0) -> Asset:
    """A copy of ``asset`` where each posed primitive is a static mesh in world space on a new root node.

    The skins, animations and the posed instances are dropped; materials and everything else are kept.
    """
    out = copy.deepcopy(asset)
    posed_keys = {(p.instance.node, p.instance.mesh) for p in posed}
    out.instances = [i for i in out.instances if (i.node, i.mesh) not in posed_keys]
    out.animations = []
    out.skins = []
    for instance in out.instances:
        instance.skin = None
    by_instance: dict[tuple[int, int], list[Primitive]] = {}
    for item in posed:
        source = asset.meshes[item.instance.mesh].primitives[item.primitive_index]
        primitive = copy.copy(source)
        primitive.positions = item.deformed.positions[frame].astype(np.float32)
        primitive.normals = None if item.deformed.normals is None else item.deformed.normals[frame].astype(np.float32)
        if source.tangents is not None and item.deformed.tangents is not None:
            primitive.tangents = np.concatenate(
                [item.deformed.tangents[frame], source.tangents[:, 3:4]], axis=1).astype(np.float32)
        primitive.joints = primitive.weights = None
        primitive.targets = []
        primitive.attributes = {k: v for k, v in source.attributes.items() if not k.startswith("_DQ_")}
        by_instance.setdefault((item.instance.node, item.instance.mesh), []).append(primitive)
    for (node, mesh_index), primitives in by_instance.items():
        out.meshes.append(Mesh(name=f"{asset.meshes[mesh_index].name or 'mesh'}_posed", primitives=primitives))
        new_node = _append_root_node(out, f"{asset.nodes.names[node] or 'node'}_posed")
        out.instances.append(Instance(node=new_node, mesh=len(out.meshes) - 1, skin=None))
    return out


def _append_root_node(asset: Asset, name: str) -> int:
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
