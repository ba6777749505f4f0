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
  ``_RigWriter._factors``); any other rounding error above 1e-4 is reported.
- Morph targets become BlendShape prims (sparse offsets and normal offsets), weights become the SkelAnimation's
  ``blendShapes``/``blendShapeWeights``; an unskinned mesh with targets is bound to a joint-less Skeleton
  ``Morphs`` that only carries those weights.
- ``_DQ_RADIUS`` is written as ``primvars:dqtool:jointRadius``, any other model attribute ``NAME`` as
  ``primvars:dqtool:NAME``; texture coordinates as ``primvars:st``, ``st1``.. (v flipped back to USD's origin).
- Names that are not valid prim names are made valid; the originals are kept (``customData["dqtool:name"]`` and
  displayName; joint and blend shape names in ``customData["dqtool:jointNames"|"dqtool:targetNames"]``) and the
  reader restores them.

Write-time warnings go to the ``diagnostics`` collector the writer is given (:class:`dqtool.io.options.Diagnostics`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ... import animation as anim
from ...animation import MAX_FRAMES
from ...errors import InputError, UsageError
from ...model import RADIUS_ATTRIBUTE, Asset, Primitive
from ..options import Diagnostics
from .layers import open_stage, usd_core_errors, usd_diagnostics
from .materials import Looks, MaterialWriter
from .package import PACKAGE_SUFFIX
from .package import export as export_package
from .reader import DQTOOL_PRIMVAR_NAMESPACE, RADIUS_PRIMVAR, matrix_from_gf, transform_points

DEFAULT_TIME_CODES_PER_SECOND = 30.0
ROOT_NAME = "Root"
MORPH_SKELETON_NAME = "Morphs"
HALF_SCALE_TOLERANCE = 1e-4
# Options other writers take that mean nothing for USD (files.save passes them through).
_FOREIGN_OPTIONS = frozenset({"sparse", "quantize_targets", "destination"})  # what other writers are offered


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


# ------------------------------------------------------------------------------------------------ stage settings


@dataclass
class StageSettings:
    """Stage-level metadata a writer authors, and the USD input to start from.

    Attributes:
        up_axis: ``"Y"`` or ``"Z"``.
        meters_per_unit: linear scale of the stage.
        time_codes_per_second: time codes per second (time code = seconds · this).
        frames_per_second: playback rate hint.
        default_prim: name of the root prim (a new stage's SkelRoot or Xform).
        source: the USD file the asset was read from, when it still exists: writers start from a flattened copy.
        custom_layer_data: entries for the root layer's customLayerData (``passthrough["usd_custom_layer_data"]``).
        source_external_paths: the source was read with external paths allowed (``passthrough["usd"]
            ["externalPathsAllowed"]``), so it is opened again so.
        looks: a glTF input's materials, which a ``.usdz`` package gets (:mod:`dqtool.io.usd.materials`).
    """

    up_axis: str = "Y"
    meters_per_unit: float = 1.0
    time_codes_per_second: float = DEFAULT_TIME_CODES_PER_SECOND
    frames_per_second: float = DEFAULT_TIME_CODES_PER_SECOND
    default_prim: str = ROOT_NAME
    source: str | None = None
    custom_layer_data: dict[str, str] = field(default_factory=dict)
    source_external_paths: bool = False
    looks: Looks | None = None

    @classmethod
    def for_asset(
        cls, asset: Asset, time_codes_per_second=None, up_axis=None, meters_per_unit=None, frames_per_second=None
    ) -> StageSettings:
        """The USD input's metadata (``passthrough["usd"]``) or glTF's conventions, overridden where given.

        Raises:
            UsageError: a non-positive rate or scale, or an up axis other than Y and Z.
        """
        usd = asset.passthrough.get("usd", {}) if asset.source_format == "usd" else {}
        tcps = float(time_codes_per_second or usd.get("timeCodesPerSecond") or DEFAULT_TIME_CODES_PER_SECOND)
        settings = cls(
            up_axis=str(up_axis or usd.get("upAxis") or "Y").upper(),
            meters_per_unit=float(meters_per_unit or usd.get("metersPerUnit") or 1.0),
            time_codes_per_second=tcps,
            frames_per_second=float(frames_per_second or usd.get("framesPerSecond") or tcps),
            default_prim=identifier(usd.get("defaultPrim") or ROOT_NAME),
            source=str(usd["source"]) if usd.get("source") and Path(usd["source"]).is_file() else None,
            custom_layer_data=dict(asset.passthrough.get("usd_custom_layer_data", {})),
            source_external_paths=bool(usd.get("externalPathsAllowed", False)),
            looks=Looks.of(asset),
        )
        if settings.up_axis not in ("Y", "Z"):
            raise UsageError(f"up axis must be Y or Z, not {settings.up_axis!r}")
        for name, value in (
            ("timeCodesPerSecond", settings.time_codes_per_second),
            ("framesPerSecond", settings.frames_per_second),
            ("metersPerUnit", settings.meters_per_unit),
        ):
            if not np.isfinite(value) or value <= 0:
                raise UsageError(f"{name} must be a positive number, got {value!r}")
        return settings

    def apply(self, stage, start: float | None = None, end: float | None = None) -> None:
        """Author the metadata on ``stage`` (and the time code range when given)."""
        from pxr import UsdGeom

        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if self.up_axis == "Y" else UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, self.meters_per_unit)
        stage.SetTimeCodesPerSecond(self.time_codes_per_second)
        stage.SetFramesPerSecond(self.frames_per_second)
        if start is not None and end is not None:
            stage.SetStartTimeCode(float(start))
            stage.SetEndTimeCode(float(end))
        root = stage.GetPrimAtPath(f"/{self.default_prim}")
        if root:
            stage.SetDefaultPrim(root)
        if self.custom_layer_data:
            layer = stage.GetRootLayer()
            layer.customLayerData = {**dict(layer.customLayerData), **self.custom_layer_data}


def _bound_animation(asset: Asset, key) -> int | None:
    try:
        return asset.find_animation(key)
    except KeyError as error:
        raise UsageError(str(error.args[0])) from None


# --------------------------------------------------------------------------------------------- pxr conversions


def gf_matrix(matrix: np.ndarray):
    """``(4, 4)`` column-vector matrix -> ``Gf.Matrix4d`` (row-vector convention)."""
    from pxr import Gf

    return Gf.Matrix4d(*np.asarray(matrix, np.float64).T.reshape(-1).tolist())


def vt_matrices(matrices: np.ndarray):
    """``(J, 4, 4)`` column-vector matrices -> ``Vt.Matrix4dArray``."""
    from pxr import Vt

    return Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(np.swapaxes(np.asarray(matrices, np.float64), -1, -2)))


def vt_array(kind: str, values: np.ndarray):
    """A numpy array as the Vt array type ``kind`` (``Vec3f``, ``Int``, ``Float``, ``Quatf``, ``Vec3h``...)."""
    from pxr import Vt

    dtype = {"Int": np.int32, "Vec3h": np.float16}.get(kind, np.float32)
    return getattr(Vt, f"{kind}Array").FromNumpy(np.ascontiguousarray(np.asarray(values), dtype=dtype))


def snap_time_codes(codes: np.ndarray) -> np.ndarray:
    """``(T,)`` float64 time codes with values within 1e-6 of an integer snapped to it, sorted and unique."""
    codes = np.asarray(codes, dtype=np.float64)
    nearest = np.round(codes)
    codes = np.where(np.abs(codes - nearest) < 1e-6, nearest, np.round(codes, 9))
    return np.unique(codes) + 0.0  # no negative zero


def identifier(name: str, fallback: str = "prim") -> str:
    """``name`` as a valid prim name (``fallback`` when nothing of it is left)."""
    from pxr import Tf

    name = Tf.MakeValidIdentifier(str(name)) if name else ""
    return name if name and name != "_" else fallback


def remember_name(prim, original: str) -> None:
    """Keep ``original`` (``customData["dqtool:name"]``, and as displayName unless empty) when the prim name had
    to differ from it."""
    if original != prim.GetName():
        prim.SetCustomDataByKey("dqtool:name", str(original))
        if original:
            prim.SetDisplayName(str(original))


def remember_names(prim, key: str, originals: list[str], used: list[str]) -> None:
    """Keep ``originals`` in ``customData[key]`` when the identifiers ``used`` differ from them."""
    from pxr import Vt

    if [str(o) for o in originals] != list(used):
        prim.SetCustomDataByKey(key, Vt.StringArray([str(o) for o in originals]))


def unique_names(names: list[str], taken: set[str] | None = None) -> list[str]:
    """Valid, distinct prim names for ``names`` (``_1``, ``_2``.. appended to repeats and to ``taken`` ones)."""
    taken = set(taken or ())
    out = []
    for name in names:
        candidate, number = name, 1
        while candidate in taken:
            candidate, number = f"{name}_{number}", number + 1
        taken.add(candidate)
        out.append(candidate)
    return out


# -------------------------------------------------------------------------------------------- shared authoring


def open_base(settings: StageSettings):
    """``(stage, layer, from_source)``: a flattened copy of the USD file ``settings.source`` if given, else a new
    stage.

    The source is opened with the reader's checks (:func:`dqtool.io.usd.layers.open_stage`), under the paths policy
    it was read with; what usd-core says about it was reported when it was read, so it is not said again.  The
    flattened layer keeps the source's own documentation, not usd-core's "Generated from Composed Stage of root
    layer /absolute/path", so that the output does not depend on the folder the source was read from.
    """
    from pxr import Sdf, Usd

    if settings.source:
        with usd_diagnostics([]):
            source = open_stage(Path(settings.source), settings.source_external_paths)
            layer = source.Flatten()
        layer.documentation = source.GetRootLayer().documentation
        return Usd.Stage.Open(layer), layer, True
    layer = Sdf.Layer.CreateAnonymous("dqtool.usda")
    return Usd.Stage.Open(layer), layer, False


def existing_root(stage) -> str | None:
    """Path of the stage's default prim, else of its first root SkelRoot, else of its first root prim."""
    from pxr import UsdSkel

    roots = list(stage.GetPseudoRoot().GetChildren())
    for prim in [stage.GetDefaultPrim()] + [p for p in roots if p.IsA(UsdSkel.Root)] + roots:
        if prim:
            return str(prim.GetPath())
    return None


def export(
    layer, path: Path, textures: dict[str, bytes] | None = None, source: str | None = None, allow_external: bool = False
) -> None:
    """Save ``layer`` as ``path`` (the suffix picks text, crate or a package): :func:`dqtool.io.usd.package.export`."""
    export_package(layer, path, textures, source, allow_external)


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


# ------------------------------------------------------------------------------------------------- skeletons


@dataclass
class SkeletonPlan:
    """How one skin becomes a Skeleton (see the module docstring)."""

    skin: int | None  # None: the joint-less skeleton that only drives blend shapes of unskinned meshes
    frame: int  # node whose world transform is the Skeleton's, -1 for the stage
    nodes: list[int]  # USD joint order
    paths: list[str]  # USD joint paths
    skin_to_usd: np.ndarray  # (J_skin,) USD joint index of each skin joint
    prim_path: str = ""
    meshes: list[tuple[int, str, list[str]]] = field(default_factory=list)  # (node, mesh prim path, shape tokens)
    factors: np.ndarray | None = None  # (J_usd,) half-precision scale compensation, see _RigWriter._factors

    @property
    def needs_joint_order(self) -> bool:
        """Whether meshes need ``skel:joints`` because the USD order is not the skin's."""
        return len(self.nodes) != len(self.skin_to_usd) or bool(
            np.any(self.skin_to_usd != np.arange(len(self.skin_to_usd)))
        )


def plan_skeleton(asset: Asset, skin_index: int) -> SkeletonPlan:
    """The frame node, USD joints, their order and paths for ``asset.skins[skin_index]``."""
    nodes = asset.nodes
    parents = np.asarray(nodes.parents, dtype=np.int64)
    joints = [int(j) for j in asset.skins[skin_index].joints]
    frame = skeleton_frame(parents, joints)
    members = list(joints)
    seen = set(joints)
    for joint in joints:
        node = int(parents[joint])
        while node != frame and node >= 0 and node not in seen:
            seen.add(node)
            members.append(node)
            node = int(parents[node])
    order = parents_first(members, parents)
    paths = joint_paths(order, parents, nodes.names)
    position = {node: k for k, node in enumerate(order)}
    return SkeletonPlan(skin_index, frame, order, paths, np.array([position[j] for j in joints], dtype=np.int64))


def skeleton_frame(parents: np.ndarray, joints: list[int]) -> int:
    """The deepest node above every joint that is not a joint itself (-1: the stage)."""
    chains = [_chain(parents, j) for j in joints]
    common = []
    for step in zip(*chains):
        if len(set(step)) != 1:
            break
        common.append(step[0])
    joint_set = set(joints)
    while common and common[-1] in joint_set:
        common.pop()
    return common[-1] if common else -1


def _chain(parents: np.ndarray, node: int) -> list[int]:
    """Node indices from the root down to ``node``."""
    chain = []
    while node >= 0:
        chain.append(int(node))
        node = int(parents[node])
    return chain[::-1]


def parents_first(members: list[int], parents: np.ndarray) -> list[int]:
    """``members`` in their given order if every parent comes before its children, else sorted stably by depth."""
    position = {node: k for k, node in enumerate(members)}
    if all(position.get(int(parents[n]), -1) < k for k, n in enumerate(members)):
        return list(members)
    depth = {}
    for node in members:
        depth[node] = sum(1 for ancestor in _chain(parents, node)[:-1] if ancestor in position)
    return sorted(members, key=lambda n: (depth[n], position[n]))


def joint_paths(order: list[int], parents: np.ndarray, names: list[str]) -> list[str]:
    """USD joint paths (``a/b/c``) of ``order``: valid identifiers, unique among siblings."""
    inside = set(order)
    path_of: dict[int, str] = {}
    taken: dict[str, set[str]] = {}
    for node in order:
        parent = int(parents[node])
        prefix = path_of[parent] + "/" if parent in inside else ""
        name = unique_names([identifier(names[node], f"joint{node}")], taken.setdefault(prefix, set()))[0]
        taken[prefix].add(name)
        path_of[node] = prefix + name
    return [path_of[n] for n in order]


# ------------------------------------------------------------------------------------------------ the writer


class _RigWriter:
    """One write of one asset."""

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

    # ------------------------------------------------------------------------------------------- skeletons

    def _skeleton(self, plan: SkeletonPlan) -> None:
        from pxr import UsdSkel

        skeleton = UsdSkel.Skeleton.Define(self.stage, plan.prim_path)
        UsdSkel.BindingAPI.Apply(skeleton.GetPrim())
        skeleton.CreateJointsAttr().Set(plan.paths)
        if plan.skin is None:
            return
        remember_name(skeleton.GetPrim(), self.asset.skins[plan.skin].name)
        remember_names(
            skeleton.GetPrim(),
            "dqtool:jointNames",
            [self.asset.nodes.names[n] for n in plan.nodes],
            [p.rsplit("/", 1)[-1] for p in plan.paths],
        )
        frame_world = self._frame_world(plan)
        factors, parent_factors = self._factors(plan)
        rest = anim.local_matrices(self.asset, None, np.zeros(1))[0][plan.nodes]
        rest[:, :3, :] *= parent_factors[:, None, None]
        rest[:, :, :3] /= factors[:, None, None]
        bind = np.linalg.inv(frame_world) @ self._bind_worlds(plan)
        bind[:, :, :3] /= factors[:, None, None]
        skeleton.CreateRestTransformsAttr().Set(vt_matrices(rest))
        skeleton.CreateBindTransformsAttr().Set(vt_matrices(bind))
        if self.from_source and self._source_prim(self.asset.skins[plan.skin]):
            self._check_frame(skeleton.GetPrim(), frame_world)
        elif plan.frame >= 0:
            self._author_transform(skeleton.GetPrim(), plan.frame)

    def _factors(self, plan: SkeletonPlan) -> tuple[np.ndarray, np.ndarray]:
        """Per USD joint ``c`` and its parent's ``c``, ``(J_usd,)`` float64 each, for exact half-precision scales.

        SkelAnimation scales are half3.  A joint listed in a SkelAnimation whose scale is uniform and constant
        over every written sample (a rest scale such as 0.3 that no clip animates) gets a frame ``G_j / c_j``
        with ``c_j = c_parent · s_j / half(c_parent · s_j)``: its USD scale ``half(c_parent · s_j)`` is then exact,
        children's translations are multiplied by ``c_parent``, bindTransforms divided by ``c_j``, so every
        skinning matrix, and so the deformation, is unchanged.  Other joints get ``c_j = c_parent``.
        """
        if plan.factors is None:
            scales: dict[int, list[np.ndarray]] = {}
            for a in range(len(self.asset.animations)):
                joints = self._animated_joints(plan, a)
                if joints:
                    _, (_, _, s, _) = self._sampled(a)
                    for k in joints:
                        scales.setdefault(k, []).append(s[:, plan.nodes[k]])
            parents = np.asarray(self.asset.nodes.parents)
            position = {node: k for k, node in enumerate(plan.nodes)}
            plan.factors = np.ones(len(plan.nodes))
            for k, node in enumerate(plan.nodes):
                inherited = plan.factors[position[int(parents[node])]] if int(parents[node]) in position else 1.0
                plan.factors[k] = inherited
                values = np.concatenate(scales[k]) if k in scales else None
                if values is not None and np.ptp(values) <= 1e-9 * np.abs(values).max():
                    wanted = inherited * float(values.flat[0])
                    if float(np.float16(wanted)) != 0.0:
                        plan.factors[k] = wanted / float(np.float16(wanted))
        parents = np.asarray(self.asset.nodes.parents)
        position = {node: k for k, node in enumerate(plan.nodes)}
        parent_factors = np.array(
            [plan.factors[position[int(parents[n])]] if int(parents[n]) in position else 1.0 for n in plan.nodes]
        )
        return plan.factors, parent_factors

    def _frame_world(self, plan: SkeletonPlan) -> np.ndarray:
        return self.rest_world[plan.frame] if plan.frame >= 0 else np.eye(4)

    def _bind_worlds(self, plan: SkeletonPlan) -> np.ndarray:
        """``(J_usd, 4, 4)`` world bind transform of each USD joint (rest world for joints not in the skin)."""
        worlds = self.rest_world[plan.nodes].copy()
        skin = self.asset.skins[plan.skin]
        worlds[plan.skin_to_usd] = np.linalg.inv(np.asarray(skin.inverse_bind, np.float64))
        return worlds

    def _check_frame(self, prim, frame_world: np.ndarray) -> None:
        """Overwrite a USD input's Skeleton transform with the model's frame when the two differ at rest."""
        from pxr import Usd, UsdGeom

        cache = UsdGeom.XformCache(Usd.TimeCode.EarliestTime())
        world = np.array(cache.GetLocalToWorldTransform(prim), np.float64).T
        if np.allclose(world, frame_world, atol=1e-6 * (1 + np.abs(world).max())):
            return
        parent_world = np.array(cache.GetLocalToWorldTransform(prim.GetParent()), np.float64).T
        op = UsdGeom.Xformable(prim).MakeMatrixXform()
        op.GetAttr().Clear()
        op.Set(gf_matrix(np.linalg.inv(parent_world) @ frame_world))
        self.warnings.append(
            f"{prim.GetPath()}: the skeleton's transform differed from the model's and is replaced by one static matrix"
        )

    def _author_transform(self, prim, node: int) -> None:
        """``xformOp:transform`` of a new prim so that its world is ``node``'s, time-sampled if the bound animation
        moves it: relative to the world of the prim it is added under (an Xform copied from a source may move)."""
        from pxr import Usd, UsdGeom

        op = UsdGeom.Xformable(prim).MakeMatrixXform()
        parent = prim.GetParent()

        def local(world: np.ndarray, code) -> np.ndarray:
            parent_world = matrix_from_gf(UsdGeom.XformCache(code).GetLocalToWorldTransform(parent))
            return np.linalg.inv(parent_world) @ world

        if self.bound is not None and self._moves(node, self.bound):
            codes, worlds = self._dense_worlds(self.bound)
            for code, world in zip(codes, worlds[:, node]):
                op.Set(gf_matrix(local(world, float(code))), float(code))
        else:
            op.Set(gf_matrix(local(self.rest_world[node], Usd.TimeCode.Default())))
        for a in range(len(self.asset.animations)):
            if a != self.bound and self._moves(node, a):
                self.warnings.append(
                    f"{prim.GetPath()}: animation {self.asset.animations[a].name!r} moves this "
                    "prim's transform, which only the bound animation can: that motion is dropped"
                )

    def _moves(self, node: int, animation_index: int) -> bool:
        """Whether the animation has a TRS channel on ``node`` or one of its ancestors."""
        animated = {c.node for c in self.asset.animations[animation_index].channels if c.path != "weights"}
        return any(n in animated for n in _chain(np.asarray(self.asset.nodes.parents), node))

    # ------------------------------------------------------------------------------------------- sampling

    def _sampled(self, animation_index: int) -> tuple[np.ndarray, tuple]:
        """``(time codes (T,), (t (T, Nn, 3), r (T, Nn, 4), s (T, Nn, 3), worlds (T, Nn, 4, 4)))`` at every key
        of the animation, cached."""
        if animation_index not in self.samples:
            animation = self.asset.animations[animation_index]
            codes = self._time_codes(animation.channels)
            curved = [c for c in animation.channels if c.interpolation != "LINEAR" and len(c.times) > 1]
            if curved:
                self.warnings.append(
                    f"animation {animation.name!r}: {len(curved)} STEP/CUBICSPLINE channels "
                    "resampled at every time code (USD interpolates linearly between them)"
                )
            times = codes / self.settings.time_codes_per_second
            t, r, s = anim.local_trs(self.asset, animation_index, times)
            worlds = anim.global_matrices(self.asset, animation_index, times)
            self.samples[animation_index] = (codes, (t, r, s, worlds))
        return self.samples[animation_index]

    def _dense_worlds(self, animation_index: int) -> tuple[np.ndarray, np.ndarray]:
        """``(time codes (T,), world transforms (T, Nn, 4, 4))`` at every key and every integer time code between.

        A prim transform is interpolated element-wise by USD, so a moving frame (the product of animated joints
        above it) is sampled densely to be right at every frame, not only at the keys.
        """
        key = -1 - animation_index
        if key not in self.samples:
            keys = self._sampled(animation_index)[0]
            name = f"animation {animation_index} {self.asset.animations[animation_index].name!r}"
            codes = snap_time_codes(np.concatenate([keys, self._every_time_code(keys[0], keys[-1], name)]))
            codes = codes[(codes >= keys[0]) & (codes <= keys[-1])]
            times = codes / self.settings.time_codes_per_second
            self.samples[key] = (codes, anim.global_matrices(self.asset, animation_index, times))
        return self.samples[key]

    def _time_codes(self, channels) -> np.ndarray:
        """``(T,)`` time codes of ``channels``: every key, plus every integer code where STEP/CUBICSPLINE keys need
        resampling (empty without channels)."""
        tcps = self.settings.time_codes_per_second
        codes = [np.asarray(c.times, np.float64) * tcps for c in channels if len(c.times)]
        for channel in channels:
            if channel.interpolation != "LINEAR" and len(channel.times) > 1:
                start, end = channel.times[0] * tcps, channel.times[-1] * tcps
                name = f"node {channel.node} {channel.path} ({channel.interpolation})"
                codes.append(self._every_time_code(start, end, name))
        return snap_time_codes(np.concatenate(codes)) if codes else np.zeros(0)

    def _every_time_code(self, start: float, end: float, what: str) -> np.ndarray:
        """``(T,)`` float64 integer time codes from ``start`` to ``end``, at most ``MAX_FRAMES`` of them (the bake
        ceiling: a long animation must not make the writer sample for ever).

        Raises:
            InputError: naming the input and ``what`` (the animation or channel) when there would be more.
        """
        count = np.floor(end) - np.ceil(start) + 1
        if not count <= MAX_FRAMES:
            raise InputError(
                f"{what}: sampling every time code from {start:g} to {end:g} makes {count:.0f} USD "
                f"samples, above the ceiling of {MAX_FRAMES} dqtool writes",
                self.asset.source_path,
            )
        return np.arange(np.ceil(start), np.floor(end) + 1)

    def _path_samples(self, a: int, nodes: list[int], paths: tuple[str, ...]) -> np.ndarray:
        """``(T_path,)`` indices into the animation's time codes where ``nodes`` have keys for ``paths`` (each
        SkelAnimation attribute keeps its own time samples); the first code when there are none."""
        codes = self._sampled(a)[0]
        wanted = set(nodes)
        own = self._time_codes([c for c in self.asset.animations[a].channels if c.node in wanted and c.path in paths])
        if len(own) == 0:
            return np.zeros(1, dtype=np.int64)
        return np.clip(np.searchsorted(codes, own - 1e-9), 0, len(codes) - 1)

    def _bound_codes(self) -> np.ndarray:
        return self._sampled(self.bound)[0] if self.bound is not None else np.zeros(0)

    # ------------------------------------------------------------------------------------------ animations

    def _animations(self, plan: SkeletonPlan) -> None:
        """One SkelAnimation per animation that moves this skeleton's joints or blend shapes; bind one."""
        from pxr import UsdSkel

        binding = UsdSkel.BindingAPI.Apply(self.stage.GetPrimAtPath(plan.prim_path))
        source = None
        for a, animation in enumerate(self.asset.animations):
            joints = self._animated_joints(plan, a)
            shapes = self._animated_shapes(plan, a)
            if not joints and not shapes:
                continue
            path = self._animation_path(plan, a)
            skel_anim = UsdSkel.Animation.Define(self.stage, path)
            remember_name(skel_anim.GetPrim(), animation.name)
            self._author_animation(skel_anim, plan, a, joints, shapes)
            if a == self.bound:
                source = path
        relationship = binding.CreateAnimationSourceRel()
        if source:
            relationship.SetTargets([source])
        elif self.from_source:
            relationship.ClearTargets(True)

    def _animated_joints(self, plan: SkeletonPlan, a: int) -> list[int]:
        animated = {c.node for c in self.asset.animations[a].channels if c.path != "weights"}
        return [k for k, node in enumerate(plan.nodes) if node in animated]

    def _animated_shapes(self, plan: SkeletonPlan, a: int) -> bool:
        nodes = {node for node, _, _ in plan.meshes}
        moving = any(c.node in nodes and c.path == "weights" for c in self.asset.animations[a].channels)
        return moving or any(self._default_weights(node).any() for node in nodes)

    def _default_weights(self, node: int) -> np.ndarray:
        return anim.morph_weights(self.asset, node, None, np.zeros(1))[0]

    def _animation_path(self, plan: SkeletonPlan, a: int) -> str:
        """The input's SkelAnimation prim of this skeleton when rewriting it, else a new child of the Skeleton."""
        animation = self.asset.animations[a]
        if self.from_source and plan.skin is not None:
            own = {str(c.GetPath()) for c in self.stage.GetPrimAtPath(plan.prim_path).GetChildren()}
            own.add(self.asset.skins[plan.skin].extras.get("usd:animationSource"))
            for path in animation.extras.get("usd:animationSources", []):
                if path in own and self.stage.GetPrimAtPath(path):
                    return path
        return self._new_child(plan.prim_path, animation.name or f"Animation{a}")

    def _author_animation(self, skel_anim, plan: SkeletonPlan, a: int, joints: list[int], shapes: bool) -> None:
        for attr in (
            skel_anim.CreateTranslationsAttr(),
            skel_anim.CreateRotationsAttr(),
            skel_anim.CreateScalesAttr(),
            skel_anim.CreateBlendShapeWeightsAttr(),
        ):
            attr.Clear()
        codes, (t, r, s, _) = self._sampled(a)
        nodes = [plan.nodes[k] for k in joints]
        skel_anim.CreateJointsAttr().Set([plan.paths[k] for k in joints])
        if joints:
            factors, parent_factors = self._factors(plan)
            translations = t[:, nodes] * parent_factors[joints][None, :, None]
            scales = s[:, nodes] * (parent_factors[joints] / factors[joints])[None, :, None]
            self._check_half_scales(scales, skel_anim.GetPath())
            for attr, kind, values, path in (
                (skel_anim.GetTranslationsAttr(), "Vec3f", translations, "translation"),
                (skel_anim.GetRotationsAttr(), "Quatf", r[:, nodes], "rotation"),
                (skel_anim.GetScalesAttr(), "Vec3h", scales, "scale"),
            ):
                for f in self._path_samples(a, nodes, (path,)):
                    attr.Set(vt_array(kind, values[f]), float(codes[f]))
        if shapes:
            skel_anim.CreateBlendShapesAttr().Set([token for _, _, tokens in plan.meshes for token in tokens])
            frames = self._path_samples(a, [node for node, _, _ in plan.meshes], ("weights",))
            times = codes[frames] / self.settings.time_codes_per_second
            weights = np.concatenate(
                [anim.morph_weights(self.asset, node, a, times) for node, _, _ in plan.meshes], axis=1
            )
            for row, f in enumerate(frames):
                skel_anim.GetBlendShapeWeightsAttr().Set(vt_array("Float", weights[row]), float(codes[f]))

    def _check_half_scales(self, scales: np.ndarray, where) -> None:
        error = np.abs(scales.astype(np.float16).astype(np.float64) - scales) / np.maximum(np.abs(scales), 1e-12)
        if error.size and error.max() > HALF_SCALE_TOLERANCE:
            self.warnings.append(
                f"{where}: joint scales rounded to half precision (relative error up to {error.max():.2g})"
            )

    # ------------------------------------------------------------------------------------------------ meshes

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
