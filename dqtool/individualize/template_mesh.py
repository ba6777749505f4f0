"""Implicit body shapes and the watertight triangle meshes made from them (the geometry of the template rigs).

A shape is a list of :class:`Part` pieces combined by smooth unions, each made of groups of primitive shapes: the
signed distances (negative inside, roughly metric) of round cones, flattened round cones, ellipsoids and an
elliptic trunk.
:func:`polygonise` samples the field on a regular grid and extracts the zero level with marching tetrahedra
(:mod:`.isosurface`): the surface is closed and manifold by construction.
:func:`relax` then evens out the triangles (Laplacian steps, each followed by a Newton projection back onto the
level set, so nothing shrinks).

Points are ``(N, 3)`` float64 and fields ``(N,)`` float64 throughout.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .isosurface import marching_tetrahedra

Field = Callable[..., np.ndarray]  # body_field with its parts and cap bound: (points, offsets=None) -> values


# --- primitives ----------------------------------------------------------------------------------------------------


def round_cone(points: np.ndarray, a: np.ndarray, b: np.ndarray, ra: float, rb: float) -> np.ndarray:
    """Signed distance to the round cone (a capsule whose radius goes linearly from ``ra`` at ``a`` to ``rb`` at
    ``b``; exact, after Inigo Quilez's ``sdRoundCone``).  ``points`` ``(N, 3)``, ``a``/``b`` ``(3,)`` ->
    ``(N,)``."""
    ba = b - a
    l2 = float(ba @ ba)
    rr = ra - rb
    a2 = l2 - rr * rr
    pa = points - a
    y = pa @ ba
    z = y - l2
    x2 = np.einsum("ij,ij->i", pa * l2 - y[:, None] * ba, pa * l2 - y[:, None] * ba)
    y2, z2 = y * y * l2, z * z * l2
    k = np.sign(rr) * rr * rr * x2
    beyond_b = np.sign(z) * a2 * z2 > k
    before_a = np.sign(y) * a2 * y2 < k
    side = (np.sqrt(np.maximum(x2 * a2 / l2, 0.0)) + y * rr) / l2 - ra
    return np.where(beyond_b, np.sqrt(x2 + z2) / l2 - rb, np.where(before_a, np.sqrt(x2 + y2) / l2 - ra, side))


def squash(points: np.ndarray, origin: np.ndarray, axis: np.ndarray, factor: float) -> np.ndarray:
    """``points`` with their component along unit ``axis`` (through ``origin``) divided by ``factor``: a shape
    evaluated on the result is ``factor`` times as thick along ``axis``."""
    along = (points - origin) @ axis
    return points + np.outer(along * (1.0 / factor - 1.0), axis)


def ellipsoid(points: np.ndarray, centre: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Approximate signed distance to an axis-aligned ellipsoid (the scaled-sphere bound, exact on a sphere)."""
    scaled = np.linalg.norm((points - centre) / radii, axis=1)
    return (scaled - 1.0) * float(np.min(radii))


def smooth_profile(y: np.ndarray, levels: np.ndarray, values: np.ndarray) -> np.ndarray:
    """C1 interpolation through ``(levels (L,), values (L,))`` (cubic Hermite with centred slopes, zero slope at
    the ends, constant outside): ``(N,)`` -> ``(N,)``."""
    slopes = np.zeros_like(values)
    slopes[1:-1] = (values[2:] - values[:-2]) / (levels[2:] - levels[:-2])
    i = np.clip(np.searchsorted(levels, y) - 1, 0, len(levels) - 2)
    h = levels[i + 1] - levels[i]
    t = np.clip((y - levels[i]) / h, 0.0, 1.0)
    t2, t3 = t * t, t * t * t
    return (
        (2 * t3 - 3 * t2 + 1) * values[i]
        + (t3 - 2 * t2 + t) * h * slopes[i]
        + (-2 * t3 + 3 * t2) * values[i + 1]
        + (t3 - t2) * h * slopes[i + 1]
    )


TRUNK_TABLE_STEP = 5e-4  # m: the trunk's profiles are tabulated this finely (linear in between)


@dataclass(frozen=True)
class Trunk:
    """A vertical trunk of elliptic cross-sections, closed by half-ellipsoid domes.

    Attributes:
        levels: ``(L,)`` increasing heights (y) of the given sections; the first and last are where the domes start.
        half_widths, half_depths: ``(L,)`` semi-axes along x and z there; centres_z: ``(L,)`` section centres in z.
        bottom_dome, top_dome: the domes' heights below the first and above the last level.
    """

    levels: np.ndarray
    half_widths: np.ndarray
    half_depths: np.ndarray
    centres_z: np.ndarray
    bottom_dome: float
    top_dome: float

    @functools.cached_property
    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        """The profiles sampled every TRUNK_TABLE_STEP: heights ``(H,)`` and values ``(3, H)`` (a, b, centre z)."""
        heights = np.arange(self.levels[0], self.levels[-1] + TRUNK_TABLE_STEP, TRUNK_TABLE_STEP)
        columns = (self.half_widths, self.half_depths, self.centres_z)
        return heights, np.stack([smooth_profile(heights, self.levels, c) for c in columns])

    def distance(self, points: np.ndarray) -> np.ndarray:
        y = points[:, 1]
        heights, table = self._table
        a, b, centre = (np.interp(y, heights, row) for row in table)
        z = points[:, 2] - centre
        below = np.maximum(self.levels[0] - y, 0.0) / self.bottom_dome
        above = np.maximum(y - self.levels[-1], 0.0) / self.top_dome
        scaled = np.sqrt((points[:, 0] / a) ** 2 + (z / b) ** 2 + below**2 + above**2)
        return (scaled - 1.0) * np.minimum(a, b)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        width, depth = self.half_widths.max(), self.half_depths.max()
        lo = [-width, self.levels[0] - self.bottom_dome, self.centres_z.min() - depth]
        hi = [width, self.levels[-1] + self.top_dome, self.centres_z.max() + depth]
        return np.array(lo), np.array(hi)


@dataclass(frozen=True)
class Cone:
    """A round cone from ``a`` to ``b`` (radii ``ra``, ``rb``), optionally ``flatness`` times as thick along the
    unit ``thin_axis`` (a hand, a foot)."""

    a: np.ndarray
    b: np.ndarray
    ra: float
    rb: float
    thin_axis: np.ndarray | None = None
    flatness: float = 1.0

    def distance(self, points: np.ndarray) -> np.ndarray:
        if self.thin_axis is None:
            return round_cone(points, self.a, self.b, self.ra, self.rb)
        squashed_b = squash(self.b[None], self.a, self.thin_axis, self.flatness)[0]
        return round_cone(squash(points, self.a, self.thin_axis, self.flatness), self.a, squashed_b, self.ra, self.rb)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        r = max(self.ra, self.rb)
        return np.minimum(self.a, self.b) - r, np.maximum(self.a, self.b) + r


@dataclass(frozen=True)
class Ellipsoid:
    centre: np.ndarray
    radii: np.ndarray

    def distance(self, points: np.ndarray) -> np.ndarray:
        return ellipsoid(points, self.centre, self.radii)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.centre - self.radii, self.centre + self.radii


def cone_chain(points: np.ndarray, radii: Sequence[float], **flattening) -> list[Cone]:
    """Round cones through consecutive ``points`` ``(P, 3)`` with ``radii`` ``(P,)`` (a limb's girth profile)."""
    return [
        Cone(points[i], points[i + 1], float(radii[i]), float(radii[i + 1]), **flattening)
        for i in range(len(points) - 1)
    ]


# --- combining -----------------------------------------------------------------------------------------------------


def smooth_min(a: np.ndarray, b: np.ndarray, blend: float) -> np.ndarray:
    """Polynomial smooth minimum: ``min(a, b)`` where they differ by more than ``blend``, rounded in between (the
    union grows by at most ``blend / 4`` there)."""
    if blend <= 0:
        return np.minimum(a, b)
    h = np.maximum(blend - np.abs(a - b), 0.0) / blend
    return np.minimum(a, b) - h * h * blend / 4.0


@dataclass(frozen=True)
class Part:
    """A piece of the body: ``groups`` of shapes, each group smooth-unioned with ``blend`` (a limb's chain of cones),
    the groups of the piece with ``group_blend`` (0: a hard union, for groups that must not merge, such as the two
    legs), and the piece joined to the pieces before it with ``join``."""

    groups: tuple[tuple, ...]
    blend: float = 0.0
    group_blend: float = 0.0
    join: float = 0.0

    @property
    def largest_blend(self) -> float:
        return max(self.blend, self.group_blend, self.join)


# Cell size of the spatial index that finds the points near a shape's bounds.
INDEX_CELL = 0.05


@dataclass(frozen=True)
class PointIndex:
    """Points bucketed into cubic cells of INDEX_CELL: ``order`` ``(N,)`` sorts them by cell key ``sorted_keys``."""

    order: np.ndarray
    sorted_keys: np.ndarray
    base: np.ndarray
    dims: np.ndarray

    @classmethod
    def build(cls, points: np.ndarray) -> PointIndex:
        cells = np.floor(points / INDEX_CELL).astype(np.int64)
        base = cells.min(axis=0)
        dims = cells.max(axis=0) - base + 1
        keys = np.ravel_multi_index((cells - base).T, dims)
        order = np.argsort(keys, kind="stable")
        return cls(order, keys[order], base, dims)

    def within(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """``(n,)`` int64 indices of the points in the cells the box ``lo``-``hi`` touches (a few outside it)."""
        first = np.floor(lo / INDEX_CELL).astype(np.int64) - self.base
        last = np.floor(hi / INDEX_CELL).astype(np.int64) - self.base
        if np.any(last < 0) or np.any(first >= self.dims):
            return np.zeros(0, dtype=np.int64)
        first, last = np.maximum(first, 0), np.minimum(last, self.dims - 1)
        ranges = np.meshgrid(*(np.arange(a, b + 1) for a, b in zip(first, last)), indexing="ij")
        keys = np.ravel_multi_index([r.ravel() for r in ranges], self.dims)
        starts = np.searchsorted(self.sorted_keys, keys, side="left")
        counts = np.searchsorted(self.sorted_keys, keys, side="right") - starts
        total = int(counts.sum())
        return self.order[np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(total)]


def body_field(parts: Sequence[Part], points: np.ndarray, cap: float, offsets: np.ndarray | None = None) -> np.ndarray:
    """The shape's signed distance at ``points`` ``(N, 3)`` (see :class:`Part`), clamped to ``cap``: ``(N,)``, or
    ``(K, N)`` at ``points + offsets[k]`` for small ``offsets`` ``(K, 3)`` (a finite-difference stencil).

    Each shape is evaluated only on the points within ``cap`` of its bounds; farther points keep the value they had,
    which differs from the union only where every value exceeds ``cap - blend``, far from the surface.  ``cap``
    must exceed every blend.
    """
    stencil = np.zeros((1, 3)) if offsets is None else np.asarray(offsets, dtype=np.float64)
    index = PointIndex.build(points)
    total = np.full((len(stencil), len(points)), cap)
    for part in parts:
        piece = np.full_like(total, cap)
        touched = np.zeros(len(points), dtype=bool)
        for group in part.groups:
            value = np.full_like(total, cap)
            in_group = np.zeros(len(points), dtype=bool)
            for shape in group:
                lo, hi = shape.bounds()
                near = index.within(lo - cap, hi + cap)
                shifted = (points[near][None] + stencil[:, None]).reshape(-1, 3)
                distance = np.minimum(shape.distance(shifted), cap).reshape(len(stencil), -1)
                value[:, near] = smooth_min(value[:, near], distance, part.blend)
                in_group[near] = True
            where = np.flatnonzero(in_group)
            piece[:, where] = smooth_min(piece[:, where], value[:, where], part.group_blend)
            touched |= in_group
        where = np.flatnonzero(touched)
        total[:, where] = smooth_min(total[:, where], piece[:, where], part.join)
    return total[0] if offsets is None else total


def shape_bounds(parts: Sequence[Part]) -> tuple[np.ndarray, np.ndarray]:
    boxes = [shape.bounds() for part in parts for group in part.groups for shape in group]
    return np.min([lo for lo, _ in boxes], axis=0), np.max([hi for _, hi in boxes], axis=0)


# --- the grid ------------------------------------------------------------------------------


def sample_grid(parts: Sequence[Part], spacing: float, padding: float) -> tuple[np.ndarray, np.ndarray]:
    """The field on a regular grid covering the shape: ``(origin (3,), values (nx, ny, nz))``.

    The grid is aligned to multiples of ``spacing`` (so it does not move with rounding of the bounds).  Each shape
    is evaluated only on the grid block within ``padding`` of its bounds; elsewhere its distance counts as
    ``padding`` (more than any blend), which leaves the zero level unchanged.
    """
    lo, hi = shape_bounds(parts)
    first = np.floor((lo - padding) / spacing).astype(np.int64)
    last = np.ceil((hi + padding) / spacing).astype(np.int64)
    origin = first * spacing
    shape = tuple(int(n) for n in last - first + 1)
    values = np.full(shape, padding)
    for part in parts:
        piece = np.full(shape, padding)
        for group in part.groups:
            value = np.full(shape, padding)
            for item in group:
                block, points = _grid_block(item, origin, spacing, shape, padding)
                distance = np.minimum(item.distance(points), padding).reshape(value[block].shape)
                value[block] = smooth_min(value[block], distance, part.blend)
            piece = smooth_min(piece, value, part.group_blend)
        values = smooth_min(values, piece, part.join)
    return origin, values


def _grid_block(shape, origin, spacing, grid_shape, padding) -> tuple[tuple[slice, ...], np.ndarray]:
    lo, hi = shape.bounds()
    start = np.clip(np.floor((lo - padding - origin) / spacing).astype(np.int64), 0, None)
    stop = np.minimum(np.ceil((hi + padding - origin) / spacing).astype(np.int64) + 1, grid_shape)
    axes = [origin[d] + spacing * np.arange(start[d], stop[d]) for d in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return tuple(slice(int(a), int(b)) for a, b in zip(start, stop)), points


# --- from field to finished mesh -----------------------------------------------------------------------------------


def polygonise(
    parts: Sequence[Part], spacing: float, relax_steps: int = 2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A closed, outward, evenly triangulated mesh of the shape's surface.

    Args:
        parts: the shape.
        spacing: grid step (the edge length of the result is about this).
        relax_steps: smoothing + projection rounds (:func:`relax`).

    Returns:
        positions ``(V, 3)`` float64 on the surface, unit outward normals ``(V, 3)`` float64 (the field gradient)
        and triangles ``(T, 3)`` int64.
    """
    blend = max(p.largest_blend for p in parts)
    origin, values = sample_grid(parts, spacing, 3.0 * spacing + blend)
    positions, triangles = marching_tetrahedra(origin, spacing, values)
    # Relaxed vertices stay within a grid step of the surface, where no shape farther than this can matter.
    field = functools.partial(body_field, parts, cap=1.5 * spacing + blend)
    positions, normals = relax(field, positions, triangles, relax_steps, spacing)
    return positions, normals, triangles


def mesh_edges(triangles: np.ndarray) -> np.ndarray:
    """``(E, 2)`` int64 unique undirected edges of ``(T, 3)`` triangles."""
    pairs = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    span = int(triangles.max()) + 1
    keys = np.unique(pairs[:, 0] * span + pairs[:, 1])
    return np.stack([keys // span, keys % span], axis=1)


def relax(
    field: Field, positions: np.ndarray, triangles: np.ndarray, steps: int, spacing: float, rate: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """Move each vertex ``rate`` of the way to the mean of its neighbours, then back onto the surface by a Newton
    step along the field gradient; ``steps`` times, then one more Newton step.  Marching tetrahedra leaves slivers
    where the surface passes near grid points; this spreads them out without changing the shape.

    Returns:
        positions ``(V, 3)`` float64 and unit normals ``(V, 3)``: the field gradient of the last step (taken within
        the last step's tiny move of the surface).
    """
    edges = mesh_edges(triangles)
    ends = np.concatenate([edges, edges[:, ::-1]])
    degree = np.bincount(ends[:, 0], minlength=len(positions)).astype(np.float64)
    for _ in range(steps):
        mean = (
            np.stack(
                [np.bincount(ends[:, 0], weights=positions[ends[:, 1], d], minlength=len(positions)) for d in range(3)],
                axis=1,
            )
            / degree[:, None]
        )
        positions, _ = project(field, positions + rate * (mean - positions), spacing)
    positions, gradient = project(field, positions, spacing)
    return positions, gradient / np.maximum(np.linalg.norm(gradient, axis=1, keepdims=True), 1e-300)


def field_gradient(field: Field, points: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """The field ``(N,)`` at ``points`` ``(N, 3)`` and its forward-difference gradient ``(N, 3)``."""
    values = field(points, offsets=np.vstack([np.zeros(3), np.eye(3) * step]))
    return values[0], (values[1:] - values[0]).T / step


def project(field: Field, points: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """One Newton step of each point towards the zero level, ``p - f ∇f / |∇f|²`` (at most a grid step): the new
    points ``(N, 3)`` and the gradient ``(N, 3)`` at the old ones."""
    value, gradient = field_gradient(field, points, 1e-4 * spacing)
    move = -value[:, None] * gradient / np.maximum(np.einsum("ij,ij->i", gradient, gradient), 1e-12)[:, None]
    length = np.linalg.norm(move, axis=1, keepdims=True)
    return points + move * np.minimum(1.0, spacing / np.maximum(length, 1e-300)), gradient


def front_projection(points: np.ndarray) -> np.ndarray:
    """``(N, 2)`` texture coordinates in [0, 1]: x and y over the bounding box, seen from the front (+z), v
    downward as glTF images are."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    size = np.maximum(hi - lo, 1e-12)
    return np.stack([(points[:, 0] - lo[0]) / size[0], (hi[1] - points[:, 1]) / size[1]], axis=1)
