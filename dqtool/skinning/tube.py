"""DQS pulled onto the tube of each vertex's bones, with the volume restored (method ``dqs-tube``);
docs/compensation-beyond.md ("dqs-tube") has the derivation and the measurements.

``dqs-bc`` adds an offset fitted to the bulge of two bones; ``dqs-tube`` instead asks where the surface should
be. Every vertex keeps, in the pose, the distance to its bones that it had at rest, the bones being all of its
influences (siblings, a parent with two children, three bones at once):

1. **Tube distance.** Each influence slot ``s`` of vertex ``i`` owns one bone segment: of the slot joint's
   segments (one to each child; a leaf's along its limb axis), the one nearest the vertex at rest.  With ``d_s``
   the distance to that segment posed, the tube distance is ``φ = min_s (d_s + π_s)``, where the penalty
   ``π_s = P r_i (1 - w_s / (ω w_max))²`` (clipped at 0; ``ω`` = :data:`WEIGHT_FLOOR`, ``P`` =
   :data:`FLOOR_PENALTY`, ``r_i`` the vertex's rest distance to its nearest slot segment) lets a bone with a
   vanishing weight count only where it is far nearer than the others, so the field is continuous as a weight
   goes to zero.  Zero-weight slots do not count.
2. **Projection.** The target is the same ``φ`` of the rest mesh on the rest skeleton, ``t_i``.  Starting from
   DQS, :data:`ITERATIONS` Newton steps along the soft direction ``g = Σ β_s u_s`` (``u_s`` the unit vector from
   slot ``s``'s nearest point, ``β`` a softmax of ``-(d_s + π_s - φ) / (κ r_i)``, ``κ`` = ``softness``) move
   ``v`` by ``(t - φ) g |g| / max(|g|², ½)`` (``|g|²`` stands for the slope ``g · ∇φ``, continuously): at a
   crease, where two bones' directions cancel, ``|g|`` is small and the step with it, so the two sides meet in a
   rounded crease instead of folding through each other.
3. **Relaxation** (meshes with triangles, ``relax`` then ``tension`` rounds): the projection leaves the surface
   where it should be but its vertices bunched where DQS squeezed them and where it folds into a crease (the seam
   figure).  A smoothing round moves every blended vertex's displacement from DQS :data:`RELAX_STEP` of the way
   toward the mean of its edge neighbours' displacements; a tension round then moves it :data:`TENSION_STEP` of
   the mean pull ``e (|e| - L) / |e|`` of its stretched edges (``L`` the rest length; compressed edges do not
   push, which would fold the surface at the crease).  Both move within the plane across ``g`` (so the distance to
   the bones is kept to first order); every :data:`RELAX_REFRESH` rounds ``g`` is taken again and the vertices
   take one Newton step back onto the tube, and a last projection ends the work.
4. **Volume** (closed meshes only).  The signed volume ``V(α)`` of ``v + α b_i |g|² r_i g`` (``b_i =
   clip(10 (1 - w_max), 0, 1)``, zero on rigidly bound vertices) is solved for ``V(α) = V_rest`` by Newton's method
   per frame, ``α`` clipped to ``[-VOLUME_INWARD, swell]``: the blended band grows by at most ``swell`` joint radii
   (the bulge it may give back) or shrinks, where DQS added volume, by at most ``VOLUME_INWARD``.

At rest every step is the identity (``φ = t``, ``V = V_rest``); a rigid motion of the whole skeleton changes
nothing; ``strength = 0`` is plain :func:`dqs`.  Normals and tangents are DQS's.  Everything is vectorised over
frames and vertices; Python loops run over influence slots, a joint's children, frame chunks, Newton steps and
relaxation rounds only.  From :data:`KERNEL_VERTEX_FRAMES` on, the tube distance, the Newton steps and the
relaxation rounds run on compiled kernels (:mod:`dqtool.skinning.tube_kernels`) that agree with the numpy path to
rounding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import UsageError
from . import accel
from .base import Deformed, Param, SkinningJob, check_options, job_influences
from .compensation import COMPENSATION_PARAMS, check_rig, resolved_axis
from .dqs import dqs
from .limbs import check_axis, parse_axis
from .radii import bone_segments

SOFTNESS = 0.1
"""Width of the soft direction's blend, in joint radii (``κ``)."""
WEIGHT_FLOOR = 0.05
"""Below this share of the vertex's top weight, a bone's segment is penalised (``ω``)..."""
FLOOR_PENALTY = 2.0
"""... by up to this many joint radii (``P``, reached at weight 0)."""
ITERATIONS = 3
"""Newton steps of the projection (the volume solve takes as many)."""
SWELL = 0.009
"""Default outward budget of the volume step, in joint radii: the bulge it may give back (under the bent
cylinder's 0.01 r target by a margin for what the projection leaves)."""
BAND_SHARPNESS = 10.0
"""The volume step's profile ``b = clip(BAND_SHARPNESS (1 - w_max), 0, 1)``: 1 wherever the top weight is below
0.9, falling to 0 on rigidly bound vertices (a wide band adds volume for the least bulge)."""
VOLUME_INWARD = 0.25
"""Largest inward move of the volume step, in joint radii."""
TINY = 1e-300
VERTEX_FRAMES_PER_CHUNK = 1 << 19
"""Vertex-frames worked on at once (bounds the ``(F, N, K, 3)`` temporaries)."""
RELAX = 40
"""Default rounds of tangential relaxation."""
RELAX_STEP = 0.9
"""Share of the way toward the neighbours' mean displacement one relaxation round moves."""
RELAX_REFRESH = 4
"""Relaxation rounds between two evaluations of the tube direction (each with a Newton step back toward the
tube)."""
TENSION = 40
"""Default rounds of tension after the smoothing rounds: stretched edges pull their ends together."""
TENSION_STEP = 0.9
"""Share of the mean pull of its stretched edges one tension round moves a vertex."""
KERNEL_VERTEX_FRAMES = 20_000
"""From this many vertex-frames a job runs on the compiled kernels (:mod:`dqtool.skinning.tube_kernels`): numpy
takes about 0.1 s per frame of 5,000 vertices here, so loading the kernels (under a second) pays back soon."""


@dataclass
class TubeRig:
    """What ``dqs-tube`` derives from the rest pose of one primitive (kept in ``job.cache``).

    Attributes:
        weights: ``(N, K)`` float64 weights; segment: ``(N, K)`` int64 each slot's segment.
        owners: ``(S,)`` int64 joint each segment starts at; child: ``(S,)`` its end joint, -1 for a leaf's;
            leaf_end: ``(S, 3)`` a leaf segment's end in its joint's frame (0 for the others).
        penalty: ``(N, K)`` float64 ``π`` (inf for zero-weight slots); radius: ``(N,)`` rest distance ``r``;
            softness: ``(N,)`` ``κ r``; target: ``(N,)`` the rest tube distance ``t``.
        band: ``(N,)`` float64 ``b r``, the volume step's profile.
        rest: ``(N, 3)`` rest world positions.
        mesh: the relaxation and volume data, or None without triangles; closed: the triangles close (the volume
            step needs it); rest_volume: the rest signed volume when they do.
        compiled: run the inner loops on the compiled kernels (decided per call, :func:`dqs_tube`).
    """

    weights: np.ndarray
    segment: np.ndarray
    owners: np.ndarray
    child: np.ndarray
    leaf_end: np.ndarray
    penalty: np.ndarray
    radius: np.ndarray
    softness: np.ndarray
    target: np.ndarray
    band: np.ndarray
    rest: np.ndarray
    mesh: MeshSums | None
    closed: bool = False
    rest_volume: float = 0.0
    compiled: bool = False


class MeshSums:
    """Per-vertex sums over a triangle mesh's edges (sorted once), and its signed volume.

    Args:
        triangles: ``(T, 3)`` int64; rest: ``(N, 3)`` float64 rest positions (the edges' rest lengths).
    """

    def __init__(self, triangles: np.ndarray, rest: np.ndarray):
        vertex_count = len(rest)
        self.triangles = triangles
        self.vertex_count = vertex_count
        edges = np.unique(
            np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), 1), axis=0
        )
        ends = np.concatenate([edges, edges[:, ::-1]])
        order = np.argsort(ends[:, 0], kind="stable")
        self.neighbour = ends[order, 1]
        self.edge_vertices, self.edge_starts = np.unique(ends[order, 0], return_index=True)
        self.degree = np.bincount(ends[:, 0], minlength=vertex_count).astype(np.float64)
        self.offsets = np.concatenate([[0], np.cumsum(self.degree.astype(np.int64))])  # CSR rows of neighbour
        self.edges = edges
        self.edge_rest_length = np.linalg.norm(rest[edges[:, 1]] - rest[edges[:, 0]], axis=1)
        # entry k of neighbour is edge order[k] (reversed from E on): the kernels' rest lengths, per entry
        self.rest_length = np.concatenate([self.edge_rest_length, self.edge_rest_length])[order]

    def volume_polynomial(self, x: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """``(F, 4)`` coefficients ``c_k`` of the signed volume of ``x + α direction`` (both ``(F, N, 3)``), a
        cubic in ``α``: ``V(α) = Σ_k c_k α^k``.  Each triangle's ``a · (b × c) / 6`` expands by the corners'
        directions ``A, B, C`` into ``a·(b×c)``, then ``A·(b×c) + a·(B×c) + a·(b×C)``, ``A·(B×c) + A·(b×C) +
        a·(B×C)`` and ``A·(B×C)``."""
        t = self.triangles
        a, b, c = (x[:, t[:, k]] for k in range(3))
        da, db, dc = (direction[:, t[:, k]] for k in range(3))
        bc, bC, Bc, BC = np.cross(b, c), np.cross(b, dc), np.cross(db, c), np.cross(db, dc)

        def total(p, q):
            return np.einsum("fti,fti->f", p, q)

        return (
            np.stack(
                [
                    total(a, bc),
                    total(da, bc) + total(a, Bc + bC),
                    total(da, Bc + bC) + total(a, BC),
                    total(da, BC),
                ],
                axis=1,
            )
            / 6.0
        )

    def volume(self, x: np.ndarray) -> np.ndarray:
        """``(F, N, 3)`` -> ``(F,)`` signed volume."""
        t = self.triangles
        return np.einsum("fti,fti->f", x[:, t[:, 0]], np.cross(x[:, t[:, 1]], x[:, t[:, 2]])) / 6.0

    def neighbour_mean(self, rows: np.ndarray) -> np.ndarray:
        """``(N, F, 3)`` vertex-major -> ``(N, F, 3)`` mean over each vertex's edge neighbours (its own value
        without any)."""
        out = rows.copy()
        sums = np.add.reduceat(rows[self.neighbour], self.edge_starts, axis=0)
        out[self.edge_vertices] = sums / self.degree[self.edge_vertices][:, None, None]
        return out

    def tension(self, rows: np.ndarray) -> np.ndarray:
        """``(N, F, 3)`` vertex-major positions -> ``(N, F, 3)`` mean pull of each vertex's stretched edges: over
        its edges, ``e (|e| - L) / |e|`` where ``|e| > L`` (``e`` toward the neighbour, ``L`` its rest length),
        else 0; divided by the vertex's edge count (0 without edges)."""
        edge = rows[self.edges[:, 1]] - rows[self.edges[:, 0]]  # each edge once, then signed per end
        length = np.sqrt(np.einsum("efa,efa->ef", edge, edge))
        stretch = np.maximum(length - self.edge_rest_length[:, None], 0.0) / np.maximum(length, TINY)
        columns = (edge * stretch[..., None]).reshape(len(edge), -1).T.copy()  # (F * 3, E)
        count = len(rows)
        sums = [np.bincount(self.edges[:, 0], c, count) - np.bincount(self.edges[:, 1], c, count) for c in columns]
        return (np.stack(sums, axis=1) / np.maximum(self.degree, 1.0)[:, None]).reshape(rows.shape)


def swapped(a: np.ndarray) -> np.ndarray:
    """``(A, B, 3)`` -> contiguous ``(B, A, 3)``: frame-major arrays to vertex-major and back (numpy gathers and
    sums whole rows of the vertex-major layout fast)."""
    return np.ascontiguousarray(a.transpose(1, 0, 2))


def closed(triangles: np.ndarray, vertex_count: int) -> bool:
    """True when every directed edge occurs once and its reverse once (the signed volume is defined)."""
    if not len(triangles) or triangles.min() < 0 or triangles.max() >= vertex_count:
        return False
    heads, tails = triangles.reshape(-1), triangles[:, [1, 2, 0]].reshape(-1)
    forward, backward = heads * vertex_count + tails, tails * vertex_count + heads
    unique = np.unique(forward)
    return len(unique) == len(forward) and np.array_equal(unique, np.unique(backward))


def nearest_on_segments(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Nearest point of each point's own segment; all ``(..., 3)`` float64, broadcast together."""
    span = ends - starts
    length_sq = np.einsum("...a,...a->...", span, span)
    along = np.einsum("...a,...a->...", points - starts, span) / np.where(length_sq > 0, length_sq, 1.0)
    return starts + np.clip(along, 0.0, 1.0)[..., None] * span


def segment_children(owners: np.ndarray, ends: np.ndarray, parents: np.ndarray, heads: np.ndarray) -> np.ndarray:
    """``(S,)`` int64 the child joint each segment of :func:`dqtool.skinning.radii.bone_segments` ends at, -1 for a
    leaf's segment (matched by the child's rest position; loops over joints)."""
    child = np.full(len(owners), -1, dtype=np.int64)
    for s, owner in enumerate(owners):
        children = np.flatnonzero(parents == owner)
        if len(children):
            child[s] = children[np.argmin(np.linalg.norm(heads[children] - ends[s], axis=1))]
    return child


def slot_segments(rest: np.ndarray, joints: np.ndarray, owners: np.ndarray, starts, ends) -> np.ndarray:
    """``(N, K)`` int64: per influence slot, the slot joint's segment nearest the rest vertex (0 when the joint
    owns none, a zero-length segment at the joint is then used: see :func:`posed_segments`)."""
    order = np.argsort(owners, kind="stable")
    counts = np.bincount(owners, minlength=int(joints.max(initial=0)) + 1)
    counts = np.pad(counts, (0, max(0, int(joints.max(initial=0)) + 1 - len(counts))))
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    table = np.full((len(counts), max(1, int(counts.max(initial=0)))), -1, dtype=np.int64)
    table[owners[order], np.arange(len(order)) - first[owners[order]]] = order
    segment = np.zeros(joints.shape, dtype=np.int64)
    for s in range(joints.shape[1]):
        best = np.full(len(rest), np.inf)
        for m in range(table.shape[1]):
            candidate = table[np.minimum(joints[:, s], len(table) - 1), m]
            usable = (candidate >= 0) & (joints[:, s] < len(table))
            safe = np.where(usable, candidate, 0)
            distance = np.linalg.norm(rest - nearest_on_segments(rest, starts[safe], ends[safe]), axis=1)
            better = usable & (distance < best)
            segment[better, s] = safe[better]
            best[better] = distance[better]
    return segment


def posed_segments(joint_globals: np.ndarray, rig: TubeRig) -> tuple[np.ndarray, np.ndarray]:
    """``(F, J, 4, 4)`` joint world transforms -> segment (starts, ends), each ``(F, S, 3)`` float64."""
    owner = np.asarray(joint_globals, dtype=np.float64)[:, rig.owners]
    starts = owner[..., :3, 3]
    leaf = np.einsum("fsab,sb->fsa", owner[..., :3, :3], rig.leaf_end) + starts
    child_heads = np.asarray(joint_globals, dtype=np.float64)[:, np.maximum(rig.child, 0)][..., :3, 3]
    return starts, np.where((rig.child >= 0)[None, :, None], child_heads, leaf)


def tube_field(x: np.ndarray, starts: np.ndarray, ends: np.ndarray, rig: TubeRig, rows=slice(None)):
    """The tube distance of points and its soft direction.

    Args:
        x: ``(F, n, 3)`` points (the vertices ``rows``); starts, ends: ``(F, S, 3)`` posed segments.

    Returns:
        (``φ`` ``(F, n)``, soft direction ``g`` ``(F, n, 3)``, its length at most 1).
    """
    segment, penalty = rig.segment[rows], rig.penalty[rows]
    if rig.compiled:
        return compiled_field(x, starts, ends, segment, penalty, rig.softness[rows])
    distance, units = [], []
    for s in range(segment.shape[1]):
        offset = x - nearest_on_segments(x, starts[:, segment[:, s]], ends[:, segment[:, s]])
        length = np.linalg.norm(offset, axis=-1)
        distance.append(length + penalty[None, :, s])
        units.append(offset / np.maximum(length, TINY)[..., None])
    distance, units = np.stack(distance, -1), np.stack(units, -2)  # (F, n, K), (F, n, K, 3)
    phi = distance.min(axis=-1)
    finite = np.where(np.isfinite(phi), phi, 0.0)  # a vertex without weights has no bone: no direction
    share = np.exp(-(distance - finite[..., None]) / rig.softness[rows][None, :, None])
    soft = np.einsum("fnk,fnka->fna", share / np.maximum(share.sum(axis=-1, keepdims=True), TINY), units)
    return phi, soft


def compiled_field(x, starts, ends, segment, penalty, softness):
    """:func:`tube_field` on the compiled kernel (the same arguments, its rows already taken)."""
    from . import tube_kernels

    kernels = accel.kernels()
    phi = np.empty(x.shape[:2])
    soft = np.empty(x.shape)
    kernels.run(
        tube_kernels.tube_field_kernel,
        x.shape[1],
        np.ascontiguousarray(x, dtype=np.float64),
        np.ascontiguousarray(starts),
        np.ascontiguousarray(ends),
        np.ascontiguousarray(segment),
        np.ascontiguousarray(penalty),
        np.ascontiguousarray(softness),
        phi,
        soft,
    )
    return phi, soft


def tube_rig(job: SkinningJob, axis: str, softness: float) -> TubeRig:
    """The job's :class:`TubeRig`, from ``job.cache`` when an earlier frame batch made it."""
    key = ("dqs-tube rig", axis, softness)
    if key not in job.cache:
        job.cache[key] = build_rig(job, axis, softness)
    return job.cache[key]


def rest_world_positions(job: SkinningJob, weights: np.ndarray) -> np.ndarray:
    """``(N, 3)`` rest-pose world positions (divided by the weight sum, as DQS normalises its blend); without
    them, the (first frame's) positions."""
    if job.rest_positions is None:
        positions = np.asarray(job.positions, dtype=np.float64)
        return positions[0] if positions.ndim == 3 else positions
    total = weights.sum(axis=1)
    return np.asarray(job.rest_positions, dtype=np.float64) / np.where(total > 0, total, 1.0)[:, None]


def build_rig(job: SkinningJob, axis: str, softness: float) -> TubeRig:
    """:class:`TubeRig` of a job (see the module docstring for each quantity)."""
    joints, weights = job_influences(job)
    rest = rest_world_positions(job, weights)
    rest_globals = np.asarray(job.rest_globals, dtype=np.float64)
    parents = np.asarray(job.joint_parents, dtype=np.int64)
    starts, ends, owners = bone_segments(rest, joints, weights, rest_globals, parents, axis)
    child = segment_children(owners, ends, parents, rest_globals[:, :3, 3])
    leaf_end = np.zeros((len(owners), 3))
    leaf = child < 0
    if leaf.any():
        stretch = np.linalg.norm(rest_globals[owners[leaf], :3, :3] @ parse_axis(axis), axis=1)
        length = np.linalg.norm(ends[leaf] - starts[leaf], axis=1)
        leaf_end[leaf] = (
            parse_axis(axis) * np.where(stretch > 0, length / np.where(stretch > 0, stretch, 1), 0)[:, None]
        )
    segment = slot_segments(rest, joints, owners, starts, ends)
    top = weights.max(axis=1, keepdims=True)
    share = weights / np.where(top > 0, top, 1.0)
    rig = TubeRig(
        weights=weights,
        segment=segment,
        owners=owners,
        child=child,
        leaf_end=leaf_end,
        penalty=np.zeros(weights.shape),
        radius=np.zeros(len(rest)),
        softness=np.ones(len(rest)),
        target=np.zeros(len(rest)),
        band=np.zeros(len(rest)),
        rest=rest,
        mesh=None,
    )
    rest_starts, rest_ends = posed_segments(rest_globals[None], rig)
    distance = np.stack(
        [
            np.linalg.norm(
                rest - nearest_on_segments(rest, rest_starts[0, segment[:, s]], rest_ends[0, segment[:, s]]), axis=1
            )
            for s in range(segment.shape[1])
        ],
        axis=1,
    )
    rig.radius = np.where(weights != 0, distance, np.inf).min(axis=1, initial=np.inf)
    rig.radius = np.where(np.isfinite(rig.radius), rig.radius, 0.0)
    scale = np.maximum(rig.radius, TINY)
    rig.softness = softness * scale
    floor = np.clip(1.0 - share / WEIGHT_FLOOR, 0.0, 1.0) ** 2
    rig.penalty = np.where(weights != 0, FLOOR_PENALTY * scale[:, None] * floor, np.inf)
    rig.target = tube_field(rest[None], rest_starts, rest_ends, rig)[0][0]
    rig.band = np.clip(BAND_SHARPNESS * (1.0 - top[:, 0]), 0.0, 1.0) * rig.radius
    triangles = np.asarray(job.triangles, dtype=np.int64).reshape(-1, 3)
    if len(triangles) and triangles.min() >= 0 and triangles.max() < len(rest):
        rig.mesh = MeshSums(triangles, rest)
        rig.closed = closed(triangles, len(rest))
        rig.rest_volume = float(rig.mesh.volume(rest[None])[0]) if rig.closed else 0.0
    return rig


def project(x: np.ndarray, starts: np.ndarray, ends: np.ndarray, rig: TubeRig, moving: np.ndarray) -> np.ndarray:
    """``(F, N, 3)`` positions with the ``moving`` vertices moved onto the tube (:data:`ITERATIONS` damped Newton
    steps; ``starts``, ``ends`` ``(F, S, 3)``)."""
    if rig.compiled:
        out, base = x.copy(), np.zeros_like(x)
        for _ in range(ITERATIONS):
            newton_compiled(base, out, starts, ends, rig, moving)
        return out
    out = x.copy()
    p = out[:, moving]
    for _ in range(ITERATIONS):
        p = p + newton_step(*tube_field(p, starts, ends, rig, moving), rig.target[moving])
    out[:, moving] = p
    return out


def newton_compiled(base, x, starts, ends, rig: TubeRig, moving: np.ndarray) -> np.ndarray:
    """One :func:`newton_step` of the points ``base + x`` (both ``(F, N, 3)``) on the compiled kernel, ``x``
    updated in place for the ``moving`` rows; returns ``(F, M, 3)`` the soft direction before the step."""
    from . import tube_kernels

    soft = np.empty((len(x), len(moving), 3))
    accel.kernels().run(
        tube_kernels.newton_kernel,
        len(moving),
        base,
        x,
        moving,
        np.ascontiguousarray(starts),
        np.ascontiguousarray(ends),
        rig.segment,
        rig.penalty,
        rig.softness,
        rig.target,
        soft,
    )
    return soft


def newton_step(phi: np.ndarray, soft: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``(F, n, 3)`` one damped Newton step toward ``φ = t`` along the soft direction: ``(t − φ) |g| g /
    max(|g|², ½)``, from ``φ`` ``(F, n)``, ``g`` ``(F, n, 3)`` and ``t`` ``(n,)``."""
    along = np.maximum(np.einsum("fna,fna->fn", soft, soft), 0.5)
    return ((target - phi) * np.linalg.norm(soft, axis=-1) / along)[..., None] * soft


def relax(x, skinned, starts, ends, rig: TubeRig, moving: np.ndarray, rounds: int, tension: int) -> np.ndarray:
    """``rounds`` of tangential smoothing, then ``tension`` rounds of tangential tension; ``(F, N, 3)`` in and out.

    A smoothing round moves each moving vertex's displacement from DQS :data:`RELAX_STEP` of the way toward its
    edge neighbours' mean; a tension round moves the vertex :data:`TENSION_STEP` of the mean pull of its stretched
    edges (:meth:`MeshSums.tension`).  Both stay within the plane across the tube direction, so that the distance
    to the bones is kept to first order; every :data:`RELAX_REFRESH` rounds the direction is taken again and the
    vertices take one Newton step back toward the tube (:func:`project` ends the work).  Smoothing spreads the
    displacement the projection made; tension then shortens the edges left stretched where the surface turns,
    pulling the vertices bunched at a crease apart.  Compressed edges do not push: pushed apart, the surface
    buckles and folds at the crease.  The numpy rounds work on vertex-major arrays (:func:`swapped`).
    """
    if rig.compiled:
        return relax_on_kernels(x, skinned, starts, ends, rig, moving, rounds, tension)
    base, delta = swapped(skinned), swapped(x - skinned)  # (N, F, 3)
    for done in range(rounds + tension):
        if done % RELAX_REFRESH == 0:
            phi, soft = tube_field(swapped(base[moving] + delta[moving]), starts, ends, rig, moving)
            if done:
                delta[moving] += swapped(newton_step(phi, soft, rig.target[moving]))
            normal = swapped(soft / np.maximum(np.linalg.norm(soft, axis=-1, keepdims=True), TINY))  # (M, F, 3)
        if done >= rounds:
            pull, step = rig.mesh.tension(base + delta)[moving], TENSION_STEP
        else:
            pull, step = rig.mesh.neighbour_mean(delta)[moving] - delta[moving], RELAX_STEP
        pull -= np.einsum("mfa,mfa->mf", pull, normal)[..., None] * normal
        delta[moving] += step * pull
    return skinned + swapped(delta)


def relax_on_kernels(x, skinned, starts, ends, rig: TubeRig, moving: np.ndarray, rounds: int, tension: int):
    """:func:`relax` on the compiled kernels, on frame-major ``(F, N, 3)`` arrays."""
    delta = x - skinned
    spare = delta.copy()  # each round writes into it, then the two swap
    for done in range(rounds + tension):
        if done % RELAX_REFRESH == 0:
            if done:
                soft = newton_compiled(skinned, delta, starts, ends, rig, moving)
            else:
                soft = tube_field(skinned[:, moving] + delta[:, moving], starts, ends, rig, moving)[1]
            normal = soft / np.maximum(np.linalg.norm(soft, axis=-1, keepdims=True), TINY)
        kernel_round(done >= rounds, skinned, delta, spare, normal, moving, rig.mesh)
        delta, spare = spare, delta
    return skinned + delta


def kernel_round(tension: bool, skinned, delta, out, normal, moving, mesh: MeshSums) -> None:
    """One round of :func:`relax` on the compiled kernels, ``delta`` -> ``out`` (both ``(F, N, 3)``; the rows
    that do not move are equal in both and stay so): a tension round when ``tension``, else a smoothing round."""
    from . import tube_kernels

    kernels = accel.kernels()
    normal = np.ascontiguousarray(normal)
    if tension:
        kernels.run(
            tube_kernels.tension_kernel,
            len(moving),
            skinned,
            delta,
            out,
            normal,
            moving,
            mesh.offsets,
            mesh.neighbour,
            mesh.rest_length,
            TENSION_STEP,
        )
        return
    kernels.run(
        tube_kernels.relax_kernel, len(moving), delta, out, normal, moving, mesh.offsets, mesh.neighbour, RELAX_STEP
    )


def volume_direction(x: np.ndarray, starts: np.ndarray, ends: np.ndarray, rig: TubeRig, moving) -> np.ndarray:
    """``(F, N, 3)``: ``b r |g|² g`` of the volume step (zero on the vertices that do not move)."""
    out = np.zeros_like(x)
    _, soft = tube_field(x[:, moving], starts, ends, rig, moving)
    out[:, moving] = soft * (rig.band[moving][None, :, None] * np.einsum("fna,fna->fn", soft, soft)[..., None])
    return out


def restore_volume(x: np.ndarray, direction: np.ndarray, rig: TubeRig, swell: float) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``V(x + α direction) = V_rest`` per frame (Newton on the cubic :meth:`MeshSums.volume_polynomial`,
    ``α`` clipped to ``[-VOLUME_INWARD, swell]``).

    Returns:
        (``(F, N, 3)`` positions, ``(F,)`` the ``α`` used).
    """
    c0, c1, c2, c3 = (
        volume_compiled(x, direction, rig.mesh) if rig.compiled else rig.mesh.volume_polynomial(x, direction)
    ).T
    alpha = np.zeros(len(x))
    for _ in range(ITERATIONS):
        slope = c1 + alpha * (2.0 * c2 + alpha * 3.0 * c3)
        excess = c0 + alpha * (c1 + alpha * (c2 + alpha * c3)) - rig.rest_volume
        alpha = alpha - np.where(np.abs(slope) > TINY, excess / np.where(np.abs(slope) > TINY, slope, 1.0), 0.0)
        alpha = np.clip(alpha, -VOLUME_INWARD, swell)
    return x + alpha[:, None, None] * direction, alpha


def volume_compiled(x: np.ndarray, direction: np.ndarray, mesh: MeshSums) -> np.ndarray:
    """:meth:`MeshSums.volume_polynomial` on the compiled kernel (a thread per frame range)."""
    from . import tube_kernels

    coefficients = np.empty((len(x), 4))
    accel.kernels().run(
        tube_kernels.volume_kernel,
        len(x),
        np.ascontiguousarray(x),
        np.ascontiguousarray(direction),
        np.ascontiguousarray(mesh.triangles),
        coefficients,
    )
    return coefficients


def tube_positions(skinned, starts, ends, rig: TubeRig, relax_rounds: int, tension: int, swell: float):
    """One frame chunk: DQS ``(F, N, 3)`` -> (positions ``(F, N, 3)``, volume step ``α`` ``(F,)``)."""
    moving = np.flatnonzero(rig.band > 0)  # rigidly bound vertices keep their distance under DQS
    x = project(skinned, starts, ends, rig, moving)
    alpha = np.zeros(len(x))
    if rig.mesh is None:
        return x, alpha
    if relax_rounds + tension:
        x = project(relax(x, skinned, starts, ends, rig, moving, relax_rounds, tension), starts, ends, rig, moving)
    if not rig.closed:
        return x, alpha
    return restore_volume(x, volume_direction(x, starts, ends, rig, moving), rig, swell)


def dqs_tube(
    job: SkinningJob,
    strength: float = 1.0,
    softness: float = SOFTNESS,
    relax_rounds: int = RELAX,
    swell: float = SWELL,
    axis: str = "+y",
    tension: int = TENSION,
) -> Deformed:
    """DQS, pulled onto each vertex's tube, relaxed along it, its volume restored; the result is
    ``dqs + strength · (that - dqs)``.

    Returns:
        Deformed with ``(F, N, 3)`` float64 arrays; normals and tangents are the DQS ones; stats:
        ``tube_vertices`` (vertices with a blended weight, the ones that may move), ``max_offset`` (world units),
        ``volume_term`` (the mesh is closed), ``volume_scale`` (largest ``|α|``), the limb axis.
    """
    axis, axis_stats = resolved_axis(job, axis)
    deformed = dqs(job)
    if strength == 0:
        deformed.stats = {"tube_vertices": 0, "max_offset": 0.0, "volume_term": False, **axis_stats}
        return deformed
    check_rig(job)
    rig = tube_rig(job, axis, softness)
    starts, ends = posed_segments(job.joint_globals, rig)
    skinned = deformed.positions
    rig.compiled = accel.use_kernels(skinned.shape[0] * skinned.shape[1], job.cache, KERNEL_VERTEX_FRAMES)
    out = np.empty_like(skinned)
    alpha = np.zeros(len(skinned))
    chunk = max(1, VERTEX_FRAMES_PER_CHUNK // max(1, skinned.shape[1] * rig.segment.shape[1]))
    for begin in range(0, len(skinned), chunk):
        frames = slice(begin, begin + chunk)
        moved, alpha[frames] = tube_positions(
            skinned[frames], starts[frames], ends[frames], rig, relax_rounds, tension, swell
        )
        out[frames] = skinned[frames] + strength * (moved - skinned[frames])
    offset = np.linalg.norm(out - skinned, axis=-1)
    deformed.positions = out
    deformed.stats = {
        "tube_vertices": int((rig.band > 0).sum()),
        "max_offset": float(offset.max(initial=0.0)),
        "volume_term": rig.closed,
        "volume_scale": float(np.abs(alpha).max(initial=0.0)),
        **axis_stats,
    }
    return deformed


def parse_fraction(text: str) -> float:
    """Param parser: a finite number >= 0."""
    value = float(text)
    if not np.isfinite(value) or value < 0:
        raise ValueError(f"expected a finite number >= 0, got {text!r}")
    return value


def parse_rounds(text: str, name: str = "rounds") -> int:
    """Param parser: a whole number of rounds, 0 to 100 (``name`` the option, for the message)."""
    value = float(text)
    if not value.is_integer() or not 0 <= value <= 100:
        raise ValueError(f"{name} must be a whole number from 0 to 100, got {text!r}")
    return int(value)


class TubeDqs:
    """The ``dqs-tube`` method."""

    name = "dqs-tube"
    description = (
        "DQS pulled onto the tube of all of a vertex's bones (siblings included), its volume restored "
        "(docs/compensation-beyond.md)."
    )
    params = (
        Param("strength", 1.0, "share of the pull onto the tube, 0 to 1 (0 gives plain dqs)", parse_fraction),
        Param("softness", SOFTNESS, "width of the blend between bones' directions, in joint radii", parse_fraction),
        Param(
            "relax",
            RELAX,
            "rounds of smoothing along the tube (evens out edge strain, keeps the distance)",
            parse_rounds,
        ),
        Param(
            "tension",
            TENSION,
            "rounds of pulling stretched edges shorter along the tube, after the smoothing",
            parse_rounds,
        ),
        Param("swell", SWELL, "joint radii the volume step may push the blended band outward", parse_fraction),
        *(p for p in COMPENSATION_PARAMS if p.name == "axis"),
    )

    def deform(self, job: SkinningJob, **options: Any) -> Deformed:
        values = check_options(self, options)
        try:
            strength = parse_fraction(values["strength"])
            softness = parse_fraction(values["softness"])
            relax_rounds = parse_rounds(values["relax"], "relax")
            tension = parse_rounds(values["tension"], "tension")
            swell = parse_fraction(values["swell"])
            check_axis(values["axis"])
        except (TypeError, ValueError) as error:
            raise UsageError(f"{self.name}: {error}") from None
        if strength > 1:
            raise UsageError(f"{self.name}: strength must be between 0 and 1, got {strength}")
        if softness == 0:
            raise UsageError(f"{self.name}: softness must be > 0")
        return dqs_tube(job, strength, softness, relax_rounds, swell, values["axis"], tension)
