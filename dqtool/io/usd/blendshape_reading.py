"""Blend shapes of the stage reader: a mesh's BlendShapes (in its ``skel:blendShapes`` order) as morph targets of
its primitive, their sparse point and normal offsets made dense and mapped to model space.

:class:`BlendShapeReading`, mixed into :class:`dqtool.io.usd.reader._StageReader`, refuses offsets that are not
finite or do not fit their point indices; inbetweens, which the model cannot hold, are left out with a warning.
"""

from __future__ import annotations

import numpy as np

from ...model import Primitive


class BlendShapeReading:
    """The blend shapes of the stage reader (which mixes this in).

    It uses the reader's ``stage``, ``predicate``, ``nodes``, ``warn``, ``fail`` and ``refuse_non_finite``.
    """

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
