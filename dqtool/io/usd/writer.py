"""Write the rig model as a UsdSkel stage: SkelRoot, Skeletons, SkelAnimations, skinned meshes, blend shapes.

Two starting points:

- An asset read from USD whose source file still exists is written over a flattened copy of that stage, so that
  everything the model does not hold (materials, subsets, other prims, custom data, authored face-varying normals
  and UVs, blend shape inbetweens) stays.  The Skeleton, SkelAnimation and skinned Mesh prims the asset came from
  are rewritten in place; prim transforms and rigid meshes are left as authored (a Skeleton whose transform no
  longer matches the model's frame node gets one static matrix, with a warning).  Asset paths are kept as written,
  so textures inside a ``.usdz`` or relative to the source do not follow to another folder.
- Anything else (glTF input) gets a new stage: one ``SkelRoot`` ``/Root`` (the default prim), one ``Skeleton``
  per skin, one ``Mesh`` per skinned or rigid instance and primitive.

The mapping back from the model (the reader's, inverted; see :mod:`dqtool.io.usd.reader`):

- The skeleton's frame is the nearest node above all of a skin's joints that is not itself a joint (or the stage
  when there is none).  Its world transform is the Skeleton prim's transform; in a new stage, when the bound
  animation moves it, it is sampled at every key and every integer time code (USD interpolates prim transforms
  element-wise, so a frame that is the product of animated joints is right at every frame).  Nodes between the
  frame and the joints that are not joints of the skin become joints too, so joint paths follow the hierarchy.
- USD joint order is the skin's order when that lists parents before children (UsdSkel requires it), otherwise
  the skin's order sorted stably by depth.  When the two differ the mesh carries ``skel:joints`` in the skin's
  order, so ``jointIndices`` are the model's joint indices unchanged.
- ``bindTransforms = inverse(F) · inverse(inverse_bind)`` and ``points = inverse(F · geomBind) · positions``, with
  ``F`` the frame's rest world transform and ``geomBind`` the USD input's own (identity otherwise).
- Every animation is a ``SkelAnimation`` under the Skeleton; the first (or ``animation=``) is bound, the others
  are unbound children the reader turns back into animations.  Time code = seconds · timeCodesPerSecond; each of
  translations, rotations, scales and blendShapeWeights is sampled at the keys of its own channels (exact for
  LINEAR channels: USD slerps quaternions and lerps the rest); STEP and CUBICSPLINE channels are also sampled at
  every integer time code in their range (reported).  Scales are ``half3`` as the schema requires: a uniform
  scale no animation changes (a rest scale like 0.3) is made exact by scaling that joint's frame (see
  ``SkeletonAuthoring._factors`` in :mod:`dqtool.io.usd.skeleton`); any other rounding error above 1e-4 is
  reported.
- Morph targets become BlendShape prims (sparse offsets and normal offsets), weights become the SkelAnimation's
  ``blendShapes``/``blendShapeWeights``; an unskinned mesh with targets is bound to a joint-less Skeleton
  ``Morphs`` that only carries those weights.
- ``_DQ_RADIUS`` is written as ``primvars:dqtool:jointRadius``, any other model attribute ``NAME`` as
  ``primvars:dqtool:NAME``; texture coordinates as ``primvars:st``, ``st1``.. (v flipped back to USD's origin).
- Names that are not valid prim names are made valid; the originals are kept (``customData["dqtool:name"]`` and
  displayName; joint and blend shape names in ``customData["dqtool:jointNames"|"dqtool:targetNames"]``) and the
  reader restores them.

Write-time warnings go to the ``diagnostics`` collector the writer is given (:class:`dqtool.io.options.Diagnostics`).

This module holds :func:`write_usd`, the stage's root and the places new prims go, and what a USD input's other
bindings keep; the prims are authored by the parts :class:`_RigWriter` mixes in: :mod:`dqtool.io.usd.skeleton`
(Skeletons, prim transforms), :mod:`dqtool.io.usd.skelanimation` (time sampling, SkelAnimations),
:mod:`dqtool.io.usd.meshes` (Mesh prims, primvars, influences) and :mod:`dqtool.io.usd.blendshapes`.  The stage
metadata and the start (a flattened source or a new layer) are :mod:`dqtool.io.usd.stage`'s; numpy to pxr
conversions and prim names are :mod:`dqtool.io.usd.values`'.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ... import animation as anim
from ...errors import UsageError
from ...model import Asset
from ..options import Diagnostics
from .blendshapes import BlendShapeAuthoring
from .layers import usd_core_errors
from .materials import MaterialWriter
from .meshes import MeshAuthoring
from .package import PACKAGE_SUFFIX
from .skelanimation import AnimationAuthoring
from .skeleton import SkeletonAuthoring, SkeletonPlan, plan_skeleton
from .stage import StageSettings, existing_root, export, open_base
from .values import identifier, unique_names

MORPH_SKELETON_NAME = "Morphs"
# Options other writers take that mean nothing for USD (files.save passes them through).
_FOREIGN_OPTIONS = frozenset({"sparse", "quantize_targets", "destination"})  # what other writers are offered

__all__ = ["StageSettings", "write_usd"]


def write_usd(
    asset: Asset,
    path: str | Path,
    *,
    animation: int | str | None = None,
    time_codes_per_second: float | None = None,
    up_axis: str | None = None,
    meters_per_unit: float | None = None,
    diagnostics: Diagnostics | None = None,
    **options: Any,
) -> None:
    """Write ``asset`` as a UsdSkel stage (``.usda`` text, ``.usdc``/``.usd`` crate, ``.usdz`` package).

    A ``.usdz`` of a glTF input holds its materials and their textures (:mod:`dqtool.io.usd.materials`).

    Args:
        asset: what to write (from any reader).
        path: destination file.
        animation: the animation bound to the skeletons (name or index; default the first).  The others are written
            as unbound SkelAnimation prims beside it.
        time_codes_per_second: default: the USD input's, else 30.  (For a USD input, time samples dqtool does not
            rewrite keep their time codes.)
        up_axis: ``"Y"`` or ``"Z"``; default: the USD input's, else ``"Y"`` (glTF's).
        meters_per_unit: default: the USD input's, else 1 (glTF's metres).
        diagnostics: where what could not be written is said, one warning line each.
        options: glTF-only options are accepted and ignored.

    Raises:
        UsageError: an unknown option, animation or up axis.
    """
    unknown = sorted(set(options) - _FOREIGN_OPTIONS)
    if unknown:
        raise UsageError(f"the USD writer does not take {', '.join(unknown)}")
    settings = StageSettings.for_asset(asset, time_codes_per_second, up_axis, meters_per_unit)
    bound = _bound_animation(asset, animation)
    said: list[str] = []
    writer = _RigWriter(asset, settings, bound)
    with usd_core_errors(said):
        writer.write(Path(path))
    if diagnostics is not None:
        diagnostics.warnings.extend(writer.warnings + [f"usd-core: {line}" for line in dict.fromkeys(said)])


def _bound_animation(asset: Asset, key) -> int | None:
    try:
        return asset.find_animation(key)
    except KeyError as error:
        raise UsageError(str(error.args[0])) from None


# ------------------------------------------------------------------------------------------------ the writer


class _RigWriter(SkeletonAuthoring, AnimationAuthoring, MeshAuthoring, BlendShapeAuthoring):
    """One write of one asset: the stage, its root and places; the prims are authored by the mixins."""

    def __init__(self, asset: Asset, settings: StageSettings, bound: int | None):
        self.asset = asset
        self.settings = settings
        self.bound = bound
        self.warnings: list[str] = []
        self.samples: dict[int, tuple[np.ndarray, tuple]] = {}
        self.reserved: set[str] = set()
        self.looked: list[tuple[Any, int | None]] = []  # (mesh prim, glTF material) of each mesh written
        self.rest_world = anim.rest_global_matrices(asset) if len(asset.nodes) else np.zeros((0, 4, 4))

    def write(self, path: Path) -> None:
        stage, layer, self.from_source = open_base(self.settings)
        self.stage = stage
        self.root = self._root_path()
        old_bindings = self._existing_bindings() if self.from_source else {}
        plans = [self._place(plan_skeleton(self.asset, s)) for s in range(len(self.asset.skins))]
        morph_plan = self._morph_plan()
        for instance in self.asset.instances:
            if instance.skin is not None:
                self._skinned_mesh(instance, plans[instance.skin])
            elif not self.from_source or not self._source_prim(instance):
                self._rigid_mesh(instance, morph_plan)
        for plan in plans + ([morph_plan] if morph_plan and morph_plan.meshes else []):
            self._skeleton(plan)
            self._animations(plan)
        self._keep_other_bindings(old_bindings)
        codes = self._bound_codes()
        keeps_range = self.from_source and "startTimeCode" not in self.asset.passthrough.get("usd", {})
        settings = StageSettings(**{**vars(self.settings), "default_prim": self.root.strip("/").split("/")[0]})
        settings.apply(stage, *((codes[0], codes[-1]) if len(codes) and not keeps_range else (None, None)))
        export(layer, path, self._materials(path), self.settings.source, self.settings.source_external_paths)

    def _materials(self, path: Path) -> dict[str, bytes]:
        """Bind the glTF materials of the meshes written, for a package; returns the texture files it holds."""
        if path.suffix.lower() != PACKAGE_SUFFIX or self.settings.looks is None:
            return {}
        writer = MaterialWriter(self.stage, self.root, self.settings.looks, self.warnings)
        for prim, material in self.looked:
            writer.bind(prim, material)
        return writer.files

    # ------------------------------------------------------------------------------------------------ places

    def _root_path(self) -> str:
        """The prim new Skeletons and meshes go under, and the default prim: for a USD input its default prim (else
        its first SkelRoot, else its first root prim); otherwise a new SkelRoot."""
        from pxr import UsdSkel

        existing = existing_root(self.stage) if self.from_source else None
        if existing:
            return existing
        path = f"/{self.settings.default_prim}"
        if not self.stage.GetPrimAtPath(path):
            UsdSkel.Root.Define(self.stage, path)
        return path

    def _new_child(self, parent: str, name: str) -> str:
        """A path for a new child of ``parent`` named after ``name``, distinct from its children and reservations."""
        taken = {c.GetName() for c in self.stage.GetPrimAtPath(parent).GetAllChildren()}
        taken |= {p.rsplit("/", 1)[1] for p in self.reserved if p.rsplit("/", 1)[0] == parent}
        path = f"{parent}/{unique_names([identifier(name)], taken)[0]}"
        self.reserved.add(path)
        return path

    def _source_prim(self, thing) -> Any:
        """The prim of the USD input an Instance, Skin or Animation came from, if it is in the base stage."""
        if not self.from_source:
            return None
        if hasattr(thing, "mesh"):
            path = self.asset.meshes[thing.mesh].extras.get("usd:path")
        else:
            path = thing.extras.get("usd:path")
        prim = self.stage.GetPrimAtPath(path) if path else None
        return prim if prim and prim.IsValid() else None

    def _place(self, plan: SkeletonPlan) -> SkeletonPlan:
        skin = self.asset.skins[plan.skin]
        prim = self._source_prim(skin)
        plan.prim_path = str(prim.GetPath()) if prim else self._new_child(self.root, skin.name or "Skeleton")
        return plan

    def _morph_plan(self) -> SkeletonPlan | None:
        """The joint-less skeleton for unskinned meshes with morph targets (new stages only)."""
        if self.from_source:
            return None
        plan = SkeletonPlan(None, -1, [], [], np.zeros(0, dtype=np.int64))
        plan.prim_path = self._new_child(self.root, MORPH_SKELETON_NAME)
        return plan

    # ------------------------------------------------------------------------------------------- USD input

    def _existing_bindings(self) -> dict[str, tuple[list[str], list[str]]]:
        """Per Skeleton path in the base: (its joints before rewriting, the prims bound to it)."""
        from pxr import Usd, UsdSkel

        out: dict[str, tuple[list[str], list[str]]] = {}
        predicate = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)
        for prim in Usd.PrimRange.Stage(self.stage, predicate):
            if not prim.IsA(UsdSkel.Root):
                continue
            cache = UsdSkel.Cache()
            cache.Populate(UsdSkel.Root(prim), predicate)
            for binding in cache.ComputeSkelBindings(UsdSkel.Root(prim), predicate):
                skeleton = binding.GetSkeleton()
                joints = [str(j) for j in (skeleton.GetJointsAttr().Get() or [])]
                targets = [
                    str(q.GetPrim().GetPath())
                    for q in binding.GetSkinningTargets()
                    if q.GetJointOrder() is None and not q.GetPrim().IsInstanceProxy()
                ]
                out[str(skeleton.GetPrim().GetPath())] = (joints, targets)
        return out

    def _keep_other_bindings(self, old: dict[str, tuple[list[str], list[str]]]) -> None:
        """Prims bound to a rewritten Skeleton that dqtool did not rewrite keep their joints by name."""
        from pxr import UsdSkel

        for skeleton_path, (joints, targets) in old.items():
            new = UsdSkel.Skeleton(self.stage.GetPrimAtPath(skeleton_path)).GetJointsAttr().Get()
            if new is None or [str(j) for j in new] == joints:
                continue
            for target in targets:
                binding = UsdSkel.BindingAPI(self.stage.GetPrimAtPath(target))
                if binding.GetJointsAttr().HasAuthoredValue():
                    continue
                missing = set(joints) - {str(j) for j in new}
                if missing:
                    self.warnings.append(
                        f"{target}: its joints {sorted(missing)[:3]} are gone from "
                        f"{skeleton_path}: its binding is left as it was"
                    )
                    continue
                UsdSkel.BindingAPI.Apply(binding.GetPrim()).CreateJointsAttr().Set(joints)
