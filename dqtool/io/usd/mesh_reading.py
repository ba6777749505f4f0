"""Meshes of the stage reader: points, polygons (fan-triangulated), normals, texture coordinates, colours and
``primvars:dqtool:*`` attributes of a UsdGeom Mesh as a :class:`~dqtool.model.Primitive`, and the rigid meshes no
skeleton binds.

:class:`MeshReading`, mixed into :class:`dqtool.io.usd.reader._StageReader`, refuses topology that does not fit
the points and values that are not finite; normals and primvars not per point are made so when every corner of
a point agrees, otherwise averaged (normals) or left out (the others), with a warning.
"""

from __future__ import annotations

import numpy as np

from ...model import RADIUS_ATTRIBUTE, Instance, Mesh, Primitive
from .values import display_name, fan_triangulate, per_point_values, remembered, transform_normals, transform_points

RADIUS_PRIMVAR = "dqtool:jointRadius"
DQTOOL_PRIMVAR_NAMESPACE = "dqtool:"


class MeshReading:
    """The meshes of the stage reader (which mixes this in).

    It uses the reader's ``stage``, ``predicate``, ``nodes``, ``warn``, ``fail`` and ``refuse_non_finite``, ``meshes``, ``instances``, ``consumed`` and
    ``add_prim_node``.
    """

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


_TWO_COMPONENT_ARRAYS = ("VtArray<GfVec2f>", "VtArray<GfVec2d>", "VtArray<GfVec2h>")


def _is_texcoord(name: str, type_name) -> bool:
    """A two-component array primvar with the texture-coordinate role, or named ``st*``/``uv*``."""
    if type_name.cppTypeName not in _TWO_COMPONENT_ARRAYS:
        return False
    return type_name.role == "TextureCoordinate" or name.startswith(("st", "uv"))
