"""Measure a rig as a profile defines its measurements, in millimetres (``dqtool measure``).

All measurements are taken on the rest pose (the nodes' own transforms, no animation), in world space:

- a length is the distance between the two joint centres;
- a girth is :func:`dqtool.individualize.sections.girth` of the rest-pose skinned mesh (every skinned primitive,
  linearly skinned with the rest-pose matrices, so a bind pose that differs from the rest pose is measured as
  posed) in the plane perpendicular to the bone at ``at`` along it;
- a height is the mesh's extent along the world up axis (glTF: +y; USD: the stage's up axis);
- an extent is the spread, along the bone (on the floor with ``horizontal``), of the vertices whose top-weighted
  joint is the bone's ``from`` joint or below it.

Asset units: glTF is in metres; USD in the stage's ``metersPerUnit``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import animation as anim
from ..errors import InputError, InputErrors
from ..model import Asset
from ..skinning.pipeline import joint_transforms, rest_positions, skinned_primitives
from .kinds import kind_of
from .profiles import Definition, Profile, Site, close_joint_names, joint_lookup, profile_lookup

UP_AXES = {"+y": np.array([0.0, 1.0, 0.0]), "+z": np.array([0.0, 0.0, 1.0])}


@dataclass
class RestGeometry:
    """What every measurement reads: rest-pose joint centres and the rest-pose skinned mesh.

    Attributes:
        node_positions: ``(Nn, 3)`` float64 rest world position of every node.
        points: ``(N, 3)`` float64 rest-pose world positions of every skinned vertex.
        triangles: ``(T, 3)`` int64 indices into ``points``.
        mm_per_unit: millimetres per asset unit.
        up: ``(3,)`` float64 world up axis.
        lookup: profile joint name -> node index.
        top_nodes: ``(N,)`` int64 node of each vertex's top-weighted joint.
        parents: ``(Nn,)`` int64 node parents.
        kept: ``(N,)`` int64 which of the asset's skinned vertices (concatenated) each point is: the weld, which
            an asset with the same topology (a fitted copy) can reuse.
    """

    node_positions: np.ndarray
    points: np.ndarray
    triangles: np.ndarray
    mm_per_unit: float
    up: np.ndarray
    lookup: dict[str, int] = field(default_factory=dict)
    top_nodes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    parents: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    kept: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


@dataclass
class Measured:
    """One measurement of one side.

    Attributes:
        name, side, kind: as in the profile (side ``both`` for an unsided definition).
        value_mm: the value in millimetres.
        joints: the joints it reads (profile names).
        note: "" or how the value was found when not as defined (a girth round the nearest loop).
    """

    name: str
    side: str
    kind: str
    value_mm: float
    joints: tuple[str, ...]
    note: str = ""


def asset_units_mm(asset: Asset) -> float:
    """Millimetres per unit of the asset's world space."""
    if asset.source_format == "usd":
        return 1000.0 * float(asset.passthrough.get("usd", {}).get("metersPerUnit", 0.01))
    return 1000.0


def asset_up(asset: Asset, profile: Profile | None = None) -> np.ndarray:
    """The world up axis: the profile's ``up`` if it sets one, else a USD stage's upAxis, else +y (glTF)."""
    if profile is not None and profile.up:
        return UP_AXES[profile.up]
    if asset.source_format == "usd" and str(asset.passthrough.get("usd", {}).get("upAxis", "Y")).upper() == "Z":
        return UP_AXES["+z"]
    return UP_AXES["+y"]


def rest_geometry(
    asset: Asset, profile: Profile | None = None, same_topology: RestGeometry | None = None
) -> RestGeometry:
    """The rest-pose geometry of ``asset`` (welded as ``same_topology`` was, when given: a fitted copy of the
    asset that geometry came from).

    Raises:
        InputError: the asset has no skinned mesh.
    """
    world = anim.global_matrices(asset, None, np.zeros(1))
    points, triangles, top_nodes, offset = [], [], [], 0
    for instance, _, primitive in skinned_primitives(asset):
        rest_skin, _ = (m[0] for m in joint_transforms(asset, instance.skin, world))
        points.append(rest_positions(primitive, rest_skin))
        triangles.append(primitive.triangles() + offset)
        top = np.take_along_axis(primitive.joints, np.argmax(primitive.weights, axis=1)[:, None], axis=1)[:, 0]
        top_nodes.append(np.asarray(asset.skins[instance.skin].joints, dtype=np.int64)[top])
        offset += primitive.vertex_count
    if not points:
        raise InputError("the asset has no skinned mesh to measure", asset.source_path)
    if same_topology is not None:
        first, faces = same_topology.kept, same_topology.triangles
    else:
        first, faces = weld(np.concatenate(points), np.concatenate(triangles))
    return RestGeometry(
        node_positions=world[0, :, :3, 3].copy(),
        points=np.concatenate(points)[first],
        triangles=faces,
        mm_per_unit=asset_units_mm(asset),
        up=asset_up(asset, profile),
        lookup=profile_lookup(profile, asset) if profile else joint_lookup(asset),
        top_nodes=np.concatenate(top_nodes)[first],
        parents=np.asarray(asset.nodes.parents, dtype=np.int64),
        kept=first,
    )


def weld(points: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices at the same place (to 1e-6 of the extent), so that a mesh split at UV or normal seams, or
    flat-shaded with three vertices per triangle, still cuts into closed loops.

    Returns:
        ``(first (M,) int64, triangles (T, 3) int64)``: the vertex kept for each place, and the triangles
        indexing the kept vertices.
    """
    low = points.min(axis=0) if len(points) else np.zeros(3)
    extent = float(np.ptp(points, axis=0).max()) if len(points) else 0.0
    step = extent * 1e-6 if extent > 0 else 1.0
    cells = np.round((points - low) / step).astype(np.int64)  # each axis below 2^20 + 1
    keys = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    return first, inverse.reshape(-1)[triangles]


def joint_position(geometry: RestGeometry, name: str) -> np.ndarray:
    return geometry.node_positions[geometry.lookup[name]]


def measure_site(geometry: RestGeometry, kind: str, site: Site) -> tuple[float, str]:
    """``(value_mm, note)`` of one side of one definition, measured as its kind (:mod:`.kinds`) defines.

    Raises:
        KeyError: ``kind`` is not registered.
    """
    return kind_of(kind).measure(geometry, site)


def check_joints(profile: Profile, asset: Asset, names: list[str] | None = None) -> list[str]:
    """One problem line per profile joint (of the named definitions, or all) that the asset lacks."""
    lookup = profile_lookup(profile, asset)
    problems = []
    for name in names if names is not None else list(profile.definitions):
        definition = profile.definitions[name]
        for joint in sorted({j for s in definition.sites for j in s.joints}):
            if joint not in lookup:
                close = close_joint_names(joint, asset, profile.joint_prefixes)
                hint = f"; close matches: {', '.join(close)}" if close else ""
                problems.append(f"profile {profile.name!r} measurement {name}: the rig has no joint {joint!r}{hint}")
    return problems


def measurable(profile: Profile, asset: Asset) -> list[str]:
    """The profile's measurement names whose joints the asset has."""
    lookup = profile_lookup(profile, asset)
    return [n for n, d in profile.definitions.items() if all(j in lookup for s in d.sites for j in s.joints)]


def measure(
    asset: Asset, profile: Profile, names: list[str] | None = None, geometry: RestGeometry | None = None
) -> list[Measured]:
    """Every measurement of ``profile`` (or the named ones) on ``asset``, one per side, in profile order.

    Raises:
        InputErrors: a named measurement's joints are missing from the asset (one line each).
    """
    names = measurable(profile, asset) if names is None else names
    problems = check_joints(profile, asset, names)
    if problems:
        raise InputErrors([f"{asset.source_path or 'asset'}: {p}" for p in problems])
    geometry = geometry or rest_geometry(asset, profile)
    return [m for name in names for m in measure_definition(geometry, profile.definitions[name])]


def measure_definition(geometry: RestGeometry, definition: Definition) -> list[Measured]:
    out = []
    for site in definition.sites:
        value, note = measure_site(geometry, definition.kind, site)
        out.append(Measured(definition.name, site.side, definition.kind, value, site.joints, note))
    return out
