"""What each part of a written glTF costs in bytes, for bake's summary."""

from __future__ import annotations

from pathlib import Path

COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def accessor_bytes(accessor) -> int:
    """Bytes an accessor's data takes: dense elements, plus sparse indices and values."""
    element = COMPONENT_BYTES[accessor.componentType] * COMPONENTS[accessor.type]
    size = element * accessor.count if accessor.bufferView is not None else 0
    if accessor.sparse is not None:
        sparse = accessor.sparse
        size += sparse.count * (COMPONENT_BYTES[sparse.indices.componentType] + element)
    return size


def size_breakdown(path: str | Path) -> dict[str, int]:
    """Bytes by part: ``morph targets``, ``weights animation``, ``skeletal animation``, ``mesh``, ``skins``,
    ``images``, and ``file`` (the whole file(s) on disk, JSON and padding included). glTF only; {} otherwise."""
    import pygltflib

    path = Path(path)
    if path.suffix.lower() not in (".gltf", ".glb"):
        return {}
    document = pygltflib.GLTF2().load(str(path))
    parts: dict[str, int] = {}
    owner: dict[int, str] = {}
    for mesh in document.meshes:
        for primitive in mesh.primitives:
            for index in [v for v in primitive.attributes.__dict__.values() if isinstance(v, int)]:
                owner[index] = "mesh"
            if primitive.indices is not None:
                owner[primitive.indices] = "mesh"
            for target in primitive.targets or []:
                for index in target.values() if isinstance(target, dict) else vars(target).values():
                    if isinstance(index, int):
                        owner[index] = "morph targets"
    for animation in document.animations:
        paths = {channel.sampler: channel.target.path for channel in animation.channels}
        for s, sampler in enumerate(animation.samplers):
            kind = "weights animation" if paths.get(s) == "weights" else "skeletal animation"
            owner.setdefault(sampler.input, kind)
            owner[sampler.output] = kind
    for skin in document.skins:
        if skin.inverseBindMatrices is not None:
            owner[skin.inverseBindMatrices] = "skins"
    for index, accessor in enumerate(document.accessors):
        kind = owner.get(index, "other")
        parts[kind] = parts.get(kind, 0) + accessor_bytes(accessor)
    images = sum(document.bufferViews[i.bufferView].byteLength for i in document.images if i.bufferView is not None)
    if images:
        parts["images"] = images
    files = [path] + ([path.with_suffix(".bin")] if path.suffix.lower() == ".gltf" else [])
    parts["file"] = sum(p.stat().st_size for p in files if p.exists())
    return parts
