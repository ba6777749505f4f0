"""``EXT_meshopt_compression`` written: a post pass over the bufferViews of a document the writer has built.

:func:`compress_views` takes the writer's accessors, bufferViews and one buffer, and encodes every bufferView that
meshoptimizer can take with the ``meshopt`` package (meshoptimizer's own encoder, as gltfpack runs it): vertex
attributes, morph target deltas, inverse bind matrices, animation times and values, sparse sections whose
elements are whole multiples of 4 bytes as ``ATTRIBUTES``; triangle indices as ``TRIANGLES``, other indices as
``INDICES``.  A view the codec does not shrink, or cannot take (an image, 2-byte sparse indices), stays plain.

``meshopt-lossless`` stores every view byte for byte (a triangle's indices may start at another of its corners:
the codec rotates them, keeping the triangle order and winding).  ``meshopt`` also rounds the float vectors of
vertex attributes (POSITION, NORMAL, TANGENT, TEXCOORD_n), morph target deltas and animation outputs with the
``EXPONENTIAL`` filter: each vector keeps :data:`MANTISSA_BITS` bits against an exponent shared by its components,
so a component moves by at most ``2**-MANTISSA_BITS`` times the largest power of two at or above the vector's
largest component, at most 2**-15 (3.1e-5) of that component: 46 um on a 1.5 m character.  Key times, skin
weights and inverse bind matrices stay exact; the ``min``/``max`` of a rounded accessor are recomputed from what
a reader will decode.

The layout is the one the extension prescribes for files without uncompressed data: buffer 0 (the GLB's BIN
chunk, or the ``.bin``) holds the encoded bytes and the plain views; buffer 1 is the fallback, ``byteLength`` of
the uncompressed data but no bytes (``"fallback": true``, no uri), which the compressed views keep pointing at
with their original offsets.  The extension is then used and required.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dqtool.io.gltf.accessors import COMPONENT_DTYPES, ELEMENT_ARRAY_BUFFER, TYPE_COMPONENTS

EXTENSION = "EXT_meshopt_compression"
TRIANGLES = 4
MAX_ATTRIBUTE_STRIDE = 256
COMPRESSIONS = ("meshopt", "meshopt-lossless")
"""What ``write_gltf(compress=...)`` and the commands' ``--compress`` accept."""
MANTISSA_BITS = 16
ROUNDED_ATTRIBUTES = ("POSITION", "NORMAL", "TANGENT", "TEXCOORD_")
FLOAT = 5126


def compress_views(doc: dict[str, Any], blob: bytes, compress: str = "meshopt") -> tuple[bytes, list[dict[str, Any]]]:
    """Encode the bufferViews of ``doc`` (all in buffer 0, ``blob``) with meshopt where that is smaller.

    Args:
        doc: the document being written, with ``accessors``, ``bufferViews``, ``meshes`` and ``animations``; its
            ``bufferViews``, rounded accessors' ``min``/``max`` and extension lists are updated in place.
        blob: the bytes of buffer 0.
        compress: one of :data:`COMPRESSIONS`.

    Returns:
        the new bytes of buffer 0, and the buffers to list after it (the fallback, or none when no view shrank).
    """
    import meshopt

    layouts = _layouts(doc, rounded=compress == "meshopt")
    out = bytearray()
    compressed = 0
    for index, view in enumerate(doc.get("bufferViews", [])):
        start, length = view.get("byteOffset", 0), view["byteLength"]
        data = blob[start : start + length]
        layout = layouts.get(index)
        encoded = _encoded(meshopt, data, layout) if layout is not None else None
        out.extend(b"\0" * (-len(out) % 4))
        if encoded is None:
            view.update(byteOffset=len(out))
            out.extend(data)
            continue
        payload, settings = encoded
        ext = {"buffer": 0, "byteOffset": len(out), **settings}
        view.update(buffer=1, extensions={**view.get("extensions", {}), EXTENSION: ext})
        out.extend(payload)
        compressed += 1
        if layout.rounded:
            _bounds_of_decoded(meshopt, doc, index, payload, settings)
    if not compressed:
        return blob, []
    for key in ("extensionsUsed", "extensionsRequired"):
        doc[key] = [*doc.get(key, []), EXTENSION]
    return bytes(out), [{"byteLength": len(blob), "extensions": {EXTENSION: {"fallback": True}}}]


@dataclass(frozen=True)
class _Layout:
    mode: str  # ATTRIBUTES, TRIANGLES or INDICES
    stride: int  # bytes per element
    rounded: bool = False  # float vectors through the EXPONENTIAL filter


def _layouts(doc: dict[str, Any], rounded: bool) -> dict[int, _Layout]:
    """The layout of every view an accessor or a sparse section reads (``rounded``: for the rounding ones too)."""
    triangle_views = {
        doc["accessors"][p["indices"]].get("bufferView")
        for mesh in doc.get("meshes", [])
        for p in mesh.get("primitives", [])
        if p.get("indices") is not None and p.get("mode", TRIANGLES) == TRIANGLES
    }
    roundable = _roundable_accessors(doc) if rounded else set()
    views = doc.get("bufferViews", [])
    layouts: dict[int, _Layout] = {}
    for index, accessor in enumerate(doc.get("accessors", [])):
        size = TYPE_COMPONENTS[accessor["type"]] * COMPONENT_DTYPES[accessor["componentType"]].itemsize
        lossy = index in roundable and accessor["componentType"] == FLOAT
        sparse = accessor.get("sparse")
        if sparse:
            index_size = COMPONENT_DTYPES[sparse["indices"]["componentType"]].itemsize
            layouts[sparse["indices"]["bufferView"]] = _Layout("ATTRIBUTES", index_size)
            layouts[sparse["values"]["bufferView"]] = _Layout("ATTRIBUTES", size, lossy)
        view = accessor.get("bufferView")
        if view is None:
            continue
        if views[view].get("target") == ELEMENT_ARRAY_BUFFER:
            layouts[view] = _Layout("TRIANGLES" if view in triangle_views else "INDICES", size)
        else:
            stride = views[view].get("byteStride", size)
            layouts[view] = _Layout("ATTRIBUTES", stride, lossy and stride == size)
    return layouts


def _roundable_accessors(doc: dict[str, Any]) -> set[int]:
    """Accessors of vertex attributes, morph target deltas and animation outputs (what ``meshopt`` rounds)."""
    found = set()
    for mesh in doc.get("meshes", []):
        for primitive in mesh.get("primitives", []):
            found.update(a for name, a in primitive["attributes"].items() if name.startswith(ROUNDED_ATTRIBUTES))
            found.update(a for target in primitive.get("targets", []) for a in target.values())
    found.update(s["output"] for animation in doc.get("animations", []) for s in animation.get("samplers", []))
    return found


def _encoded(meshopt: Any, data: bytes, layout: _Layout) -> tuple[bytes, dict[str, Any]] | None:
    """``(encoded bytes, extension settings)``, or None when the view stays plain."""
    stride = layout.stride
    if not data or len(data) % stride:
        return None
    count = len(data) // stride
    settings: dict[str, Any] = {"byteStride": stride, "mode": layout.mode, "count": count}
    if layout.mode == "ATTRIBUTES":
        if stride % 4 or stride > MAX_ATTRIBUTE_STRIDE:
            return None
        rows = np.frombuffer(data, dtype=np.uint8).reshape(count, stride)
        if layout.rounded:
            floats = np.frombuffer(data, dtype="<f4").reshape(count, stride // 4)
            rows = meshopt.encode_filter_exp(floats, MANTISSA_BITS, "SharedVector")
            settings["filter"] = "EXPONENTIAL"
    else:
        if stride not in (2, 4) or (layout.mode == "TRIANGLES" and count % 3):
            return None
        rows = np.frombuffer(data, dtype=np.uint16 if stride == 2 else np.uint32)
    payload = meshopt.encode_gltf_buffer(rows, layout.mode)
    if len(payload) >= len(data):
        return None
    return payload, {"byteLength": len(payload), **settings}


def _bounds_of_decoded(meshopt: Any, doc: dict[str, Any], view: int, payload: bytes, settings: dict[str, Any]) -> None:
    """Set ``min``/``max`` of the accessors reading a rounded view to what a reader decodes from it."""
    decoded = meshopt.decode_gltf_buffer(
        payload, settings["count"], settings["byteStride"], "ATTRIBUTES", "EXPONENTIAL"
    )
    values = decoded.view("<f4").reshape(settings["count"], -1)
    for accessor in doc["accessors"]:
        sparse = accessor.get("sparse")
        dense = accessor.get("bufferView") == view
        if "min" not in accessor or not (dense or (sparse and sparse["values"]["bufferView"] == view)):
            continue
        low, high = values.min(axis=0), values.max(axis=0)
        if not dense and sparse["count"] < accessor["count"]:  # the rows the sparse section leaves are zero
            low, high = np.minimum(low, 0.0), np.maximum(high, 0.0)
        accessor["min"], accessor["max"] = low.astype(float).tolist(), high.astype(float).tolist()
