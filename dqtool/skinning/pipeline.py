"""From an Asset to posed vertices: the named steps that feed a skinning method, one skinned primitive at a time.

Steps: the world transforms of all nodes for the batch of times (dqtool.animation), once; then for each skinned
instance (node order) and each of its primitives:
1. ``joint_transforms``: the skin's skinning matrices and joint world transforms.
2. ``morphed_attributes``: morph targets with their (animated) weights applied to positions/normals/tangents.
3. ``build_job``: the :class:`SkinningJob` with bind globals and stored radii.
4. the method's ``deform``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import animation as anim
from .. import plugins
from ..errors import InputError, UsageError
from ..model import RADIUS_ATTRIBUTE, Asset, Instance, Primitive
from .base import Deformed, SkinningJob, parse_options


@dataclass
class PosedPrimitive:
    """One skinned primitive posed over F frames: where it came from and the method's result."""

    instance: Instance
    primitive_index: int
    deformed: Deformed
    skin_matrices: np.ndarray | None = None  # (F, J, 4, 4) at the posed times, shared by a skin's primitives


def get_method(name: str):
    """The registered skinning method called ``name``.

    Raises:
        UsageError: no such method (the message lists the registered ones).
    """
    methods = plugins.skinning_methods()
    if name not in methods:
        raise UsageError(f"unknown skinning method {name!r} (available: {', '.join(sorted(methods))})")
    return methods[name]


def joint_transforms(
    asset: Asset, skin_index: int, world: np.ndarray, nodes: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``(skin_matrices (F, J, 4, 4), joint_globals (F, J, 4, 4))`` of one skin from all nodes' world transforms.

    Args:
        world: ``(F, Nn, 4, 4)`` from :func:`dqtool.animation.global_matrices`, computed once for every skin; or
            ``(F, M, 4, 4)`` of the sorted node indices ``nodes (M,)`` (which hold every joint of the skin).
    """
    skin = asset.skins[skin_index]
    joints = np.asarray(skin.joints, dtype=np.int64)
    joint_globals = world[:, joints if nodes is None else np.searchsorted(nodes, joints)]
    with np.errstate(over="ignore", invalid="ignore"):
        skin_matrices = joint_globals @ np.asarray(skin.inverse_bind, np.float64)
    if not np.isfinite(skin_matrices).all():
        frame, joint = (int(i[0]) for i in np.nonzero(~np.isfinite(skin_matrices).all(axis=(2, 3))))
        raise InputError(
            f"skin {skin_index} joint {joint}: world transform times inverse bind matrix overflows "
            "(NaN or infinity); nothing written",
            asset.source_path,
        )
    return skin_matrices, joint_globals


def rest_positions(primitive: Primitive, rest_skin_matrices: np.ndarray) -> np.ndarray:
    """``(N, 3)`` float64 world positions of the unmorphed mesh skinned (linearly) with the rest-pose matrices.

    Args:
        rest_skin_matrices: ``(J, 4, 4)`` the skin's ``global · inverseBind`` in the rest pose; the identity for
            most exports, a scale for a centimetre mesh under a 0.01-scaled root.
    """
    positions = np.asarray(primitive.positions, dtype=np.float64)
    joints = np.asarray(primitive.joints, dtype=np.int64)
    weights = np.asarray(primitive.weights, dtype=np.float64)
    if np.array_equal(rest_skin_matrices, np.broadcast_to(np.eye(4), rest_skin_matrices.shape)):
        return positions * weights.sum(axis=1, keepdims=True)  # the same sum, without gathering N matrices
    out = np.zeros_like(positions)
    for k in range(joints.shape[1]):
        matrices = rest_skin_matrices[joints[:, k]]
        out += weights[:, k, None] * (np.einsum("nab,nb->na", matrices[:, :3, :3], positions) + matrices[:, :3, 3])
    return out


def morphed_attributes(
    asset: Asset, instance: Instance, primitive: Primitive, animation_index: int | None, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Positions, normals, tangents (xyz) with morph targets applied, as glTF requires before skinning.

    Returns:
        arrays ``(N, 3)`` float64 when no target has weight, else ``(F, N, 3)`` float64 (None where absent).
    """
    base = [primitive.positions, primitive.normals, None if primitive.tangents is None else primitive.tangents[:, :3]]
    base = [None if a is None else np.asarray(a, dtype=np.float64) for a in base]
    if not primitive.targets:
        return tuple(base)
    weights = anim.morph_weights(asset, instance.node, animation_index, times)  # (F, T)
    if not np.any(weights):
        return tuple(base)
    out = []
    for array, key in zip(base, ("POSITION", "NORMAL", "TANGENT")):
        if array is None:
            out.append(None)
            continue
        morphed = np.broadcast_to(array, (len(times),) + array.shape).copy()
        for t, target in enumerate(primitive.targets):
            if key in target and t < weights.shape[1]:
                morphed += weights[:, t, None, None] * np.asarray(target[key], dtype=np.float64)
        out.append(morphed)
    return tuple(out)


def build_job(
    asset: Asset,
    instance: Instance,
    primitive: Primitive,
    animation_index: int | None,
    times: np.ndarray,
    transforms: tuple[np.ndarray, np.ndarray] | None = None,
    cache: dict | None = None,
    rest: tuple[np.ndarray, np.ndarray] | None = None,
) -> SkinningJob:
    """The SkinningJob for one skinned primitive over ``times`` (F,) seconds.

    Args:
        transforms: the skin's ``(skin_matrices, joint_globals)`` when the caller has them (``joint_transforms``).
        cache: the primitive's method scratch space from an earlier batch (``SkinningJob.cache``).
        rest: the skin's rest-pose ``(skin_matrices (J, 4, 4), joint_globals (J, 4, 4))`` when the caller has them.
    """
    skin = asset.skins[instance.skin]
    skin_mats, joint_globals = transforms or anim.skin_matrices(asset, instance.skin, animation_index, times)
    rest_skin, rest_globals = rest or (m[0] for m in anim.skin_matrices(asset, instance.skin, None, np.zeros(1)))
    positions, normals, tangents = morphed_attributes(asset, instance, primitive, animation_index, times)
    radii = primitive.attributes.get(RADIUS_ATTRIBUTE)
    return SkinningJob(
        positions=positions,
        normals=normals,
        tangents=tangents,
        joints=np.asarray(primitive.joints, dtype=np.int64),
        weights=np.asarray(primitive.weights, dtype=np.float64),
        skin_matrices=skin_mats,
        joint_globals=joint_globals,
        joint_parents=skin.joint_parents(asset.nodes),
        rest_globals=rest_globals,
        rest_positions=_cached(cache, "rest positions", lambda: rest_positions(primitive, rest_skin)),
        radii=None if radii is None else np.asarray(radii, dtype=np.float64).reshape(-1),
        triangles=primitive.triangles(),
        cache={} if cache is None else cache,
    )


def _cached(cache: dict | None, key: str, compute):
    """``compute()``, kept in the primitive's cache (when there is one) for its next frame batch."""
    if cache is None:
        return compute()
    key = ("pipeline", key)
    if key not in cache:
        cache[key] = compute()
    return cache[key]


def skinned_primitives(asset: Asset) -> Iterator[tuple[Instance, int, Primitive]]:
    """Every skinned primitive in output order: instances by node index, then primitive order."""
    for instance in asset.skinned_instances():
        for p, primitive in enumerate(asset.meshes[instance.mesh].primitives):
            if primitive.joints is not None and primitive.weights is not None:
                yield instance, p, primitive


def pose_asset(
    asset: Asset,
    method_name: str,
    animation_index: int | None,
    times,
    options: dict[str, Any] | None = None,
    caches: dict | None = None,
) -> list[PosedPrimitive]:
    """Skin every skinned primitive of ``asset`` at ``times`` (seconds, (F,) or scalar) with one method.

    Args:
        caches: pass the same dict to several calls on one asset (frame batches of a bake) so that what a method
            derives from the rest mesh, such as joint radii, is computed once per primitive.

    Raises:
        UsageError: unknown method or option; the asset has no skinned mesh.
    """
    method = get_method(method_name)
    options = parse_options(method, options or {})
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    posed = []
    joints = skinning_joints(asset)  # only these and their ancestors: unused nodes cost nothing per frame
    world = anim.global_matrices(asset, animation_index, times, joints)  # both refuse an overflow, in one line
    rest_world = anim.global_matrices(asset, None, np.zeros(1), joints)
    transforms, rest = {}, {}
    for instance, p, primitive in skinned_primitives(asset):
        if instance.skin not in transforms:
            transforms[instance.skin] = joint_transforms(asset, instance.skin, world, joints)
            rest[instance.skin] = tuple(m[0] for m in joint_transforms(asset, instance.skin, rest_world, joints))
        cache = caches.setdefault((instance.node, p), {}) if caches is not None else None
        job = build_job(
            asset, instance, primitive, animation_index, times, transforms[instance.skin], cache, rest[instance.skin]
        )
        posed.append(PosedPrimitive(instance, p, method.deform(job, **options), transforms[instance.skin][0]))
    if not posed:
        raise UsageError("the asset has no skinned mesh", asset.source_path)
    return posed


def skinning_joints(asset: Asset) -> np.ndarray:
    """``(M,)`` int64 sorted node indices of the joints of every skin a skinned primitive uses."""
    skins = {instance.skin for instance, _, _ in skinned_primitives(asset)}
    used = np.zeros(len(asset.nodes), dtype=bool)  # not np.unique: it imports numpy.ma, 6 ms of a short command
    for s in skins:
        used[np.asarray(asset.skins[s].joints, dtype=np.int64)] = True
    return np.flatnonzero(used)


def default_fps(asset: Asset) -> float:
    """Frames per second when none is asked for: a USD input's timeCodesPerSecond (its frames are its time codes),
    30 otherwise."""
    if asset.source_format == "usd":
        return float(asset.passthrough.get("usd", {}).get("timeCodesPerSecond", 24.0))
    return 30.0


def frame_time(asset: Asset, animation_index: int | None, frame: int, fps: float | None) -> float:
    """Seconds of frame ``frame``.

    glTF input: frame k is ``start + k / fps`` of the animation (fps default 30), the same frames ``bake`` samples.
    USD input without ``fps``: frame k is time code k, i.e. ``k / timeCodesPerSecond`` (USD's own rule).
    """
    if fps is None and asset.source_format == "usd":
        return frame / default_fps(asset)
    fps = default_fps(asset) if fps is None else fps
    if not np.isfinite(fps) or fps <= 0:
        raise UsageError(f"--fps must be a positive number, got {fps}")
    start = asset.animations[animation_index].start if animation_index is not None else 0.0
    return start + frame / fps


def attach_radii(asset: Asset, axis: str = "+y") -> Asset:
    """Store each skinned primitive's rest joint radii (method.md section 3, measured in rest-pose world space as
    ``pose`` measures them) as its ``_DQ_RADIUS`` attribute.

    Mutates and returns ``asset``.  A mesh used by several skinned instances gets the radii of the first one.
    """
    from .radii import joint_radii

    done: set[int] = set()
    joints = skinning_joints(asset)
    rest_world = anim.global_matrices(asset, None, np.zeros(1), joints)
    for instance, _, primitive in skinned_primitives(asset):
        if id(primitive) in done:
            continue
        done.add(id(primitive))
        rest_skin, rest_globals = (m[0] for m in joint_transforms(asset, instance.skin, rest_world, joints))
        primitive.attributes[RADIUS_ATTRIBUTE] = joint_radii(
            rest_positions(primitive, rest_skin),
            np.asarray(primitive.joints, dtype=np.int64),
            np.asarray(primitive.weights, dtype=np.float64),
            rest_globals,
            asset.skins[instance.skin].joint_parents(asset.nodes),
            axis=axis,
        ).astype(np.float32)
    if not done:
        raise UsageError("the asset has no skinned mesh", asset.source_path)
    return asset


def limb_axis_notes(posed: list[PosedPrimitive]) -> tuple[str, list[str]]:
    """What a compensating method said of the limb axis: ``("limb axis +z (detected)" or "", warnings)``.

    Methods that take an ``axis`` report ``axis``, ``axis_share`` and ``axis_detected`` in their stats; a skin whose
    detected axis fits fewer than :data:`dqtool.skinning.limbs.CLEAR_AXIS_SHARE` of its limbs gets a warning.
    """
    from .limbs import CLEAR_AXIS_SHARE

    by_skin: dict[int, tuple[str, float, bool]] = {}
    for item in posed:
        stats = item.deformed.stats
        if "axis" in stats:
            by_skin.setdefault(item.instance.skin, (stats["axis"], stats["axis_share"], stats["axis_detected"]))
    if not by_skin:
        return "", []
    axes = sorted({axis for axis, _, _ in by_skin.values()})
    detected = any(d for _, _, d in by_skin.values())
    note = f"limb axis {', '.join(axes)}" + (" (detected)" if detected else "")
    warnings = [
        f"skin {skin}: no clear limb axis (the best, {axis}, runs along {share:.0%} of its limbs); pass --axis"
        for skin, (axis, share, found) in sorted(by_skin.items())
        if found and share < CLEAR_AXIS_SHARE
    ]
    return note, warnings
