"""Read UsdSkel stages (.usda, .usdc, .usd, .usdz) into the rig model.

How USD maps onto the model (see also :mod:`dqtool.io.usd`):

- Every ``SkelRoot`` becomes a root node (local transform = its world transform).  Each ``Skeleton`` bound under it
  becomes a node (its transform relative to the SkelRoot) whose children are the skeleton's joints, so that a
  joint's world transform is ``skeleton world · joint skel-space transform``: exactly the joint world transform
  UsdSkel computes.  Joint nodes are named by the last element of the joint path; the full path is kept in
  ``Nodes.extras[i]["usd:joint"]``.
- Rest local TRS come from ``restTransforms`` (or from ``bindTransforms`` made local when there are none).
- Bind space is world space at rest, as glTF assumes: ``inverse_bind = inverse(S · bindTransform)`` and the mesh
  positions are ``S · geomBindTransform · points``, with ``S`` the skeleton's world transform at rest.  Then
  ``sum_k w_k G_k · inverse_bind_k · position`` with ``G_k`` the joint world transform is, term by term,
  ``S(t) · skelSpaceJoint_k(t) · bindTransform_k^-1 · geomBindTransform · points``: the world-space points
  ``UsdSkel.BakeSkinning`` produces (it stores them in the mesh's own space, whose transform skinning ignores).
  When the skeleton sits at the identity, ``inverse_bind`` is just ``inverse(bindTransforms)``.
- A skinned mesh is carried by a root node with the identity transform (glTF's rule for skinned meshes); an
  unskinned mesh by a root node holding its world transform, its points in its own space.
- The stage's timeline is one :class:`Animation`: the bound ``SkelAnimation`` of every skeleton (its own joint order
  mapped onto the skeleton's), blend shape weights (mapped onto each mesh's ``skel:blendShapes`` order, as a
  ``weights`` channel of the mesh node) and time-sampled transforms of SkelRoot, Skeleton and rigid mesh prims.
  A ``SkelAnimation`` child of a Skeleton that is not bound to it becomes an extra animation (``write_usd`` stores
  a rig's second and later animations that way).  Times are seconds: time code / timeCodesPerSecond.
  Interpolation is LINEAR (rotations slerp, as USD interpolates quaternions), STEP for a stage whose
  interpolation type is held.  A value without time samples becomes a one-key channel.
- Polygons are fan-triangulated into ``Primitive.indices`` (front faces counter-clockwise, i.e. leftHanded
  orientation is flipped); the authored topology stays in ``Primitive.extras`` for the writer.
- Normals and texture coordinates that are not per point (``faceVarying``, ``uniform``) are made per point when
  every face corner of a point agrees; otherwise normals become the normalised mean of a point's corner normals
  (hard edges are softened) and texture coordinates are dropped, each with a warning.  The authored arrays stay
  in the file and ``write_usd``/``write_point_cache`` on the same source leave them in place.

What UsdSkel does not do and dqtool does, each with a line in ``asset.passthrough["warnings"]``: non-unit
quaternions are normalised, joint weights that do not sum to 1 are normalised.  What the model cannot hold is
reported there too (blend shape inbetweens, non-mesh skinned prims, time-sampled points).
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import paths
from ..mathx import quat
from ..model import RADIUS_ATTRIBUTE, Animation, Asset, Channel, Instance, Mesh, Nodes, Primitive, Skin

# Tolerances for the repairs the reader makes (and reports).
QUATERNION_TOLERANCE = 1e-6
WEIGHT_SUM_TOLERANCE = 1e-5
_EXACT_TRS = 1e-9
_CORNERS_AGREE = 1e-6

# "Warning: in _Init at line 109 of /opt/USD/pxr/usd/usdSkel/x.cpp -- " before usd-core's message
_DIAGNOSTIC = re.compile(r"^[A-Za-z ]+: in \S+ at line \d+ of \S+ -- ")

RADIUS_PRIMVAR = "dqtool:jointRadius"
DQTOOL_PRIMVAR_NAMESPACE = "dqtool:"


def read_usd(path: str | Path) -> Asset:
    """Read a USD stage with its UsdSkel rigs.

    Args:
        path: a ``.usda``, ``.usdc``, ``.usd`` or ``.usdz`` file.

    Returns:
        the Asset (``source_format="usd"``); ``passthrough["usd"]`` holds the stage metadata (``upAxis``,
        ``metersPerUnit``, ``defaultPrim``, ``timeCodesPerSecond``, ``framesPerSecond``, ``startTimeCode``,
        ``endTimeCode``, ``source``), ``passthrough["warnings"]`` what was repaired or left out.

    Raises:
        InputError: the file cannot be opened, or a rig in it is invalid (one line naming the prim).
    """
    from pxr import Tf, Usd

    path = Path(path)
    diagnostics: list[str] = []
    with usd_diagnostics(diagnostics):
        try:
            check_root_sublayers(path)
            stage = Usd.Stage.Open(str(path))
        except Tf.ErrorException as error:
            raise InputError(f"cannot open as USD: {_first_line(error)}", str(path)) from None
        if stage is None:
            raise InputError("cannot open as USD", str(path))
        check_layer_paths(stage, path)
        asset = _StageReader(stage, path).read()
    asset.passthrough["warnings"] += [f"usd-core: {line}" for line in dict.fromkeys(diagnostics)]
    return asset


def check_root_sublayers(path: Path) -> None:
    """Before the stage is composed: the root layer's sublayers must be regular files (a FIFO or a device would
    block or never end) inside the asset's folder unless ``--allow-external-paths``."""
    from pxr import Sdf

    root = Sdf.Layer.FindOrOpen(str(path))
    for spelled in root.subLayerPaths if root is not None else []:
        file = paths.inside_folder(Path(root.ComputeAbsolutePath(spelled)), "subLayer", path, spelled)
        if file.exists() and not file.is_file():
            raise InputError(f"subLayer {spelled!r}: not a regular file", str(path))


def check_layer_paths(stage, path: Path) -> None:
    """Refuse a stage that composed a layer (sublayer, reference, payload) from outside the asset's folder, unless
    ``--allow-external-paths`` (``dqtool.io.paths``); checked after opening, before anything of the stage is used."""
    root = stage.GetRootLayer()
    for layer in stage.GetUsedLayers():
        if layer.anonymous or not layer.realPath or layer == root:
            continue
        real = layer.realPath.split("[", 1)[0]  # a file inside a package: "pkg.usdz[inner.usdc]"
        paths.inside_folder(Path(real), "layer", path, real)


@contextlib.contextmanager
def usd_diagnostics(sink: list[str]) -> Iterator[None]:
    """Collect what usd-core prints on stderr (its C++ warnings) into ``sink``, one condensed line each, instead of
    letting it reach the terminal, so that a command's output stays its own."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as capture:
        os.dup2(capture.fileno(), 2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            capture.seek(0)
            for line in capture.read().decode(errors="replace").splitlines():
                if line.strip():
                    sink.append(_DIAGNOSTIC.sub("", line.strip()))


# ------------------------------------------------------------------------------------------------ pxr <-> numpy


def matrices_from_gf(values) -> np.ndarray:
    """A ``Vt.Matrix4dArray`` (or list of ``Gf.Matrix4d``) -> ``(J, 4, 4)`` float64 column-vector matrices."""
    array = np.array([np.array(m) for m in values], dtype=np.float64).reshape(-1, 4, 4)
    return np.swapaxes(array, -1, -2)


def matrix_from_gf(value) -> np.ndarray:
    """A ``Gf.Matrix4d`` (row-vector convention) -> ``(4, 4)`` float64 column-vector matrix."""
    return np.array(value, dtype=np.float64).reshape(4, 4).T


def transform_points(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(4, 4)`` matrix applied to ``(N, 3)`` points -> ``(N, 3)`` float64."""
    return np.asarray(points, np.float64) @ matrix[:3, :3].T + matrix[:3, 3]


def transform_normals(matrix: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normals through the inverse transpose of ``matrix``'s 3x3 part, renormalised.

    Returns:
        ``(unit normals (N, 3) float64, per-normal scale (N,) float64)``: the factor that made each unit, so that
        normal offsets can be mapped consistently (``offset @ M.T * scale``).
    """
    inverse_transpose = np.linalg.inv(matrix[:3, :3]).T
    mapped = np.asarray(normals, np.float64) @ inverse_transpose.T
    length = np.linalg.norm(mapped, axis=1)
    scale = np.where(length > 0, 1.0 / np.where(length > 0, length, 1.0), 0.0)
    return mapped * scale[:, None], scale


def _first_line(error: Exception) -> str:
    """The first message of a ``Tf.ErrorException``, without the C++ function and source file it names."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    if not lines:
        return error.__class__.__name__
    message = lines[0]
    quoted = re.search(r" : '(.*)'?$", message)
    return quoted.group(1).rstrip("'") if quoted else message


# -------------------------------------------------------------------------------------------- the model builder


@dataclass
class _NodeList:
    """Nodes as they are found; :meth:`build` turns them into :class:`Nodes`."""

    names: list[str] = field(default_factory=list)
    parents: list[int] = field(default_factory=list)
    matrices: list[np.ndarray] = field(default_factory=list)
    extras: list[dict] = field(default_factory=list)

    def add(self, name: str, parent: int, matrix: np.ndarray, extras: dict) -> int:
        self.names.append(name)
        self.parents.append(parent)
        self.matrices.append(np.asarray(matrix, np.float64))
        self.extras.append(extras)
        return len(self.names) - 1

    def build(self) -> Nodes:
        """TRS decomposed from each matrix; ``has_matrix`` where TRS does not reproduce it (shear)."""
        matrices = np.array(self.matrices, dtype=np.float64).reshape(-1, 4, 4)
        translation, rotation, scale = quat.decompose(matrices)
        rebuilt = quat.compose(translation, rotation, scale)
        tolerance = _EXACT_TRS * (1.0 + np.abs(matrices).max(axis=(1, 2), initial=0.0))
        inexact = np.abs(rebuilt - matrices).max(axis=(1, 2), initial=0.0) > tolerance
        return Nodes(
            names=self.names,
            parents=np.array(self.parents, dtype=np.int64),
            translation=translation,
            rotation=rotation,
            scale=scale,
            matrix=matrices if inexact.any() else None,
            has_matrix=inexact if inexact.any() else None,
            extras=self.extras,
        )


@dataclass
class _SkeletonRecord:
    """What the rest of the reader needs to know about one Skeleton."""

    path: str
    node: int
    skin: int | None
    joint_paths: list[str]
    joint_nodes: list[int]
    animation_path: str | None
    rest_world: np.ndarray  # (4, 4) skeleton world transform at rest
    meshes: list[tuple[int, list[str]]] = field(default_factory=list)  # (mesh node, its skel:blendShapes)


class _StageReader:
    """One read of one stage: walks SkelRoots, then the remaining meshes, and assembles the Asset."""

    def __init__(self, stage, path: Path):
        from pxr import Usd, UsdGeom

        self.stage = stage
        self.path = path
        self.nodes = _NodeList()
        self.skins: list[Skin] = []
        self.meshes: list[Mesh] = []
        self.instances: list[Instance] = []
        self.warnings: list[str] = []
        self.skeletons: dict[str, _SkeletonRecord] = {}
        self.consumed: set[str] = set()
        self.node_prims: dict[int, tuple[str, int]] = {}  # node -> (prim path, parent node) for xform animation
        self.tcps = float(stage.GetTimeCodesPerSecond()) or 24.0
        self.interpolation = "STEP" if stage.GetInterpolationType() == Usd.InterpolationTypeHeld else "LINEAR"
        self.start_code = float(stage.GetStartTimeCode()) if stage.HasAuthoredTimeCodeRange() else 0.0
        self.predicate = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)
        self.xform_cache = UsdGeom.XformCache(Usd.TimeCode.EarliestTime())

    # ------------------------------------------------------------------------------------------------ top level

    def read(self) -> Asset:
        from pxr import Usd, UsdSkel

        roots = [p for p in Usd.PrimRange.Stage(self.stage, self.predicate) if p.IsA(UsdSkel.Root)]
        for root in roots:
            self._read_skel_root(root)
        self._read_rigid_meshes()
        timeline = self._timeline()
        nodes = self.nodes.build()
        return Asset(
            nodes=nodes,
            skins=self.skins,
            meshes=self.meshes,
            instances=self.instances,
            animations=timeline,
            scene_roots=[i for i, p in enumerate(self.nodes.parents) if p < 0],
            source_format="usd",
            source_path=str(self.path),
            passthrough={"usd": self._metadata(), "warnings": self.warnings},
        )

    def _metadata(self) -> dict:
        from pxr import UsdGeom

        stage = self.stage
        default = stage.GetDefaultPrim()
        info = {
            "upAxis": str(UsdGeom.GetStageUpAxis(stage)),
            "metersPerUnit": float(UsdGeom.GetStageMetersPerUnit(stage)),
            "defaultPrim": default.GetName() if default else None,
            "timeCodesPerSecond": self.tcps,
            "framesPerSecond": float(stage.GetFramesPerSecond()),
            "source": str(self.path.resolve()),
        }
        if stage.HasAuthoredTimeCodeRange():
            info["startTimeCode"] = float(stage.GetStartTimeCode())
            info["endTimeCode"] = float(stage.GetEndTimeCode())
        return info

    def warn(self, message: str) -> None:
        self.warnings.append(message)

    def fail(self, prim_path, message: str) -> InputError:
        return InputError(f"{prim_path}: {message}", str(self.path))

    # ------------------------------------------------------------------------------------------------ transforms

    def world(self, prim) -> np.ndarray:
        """``(4, 4)`` world transform of ``prim`` at rest (its first time sample when its transform is animated)."""
        return matrix_from_gf(self.xform_cache.GetLocalToWorldTransform(prim))

    def _transform_varies(self, prim) -> bool:
        from pxr import UsdGeom

        while prim and not prim.IsPseudoRoot():
            xformable = UsdGeom.Xformable(prim)
            if xformable and xformable.TransformMightBeTimeVarying():
                return True
            prim = prim.GetParent()
        return False

    def add_prim_node(self, prim, parent: int, parent_world: np.ndarray, kind: str) -> tuple[int, np.ndarray]:
        """A node for ``prim`` under ``parent`` (whose world transform is ``parent_world``); returns (node, world)."""
        world = self.world(prim)
        node = self.nodes.add(display_name(prim), parent, np.linalg.inv(parent_world) @ world,
                              {"usd:path": str(prim.GetPath()), "usd:kind": kind})
        if self._transform_varies(prim):
            self.node_prims[node] = (str(prim.GetPath()), parent)
        return node, world

    # ------------------------------------------------------------------------------------------------ SkelRoots

    def _read_skel_root(self, root_prim) -> None:
        """The SkelRoot's node, its Skeletons, and its skinning targets in prim order."""
        from pxr import UsdSkel

        root = UsdSkel.Root(root_prim)
        cache = UsdSkel.Cache()
        cache.Populate(root, self.predicate)
        root_node, root_world = self.add_prim_node(root_prim, -1, np.eye(4), "SkelRoot")
        order = {str(prim.GetPath()): k for k, prim in enumerate(_descendants(root_prim, self.predicate))}
        targets = []
        for binding in cache.ComputeSkelBindings(root, self.predicate):
            record = self._skeleton(binding.GetSkeleton(), cache, root_prim, root_node, root_world)
            targets += [(query, record) for query in binding.GetSkinningTargets()]
        for prim in _descendants(root_prim, self.predicate):
            if prim.IsA(UsdSkel.Skeleton):
                self._skeleton(UsdSkel.Skeleton(prim), cache, root_prim, root_node, root_world)
        targets.sort(key=lambda item: order.get(str(item[0].GetPrim().GetPath()), len(order)))
        for query, record in targets:
            self._read_skinning_target(query, record)

    def _skeleton(self, skeleton, cache, root_prim, root_node: int, root_world: np.ndarray) -> _SkeletonRecord:
        """The record of a Skeleton, reading it (nodes, skin) the first time it is met."""
        prim = skeleton.GetPrim()
        key = str(prim.GetPath())
        if key in self.skeletons:
            return self.skeletons[key]
        inside = prim.GetPath().HasPrefix(root_prim.GetPath())
        parent, parent_world = (root_node, root_world) if inside else (-1, np.eye(4))
        node, world = self.add_prim_node(prim, parent, parent_world, "Skeleton")
        joint_paths = [str(j) for j in (skeleton.GetJointsAttr().Get() or [])]
        query = cache.GetSkelQuery(skeleton)
        anim_query = query.GetAnimQuery() if query else None
        anim_path = str(anim_query.GetPrim().GetPath()) if anim_query else None
        record = _SkeletonRecord(key, node, None, joint_paths, [], anim_path, world)
        self.skeletons[key] = record
        if not joint_paths:
            self.warn(f"{key}: skeleton has no joints: no skin")
            return record
        self._read_joints(skeleton, record)
        return record

    def _read_joints(self, skeleton, record: _SkeletonRecord) -> None:
        from pxr import UsdSkel, Vt

        path = record.path
        joints = record.joint_paths
        if len(set(joints)) != len(joints):
            raise self.fail(path, "skeleton joints has duplicate joint paths")
        topology = UsdSkel.Topology(Vt.TokenArray(joints))
        valid, reason = topology.Validate()
        if not valid:
            raise self.fail(path, f"invalid joint hierarchy: {reason}")
        parents = np.array(topology.GetParentIndices(), dtype=np.int64)
        bind = self._joint_matrices(skeleton.GetBindTransformsAttr(), len(joints), path, "bindTransforms")
        if bind is None:
            raise self.fail(path, "skeleton has joints but no bindTransforms")
        rest = self._joint_matrices(skeleton.GetRestTransformsAttr(), len(joints), path, "restTransforms")
        if rest is None:
            rest = local_from_skel_space(bind, parents)
            self.warn(f"{path}: no restTransforms: the rest pose is the bind pose (UsdSkel itself cannot apply an "
                      "animation that leaves joints out to such a skeleton)")
        singular = np.flatnonzero(np.abs(np.linalg.det(bind)) < 1e-12)
        if len(singular):
            raise self.fail(path, f"bindTransforms of joint {int(singular[0])} ({joints[singular[0]]}) is singular")
        names = _remembered(skeleton.GetPrim(), "dqtool:jointNames", [j.rsplit("/", 1)[-1] for j in joints])
        for j, joint in enumerate(joints):
            parent = record.node if parents[j] < 0 else record.joint_nodes[parents[j]]
            record.joint_nodes.append(self.nodes.add(names[j], int(parent), rest[j],
                                                     {"usd:joint": joint, "usd:skeleton": path}))
        record.skin = len(self.skins)
        self.skins.append(Skin(
            name=display_name(skeleton.GetPrim()),
            joints=np.array(record.joint_nodes, dtype=np.int64),
            inverse_bind=np.linalg.inv(record.rest_world @ bind),
            skeleton=record.node,
            extras={"usd:path": path, "usd:animationSource": record.animation_path},
        ))

    def _joint_matrices(self, attr, count: int, path: str, name: str) -> np.ndarray | None:
        """``(J, 4, 4)`` from a matrix4d[] attribute, None when not authored; wrong length is an error."""
        value = attr.Get() if attr else None
        if value is None or len(value) == 0:
            return None
        if len(value) != count:
            raise self.fail(path, f"{name} has {len(value)} matrices for {count} joints")
        return matrices_from_gf(value)

    # --------------------------------------------------------------------------------------- skinned meshes

    def _read_skinning_target(self, query, record: _SkeletonRecord) -> None:
        from pxr import UsdGeom

        prim = query.GetPrim()
        key = str(prim.GetPath())
        if key in self.consumed:
            return
        self.consumed.add(key)
        influences = self._influence_primvars(query, prim)
        if not prim.IsA(UsdGeom.Mesh):
            self.warn(f"{key}: skinned {prim.GetTypeName()} is not a mesh: left out")
            return
        mesh = UsdGeom.Mesh(prim)
        points = self._points(mesh)
        if points is None:
            return
        skinned = influences is not None and record.skin is not None
        to_model = record.rest_world @ _geom_bind(query) if skinned else np.eye(4)
        primitive, normal_scale = self._primitive(mesh, points, to_model)
        if skinned:
            primitive.joints, primitive.weights = self._influences(influences, query, record, key, len(points))
            primitive.extras["usd:skinningMethod"] = str(query.GetSkinningMethod())
            primitive.extras["usd:geomBindTransform"] = _geom_bind(query)
        elif influences is not None:
            self.warn(f"{key}: joint influences but skeleton {record.path} has no joints: read as a rigid mesh")
        shapes = self._blend_shapes(query, primitive, to_model, normal_scale, key)
        if skinned:
            node = self.nodes.add(display_name(prim), -1, np.eye(4), {"usd:path": key, "usd:kind": "Mesh"})
        else:
            node, _ = self.add_prim_node(prim, -1, np.eye(4), "Mesh")
        self._add_mesh(prim, primitive, node, record.skin if skinned else None, shapes)
        if shapes:
            record.meshes.append((node, shapes))

    def _influence_primvars(self, query, prim):
        """The joint influences as far as they can be checked without points, or None when there are none.

        Returns:
            ``(indices (V,) int64, weights (V,) float64, interpolation, elementSize)``.
        """
        indices, weights = query.GetJointIndicesPrimvar(), query.GetJointWeightsPrimvar()
        authored = [bool(p) and p.HasAuthoredValue() for p in (indices, weights)]
        where = prim.GetPath()
        if not any(authored):
            return None
        if not all(authored):
            raise self.fail(where, "has only one of primvars:skel:jointIndices and primvars:skel:jointWeights")
        interpolations = (str(indices.GetInterpolation()), str(weights.GetInterpolation()))
        if interpolations[0] != interpolations[1]:
            raise self.fail(where, f"jointIndices interpolation {interpolations[0]!r} differs from jointWeights "
                                   f"interpolation {interpolations[1]!r}")
        if interpolations[0] not in ("constant", "vertex"):
            raise self.fail(where, f"joint influence interpolation {interpolations[0]!r} is neither 'constant' "
                                   "nor 'vertex'")
        sizes = (int(indices.GetElementSize()), int(weights.GetElementSize()))
        if sizes[0] != sizes[1]:
            raise self.fail(where, f"jointIndices elementSize {sizes[0]} differs from jointWeights elementSize "
                                   f"{sizes[1]}")
        if sizes[0] < 1:
            raise self.fail(where, f"joint influence elementSize {sizes[0]} is not positive")
        index_values = self._numbers(indices, where, np.int64)
        weight_values = self._numbers(weights, where, np.float64)
        if len(index_values) != len(weight_values):
            raise self.fail(where, f"jointIndices has {len(index_values)} entries, jointWeights {len(weight_values)}")
        if indices.ValueMightBeTimeVarying() or weights.ValueMightBeTimeVarying():
            self.warn(f"{where}: joint influences are time-sampled: the default value is read")
        return index_values, weight_values, interpolations[0], sizes[0]

    def _numbers(self, primvar, where, dtype) -> np.ndarray:
        """``(V,)`` array of a numeric array primvar; an unknown type or a missing value is an error."""
        value = primvar.Get()
        try:
            return np.array(value, dtype=dtype).reshape(-1)
        except (TypeError, ValueError):
            raise self.fail(where, f"{primvar.GetAttr().GetName()} holds no numbers (type "
                                   f"{primvar.GetTypeName() or 'unknown'}: {value!r})") from None

    def _influences(self, influences, query, record: _SkeletonRecord, where: str, count: int):
        """``(joints (N, K) int64 into the skeleton's joints, weights (N, K) float32)``, checked and normalised."""
        indices, weights, interpolation, k = influences
        expected = k if interpolation == "constant" else count * k
        if len(indices) != expected:
            raise self.fail(where, f"{len(indices)} joint influences for {count} points with elementSize {k} "
                                   f"({interpolation}): expected {expected}")
        indices, weights = indices.reshape(-1, k), weights.reshape(-1, k)
        if interpolation == "constant":
            indices, weights = np.repeat(indices, count, axis=0), np.repeat(weights, count, axis=0)
        order = self._mesh_joint_order(query, record, where)
        bad = np.argwhere((indices < 0) | (indices >= len(order)))
        if len(bad):
            vertex, slot = bad[0]
            raise self.fail(where, f"joint index {int(indices[vertex, slot])} at point {int(vertex)} is outside "
                                   f"0..{len(order) - 1}")
        if not np.all(np.isfinite(weights)):
            raise self.fail(where, f"jointWeights of point {int(np.argwhere(~np.isfinite(weights))[0, 0])} "
                                   "is not finite")
        weights = self._normalised_weights(weights, where)
        # a slot without weight names joint 0: USD allows any index there, glTF validators flag a used one
        return np.where(weights != 0, order[indices], 0), weights

    def _mesh_joint_order(self, query, record: _SkeletonRecord, where: str) -> np.ndarray:
        """``(J_mesh,)`` int64: skeleton joint index of each entry of the mesh's joint order (skel:joints)."""
        order = query.GetJointOrder()
        if order is None:
            return np.arange(len(record.joint_paths), dtype=np.int64)
        position = {joint: j for j, joint in enumerate(record.joint_paths)}
        missing = [str(j) for j in order if str(j) not in position]
        if missing:
            raise self.fail(where, f"skel:joints names {missing[0]!r}, which skeleton {record.path} does not have")
        return np.array([position[str(j)] for j in order], dtype=np.int64)

    def _normalised_weights(self, weights: np.ndarray, where: str) -> np.ndarray:
        if np.any(weights < 0):
            self.warn(f"{where}: {int(np.any(weights < 0, axis=1).sum())} points have negative joint weights")
        sums = weights.sum(axis=1)
        off = (np.abs(sums - 1.0) > WEIGHT_SUM_TOLERANCE) & (sums != 0)
        if off.any():
            self.warn(f"{where}: joint weights of {int(off.sum())} points did not sum to 1 (normalised)")
            weights = weights.copy()
            weights[off] /= sums[off, None]
        if np.any(sums == 0):
            self.warn(f"{where}: {int((sums == 0).sum())} points have no joint weight")
        return weights.astype(np.float32)

    # ----------------------------------------------------------------------------------------- blend shapes

    def _blend_shapes(self, query, primitive: Primitive, to_model: np.ndarray, normal_scale: np.ndarray | None,
                      where: str) -> list[str]:
        """Fill ``primitive.targets`` from the mesh's BlendShapes; returns their names (skel:blendShapes order)."""
        from pxr import UsdSkel

        order = [str(name) for name in (query.GetBlendShapeOrder() or [])]
        relationship = query.GetBlendShapeTargetsRel()
        targets = list(relationship.GetTargets()) if relationship else []
        if not order and not targets:
            return []
        if len(order) != len(targets):
            self.warn(f"{where}: {len(order)} skel:blendShapes for {len(targets)} skel:blendShapeTargets: "
                      "blend shapes left out")
            return []
        count = primitive.vertex_count
        for name, target in zip(order, targets):
            shape = UsdSkel.BlendShape(self.stage.GetPrimAtPath(target))
            if not shape:
                raise self.fail(where, f"blend shape target {target} is not a BlendShape")
            delta, normal_delta = self._blend_shape_deltas(shape, count)
            model = {"POSITION": (delta @ to_model[:3, :3].T).astype(np.float32)}
            if normal_delta is not None and primitive.normals is not None:
                inverse_transpose = np.linalg.inv(to_model[:3, :3]).T
                model["NORMAL"] = (normal_delta @ inverse_transpose.T * normal_scale[:, None]).astype(np.float32)
            primitive.targets.append(model)
            if shape.GetInbetweens():
                self.warn(f"{target}: blend shape inbetweens are not modelled: only the full shape is read")
        return order

    def _blend_shape_deltas(self, shape, count: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Dense ``(N, 3)`` float64 point offsets and normal offsets (or None) of one BlendShape."""
        where = shape.GetPrim().GetPath()
        offsets = np.array(shape.GetOffsetsAttr().Get() or [], dtype=np.float64).reshape(-1, 3)
        normals = shape.GetNormalOffsetsAttr().Get()
        normals = None if normals is None or len(normals) == 0 else np.array(normals, np.float64).reshape(-1, 3)
        indices = shape.GetPointIndicesAttr().Get()
        if indices is None or len(indices) == 0:
            indices = np.arange(count if len(offsets) == 0 else len(offsets))
        indices = np.array(indices, dtype=np.int64)
        if len(offsets) == 0:
            offsets = np.zeros((len(indices), 3))
        for name, values in (("offsets", offsets), ("normalOffsets", normals)):
            if values is not None and len(values) != len(indices):
                raise self.fail(where, f"{name} has {len(values)} entries for {len(indices)} points")
        if np.any((indices < 0) | (indices >= count)):
            raise self.fail(where, f"pointIndices reach outside 0..{count - 1}")
        dense = np.zeros((count, 3))
        dense[indices] = offsets
        if normals is None:
            return dense, None
        dense_normals = np.zeros((count, 3))
        dense_normals[indices] = normals
        return dense, dense_normals

    # ------------------------------------------------------------------------------------------- geometry

    def _points(self, mesh) -> np.ndarray | None:
        """``(N, 3)`` float64 rest points, or None (with a warning) for a mesh without any."""
        from pxr import Usd

        attr = mesh.GetPointsAttr()
        where = mesh.GetPath()
        value = attr.Get()
        if value is None and attr.GetNumTimeSamples():
            value = attr.Get(Usd.TimeCode.EarliestTime())
            self.warn(f"{where}: points are time-sampled: the first sample is read")
        if value is None or len(value) == 0:
            self.warn(f"{where}: mesh has no points: left out")
            return None
        points = np.array(value, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(points)):
            raise self.fail(where, f"point {int(np.argwhere(~np.isfinite(points))[0, 0])} is not finite")
        return points

    def _primitive(self, mesh, points: np.ndarray, to_model: np.ndarray) -> tuple[Primitive, np.ndarray | None]:
        """Positions, triangles, normals, texture coordinates, colours and dqtool primvars of one mesh.

        Args:
            mesh: the UsdGeom.Mesh; points: its ``(N, 3)`` float64 rest points.
            to_model: ``(4, 4)`` from the mesh's points to model positions.

        Returns:
            ``(primitive, normal scale (N,) float64 or None)``: the factor that made each mapped normal unit.
        """
        where = mesh.GetPath()
        counts, corners = self._topology(mesh, len(points))
        orientation = str(mesh.GetOrientationAttr().Get() or "rightHanded")
        flip = (orientation == "leftHanded") != (np.linalg.det(to_model[:3, :3]) < 0)
        primitive = Primitive(
            positions=transform_points(to_model, points).astype(np.float32),
            indices=fan_triangulate(counts, corners, flip),
            extras={"usd:path": str(where), "usd:faceVertexCounts": counts, "usd:faceVertexIndices": corners,
                    "usd:orientation": orientation,
                    "usd:subdivisionScheme": str(mesh.GetSubdivisionSchemeAttr().Get() or "catmullClark")},
        )
        if np.any(counts < 3):
            self.warn(f"{where}: {int((counts < 3).sum())} faces with fewer than 3 corners are left out")
        holes = mesh.GetHoleIndicesAttr().Get()
        if holes is not None and len(holes):
            self.warn(f"{where}: hole faces are triangulated like the others")
        normal_scale = self._read_normals(mesh, primitive, counts, corners, to_model)
        self._read_primvars(mesh, primitive, counts, corners)
        return primitive, normal_scale

    def _topology(self, mesh, count: int) -> tuple[np.ndarray, np.ndarray]:
        where = mesh.GetPath()
        counts = np.array(mesh.GetFaceVertexCountsAttr().Get() or [], dtype=np.int64)
        corners = np.array(mesh.GetFaceVertexIndicesAttr().Get() or [], dtype=np.int64)
        if np.any(counts < 0) or counts.sum() != len(corners):
            raise self.fail(where, f"faceVertexCounts add up to {int(counts.sum())} but there are {len(corners)} "
                                   "faceVertexIndices")
        bad = np.flatnonzero((corners < 0) | (corners >= count))
        if len(bad):
            raise self.fail(where, f"faceVertexIndices[{int(bad[0])}] = {int(corners[bad[0]])} is outside "
                                   f"0..{count - 1}")
        return counts, corners

    def _read_normals(self, mesh, primitive: Primitive, counts, corners, to_model: np.ndarray) -> np.ndarray | None:
        """Set ``primitive.normals``; returns the ``(N,)`` normalising scale (None without normals)."""
        from pxr import UsdGeom

        primvar = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("normals")
        if primvar and primvar.HasAuthoredValue():
            values, interpolation = primvar.ComputeFlattened(), str(primvar.GetInterpolation())
        else:
            values, interpolation = mesh.GetNormalsAttr().Get(), str(mesh.GetNormalsInterpolation())
        if values is None or len(values) == 0:
            return None
        values = np.array(values, dtype=np.float64).reshape(-1, 3)
        where = mesh.GetPath()
        per_point, agree = per_point_values(values, interpolation, counts, corners, primitive.vertex_count)
        if per_point is None:
            self.warn(f"{where}: {len(values)} normals do not fit {interpolation} interpolation: left out")
            return None
        if not agree:
            self.warn(f"{where}: {interpolation} normals differ between the corners of a point: each point gets "
                      "their normalised mean (the authored normals stay in the file)")
        normals, scale = transform_normals(to_model, per_point)
        primitive.normals = normals.astype(np.float32)
        primitive.extras["usd:normalsInterpolation"] = interpolation
        return scale

    def _read_primvars(self, mesh, primitive: Primitive, counts, corners) -> None:
        """Texture coordinates (``st`` first), vertex colours and ``primvars:dqtool:*`` attributes."""
        from pxr import UsdGeom

        where = mesh.GetPath()
        uv_names = []
        primvars = [p for p in UsdGeom.PrimvarsAPI(mesh).GetPrimvars() if p.HasAuthoredValue()]
        primvars.sort(key=lambda p: (p.GetPrimvarName() != "st", str(p.GetPrimvarName())))
        for primvar in primvars:
            name = str(primvar.GetPrimvarName())
            is_uv = _is_texcoord(name, primvar.GetTypeName())
            if not (is_uv or name == "displayColor" or name.startswith(DQTOOL_PRIMVAR_NAMESPACE)):
                continue
            values = primvar.ComputeFlattened()
            if values is None or len(values) == 0:
                continue
            values = np.array(values, dtype=np.float64)
            interpolation = str(primvar.GetInterpolation())
            flat = values.reshape(len(values), -1)
            per_point, agree = per_point_values(flat, interpolation, counts, corners, primitive.vertex_count)
            if per_point is None or not agree:
                self.warn(f"{where}: primvar {name} ({interpolation}) is not per point: left out of the model")
                continue
            if is_uv:
                uv = per_point[:, :2].copy()
                uv[:, 1] = 1.0 - uv[:, 1]
                primitive.texcoords.append(uv.astype(np.float32))
                uv_names.append(name)
            elif name == "displayColor":
                if interpolation != "constant":
                    primitive.colors.append(per_point.astype(np.float32))
            else:
                key = name[len(DQTOOL_PRIMVAR_NAMESPACE):]
                key = RADIUS_ATTRIBUTE if key == RADIUS_PRIMVAR[len(DQTOOL_PRIMVAR_NAMESPACE):] else key
                primitive.attributes[key] = (per_point[:, 0] if per_point.shape[1] == 1 else per_point).astype(
                    np.float32)
        primitive.extras["usd:uvNames"] = uv_names

    def _add_mesh(self, prim, primitive: Primitive, node: int, skin: int | None, shapes: list[str]) -> None:
        self.meshes.append(Mesh(
            name=display_name(prim),
            primitives=[primitive],
            weights=np.zeros(len(primitive.targets)),
            target_names=_remembered(prim, "dqtool:targetNames", shapes),
            extras={"usd:path": str(prim.GetPath())},
        ))
        self.instances.append(Instance(node=node, mesh=len(self.meshes) - 1, skin=skin))

    def _read_rigid_meshes(self) -> None:
        from pxr import Usd, UsdGeom

        for prim in Usd.PrimRange.Stage(self.stage, self.predicate):
            key = str(prim.GetPath())
            if not prim.IsA(UsdGeom.Mesh) or key in self.consumed:
                continue
            self.consumed.add(key)
            mesh = UsdGeom.Mesh(prim)
            points = self._points(mesh)
            if points is None:
                continue
            primitive, _ = self._primitive(mesh, points, np.eye(4))
            node, _ = self.add_prim_node(prim, -1, np.eye(4), "Mesh")
            self._add_mesh(prim, primitive, node, None, [])

    # ----------------------------------------------------------------------------------------------- animation

    def _timeline(self) -> list[Animation]:
        """The stage's timeline as one Animation, then the unbound SkelAnimation children of Skeletons, one
        Animation per prim name (so a clip written for several skeletons comes back as one)."""
        from pxr import UsdSkel

        channels: list[Channel] = []
        sources: list[str] = []
        extra: dict[str, Animation] = {}
        for record in self.skeletons.values():
            if record.animation_path:
                channels += self._skel_animation_channels(record.animation_path, record)
                sources.append(record.animation_path)
            for child in self.stage.GetPrimAtPath(record.path).GetChildren():
                path = str(child.GetPath())
                if child.IsA(UsdSkel.Animation) and path != record.animation_path:
                    name = display_name(child)
                    clip = extra.setdefault(name, Animation(name, [], {"usd:animationSources": []}))
                    clip.channels += self._skel_animation_channels(path, record)
                    clip.extras["usd:animationSources"].append(path)
        channels += self._xform_channels()
        timeline = []
        if channels:
            names = {display_name(self.stage.GetPrimAtPath(source)) for source in sources}
            name = names.pop() if len(names) == 1 else "timeline"
            timeline.append(Animation(name, channels, extras={"usd:animationSources": sources}))
        return timeline + [clip for clip in extra.values() if clip.channels]

    def _skel_animation_channels(self, anim_path: str, record: _SkeletonRecord) -> list[Channel]:
        from pxr import UsdSkel

        anim = UsdSkel.Animation(self.stage.GetPrimAtPath(anim_path))
        if not anim:
            self.warn(f"{anim_path}: animation source is not a SkelAnimation: ignored")
            return []
        channels = self._joint_channels(anim, record) if record.joint_nodes else []
        return channels + self._blend_shape_channels(anim, record)

    def _joint_channels(self, anim, record: _SkeletonRecord) -> list[Channel]:
        where = anim.GetPath()
        joints = [str(j) for j in (anim.GetJointsAttr().Get() or [])]
        if not joints:
            return []
        position = {joint: j for j, joint in enumerate(record.joint_paths)}
        unknown = [j for j in joints if j not in position]
        if unknown:
            self.warn(f"{where}: {len(unknown)} animated joints are not in {record.path} (e.g. {unknown[0]!r}): "
                      "ignored")
        attributes = {"translation": anim.GetTranslationsAttr(), "rotation": anim.GetRotationsAttr(),
                      "scale": anim.GetScalesAttr()}
        sampled = {}
        for path, attr in attributes.items():
            keys, values = self._samples(attr, len(joints), 4 if path == "rotation" else 3)
            if keys is None:
                self.warn(f"{where}: {attr.GetName()} missing or not one value per joint: UsdSkel ignores the "
                          "joint transforms of this animation, and so does dqtool")
                return []
            sampled[path] = (keys, values)
        sampled["rotation"] = (sampled["rotation"][0], self._unit_rotations(sampled["rotation"][1], where))
        channels = []
        for k, joint in enumerate(joints):
            if joint not in position:
                continue
            node = record.joint_nodes[position[joint]]
            for path, (keys, values) in sampled.items():
                channels.append(Channel(node, path, keys / self.tcps, values[:, k].copy(), self.interpolation))
        return channels

    def _samples(self, attr, count: int, width: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(time codes (T,), values (T, count, width) float64)`` of an array attribute; (None, None) if unusable."""
        if not attr or not attr.HasAuthoredValue():
            return None, None
        codes = [float(t) for t in attr.GetTimeSamples()]
        values = [attr.Get(t) for t in codes] if codes else [attr.Get()]
        if any(v is None or len(v) != count for v in values):
            return None, None
        keys = np.array(codes if codes else [self.start_code], dtype=np.float64)
        return keys, np.array([np.array(v, dtype=np.float64).reshape(count, width) for v in values])

    def _unit_rotations(self, rotations: np.ndarray, where) -> np.ndarray:
        norms = np.linalg.norm(rotations, axis=-1)
        off = np.abs(norms - 1.0) > QUATERNION_TOLERANCE
        if off.any():
            self.warn(f"{where}: {int(off.sum())} joint rotations were not unit quaternions (normalised; UsdSkel "
                      "would have scaled the joints)")
        return quat.normalize(rotations)

    def _blend_shape_channels(self, anim, record: _SkeletonRecord) -> list[Channel]:
        names = [str(n) for n in (anim.GetBlendShapesAttr().Get() or [])]
        if not names or not record.meshes:
            return []
        keys, values = self._samples(anim.GetBlendShapeWeightsAttr(), len(names), 1)
        if keys is None:
            self.warn(f"{anim.GetPath()}: blendShapeWeights missing or not one weight per blend shape: ignored")
            return []
        values = values[..., 0]
        column = {name: k for k, name in enumerate(names)}
        channels = []
        for node, shapes in record.meshes:
            weights = np.zeros((len(keys), len(shapes)))
            for s, shape in enumerate(shapes):
                if shape in column:
                    weights[:, s] = values[:, column[shape]]
            channels.append(Channel(node, "weights", keys / self.tcps, weights, self.interpolation))
        return channels

    def _xform_channels(self) -> list[Channel]:
        """TRS channels of SkelRoot, Skeleton and rigid mesh nodes whose prims' transforms are time-sampled, keyed at
        every time sample and every integer time code between (exact there, LINEAR/slerp in between)."""
        from pxr import UsdGeom

        channels = []
        for node, (path, parent) in self.node_prims.items():
            prim = self.stage.GetPrimAtPath(path)
            codes = sorted(_xform_time_samples(prim))
            if len(codes) < 2:
                continue
            # USD interpolates each xformOp on its own (Euler angles, matrices): sample every frame between.
            codes = sorted(set(codes) | set(np.arange(np.ceil(codes[0]), np.floor(codes[-1]) + 1).tolist()))
            local = []
            for code in codes:
                cache = UsdGeom.XformCache(code)
                world = matrix_from_gf(cache.GetLocalToWorldTransform(prim))
                parent_path = self.nodes.extras[parent].get("usd:path") if parent >= 0 else None
                parent_world = (matrix_from_gf(cache.GetLocalToWorldTransform(self.stage.GetPrimAtPath(parent_path)))
                                if parent_path else np.eye(4))
                local.append(np.linalg.inv(parent_world) @ world)
            translation, rotation, scale = quat.decompose(np.array(local))
            times = np.array(codes) / self.tcps
            for name, values in (("translation", translation), ("rotation", rotation), ("scale", scale)):
                if np.ptp(values, axis=0).max() > _EXACT_TRS:
                    channels.append(Channel(node, name, times, values, self.interpolation))
        return channels


# ------------------------------------------------------------------------------------------------- pure helpers


def display_name(prim) -> str:
    """The name ``write_usd`` remembered for a prim whose name had to be made a valid identifier, else its name."""
    kept = prim.GetCustomDataByKey("dqtool:name")
    return str(kept) if kept is not None else str(prim.GetDisplayName() or prim.GetName())


def _remembered(prim, key: str, names: list[str]) -> list[str]:
    """Original names ``write_usd`` kept in ``customData[key]`` when they fit ``names``, else ``names``."""
    kept = prim.GetCustomDataByKey(key)
    return [str(n) for n in kept] if kept is not None and len(kept) == len(names) else list(names)


def _descendants(prim, predicate):
    from pxr import Usd

    return iter(Usd.PrimRange(prim, predicate))


_TWO_COMPONENT_ARRAYS = ("VtArray<GfVec2f>", "VtArray<GfVec2d>", "VtArray<GfVec2h>")


def _is_texcoord(name: str, type_name) -> bool:
    """A two-component array primvar with the texture-coordinate role, or named ``st*``/``uv*``."""
    if type_name.cppTypeName not in _TWO_COMPONENT_ARRAYS:
        return False
    return type_name.role == "TextureCoordinate" or name.startswith(("st", "uv"))


def _geom_bind(query) -> np.ndarray:
    return matrix_from_gf(query.GetGeomBindTransform())


def _xform_time_samples(prim) -> set[float]:
    """Time codes at which the transform of ``prim`` or an ancestor is sampled."""
    from pxr import UsdGeom

    codes: set[float] = set()
    while prim and not prim.IsPseudoRoot():
        xformable = UsdGeom.Xformable(prim)
        if xformable:
            codes.update(float(t) for t in xformable.GetTimeSamples())
        prim = prim.GetParent()
    return codes


def local_from_skel_space(skel_space: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Joint-local transforms from skeleton-space ones.

    Args:
        skel_space: ``(J, 4, 4)`` float64 skeleton-space joint transforms.
        parents: ``(J,)`` int parent joint index or -1.

    Returns:
        ``(J, 4, 4)`` float64: ``inverse(skel_space[parent]) · skel_space[j]`` (``skel_space[j]`` at roots).
    """
    local = skel_space.copy()
    has_parent = parents >= 0
    local[has_parent] = np.linalg.inv(skel_space[parents[has_parent]]) @ skel_space[has_parent]
    return local


def fan_triangulate(counts: np.ndarray, corners: np.ndarray, flip: bool = False) -> np.ndarray:
    """Fan-triangulate polygons.

    Args:
        counts: ``(F,)`` int64 corners per face (faces with fewer than 3 are skipped).
        corners: ``(sum(counts),)`` int64 point index of each corner.
        flip: reverse the winding of every triangle.

    Returns:
        ``(3 * T,)`` int64 point indices, triangles ``(first, k, k + 1)`` of each face.
    """
    counts = np.asarray(counts, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(counts) else np.zeros(0, np.int64)
    per_face = np.maximum(counts - 2, 0)
    face = np.repeat(np.arange(len(counts)), per_face)
    step = np.arange(per_face.sum()) - np.repeat(np.cumsum(per_face) - per_face, per_face)
    first = starts[face]
    second, third = first + step + 1, first + step + 2
    if flip:
        second, third = third, second
    return np.asarray(corners, np.int64)[np.stack([first, second, third], axis=1)].reshape(-1)


def per_point_values(values: np.ndarray, interpolation: str, counts: np.ndarray, corners: np.ndarray,
                     count: int) -> tuple[np.ndarray | None, bool]:
    """A primvar as one value per point.

    Args:
        values: ``(V, C)`` float64 flattened primvar values.
        interpolation: ``constant``, ``uniform``, ``varying``, ``vertex`` or ``faceVarying``.
        counts: ``(F,)`` int64 faceVertexCounts; corners: ``(M,)`` int64 faceVertexIndices.
        count: the number of points N.

    Returns:
        ``(per-point values (N, C) float64 or None when the size does not fit, agree)``; for per-face and
        per-corner values ``agree`` says whether all corners of each point held the same value (the result is
        then exact; otherwise it is the mean over the point's corners, and points without a corner get zeros).
    """
    values = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    if interpolation == "constant":
        return (np.repeat(values[:1], count, axis=0), True) if len(values) >= 1 else (None, False)
    if interpolation in ("vertex", "varying"):
        return (values, True) if len(values) == count else (None, False)
    if interpolation == "uniform":
        if len(values) != len(counts):
            return None, False
        values = np.repeat(values, counts, axis=0)
    elif len(values) != len(corners):
        return None, False
    sums = np.zeros((count, values.shape[1]))
    np.add.at(sums, corners, values)
    uses = np.bincount(corners, minlength=count).astype(np.float64)
    mean = sums / np.maximum(uses, 1.0)[:, None]
    agree = bool(np.all(np.abs(values - mean[corners]) <= _CORNERS_AGREE))
    return mean, agree
