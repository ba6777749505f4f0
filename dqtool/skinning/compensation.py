"""Bulge compensation after dual quaternion skinning (method ``dqs-bc``), method.md section 2 literally.

Per vertex, with influences ranked ``w1 >= w2 >= w3`` (ties: lower joint index first; a joint listed twice counts
once with the summed weight) and top joints ``i1, i2``:

- ``RQ = q_i1 · conj(q_i2)`` (rotations of the skinning transforms) with ``RQ.w >= 0``; nothing to do when
  ``w2 = 0`` or ``|RQ.xyz| < 1e-6``.
- ``v_axis = RQ.xyz / |RQ.xyz|``; ``d_k`` = world direction of joint k's limb axis (the joint's global 3x3 applied
  to the signed local axis, normalised; with uniform scale this is the axis rotated by the joint's rotation);
  ``v_bis = ±normalize(d_i1 + d_i2)``, ``+`` when ``i1`` comes before ``i2`` in the depth order of method.md
  section 4 (computed from the joint parents, so a rig listed in another order gets the same result);
  nothing to do when ``|d_i1 + d_i2| < 1e-6``.
- ``v_off = v_bis - v_axis (v_axis · v_bis)``;
  ``l = f(x) · r · min(1, 2 sqrt(1 - RQ.w)) · (w1 + w2) · (1 - w3 / w2) · s`` with ``x = w2 / (w1 + w2)`` and
  ``f(x) = c1 x + c2 x² + c3 x³``, ``c3 = -4 c1 - 2 c2``; ``v = v_dqs + l · v_off``.

Everything that depends on the pose depends only on the joint pair ``(i1, i2)``, so it is computed once per pair
and frame; the per-vertex factor is fixed.  Normals and tangents are the DQS ones, unchanged (method.md leaves the
choice): the offset varies smoothly along the limb, and recomputing normals from the triangles would discard
authored normals and hard edges.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError, UsageError
from ..mathx import dualquat, quat
from ..model import hierarchy_depth
from . import accel
from .base import Deformed, Param, SkinningJob, check_options, job_influences
from .dqs import dqs, joint_dual_quaternions
from .limbs import check_axis, parse_axis, resolve_axis
from .radii import joint_radii

POLYNOMIALS: dict[str, tuple[float, float]] = {
    "paper": (2.2, -8.1),
    "fit": (2.29, -9.14),
    "errata": (2.2, -9.6),
}
"""Presets ``(c1, c2)``; ``c3 = -4 c1 - 2 c2``.  ``paper`` is the default, ``fit`` the paper's unadjusted fit,
``errata`` a later set by its author."""

AXIS_EPSILON = 1e-6
"""Below this, ``|RQ.xyz|`` means no relative rotation and ``|d_i1 + d_i2|`` means opposite limb axes."""


def polynomial_coefficients(value: str | tuple[float, float]) -> tuple[float, float, float]:
    """``(c1, c2, c3)`` from a preset name, a ``"c1,c2"`` string or a ``(c1, c2)`` pair.

    Raises:
        ValueError: not a preset and not two numbers.
    """
    if isinstance(value, str):
        text = value.strip()
        if text.lower() in POLYNOMIALS:
            c1, c2 = POLYNOMIALS[text.lower()]
        else:
            parts = text.split(",")
            try:
                c1, c2 = (float(p) for p in parts)
            except ValueError:
                names = ", ".join(POLYNOMIALS)
                raise ValueError(f"polynomial must be a preset ({names}) or 'c1,c2', got {value!r}") from None
    else:
        c1, c2 = (float(c) for c in value)
    if not (np.isfinite(c1) and np.isfinite(c2)):
        raise ValueError(f"polynomial coefficients must be finite, got {value!r}")
    return c1, c2, -4.0 * c1 - 2.0 * c2


def parse_polynomial(text: str) -> str:
    """Param parser: check a preset name or ``"c1,c2"`` and keep the text."""
    polynomial_coefficients(text)
    return text.strip()


def bulge_polynomial(x: np.ndarray, coefficients: tuple[float, float, float]) -> np.ndarray:
    """``f(x) = c1 x + c2 x² + c3 x³`` elementwise (float64, same shape as x)."""
    c1, c2, c3 = coefficients
    x = np.asarray(x, dtype=np.float64)
    return x * (c1 + x * (c2 + x * c3))


def ranked_influences(joints: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, ...]:
    """The top two joints and top three weights of each vertex.

    Args:
        joints: ``(N, K)`` int64; weights: ``(N, K)`` float64.

    Returns:
        (i1, i2 ``(N,)`` int64, w1, w2, w3 ``(N,)`` float64); missing ranks get weight 0 and ``i2 = i1``.
    """
    joints = np.asarray(joints, dtype=np.int64)
    weights = np.array(weights, dtype=np.float64)
    k = joints.shape[1]
    for a in range(k):  # a joint listed twice is one influence
        for b in range(a + 1, k):
            same = (joints[:, a] == joints[:, b]) & (weights[:, b] != 0)
            weights[same, a] += weights[same, b]
            weights[same, b] = 0.0
    order = np.lexsort((joints, -weights), axis=-1)
    joints = np.take_along_axis(joints, order, axis=1)
    weights = np.take_along_axis(weights, order, axis=1)
    pad = np.zeros((len(weights), max(0, 3 - k)))
    weights = np.concatenate([weights, pad], axis=1)
    i1 = joints[:, 0]
    i2 = joints[:, 1] if k > 1 else i1.copy()
    i2 = np.where(weights[:, 1] > 0, i2, i1)
    return i1, i2, weights[:, 0], weights[:, 1], weights[:, 2]


def vertex_factors(
    w1: np.ndarray,
    w2: np.ndarray,
    w3: np.ndarray,
    radii: np.ndarray,
    coefficients: tuple[float, float, float],
    strength: float,
) -> np.ndarray:
    """``f(x) · r · (w1 + w2) · (1 - w3 / w2) · s`` per vertex, 0 where ``w2 <= 0``; all ``(N,)`` float64."""
    active = w2 > 0
    safe_w2 = np.where(active, w2, 1.0)
    x = safe_w2 / np.where(active, w1 + safe_w2, 1.0)
    factor = bulge_polynomial(x, coefficients) * radii * (w1 + w2) * (1.0 - w3 / safe_w2) * strength
    return np.where(active, factor, 0.0)


def limb_directions(joint_globals: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """``(F, J, 4, 4)`` world transforms, ``(3,)`` local axis -> ``(F, J, 3)`` unit world limb directions."""
    d = np.einsum("fjab,b->fja", np.asarray(joint_globals, dtype=np.float64)[..., :3, :3], axis)
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    return d / np.maximum(length, 1e-300)


def depth_order_rank(joint_parents: np.ndarray) -> np.ndarray:
    """``(J,)`` int64: each joint's index in the depth order of method.md section 4 (stable: ties keep their order).

    The sign rule compares joints in this order, so the result does not depend on how the file lists them; on a
    depth-ordered rig the rank is the joint index itself.
    """
    depth = hierarchy_depth(np.asarray(joint_parents, dtype=np.int64))
    return np.argsort(np.argsort(depth, kind="stable"), kind="stable")


def pair_offsets(
    rotations: np.ndarray,
    directions: np.ndarray,
    first: np.ndarray,
    second: np.ndarray,
    rank: np.ndarray,
) -> np.ndarray:
    """Offset direction times ``min(1, 2 sqrt(1 - RQ.w))`` for each joint pair and frame (0 where nothing to do).

    Args:
        rotations: ``(F, J, 4)`` unit quaternions of the skinning transforms.
        directions: ``(F, J, 3)`` unit world limb directions.
        first, second: ``(P,)`` int64 joints i1, i2 of each pair.
        rank: ``(J,)`` int64 :func:`depth_order_rank` of the joints (the sign rule's order).

    Returns:
        ``(F, P, 3)`` float64.
    """
    rq = quat.multiply(rotations[:, first], quat.conjugate(rotations[:, second]))
    rq *= np.where(rq[..., 3:] < 0, -1.0, 1.0)
    offset, active = bend_offsets(rq, directions, first, second, rank)
    return np.where(active, offset, 0.0)


def bend_offsets(
    relative: np.ndarray, directions: np.ndarray, first: np.ndarray, second: np.ndarray, rank: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Steps 3-6 of method.md section 2 for relative rotations already in the ``w >= 0`` hemisphere.

    Args:
        relative: ``(F, P, 4)`` the pairs' relative rotations (``RQ``, or a part of it such as its swing).
        directions, first, second, rank: as :func:`pair_offsets`.

    Returns:
        ``(offset (F, P, 3), active (F, P, 1) bool)``: ``v_off · min(1, 2 sqrt(1 - w))``, and where there is
        something to compensate (a rotation, and limb axes that are not opposite).
    """
    sine = np.linalg.norm(relative[..., :3], axis=-1, keepdims=True)
    v_axis = relative[..., :3] / np.maximum(sine, 1e-300)
    bisector = directions[:, first] + directions[:, second]
    bisector_length = np.linalg.norm(bisector, axis=-1, keepdims=True)
    sign = np.where(rank[first] < rank[second], 1.0, -1.0)[None, :, None]
    v_bis = sign * bisector / np.maximum(bisector_length, 1e-300)
    v_off = v_bis - v_axis * np.sum(v_axis * v_bis, axis=-1, keepdims=True)
    angle_factor = np.minimum(1.0, 2.0 * np.sqrt(np.maximum(1.0 - relative[..., 3:], 0.0)))
    return v_off * angle_factor, (sine >= AXIS_EPSILON) & (bisector_length >= AXIS_EPSILON)


def check_rig(job: SkinningJob) -> None:
    """Raise InputError unless joint globals, parents and bind globals match the skin matrices' joints."""
    frames, joint_count = np.shape(job.skin_matrices)[:2]
    expected = {"joint_globals": (frames, joint_count, 4, 4), "joint_parents": (joint_count,)}
    if job.radii is None:
        expected["rest_globals"] = (joint_count, 4, 4)
    for name, shape in expected.items():
        if np.shape(getattr(job, name)) != shape:
            raise InputError(f"{name} must be {shape} to match the skin matrices, got {np.shape(getattr(job, name))}")


def job_radii(
    job: SkinningJob, joints: np.ndarray, weights: np.ndarray, axis: str, compiled: bool | None = None
) -> np.ndarray:
    """``(N,)`` float64: the job's stored radii, or radii computed from its rest pose (``job.rest_positions``; for a
    job without them, its positions, the first frame's when they carry a frame axis), kept in ``job.cache`` for the
    primitive's next frame batch."""
    n = len(job.joints)
    if job.radii is not None:
        radii = np.asarray(job.radii, dtype=np.float64).reshape(-1)
        if radii.shape != (n,):
            raise InputError(f"stored joint radii have {radii.size} values for {n} vertices")
        return radii
    key = ("joint radii", axis)
    if key not in job.cache:
        positions = np.asarray(job.positions if job.rest_positions is None else job.rest_positions, np.float64)
        if positions.ndim == 3:
            positions = positions[0]
        job.cache[key] = joint_radii(
            positions, joints, weights, job.rest_globals, job.joint_parents, axis=axis, compiled=compiled
        )
    return job.cache[key]


class Compensation:
    """The compensation of one job, ready to be added block by block (the ``offsets`` hook of
    :func:`dqtool.skinning.dqs.dqs`).

    Args:
        job: the job.
        strength: ``s``; polynomial: preset, ``"c1,c2"`` or ``(c1, c2)``; axis: signed local limb axis.
        rotations: ``(F, J, 4)`` rotations of the skinning matrices, when the caller has them already.
        influences: ``job_influences(job)`` when the caller has checked the job already.

    Attributes:
        factors: ``(N,)`` float64 per-vertex length factor ``f(x) r (w1 + w2) (1 - w3 / w2) s``.
        pair_of_vertex: ``(N,)`` int64 index of the vertex's joint pair ``(i1, i2)``.
        directions: ``(3, F, P)`` float64 per pair and frame: ``v_off · min(1, 2 sqrt(1 - RQ.w))``.
    """

    def __init__(
        self,
        job: SkinningJob,
        strength: float = 1.0,
        polynomial: str | tuple[float, float] = "paper",
        axis: str = "+y",
        rotations: np.ndarray | None = None,
        influences: tuple[np.ndarray, np.ndarray] | None = None,
    ):
        coefficients = polynomial_coefficients(polynomial)
        joints, weights = influences or job_influences(job)
        check_rig(job)
        joint_count = job.skin_matrices.shape[1]
        compiled = accel.use_kernels(job.frame_count * len(joints), job.cache)
        radii = job_radii(job, joints, weights, axis, compiled)
        key = ("compensation set-up", coefficients, float(strength), joint_count)
        self.factors, pairs, self.pair_of_vertex = accel.influence_cached(  # once per bake
            job.cache,
            key,
            (joints, weights, radii),
            lambda: _vertex_setup(joints, weights, radii, coefficients, float(strength), joint_count, compiled),
        )
        first, second = np.divmod(pairs, joint_count)
        if rotations is None:
            rotations = dualquat.from_matrices(np.asarray(job.skin_matrices, dtype=np.float64))[0][..., :4]
        directions = limb_directions(job.joint_globals, parse_axis(axis))
        rank = depth_order_rank(job.joint_parents)
        if compiled:  # (F, P, 3) as the kernel reads it; the numpy path's (3, F, P) on demand
            kernels = accel.kernels()
            self._kernel_directions = np.empty((len(rotations), len(pairs), 3))
            kernels.run(
                kernels.pair_offsets_kernel,
                len(pairs),
                np.ascontiguousarray(rotations, np.float64),
                np.ascontiguousarray(directions),
                np.ascontiguousarray(first),
                np.ascontiguousarray(second),
                np.ascontiguousarray(rank),
                AXIS_EPSILON,
                self._kernel_directions,
            )
            self._directions = None
        else:
            offsets = pair_offsets(rotations, directions, first, second, rank)
            self._directions = np.ascontiguousarray(offsets.transpose(2, 0, 1))
            self._kernel_directions = None

    @property
    def directions(self) -> np.ndarray:
        """``(3, F, P)`` float64 per pair and frame: ``v_off · min(1, 2 sqrt(1 - RQ.w))``."""
        if self._directions is None:
            self._directions = np.ascontiguousarray(self._kernel_directions.transpose(2, 0, 1))
        return self._directions

    def __call__(self, frames: slice, vertices: np.ndarray | slice) -> np.ndarray:
        """``(3, F, n)`` float64 offsets of the given frames and vertices."""
        offsets = self.directions[:, frames][:, :, self.pair_of_vertex[vertices]]
        offsets *= self.factors[vertices]
        return offsets

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(pair_of_vertex (N,) int64, directions (F, P, 3), factors (N,))`` contiguous, for the compiled dqs."""
        if self._kernel_directions is None:
            self._kernel_directions = np.ascontiguousarray(self._directions.transpose(1, 2, 0))
        return (
            np.ascontiguousarray(self.pair_of_vertex, dtype=np.int64),
            self._kernel_directions,
            np.ascontiguousarray(self.factors, dtype=np.float64),
        )

    def stats(self) -> dict[str, Any]:
        """``compensated_vertices`` (non-zero factor) and ``max_offset`` (largest offset length, world units)."""
        if self._kernel_directions is not None:
            largest = np.sqrt((self._kernel_directions**2).sum(axis=2)).max(axis=0, initial=0.0)
        else:
            largest = np.sqrt((self.directions**2).sum(axis=0)).max(axis=0, initial=0.0)
        return {
            "compensated_vertices": int(np.count_nonzero(self.factors)),
            "max_offset": float(np.max(largest[self.pair_of_vertex] * np.abs(self.factors), initial=0.0)),
        }


def _vertex_setup(joints, weights, radii, coefficients, strength, joint_count, compiled):
    """``(factors (N,), pairs (P,) codes i1·J + i2 sorted, pair_of_vertex (N,))`` of a primitive."""
    if compiled and joint_count * joint_count <= (1 << 24):
        kernels, n = accel.kernels(), len(joints)
        used = np.zeros(joint_count * joint_count, np.int8)
        factors, codes = np.empty(n), np.empty(n, np.int64)
        kernels.run(
            kernels.ranked_kernel,
            n,
            np.ascontiguousarray(joints),
            np.ascontiguousarray(weights),
            np.ascontiguousarray(radii, np.float64),
            *coefficients,
            strength,
            joint_count,
            factors,
            codes,
            used,
        )
        present = used.astype(bool)
        pairs = np.flatnonzero(present)
        return factors, pairs, (np.cumsum(present, dtype=np.int64) - 1)[codes]
    i1, i2, w1, w2, w3 = ranked_influences(joints, weights)
    factors = vertex_factors(w1, w2, w3, radii, coefficients, strength)
    pairs, pair_of_vertex = np.unique(i1 * joint_count + i2, return_inverse=True)
    return factors, pairs, pair_of_vertex.reshape(-1)


def resolved_axis(job: SkinningJob, axis: str) -> tuple[str, dict[str, Any]]:
    """The signed limb axis a compensation uses (``auto`` detected for the job's skin) and its stats entries
    (``axis``, ``axis_share``, ``axis_detected``)."""
    axis, share, detected = resolve_axis(job, axis)
    return axis, {"axis": axis, "axis_share": share, "axis_detected": detected}


def uncompensated(job: SkinningJob, axis_stats: dict[str, Any]) -> Deformed:
    """Plain :func:`dqs`, with the stats of a compensation that moved nothing (strength 0)."""
    deformed = dqs(job)
    deformed.stats = {"compensated_vertices": 0, "max_offset": 0.0, **axis_stats}
    return deformed


def dqs_bc(
    job: SkinningJob, strength: float = 1.0, polynomial: str | tuple[float, float] = "paper", axis: str = "+y"
) -> Deformed:
    """DQS plus the bulge compensation; ``strength == 0`` returns plain :func:`dqs` untouched.

    Args:
        axis: the signed local limb axis, or ``auto`` to detect it for the job's skin
            (:func:`dqtool.skinning.limbs.resolve_axis`).

    Returns:
        Deformed with ``(F, N, 3)`` float64 arrays; normals and tangents are the DQS ones; stats as
        :meth:`Compensation.stats` plus the limb axis used (``axis``, ``axis_share``, ``axis_detected``).
    """
    axis, axis_stats = resolved_axis(job, axis)
    if strength == 0:
        return uncompensated(job, axis_stats)
    influences = job_influences(job)
    split = joint_dual_quaternions(job.skin_matrices)
    compensation = Compensation(job, strength, polynomial, axis, rotations=split[0][..., :4], influences=influences)
    deformed = dqs(job, offsets=compensation, split=split, influences=influences)
    deformed.stats = {**compensation.stats(), **axis_stats}
    return deformed


COMPENSATION_PARAMS = (
    Param("strength", 1.0, "compensation strength s (0 gives plain dqs)", float),
    Param("polynomial", "paper", "bulge polynomial: paper, fit, errata or custom 'c1,c2'", parse_polynomial),
    Param(
        "axis",
        "auto",
        "signed local limb axis (joint toward child): +x -x +y -y +z -z, or auto (detected per skin)",
        check_axis,
    ),
)
"""The options every method built on this compensation takes (``dqs-bc``, ``dqs-bcx``)."""


def checked_strength(method: str, values: dict[str, Any]) -> float:
    """The strength of checked ``values`` (:data:`COMPENSATION_PARAMS`), with the polynomial and axis checked too.

    Raises:
        UsageError: a value that does not parse, or a strength that is not finite (named with ``method``).
    """
    try:
        strength = float(values["strength"])
        polynomial_coefficients(values["polynomial"])
        check_axis(values["axis"])
    except (TypeError, ValueError) as error:
        raise UsageError(f"{method}: {error}") from None
    if not np.isfinite(strength):
        raise UsageError(f"{method}: strength must be finite, got {strength}")
    return strength


class BulgeCompensatedDqs:
    """The ``dqs-bc`` method."""

    name = "dqs-bc"
    description = "Dual quaternion skinning with the bulge compensation of Sulema & Rudenko 2020."
    params = COMPENSATION_PARAMS

    def deform(self, job: SkinningJob, **options: Any) -> Deformed:
        values = check_options(self, options)
        return dqs_bc(job, checked_strength(self.name, values), values["polynomial"], values["axis"])
