"""glTF 2.0 writer: :func:`write_gltf` builds a fresh ``.gltf`` or ``.glb`` document from an Asset.

Nodes, meshes, skins and animations come from the model, accessors and bufferViews are rebuilt into one buffer, and
everything the model does not interpret is copied back from what the reader (:mod:`dqtool.io.gltf`) kept in
``asset.passthrough["gltf"]`` and the ``extras`` dicts; see that module for what is kept where.
"""

from __future__ import annotations

import copy
import json
import os
import struct
from pathlib import Path
from typing import Any
from urllib.parse import quote, unquote

import numpy as np

from dqtool import __version__
from dqtool.errors import UsageError
from dqtool.io.gltf.accessors import (
    ARRAY_BUFFER,
    ELEMENT_ARRAY_BUFFER,
    BufferBuilder,
    SparseEncoding,
    encode_sparse_if_smaller,
    sparse_index_dtype,
    sparse_is_smaller,
    write_all,
)
from dqtool.io.gltf.document import GLB_MAGIC
from dqtool.io.gltf.meshopt_encode import COMPRESSIONS, compress_views
from dqtool.io.gltf.targets import TargetSpool, add_target
from dqtool.io.options import Diagnostics
from dqtool.mathx import quat
from dqtool.model import (
    TRS_PATHS,
    Animation,
    Asset,
    Channel,
    Mesh,
    Nodes,
    Primitive,
    Skin,
    TargetSelection,
    hierarchy_depth,
)

__all__ = ["write_gltf"]

QUANTIZATION = "KHR_mesh_quantization"
# Optional extensions whose data lives in accessors or bufferViews the writer rebuilds: their references would go
# stale, so the writer drops them (compressed geometry keeps its uncompressed fallback).
REBUILT_DATA_EXTENSIONS = frozenset(
    {
        "KHR_draco_mesh_compression",
        "EXT_meshopt_compression",
        "KHR_meshopt_compression",
        "EXT_mesh_gpu_instancing",
        "EXT_structural_metadata",
    }
)
# What the writer takes back from the extras dicts: the glTF properties the model does not own.
EXTENSIBLE_KEYS = frozenset({"extras", "extensions"})
NODE_EXTRA_KEYS = EXTENSIBLE_KEYS | frozenset({"camera", "weights"})
UINT16_INDEX_LIMIT = 65534  # 65535 is the primitive restart value, not allowed as an index


def is_relative_file(uri: str) -> bool:
    """A URI naming a file by a relative path (not a data URI, not a URL, not absolute)."""
    return not uri.startswith("data:") and "://" not in uri and not uri.startswith("/")


def write_gltf(
    asset: Asset,
    path: str | Path,
    *,
    quantize_targets: bool = False,
    sparse: bool = True,
    destination: str | Path | None = None,
    compress: str | None = None,
    diagnostics: Diagnostics | None = None,
) -> None:
    """Write ``asset`` as ``.glb`` (one binary file) or ``.gltf`` (JSON plus ``<stem>.bin`` beside it).

    The document is built first (accessors and bufferViews collected, the binary chunk as a list of pieces), then
    the file is streamed: header and JSON, then each piece of the binary chunk, never joined in memory.  A
    primitive whose ``targets`` is a :class:`~dqtool.io.gltf.targets.TargetSpool` (a bake's) keeps the encoding
    its spool was made with, and its bytes are copied from the spool's file by the kernel.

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
        compress: ``"meshopt"`` or ``"meshopt-lossless"``: store the bufferViews with ``EXT_meshopt_compression``
            (:mod:`dqtool.io.gltf.meshopt_encode` says what ``meshopt`` rounds, and by how much); None: plain.
        diagnostics: where what could not be kept is said (one warning line each).

    Raises:
        UsageError: the suffix is neither ``.gltf`` nor ``.glb``, or ``compress`` names no known compression.
        ValueError: the asset cannot be expressed in glTF (cyclic hierarchy, joint index above 65535, NaN).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gltf", ".glb"):
        raise UsageError(f"a glTF file must end in .gltf or .glb, not {path.suffix or '(no suffix)'}", str(path))
    if compress not in (None, *COMPRESSIONS):
        raise UsageError(f"unknown compression {compress!r} (one of {', '.join(COMPRESSIONS)})", str(path))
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
    if dropped and diagnostics is not None:
        diagnostics.warn(f"{', '.join(dropped)} not written: its data refers to accessors that the rewrite renumbers")
    doc["accessors"], doc["bufferViews"] = builder.accessors, builder.buffer_views
    fallback: list[dict[str, Any]] = []
    if compress is not None and builder.size:  # the encoder works on whole views: the buffer is joined in memory
        blob, fallback = compress_views(doc, builder.blob(), compress)
        builder = BufferBuilder.holding(blob)
    if builder.size:
        doc["buffers"] = [{"byteLength": builder.size}, *fallback]
        if suffix == ".gltf":
            bin_name = path.stem + ".bin"
            doc["buffers"][0]["uri"] = quote(bin_name)
            with open(path.with_name(bin_name), "wb", buffering=0) as out:
                builder.write_to(out)
    text = _serialize(
        {key: value for key, value in doc.items() if value not in (None, [], {})},
        indent=1 if suffix == ".gltf" else None,
    )
    if suffix == ".gltf":
        path.write_text(text, encoding="utf-8")
    else:
        _write_glb(path, text.encode("utf-8"), builder)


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
        if isinstance(uri, str) and is_relative_file(uri):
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
        if isinstance(primitive.targets, TargetSpool):
            out["targets"] = primitive.targets.add_to(self.builder)
            self.quantized |= primitive.targets.quantized
        elif primitive.targets:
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
        out, quantized = add_target(self.builder, target, quantize=self.quantize_targets, sparse=self.sparse)
        self.quantized |= quantized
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
            output = self.output(channel)
            out["samplers"].append({"input": inputs[key], "output": output, "interpolation": channel.interpolation})
            out["channels"].append(
                {"sampler": len(out["samplers"]) - 1, "target": {"node": int(channel.node), "path": channel.path}}
            )
        return out

    def output(self, channel: Channel) -> int:
        """The sampler output accessor of ``channel``: a weights animation sparse where that is smaller."""
        if isinstance(channel.values, TargetSelection):
            return self.selection_output(channel.values)
        rows = _output_rows(channel)
        sparse = encode_sparse_if_smaller(rows) if self.sparse and channel.path == "weights" else None
        return self.builder.add_accessor(rows, sparse=sparse)

    def selection_output(self, selection: TargetSelection) -> int:
        """A baked clip's weights: the same accessor :meth:`output` writes for the dense array, made from the
        positions of its ones (sparse: ``keys`` values; dense: the float32 array, never float64)."""
        ones = selection.flat_ones()
        if self.sparse and sparse_is_smaller(selection.size, len(ones), 4):
            values = np.ones((len(ones), 1), np.float32)
            encoding = SparseEncoding(ones.astype(sparse_index_dtype(selection.size)), values, selection.size)
            return self.builder.add_sparse_accessor(encoding, "SCALAR")
        return self.builder.add_accessor(np.asarray(selection, dtype=np.float32).reshape(-1))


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
        return [
            int(n) for n in candidates if isinstance(n, (int, np.integer)) and 0 <= n < len(parents) and parents[n] < 0
        ]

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


def _write_glb(path: Path, json_bytes: bytes, builder: BufferBuilder) -> None:
    """A GLB container: 12-byte header, JSON chunk padded with spaces, BIN chunk (if any) padded with zeros; the
    BIN chunk streamed from ``builder``."""
    json_chunk = json_bytes + b" " * (-len(json_bytes) % 4)
    head = struct.pack("<I4s", len(json_chunk), b"JSON") + json_chunk
    padding = b"\0" * (-builder.size % 4)
    total = 12 + len(head) + (8 + builder.size + len(padding) if builder.size else 0)
    with open(path, "wb", buffering=0) as out:
        write_all(out, struct.pack("<4sII", GLB_MAGIC, 2, total) + head)
        if builder.size:
            write_all(out, struct.pack("<I4s", builder.size + len(padding), b"BIN\0"))
            builder.write_to(out)
            write_all(out, padding)
