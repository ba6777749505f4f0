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

The input gate, each refusal one :class:`InputError` line naming the prim and, where known, the joint, point or
time code: the stage is opened by :func:`dqtool.io.usd.layers.open_stage` (every layer checked before usd-core
opens it); joint paths must be valid relative prim paths, none twice; joint indices in range, influence counts
and elementSizes that fit, no point without a joint weight (UsdSkel's LBS collapses it onto the origin, glTF
forbids it); points, normals, primvars, weights, blend shape offsets, bind, rest, geomBind and prim transforms
finite; the timeline's checks are in :mod:`dqtool.io.usd.animation`.  The layout of this package: opening and
diagnostics in :mod:`dqtool.io.usd.layers`, pxr <-> numpy and mesh helpers in :mod:`dqtool.io.usd.values`, the
timeline in :mod:`dqtool.io.usd.animation`, SkelRoots, skeletons and meshes here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import InputError, UnparseableError
from ...mathx import quat
from ...mathx.matrices import singular_transforms
from ...model import RADIUS_ATTRIBUTE, Asset, Instance, Mesh, Nodes, Primitive, Skin
from ..options import STRICT, Diagnostics, ReadOptions
from .animation import EXACT_TRS, AnimationReader
from .layers import open_stage, tf_message, usd_diagnostics
from .probe import clean_fingerprints
from .values import (
    descendants,
    display_name,
    fan_triangulate,
    first_unusable_row,
    local_from_skel_space,
    matrices_from_gf,
    matrix_from_gf,
    per_point_values,
    remembered,
    transform_normals,
    transform_points,
    unusable,
)

# A joint path of ASCII identifiers ("root/elbow"), valid without asking Sdf; others are checked by Sdf.
_PLAIN_JOINT_PATH = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")

# The reader renormalises (and reports) a point's jointWeights when their sum misses 1 by more than this.
WEIGHT_SUM_RENORMALISED_BEYOND = 1e-5

RADIUS_PRIMVAR = "dqtool:jointRadius"
DQTOOL_PRIMVAR_NAMESPACE = "dqtool:"


def read_usd(path: str | Path, options: ReadOptions = STRICT, diagnostics: Diagnostics | None = None) -> Asset:
    """Read a USD stage with its UsdSkel rigs.

    Args:
        path: a ``.usda``, ``.usdc``, ``.usd`` or ``.usdz`` file.
        options: the paths policy (:class:`~dqtool.io.options.ReadOptions`; default: the asset's folder only).
        diagnostics: where what was repaired or left out is said, one warning line each.

    Returns:
        the Asset (``source_format="usd"``); ``passthrough["usd"]`` holds the stage metadata (``upAxis``,
        ``metersPerUnit``, ``defaultPrim``, ``timeCodesPerSecond``, ``framesPerSecond``, ``startTimeCode``,
        ``endTimeCode``, ``source``, ``externalPathsAllowed``, ``cleanCrateFiles``: the fingerprints of the crate
        files read cleanly, so that a writer starting from the source does not probe them again),
        ``passthrough["warnings"]`` what was repaired or left out (a tuple of lines).

    Raises:
        InputError: the file cannot be opened, a layer it names may not be read (:mod:`dqtool.io.usd.layers`), or a
            rig in it is invalid (one line naming the prim).
    """
    from pxr import Tf

    path = Path(path)
    said: list[str] = []
    with usd_diagnostics(said):
        stage = open_stage(path, options.allow_external_paths)
        try:
            reader = _StageReader(stage, path, leave_to_rules=options.lenient)
            asset = reader.read()
        except Tf.ErrorException as error:  # a value usd-core cannot read (a corrupt crate file)
            raise UnparseableError(f"cannot read as USD: {tf_message(error)}", str(path)) from None
    warnings = tuple(reader.warnings + [f"usd-core: {line}" for line in dict.fromkeys(said)])
    asset.passthrough["warnings"] = warnings
    asset.passthrough["usd"]["externalPathsAllowed"] = options.allow_external_paths
    asset.passthrough["usd"]["cleanCrateFiles"] = clean_fingerprints(stage.GetUsedLayers())
    if diagnostics is not None:
        diagnostics.warnings.extend(warnings)
    return asset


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

    def extend(self, names: list[str], parents: np.ndarray, matrices: np.ndarray, extras: list[dict]) -> None:
        """Many nodes at once: ``parents`` ``(K,)`` int, ``matrices`` ``(K, 4, 4)`` float64."""
        self.names += names
        self.parents += parents.tolist()
        self.matrices += list(np.asarray(matrices, np.float64))
        self.extras += extras

    def build(self) -> Nodes:
        """TRS decomposed from each matrix; ``has_matrix`` where TRS does not reproduce it (shear)."""
        matrices = np.array(self.matrices, dtype=np.float64).reshape(-1, 4, 4)
        translation, rotation, scale = quat.decompose(matrices)
        rebuilt = quat.compose(translation, rotation, scale)
        tolerance = EXACT_TRS * (1.0 + np.abs(matrices).max(axis=(1, 2), initial=0.0))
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
class SkeletonRecord:
    """What the rest of the reader needs to know about one Skeleton."""

    path: str
    node: int
    skin: int | None
    joint_paths: list[str]
    joint_nodes: list[int]
    animation_path: str | None
    rest_world: np.ndarray  # (4, 4) skeleton world transform at rest
    meshes: list[tuple[int, list[str]]] = field(default_factory=list)  # (mesh node, its skel:blendShapes)


class _StageReader(AnimationReader):
    """One read of one stage: walks SkelRoots, then the remaining meshes, and assembles the Asset.

    ``leave_to_rules`` (a lenient read): points without any joint weight are let into the model (DQ004 reports
    them); every other problem is still refused, and in lenient mode is the file's one problem.
    """

    def __init__(self, stage, path: Path, leave_to_rules: bool = False):
        from pxr import Usd, UsdGeom

        self.stage = stage
        self.path = path
        self.leave_to_rules = leave_to_rules
        self.nodes = _NodeList()
        self.skins: list[Skin] = []
        self.meshes: list[Mesh] = []
        self.instances: list[Instance] = []
        self.warnings: list[str] = []
        self.skeletons: dict[str, SkeletonRecord] = {}
        self.consumed: set[str] = set()
        self.node_prims: dict[int, tuple[str, int]] = {}  # node -> (prim path, parent node) for xform animation
        self.tcps = self._time_codes_per_second()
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
            passthrough={"usd": self._metadata()},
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

    def _time_codes_per_second(self) -> float:
        """The stage's timeCodesPerSecond (24 when it says 0, as before); a negative or non-finite one is refused."""
        tcps = float(self.stage.GetTimeCodesPerSecond())
        if not (np.isfinite(tcps) and tcps >= 0):
            raise InputError(f"timeCodesPerSecond {tcps:g}: not a positive number", str(self.path))
        return tcps or 24.0

    def warn(self, message: str) -> None:
        self.warnings.append(message)

    def fail(self, prim_path, message: str) -> InputError:
        return InputError(f"{prim_path}: {message}", str(self.path))

    def refuse_non_finite(self, values: np.ndarray, prim_path, what: str) -> None:
        """Refuse ``values`` ``(N, ...)`` when a row holds NaN or infinity, naming the row (``what`` names the
        attribute and its rows: ``normals: normal``)."""
        bad = first_unusable_row(values)
        if bad is not None:
            name, row = what.split(": ")
            raise self.fail(prim_path, f"{name}: {row} {bad} is {unusable(values[bad])}")

    # ------------------------------------------------------------------------------------------------ transforms

    def world(self, prim) -> np.ndarray:
        """``(4, 4)`` world transform of ``prim`` at rest (its first time sample when its transform is animated).

        Raises:
            InputError: it is not finite (an xformOp holding NaN or infinity).
        """
        world = matrix_from_gf(self.xform_cache.GetLocalToWorldTransform(prim))
        if first_unusable_row(world) is not None:
            raise self.fail(prim.GetPath(), f"transform is {unusable(world)}")
        return world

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
        node = self.nodes.add(
            display_name(prim),
            parent,
            np.linalg.inv(parent_world) @ world,
            {"usd:path": str(prim.GetPath()), "usd:kind": kind},
        )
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
        order = {str(prim.GetPath()): k for k, prim in enumerate(descendants(root_prim, self.predicate))}
        targets = []
        for binding in cache.ComputeSkelBindings(root, self.predicate):
            record = self._skeleton(binding.GetSkeleton(), cache, root_prim, root_node, root_world)
            targets += [(query, record) for query in binding.GetSkinningTargets()]
        for prim in descendants(root_prim, self.predicate):
            if prim.IsA(UsdSkel.Skeleton):
                self._skeleton(UsdSkel.Skeleton(prim), cache, root_prim, root_node, root_world)
        targets.sort(key=lambda item: order.get(str(item[0].GetPrim().GetPath()), len(order)))
        for query, record in targets:
            self._read_skinning_target(query, record)

    def _skeleton(self, skeleton, cache, root_prim, root_node: int, root_world: np.ndarray) -> SkeletonRecord:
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
        record = SkeletonRecord(key, node, None, joint_paths, [], anim_path, world)
        self.skeletons[key] = record
        if not joint_paths:
            self.warn(f"{key}: skeleton has no joints: no skin")
            return record
        self._read_joints(skeleton, record)
        return record

    def _read_joints(self, skeleton, record: SkeletonRecord) -> None:
        from pxr import UsdSkel, Vt

        path = record.path
        joints = record.joint_paths
        self._check_joint_paths(joints, path)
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
            self.warn(
                f"{path}: no restTransforms: the rest pose is the bind pose (UsdSkel itself cannot apply an "
                "animation that leaves joints out to such a skeleton)"
            )
        singular = np.flatnonzero(singular_transforms(bind))
        if len(singular):
            raise self.fail(path, f"bindTransforms of joint {int(singular[0])} ({joints[singular[0]]}) is singular")
        names = remembered(skeleton.GetPrim(), "dqtool:jointNames", [j.rsplit("/", 1)[-1] for j in joints])
        first = len(self.nodes.names)  # the joints become nodes first, first + 1, ... in joint order
        joint_parents = np.where(parents < 0, record.node, first + parents)
        self.nodes.extend(names, joint_parents, rest, [{"usd:joint": joint, "usd:skeleton": path} for joint in joints])
        record.joint_nodes = list(range(first, first + len(joints)))
        record.skin = len(self.skins)
        self.skins.append(
            Skin(
                name=display_name(skeleton.GetPrim()),
                joints=np.array(record.joint_nodes, dtype=np.int64),
                inverse_bind=np.linalg.inv(record.rest_world @ bind),
                skeleton=record.node,
                extras={"usd:path": path, "usd:animationSource": record.animation_path},
            )
        )

    def _check_joint_paths(self, joints: list[str], path: str) -> None:
        """Every joint a relative prim path (``root/elbow``), none twice: UsdSkel would warn about an ill-formed one
        and read the skeleton without it, so the rig would silently lose joints."""
        from pxr import Sdf

        for j, joint in enumerate(joints):
            if _PLAIN_JOINT_PATH.fullmatch(joint):  # most joints: a regular expression is 100 times faster than Sdf
                continue
            valid, reason = Sdf.Path.IsValidPathString(joint)
            if not valid or joint.startswith("/") or ".." in joint.split("/") or not Sdf.Path(joint).IsPrimPath():
                why = re.sub(r"^Ill-formed SdfPath <.*?> ", "", reason) if reason else "not a relative prim path"
                raise self.fail(
                    path,
                    f"joint {j} {joint!r}: not a valid joint path ({why}); joints are relative prim "
                    "paths such as 'root/elbow'",
                )
        if len(set(joints)) != len(joints):
            first: dict[str, int] = {}
            for j, joint in enumerate(joints):
                if joint in first:
                    raise self.fail(path, f"joints {first[joint]} and {j} are both {joint!r}: duplicate joint paths")
                first[joint] = j

    def _joint_matrices(self, attr, count: int, path: str, name: str) -> np.ndarray | None:
        """``(J, 4, 4)`` from a matrix4d[] attribute, None when not authored; wrong length or a value that is not
        finite is an error."""
        value = attr.Get() if attr else None
        if value is None or len(value) == 0:
            return None
        if len(value) != count:
            raise self.fail(path, f"{name} has {len(value)} matrices for {count} joints")
        matrices = matrices_from_gf(value)
        bad = first_unusable_row(matrices)
        if bad is not None:
            raise self.fail(path, f"{name} of joint {bad} is {unusable(matrices[bad])}")
        return matrices

    # --------------------------------------------------------------------------------------- skinned meshes

    def _read_skinning_target(self, query, record: SkeletonRecord) -> None:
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
            raise self.fail(
                where,
                f"jointIndices interpolation {interpolations[0]!r} differs from jointWeights "
                f"interpolation {interpolations[1]!r}",
            )
        if interpolations[0] not in ("constant", "vertex"):
            raise self.fail(
                where, f"joint influence interpolation {interpolations[0]!r} is neither 'constant' nor 'vertex'"
            )
        sizes = (int(indices.GetElementSize()), int(weights.GetElementSize()))
        if sizes[0] != sizes[1]:
            raise self.fail(
                where, f"jointIndices elementSize {sizes[0]} differs from jointWeights elementSize {sizes[1]}"
            )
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
            raise self.fail(
                where,
                f"{primvar.GetAttr().GetName()} holds no numbers (type "
                f"{primvar.GetTypeName() or 'unknown'}: {value!r})",
            ) from None

    def _influences(self, influences, query, record: SkeletonRecord, where: str, count: int):
        """``(joints (N, K) int64 into the skeleton's joints, weights (N, K) float32)``, checked and normalised."""
        indices, weights, interpolation, k = influences
        expected = k if interpolation == "constant" else count * k
        if len(indices) != expected:
            raise self.fail(
                where,
                f"{len(indices)} joint influences for {count} points with elementSize {k} "
                f"({interpolation}): expected {expected}",
            )
        indices, weights = indices.reshape(-1, k), weights.reshape(-1, k)
        if interpolation == "constant":
            indices, weights = np.repeat(indices, count, axis=0), np.repeat(weights, count, axis=0)
        order = self._mesh_joint_order(query, record, where)
        bad = np.argwhere((indices < 0) | (indices >= len(order)))
        if len(bad):
            vertex, slot = bad[0]
            raise self.fail(
                where, f"joint index {int(indices[vertex, slot])} at point {int(vertex)} is outside 0..{len(order) - 1}"
            )
        bad_weight = first_unusable_row(weights)
        if bad_weight is not None:
            raise self.fail(where, f"jointWeights of point {bad_weight} is {unusable(weights[bad_weight])}")
        if not self.leave_to_rules:  # validate's DQ004 reports points without weight
            self._refuse_unweighted(weights, where)
        weights = self._normalised_weights(weights, where)
        # a slot without weight names joint 0: USD allows any index there, glTF validators flag a used one
        return np.where(weights != 0, order[indices], 0), weights

    def _mesh_joint_order(self, query, record: SkeletonRecord, where: str) -> np.ndarray:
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
        off = (np.abs(sums - 1.0) > WEIGHT_SUM_RENORMALISED_BEYOND) & (sums != 0)
        if off.any():
            self.warn(f"{where}: joint weights of {int(off.sum())} points did not sum to 1 (normalised)")
            weights = weights.copy()
            weights[off] /= sums[off, None]
        return weights.astype(np.float32)

    def _refuse_unweighted(self, weights: np.ndarray, where: str) -> None:
        """A point of a skinned mesh whose jointWeights are all 0 is refused: UsdSkel's linear skinning collapses it
        onto the origin, dqtool's dual quaternion skinning leaves it in place and glTF forbids it, so there is no
        one meaning to keep; the weights are the DCC tool's to fix (dqtool does not invent them)."""
        # all-zero rows sum to 0, so only those few are looked at; a product, as numpy sums rows of 4 slowly
        maybe = np.flatnonzero(weights @ np.ones(weights.shape[1]) == 0)
        unweighted = maybe[~(weights[maybe] != 0).any(axis=1)]
        if len(unweighted):
            raise self.fail(
                where,
                f"point {int(unweighted[0])} has no joint weight: all its jointWeights are 0 "
                f"({len(unweighted)} of {len(weights)} points have none); weight them in the DCC "
                "tool",
            )

    # ----------------------------------------------------------------------------------------- blend shapes

    def _blend_shapes(
        self, query, primitive: Primitive, to_model: np.ndarray, normal_scale: np.ndarray | None, where: str
    ) -> list[str]:
        """Fill ``primitive.targets`` from the mesh's BlendShapes; returns their names (skel:blendShapes order)."""
        from pxr import UsdSkel

        order = [str(name) for name in (query.GetBlendShapeOrder() or [])]
        relationship = query.GetBlendShapeTargetsRel()
        targets = list(relationship.GetTargets()) if relationship else []
        if not order and not targets:
            return []
        if len(order) != len(targets):
            self.warn(
                f"{where}: {len(order)} skel:blendShapes for {len(targets)} skel:blendShapeTargets: "
                "blend shapes left out"
            )
            return []
        count = primitive.vertex_count
        for _name, target in zip(order, targets):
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
        self.refuse_non_finite(offsets, where, "offsets: offset")
        if normals is not None:
            self.refuse_non_finite(normals, where, "normalOffsets: offset")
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
        self.refuse_non_finite(points, where, "points: point")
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
            extras={
                "usd:path": str(where),
                "usd:faceVertexCounts": counts,
                "usd:faceVertexIndices": corners,
                "usd:orientation": orientation,
                "usd:subdivisionScheme": str(mesh.GetSubdivisionSchemeAttr().Get() or "catmullClark"),
            },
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
            raise self.fail(
                where, f"faceVertexCounts add up to {int(counts.sum())} but there are {len(corners)} faceVertexIndices"
            )
        bad = np.flatnonzero((corners < 0) | (corners >= count))
        if len(bad):
            raise self.fail(
                where, f"faceVertexIndices[{int(bad[0])}] = {int(corners[bad[0]])} is outside 0..{count - 1}"
            )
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
        self.refuse_non_finite(values, where, "normals: normal")
        per_point, agree = per_point_values(values, interpolation, counts, corners, primitive.vertex_count)
        if per_point is None:
            self.warn(f"{where}: {len(values)} normals do not fit {interpolation} interpolation: left out")
            return None
        if not agree:
            self.warn(
                f"{where}: {interpolation} normals differ between the corners of a point: each point gets "
                "their normalised mean (the authored normals stay in the file)"
            )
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
            self.refuse_non_finite(values, where, f"primvars:{name}: value")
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
                key = name[len(DQTOOL_PRIMVAR_NAMESPACE) :]
                key = RADIUS_ATTRIBUTE if key == RADIUS_PRIMVAR[len(DQTOOL_PRIMVAR_NAMESPACE) :] else key
                primitive.attributes[key] = (per_point[:, 0] if per_point.shape[1] == 1 else per_point).astype(
                    np.float32
                )
        primitive.extras["usd:uvNames"] = uv_names

    def _add_mesh(self, prim, primitive: Primitive, node: int, skin: int | None, shapes: list[str]) -> None:
        self.meshes.append(
            Mesh(
                name=display_name(prim),
                primitives=[primitive],
                weights=np.zeros(len(primitive.targets)),
                target_names=remembered(prim, "dqtool:targetNames", shapes),
                extras={"usd:path": str(prim.GetPath())},
            )
        )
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


# ------------------------------------------------------------------------------------------------- pure helpers


_TWO_COMPONENT_ARRAYS = ("VtArray<GfVec2f>", "VtArray<GfVec2d>", "VtArray<GfVec2h>")


def _is_texcoord(name: str, type_name) -> bool:
    """A two-component array primvar with the texture-coordinate role, or named ``st*``/``uv*``."""
    if type_name.cppTypeName not in _TWO_COMPONENT_ARRAYS:
        return False
    return type_name.role == "TextureCoordinate" or name.startswith(("st", "uv"))


def _geom_bind(query) -> np.ndarray:
    """The ``(4, 4)`` geomBindTransform of a skinned prim; one that is not finite is refused."""
    matrix = matrix_from_gf(query.GetGeomBindTransform())
    if first_unusable_row(matrix) is not None:
        raise InputError(f"{query.GetPrim().GetPath()}: primvars:skel:geomBindTransform is {unusable(matrix)}")
    return matrix
