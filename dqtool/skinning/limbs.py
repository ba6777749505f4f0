"""Limb axes: their names, the rest-pose bone directions, and the signed local axis that follows them.

The one place an axis name is parsed (:func:`parse_axis`, :func:`check_axis`) and an axis detected
(:func:`detect_axis`): ``dqtool validate`` checks the limb axis with this geometry (DQ003) and ``--axis auto``
detects one for a whole asset (:func:`detect_asset_axis`); the compensating methods (``dqs-bc`` and its relatives)
detect one per skin (:func:`detect_skin_axis`) when their ``axis`` is ``auto``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..animation import model_size, rest_global_matrices
from ..errors import UsageError
from ..model import AXES, Asset

DEFAULT_TOLERANCE_DEG = 10.0
"""How far (degrees) a joint's local axis may be off its limb and still run along it."""
MIN_MEAN_LENGTH = 0.2
"""Below this length the mean of the unit directions to several children points nowhere in particular."""
AUTO_AXIS_ORDER = ("+y", "+x", "+z", "-y", "-x", "-z")
"""Candidate order for ``auto``: on a tie the earlier axis wins (+y is what Blender and most glTF exports use)."""
CLEAR_AXIS_SHARE = 0.75
"""An axis detected for fewer than this share of a skin's limbs is not a clear one (a warning says so)."""
MIN_BONE_SHARE = 1e-6
"""A bone shorter than this share of the model size has no direction (a child sitting on its joint)."""
AUTO = "auto"


class UnknownAxis(UsageError, ValueError):
    """Not an axis name: a usage error for the CLI, and a ValueError for a :class:`dqtool.skinning.base.Param`
    parser."""


def axis_name(text: str) -> str:
    """``"+y"``, ``"y"`` or ``" Y "`` -> the key of :data:`dqtool.model.AXES` (``"+y"``).

    Raises:
        UnknownAxis: not one of ``+x -x +y -y +z -z`` (the sign may be left out for +).
    """
    key = str(text).strip().lower()
    key = key if key[:1] in "+-" else "+" + key
    if key not in AXES:
        raise UnknownAxis(f"unknown axis {text!r} (use one of {', '.join(AXES)})")
    return key


def parse_axis(text: str) -> np.ndarray:
    """An axis name (see :func:`axis_name`) -> ``(3,)`` float64 unit vector."""
    return np.array(AXES[axis_name(text)], dtype=np.float64)


def check_axis(text: str) -> str:
    """Param parser: check an axis name (or ``auto``: detect it per skin) and keep the text."""
    if str(text).strip().lower() == AUTO:
        return AUTO
    axis_name(text)
    return str(text).strip()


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
        return unit_vectors(self.frames @ np.asarray(axis, dtype=np.float64))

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


def skin_limbs(parents: np.ndarray, rest_globals: np.ndarray, size: float) -> Limbs:
    """:func:`limb_geometry` of one skin of a model of size ``size`` (:func:`dqtool.animation.model_size`, or the
    extent of the skin's joints): bones shorter than :data:`MIN_BONE_SHARE` of it are left out."""
    return limb_geometry(parents, rest_globals, MIN_BONE_SHARE * size)


def unit_vectors(vectors: np.ndarray) -> np.ndarray:
    """``(..., 3)`` -> unit vectors (zero vectors stay zero)."""
    length = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return np.divide(vectors, length, out=np.zeros_like(vectors, dtype=np.float64), where=length > 0)


def angle_degrees(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(..., 3)`` x ``(..., 3)`` -> ``(...)`` float64 angle in degrees between the vectors (robust near 0 and 180)."""
    a, b = unit_vectors(np.asarray(a, dtype=np.float64)), unit_vectors(np.asarray(b, dtype=np.float64))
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


def detect_axis(
    skins: Sequence[tuple[Limbs, np.ndarray]], tolerance_deg: float = DEFAULT_TOLERANCE_DEG
) -> tuple[str, dict[str, float]]:
    """The signed local axis that runs along the most limbs of some skins, by :func:`choose_axis`.

    Every joint with a child counts once, however many skins list its node (with the first such skin's angle).

    Args:
        skins: per skin, its :class:`Limbs` and ``(J,)`` int64 the node of each joint.

    Returns:
        ``(axis, fit)``: the axis (``"+y"`` when no joint has a child) and, per candidate, the share of joints
        within the tolerance.
    """
    nodes = np.concatenate([np.asarray(n, dtype=np.int64) for _, n in skins] or [np.zeros(0, np.int64)])
    angles = {}
    for name in AUTO_AXIS_ORDER:
        per_joint = [limbs.off_axis_degrees(np.array(AXES[name])) for limbs, _ in skins]
        stacked = np.concatenate(per_joint or [np.zeros(0)])
        checkable = ~np.isnan(stacked)
        _, first = np.unique(nodes[checkable], return_index=True)
        angles[name] = stacked[checkable][first]
    return choose_axis(angles, tolerance_deg)


def detect_skin_axis(
    joint_parents: np.ndarray, rest_globals: np.ndarray, tolerance_deg: float = DEFAULT_TOLERANCE_DEG
) -> tuple[str, float]:
    """The limb axis of one skin (:func:`detect_axis`) and its share.

    Args:
        joint_parents: ``(J,)`` int64; rest_globals: ``(J, 4, 4)`` float64 rest-pose joint world transforms.

    Returns:
        ``(axis, share)``; share 1.0 when the skin has no limb to judge by.
    """
    origins = np.asarray(rest_globals, dtype=np.float64)[:, :3, 3]
    extent = float(np.linalg.norm(np.ptp(origins, axis=0))) if len(origins) else 0.0
    limbs = skin_limbs(joint_parents, np.asarray(rest_globals, dtype=np.float64), extent)
    axis, fit = detect_axis([(limbs, np.arange(len(origins)))], tolerance_deg)
    return axis, fit.get(axis, 1.0)


def detect_asset_axis(asset: Asset, tolerance_deg: float = DEFAULT_TOLERANCE_DEG) -> tuple[str, dict[str, float]]:
    """The limb axis of all of an asset's skins at rest (what ``dqtool validate --axis auto`` checks against).

    Returns:
        as :func:`detect_axis`.
    """
    rest, size = rest_global_matrices(asset), model_size(asset)
    skins = []
    for skin in asset.skins:
        joints = np.asarray(skin.joints, dtype=np.int64)
        skins.append((skin_limbs(skin.joint_parents(asset.nodes), rest[joints], size), joints))
    return detect_axis(skins, tolerance_deg)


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
