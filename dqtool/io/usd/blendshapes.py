"""Blend shapes of the rig writer: morph targets as BlendShape prims, bound to their mesh.

:class:`BlendShapeAuthoring`, mixed into the writer, writes each target's sparse offsets and normal offsets and
the mesh's ``skel:blendShapes`` tokens (made unique across the meshes of one skeleton, which share its weights).
"""

from __future__ import annotations

import numpy as np

from ...model import Primitive
from .skeleton import SkeletonPlan
from .values import identifier, remember_names, unique_names, vt_array


class BlendShapeAuthoring:
    """The BlendShape prims of :class:`dqtool.io.usd.writer._RigWriter` (which mixes this in).

    Uses the writer's ``stage`` and ``from_source``.
    """

    def _blend_shapes(self, mesh, binding, primitive: Primitive, mesh_model, to_usd, unit_scale) -> list[str]:
        """BlendShape children for the morph targets; returns their ``skel:blendShapes`` tokens."""
        from pxr import UsdSkel

        if not primitive.targets:
            if self.from_source and binding.GetBlendShapesAttr().HasAuthoredValue():
                binding.GetBlendShapesAttr().Block()
                binding.GetBlendShapeTargetsRel().ClearTargets(True)
            return []
        names = [
            mesh_model.target_names[k] if k < len(mesh_model.target_names) else f"target{k}"
            for k in range(len(primitive.targets))
        ]
        prim_names = unique_names([identifier(n, f"target{k}") for k, n in enumerate(names)])
        linear = np.linalg.inv(to_usd[:3, :3])  # model normal -> USD normal (row vectors)
        targets = []
        for prim_name, target in zip(prim_names, primitive.targets):
            shape = UsdSkel.BlendShape.Define(self.stage, f"{mesh.GetPath()}/{prim_name}")
            offsets = np.asarray(target["POSITION"], np.float64) @ to_usd[:3, :3].T
            normal_offsets = None
            if "NORMAL" in target and unit_scale is not None:
                safe = np.where(unit_scale > 0, unit_scale, 1.0)
                normal_offsets = (np.asarray(target["NORMAL"], np.float64) / safe[:, None]) @ linear
            moved = np.flatnonzero(
                np.any(offsets != 0, axis=1)
                | (np.any(normal_offsets != 0, axis=1) if normal_offsets is not None else False)
            )
            moved = moved if len(moved) else np.zeros(1, dtype=np.int64)
            shape.CreatePointIndicesAttr().Set(vt_array("Int", moved))
            shape.CreateOffsetsAttr().Set(vt_array("Vec3f", offsets[moved]))
            if normal_offsets is not None:
                shape.CreateNormalOffsetsAttr().Set(vt_array("Vec3f", normal_offsets[moved]))
            targets.append(shape.GetPath())
        binding.CreateBlendShapesAttr().Set(list(prim_names))
        binding.CreateBlendShapeTargetsRel().SetTargets(targets)
        remember_names(mesh.GetPrim(), "dqtool:targetNames", names, prim_names)
        return list(prim_names)

    def _unique_shape_tokens(self, plan: SkeletonPlan) -> None:
        """Make blend shape tokens unique across the meshes of one skeleton (each mesh has its own weights)."""
        from pxr import UsdSkel

        seen: set[str] = set()
        for k, (node, path, tokens) in enumerate(plan.meshes):
            if not seen.isdisjoint(tokens):
                prefix = path.rsplit("/", 1)[-1]
                tokens = unique_names([f"{prefix}_{t}" for t in tokens], seen)
                UsdSkel.BindingAPI(self.stage.GetPrimAtPath(path)).GetBlendShapesAttr().Set(tokens)
                plan.meshes[k] = (node, path, tokens)
            seen.update(tokens)
