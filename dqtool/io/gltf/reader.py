"""glTF 2.0 reader: ``.gltf`` (external, data-URI buffers) and ``.glb`` into an :class:`~dqtool.model.Asset`.

What is kept where for the writer, what is decoded and how the input is gated: :mod:`dqtool.io.gltf`.
"""

from __future__ import annotations

import base64
import binascii
import copy
import re
from collections.abc import Callable
from pathlib import Path
from types import MappingProxyType
from typing import Any
from urllib.parse import unquote, unquote_to_bytes

import numpy as np

from dqtool.errors import InputError
from dqtool.io import memory, paths
from dqtool.io.gltf.accessors import read_accessor
from dqtool.io.gltf.decompress import DECODED_EXTENSIONS, decompress, is_fallback
from dqtool.io.gltf.document import TOO_DEEP, load_document, load_json_only
from dqtool.io.gltf.gate import check_document, label, shown
from dqtool.io.gltf.values import (
    KEY_UNIT_TOLERANCE,
    MAX_MAGNITUDE,
    BatchedChecks,
    Repairs,
    check_inverse_binds,
    check_joint_range,
    check_weights,
    first_bad_row,
    require_finite,
    unit_rotations,
)
from dqtool.io.gltf.writer import QUANTIZATION, is_relative_file
from dqtool.io.options import STRICT, Diagnostics, Gate, ReadOptions
from dqtool.mathx import quat
from dqtool.model import (
    ANIMATION_PATHS,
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

__all__ = ["read_gltf", "read_json"]

# Extensions that only concern materials, textures or lights: a file requiring them still has plain geometry.
PASSIVE_EXTENSIONS = frozenset(
    {
        QUANTIZATION,
        "KHR_texture_transform",
        "KHR_texture_basisu",
        "EXT_texture_webp",
        "EXT_texture_avif",
        "KHR_lights_punctual",
    }
)
PASSTHROUGH_KEYS = (
    "asset",
    "extensionsUsed",
    "extensionsRequired",
    "extensions",
    "extras",
    "scene",
    "scenes",
    "materials",
    "textures",
    "images",
    "samplers",
    "cameras",
)
NODE_KEYS = frozenset({"name", "children", "translation", "rotation", "scale", "matrix", "mesh", "skin"})
SKIN_KEYS = frozenset({"name", "joints", "inverseBindMatrices", "skeleton"})
MESH_KEYS = frozenset({"name", "primitives", "weights"})
PRIMITIVE_KEYS = frozenset({"attributes", "indices", "mode", "material", "targets"})
ANIMATION_KEYS = frozenset({"name", "channels", "samplers"})
NUMBERED_ATTRIBUTE = re.compile(r"^(TEXCOORD|COLOR|JOINTS|WEIGHTS)_(\d+)$")
PATH_COMPONENTS = MappingProxyType({"translation": 3, "rotation": 4, "scale": 3})
MAX_SKIN_JOINTS = 65536  # JOINTS_n are at most unsigned shorts: a skin cannot use more joints
AFFINE_TOLERANCE = 1e-6
"""How far a node matrix's last row may be from ``0 0 0 1``."""
BASE64_SLACK = 3
"""Bytes a base64 data URI may hold beyond its buffer's byteLength (padding to 4 bytes, as in a GLB chunk)."""


# ======================================================================================================= reading


def read_gltf(path: str | Path, options: ReadOptions = STRICT, diagnostics: Diagnostics | None = None) -> Asset:
    """Read a ``.gltf`` or ``.glb`` file.

    Args:
        path: the file; external buffers are resolved relative to it (percent-encoded URIs allowed).
        options: the paths policy, memory ceiling and leniency (:class:`~dqtool.io.options.ReadOptions`; default:
            the asset's folder only, the default ceiling, strict).
        diagnostics: where the repairs made are said, one warning line each, and a lenient read's problems.

    Returns:
        the Asset, with ``source_format="gltf"`` and what the model does not hold in ``passthrough`` (the repairs
        made also in ``passthrough["warnings"]``, a tuple of lines).

    Raises:
        InputError: unreadable or invalid file, missing or truncated buffer, out-of-range accessor, an extension
            that cannot be decoded, a value the model cannot use (non-finite, a zero rotation, decreasing key
            times, a singular inverse bind matrix, a vertex with no weight), more memory than the ceiling.
            Lenient: :class:`~dqtool.errors.ModelSkipped` when the problems recorded leave no model to build
            (a lenient read records what it can and skips a broken mesh or animation; :mod:`dqtool.io.gltf`).
        UnparseableError: not JSON, not a GLB container (whatever the mode).
    """
    path = Path(path)
    try:
        asset = _read(path, options, Gate(options, diagnostics, str(path)))
    except RecursionError:  # copying extras nested deeper than Python's stack allows
        raise _fail(TOO_DEEP, path) from None
    if diagnostics is not None:
        diagnostics.warnings.extend(asset.passthrough["warnings"])
    return asset


def _read(path: Path, options: ReadOptions, gate: Gate) -> Asset:
    """The stages of a read; each check reports through ``gate`` (strict: it raises; lenient: it is recorded, and
    the read stops where the model could not be built: after the document, the buffers and accessors, the nodes
    and skins)."""
    budget = memory.Budget(str(path), options.memory_ceiling)
    doc, glb_chunk = load_document(path, budget)
    check_document(doc, path, gate)
    gate.stop_if_unbuildable()
    with gate.checking("structure", "/extensionsRequired"):
        _check_extensions(doc, path)
    buffers = _load_buffers(doc, glb_chunk, budget, path, options.allow_external_paths, gate)
    gate.stop_if_unbuildable()
    with gate.checking("accessors", "/bufferViews"):
        doc, buffers = decompress(doc, buffers, budget, path)
    _check_image_uris(doc, path, options.allow_external_paths, gate)
    gate.stop_if_unbuildable()
    read = _accessor_reader(doc, buffers, budget, path)
    if gate.lenient:
        _decode_every_accessor(doc, read, gate)
        gate.stop_if_unbuildable()
    repairs = Repairs(path)
    checks = BatchedChecks(repairs, path)
    with gate.checking("values", "/nodes"):
        nodes = _read_nodes(doc, repairs, path)
    gate.stop_if_unbuildable()
    skins = []
    for i, skin in enumerate(doc.get("skins", [])):
        with gate.checking("values", f"/skins/{i}"):
            skins.append(_read_skin(skin, i, read, nodes, checks, path, gate.leaves_to_rules))
    gate.stop_if_unbuildable()
    meshes = [_read_mesh_or_skip(mesh, i, read, path, gate) for i, mesh in enumerate(doc.get("meshes", []))]
    instances = _read_instances(doc)
    if not gate.leaves_to_rules:  # DQ008 reports them on the model
        _check_joint_indices(doc, instances, skins, read, path)
    animations = []
    for i, animation in enumerate(doc.get("animations", [])):

        def read_animation(own: BatchedChecks, animation=animation, i=i) -> Animation:
            return _read_animation(animation, i, read, doc, meshes, own, path)

        animations.append(_read_animation_or_skip(read_animation, animation, i, checks, gate))
    checks.run()
    with gate.checking("references", "/images", blocks_model=False):
        parts, image_bytes = _passthrough(doc, buffers, path)
    gate.stop_if_unbuildable()
    return Asset(
        nodes=nodes,
        skins=skins,
        meshes=meshes,
        instances=instances,
        animations=animations,
        scene_roots=_scene_roots(doc, nodes),
        source_format="gltf",
        source_path=str(path),
        passthrough={
            "gltf": parts,
            "gltf_image_bytes": image_bytes,
            "gltf_folder": str(path.parent.absolute()),
            "referenced_files": _referenced_files(doc, path),
            "warnings": tuple(repairs.lines()),
        },
    )


def _referenced_files(doc: dict[str, Any], path: Path) -> list[str]:
    """Absolute paths of the external buffers and images a document refers to (not data URIs)."""
    uris = [item.get("uri") for key in ("buffers", "images") for item in doc.get(key, [])]
    return [str((path.parent / unquote(u)).absolute()) for u in uris if isinstance(u, str) and is_relative_file(u)]


def _fail(message: str, path: Path, kind: str | None = None) -> InputError:
    return InputError(message, str(path), kind=kind)


def _decode_every_accessor(doc: dict[str, Any], read: Callable[[int], np.ndarray], gate: Gate) -> None:
    """A lenient read decodes every accessor first, so that each broken one is a problem of its own (the decoded
    arrays are cached for the model)."""
    for index in range(len(doc.get("accessors", []))):
        with gate.checking("accessors", f"/accessors/{index}"):
            read(index)


def _read_mesh_or_skip(mesh: dict[str, Any], index: int, read: Callable, path: Path, gate: Gate) -> Mesh:
    """The mesh; in a lenient read, one that cannot be read is recorded and left empty (no primitives)."""
    with gate.checking("values", f"/meshes/{index}", blocks_model=False):
        return _read_mesh(mesh, index, read, path, gate.leaves_to_rules)
    return Mesh(name=str(mesh.get("name", "")), primitives=[], weights=np.zeros(0))


def _read_animation_or_skip(
    read_animation: Callable[[BatchedChecks], Animation],
    animation: dict[str, Any],
    index: int,
    checks: BatchedChecks,
    gate: Gate,
) -> Animation:
    """``read_animation(checks)``; in a lenient read the animation's values are checked on their own (not
    batched with the file's), and one that fails is recorded and left without channels."""
    if not gate.lenient:
        return read_animation(checks)
    with gate.checking("values", f"/animations/{index}", blocks_model=False):
        own = BatchedChecks(checks.repairs, checks.path)
        read = read_animation(own)
        own.run()
        return read
    return Animation(name=str(animation.get("name", "")), channels=[])


def read_json(path: str | Path) -> dict[str, Any]:
    """The JSON document of a ``.gltf`` or ``.glb`` as a plain dict (no buffers read, a GLB's binary chunk neither).

    Raises:
        InputError: not readable, not glTF JSON.
    """
    return load_json_only(Path(path))


def _check_extensions(doc: dict[str, Any], path: Path) -> None:
    """Refuse files that require an extension whose data dqtool cannot decode."""
    unreadable = [
        name
        for name in doc.get("extensionsRequired", [])
        if name not in PASSIVE_EXTENSIONS | DECODED_EXTENSIONS and not name.startswith("KHR_materials_")
    ]
    if not unreadable:
        return
    for m, mesh in enumerate(doc.get("meshes", [])):
        for p, primitive in enumerate(mesh.get("primitives", [])):
            used = sorted(set(primitive.get("extensions", {})) & set(unreadable))
            if used:
                raise _fail(f"mesh {m} primitive {p} is stored with {used[0]}, which dqtool cannot decode", path)
    raise _fail(f"the file requires extension {', '.join(sorted(unreadable))}, which dqtool cannot decode", path)


def _load_buffers(
    doc: dict[str, Any], glb_chunk: bytes | None, budget: memory.Budget, path: Path, allow_external: bool, gate: Gate
) -> list[bytes]:
    """The bytes of every buffer, checked against its byteLength (an external file is read only that far) and,
    before reading or decoding, against the memory ceiling (a lenient read: each buffer's problem recorded)."""
    buffers = []
    for i, buffer in enumerate(doc.get("buffers", [])):
        with gate.checking("structure", f"/buffers/{i}") as checking:
            buffers.append(_load_buffer(buffer, i, glb_chunk, budget, path, allow_external))
        if checking.failed:
            buffers.append(b"")
    return buffers


def _load_buffer(
    buffer: dict[str, Any], i: int, glb_chunk: bytes | None, budget: memory.Budget, path: Path, allow_external: bool
) -> bytes:
    length = buffer.get("byteLength")
    if not isinstance(length, int) or isinstance(length, bool) or length < 0:
        raise _fail(f"buffer {i} has an invalid byteLength {length!r}", path)
    uri = buffer.get("uri")
    if is_fallback(buffer):
        return b""  # stands in for bytes only a reader that cannot decode meshopt would need
    if uri is None:
        if i != 0 or glb_chunk is None:
            raise _fail(f"buffer {i} has no uri and there is no GLB binary chunk", path, "references")
        data = glb_chunk  # its bytes were counted with the file's
    elif not isinstance(uri, str):
        raise _fail(f"buffer {i} uri {uri!r} is not a string", path)
    elif uri.startswith("data:"):
        data = _decode_data_uri(uri, length, f"buffer {i}", budget, path)
    else:
        budget.charge(length, f"buffer {i} (byteLength {length})")
        data = _read_external(uri, length, f"buffer {i} uri", path, allow_external)
    if len(data) < length:
        raise _fail(f"buffer {i} is truncated: {len(data)} bytes, byteLength says {length}", path, "references")
    return bytes(data)


def _decode_data_uri(uri: str, length: int, where: str, budget: memory.Budget, path: Path) -> bytes:
    """A data URI's bytes; a base64 payload is sized before it is decoded (at most ``length`` + BASE64_SLACK)."""
    header, comma, payload = uri.partition(",")
    if not comma:
        raise _fail(f"{where}: malformed data URI (no comma)", path)
    base64_encoded = header.endswith(";base64")
    if base64_encoded:
        size = _base64_size(payload, length)
        if size > length + BASE64_SLACK:
            raise _fail(f"{where}: the data URI holds {size} bytes, more than the buffer's byteLength {length}", path)
    budget.charge(length, f"{where} (byteLength {length})")
    try:
        return base64.b64decode(payload, validate=False) if base64_encoded else unquote_to_bytes(payload)
    except (binascii.Error, ValueError) as exc:
        raise _fail(f"{where}: data URI is not valid base64 ({exc})", path) from exc


def _base64_size(payload: str, length: int) -> int:
    """The bytes a base64 payload decodes to, without decoding it (characters outside the alphabet are skipped
    by the decoder, so they are counted out when the quick count is above ``length``)."""
    size = len(payload.rstrip("=")) * 3 // 4
    if size > length + BASE64_SLACK:
        size = len(re.sub(r"[^A-Za-z0-9+/]", "", payload)) * 3 // 4
    return size


def _read_external(uri: str, length: int, where: str, path: Path, allow_external: bool) -> bytes:
    """The first ``length`` bytes of the file a relative URI names, inside the asset's folder unless
    ``allow_external`` (``dqtool.io.paths``)."""
    paths.refuse_scheme(uri, where, path)
    file = paths.inside_folder(Path(unquote(uri)), where, path, uri, allow_external)
    return paths.read_regular(file, length, where, path, uri)


def _check_image_uris(doc: dict[str, Any], path: Path, allow_external: bool, gate: Gate) -> None:
    """Image files are not read, but an image URI must still name a file inside the asset's folder."""
    for i, image in enumerate(doc.get("images", [])):
        uri = image.get("uri")
        if isinstance(uri, str) and not uri.startswith("data:"):
            with gate.checking("references", f"/images/{i}", blocks_model=False):
                paths.refuse_scheme(uri, f"image {i} uri", path)
                paths.inside_folder(Path(unquote(uri)), f"image {i} uri", path, uri, allow_external)


def _accessor_reader(
    doc: dict[str, Any], buffers: list[bytes], budget: memory.Budget, path: Path
) -> Callable[[int], np.ndarray]:
    """``read(index) -> (count, C)`` decoded accessor (a fresh copy each call; decoding is cached)."""
    cache: dict[int, np.ndarray] = {}

    def read(index: int) -> np.ndarray:
        if not isinstance(index, int):
            raise _fail(f"accessor reference {index!r} is not an index", path)
        if index not in cache:
            cache[index] = read_accessor(doc, buffers, index, path, budget=budget)
        return cache[index].copy()

    return read


def _read_nodes(doc: dict[str, Any], repairs: Repairs, path: Path) -> Nodes:
    raw = doc.get("nodes", [])
    count = len(raw)
    parents = _parents(raw, path)

    def vectors(key: str, default: tuple[float, ...]) -> np.ndarray:
        return np.array([n.get(key, default) for n in raw], dtype=np.float64).reshape(count, len(default))

    rotation = unit_rotations(
        vectors("rotation", (0.0, 0.0, 0.0, 1.0)), lambda i: label("node", i, raw[i]), repairs, path
    )
    translation, scale = vectors("translation", (0.0,) * 3), vectors("scale", (1.0,) * 3)
    _bounded_translations(translation, raw, path)  # an overflowing scale is refused where transforms are composed
    nodes = Nodes(
        names=[str(n.get("name", "")) for n in raw],
        parents=parents,
        translation=translation,
        rotation=rotation,
        scale=scale,
        has_matrix=np.array(["matrix" in n for n in raw], dtype=bool).reshape(count),
        extras=[{k: copy.deepcopy(v) for k, v in n.items() if k not in NODE_KEYS} for n in raw],
    )
    if nodes.has_matrix.any():
        _set_matrices(nodes, raw, path)
    return nodes


def _bounded_translations(values: np.ndarray, raw: list[dict[str, Any]], path: Path) -> None:
    """``(N, 3)`` node translations within the magnitude dqtool computes with (their squares are taken)."""
    huge = np.abs(values) > MAX_MAGNITUDE
    if huge.any():
        node = first_bad_row(huge)[0]
        raise _fail(
            f"{label('node', node, raw[node])}: translation {values[node].tolist()} is beyond the "
            f"{MAX_MAGNITUDE:g} dqtool computes with",
            path,
        )


def _parents(raw: list[dict[str, Any]], path: Path) -> np.ndarray:
    """``(N,)`` int64 parent of each node (-1 for a root); a node with two parents or a cycle is refused."""
    parents = np.full(len(raw), -1, dtype=np.int64)
    for i, node in enumerate(raw):
        for child in node.get("children", []):
            if parents[child] >= 0:
                raise _fail(
                    f"{label('node', child, raw[child])} has two parents (nodes {parents[child]} and {i})",
                    path,
                    "structure",
                )
            parents[child] = i
    try:
        hierarchy_depth(parents)
    except ValueError:
        node = _node_on_cycle(parents)
        message = f"{label('node', node, raw[node])}: the node hierarchy has a cycle through it"
        raise _fail(message, path, "structure") from None
    return parents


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


def _set_matrices(nodes: Nodes, raw: list[dict[str, Any]], path: Path) -> None:
    """Store matrix nodes' matrices and their TRS decomposition (other rows: the TRS composed)."""
    which = np.flatnonzero(nodes.has_matrix)
    columns = np.array([raw[i]["matrix"] for i in which], dtype=np.float64).reshape(-1, 16)
    huge = np.abs(columns) > MAX_MAGNITUDE
    if huge.any():
        node = int(which[first_bad_row(huge)[0]])
        raise _fail(
            f"{label('node', node, raw[node])}: matrix holds a value beyond the {MAX_MAGNITUDE:g} dqtool computes with",
            path,
        )
    matrices = columns.reshape(-1, 4, 4).transpose(0, 2, 1)  # glTF is column-major
    projective = np.abs(matrices[:, 3] - (0.0, 0.0, 0.0, 1.0)).max(axis=1) > AFFINE_TOLERANCE
    if projective.any():
        node = int(which[np.argmax(projective)])
        raise _fail(
            f"{label('node', node, raw[node])}: matrix is not a transform glTF allows: its last row is "
            f"{matrices[np.argmax(projective), 3].tolist()}, not 0 0 0 1",
            path,
        )
    nodes.matrix = quat.compose(nodes.translation, nodes.rotation, nodes.scale)
    nodes.matrix[which] = matrices
    t, r, s = quat.decompose(matrices)
    nodes.translation[which], nodes.rotation[which], nodes.scale[which] = t, r, s


def _read_skin(
    skin: dict[str, Any],
    index: int,
    read: Callable,
    nodes: Nodes,
    checks: BatchedChecks,
    path: Path,
    leave_to_rules: bool = False,
) -> Skin:
    """``leave_to_rules``: duplicate joints and singular or non-finite inverse binds are let through (DQ013, DQ011)."""
    joints = _skin_joints(skin, index, len(nodes), path, leave_to_rules)
    where = label("skin", index, skin)
    if "inverseBindMatrices" in skin:
        accessor = skin["inverseBindMatrices"]
        flat = read(accessor)
        if flat.shape != (len(joints), 16):
            raise _fail(
                f"{where}: inverseBindMatrices accessor {accessor} holds {len(flat)} elements of "
                f"{flat.shape[1]} components, expected {len(joints)} MAT4",
                path,
                "accessors",
            )
        with np.errstate(invalid="ignore", over="ignore"):  # a NaN or an overflow is refused below, in one line
            inverse_bind = flat.astype(np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)

        def joint_label(j: int) -> str:
            return f"joint {j} (node {joints[j]} {nodes.names[joints[j]]!r})"

        what = f"{where}: inverseBindMatrices accessor {accessor}"
        if leave_to_rules:
            check_inverse_binds(inverse_bind, what, joint_label, path, leave_to_rules=True)
        else:
            checks.add_inverse_binds(inverse_bind, what, joint_label)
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


def _skin_joints(
    skin: dict[str, Any], index: int, node_count: int, path: Path, leave_to_rules: bool = False
) -> np.ndarray:
    """A skin's joint node indices, checked (list of distinct existing nodes, at most MAX_SKIN_JOINTS) in linear
    time before anything is allocated for them (``leave_to_rules``: a joint listed twice is let through)."""
    raw = skin.get("joints", [])
    where = f"skin {index}"
    if not isinstance(raw, list) or not all(isinstance(j, int) and not isinstance(j, bool) for j in raw):
        raise _fail(f"{where}: joints must be a list of node indices", path, "structure")
    if len(raw) > min(node_count, MAX_SKIN_JOINTS):
        raise _fail(
            f"{where}: {len(raw)} joints, more than the file's {node_count} nodes or the "
            f"{MAX_SKIN_JOINTS} a skin can index",
            path,
            "structure",
        )
    outside = next((j for j in raw if not 0 <= j < node_count), None)  # before numpy: any int may be there
    if outside is not None:
        message = f"{where}: joint node {shown(outside)} does not exist (the file has {node_count} nodes)"
        raise _fail(message, path, "references")
    joints = np.asarray(raw, dtype=np.int64).reshape(-1)
    unique, counts = np.unique(joints, return_counts=True)
    if len(unique) < len(joints) and not leave_to_rules:
        raise _fail(f"{where}: joint node {int(unique[counts > 1][0])} is listed more than once", path)
    return joints


def _read_mesh(mesh: dict[str, Any], index: int, read: Callable, path: Path, leave_to_rules: bool = False) -> Mesh:
    """``leave_to_rules``: negative weights and vertices without weight are let through (DQ007, DQ004)."""
    primitives = [
        _read_primitive(primitive, f"mesh {index} primitive {p}", read, path, leave_to_rules)
        for p, primitive in enumerate(mesh.get("primitives", []))
    ]
    weights = _morph_weights(mesh, index, primitives, path)
    extras = {k: copy.deepcopy(v) for k, v in mesh.items() if k not in MESH_KEYS}
    target_names: list[str] = []
    if isinstance(extras.get("extras"), dict) and isinstance(extras["extras"].get("targetNames"), list):
        target_names = [str(name) for name in extras["extras"].pop("targetNames")]
        if not extras["extras"]:
            del extras["extras"]
    return Mesh(
        name=str(mesh.get("name", "")), primitives=primitives, weights=weights, target_names=target_names, extras=extras
    )


def _morph_weights(mesh: dict[str, Any], index: int, primitives: list[Primitive], path: Path) -> np.ndarray:
    """``(T,)`` float64 default morph weights; every primitive must have the T targets they weigh."""
    counts = sorted({len(p.targets) for p in primitives})
    if len(counts) > 1:
        raise _fail(
            f"{label('mesh', index, mesh)}: its primitives have different numbers of morph targets "
            f"({', '.join(map(str, counts))}); glTF needs the same on every primitive",
            path,
            "structure",
        )
    target_count = counts[0] if counts else 0
    weights = np.asarray(mesh.get("weights", [0.0] * target_count), dtype=np.float64).reshape(-1)
    if len(weights) != target_count:
        message = f"{label('mesh', index, mesh)}: {len(weights)} weights for {target_count} morph targets"
        raise _fail(message, path, "structure")
    return weights


def _read_primitive(
    primitive: dict[str, Any], where: str, read: Callable, path: Path, leave_to_rules: bool = False
) -> Primitive:
    attributes = primitive["attributes"]
    if "POSITION" not in attributes:
        raise _fail(f"{where} has no POSITION attribute", path, "structure")
    positions = read(attributes["POSITION"])
    vertex_count = len(positions)
    if vertex_count == 0:
        raise _fail(f"{where}: POSITION accessor {attributes['POSITION']} has no vertices", path, "accessors")

    def attribute(name: str, accessor: int, components: tuple[int, ...] | None = None) -> np.ndarray:
        values = read(accessor)
        if len(values) != vertex_count:
            message = f"{where}: {name} accessor {accessor} has {len(values)} elements, POSITION has {vertex_count}"
            raise _fail(message, path, "accessors")
        if components is not None and values.shape[1] not in components:
            raise _fail(f"{where}: {name} accessor {accessor} has {values.shape[1]} components", path, "accessors")
        require_finite(values, f"{where}: {name} accessor {accessor}", "vertex", path)
        return values

    numbered = _numbered_attributes(attributes, where, path)
    joints = [attribute(n, attributes[n], (4,)) for n in numbered["JOINTS"]]
    weight_sets = [attribute(n, attributes[n], (4,)) for n in numbered["WEIGHTS"]]
    weights = np.concatenate(weight_sets, axis=1).astype(np.float32) if weight_sets else None
    if weights is not None:
        check_weights(weights, [attributes[n] for n in numbered["WEIGHTS"]], where, path, leave_to_rules)
    known = {"POSITION", "NORMAL", "TANGENT"}.union(*numbered.values())
    return Primitive(
        positions=attribute("POSITION", attributes["POSITION"], (3,)).astype(np.float32),
        normals=_optional(attributes, "NORMAL", lambda a: attribute("NORMAL", a, (3,)).astype(np.float32)),
        tangents=_optional(attributes, "TANGENT", lambda a: attribute("TANGENT", a, (4,)).astype(np.float32)),
        texcoords=[attribute(n, attributes[n], (2,)).astype(np.float32) for n in numbered["TEXCOORD"]],
        colors=[attribute(n, attributes[n], (3, 4)).astype(np.float32) for n in numbered["COLOR"]],
        joints=np.concatenate(joints, axis=1).astype(np.int64) if joints else None,
        weights=weights,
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
        raise _fail(f"{where}: JOINTS sets {joint_sets} do not match WEIGHTS sets {weight_sets}", path, "structure")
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
        raise _fail(f"{where}: indices accessor {accessor} is not a SCALAR of unsigned integers", path, "accessors")
    indices = values[:, 0].astype(np.int64)
    if len(indices) and indices.max() >= vertex_count:
        raise _fail(
            f"{where}: indices accessor {accessor} holds vertex {int(indices.max())} but there are {vertex_count}",
            path,
            "references",
        )
    return indices


def _read_instances(doc: dict[str, Any]) -> list[Instance]:
    """The nodes that place a mesh (their mesh and skin indices were checked with the document)."""
    return [
        Instance(node=i, mesh=node["mesh"], skin=node.get("skin"))
        for i, node in enumerate(doc.get("nodes", []))
        if node.get("mesh") is not None
    ]


def _check_joint_indices(
    doc: dict[str, Any], instances: list[Instance], skins: list[Skin], read: Callable, path: Path
) -> None:
    """Every JOINTS_n value of a skinned primitive must index its skin's joints."""
    for instance in instances:
        if instance.skin is None:
            continue
        joint_count = len(skins[instance.skin])
        for p, primitive in enumerate(doc["meshes"][instance.mesh].get("primitives", [])):
            for name, accessor in primitive["attributes"].items():
                if name.startswith("JOINTS_"):
                    check_joint_range(
                        read(accessor),
                        joint_count,
                        f"mesh {instance.mesh} primitive {p}: {name} accessor {accessor}",
                        f"skin {instance.skin} (node {instance.node})",
                        path,
                    )


def _read_animation(
    animation: dict[str, Any],
    index: int,
    read: Callable,
    doc: dict[str, Any],
    meshes: list[Mesh],
    checks: BatchedChecks,
    path: Path,
) -> Animation:
    samplers = animation.get("samplers", [])
    name = label("animation", index, animation)
    decoded: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # a sampler two channels share is read once
    channels = []
    for c, channel in enumerate(animation.get("channels", [])):
        target = channel["target"]
        node, target_path = target.get("node"), target["path"]
        if node is None or target_path not in ANIMATION_PATHS:
            continue  # e.g. KHR_animation_pointer: nothing the model can hold
        s = channel["sampler"]
        if s in decoded:
            times, values = (array.copy() for array in decoded[s])
        else:
            times, values = decoded[s] = _read_sampler(
                samplers[s], f"{name} sampler {s}", target_path, read, checks, path
            )
        _check_weight_count(values, target_path, node, doc, meshes, f"{name} channel {c}", path)
        channels.append(Channel(node, target_path, times, values, samplers[s].get("interpolation", "LINEAR")))
    extras = {k: copy.deepcopy(v) for k, v in animation.items() if k not in ANIMATION_KEYS}
    return Animation(name=str(animation.get("name", "")), channels=channels, extras=extras)


def _read_sampler(
    sampler: dict[str, Any], where: str, target_path: str, read: Callable, checks: BatchedChecks, path: Path
) -> tuple[np.ndarray, np.ndarray]:
    """Key times ``(T,)`` float64 and values ``(T, C)`` (``(T, 3, C)`` CUBICSPLINE) of a sampler, given to
    ``checks``: increasing finite times, finite values, unit-able rotations (normalised when they are not unit)."""
    interpolation = sampler.get("interpolation", "LINEAR")
    times = read(sampler["input"])
    if times.shape[1] != 1:
        raise _fail(
            f"{where}: input accessor {sampler['input']} has {times.shape[1]} components; key times are "
            "one number each (SCALAR)",
            path,
        )
    times = times[:, 0].astype(np.float64)
    checks.add_key_times(times, f"{where}: input accessor {sampler['input']}")
    output = sampler["output"]
    with np.errstate(invalid="ignore", over="ignore"):  # a NaN or an overflow is refused just below, in one line
        values = read(output).astype(np.float64)
    checks.add_finite(values, f"{where}: output accessor {output}", "element")
    values = _shape_output(values, len(times), target_path, interpolation, path, f"{where}: output accessor {output}")
    if target_path == "rotation":
        keys = values[:, 1] if interpolation == "CUBICSPLINE" else values  # tangents need not be unit length
        checks.add_rotations(keys, lambda k: f"{where}: output accessor {output} key {k}", KEY_UNIT_TOLERANCE)
    return times, values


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


def _scene_roots(doc: dict[str, Any], nodes: Nodes) -> list[int]:
    """The default scene's nodes (indices checked with the document), or every root when there is no scene."""
    scenes = doc.get("scenes", [])
    if not scenes:
        return [int(i) for i in np.flatnonzero(nodes.parents < 0)]
    return [int(i) for i in scenes[doc.get("scene", 0)].get("nodes", [])]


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
        if (
            not isinstance(start, int)
            or not isinstance(length, int)
            or min(start, length) < 0
            or start + length > len(data)
        ):
            raise _fail(f"image {i}: bufferView {view_index} lies outside its buffer", path)
        image_bytes[i] = data[start : start + length]
    return parts, image_bytes


def _element(doc: dict[str, Any], key: str, index: Any, label: str, path: Path) -> dict[str, Any]:
    items = doc.get(key, [])
    if not isinstance(index, int) or not 0 <= index < len(items):
        raise _fail(f"{label} {index!r} does not exist (the file has {len(items)})", path)
    return items[index]
