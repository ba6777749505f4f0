"""What each part of a written glTF costs in bytes, for bake's summary."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def view_bytes(view: dict[str, Any]) -> int:
    """Bytes a bufferView takes in the file: the encoded length of a meshopt-compressed one (its ``byteLength`` is
    the decoded size, in a fallback buffer that holds no bytes)."""
    from ..io.gltf.meshopt_decode import EXTENSIONS

    for name in EXTENSIONS:
        compressed = view.get("extensions", {}).get(name)
        if isinstance(compressed, dict) and "byteLength" in compressed:
            return int(compressed["byteLength"])
    return int(view["byteLength"])


def accessor_views(accessor: dict[str, Any]) -> list[int]:
    """The bufferViews an accessor reads: its dense data, and its sparse indices and values."""
    views = [accessor["bufferView"]] if "bufferView" in accessor else []
    sparse = accessor.get("sparse")
    if sparse:
        views += [sparse["indices"]["bufferView"], sparse["values"]["bufferView"]]
    return views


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
    ``images``) as the file stores them (the bufferViews each part's accessors read; meshopt-compressed ones by
    their encoded length), and ``file`` (the file(s) on disk, JSON and padding included). glTF only; {} otherwise."""
    path = Path(path)
    if path.suffix.lower() not in (".gltf", ".glb"):
        return {}
    from ..io.gltf import read_json  # here: a point cache's report needs no glTF module

    document = read_json(path)
    owner = accessor_owners(document)
    views = document.get("bufferViews", [])
    parts: dict[str, int] = {}
    counted: set[int] = set()  # a view shared by accessors is counted once, for the first
    for index, accessor in enumerate(document.get("accessors", [])):
        kind = owner.get(index, "other")
        for view in accessor_views(accessor):
            if view not in counted:
                counted.add(view)
                parts[kind] = parts.get(kind, 0) + view_bytes(views[view])
    images = sum(views[i["bufferView"]]["byteLength"] for i in document.get("images", []) if "bufferView" in i)
    if images:
        parts["images"] = images
    files = [path] + ([path.with_suffix(".bin")] if path.suffix.lower() == ".gltf" else [])
    parts["file"] = sum(p.stat().st_size for p in files if p.exists())
    return parts
