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
diagnostics in :mod:`dqtool.io.usd.layers`, pxr <-> numpy and mesh helpers in :mod:`dqtool.io.usd.values`; the
stage reader here (:func:`read_usd`, the walk and the model it builds) with its parts mixed in: SkelRoots and
skeletons in :mod:`~dqtool.io.usd.skeleton_reading`, skin influences in :mod:`~dqtool.io.usd.skin_reading`, blend
shapes in :mod:`~dqtool.io.usd.blendshape_reading`, meshes in :mod:`~dqtool.io.usd.mesh_reading`, the timeline in
:mod:`dqtool.io.usd.animation`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import InputError, UnparseableError
from ...mathx import quat
from ...model import Asset, Instance, Mesh, Nodes, Skin
from ..options import STRICT, Diagnostics, ReadOptions
from .animation import EXACT_TRS, AnimationReader
from .blendshape_reading import BlendShapeReading
from .layers import open_stage, tf_message, usd_diagnostics
from .mesh_reading import DQTOOL_PRIMVAR_NAMESPACE, RADIUS_PRIMVAR, MeshReading
from .probe import clean_fingerprints
from .skeleton_reading import SkeletonReading, SkeletonRecord
from .skin_reading import WEIGHT_SUM_RENORMALISED_BEYOND, SkinReading
from .values import display_name, first_unusable_row, matrix_from_gf, unusable

__all__ = [  # what other modules import from here
    "DQTOOL_PRIMVAR_NAMESPACE",
    "RADIUS_PRIMVAR",
    "WEIGHT_SUM_RENORMALISED_BEYOND",
    "SkeletonRecord",
    "matrix_from_gf",
    "read_usd",
]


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


class _StageReader(SkeletonReading, SkinReading, BlendShapeReading, MeshReading, AnimationReader):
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
