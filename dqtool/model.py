"""The one rig model every command works on, independent of the file format.

A reader (``dqtool.io``) turns a file into an :class:`Asset`; transforms take an ``Asset`` and return one (or a
result); a writer turns an ``Asset`` back into a file.  Everything is numpy.

Conventions, fixed for the whole package:

- Quaternions are ``(..., 4)`` float64 in ``(x, y, z, w)`` order (glTF's order).
- Matrices are ``(..., 4, 4)`` float64 acting on column vectors: ``p' = M @ p``.
- Node-level arrays are indexed by node index; skin-level arrays by joint index (position in ``Skin.joints``).
- Vertex arrays are ``(N, C)``; per-frame arrays carry a leading frame axis ``(F, ...)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

MAX_MAGNITUDE = 1e15
"""The largest magnitude of a number dqtool computes with (coordinates, scales, weights, world transforms): far
beyond what float32 vertex data places with any precision, and small enough that squares, products along a
hierarchy and float32 results do not overflow.  Readers refuse input values beyond it."""

# fmt: off
AXES: dict[str, tuple[float, float, float]] = {
    "+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
    "+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0),
}
# fmt: on
"""The signed local axes a limb axis can be (method.md section 4), as unit vectors."""

RADIUS_ATTRIBUTE = "_DQ_RADIUS"
"""The per-vertex attribute holding precomputed joint radii (``dqtool radii``; USD: primvars:dqtool:jointRadius)."""

TRS_PATHS = ("translation", "rotation", "scale")
ANIMATION_PATHS = TRS_PATHS + ("weights",)
INTERPOLATIONS = ("STEP", "LINEAR", "CUBICSPLINE")
"""The interpolations a :class:`Channel` may have (glTF's sampler names; the USD reader uses them too)."""


@dataclass
class Nodes:
    """The node hierarchy (glTF nodes, or USD joints and transforms).

    Attributes:
        names: ``Nn`` node names ("" where the file has none).
        parents: ``(Nn,)`` int64, parent node index or -1 for a scene root.
        translation: ``(Nn, 3)`` float64 rest local translation.
        rotation: ``(Nn, 4)`` float64 rest local rotation, unit quaternion ``xyzw``.
        scale: ``(Nn, 3)`` float64 rest local scale.
        matrix: ``(Nn, 4, 4)`` float64 or None.  Where ``has_matrix[i]`` the node's local transform is this matrix
            (a glTF node given by ``matrix``, possibly with shear) and TRS holds its best decomposition.
        has_matrix: ``(Nn,)`` bool.
        extras: per node, the format's data the model does not interpret (glTF: the node dict without the keys the
            model owns; kept for writing back).
    """

    names: list[str]
    parents: np.ndarray
    translation: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray
    matrix: np.ndarray | None = None
    has_matrix: np.ndarray | None = None
    extras: list[dict[str, Any]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def depth(self) -> np.ndarray:
        """``(Nn,)`` int64: 0 for a scene root, parent's depth + 1 otherwise."""
        return hierarchy_depth(self.parents)


@dataclass
class Skin:
    """A skeleton: the joints one skinned mesh binds to.

    Attributes:
        name: skin name ("" where none).
        joints: ``(J,)`` int64 node indices of the joints, in the skin's joint order.
        inverse_bind: ``(J, 4, 4)`` float64 inverse bind matrices.
        skeleton: node index of the skeleton root the file names, or None.
        extras: the format's data the model does not interpret.
    """

    name: str
    joints: np.ndarray
    inverse_bind: np.ndarray
    skeleton: int | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.joints)

    def joint_parents(self, nodes: Nodes) -> np.ndarray:
        """``(J,)`` int64: index (into this skin's joints) of each joint's nearest ancestor joint, or -1.

        Raises:
            ValueError: the node hierarchy has a cycle.
        """
        joints = np.asarray(self.joints, dtype=np.int64)
        position = np.full(len(nodes.parents), -1, dtype=np.int64)
        position[joints] = np.arange(len(joints))
        ancestor = nearest_ancestor_in(nodes.parents, position >= 0)[joints]
        return np.where(ancestor >= 0, position[np.maximum(ancestor, 0)], -1)

    def joint_names(self, nodes: Nodes) -> list[str]:
        return [nodes.names[int(n)] for n in self.joints]


@dataclass
class Primitive:
    """One skinned (or static) primitive: vertex arrays and topology.

    Attributes:
        positions: ``(N, 3)`` float32 bind-space positions.
        normals: ``(N, 3)`` float32 or None.
        tangents: ``(N, 4)`` float32 or None (w is the handedness).
        texcoords: list of ``(N, 2)`` float32, ``TEXCOORD_0..``.
        colors: list of ``(N, 3|4)`` float32, ``COLOR_0..``.
        joints: ``(N, K)`` int64 joint indices (into the skin's joints), all ``JOINTS_n`` sets side by side, or None.
        weights: ``(N, K)`` float32 weights matching ``joints``, or None.
        indices: ``(M,)`` int64 vertex indices or None (non-indexed).
        mode: glTF primitive mode (4 = triangles).
        targets: morph targets, each a dict ``{"POSITION"|"NORMAL"|"TANGENT": (N, 3) float32 delta}`` (in a glTF
            bake's output, a ``dqtool.io.gltf.targets.TargetSpool`` stands in for the list: the targets already
            encoded on disk, for the glTF writer alone).
        attributes: other vertex attributes by name (``_DQ_RADIUS`` and any custom ``_FOO``), ``(N,)`` or ``(N, C)``.
        material: material index or None.
        extras: the format's data the model does not interpret (glTF primitive extras/extensions).
    """

    positions: np.ndarray
    normals: np.ndarray | None = None
    tangents: np.ndarray | None = None
    texcoords: list[np.ndarray] = field(default_factory=list)
    colors: list[np.ndarray] = field(default_factory=list)
    joints: np.ndarray | None = None
    weights: np.ndarray | None = None
    indices: np.ndarray | None = None
    mode: int = 4
    targets: list[dict[str, np.ndarray]] = field(default_factory=list)
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    material: int | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def max_influences(self) -> int:
        """Largest number of non-zero weights on one vertex (0 for an unskinned primitive)."""
        if self.weights is None or self.weights.size == 0:
            return 0
        return int((self.weights > 0).sum(axis=1).max(initial=0))

    def triangles(self) -> np.ndarray:
        """``(T, 3)`` int64 triangle vertex indices for modes 4, 5, 6 (empty for points and lines)."""
        idx = self.indices if self.indices is not None else np.arange(self.vertex_count, dtype=np.int64)
        if self.mode == 4:
            return idx[: len(idx) // 3 * 3].reshape(-1, 3)
        if self.mode == 5 and len(idx) >= 3:
            tri = np.stack([idx[:-2], idx[1:-1], idx[2:]], axis=1)
            odd = np.arange(len(tri)) % 2 == 1
            tri[odd] = tri[odd][:, [1, 0, 2]]
            return tri
        if self.mode == 6 and len(idx) >= 3:
            return np.stack([np.full(len(idx) - 2, idx[0]), idx[1:-1], idx[2:]], axis=1)
        return np.zeros((0, 3), dtype=np.int64)


@dataclass
class Mesh:
    """A mesh: primitives sharing morph-target weights.

    Attributes:
        name: mesh name.
        primitives: its primitives.
        weights: ``(T,)`` float64 default morph target weights (T = target count), empty when none.
        target_names: optional names of the morph targets (glTF ``extras.targetNames``).
        extras: the format's data the model does not interpret.
    """

    name: str
    primitives: list[Primitive]
    weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    target_names: list[str] = field(default_factory=list)
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass
class Instance:
    """A node carrying a mesh, with the skin that deforms it (None for a rigid mesh)."""

    node: int
    mesh: int
    skin: int | None = None


@dataclass
class Channel:
    """One animated property of one node.

    Attributes:
        node: target node index.
        path: one of ``translation``, ``rotation``, ``scale``, ``weights``.
        times: ``(T,)`` float64 key times in seconds, strictly increasing.
        values: ``(T, C)`` float64 for STEP/LINEAR; ``(T, 3, C)`` for CUBICSPLINE (in-tangent, value, out-tangent).
            C is 3 (translation, scale), 4 (rotation, xyzw) or the morph target count (weights).  A baked clip's
            weights are a :class:`TargetSelection`, which ``np.asarray`` turns into that array.
        interpolation: ``STEP``, ``LINEAR`` or ``CUBICSPLINE``.
    """

    node: int
    path: str
    times: np.ndarray
    values: np.ndarray
    interpolation: str = "LINEAR"

    @property
    def key_values(self) -> np.ndarray:
        """``(T, C)`` the values at the keys (the middle element for CUBICSPLINE)."""
        return self.values[:, 1] if self.interpolation == "CUBICSPLINE" else self.values


@dataclass(frozen=True)
class TargetSelection:
    """The ``(keys, targets)`` values of a weights channel whose key ``k`` shows target ``first + k`` alone (weight
    1, every other 0), as a bake writes them, without holding the array: it grows with the square of the clip.

    ``np.asarray`` gives the dense float64 array; :meth:`flat_ones` is all a writer of sparse values needs.
    """

    first: int
    keys: int
    targets: int

    @property
    def shape(self) -> tuple[int, int]:
        return (self.keys, self.targets)

    @property
    def size(self) -> int:
        return self.keys * self.targets

    ndim = 2
    dtype = np.dtype(np.float64)

    def __len__(self) -> int:
        return self.keys

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        dense = np.zeros(self.size, dtype=dtype or np.float64)
        dense[self.flat_ones()] = 1
        return dense.reshape(self.shape)

    def __getitem__(self, index):
        return np.asarray(self)[index]

    def flat_ones(self) -> np.ndarray:
        """``(keys,)`` int64 positions of the ones in the row-major flattened values."""
        keys = np.arange(self.keys, dtype=np.int64)
        return keys * self.targets + self.first + keys


def all_finite(values) -> bool:
    """Whether an array (or a :class:`TargetSelection`, always finite) holds only finite numbers."""
    return isinstance(values, TargetSelection) or bool(np.isfinite(values).all())


@dataclass
class Animation:
    """A named set of channels played together."""

    name: str
    channels: list[Channel]
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def start(self) -> float:
        return min((float(c.times[0]) for c in self.channels if len(c.times)), default=0.0)

    @property
    def end(self) -> float:
        return max((float(c.times[-1]) for c in self.channels if len(c.times)), default=0.0)

    @property
    def duration(self) -> float:
        return self.end - self.start if self.channels else 0.0


@dataclass
class Asset:
    """A loaded file: hierarchy, skins, meshes, animations, and what the format keeps that the model does not.

    Attributes:
        nodes: the node hierarchy.
        skins: skeletons.
        meshes: meshes.
        instances: which node carries which mesh and skin.
        animations: animations.
        scene_roots: node indices at the root of the default scene (all roots when the file has no scene).
        source_format: "gltf" or "usd" (the reader's name).
        source_path: the file it came from, or None.
        passthrough: the format's untouched data, kept so that writing back loses nothing (glTF: the JSON document
            and the binary payload of images and unmodelled accessors; USD: layer metadata).
    """

    nodes: Nodes
    skins: list[Skin] = field(default_factory=list)
    meshes: list[Mesh] = field(default_factory=list)
    instances: list[Instance] = field(default_factory=list)
    animations: list[Animation] = field(default_factory=list)
    scene_roots: list[int] = field(default_factory=list)
    source_format: str = ""
    source_path: str | None = None
    passthrough: dict[str, Any] = field(default_factory=dict)

    def skinned_instances(self) -> list[Instance]:
        """Instances with a skin, in node-index order (the order ``pose`` writes vertices in)."""
        return sorted((i for i in self.instances if i.skin is not None), key=lambda i: i.node)

    def find_animation(self, key: str | int | None) -> int | None:
        """Index of an animation by name or index (string digits count as an index); None when there are none.

        Raises:
            KeyError: no such animation.
        """
        if not self.animations:
            if key is None:
                return None
            raise KeyError(f"no animation {key!r}: the file has none")
        if key is None:
            return 0
        names = [a.name for a in self.animations]
        if isinstance(key, str) and key in names:
            return names.index(key)
        try:
            index = int(key)
        except (TypeError, ValueError):
            raise KeyError(f"no animation named {key!r} (have: {', '.join(repr(n) for n in names)})") from None
        if not 0 <= index < len(self.animations):
            raise KeyError(f"animation index {index} out of range 0..{len(self.animations) - 1}")
        return index


def hierarchy_depth(parents: np.ndarray) -> np.ndarray:
    """Depth of each element of a parent array.

    Args:
        parents: ``(J,)`` int, parent index or -1.  Must be acyclic.

    Returns:
        ``(J,)`` int64, 0 at roots.

    Raises:
        ValueError: the parent array has a cycle.
    """
    parents = np.asarray(parents, dtype=np.int64)
    # Pointer jumping: ``depth[i]`` is the number of steps from i up to ``ancestor[i]`` (to the root once that is
    # -1), and every round doubles the steps, so log2(J) + 1 rounds finish any acyclic array (O(J log J), where
    # one step per round took J rounds on a long chain or a cycle).
    depth = (parents >= 0).astype(np.int64)
    ancestor = parents.copy()
    for _ in range(max(len(parents), 1).bit_length() + 2):
        pending = np.flatnonzero(ancestor >= 0)
        if not len(pending):
            return depth
        above = ancestor[pending]
        depth[pending] += depth[above]
        ancestor[pending] = ancestor[above]
    raise ValueError("the hierarchy has a cycle")


def nearest_ancestor_in(parents: np.ndarray, marked: np.ndarray) -> np.ndarray:
    """Each element's nearest strict ancestor that is marked, in O(N log depth) (pointer jumping).

    Args:
        parents: ``(N,)`` int parent index or -1.  Must be acyclic.
        marked: ``(N,)`` bool.

    Returns:
        ``(N,)`` int64 index of the nearest marked ancestor, -1 where none is.

    Raises:
        ValueError: the parent array has a cycle.
    """
    parents = np.asarray(parents, dtype=np.int64)
    marked = np.asarray(marked, dtype=bool)
    # ``pointer[i]`` is an ancestor of i with no marked node strictly between them; a round that finds pointer[i]
    # unmarked jumps to pointer[pointer[i]], which keeps that true and doubles the distance covered.
    pointer = parents.copy()
    for _ in range(max(len(parents), 1).bit_length() + 2):
        pending = np.flatnonzero(pointer >= 0)
        pending = pending[~marked[pointer[pending]]]
        if not len(pending):
            return pointer
        pointer[pending] = pointer[pointer[pending]]
    raise ValueError("the hierarchy has a cycle")


def levels(parents: np.ndarray) -> list[np.ndarray]:
    """Indices grouped by depth, root level first: the order in which global transforms can be composed.

    Args:
        parents: ``(J,)`` int parent array.

    Returns:
        list of ``(J_d,)`` int64 index arrays, one per depth.
    """
    depth = hierarchy_depth(parents)
    if not len(depth):
        return []
    order = np.argsort(depth, kind="stable").astype(np.int64)  # one pass, however deep the hierarchy
    return np.split(order, np.searchsorted(depth[order], np.arange(1, int(depth.max()) + 1)))
