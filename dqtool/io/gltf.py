"""glTF 2.0 reader and writer: ``.gltf`` (external, data-URI buffers) and ``.glb``.

:func:`read_gltf` turns a file into an :class:`~dqtool.model.Asset`; :func:`write_gltf` builds a fresh document
from an Asset: nodes, meshes, skins and animations come from the model, accessors and bufferViews are rebuilt into
one buffer, and everything the model does not interpret is copied back from what the reader kept:

- ``asset.passthrough["gltf"]``: the top-level document parts (``asset``, ``materials``, ``textures``, ``images``,
  ``samplers``, ``cameras``, ``extensions``, ``extras``, ``extensionsUsed``, ``extensionsRequired``, ``scenes``,
  ``scene``) as plain JSON values.  Images stored in bufferViews lose their ``bufferView`` key here and their
  bytes go to ``asset.passthrough["gltf_image_bytes"]`` (``{image index: bytes}``); the writer stores them again.
- ``Nodes.extras[i]``, ``Skin.extras``, ``Mesh.extras``, ``Primitive.extras``, ``Animation.extras``: the glTF object
  minus the keys the model owns (so ``{"extras": ..., "extensions": ..., "camera": ..., "weights": ...}``).  A
  node's default morph weights are therefore ``Nodes.extras[i].get("weights")``; ``extras.targetNames`` of a mesh
  moves to ``Mesh.target_names``.

Decoding covers every component type, normalized integers, byteStride, sparse accessors, accessors without a
bufferView and KHR_mesh_quantization (values are dequantized; a node scale that compensates stays on the node).
Files that need an extension dqtool cannot decode (Draco, meshopt, ...) are refused with :class:`InputError`.

The JSON is parsed and written with :mod:`json` and the GLB container framed here rather than through pygltflib's
document classes: their dataclasses-json decoding takes seconds for a file of a few thousand objects (4 s for the
924-node RecursiveSkeletons sample), a hundred times the rest of the read.  The tests use pygltflib as the
independent reader and to build their hand-made documents.
"""

from __future__ import annotations

import base64
import binascii
import copy
import json
import os
import re
import struct
from pathlib import Path
from typing import Any, Callable
from urllib.parse import quote, unquote, unquote_to_bytes

import numpy as np

from dqtool import __version__
from dqtool.errors import InputError, UsageError
from dqtool.io import paths
from dqtool.io.gltf_accessors import (
    ARRAY_BUFFER,
    ELEMENT_ARRAY_BUFFER,
    SHORT,
    BufferBuilder,
    SparseEncoding,
    encode_sparse_if_smaller,
    quantize_normalized,
    read_accessor,
)
from dqtool.mathx import quat
from dqtool.model import (
    ANIMATION_PATHS,
    INTERPOLATIONS,
    TRS_PATHS,
    Animation,
    Asset,
    Channel,
    Instance,
    Mesh,
    Nodes,
    Primitive,
    Skin,
    hierarchy_depth,
)

__all__ = ["read_gltf", "write_gltf", "encode_sparse_if_smaller", "SparseEncoding"]

GLB_MAGIC = b"glTF"
QUANTIZATION = "KHR_mesh_quantization"
# Extensions that only concern materials, textures or lights: a file requiring them still has plain geometry.
PASSIVE_EXTENSIONS = {
    QUANTIZATION,
    "KHR_texture_transform",
    "KHR_texture_basisu",
    "EXT_texture_webp",
    "EXT_texture_avif",
    "KHR_lights_punctual",
}
# Optional extensions whose data lives in accessors or bufferViews the writer rebuilds: their references would go
# stale, so the writer drops them (compressed geometry keeps its uncompressed fallback).
REBUILT_DATA_EXTENSIONS = {
    "KHR_draco_mesh_compression",
    "EXT_meshopt_compression",
    "KHR_meshopt_compression",
    "EXT_mesh_gpu_instancing",
    "EXT_structural_metadata",
}
PASSTHROUGH_KEYS = (
    "asset", "extensionsUsed", "extensionsRequired", "extensions", "extras", "scene", "scenes",
    "materials", "textures", "images", "samplers", "cameras",
)  # fmt: skip
NODE_KEYS = {"name", "children", "translation", "rotation", "scale", "matrix", "mesh", "skin"}
SKIN_KEYS = {"name", "joints", "inverseBindMatrices", "skeleton"}
MESH_KEYS = {"name", "primitives", "weights"}
PRIMITIVE_KEYS = {"attributes", "indices", "mode", "material", "targets"}
ANIMATION_KEYS = {"name", "channels", "samplers"}
# What the writer takes back from the extras dicts: the glTF properties the model does not own.
EXTENSIBLE_KEYS = {"extras", "extensions"}
NODE_EXTRA_KEYS = EXTENSIBLE_KEYS | {"camera", "weights"}
NUMBERED_ATTRIBUTE = re.compile(r"^(TEXCOORD|COLOR|JOINTS|WEIGHTS)_(\d+)$")
QUANTIZABLE_TARGETS = {"POSITION", "NORMAL", "TANGENT"}
PATH_COMPONENTS = {"translation": 3, "rotation": 4, "scale": 3}
MAX_SKIN_JOINTS = 65536  # JOINTS_n are at most unsigned shorts: a skin cannot use more joints
UINT16_INDEX_LIMIT = 65534  # 65535 is the primitive restart value, not allowed as an index


# ======================================================================================================= reading


def read_gltf(path: str | Path) -> Asset:
    """Read a ``.gltf`` or ``.glb`` file.

    Args:
        path: the file; external buffers are resolved relative to it (percent-encoded URIs allowed).

    Returns:
        the Asset, with ``source_format="gltf"`` and what the model does not hold in ``passthrough``.

    Raises:
        InputError: unreadable or invalid file, missing or truncated buffer, out-of-range accessor, an extension
            that cannot be decoded, a joint index beyond its skin.
    """
    path = Path(path)
    doc, glb_chunk = _load_document(path)
    _check_extensions(doc, path)
    buffers = _load_buffers(doc, glb_chunk, path)
    _check_image_uris(doc, path)
    read = _accessor_reader(doc, buffers, path)
    nodes = _read_nodes(doc, path)
    skins = [_read_skin(skin, i, read, len(nodes), path) for i, skin in enumerate(doc.get("skins", []))]
    meshes = [_read_mesh(mesh, i, read, path) for i, mesh in enumerate(doc.get("meshes", []))]
    instances = _read_instances(doc, len(skins), len(meshes), path)
    _check_joint_indices(doc, instances, skins, read, path)
    animations = [
        _read_animation(animation, i, read, doc, meshes, path) for i, animation in enumerate(doc.get("animations", []))
    ]
    parts, image_bytes = _passthrough(doc, buffers, path)
    return Asset(
        nodes=nodes,
        skins=skins,
        meshes=meshes,
        instances=instances,
        animations=animations,
        scene_roots=_scene_roots(doc, nodes, path),
        source_format="gltf",
        source_path=str(path),
        passthrough={"gltf": parts, "gltf_image_bytes": image_bytes, "gltf_folder": str(path.parent.absolute()),
                     "referenced_files": _referenced_files(doc, path)},
    )


def _referenced_files(doc: dict[str, Any], path: Path) -> list[str]:
    """Absolute paths of the external buffers and images a document refers to (not data URIs)."""
    uris = [item.get("uri") for key in ("buffers", "images") for item in doc.get(key, []) if isinstance(item, dict)]
    return [str((path.parent / unquote(u)).absolute()) for u in uris if isinstance(u, str) and _is_relative_file(u)]


def _is_relative_file(uri: str) -> bool:
    return not uri.startswith("data:") and "://" not in uri and not uri.startswith("/")


def _fail(message: str, path: Path) -> InputError:
    return InputError(message, str(path))


def read_json(path: str | Path) -> dict[str, Any]:
    """The JSON document of a ``.gltf`` or ``.glb`` as a plain dict (no buffers read).

    Raises:
        InputError: not readable, not glTF JSON.
    """
    return _load_document(Path(path))[0]


def _load_document(path: Path) -> tuple[dict[str, Any], bytes | None]:
    """The JSON document as a plain dict and the GLB binary chunk, if any."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise _fail(f"cannot read the file: {exc.strerror or exc}", path) from exc
    json_bytes, bin_chunk = _split_glb(data, path) if data[:4] == GLB_MAGIC else (data, None)
    try:
        doc = json.loads(json_bytes.decode("utf-8-sig"))
    except UnicodeDecodeError as exc:
        raise _fail(f"not a glTF file: the JSON is not UTF-8 ({exc.reason})", path) from exc
    except json.JSONDecodeError as exc:
        raise _fail(f"invalid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}", path) from exc
    if not isinstance(doc, dict):
        raise _fail("invalid glTF: the JSON top level is not an object", path)
    return doc, bin_chunk


def _split_glb(data: bytes, path: Path) -> tuple[bytes, bytes | None]:
    """The JSON chunk and the BIN chunk (or None) of a GLB container; other chunk types are skipped."""
    if len(data) < 12:
        raise _fail("truncated GLB: no complete header", path)
    _, version, length = struct.unpack_from("<4sII", data)
    if version != 2:
        raise _fail(f"GLB version {version} is not supported (only 2)", path)
    if length > len(data):
        raise _fail(f"truncated GLB: the header says {length} bytes, the file has {len(data)}", path)
    chunks: list[tuple[bytes, bytes]] = []
    offset = 12
    while offset + 8 <= length:
        size, kind = struct.unpack_from("<I4s", data, offset)
        if offset + 8 + size > length:
            raise _fail(f"truncated GLB: chunk {len(chunks)} ({kind!r}) runs past the end of the file", path)
        chunks.append((kind, data[offset + 8 : offset + 8 + size]))
        offset += 8 + size
    if not chunks or chunks[0][0] != b"JSON":
        raise _fail("invalid GLB: the first chunk is not JSON", path)
    binary = [payload for kind, payload in chunks[1:] if kind == b"BIN\0"]
    return chunks[0][1], binary[0] if binary else None


def _check_extensions(doc: dict[str, Any], path: Path) -> None:
    """Refuse files that require an extension whose data dqtool cannot decode."""
    unreadable = [
        name
        for name in doc.get("extensionsRequired", [])
        if name not in PASSIVE_EXTENSIONS and not name.startswith("KHR_materials_")
    ]
    if not unreadable:
        return
    for m, mesh in enumerate(doc.get("meshes", [])):
        for p, primitive in enumerate(mesh.get("primitives", [])):
            used = sorted(set(primitive.get("extensions", {})) & set(unreadable))
            if used:
                raise _fail(f"mesh {m} primitive {p} is stored with {used[0]}, which dqtool cannot decode", path)
    raise _fail(f"the file requires extension {', '.join(sorted(unreadable))}, which dqtool cannot decode", path)


def _load_buffers(doc: dict[str, Any], glb_chunk: bytes | None, path: Path) -> list[bytes]:
    """The bytes of every buffer, checked against its byteLength (an external file is read only that far)."""
    buffers = []
    for i, buffer in enumerate(_list(doc, "buffers", path)):
        if not isinstance(buffer, dict):
            raise _fail(f"buffer {i} is not an object", path)
        length = buffer.get("byteLength")
        if not isinstance(length, int) or isinstance(length, bool) or length < 0:
            raise _fail(f"buffer {i} has an invalid byteLength {length!r}", path)
        uri = buffer.get("uri")
        if uri is None:
            if i != 0 or glb_chunk is None:
                raise _fail(f"buffer {i} has no uri and there is no GLB binary chunk", path)
            data = glb_chunk
        elif not isinstance(uri, str):
            raise _fail(f"buffer {i} uri {uri!r} is not a string", path)
        elif uri.startswith("data:"):
            data = _decode_data_uri(uri, f"buffer {i}", path)
        else:
            data = _read_external(uri, length, f"buffer {i} uri", path)
        if len(data) < length:
            raise _fail(f"buffer {i} is truncated: {len(data)} bytes, byteLength says {length}", path)
        buffers.append(bytes(data))
    return buffers


def _list(doc: dict[str, Any], key: str, path: Path) -> list[Any]:
    items = doc.get(key, [])
    if not isinstance(items, list):
        raise _fail(f"{key} is not a list", path)
    return items


def _decode_data_uri(uri: str, where: str, path: Path) -> bytes:
    header, comma, payload = uri.partition(",")
    if not comma:
        raise _fail(f"{where}: malformed data URI (no comma)", path)
    try:
        if header.endswith(";base64"):
            return base64.b64decode(payload, validate=False)
        return unquote_to_bytes(payload)
    except (binascii.Error, ValueError) as exc:
        raise _fail(f"{where}: data URI is not valid base64 ({exc})", path) from exc


def _read_external(uri: str, length: int, where: str, path: Path) -> bytes:
    """The first ``length`` bytes of the file a relative URI names, inside the asset's folder (``dqtool.io.paths``)."""
    paths.refuse_scheme(uri, where, path)
    file = paths.inside_folder(Path(unquote(uri)), where, path, uri)
    return paths.read_regular(file, length, where, path, uri)


def _check_image_uris(doc: dict[str, Any], path: Path) -> None:
    """Image files are not read, but an image URI must still name a file inside the asset's folder."""
    for i, image in enumerate(_list(doc, "images", path)):
        uri = image.get("uri") if isinstance(image, dict) else None
        if isinstance(uri, str) and not uri.startswith("data:"):
            paths.refuse_scheme(uri, f"image {i} uri", path)
            paths.inside_folder(Path(unquote(uri)), f"image {i} uri", path, uri)


def _accessor_reader(doc: dict[str, Any], buffers: list[bytes], path: Path) -> Callable[[int], np.ndarray]:
    """``read(index) -> (count, C)`` decoded accessor (a fresh copy each call; decoding is cached)."""
    cache: dict[int, np.ndarray] = {}

    def read(index: int) -> np.ndarray:
        if not isinstance(index, int):
            raise _fail(f"accessor reference {index!r} is not an index", path)
        if index not in cache:
            cache[index] = read_accessor(doc, buffers, index, path)
        return cache[index].copy()

    return read


def _vector(node: dict[str, Any], key: str, default: list[float], where: str, path: Path) -> list[float]:
    value = node.get(key, default)
    if not isinstance(value, list) or len(value) != len(default):
        raise _fail(f"{where}: {key} must be {len(default)} numbers, got {value!r}", path)
    return value


def _read_nodes(doc: dict[str, Any], path: Path) -> Nodes:
    raw = doc.get("nodes", [])
    count = len(raw)
    parents = np.full(count, -1, dtype=np.int64)
    for i, node in enumerate(raw):
        for child in node.get("children", []):
            if not isinstance(child, int) or not 0 <= child < count:
                raise _fail(f"node {i}: child {child!r} does not exist (the file has {count} nodes)", path)
            if parents[child] >= 0:
                raise _fail(f"node {child} has two parents (nodes {parents[child]} and {i})", path)
            parents[child] = i
    try:
        hierarchy_depth(parents)
    except ValueError:
        node = _node_on_cycle(parents)
        raise _fail(f"node {node} {_name(raw[node])!r}: the node hierarchy has a cycle through it", path) from None
    translation = np.array([_vector(n, "translation", [0.0] * 3, f"node {i}", path) for i, n in enumerate(raw)])
    rotation = np.array([_vector(n, "rotation", [0.0, 0.0, 0.0, 1.0], f"node {i}", path) for i, n in enumerate(raw)])
    scale = np.array([_vector(n, "scale", [1.0] * 3, f"node {i}", path) for i, n in enumerate(raw)])
    nodes = Nodes(
        names=[str(n.get("name", "")) for n in raw],
        parents=parents,
        translation=translation.reshape(count, 3).astype(np.float64),
        rotation=rotation.reshape(count, 4).astype(np.float64),
        scale=scale.reshape(count, 3).astype(np.float64),
        has_matrix=np.array(["matrix" in n for n in raw], dtype=bool).reshape(count),
        extras=[{k: copy.deepcopy(v) for k, v in n.items() if k not in NODE_KEYS} for n in raw],
    )
    if nodes.has_matrix.any():
        _set_matrices(nodes, raw, path)
    return nodes


def _node_on_cycle(parents: np.ndarray) -> int:
    """A node on a cycle of a parent array that has one (each node visited once: linear time)."""
    state = np.zeros(len(parents), dtype=np.int8)  # 0 not seen, 1 on the walk from `start`, 2 reaches a root
    for start in range(len(parents)):
        walk, node = [], start
        while node >= 0 and state[node] == 0:
            state[node] = 1
            walk.append(node)
            node = int(parents[node])
        if node >= 0 and state[node] == 1:
            return node
        state[walk] = 2
    raise ValueError("the hierarchy has no cycle")


def _name(node: Any) -> str:
    return str(node.get("name", "")) if isinstance(node, dict) else ""


def _set_matrices(nodes: Nodes, raw: list[dict[str, Any]], path: Path) -> None:
    """Store matrix nodes' matrices and their TRS decomposition (other rows: the TRS composed)."""
    which = np.flatnonzero(nodes.has_matrix)
    columns = [_vector(raw[i], "matrix", [0.0] * 16, f"node {i}", path) for i in which]
    matrices = np.array(columns, dtype=np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)  # glTF is column-major
    nodes.matrix = quat.compose(nodes.translation, nodes.rotation, nodes.scale)
    nodes.matrix[which] = matrices
    t, r, s = quat.decompose(matrices)
    nodes.translation[which], nodes.rotation[which], nodes.scale[which] = t, r, s


def _read_skin(skin: dict[str, Any], index: int, read: Callable, node_count: int, path: Path) -> Skin:
    joints = _skin_joints(skin, index, node_count, path)
    if "inverseBindMatrices" in skin:
        accessor = skin["inverseBindMatrices"]
        flat = read(accessor)
        if flat.shape != (len(joints), 16):
            raise _fail(
                f"skin {index}: inverseBindMatrices accessor {accessor} holds {len(flat)} elements of "
                f"{flat.shape[1]} components, expected {len(joints)} MAT4",
                path,
            )
        inverse_bind = flat.astype(np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)
    else:
        inverse_bind = np.tile(np.eye(4), (len(joints), 1, 1))
    skeleton = skin.get("skeleton")
    return Skin(
        name=str(skin.get("name", "")),
        joints=joints,
        inverse_bind=inverse_bind,
        skeleton=int(skeleton) if skeleton is not None else None,
        extras={k: copy.deepcopy(v) for k, v in skin.items() if k not in SKIN_KEYS},
    )


def _skin_joints(skin: dict[str, Any], index: int, node_count: int, path: Path) -> np.ndarray:
    """A skin's joint node indices, checked (list of distinct existing nodes, at most MAX_SKIN_JOINTS) in linear
    time before anything is allocated for them."""
    raw = skin.get("joints", [])
    if not isinstance(raw, list) or not all(isinstance(j, int) and not isinstance(j, bool) for j in raw):
        raise _fail(f"skin {index}: joints must be a list of node indices", path)
    if len(raw) > min(node_count, MAX_SKIN_JOINTS):
        raise _fail(f"skin {index}: {len(raw)} joints, more than the file's {node_count} nodes or the "
                    f"{MAX_SKIN_JOINTS} a skin can index", path)
    joints = np.asarray(raw, dtype=np.int64).reshape(-1)
    bad = joints[(joints < 0) | (joints >= node_count)]
    if len(bad):
        raise _fail(f"skin {index}: joint node {int(bad[0])} does not exist (the file has {node_count} nodes)", path)
    unique, counts = np.unique(joints, return_counts=True)
    if len(unique) < len(joints):
        raise _fail(f"skin {index}: joint node {int(unique[counts > 1][0])} is listed more than once", path)
    return joints


def _read_mesh(mesh: dict[str, Any], index: int, read: Callable, path: Path) -> Mesh:
    primitives = [
        _read_primitive(primitive, f"mesh {index} primitive {p}", read, path)
        for p, primitive in enumerate(mesh.get("primitives", []))
    ]
    target_count = max((len(p.targets) for p in primitives), default=0)
    weights = np.asarray(mesh.get("weights", [0.0] * target_count), dtype=np.float64).reshape(-1)
    extras = {k: copy.deepcopy(v) for k, v in mesh.items() if k not in MESH_KEYS}
    target_names: list[str] = []
    if isinstance(extras.get("extras"), dict) and "targetNames" in extras["extras"]:
        target_names = [str(name) for name in extras["extras"].pop("targetNames")]
        if not extras["extras"]:
            del extras["extras"]
    return Mesh(
        name=str(mesh.get("name", "")), primitives=primitives, weights=weights, target_names=target_names, extras=extras
    )


def _read_primitive(primitive: dict[str, Any], where: str, read: Callable, path: Path) -> Primitive:
    attributes = dict(primitive.get("attributes", {}))
    if "POSITION" not in attributes:
        raise _fail(f"{where} has no POSITION attribute", path)
    positions = read(attributes["POSITION"])
    vertex_count = len(positions)
    if vertex_count == 0:
        raise _fail(f"{where}: POSITION accessor {attributes['POSITION']} has no vertices", path)
    if not np.all(np.isfinite(positions)):
        first = int(np.argmax(~np.all(np.isfinite(positions), axis=1)))
        raise _fail(f"{where}: POSITION accessor {attributes['POSITION']} has a non-finite value at vertex {first}",
                    path)

    def attribute(name: str, accessor: int, components: tuple[int, ...] | None = None) -> np.ndarray:
        values = read(accessor)
        if len(values) != vertex_count:
            raise _fail(
                f"{where}: {name} accessor {accessor} has {len(values)} elements, POSITION has {vertex_count}", path
            )
        if components is not None and values.shape[1] not in components:
            raise _fail(f"{where}: {name} accessor {accessor} has {values.shape[1]} components", path)
        return values

    numbered = _numbered_attributes(attributes, where, path)
    joints = [attribute(n, attributes[n], (4,)) for n in numbered["JOINTS"]]
    weights = [attribute(n, attributes[n], (4,)) for n in numbered["WEIGHTS"]]
    known = {"POSITION", "NORMAL", "TANGENT"}.union(*numbered.values())
    return Primitive(
        positions=attribute("POSITION", attributes["POSITION"], (3,)).astype(np.float32),
        normals=_optional(attributes, "NORMAL", lambda a: attribute("NORMAL", a, (3,)).astype(np.float32)),
        tangents=_optional(attributes, "TANGENT", lambda a: attribute("TANGENT", a, (4,)).astype(np.float32)),
        texcoords=[attribute(n, attributes[n], (2,)).astype(np.float32) for n in numbered["TEXCOORD"]],
        colors=[attribute(n, attributes[n], (3, 4)).astype(np.float32) for n in numbered["COLOR"]],
        joints=np.concatenate(joints, axis=1).astype(np.int64) if joints else None,
        weights=np.concatenate(weights, axis=1).astype(np.float32) if weights else None,
        indices=_read_indices(primitive, where, read, vertex_count, path),
        mode=int(primitive.get("mode", 4)),
        targets=[
            {name: _squeeze(attribute(f"target {t} {name}", a)).astype(np.float32) for name, a in target.items()}
            for t, target in enumerate(primitive.get("targets", []))
        ],
        attributes={name: _squeeze(attribute(name, a)) for name, a in attributes.items() if name not in known},
        material=int(primitive["material"]) if primitive.get("material") is not None else None,
        extras={k: copy.deepcopy(v) for k, v in primitive.items() if k not in PRIMITIVE_KEYS},
    )


def _numbered_attributes(attributes: dict[str, int], where: str, path: Path) -> dict[str, list[str]]:
    """Names of the TEXCOORD_n, COLOR_n, JOINTS_n, WEIGHTS_n attributes, each kind sorted by n."""
    found: dict[str, list[tuple[int, str]]] = {"TEXCOORD": [], "COLOR": [], "JOINTS": [], "WEIGHTS": []}
    for name in attributes:
        match = NUMBERED_ATTRIBUTE.match(name)
        if match:
            found[match.group(1)].append((int(match.group(2)), name))
    ordered = {kind: [name for _, name in sorted(items)] for kind, items in found.items()}
    joint_sets = [int(n.split("_")[1]) for n in ordered["JOINTS"]]
    weight_sets = [int(n.split("_")[1]) for n in ordered["WEIGHTS"]]
    if joint_sets != weight_sets:
        raise _fail(f"{where}: JOINTS sets {joint_sets} do not match WEIGHTS sets {weight_sets}", path)
    return ordered


def _optional(attributes: dict[str, int], name: str, decode: Callable[[int], np.ndarray]) -> np.ndarray | None:
    return decode(attributes[name]) if name in attributes else None


def _squeeze(values: np.ndarray) -> np.ndarray:
    """``(N, 1)`` -> ``(N,)``; other shapes unchanged."""
    return values[:, 0] if values.ndim == 2 and values.shape[1] == 1 else values


def _read_indices(
    primitive: dict[str, Any], where: str, read: Callable, vertex_count: int, path: Path
) -> np.ndarray | None:
    if primitive.get("indices") is None:
        return None
    accessor = primitive["indices"]
    values = read(accessor)
    if values.shape[1] != 1 or values.dtype.kind != "u":
        raise _fail(f"{where}: indices accessor {accessor} is not a SCALAR of unsigned integers", path)
    indices = values[:, 0].astype(np.int64)
    if len(indices) and indices.max() >= vertex_count:
        raise _fail(
            f"{where}: indices accessor {accessor} holds vertex {int(indices.max())} but there are {vertex_count}",
            path,
        )
    return indices


def _read_instances(doc: dict[str, Any], skin_count: int, mesh_count: int, path: Path) -> list[Instance]:
    instances = []
    for i, node in enumerate(doc.get("nodes", [])):
        if node.get("mesh") is None:
            continue
        mesh, skin = node["mesh"], node.get("skin")
        if not isinstance(mesh, int) or not 0 <= mesh < mesh_count:
            raise _fail(f"node {i}: mesh {mesh!r} does not exist (the file has {mesh_count})", path)
        if skin is not None and (not isinstance(skin, int) or not 0 <= skin < skin_count):
            raise _fail(f"node {i}: skin {skin!r} does not exist (the file has {skin_count})", path)
        instances.append(Instance(node=i, mesh=mesh, skin=skin))
    return instances


def _check_joint_indices(
    doc: dict[str, Any], instances: list[Instance], skins: list[Skin], read: Callable, path: Path
) -> None:
    """Every JOINTS_n value of a skinned primitive must index its skin's joints."""
    for instance in instances:
        if instance.skin is None:
            continue
        joint_count = len(skins[instance.skin])
        for p, primitive in enumerate(doc["meshes"][instance.mesh].get("primitives", [])):
            for name, accessor in primitive.get("attributes", {}).items():
                if not name.startswith("JOINTS_"):
                    continue
                largest = int(read(accessor).max(initial=0))
                if largest >= joint_count:
                    raise _fail(
                        f"mesh {instance.mesh} primitive {p}: {name} accessor {accessor} holds joint index "
                        f"{largest} but skin {instance.skin} (node {instance.node}) has {joint_count} joints",
                        path,
                    )


def _read_animation(
    animation: dict[str, Any], index: int, read: Callable, doc: dict[str, Any], meshes: list[Mesh], path: Path
) -> Animation:
    samplers = animation.get("samplers", [])
    channels = []
    for c, channel in enumerate(animation.get("channels", [])):
        target = channel.get("target", {})
        node, target_path = target.get("node"), target.get("path")
        if node is None or target_path not in ANIMATION_PATHS:
            continue  # e.g. KHR_animation_pointer: nothing the model can hold
        where = f"animation {index} channel {c}"
        if not isinstance(node, int) or not 0 <= node < len(doc.get("nodes", [])):
            raise _fail(f"{where}: target node {node!r} does not exist", path)
        sampler_index = channel.get("sampler")
        if not isinstance(sampler_index, int) or not 0 <= sampler_index < len(samplers):
            raise _fail(f"{where}: sampler {sampler_index!r} does not exist", path)
        sampler = samplers[sampler_index]
        interpolation = sampler.get("interpolation", "LINEAR")
        if interpolation not in INTERPOLATIONS:
            raise _fail(f"{where}: unknown interpolation {interpolation!r}", path)
        times = read(sampler.get("input"))[:, 0].astype(np.float64)
        output = sampler.get("output")
        values = _shape_output(read(output).astype(np.float64), len(times), target_path, interpolation, path,
                               f"{where}: output accessor {output}")  # fmt: skip
        _check_weight_count(values, target_path, node, doc, meshes, where, path)
        channels.append(Channel(node, target_path, times, values, interpolation))
    extras = {k: copy.deepcopy(v) for k, v in animation.items() if k not in ANIMATION_KEYS}
    return Animation(name=str(animation.get("name", "")), channels=channels, extras=extras)


def _shape_output(
    values: np.ndarray, key_count: int, target_path: str, interpolation: str, path: Path, where: str
) -> np.ndarray:
    """Sampler output ``(E, C)`` -> ``(T, C)``, or ``(T, 3, C)`` for CUBICSPLINE; weights get C = target count."""
    per_key = 3 if interpolation == "CUBICSPLINE" else 1
    if target_path == "weights":
        if values.shape[1] != 1 or key_count == 0 or values.shape[0] % (key_count * per_key):
            raise _fail(f"{where}: {values.shape[0]} weights do not split into {key_count} keys", path)
        components = values.shape[0] // (key_count * per_key)
        values = values.reshape(key_count * per_key, components)
    elif values.shape[1] != PATH_COMPONENTS[target_path]:
        expected = PATH_COMPONENTS[target_path]
        raise _fail(f"{where}: {target_path} needs {expected} components, has {values.shape[1]}", path)
    if values.shape[0] != key_count * per_key:
        raise _fail(f"{where}: {values.shape[0]} values for {key_count} keys ({interpolation})", path)
    return values.reshape(key_count, 3, -1) if per_key == 3 else values


def _check_weight_count(
    values: np.ndarray, target_path: str, node: int, doc: dict[str, Any], meshes: list[Mesh], where: str, path: Path
) -> None:
    """A weights channel must animate exactly the node's mesh's morph targets."""
    mesh = doc["nodes"][node].get("mesh")
    if target_path != "weights" or mesh is None:
        return
    expected = len(meshes[mesh].weights)
    if values.shape[-1] != expected:
        raise _fail(f"{where}: animates {values.shape[-1]} morph weights but mesh {mesh} has {expected}", path)


def _scene_roots(doc: dict[str, Any], nodes: Nodes, path: Path) -> list[int]:
    scenes = doc.get("scenes", [])
    if not scenes:
        return [int(i) for i in np.flatnonzero(nodes.parents < 0)]
    scene = doc.get("scene", 0)
    if not isinstance(scene, int) or not 0 <= scene < len(scenes):
        raise _fail(f"default scene {scene!r} does not exist (the file has {len(scenes)})", path)
    roots = [int(i) for i in scenes[scene].get("nodes", [])]
    bad = [r for r in roots if not 0 <= r < len(nodes)]
    if bad:
        raise _fail(f"scene {scene}: node {bad[0]} does not exist", path)
    return roots


def _passthrough(doc: dict[str, Any], buffers: list[bytes], path: Path) -> tuple[dict[str, Any], dict[int, bytes]]:
    """The document parts the model does not hold, and the bytes of images stored in bufferViews."""
    parts = {key: copy.deepcopy(doc[key]) for key in PASSTHROUGH_KEYS if key in doc}
    image_bytes: dict[int, bytes] = {}
    for i, image in enumerate(parts.get("images", [])):
        view_index = image.pop("bufferView", None)
        if view_index is None:
            continue
        view = _element(doc, "bufferViews", view_index, f"image {i}: bufferView", path)
        start, length = view.get("byteOffset", 0), view.get("byteLength", 0)
        buffer_index = view.get("buffer", 0)
        data = buffers[buffer_index] if isinstance(buffer_index, int) and 0 <= buffer_index < len(buffers) else b""
        if not isinstance(start, int) or not isinstance(length, int) or min(start, length) < 0 \
                or start + length > len(data):
            raise _fail(f"image {i}: bufferView {view_index} lies outside its buffer", path)
        image_bytes[i] = data[start : start + length]
    return parts, image_bytes


def _element(doc: dict[str, Any], key: str, index: Any, label: str, path: Path) -> dict[str, Any]:
    items = doc.get(key, [])
    if not isinstance(index, int) or not 0 <= index < len(items):
        raise _fail(f"{label} {index!r} does not exist (the file has {len(items)})", path)
    return items[index]


# ======================================================================================================= writing


def write_gltf(
    asset: Asset, path: str | Path, *, quantize_targets: bool = False, sparse: bool = True,
    destination: str | Path | None = None,
) -> None:
    """Write ``asset`` as ``.glb`` (one binary file) or ``.gltf`` (JSON plus ``<stem>.bin`` beside it).

    Vertex data is written as float32 (JOINTS as uint8/uint16 in sets of 4, indices as uint16/uint32), so a
    quantized input comes back as floats and ``KHR_mesh_quantization`` leaves the extension lists.

    Args:
        asset: what to write (from any reader).
        path: destination; the suffix picks the container.
        quantize_targets: store morph target deltas whose values all lie in [-1, 1] as normalized int16
            (``KHR_mesh_quantization``, then listed as used and required); larger deltas stay float.
        sparse: store a morph target delta, or a morph weights animation output, as a sparse accessor when that
            is smaller (:func:`encode_sparse_if_smaller`): baked targets are zero on most vertices, and a baked
            weights animation has one non-zero weight per key.
        destination: where the file will finally live when ``path`` is a staging path (``dqtool.io.files.save``);
            relative image URIs are rewritten to point from there to the images the input referred to.

    Raises:
        UsageError: the suffix is neither ``.gltf`` nor ``.glb``.
        ValueError: the asset cannot be expressed in glTF (cyclic hierarchy, joint index above 65535, NaN).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gltf", ".glb"):
        raise UsageError(f"a glTF file must end in .gltf or .glb, not {path.suffix or '(no suffix)'}", str(path))
    parts = copy.deepcopy(asset.passthrough.get("gltf", {}))
    builder = BufferBuilder()
    writer = _DocumentWriter(builder, quantize_targets=quantize_targets, sparse=sparse)
    doc: dict[str, Any] = {"asset": _asset_info(parts)}
    doc.update({key: parts[key] for key in ("materials", "textures", "samplers", "cameras") if parts.get(key)})
    doc.update(_kept(parts, EXTENSIBLE_KEYS))
    doc["images"] = _images(parts, asset.passthrough.get("gltf_image_bytes", {}), builder)
    _rebase_image_uris(doc["images"], asset.passthrough.get("gltf_folder"), Path(destination or path).parent)
    material_count = len(parts.get("materials", []))
    doc["meshes"] = [writer.mesh(mesh, material_count) for mesh in asset.meshes]
    doc["skins"] = [writer.skin(skin) for skin in asset.skins]
    doc["animations"] = [writer.animation(animation) for animation in asset.animations if animation.channels]
    doc["nodes"] = _node_dicts(asset)
    doc["scenes"], doc["scene"] = _scenes(asset, parts)
    doc["extensionsUsed"], doc["extensionsRequired"] = _extension_lists(parts, writer.quantized)
    dropped = sorted(REBUILT_DATA_EXTENSIONS.intersection(parts.get("extensionsUsed", [])))
    if dropped:
        asset.passthrough.setdefault("warnings", []).append(
            f"{', '.join(dropped)} not written: its data refers to accessors that the rewrite renumbers")
    blob = builder.blob()
    doc["accessors"], doc["bufferViews"] = builder.accessors, builder.buffer_views
    if blob:
        doc["buffers"] = [{"byteLength": len(blob)}]
        if suffix == ".gltf":
            bin_name = path.stem + ".bin"
            doc["buffers"][0]["uri"] = quote(bin_name)
            path.with_name(bin_name).write_bytes(blob)
    text = _serialize({key: value for key, value in doc.items() if value not in (None, [], {})},
                      indent=1 if suffix == ".gltf" else None)  # fmt: skip
    if suffix == ".gltf":
        path.write_text(text, encoding="utf-8")
    else:
        path.write_bytes(_glb_bytes(text.encode("utf-8"), blob))


def _asset_info(parts: dict[str, Any]) -> dict[str, Any]:
    info = dict(parts.get("asset") or {})
    info["version"] = "2.0"
    info["generator"] = f"dqtool {__version__}"
    return info


def _images(parts: dict[str, Any], image_bytes: dict[int, bytes], builder: BufferBuilder) -> list[dict[str, Any]]:
    """The passthrough images, those that lived in bufferViews stored again in the new buffer."""
    images = parts.get("images", [])
    for i, image in enumerate(images):
        if i in image_bytes:
            image.pop("uri", None)
            image["bufferView"] = builder.add_view(bytes(image_bytes[i]))
    return images


def _rebase_image_uris(images: list[dict[str, Any]], source_folder: str | None, folder: Path) -> None:
    """Make relative image URIs point from ``folder`` to the files they named next to the source document (those
    that exist: a missing texture keeps its URI as the source had it)."""
    if source_folder is None or Path(source_folder) == folder.absolute():
        return
    for image in images:
        uri = image.get("uri")
        if isinstance(uri, str) and _is_relative_file(uri):
            target = Path(source_folder) / unquote(uri)
            if target.is_file():
                image["uri"] = quote(Path(os.path.relpath(target, folder.absolute())).as_posix())


def _extension_lists(parts: dict[str, Any], quantized: bool) -> tuple[list[str], list[str]]:
    """extensionsUsed and extensionsRequired: the input's, minus the extensions the rewrite removed."""
    dropped = REBUILT_DATA_EXTENSIONS | {QUANTIZATION}
    used = [name for name in parts.get("extensionsUsed", []) if name not in dropped]
    required = [name for name in parts.get("extensionsRequired", []) if name not in dropped]
    if quantized:
        used.append(QUANTIZATION)
        required.append(QUANTIZATION)
    return used, required


def _kept(obj: dict[str, Any], allowed: set[str]) -> dict[str, Any]:
    """A deep copy of the glTF properties in ``allowed`` of ``obj`` (a reader's extras), minus rebuilt-data extensions.

    Filtering by the glTF schema keeps another format's bookkeeping out of the document.
    """
    out = {k: copy.deepcopy(v) for k, v in (obj or {}).items() if k in allowed}
    if isinstance(out.get("extensions"), dict):
        out["extensions"] = {k: v for k, v in out["extensions"].items() if k not in REBUILT_DATA_EXTENSIONS}
        if not out["extensions"]:
            del out["extensions"]
    return out


class _DocumentWriter:
    """Turns model objects into glTF dicts, putting their arrays into one :class:`BufferBuilder`."""

    def __init__(self, builder: BufferBuilder, *, quantize_targets: bool, sparse: bool) -> None:
        self.builder = builder
        self.quantize_targets = quantize_targets
        self.sparse = sparse
        self.quantized = False

    def mesh(self, mesh: Mesh, material_count: int) -> dict[str, Any]:
        out = _kept(mesh.extras, EXTENSIBLE_KEYS)
        if mesh.name:
            out["name"] = mesh.name
        out["primitives"] = [self.primitive(p, material_count) for p in mesh.primitives]
        if len(mesh.weights):
            out["weights"] = np.asarray(mesh.weights, dtype=np.float64).tolist()
        if mesh.target_names:
            extras = out.setdefault("extras", {})
            if isinstance(extras, dict):
                extras["targetNames"] = [str(name) for name in mesh.target_names]
        return out

    def primitive(self, primitive: Primitive, material_count: int) -> dict[str, Any]:
        out = _kept(primitive.extras, EXTENSIBLE_KEYS)
        out["attributes"] = self.vertex_attributes(primitive)
        if primitive.indices is not None and len(primitive.indices):
            out["indices"] = self.indices(np.asarray(primitive.indices))
        out["mode"] = int(primitive.mode)
        if primitive.material is not None and 0 <= primitive.material < material_count:
            out["material"] = int(primitive.material)
        if primitive.targets:
            out["targets"] = [self.target(t) for t in primitive.targets]
        return out

    def vertex_attributes(self, primitive: Primitive) -> dict[str, int]:
        add = self.builder.add_accessor
        attributes = {"POSITION": add(_float32(primitive.positions), target=ARRAY_BUFFER, min_max=True)}
        if primitive.normals is not None:
            attributes["NORMAL"] = add(_float32(primitive.normals), target=ARRAY_BUFFER)
        if primitive.tangents is not None:
            attributes["TANGENT"] = add(_float32(primitive.tangents), target=ARRAY_BUFFER)
        for i, texcoord in enumerate(primitive.texcoords):
            attributes[f"TEXCOORD_{i}"] = add(_float32(texcoord), target=ARRAY_BUFFER)
        for i, color in enumerate(primitive.colors):
            attributes[f"COLOR_{i}"] = add(_float32(color), target=ARRAY_BUFFER)
        if primitive.joints is not None and primitive.weights is not None:
            attributes.update(self.skin_attributes(primitive.joints, primitive.weights))
        for name, values in primitive.attributes.items():
            if name not in attributes:
                attributes[name] = add(_custom_attribute(values), target=ARRAY_BUFFER)
        return attributes

    def skin_attributes(self, joints: np.ndarray, weights: np.ndarray) -> dict[str, int]:
        """JOINTS_n / WEIGHTS_n in sets of 4 columns: ``(N, K)`` int joints and float weights."""
        joints = np.asarray(joints, dtype=np.int64)
        weights = np.asarray(weights, dtype=np.float32)
        if joints.shape != weights.shape:
            raise ValueError(f"joints {joints.shape} and weights {weights.shape} differ in shape")
        columns = joints.shape[1] + (-joints.shape[1] % 4)
        joints = np.pad(joints, ((0, 0), (0, columns - joints.shape[1])))
        weights = np.pad(weights, ((0, 0), (0, columns - weights.shape[1])))
        largest = int(joints.max(initial=0))
        if joints.min(initial=0) < 0 or largest > 65535:
            raise ValueError(f"joint indices must lie in 0..65535, got up to {largest}")
        joint_dtype = np.uint8 if largest <= 255 else np.uint16
        out = {}
        for n in range(columns // 4):
            block = slice(4 * n, 4 * n + 4)
            out[f"JOINTS_{n}"] = self.builder.add_accessor(joints[:, block].astype(joint_dtype), target=ARRAY_BUFFER)
            out[f"WEIGHTS_{n}"] = self.builder.add_accessor(weights[:, block], target=ARRAY_BUFFER)
        return out

    def indices(self, indices: np.ndarray) -> int:
        dtype = np.uint16 if int(indices.max(initial=0)) <= UINT16_INDEX_LIMIT else np.uint32
        return self.builder.add_accessor(indices.astype(dtype), target=ELEMENT_ARRAY_BUFFER)

    def target(self, target: dict[str, np.ndarray]) -> dict[str, int]:
        """One morph target: each delta dense or sparse, float32 or (``quantize_targets``) normalized int16."""
        out = {}
        for name, delta in target.items():
            values = _float32(delta)
            normalized = self.quantize_targets and name in QUANTIZABLE_TARGETS and bool(np.all(np.abs(values) <= 1))
            if normalized:
                values = quantize_normalized(values, SHORT)
                self.quantized = True
            sparse = encode_sparse_if_smaller(values) if self.sparse else None
            out[name] = self.builder.add_accessor(
                values, target=ARRAY_BUFFER, normalized=normalized, min_max=name == "POSITION", sparse=sparse
            )
        return out

    def skin(self, skin: Skin) -> dict[str, Any]:
        out = _kept(skin.extras, EXTENSIBLE_KEYS)
        if skin.name:
            out["name"] = skin.name
        joints = np.asarray(skin.joints, dtype=np.int64)
        out["joints"] = joints.tolist()
        if len(joints):
            column_major = np.asarray(skin.inverse_bind, dtype=np.float64).transpose(0, 2, 1).reshape(-1, 16)
            out["inverseBindMatrices"] = self.builder.add_accessor(_float32(column_major), accessor_type="MAT4")
        if skin.skeleton is not None:
            out["skeleton"] = int(skin.skeleton)
        return out

    def animation(self, animation: Animation) -> dict[str, Any]:
        """One animation, one sampler per channel; channels with equal key times share the input accessor."""
        out = _kept(animation.extras, EXTENSIBLE_KEYS)
        if animation.name:
            out["name"] = animation.name
        inputs: dict[bytes, int] = {}
        out["samplers"], out["channels"] = [], []
        for channel in animation.channels:
            times = _float32(channel.times).reshape(-1)
            key = times.tobytes()
            if key not in inputs:
                inputs[key] = self.builder.add_accessor(times, min_max=True)
            rows = _output_rows(channel)
            sparse = encode_sparse_if_smaller(rows) if self.sparse and channel.path == "weights" else None
            output = self.builder.add_accessor(rows, sparse=sparse)
            out["samplers"].append({"input": inputs[key], "output": output, "interpolation": channel.interpolation})
            out["channels"].append(
                {"sampler": len(out["samplers"]) - 1, "target": {"node": int(channel.node), "path": channel.path}}
            )
        return out


def _float32(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=np.float32)


def _custom_attribute(values: np.ndarray) -> np.ndarray:
    """Keep int8/uint8/int16/uint16 custom attributes as they are, write everything else as float32."""
    values = np.asarray(values)
    if values.dtype in (np.int8, np.uint8, np.int16, np.uint16):
        return np.ascontiguousarray(values)
    return _float32(values)


def _output_rows(channel: Channel) -> np.ndarray:
    """Sampler output: ``(T*k, C)`` float32 for TRS, ``(T*k*C,)`` for weights (k = 3 for CUBICSPLINE)."""
    values = np.asarray(channel.values, dtype=np.float64)
    if channel.path == "weights":
        return _float32(values.reshape(-1))
    return _float32(values.reshape(-1, values.shape[-1]))


def _node_dicts(asset: Asset) -> list[dict[str, Any]]:
    nodes = asset.nodes
    parents = np.asarray(nodes.parents, dtype=np.int64)
    hierarchy_depth(parents)  # raises ValueError on a cycle
    children: list[list[int]] = [[] for _ in range(len(nodes))]
    for child in np.flatnonzero(parents >= 0):
        children[parents[child]].append(int(child))
    animated = {int(c.node) for a in asset.animations for c in a.channels if c.path in TRS_PATHS}
    instances = {instance.node: instance for instance in asset.instances}
    out = []
    for i in range(len(nodes)):
        node = _kept(nodes.extras[i] if i < len(nodes.extras) else {}, NODE_EXTRA_KEYS)
        if nodes.names[i]:
            node["name"] = nodes.names[i]
        if children[i]:
            node["children"] = children[i]
        node.update(_local_transform(nodes, i, i in animated))
        if i in instances:
            node["mesh"] = int(instances[i].mesh)
            if instances[i].skin is not None:
                node["skin"] = int(instances[i].skin)
        out.append(node)
    return out


def _local_transform(nodes: Nodes, i: int, animated: bool) -> dict[str, list[float]]:
    """``matrix`` for a matrix node whose TRS was not changed (and is not animated), else the non-default TRS."""
    t, r, s = (np.asarray(a[i], dtype=np.float64) for a in (nodes.translation, nodes.rotation, nodes.scale))
    if nodes.has_matrix is not None and nodes.matrix is not None and nodes.has_matrix[i] and not animated:
        matrix = np.asarray(nodes.matrix[i], dtype=np.float64)
        dt, dr, ds = quat.decompose(matrix)
        if np.array_equal(dt, t) and np.array_equal(dr, r) and np.array_equal(ds, s):
            return {"matrix": matrix.T.reshape(-1).tolist()}
    out = {}
    if np.any(t != 0):
        out["translation"] = t.tolist()
    if np.any(r != (0.0, 0.0, 0.0, 1.0)):
        out["rotation"] = r.tolist()
    if np.any(s != 1):
        out["scale"] = s.tolist()
    return out


def _scenes(asset: Asset, parts: dict[str, Any]) -> tuple[list[dict[str, Any]], int]:
    """The input's scenes with the default scene's nodes set to ``asset.scene_roots`` (only true roots kept)."""
    parents = np.asarray(asset.nodes.parents)

    def roots_among(candidates) -> list[int]:
        return [int(n) for n in candidates if isinstance(n, (int, np.integer)) and 0 <= n < len(parents)
                and parents[n] < 0]  # fmt: skip

    scenes = parts.get("scenes") or [{}]
    default = parts.get("scene", 0) if parts.get("scenes") else 0
    for scene in scenes:
        scene["nodes"] = roots_among(scene.get("nodes", []))
    scenes[default]["nodes"] = roots_among(asset.scene_roots) or roots_among(range(len(parents)))
    for scene in scenes:
        if not scene["nodes"]:
            del scene["nodes"]  # glTF forbids an empty list
    return scenes, default


def _serialize(doc: dict[str, Any], *, indent: int | None) -> str:
    """JSON text; raises ValueError on NaN/infinity and TypeError on anything that is not plain JSON (numpy)."""
    return json.dumps(doc, allow_nan=False, indent=indent, separators=(",", ": ") if indent else (",", ":"))


def _glb_bytes(json_bytes: bytes, blob: bytes) -> bytes:
    """A GLB container: 12-byte header, JSON chunk padded with spaces, BIN chunk (if any) padded with zeros."""
    json_chunk = json_bytes + b" " * (-len(json_bytes) % 4)
    chunks = struct.pack("<I4s", len(json_chunk), b"JSON") + json_chunk
    if blob:
        bin_chunk = blob + b"\0" * (-len(blob) % 4)
        chunks += struct.pack("<I4s", len(bin_chunk), b"BIN\0") + bin_chunk
    return struct.pack("<4sII", GLB_MAGIC, 2, 12 + len(chunks)) + chunks
