"""Which way a skin's limbs run: the rest-pose bone directions and the signed local axis that follows them.

``dqtool validate`` checks the limb axis with this geometry (DQ003) and ``--axis auto`` detects one for a whole
asset; the compensating methods (``dqs-bc`` and its relatives) detect one per skin from the same rule when their
``axis`` is ``auto``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import AXES

DEFAULT_TOLERANCE_DEG = 10.0
"""How far (degrees) a joint's local axis may be off its limb and still run along it."""
MIN_MEAN_LENGTH = 0.2
"""Below this length the mean of the unit directions to several children points nowhere in particular."""
AUTO_AXIS_ORDER = ("+y", "+x", "+z", "-y", "-x", "-z")
"""Candidate order for ``auto``: on a tie the earlier axis wins (+y is what Blender and most glTF exports use)."""
CLEAR_AXIS_SHARE = 0.75
"""An axis detected for fewer than this share of a skin's limbs is not a clear one (a warning says so)."""


@dataclass(frozen=True)
class Limbs:
    """Rest-pose limb geometry of one skin: which way each joint's frame and bones point.

    Attributes:
        origins: ``(J, 3)`` float64 world positions of the joints.
        frames: ``(J, 3, 3)`` float64 world linear part of each joint's transform.
        edge_parent: ``(E,)`` int64 joint index at the start of each bone (joint -> child joint, non-zero length).
        edge_child: ``(E,)`` int64 joint index at its end.
        edge_direction: ``(E, 3)`` float64 unit world direction of each bone.
        child_count: ``(J,)`` int64 number of bones starting at each joint.
        mean_direction: ``(J, 3)`` float64 mean of the unit bone directions of each joint (zero for leaves);
            its length says how much the children agree on a direction.
    """

    origins: np.ndarray
    frames: np.ndarray
    edge_parent: np.ndarray
    edge_child: np.ndarray
    edge_direction: np.ndarray
    child_count: np.ndarray
    mean_direction: np.ndarray

    def axis_directions(self, axis: np.ndarray) -> np.ndarray:
        """``(J, 3)`` float64 unit world direction of the local ``axis`` (3,) of every joint."""
        return normalized(self.frames @ np.asarray(axis, dtype=np.float64))

    def off_axis_degrees(self, axis: np.ndarray) -> np.ndarray:
        """How far the local ``axis`` (3,) of each joint is from running along its limb.

        A joint with one child: the angle to that child.  With several: the smaller of the angle to the mean
        direction of its children (when they agree on one, see ``MIN_MEAN_LENGTH``) and the angle to the nearest
        child (a Blender bone points at one connected child; the others, such as legs off the hips, sit anywhere).

        Returns:
            ``(J,)`` float64 degrees, NaN for joints with no child (leaves have no limb to check).
        """
        directions = self.axis_directions(axis)
        angles = np.full(len(self.origins), np.inf)
        per_edge = angle_degrees(directions[self.edge_parent], self.edge_direction)
        np.minimum.at(angles, self.edge_parent, per_edge)
        mean_length = np.linalg.norm(self.mean_direction, axis=1)
        agreeing = (self.child_count > 1) & (mean_length >= MIN_MEAN_LENGTH)
        to_mean = angle_degrees(directions[agreeing], self.mean_direction[agreeing])
        angles[agreeing] = np.minimum(angles[agreeing], to_mean)
        angles[self.child_count == 0] = np.nan
        return angles


def limb_geometry(parents: np.ndarray, globals_: np.ndarray, min_length: float) -> Limbs:
    """The :class:`Limbs` of a skin from its joint parents ``(J,)`` int64 and joint world transforms ``(J, 4, 4)``.

    Bones shorter than ``min_length`` (a child on top of its joint) are left out.
    """
    parents = np.asarray(parents, dtype=np.int64)
    origins = globals_[:, :3, 3]
    child = np.flatnonzero(parents >= 0)
    parent = parents[child]
    offset = origins[child] - origins[parent]
    length = np.linalg.norm(offset, axis=1)
    keep = length > min_length
    child, parent, offset, length = child[keep], parent[keep], offset[keep], length[keep]
    direction = offset / length[:, None]
    count = np.bincount(parent, minlength=len(parents)).astype(np.int64)
    mean = np.zeros((len(parents), 3))
    np.add.at(mean, parent, direction)
    mean /= np.maximum(count, 1)[:, None]
    return Limbs(origins, globals_[:, :3, :3].copy(), parent, child, direction, count, mean)


def normalized(vectors: np.ndarray) -> np.ndarray:
    """``(..., 3)`` -> unit vectors (zero vectors stay zero)."""
    length = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return np.divide(vectors, length, out=np.zeros_like(vectors, dtype=np.float64), where=length > 0)


def angle_degrees(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(..., 3)`` x ``(..., 3)`` -> ``(...)`` float64 angle in degrees between the vectors (robust near 0 and 180)."""
    a, b = normalized(np.asarray(a, dtype=np.float64)), normalized(np.asarray(b, dtype=np.float64))
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


def choose_axis(
    angles: dict[str, np.ndarray], tolerance_deg: float = DEFAULT_TOLERANCE_DEG
) -> tuple[str, dict[str, float]]:
    """The signed axis that runs along the most limbs, from each candidate's off-axis angles (NaN ignored).

    The winner has the largest share of angles within the tolerance; ties go to the smaller mean angle, then to
    the earlier of :data:`AUTO_AXIS_ORDER`.

    Returns:
        ``(axis, fit)``: the axis (``"+y"`` when there is no limb at all) and, per candidate, its share.
    """
    angles = {name: np.asarray(a, dtype=np.float64) for name, a in angles.items()}
    angles = {name: a[~np.isnan(a)] for name, a in angles.items()}
    if not len(angles["+y"]):
        return "+y", {}
    fit = {name: float(np.mean(a <= tolerance_deg)) for name, a in angles.items()}
    best = max(AUTO_AXIS_ORDER, key=lambda n: (fit[n], -float(np.mean(angles[n])), -AUTO_AXIS_ORDER.index(n)))
    return best, fit


def detect_skin_axis(
    joint_parents: np.ndarray, rest_globals: np.ndarray, tolerance_deg: float = DEFAULT_TOLERANCE_DEG
) -> tuple[str, float]:
    """The limb axis of one skin, by :func:`choose_axis` over its joints with a child, and its share.

    Args:
        joint_parents: ``(J,)`` int64; rest_globals: ``(J, 4, 4)`` float64 rest-pose joint world transforms.

    Returns:
        ``(axis, share)``; share 1.0 when the skin has no limb to judge by.
    """
    origins = np.asarray(rest_globals, dtype=np.float64)[:, :3, 3]
    extent = float(np.linalg.norm(np.ptp(origins, axis=0))) if len(origins) else 0.0
    limbs = limb_geometry(joint_parents, np.asarray(rest_globals, dtype=np.float64), 1e-6 * extent)
    axis, fit = choose_axis(
        {name: limbs.off_axis_degrees(np.array(AXES[name])) for name in AUTO_AXIS_ORDER}, tolerance_deg
    )
    return axis, fit.get(axis, 1.0)


AUTO = "auto"


def resolve_axis(job, axis: str) -> tuple[str, float, bool]:
    """``(axis, share, detected)`` for a job: ``axis`` itself, or for ``auto`` the axis detected for the job's
    skin (:func:`detect_skin_axis`, kept in ``job.cache``) and how many of its limbs it fits."""
    if str(axis).strip().lower() != AUTO:
        return str(axis).strip(), 1.0, False
    key = ("limb axis", AUTO)
    if key not in job.cache:
        job.cache[key] = detect_skin_axis(job.joint_parents, job.rest_globals)
    detected, share = job.cache[key]
    return detected, share, True
