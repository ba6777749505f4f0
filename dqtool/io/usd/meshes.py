"""Mesh prims of the USD writers: topology, points, normals, texture coordinates, colours, dqtool primvars, skin
influences.

The module functions (:func:`author_topology`, :func:`author_texcoords`, :func:`author_extent`) are shared with the
point cache writer (:mod:`dqtool.io.usd.pointcache`).  :class:`MeshAuthoring`, mixed into the rig writer, defines a
Mesh per skinned or rigid primitive and binds it to its Skeleton.
"""

from __future__ import annotations

import numpy as np

from ...model import RADIUS_ATTRIBUTE, Primitive
from .reader import DQTOOL_PRIMVAR_NAMESPACE, RADIUS_PRIMVAR
from .skeleton import SkeletonPlan
from .values import gf_matrix, identifier, remember_name, transform_points, vt_array


def author_topology(mesh, primitive: Primitive, flip_winding: bool) -> None:
    """faceVertexCounts/Indices and orientation: the USD input's polygons, else the model's triangles.

    ``flip_winding``: the mapping from model to USD space mirrors (so a triangle list is marked leftHanded).
    """
    extras = primitive.extras
    counts, corners = extras.get("usd:faceVertexCounts"), extras.get("usd:faceVertexIndices")
    if counts is not None and corners is not None and (len(corners) == 0 or max(corners) < primitive.vertex_count):
        orientation = str(extras.get("usd:orientation", "rightHanded"))
    else:
        corners = primitive.triangles().reshape(-1)
        counts = np.full(len(corners) // 3, 3)
        orientation = "leftHanded" if flip_winding else "rightHanded"
    mesh.CreateFaceVertexCountsAttr().Set(vt_array("Int", counts))
    mesh.CreateFaceVertexIndicesAttr().Set(vt_array("Int", corners))
    mesh.CreateOrientationAttr().Set(orientation)
    mesh.CreateSubdivisionSchemeAttr().Set(str(extras.get("usd:subdivisionScheme", "none")))


def author_texcoords(mesh, primitive: Primitive) -> None:
    """``primvars:st``, ``st1``.. (or the input's names) as vertex texCoord2f, v flipped to USD's origin."""
    from pxr import Sdf, UsdGeom

    names = list(primitive.extras.get("usd:uvNames") or [])
    names += [f"st{k}" if k else "st" for k in range(len(names), len(primitive.texcoords))]
    api = UsdGeom.PrimvarsAPI(mesh)
    for name, uv in zip(names, primitive.texcoords):
        st = np.asarray(uv, np.float64).copy()
        st[:, 1] = 1.0 - st[:, 1]
        api.CreatePrimvar(name, Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex).Set(vt_array("Vec2f", st))


def author_extent(mesh, points: np.ndarray, time=None) -> None:
    from pxr import Usd

    extent = np.stack([points.min(axis=0), points.max(axis=0)]) if len(points) else np.zeros((2, 3))
    mesh.CreateExtentAttr().Set(vt_array("Vec3f", extent), Usd.TimeCode.Default() if time is None else time)


class MeshAuthoring:
    """The Mesh prims of :class:`dqtool.io.usd.writer._RigWriter` (which mixes this in).

    Uses the writer's ``asset``, ``stage``, ``root``, ``from_source``, ``looked`` and ``warnings``, its
    ``_source_prim`` and ``_new_child``, ``_frame_world`` and ``_author_transform`` of
    :class:`dqtool.io.usd.skeleton.SkeletonAuthoring`, and the blend shapes of
    :class:`dqtool.io.usd.blendshapes.BlendShapeAuthoring`.
    """

    def _mesh_prim_path(self, instance, primitive_index: int) -> str:
        prim = self._source_prim(instance)
        if prim and primitive_index == 0:
            return str(prim.GetPath())
        mesh = self.asset.meshes[instance.mesh]
        name = mesh.name or f"mesh{instance.mesh}"
        return self._new_child(self.root, name if primitive_index == 0 else f"{name}_{primitive_index}")

    def _skinned_mesh(self, instance, plan: SkeletonPlan) -> None:
        from pxr import UsdGeom, UsdSkel

        mesh_model = self.asset.meshes[instance.mesh]
        for p, primitive in enumerate(mesh_model.primitives):
            if primitive.joints is None or primitive.weights is None:
                self.warnings.append(f"mesh {mesh_model.name!r} primitive {p} has no joint weights: left out")
                continue
            path = self._mesh_prim_path(instance, p)
            mesh = UsdGeom.Mesh.Define(self.stage, path)
            remember_name(mesh.GetPrim(), mesh_model.name)
            geom_bind = np.asarray(primitive.extras.get("usd:geomBindTransform", np.eye(4)), np.float64)
            to_usd = np.linalg.inv(self._frame_world(plan) @ geom_bind)
            unit_scale = self._geometry(mesh, primitive, to_usd)
            binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
            binding.CreateSkeletonRel().SetTargets([plan.prim_path])
            self._influences(binding, primitive, plan)
            binding.CreateGeomBindTransformAttr().Set(gf_matrix(geom_bind))
            if "usd:skinningMethod" in primitive.extras:
                binding.CreateSkinningMethodAttr().Set(str(primitive.extras["usd:skinningMethod"]))
            tokens = self._blend_shapes(mesh, binding, primitive, mesh_model, to_usd, unit_scale)
            if tokens:
                plan.meshes.append((instance.node, path, tokens))
        self._unique_shape_tokens(plan)

    def _geometry(self, mesh, primitive: Primitive, to_usd: np.ndarray) -> np.ndarray | None:
        """Points, topology, normals, UVs, colours and dqtool primvars; returns the normal scale (N,) or None."""
        from pxr import UsdGeom

        self.looked.append((mesh.GetPrim(), primitive.material))
        points = transform_points(to_usd, primitive.positions)
        mesh.CreatePointsAttr().Set(vt_array("Vec3f", points))
        author_extent(mesh, points)
        author_topology(mesh, primitive, np.linalg.det(to_usd[:3, :3]) < 0)
        unit_scale = None
        keeps_normals = self.from_source and primitive.extras.get("usd:normalsInterpolation") in (
            "faceVarying",
            "uniform",
        )
        if primitive.normals is not None and not keeps_normals:
            mapped = np.asarray(primitive.normals, np.float64) @ np.linalg.inv(to_usd[:3, :3])
            unit_scale = np.linalg.norm(mapped, axis=1)
            normals = mapped / np.where(unit_scale > 0, unit_scale, 1.0)[:, None]
            api = UsdGeom.PrimvarsAPI(mesh)
            if api.HasPrimvar("normals"):
                api.RemovePrimvar("normals")
            mesh.CreateNormalsAttr().Set(vt_array("Vec3f", normals))
            mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        if not self.from_source:
            author_texcoords(mesh, primitive)
            if primitive.colors:
                mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex).Set(
                    vt_array("Vec3f", np.asarray(primitive.colors[0])[:, :3])
                )
        for name, values in primitive.attributes.items():
            self._dqtool_primvar(mesh, name, np.asarray(values))
        return unit_scale

    def _dqtool_primvar(self, mesh, name: str, values: np.ndarray) -> None:
        from pxr import Sdf, UsdGeom

        types = {
            1: Sdf.ValueTypeNames.FloatArray,
            2: Sdf.ValueTypeNames.Float2Array,
            3: Sdf.ValueTypeNames.Float3Array,
            4: Sdf.ValueTypeNames.Float4Array,
        }
        width = 1 if values.ndim == 1 else values.shape[1]
        if width not in types:
            self.warnings.append(f"{mesh.GetPath()}: attribute {name} has {width} components: not written")
            return
        primvar_name = RADIUS_PRIMVAR if name == RADIUS_ATTRIBUTE else DQTOOL_PRIMVAR_NAMESPACE + identifier(name)
        kind = {1: "Float", 2: "Vec2f", 3: "Vec3f", 4: "Vec4f"}[width]
        UsdGeom.PrimvarsAPI(mesh).CreatePrimvar(primvar_name, types[width], UsdGeom.Tokens.vertex).Set(
            vt_array(kind, values)
        )

    def _influences(self, binding, primitive: Primitive, plan: SkeletonPlan) -> None:
        joints = np.asarray(primitive.joints, dtype=np.int64)
        weights = np.asarray(primitive.weights, dtype=np.float64)
        count = joints.shape[1]
        if plan.needs_joint_order or self.from_source:
            binding.CreateJointsAttr().Set([plan.paths[k] for k in plan.skin_to_usd])
        binding.CreateJointIndicesPrimvar(False, count).Set(vt_array("Int", joints.reshape(-1)))
        binding.CreateJointWeightsPrimvar(False, count).Set(vt_array("Float", weights.reshape(-1)))

    def _rigid_mesh(self, instance, morph_plan: SkeletonPlan | None) -> None:
        from pxr import UsdGeom, UsdSkel

        mesh_model = self.asset.meshes[instance.mesh]
        for p, primitive in enumerate(mesh_model.primitives):
            mesh = UsdGeom.Mesh.Define(self.stage, self._mesh_prim_path(instance, p))
            remember_name(mesh.GetPrim(), mesh_model.name)
            unit_scale = self._geometry(mesh, primitive, np.eye(4))
            self._author_transform(mesh.GetPrim(), instance.node)
            if primitive.targets and morph_plan is not None:
                binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
                binding.CreateSkeletonRel().SetTargets([morph_plan.prim_path])
                tokens = self._blend_shapes(mesh, binding, primitive, mesh_model, np.eye(4), unit_scale)
                morph_plan.meshes.append((instance.node, str(mesh.GetPath()), tokens))
                self._unique_shape_tokens(morph_plan)
