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

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import UsageError
from ...model import Asset, Primitive
from .layers import usd_core_errors
from .materials import MaterialWriter
from .meshes import author_texcoords, author_topology
from .package import PACKAGE_SUFFIX
from .reader import matrix_from_gf
from .stage import ROOT_NAME, StageSettings, existing_root, export, open_base
from .values import identifier, snap_time_codes, unique_names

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
        out.append(
            CacheMesh(
                name=name if item.primitive_index == 0 else f"{name}_{item.primitive_index}",
                primitive=mesh.primitives[item.primitive_index],
                positions=item.deformed.positions,
                normals=item.deformed.normals,
            )
        )
    return out


def write_point_cache(
    path: str | Path, stage_info: StageSettings, meshes: list[CacheMesh], times_seconds: np.ndarray, fps: float
) -> list[str]:
    """Write a point cache.

    Args:
        path: destination ``.usda``/``.usdc``/``.usd``/``.usdz``.
        stage_info: metadata and source (``StageSettings.for_asset(asset)``).
        meshes: the posed primitives, all with the same frame count F.
        times_seconds: ``(F,)`` float increasing times in seconds.
        fps: the rate the times were sampled at (framesPerSecond; a new stage's timeCodesPerSecond too).

    Returns:
        the warnings (strings) about what could not be kept.

    Raises:
        UsageError: no meshes, a frame count or vertex count that does not fit, or a non-positive fps.
    """
    writer = PointCacheWriter(stage_info, meshes, times_seconds, fps)
    writer.write(slice(0, len(writer.codes)), [m.positions for m in meshes], [m.normals for m in meshes])
    return writer.finish(path)


class PointCacheWriter:
    """A point cache written a batch of frames at a time, so that posed frames need not all be held at once.

    ``PointCacheWriter(stage_info, meshes, times, fps)`` sets the stage up (the meshes' ``positions`` and
    ``normals`` may be None; a mesh given normals of None here gets none); ``write(frames, positions, normals)``
    authors the samples of the frames ``frames`` (a slice of the times) for every mesh; ``finish(path)`` writes the
    file and returns the warnings.  The samples themselves go into the stage as float32, as USD keeps them.

    Given ``stream_to`` (the path ``finish`` will be given) of a crate file (``.usdc``, or ``.usd`` in crate), the
    layer lives in that file from the start and each ``write`` saves it: crate appends the new samples to the file
    and then reads them from there, so memory holds one batch, not the clip.  Text files are written at the end.
    """

    def __init__(
        self,
        stage_info: StageSettings,
        meshes: list[CacheMesh],
        times_seconds: np.ndarray,
        fps: float,
        normals: list[bool] | None = None,
        stream_to: str | Path | None = None,
    ):
        times = np.asarray(times_seconds, dtype=np.float64).reshape(-1)
        _check([m for m in meshes if m.positions is not None], times, fps, allow_empty=True)
        if not meshes:
            raise UsageError("nothing to cache: no posed mesh")
        self.diagnostics: list[str] = []  # what usd-core printed, reported with the warnings
        from pxr import Usd

        with usd_core_errors(self.diagnostics):
            self._set_up(stage_info, meshes, times, fps, normals)
            self.streamed = _crate_layer(self.layer, stream_to) if stream_to is not None else None
            if self.streamed is not None:
                self.layer = self.streamed
                self.stage = Usd.Stage.Open(self.layer)
                self.targets = _rebound(self.targets, self.stage)

    def _set_up(
        self,
        stage_info: StageSettings,
        meshes: list[CacheMesh],
        times: np.ndarray,
        fps: float,
        normals: list[bool] | None,
    ) -> None:
        self.stage_info, self.fps = stage_info, float(fps)
        self.stage, self.layer, self.from_source = open_base(stage_info)
        self.tcps = stage_info.time_codes_per_second if self.from_source else float(fps)
        self.codes = snap_time_codes(times * self.tcps)
        if len(self.codes) != len(times):
            raise UsageError("two cache times fall on the same time code")
        self.warnings: list[str] = []
        has_normals = normals or [m.normals is not None for m in meshes]
        self.targets: list[_Target | None] = []
        if self.from_source:
            _strip_skel(self.stage, self.warnings)
            for mesh, with_normals in zip(meshes, has_normals):
                self.targets.append(_source_target(self.stage, mesh, self.codes, self.warnings, with_normals))
        else:
            self.targets = _new_targets(self.stage, meshes, has_normals)

    def write(self, frames: slice, positions: list[np.ndarray], normals: list[np.ndarray | None]) -> None:
        """Author frames ``frames`` of every mesh: ``positions[i]`` ``(f, N, 3)`` world-space, ``normals[i]`` the
        same or per corner (or None)."""
        codes = self.codes[frames]
        with usd_core_errors(self.diagnostics):
            for target, points, directions in zip(self.targets, positions, normals):
                if target is not None:
                    target.write(codes, None if target.worlds is None else target.worlds[frames], points, directions)
            if self.streamed is not None and not self.streamed.Save():
                raise OSError("usd-core could not write the file")

    def finish(self, path: str | Path) -> list[str]:
        root = existing_root(self.stage) if self.from_source else f"/{ROOT_NAME}"
        settings = StageSettings(
            self.stage_info.up_axis,
            self.stage_info.meters_per_unit,
            self.tcps,
            self.fps,
            root.strip("/") if root else ROOT_NAME,
        )
        with usd_core_errors(self.diagnostics):
            settings.apply(self.stage, self.codes[0], self.codes[-1])
            textures = self._materials(Path(path))
            in_place = self.streamed is not None and os.path.realpath(path) == os.path.realpath(self.streamed.realPath)
            if in_place and not self.streamed.Save():
                raise OSError("usd-core could not write the file")
        if not in_place:
            source = self.stage_info.source if self.from_source else None
            export(self.layer, Path(path), textures, source, self.stage_info.source_external_paths)
        return self.warnings + [f"usd-core: {line}" for line in dict.fromkeys(self.diagnostics)]

    def _materials(self, path: Path) -> dict[str, bytes]:
        """Bind a glTF input's materials to the new meshes of a package; returns the texture files it holds."""
        looks = self.stage_info.looks
        if path.suffix.lower() != PACKAGE_SUFFIX or looks is None or self.from_source:
            return {}
        writer = MaterialWriter(self.stage, f"/{ROOT_NAME}", looks, self.warnings)
        for target in self.targets:
            writer.bind(target.mesh.GetPrim(), target.cached.primitive.material)
        return writer.files


def _crate_layer(layer, path: str | Path):
    """A layer in the crate file ``path`` holding ``layer``'s content, or None when ``path`` is not crate."""
    from pxr import Sdf

    if Path(path).suffix.lower() not in (".usdc", ".usd"):
        return None
    streamed = Sdf.Layer.CreateNew(str(path))
    if not streamed:
        raise OSError("usd-core could not create the file")
    file_format = streamed.GetFileFormat().formatId
    if file_format == "usd":
        file_format = Sdf.UsdFileFormat.GetUnderlyingFormatForLayer(streamed)
    if file_format != "usdc":  # a .usd written as text (USD_DEFAULT_FILE_FORMAT): saved whole, at the end
        return None
    streamed.TransferContent(layer)
    return streamed


def _rebound(targets: list, stage) -> list:
    """The targets' attributes looked up again on ``stage`` (the same prim paths, another layer)."""
    for target in targets:
        if target is not None:
            target.rebind(stage)
    return targets


def _check(meshes: list[CacheMesh], times: np.ndarray, fps: float, allow_empty: bool = False) -> None:
    if not meshes and not allow_empty:
        raise UsageError("nothing to cache: no posed mesh")
    if not np.isfinite(fps) or fps <= 0:
        raise UsageError(f"fps must be a positive number, got {fps!r}")
    if len(times) == 0 or np.any(np.diff(times) <= 0):
        raise UsageError("cache times must be one or more increasing times")
    for mesh in meshes:
        shape = np.shape(mesh.positions)
        if len(shape) != 3 or shape[0] != len(times) or shape[1] != mesh.primitive.vertex_count or shape[2] != 3:
            raise UsageError(
                f"cache mesh {mesh.name!r}: positions of shape {shape}, expected "
                f"({len(times)}, {mesh.primitive.vertex_count}, 3)"
            )
        corners = mesh.primitive.extras.get("usd:faceVertexIndices")
        corner_count = len(corners) if corners is not None else 3 * len(mesh.primitive.triangles())
        sizes = {mesh.primitive.vertex_count, corner_count}
        if mesh.normals is not None and (
            np.ndim(mesh.normals) != 3
            or np.shape(mesh.normals)[0] != len(times)
            or np.shape(mesh.normals)[1] not in sizes
        ):
            raise UsageError(
                f"cache mesh {mesh.name!r}: normals of shape {np.shape(mesh.normals)} fit neither its "
                "points nor its face corners"
            )


# ---------------------------------------------------------------------------------------------------- new stage


def _new_targets(stage, meshes: list[CacheMesh], has_normals: list[bool]) -> list[_Target]:
    from pxr import UsdGeom

    UsdGeom.Xform.Define(stage, f"/{ROOT_NAME}")
    names = unique_names([identifier(m.name, "mesh") for m in meshes])
    targets = []
    for name, cached, with_normals in zip(names, meshes, has_normals):
        mesh = UsdGeom.Mesh.Define(stage, f"/{ROOT_NAME}/{name}")
        author_topology(mesh, cached.primitive, flip_winding=False)
        author_texcoords(mesh, cached.primitive)
        targets.append(_Target(mesh, cached, with_normals, worlds=None))
    return targets


# ------------------------------------------------------------------------------------------------- USD source


def _source_target(stage, cached: CacheMesh, codes: np.ndarray, warnings: list[str], with_normals: bool):
    from pxr import UsdGeom

    path = cached.source_path()
    prim = stage.GetPrimAtPath(path) if path else None
    if not prim or not prim.IsA(UsdGeom.Mesh):
        raise UsageError(f"cache mesh {cached.name!r}: the source has no mesh at {path!r}")
    if prim.IsInstanceProxy():
        warnings.append(f"{path}: inside an instance, which cannot be edited: not cached")
        return None
    mesh = UsdGeom.Mesh(prim)
    authored = mesh.GetPointsAttr().Get()
    if authored is not None and len(authored) != cached.primitive.vertex_count:
        raise UsageError(
            f"cache mesh {cached.name!r}: {cached.primitive.vertex_count} vertices, the source mesh "
            f"{path} has {len(authored)} points"
        )
    worlds = np.array([matrix_from_gf(UsdGeom.XformCache(float(c)).GetLocalToWorldTransform(prim)) for c in codes])
    return _Target(mesh, cached, with_normals, worlds=worlds)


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


class _Target:
    """One mesh prim receiving samples: points, normals and extent cleared once, then set frame by frame.

    ``worlds`` ``(F, 4, 4)`` maps the prim's space to world (None: world space).
    """

    def __init__(self, mesh, cached: CacheMesh, with_normals: bool, worlds: np.ndarray | None):
        from pxr import UsdGeom

        self.mesh, self.cached, self.worlds = mesh, cached, worlds
        self.points_attr = mesh.CreatePointsAttr()
        self.extent_attr = mesh.CreateExtentAttr()
        for attr in (self.points_attr, self.extent_attr):
            attr.Clear()
        api = UsdGeom.PrimvarsAPI(mesh)
        if api.HasPrimvar("normals"):
            api.RemovePrimvar("normals")
        self.normals_attr = None
        if not with_normals:
            mesh.GetPrim().RemoveProperty("normals")  # rest normals would be wrong on the posed surface
        else:
            self.normals_attr = mesh.CreateNormalsAttr()
            self.normals_attr.Clear()
            self.per_point = None

    def rebind(self, stage) -> None:
        """Look the mesh and its attributes up again on ``stage`` (its layer now holds this one's content)."""
        from pxr import UsdGeom

        self.mesh = UsdGeom.Mesh(stage.GetPrimAtPath(self.mesh.GetPath()))
        self.points_attr = self.mesh.GetPointsAttr()
        self.extent_attr = self.mesh.GetExtentAttr()
        if self.normals_attr is not None:
            self.normals_attr = self.mesh.GetNormalsAttr()

    def write(self, codes: np.ndarray, worlds: np.ndarray | None, positions: np.ndarray, normals) -> None:
        """Samples at ``codes`` (f,) from world-space ``positions`` ``(f, N, 3)`` and ``normals`` (or None)."""
        from pxr import UsdGeom, Vt

        positions = np.asarray(positions)
        if worlds is not None and np.array_equal(worlds, np.broadcast_to(np.eye(4), worlds.shape)):
            worlds = None  # a prim in world space: no transform to undo
        if worlds is None:
            local = positions.astype(np.float32)  # one conversion for the whole batch
        else:
            inverse = np.linalg.inv(worlds)
            local = (np.einsum("fnb,fab->fna", positions, inverse[:, :3, :3]) + inverse[:, None, :3, 3]).astype(
                np.float32
            )
        extents = _extents(local)
        if self.normals_attr is not None and normals is not None:
            normals = np.asarray(normals, dtype=np.float64)
            if self.per_point is None:
                self.per_point = normals.shape[1] == self.cached.primitive.vertex_count
                self.mesh.SetNormalsInterpolation(
                    UsdGeom.Tokens.vertex if self.per_point else UsdGeom.Tokens.faceVarying
                )
            if worlds is not None:
                normals = np.einsum("fna,fab->fnb", normals, worlds[:, :3, :3])
            length = np.sqrt(np.einsum("fna,fna->fn", normals, normals))[..., None]
            unit = np.empty(normals.shape, np.float32)  # divided in float64, stored rounded: astype's bits, one pass
            np.divide(normals, np.where(length > 0, length, 1.0), out=unit, casting="same_kind")
            normals = unit
        for f, code in enumerate(codes):
            code = float(code)
            self.points_attr.Set(Vt.Vec3fArray.FromNumpy(local[f]), code)
            self.extent_attr.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(extents[f])), code)
            if self.normals_attr is not None and normals is not None:
                self.normals_attr.Set(Vt.Vec3fArray.FromNumpy(normals[f]), code)


def _extents(points: np.ndarray) -> np.ndarray:
    """``(f, N, 3)`` -> ``(f, 2, 3)`` per-frame minimum and maximum corner (zeros for an empty mesh).

    Reduced over rows of 16 points at a time (48 values): numpy reduces an axis of length 3 point by point,
    about fifteen times slower.
    """
    frames, n = points.shape[:2]
    if n == 0:
        return np.zeros((frames, 2, 3), points.dtype)
    head = n - n % 16
    lows, highs = [], []
    if head:
        rows = points[:, :head].reshape(frames, -1, 48)
        lows.append(rows.min(axis=1).reshape(frames, 16, 3).min(axis=1))
        highs.append(rows.max(axis=1).reshape(frames, 16, 3).max(axis=1))
    if head < n:
        lows.append(points[:, head:].min(axis=1))
        highs.append(points[:, head:].max(axis=1))
    return np.stack([np.minimum.reduce(lows), np.maximum.reduce(highs)], axis=1)
