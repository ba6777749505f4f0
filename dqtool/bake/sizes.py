"""What each part of a written glTF costs in bytes, for bake's summary."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def accessor_bytes(accessor: dict[str, Any]) -> int:
    """Bytes an accessor's data takes: dense elements, plus sparse indices and values."""
    from ..io.gltf.accessors import COMPONENT_DTYPES, TYPE_COMPONENTS

    element = COMPONENT_DTYPES[accessor["componentType"]].itemsize * TYPE_COMPONENTS[accessor["type"]]
    size = element * accessor["count"] if "bufferView" in accessor else 0
    sparse = accessor.get("sparse")
    if sparse:
        size += sparse["count"] * (COMPONENT_DTYPES[sparse["indices"]["componentType"]].itemsize + element)
    return size


def accessor_owners(document: dict[str, Any]) -> dict[int, str]:
    """Which part of the file each accessor belongs to, by accessor index."""
    owner: dict[int, str] = {}
    for mesh in document.get("meshes", []):
        for primitive in mesh["primitives"]:
            for index in primitive["attributes"].values():
                owner[index] = "mesh"
            if "indices" in primitive:
                owner[primitive["indices"]] = "mesh"
            for target in primitive.get("targets", []):
                for index in target.values():
                    owner[index] = "morph targets"
    for animation in document.get("animations", []):
        paths = {channel["sampler"]: channel["target"].get("path") for channel in animation["channels"]}
        for s, sampler in enumerate(animation["samplers"]):
            kind = "weights animation" if paths.get(s) == "weights" else "skeletal animation"
            owner.setdefault(sampler["input"], kind)
            owner[sampler["output"]] = kind
    for skin in document.get("skins", []):
        if "inverseBindMatrices" in skin:
            owner[skin["inverseBindMatrices"]] = "skins"
    return owner


def size_breakdown(path: str | Path) -> dict[str, int]:
    """Bytes by part (``morph targets``, ``weights animation``, ``skeletal animation``, ``mesh``, ``skins``,
    ``images``) and ``file`` (the file(s) on disk, JSON and padding included). glTF only; {} otherwise."""
    path = Path(path)
    if path.suffix.lower() not in (".gltf", ".glb"):
        return {}
    from ..io.gltf import read_json  # here: a point cache's report needs no glTF module

    document = read_json(path)
    owner = accessor_owners(document)
    parts: dict[str, int] = {}
    for index, accessor in enumerate(document.get("accessors", [])):
        kind = owner.get(index, "other")
        parts[kind] = parts.get(kind, 0) + accessor_bytes(accessor)
    views = document.get("bufferViews", [])
    images = sum(views[i["bufferView"]]["byteLength"] for i in document.get("images", []) if "bufferView" in i)
    if images:
        parts["images"] = images
    files = [path] + ([path.with_suffix(".bin")] if path.suffix.lower() == ".gltf" else [])
    parts["file"] = sum(p.stat().st_size for p in files if p.exists())
    return parts
