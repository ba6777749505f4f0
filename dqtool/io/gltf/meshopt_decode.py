"""``EXT_meshopt_compression`` (and its ratified twin ``KHR_meshopt_compression``) decoded into plain bufferViews.

A compressed bufferView names, in its extension, the bytes meshoptimizer encoded (``buffer``, ``byteOffset``,
``byteLength``) and how to decode them (``count`` elements of ``byteStride`` bytes, a ``mode``, a ``filter``).
:func:`decode_views` decodes every such view with the ``meshopt`` package (a binding of meshoptimizer's own C++
decoder, the one gltfpack and three.js's ``MeshoptDecoder`` run) into one new buffer, and rewrites the view to point
at its decoded bytes.  Accessors then read those views as they read any other: strides, normalized integers,
sparse accessors and ``KHR_mesh_quantization`` are decoded downstream, unchanged, and the decoded values pass the
same gate as plain data.

meshoptimizer's decoders check every read against the end of the encoded bytes and return an error for malformed
data rather than read past it (a few thousand flipped or truncated buffers from gltfpack and glTF-Transform decode
to an error or to garbage, never a crash), so they run in this process: garbage values are the gate's to refuse.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dqtool.errors import InputError
from dqtool.io import memory
from dqtool.io.gltf.accessors import byte_range

EXTENSIONS = ("EXT_meshopt_compression", "KHR_meshopt_compression")
MODES = ("ATTRIBUTES", "TRIANGLES", "INDICES")
FILTERS = ("NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL", "COLOR")
MAX_ATTRIBUTE_STRIDE = 256


def is_fallback(buffer: dict[str, Any]) -> bool:
    """Whether a buffer is a meshopt fallback: its bytes are only needed by a reader that cannot decode, so a
    buffer without a uri holds none."""
    extensions = buffer.get("extensions")
    return (
        buffer.get("uri") is None
        and isinstance(extensions, dict)
        and any(isinstance(extensions.get(n), dict) and extensions[n].get("fallback") is True for n in EXTENSIONS)
    )


def compressed_views(doc: dict[str, Any]) -> list[int]:
    """Indices of the bufferViews stored with meshopt compression."""
    return [i for i, view in enumerate(doc.get("bufferViews", [])) if _extension(view) is not None]


def decode_views(
    doc: dict[str, Any], buffers: list[bytes], budget: memory.Budget, path: Path
) -> tuple[dict[str, Any], list[bytes]]:
    """``doc`` and ``buffers`` with every meshopt-compressed bufferView decoded into one appended buffer.

    Args:
        doc: the document (checked by :func:`dqtool.io.gltf.gate.check_document`); not modified.
        buffers: the bytes of each buffer (a fallback buffer without a uri as ``b""``).
        budget: the decoded bytes are charged to it before each view is decoded.
        path: the file, for messages.

    Returns:
        a shallow copy of ``doc`` whose compressed bufferViews point into the new last buffer, and the buffers
        with that buffer appended (both unchanged when nothing is compressed).

    Raises:
        InputError: a malformed extension object, encoded bytes outside their buffer, or data meshoptimizer
            cannot decode, naming the bufferView.
    """
    which = compressed_views(doc)
    if not which:
        return doc, buffers
    import meshopt  # a dependency of dqtool; imported here so that plain files do not load it

    views = [dict(view) for view in doc["bufferViews"]]
    decoded = bytearray()
    for index in which:
        where = f"bufferView {index}"
        settings = _settings(_extension(views[index]), len(buffers), where, path)
        source = _encoded_bytes(settings, buffers, where, path)
        size = settings["count"] * settings["byteStride"]
        budget.charge(size, f"{where}: decoding {settings['count']} meshopt elements of {settings['byteStride']} bytes")
        data = _decode(meshopt, source, settings, where, path)
        decoded.extend(b"\0" * (-len(decoded) % 4))
        views[index] = _plain_view(views[index], len(buffers), len(decoded), size)
        decoded.extend(data)
    result = dict(doc)
    result["bufferViews"] = views
    result["buffers"] = [*doc.get("buffers", []), {"byteLength": len(decoded)}]
    return result, [*buffers, bytes(decoded)]


def _extension(view: Any) -> dict[str, Any] | None:
    extensions = view.get("extensions") if isinstance(view, dict) else None
    if not isinstance(extensions, dict):
        return None
    return next((extensions[n] for n in EXTENSIONS if n in extensions), None)


def _settings(ext: Any, buffer_count: int, where: str, path: Path) -> dict[str, Any]:
    """The extension object, every property checked (the spec's types, ranges and mode/stride pairs)."""

    def fail(message: str) -> InputError:
        return InputError(f"{where}: meshopt compression {message}", str(path))

    if not isinstance(ext, dict):
        raise fail("is not an object")
    settings = {"byteOffset": 0, "filter": "NONE", **ext}
    for key in ("buffer", "byteOffset", "byteLength", "byteStride", "count"):
        value = settings.get(key)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise fail(f"has an invalid {key} {value!r} (must be an integer >= 0)")
    if settings["buffer"] >= buffer_count:
        raise fail(f"names missing buffer {settings['buffer']} (the file has {buffer_count})")
    mode, stride, filter_ = settings.get("mode"), settings["byteStride"], settings["filter"]
    if mode not in MODES:
        raise fail(f"has an unknown mode {mode!r} (one of {', '.join(MODES)})")
    if filter_ not in FILTERS:
        raise fail(f"has an unknown filter {filter_!r} (one of {', '.join(FILTERS)})")
    if mode == "ATTRIBUTES" and not (0 < stride <= MAX_ATTRIBUTE_STRIDE and stride % 4 == 0):
        raise fail(f"has byteStride {stride}; ATTRIBUTES need a multiple of 4 up to {MAX_ATTRIBUTE_STRIDE}")
    if mode != "ATTRIBUTES" and (stride not in (2, 4) or filter_ != "NONE"):
        raise fail(f"has byteStride {stride} and filter {filter_}; {mode} need 2 or 4 and no filter")
    if mode == "TRIANGLES" and settings["count"] % 3:
        raise fail(f"has count {settings['count']}, not a whole number of TRIANGLES")
    return settings


def _encoded_bytes(settings: dict[str, Any], buffers: list[bytes], where: str, path: Path) -> memoryview:
    start, length = settings["byteOffset"], settings["byteLength"]
    return byte_range(buffers, settings["buffer"], start, length, f"{where}: meshopt compression", path)


def _decode(meshopt: Any, source: memoryview, settings: dict[str, Any], where: str, path: Path) -> bytes:
    """The decoded bytes, ``count * byteStride`` of them."""
    count, stride, mode, filter_ = settings["count"], settings["byteStride"], settings["mode"], settings["filter"]
    if count == 0:
        return b""
    try:
        rows = meshopt.decode_gltf_buffer(bytes(source), count, stride, mode, filter_)
    except (ValueError, RuntimeError) as exc:
        raise InputError(
            f"{where}: the meshopt-compressed data cannot be decoded ({mode}, {filter_}: {exc})", str(path)
        ) from None
    return rows.tobytes()


def _plain_view(view: dict[str, Any], buffer: int, offset: int, size: int) -> dict[str, Any]:
    """The bufferView as a plain one over its decoded bytes (its other properties kept, the extension dropped)."""
    plain = {key: value for key, value in view.items() if key != "extensions"}
    extensions = {k: v for k, v in view["extensions"].items() if k not in EXTENSIONS}
    if extensions:
        plain["extensions"] = extensions
    plain.update(buffer=buffer, byteOffset=offset, byteLength=size)
    return plain
