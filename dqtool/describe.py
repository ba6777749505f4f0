"""What ``dqtool inspect`` reports about an asset, as plain data (the JSON output's schema lives here).

JSON schema (stable; fields are only ever added):

- ``file``, ``format``: the input path and reader (``gltf``, ``usd``).
- ``skins[]``: ``index``, ``name``, ``joint_count``, ``roots`` (joint indices with no parent joint), ``root``
  (the first root's name), ``max_depth``, ``joints[]`` each with ``name``, ``node``, ``parent`` (index into this
  ``joints`` list, or null) and ``depth`` (0 at a root).
- ``meshes[]``: ``index``, ``name``, ``nodes`` (node indices carrying it), ``skins`` (skin indices deforming it),
  ``morph_target_count``, ``primitives[]`` each with ``vertex_count``, ``max_influences``, ``influence_slots``
  (K: the width of the joints/weights sets), ``attributes`` (names), ``morph_target_count``, ``triangle_count``,
  ``mode``.
- ``animations[]``: ``index``, ``name``, ``start``, ``end``, ``duration`` (seconds), ``channel_count``,
  ``interpolations`` (count per interpolation), ``paths`` (count per animated path).
- ``warnings[]``: what the reader repaired or noticed on the way in.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from .model import Asset, Primitive, hierarchy_depth


def describe(asset: Asset) -> dict[str, Any]:
    """The inspect report of ``asset`` (see the module docstring for the schema)."""
    return {
        "file": asset.source_path,
        "format": asset.source_format,
        "skins": [_skin(asset, i) for i in range(len(asset.skins))],
        "meshes": [_mesh(asset, i) for i in range(len(asset.meshes))],
        "animations": [_animation(asset, i) for i in range(len(asset.animations))],
        "warnings": list(asset.passthrough.get("warnings", [])),
    }


def _skin(asset: Asset, index: int) -> dict[str, Any]:
    skin = asset.skins[index]
    parents = skin.joint_parents(asset.nodes)
    depth = hierarchy_depth(parents)
    names = skin.joint_names(asset.nodes)
    roots = [int(j) for j in range(len(parents)) if parents[j] < 0]
    return {
        "index": index,
        "name": skin.name,
        "joint_count": len(skin),
        "roots": roots,
        "root": names[roots[0]] if roots else None,
        "max_depth": int(depth.max(initial=0)),
        "joints": [
            {
                "name": names[j],
                "node": int(skin.joints[j]),
                "parent": None if parents[j] < 0 else int(parents[j]),
                "depth": int(depth[j]),
            }
            for j in range(len(skin))
        ],
    }


def _primitive(primitive: Primitive) -> dict[str, Any]:
    return {
        "vertex_count": primitive.vertex_count,
        "max_influences": primitive.max_influences,
        "influence_slots": 0 if primitive.weights is None else int(primitive.weights.shape[1]),
        "attributes": attribute_names(primitive),
        "morph_target_count": len(primitive.targets),
        "triangle_count": int(len(primitive.triangles())),
        "mode": primitive.mode,
    }


def attribute_names(primitive: Primitive) -> list[str]:
    """glTF-style attribute names present on a primitive (``JOINTS_n`` / ``WEIGHTS_n`` counted in sets of 4)."""
    names = ["POSITION"]
    names += ["NORMAL"] if primitive.normals is not None else []
    names += ["TANGENT"] if primitive.tangents is not None else []
    names += [f"TEXCOORD_{i}" for i in range(len(primitive.texcoords))]
    names += [f"COLOR_{i}" for i in range(len(primitive.colors))]
    if primitive.weights is not None:
        sets = -(-primitive.weights.shape[1] // 4)
        names += [f"JOINTS_{i}" for i in range(sets)] + [f"WEIGHTS_{i}" for i in range(sets)]
    return names + sorted(primitive.attributes)


def _mesh(asset: Asset, index: int) -> dict[str, Any]:
    mesh = asset.meshes[index]
    carriers = [i for i in asset.instances if i.mesh == index]
    return {
        "index": index,
        "name": mesh.name,
        "nodes": [i.node for i in carriers],
        "skins": sorted({i.skin for i in carriers if i.skin is not None}),
        "morph_target_count": max((len(p.targets) for p in mesh.primitives), default=0),
        "primitives": [_primitive(p) for p in mesh.primitives],
    }


def _animation(asset: Asset, index: int) -> dict[str, Any]:
    animation = asset.animations[index]
    return {
        "index": index,
        "name": animation.name,
        "start": animation.start,
        "end": animation.end,
        "duration": animation.duration,
        "channel_count": len(animation.channels),
        "interpolations": dict(Counter(c.interpolation for c in animation.channels)),
        "paths": dict(Counter(c.path for c in animation.channels)),
    }
