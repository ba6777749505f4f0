"""UV atlases with xatlas, without touching the deformation (``dqtool uv``).

xatlas cuts a primitive into charts, flattens each one and packs them into [0, 1]²; vertices on a chart seam are
split.  :func:`unwrap` carries every per-vertex array of the primitive through xatlas's vertex mapping (one fancy
index per array: positions, normals, tangents, colours, texture sets, joints and weights, dense morph target deltas,
custom attributes such as ``_DQ_RADIUS``), so each output vertex is a copy of one input vertex and poses exactly
as it did.  Indices are rebuilt as a triangle list (modes 4, 5, 6 become 4).  Materials, skins, nodes and
animations are untouched.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import InputError, UsageError
from .model import Asset, Primitive

DEFAULT_RESOLUTION = 1024
DEFAULT_PADDING = 2
LARGE_MESH_TRIANGLES = 4096
CHART_AREA_FRACTION = 1 / 32
"""From LARGE_MESH_TRIANGLES triangles on, no chart may exceed CHART_AREA_FRACTION of the surface: xatlas grows
charts in time far worse than linear in their size (the arm template's 21,000 triangles: 16 s unlimited, 3.5 s
limited), at the price of some more seams."""

USD_TOPOLOGY_EXTRAS = ("usd:faceVertexCounts", "usd:faceVertexIndices", "usd:orientation", "usd:normalsInterpolation")
"""USD extras that describe the input's own vertex numbering, no longer valid once vertices are split."""


@dataclass
class PrimitiveReport:
    """What unwrapping did to one primitive.

    Attributes:
        mesh, primitive: indices; mesh_name: the mesh's name.
        texcoord_set: the ``TEXCOORD_n`` the atlas was written to.
        vertices_before, vertices_after: vertex counts (seams split vertices; unreferenced ones are dropped).
        triangles: triangle count.
        charts: xatlas charts.
        width, height: atlas size in pixels.
        seconds: wall time of this primitive.
        mapping: ``(vertices_after,)`` int64, the input vertex each output vertex copies.
    """

    mesh: int
    mesh_name: str
    primitive: int
    texcoord_set: int
    vertices_before: int
    vertices_after: int
    triangles: int
    charts: int
    width: int
    height: int
    seconds: float
    mapping: np.ndarray

    @property
    def growth(self) -> float:
        """Vertex count growth in percent."""
        return 100.0 * (self.vertices_after - self.vertices_before) / max(self.vertices_before, 1)

    def line(self) -> str:
        name = f" {self.mesh_name!r}" if self.mesh_name else ""
        return (
            f"mesh {self.mesh}{name} primitive {self.primitive}: TEXCOORD_{self.texcoord_set}, "
            f"{self.vertices_before} -> {self.vertices_after} vertices ({self.growth:+.1f}%), "
            f"{self.triangles} triangles, {self.charts} charts, {self.width}x{self.height} px, "
            f"{self.seconds:.2f} s"
        )


@dataclass
class UnwrapReport:
    """Per unwrapped primitive, a :class:`PrimitiveReport`; ``kept``: ``(mesh, primitive)`` left as they were
    (they had texture coordinates and ``force`` was off); ``notes``: what the caller should tell the user."""

    primitives: list[PrimitiveReport]
    kept: list[tuple[int, int]]
    notes: list[str] = dataclasses.field(default_factory=list)


def where(asset: Asset, mesh_index: int, primitive_index: int) -> str:
    name = asset.meshes[mesh_index].name
    return f"mesh {mesh_index}{f' {name!r}' if name else ''} primitive {primitive_index}"


def unwrap(
    asset: Asset,
    texcoord_set: int | None = None,
    force: bool = False,
    resolution: int = DEFAULT_RESOLUTION,
    padding: int = DEFAULT_PADDING,
    progress: Callable[[int], None] | None = None,
) -> tuple[Asset, UnwrapReport]:
    """An xatlas atlas for every primitive without texture coordinates (every primitive with ``force``).

    Args:
        asset: the input; not modified.
        texcoord_set: the ``TEXCOORD_n`` to write (an existing set is replaced); default the first free set of
            each primitive.  It may not leave a gap (``n`` at most the primitive's set count).
        force: unwrap primitives that already have texture coordinates too.
        resolution: atlas size in pixels (xatlas estimates the texel density to fit it).
        padding: pixels between charts.
        progress: called with the number of triangles done after each primitive.

    Returns:
        ``(new asset, report)``: the new asset shares everything but the unwrapped primitives with the input.

    Raises:
        InputError: a primitive has no triangles, or only degenerate ones (the message names it).
        UsageError: ``texcoord_set`` would leave a gap, or a bad resolution/padding.
    """
    if resolution < 1 or padding < 0:
        raise UsageError(f"--resolution must be at least 1 and --padding at least 0 (got {resolution}, {padding})")
    if texcoord_set is not None and texcoord_set < 0:
        raise UsageError(f"--set must be 0 or more, got {texcoord_set}")
    reports, kept, meshes = [], [], []
    for m, mesh in enumerate(asset.meshes):
        primitives, changed = [], False
        for p, primitive in enumerate(mesh.primitives):
            if primitive.texcoords and not force:
                kept.append((m, p))
                primitives.append(primitive)
                continue
            target = len(primitive.texcoords) if texcoord_set is None else texcoord_set
            if target > len(primitive.texcoords):
                raise UsageError(
                    f"{where(asset, m, p)} has {len(primitive.texcoords)} texture coordinate sets: "
                    f"TEXCOORD_{target} would leave a gap (use --set {len(primitive.texcoords)} or less)",
                    asset.source_path,
                )
            started = time.perf_counter()
            new, mapping, charts, size = unwrap_primitive(
                primitive, target, resolution, padding, lambda m=m, p=p: where(asset, m, p), asset.source_path
            )
            reports.append(
                PrimitiveReport(
                    m,
                    mesh.name,
                    p,
                    target,
                    primitive.vertex_count,
                    new.vertex_count,
                    len(new.indices) // 3,
                    charts,
                    size[0],
                    size[1],
                    time.perf_counter() - started,
                    mapping,
                )
            )
            primitives.append(new)
            changed = True
            if progress is not None:
                progress(len(new.indices) // 3)
        meshes.append(dataclasses.replace(mesh, primitives=primitives) if changed else mesh)
    out = dataclasses.replace(asset, meshes=meshes)
    notes = []
    if reports and asset.source_format == "usd":
        out.passthrough, notes = _fresh_usd_stage(asset.passthrough)
    return out, UnwrapReport(reports, kept, notes)


def _fresh_usd_stage(passthrough: dict) -> tuple[dict, list[str]]:
    """The USD writer edits a copy of the source stage when it has one; that stage's face-varying primvars and
    topology no longer fit the split vertices, so an unwrapped asset is written as a new stage."""
    passthrough = dict(passthrough)
    usd = dict(passthrough.get("usd", {}))
    notes = []
    if usd.pop("source", None) is not None:
        notes.append(
            "unwrapped meshes have new vertices: a USD output is a new stage written from the model (what "
            "dqtool does not model, such as materials and other prims of the source, is not copied)"
        )
    passthrough["usd"] = usd
    return passthrough, notes


def unwrap_primitive(
    primitive: Primitive,
    texcoord_set: int,
    resolution: int = DEFAULT_RESOLUTION,
    padding: int = DEFAULT_PADDING,
    name: Callable[[], str] = lambda: "primitive",
    path: str | None = None,
) -> tuple[Primitive, np.ndarray, int, tuple[int, int]]:
    """One primitive's atlas: ``(new primitive, mapping (N',) int64, chart count, (width, height))``."""
    import xatlas

    triangles = primitive.triangles()
    if len(triangles) == 0:
        raise InputError(f"{name()} cannot be unwrapped: it has no triangles (mode {primitive.mode})", path)
    positions = np.ascontiguousarray(primitive.positions, dtype=np.float32)
    if not np.all(np.isfinite(positions)):
        raise InputError(f"{name()} cannot be unwrapped: it has non-finite positions", path)
    atlas = xatlas.Atlas()
    try:
        atlas.add_mesh(positions, np.ascontiguousarray(triangles, dtype=np.uint32))
        pack = xatlas.PackOptions()
        pack.resolution = int(resolution)
        pack.padding = int(padding)
        charting = xatlas.ChartOptions()
        if len(triangles) >= LARGE_MESH_TRIANGLES:
            corners = positions[triangles].astype(np.float64)
            area = (
                0.5
                * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1).sum()
            )
            if area > 0:
                charting.max_chart_area = float(area * CHART_AREA_FRACTION)
        atlas.generate(charting, pack)
    except (RuntimeError, ValueError) as error:
        raise InputError(f"{name()} cannot be unwrapped: xatlas: {error}", path) from error
    if atlas.chart_count == 0:
        raise InputError(f"{name()} cannot be unwrapped: all its {len(triangles)} triangles are degenerate", path)
    if atlas.atlas_count != 1:
        raise InputError(
            f"{name()}: xatlas needed {atlas.atlas_count} atlases at {resolution} px: use a larger --resolution", path
        )
    vmapping, indices, uvs = atlas[0]
    mapping = vmapping.astype(np.int64)
    uvs = np.nan_to_num(np.asarray(uvs, dtype=np.float32), nan=0.0)  # degenerate faces' corners: no chart
    new = remap_primitive(primitive, mapping, indices.reshape(-1).astype(np.int64))
    texcoords = list(new.texcoords)
    np.clip(uvs, 0.0, 1.0, out=uvs)
    if texcoord_set < len(texcoords):
        texcoords[texcoord_set] = uvs
    else:
        texcoords.append(uvs)
    new.texcoords = texcoords
    return new, mapping, int(atlas.chart_count), (int(atlas.width), int(atlas.height))


def remap_primitive(primitive: Primitive, mapping: np.ndarray, indices: np.ndarray) -> Primitive:
    """A copy of ``primitive`` whose vertex k is input vertex ``mapping[k]``, as a triangle list ``indices``."""

    def take(array):
        return None if array is None else np.asarray(array)[mapping]

    extras = copy.deepcopy({k: v for k, v in primitive.extras.items() if k not in USD_TOPOLOGY_EXTRAS})
    return dataclasses.replace(
        primitive,
        positions=take(primitive.positions),
        normals=take(primitive.normals),
        tangents=take(primitive.tangents),
        texcoords=[take(a) for a in primitive.texcoords],
        colors=[take(a) for a in primitive.colors],
        joints=take(primitive.joints),
        weights=take(primitive.weights),
        indices=indices,
        mode=4,
        targets=[{key: take(delta) for key, delta in target.items()} for target in primitive.targets],
        attributes={key: take(values) for key, values in primitive.attributes.items()},
        extras=extras,
    )


def triangle_count(asset: Asset, force: bool = False) -> int:
    """Triangles :func:`unwrap` will process (for a progress bar's total)."""
    return sum(len(p.triangles()) for mesh in asset.meshes for p in mesh.primitives if force or not p.texcoords)
