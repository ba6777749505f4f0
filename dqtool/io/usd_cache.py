"""USD point caches: posed meshes as UsdGeom meshes with time-sampled points, normals and extent.

``dqtool bake ASSET -o OUT.usd*`` poses every skinned primitive at a list of times (seconds) and hands the result
to :func:`write_point_cache`:

- From a USD input (``StageSettings.source`` set) the cache starts from a flattened copy of that stage, so
  topology, UVs, subsets, material bindings, rigid meshes, other prims and the stage metadata stay as authored.
  Each cached mesh gets time-sampled ``points``, ``normals`` and ``extent`` in its own space (the posed world
  positions through the inverse of the prim's world transform at each time).  Every UsdSkel trace goes: Skeleton,
  SkelAnimation and BlendShape prims are removed, SkelRoots become Xforms, ``SkelBindingAPI`` and every ``skel:``
  property are removed.  The source's timeCodesPerSecond is kept (other time-sampled data in it stays in time);
  time code = seconds · timeCodesPerSecond, framesPerSecond = ``fps``.
- From any other input (glTF) the cache is a new stage: an Xform ``/Root`` (the default prim) holding one Mesh per
  cached primitive with world-space points, the model's topology (the USD input's polygons if it had them, else
  triangles) and texture coordinates.  timeCodesPerSecond = framesPerSecond = ``fps``; glTF time 0 is time code 0.

Normals may be given per point (written with ``vertex`` interpolation, replacing any authored normals) or per face
corner (``faceVarying``, in faceVertexIndices order).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..model import Asset, Primitive
from .usd_read import matrix_from_gf
from .usd_write import (
    ROOT_NAME,
    StageSettings,
    author_extent,
    author_texcoords,
    author_topology,
    existing_root,
    export,
    identifier,
    open_base,
    snap_time_codes,
    unique_names,
    vt_array,
)

REMOVED_TYPES = ("Skeleton", "SkelAnimation", "BlendShape")


@dataclass
class CacheMesh:
    """One posed primitive to cache.

    Attributes:
        name: prim name in a new stage (made a valid, unique identifier).
        primitive: the model primitive it was posed from: topology, texture coordinates, ``extras["usd:path"]``.
        positions: ``(F, N, 3)`` float world-space positions, one row per time.
        normals: ``(F, N, 3)`` per-point or ``(F, M, 3)`` per-corner world-space normals, or None.
        prim_path: the USD input's prim to overwrite (default ``primitive.extras["usd:path"]``); ignored for a
            new stage.
    """

    name: str
    primitive: Primitive
    positions: np.ndarray
    normals: np.ndarray | None = None
    prim_path: str | None = None

    def source_path(self) -> str | None:
        return self.prim_path or self.primitive.extras.get("usd:path")


def cache_meshes(asset: Asset, posed) -> list[CacheMesh]:
    """CacheMeshes from ``dqtool.skinning.pipeline.pose_asset`` results (a list of ``PosedPrimitive``)."""
    out = []
    for item in posed:
        mesh = asset.meshes[item.instance.mesh]
        name = mesh.name or f"mesh{item.instance.mesh}"
        out.append(CacheMesh(
            name=name if item.primitive_index == 0 else f"{name}_{item.primitive_index}",
            primitive=mesh.primitives[item.primitive_index],
            positions=item.deformed.positions,
            normals=item.deformed.normals,
        ))
    return out


def write_point_cache(
    path: str | Path, stage_info: StageSettings, meshes: list[CacheMesh], times_seconds: np.ndarray, fps: float
) -> list[str]:
    """Write a point cache.

    Args:
        path: destination ``.usda``/``.usdc``/``.usd``.
        stage_info: metadata and source (``StageSettings.for_asset(asset)``).
        meshes: the posed primitives, all with the same frame count F.
        times_seconds: ``(F,)`` float increasing times in seconds.
        fps: the rate the times were sampled at (framesPerSecond; a new stage's timeCodesPerSecond too).

    Returns:
        the warnings (strings) about what could not be kept.

    Raises:
        UsageError: no meshes, a frame count or vertex count that does not fit, or a non-positive fps.
    """
    times = np.asarray(times_seconds, dtype=np.float64).reshape(-1)
    _check(meshes, times, fps)
    stage, layer, from_source = open_base(stage_info.source)
    tcps = stage_info.time_codes_per_second if from_source else float(fps)
    codes = snap_time_codes(times * tcps)
    if len(codes) != len(times):
        raise UsageError("two cache times fall on the same time code")
    warnings: list[str] = []
    if from_source:
        _strip_skel(stage, warnings)
        for mesh in meshes:
            _cache_into_source(stage, mesh, codes, warnings)
    else:
        _cache_new(stage, meshes, codes)
    root = existing_root(stage) if from_source else f"/{ROOT_NAME}"
    settings = StageSettings(stage_info.up_axis, stage_info.meters_per_unit, tcps, float(fps),
                             root.strip("/") if root else ROOT_NAME)
    settings.apply(stage, codes[0], codes[-1])
    export(layer, Path(path))
    return warnings


def _check(meshes: list[CacheMesh], times: np.ndarray, fps: float) -> None:
    if not meshes:
        raise UsageError("nothing to cache: no posed mesh")
    if not np.isfinite(fps) or fps <= 0:
        raise UsageError(f"fps must be a positive number, got {fps!r}")
    if len(times) == 0 or np.any(np.diff(times) <= 0):
        raise UsageError("cache times must be one or more increasing times")
    for mesh in meshes:
        shape = np.shape(mesh.positions)
        if len(shape) != 3 or shape[0] != len(times) or shape[1] != mesh.primitive.vertex_count or shape[2] != 3:
            raise UsageError(f"cache mesh {mesh.name!r}: positions of shape {shape}, expected "
                             f"({len(times)}, {mesh.primitive.vertex_count}, 3)")
        corners = mesh.primitive.extras.get("usd:faceVertexIndices")
        corner_count = len(corners) if corners is not None else 3 * len(mesh.primitive.triangles())
        sizes = {mesh.primitive.vertex_count, corner_count}
        if mesh.normals is not None and (np.ndim(mesh.normals) != 3 or np.shape(mesh.normals)[0] != len(times)
                                         or np.shape(mesh.normals)[1] not in sizes):
            raise UsageError(f"cache mesh {mesh.name!r}: normals of shape {np.shape(mesh.normals)} fit neither its "
                             "points nor its face corners")


# ---------------------------------------------------------------------------------------------------- new stage


def _cache_new(stage, meshes: list[CacheMesh], codes: np.ndarray) -> None:
    from pxr import UsdGeom

    UsdGeom.Xform.Define(stage, f"/{ROOT_NAME}")
    names = unique_names([identifier(m.name, "mesh") for m in meshes])
    for name, cached in zip(names, meshes):
        mesh = UsdGeom.Mesh.Define(stage, f"/{ROOT_NAME}/{name}")
        author_topology(mesh, cached.primitive, flip_winding=False)
        author_texcoords(mesh, cached.primitive)
        _samples(mesh, cached, codes, worlds=None)


# ------------------------------------------------------------------------------------------------- USD source


def _cache_into_source(stage, cached: CacheMesh, codes: np.ndarray, warnings: list[str]) -> None:
    from pxr import UsdGeom

    path = cached.source_path()
    prim = stage.GetPrimAtPath(path) if path else None
    if not prim or not prim.IsA(UsdGeom.Mesh):
        raise UsageError(f"cache mesh {cached.name!r}: the source has no mesh at {path!r}")
    if prim.IsInstanceProxy():
        warnings.append(f"{path}: inside an instance, which cannot be edited: not cached")
        return
    mesh = UsdGeom.Mesh(prim)
    authored = mesh.GetPointsAttr().Get()
    if authored is not None and len(authored) != cached.primitive.vertex_count:
        raise UsageError(f"cache mesh {cached.name!r}: {cached.primitive.vertex_count} vertices, the source mesh "
                         f"{path} has {len(authored)} points")
    worlds = [matrix_from_gf(UsdGeom.XformCache(float(c)).GetLocalToWorldTransform(prim)) for c in codes]
    _samples(mesh, cached, codes, worlds=np.array(worlds))


def _strip_skel(stage, warnings: list[str]) -> None:
    """Remove every UsdSkel trace from an editable stage (see the module docstring)."""
    from pxr import Usd, UsdGeom, UsdSkel

    doomed = []
    for prim in Usd.PrimRange.Stage(stage, Usd.PrimAllPrimsPredicate):
        type_name = str(prim.GetTypeName())
        if type_name in REMOVED_TYPES:
            doomed.append(prim.GetPath())
            continue
        if type_name == "SkelRoot":
            prim.SetTypeName("Xform")
            prim.RemoveProperty("extentsHint")
        if prim.HasAPI(UsdSkel.BindingAPI):
            prim.RemoveAPI(UsdSkel.BindingAPI)
        skel_properties = [p for p in prim.GetPropertyNames() if p.startswith(("skel:", "primvars:skel:"))]
        for name in skel_properties:
            prim.RemoveProperty(name)
        if skel_properties and prim.IsA(UsdGeom.Gprim) and not prim.IsA(UsdGeom.Mesh):
            warnings.append(f"{prim.GetPath()}: a skinned {type_name} is not cached: it no longer deforms")
    for path in doomed:
        stage.RemovePrim(path)


# ------------------------------------------------------------------------------------------------------ samples


def _samples(mesh, cached: CacheMesh, codes: np.ndarray, worlds: np.ndarray | None) -> None:
    """Time-sampled points, normals and extent; ``worlds`` ``(F, 4, 4)`` maps the prim's space to world."""
    from pxr import UsdGeom

    positions = np.asarray(cached.positions, np.float64)
    normals = None if cached.normals is None else np.asarray(cached.normals, np.float64)
    points_attr = mesh.CreatePointsAttr()
    for attr in (points_attr, mesh.CreateExtentAttr()):
        attr.Clear()
    api = UsdGeom.PrimvarsAPI(mesh)
    if api.HasPrimvar("normals"):
        api.RemovePrimvar("normals")
    if normals is None:
        mesh.GetPrim().RemoveProperty("normals")  # rest normals would be wrong on the posed surface
    else:
        normals_attr = mesh.CreateNormalsAttr()
        normals_attr.Clear()
        per_point = normals.shape[1] == cached.primitive.vertex_count
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex if per_point else UsdGeom.Tokens.faceVarying)
    for f, code in enumerate(codes):
        world = np.eye(4) if worlds is None else worlds[f]
        inverse = np.linalg.inv(world)
        points = positions[f] @ inverse[:3, :3].T + inverse[:3, 3]
        points_attr.Set(vt_array("Vec3f", points), float(code))
        author_extent(mesh, points, float(code))
        if normals is not None:
            local = normals[f] @ world[:3, :3]
            length = np.linalg.norm(local, axis=1, keepdims=True)
            normals_attr.Set(vt_array("Vec3f", local / np.where(length > 0, length, 1.0)), float(code))
