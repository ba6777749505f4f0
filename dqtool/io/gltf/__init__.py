"""glTF 2.0 in and out: ``.gltf`` (external, data-URI buffers) and ``.glb``.

The package, one module per stage: :mod:`.document` (the container and JSON), :mod:`.gate` (every type, index and
enum), :mod:`.decompress` (meshopt and Draco decoded), :mod:`.accessors` (accessors <-> numpy), :mod:`.values` (the decoded values), :mod:`.reader` (document ->
Asset) and :mod:`.writer` (Asset -> document).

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
``EXT_meshopt_compression`` bufferViews and ``KHR_draco_mesh_compression`` primitives are decoded into plain ones
first (:mod:`.decompress`, a pass between loading the buffers and reading any accessor); files that need another
extension dqtool cannot decode are refused with :class:`InputError`.  ``write_gltf(compress="meshopt")`` encodes
the written bufferViews with meshopt (:mod:`.meshopt_encode`).

The reader gates its input before it allocates: the container and JSON (:mod:`dqtool.io.gltf.document`), every
type, index and enum (:mod:`dqtool.io.gltf.gate`), each buffer and decoded accessor against the memory ceiling
(:mod:`dqtool.io.memory`), then the decoded values (:mod:`dqtool.io.gltf.values`: finite numbers, increasing key
times, unit-able rotations, invertible inverse binds, usable weights).  A refusal is one line naming the file and
the object; a rotation that is not unit length is normalised, said in one warning line
(``asset.passthrough["warnings"]``).

The JSON is parsed and written with :mod:`json` and the GLB container framed here rather than through pygltflib's
document classes: their dataclasses-json decoding takes seconds for a file of a few thousand objects (4 s for the
924-node RecursiveSkeletons sample), a hundred times the rest of the read.  The tests use pygltflib as the
independent reader and to build their hand-made documents.
"""

from __future__ import annotations

from .accessors import SparseEncoding, encode_sparse_if_smaller
from .reader import read_gltf, read_json
from .writer import write_gltf

__all__ = ["SparseEncoding", "encode_sparse_if_smaller", "read_gltf", "read_json", "write_gltf"]
