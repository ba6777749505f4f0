"""Skinned meshes of the stage reader: a skinning target's joint influences (jointIndices, jointWeights, their
interpolation and elementSize, the mesh's own joint order) checked and turned into ``(N, K)`` joints and weights.

:class:`SkinReading`, mixed into :class:`dqtool.io.usd.reader._StageReader`, refuses influences that do not fit
the points, joint indices out of range, weights that are not finite and (unless the read is lenient) points
without any joint weight; weights that do not sum to 1 are normalised, with a warning.
"""

from __future__ import annotations

import numpy as np

from ...errors import InputError
from .skeleton_reading import SkeletonRecord
from .values import display_name, first_unusable_row, matrix_from_gf, unusable

# The reader renormalises (and reports) a point's jointWeights when their sum misses 1 by more than this.
WEIGHT_SUM_RENORMALISED_BEYOND = 1e-5


class SkinReading:
    """The skinned meshes of the stage reader (which mixes this in).

    It uses the reader's ``stage``, ``predicate``, ``nodes``, ``warn``, ``fail`` and ``refuse_non_finite``, ``consumed``, ``leave_to_rules``,
    ``add_prim_node``, and the mesh and blend shape parts (:class:`dqtool.io.usd.mesh_reading.MeshReading`,
    :class:`dqtool.io.usd.blendshape_reading.BlendShapeReading`).
    """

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


def _geom_bind(query) -> np.ndarray:
    """The ``(4, 4)`` geomBindTransform of a skinned prim; one that is not finite is refused."""
    matrix = matrix_from_gf(query.GetGeomBindTransform())
    if first_unusable_row(matrix) is not None:
        raise InputError(f"{query.GetPrim().GetPath()}: primvars:skel:geomBindTransform is {unusable(matrix)}")
    return matrix
