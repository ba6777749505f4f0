"""The reader's decompression pass: compressed bufferViews and primitives decoded into plain ones.

:func:`decompress` runs after the buffers are loaded and before any accessor is read: ``EXT_meshopt_compression``
bufferViews (:mod:`.meshopt_decode`), then ``KHR_draco_mesh_compression`` primitives (:mod:`.draco_decode`), each
decoded into a new buffer that rewritten bufferViews and accessors point at.  Everything after it -- accessor
decoding, ``KHR_mesh_quantization``, the value gate, the model -- sees a plain document; the decoded extensions
leave ``extensionsUsed`` and ``extensionsRequired``, so a rewrite of the asset does not claim them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dqtool.io import memory
from dqtool.io.gltf import draco_decode, meshopt_decode

DECODED_EXTENSIONS = frozenset({*meshopt_decode.EXTENSIONS, draco_decode.EXTENSION})
is_fallback = meshopt_decode.is_fallback


def decompress(
    doc: dict[str, Any], buffers: list[bytes], budget: memory.Budget, path: Path
) -> tuple[dict[str, Any], list[bytes]]:
    """``doc`` and ``buffers`` with nothing compressed left (both returned unchanged when nothing was).

    Raises:
        InputError: compressed data that is malformed or does not decode, naming the bufferView or primitive;
            a Draco file when DracoPy (the ``compression`` extra) is missing.
    """
    decoded, decoded_buffers = meshopt_decode.decode_views(doc, buffers, budget, path)
    decoded, decoded_buffers = draco_decode.decode_primitives(decoded, decoded_buffers, budget, path)
    if decoded is doc:
        return doc, buffers
    for key in ("extensionsUsed", "extensionsRequired"):
        if key in decoded:
            decoded[key] = [name for name in decoded[key] if name not in DECODED_EXTENSIONS]
    return decoded, decoded_buffers
