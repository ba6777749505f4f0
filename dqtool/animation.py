"""Sampling animations and composing transforms for a batch of times.

Every function takes a batch of F times and returns arrays with a leading frame axis, so a whole clip is posed in
one call.  Interpolation follows glTF 2.0:

- ``STEP``: the value of the last key at or before the time.
- ``LINEAR``: linear interpolation; rotations use shortest-path spherical interpolation.
- ``CUBICSPLINE``: the cubic Hermite spline of the glTF specification, whose tangents are scaled by the key
  interval ``t[k+1] - t[k]``; rotations are renormalised.

Outside its key range a channel holds its first (or last) value.  Nodes an animation does not touch keep their rest
TRS, and a node given by a matrix keeps that exact matrix unless the animation targets it.
``animation_index=None`` everywhere means the rest pose.  :func:`model_size`, the unit of every tolerance relative
to the model, is here too: without a skinned mesh it measures the joints at rest.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator

import numpy as np

from .errors import InputError, UsageError
from .mathx import quat
from .model import INTERPOLATIONS, MAX_MAGNITUDE, TRS_PATHS, Animation, Asset, Channel, Mesh, levels

# Relative tolerance (in frames) under which the last key counts as landing on a frame step.
_STEP_TOLERANCE = 1e-6


MAX_FPS = 1000.0
"""The highest sampling rate a bake takes, in frames per second."""
MAX_FRAMES = 100_000
"""The most frames one bake samples, all its animations together (its work and output grow with them), and the
most time codes the USD reader samples one animated prim transform at."""


def frame_times(animation: Animation | None, fps: float) -> np.ndarray:
    """Times from the animation's first key to its last at ``1/fps`` steps, the last key always included.

    When the last key lands on a step (within a millionth of a frame) it replaces that step rather than following
    it, so no two times are (nearly) equal.  ``animation=None`` (rest pose) gives ``[0.0]``.

    Args:
        animation: the animation, or None.
        fps: frames per second, > 0.

    Returns:
        ``(F,)`` float64 increasing times in seconds, F >= 1.

    Raises:
        UsageError: ``fps`` is not a positive number.
    """
    if not np.isfinite(fps) or fps <= 0:
        raise UsageError(f"frames per second must be a positive number, got {fps!r}")
    if animation is None:
        return np.zeros(1)
    start, end = animation.start, animation.end
    steps = int(np.floor((end - start) * fps + _STEP_TOLERANCE))
    times = start + np.arange(steps + 1, dtype=np.float64) / fps
    if end - times[-1] > _STEP_TOLERANCE / fps:
        return np.append(times, end)
    times[-1] = end
    return times


def sample_channel(channel: Channel, times: np.ndarray) -> np.ndarray:
    """Sample one channel at a batch of times.

    Args:
        channel: the channel; its ``path`` decides whether values are rotations.
        times: ``(F,)`` float times in seconds (a scalar counts as one time).

    Returns:
        ``(F, C)`` float64 values (unit ``xyzw`` quaternions for rotations).

    Raises:
        InputError: the channel's keys and values do not fit together, or its interpolation is unknown.
    """
    times = _as_times(times)
    keys, values = _checked_keys(channel)
    is_rotation = channel.path == "rotation"
    if len(keys) == 1:
        single = values[0, 1] if channel.interpolation == "CUBICSPLINE" else values[0]
        out = np.broadcast_to(single, (len(times), single.shape[-1])).copy()
    elif channel.interpolation == "STEP":
        out = values[_step_keys(keys, times)]
    elif channel.interpolation == "LINEAR":
        out = _linear(keys, values, times, is_rotation)
    else:
        out = _hermite(keys, values, times)
    return quat.normalize(out) if is_rotation else out


def local_trs(
    asset: Asset, animation_index: int | None, times: np.ndarray, nodes: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local translation, rotation and scale of every node (or of ``nodes``) at a batch of times.

    Args:
        asset: the asset.
        animation_index: index into ``asset.animations``, or None for the rest pose.
        times: ``(F,)`` float times in seconds.
        nodes: ``(M,)`` int64 distinct node indices to compute, in the order wanted; None: every node.

    Returns:
        ``(t (F, M, 3), r (F, M, 4), s (F, M, 3))`` float64 (M = Nn without ``nodes``); rotations are unit ``xyzw``.
    """
    times = _as_times(times)
    asset_nodes = asset.nodes
    chosen = np.arange(len(asset_nodes)) if nodes is None else np.asarray(nodes, dtype=np.int64)
    row = np.full(len(asset_nodes), -1, dtype=np.int64)
    row[chosen] = np.arange(len(chosen))
    frames, count = len(times), len(chosen)
    trs = {
        "translation": np.broadcast_to(
            np.asarray(asset_nodes.translation, np.float64)[chosen], (frames, count, 3)
        ).copy(),
        "rotation": np.broadcast_to(quat.normalize(asset_nodes.rotation[chosen]), (frames, count, 4)).copy(),
        "scale": np.broadcast_to(np.asarray(asset_nodes.scale, np.float64)[chosen], (frames, count, 3)).copy(),
    }
    for channel in _trs_channels(asset, animation_index):
        if row[channel.node] < 0:
            continue
        value = sample_channel(channel, times)
        expected = trs[channel.path].shape[-1]
        if value.shape[-1] != expected:
            raise InputError(
                f"animation channel {channel.path} of node {channel.node} has {value.shape[-1]} components per key, "
                f"expected {expected}",
                asset.source_path,
            )
        trs[channel.path][:, row[channel.node]] = value
    return trs["translation"], trs["rotation"], trs["scale"]


def local_matrices(
    asset: Asset, animation_index: int | None, times: np.ndarray, nodes: np.ndarray | None = None
) -> np.ndarray:
    """Local transform of every node (or of ``nodes``, as :func:`local_trs` takes them) at a batch of times.

    Nodes given by a matrix that the animation does not target keep that matrix exactly (shear included).

    Args:
        asset: the asset.
        animation_index: animation index, or None for the rest pose.
        times: ``(F,)`` float times in seconds.
        nodes: ``(M,)`` distinct node indices, or None for every node.

    Returns:
        ``(F, M, 4, 4)`` float64.
    """
    translation, rotation, scale = local_trs(asset, animation_index, times, nodes)
    matrices = quat.compose(translation, rotation, scale)
    asset_nodes = asset.nodes
    if asset_nodes.matrix is not None and asset_nodes.has_matrix is not None:
        keep = np.asarray(asset_nodes.has_matrix, dtype=bool).copy()
        animated = [c.node for c in _trs_channels(asset, animation_index)]
        keep[animated] = False
        chosen = slice(None) if nodes is None else np.asarray(nodes, dtype=np.int64)
        keep = keep[chosen]
        matrices[:, keep] = np.asarray(asset_nodes.matrix, np.float64)[chosen][keep]
    return matrices


def with_ancestors(parents: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """``(K,)`` int64 sorted indices of ``nodes`` and every ancestor of theirs (one step up per round, each node
    visited once)."""
    parents = np.asarray(parents, dtype=np.int64)
    needed = np.zeros(len(parents), dtype=bool)
    frontier = np.asarray(nodes, dtype=np.int64)  # repeats are harmless: a round never grows the frontier
    while len(frontier):
        needed[frontier] = True
        up = parents[frontier]
        up = up[up >= 0]
        frontier = up[~needed[up]]
    return np.flatnonzero(needed)


def global_matrices(
    asset: Asset, animation_index: int | None, times: np.ndarray, nodes: np.ndarray | None = None
) -> np.ndarray:
    """World transform of every node (or of ``nodes``) at a batch of times, composed level by level from the roots.

    With ``nodes`` only they and their ancestors are computed: the joints of a file with 200,000 other nodes cost
    what the joints cost.

    Args:
        asset: the asset.
        animation_index: animation index, or None for the rest pose.
        times: ``(F,)`` float times in seconds.
        nodes: ``(M,)`` int64 node indices wanted, in the order wanted; None: every node.

    Returns:
        ``(F, Nn, 4, 4)`` float64, or ``(F, M, 4, 4)`` with ``nodes``.

    Raises:
        InputError: the node hierarchy has a cycle; a world transform overflows or is NaN.
    """
    parents = np.asarray(asset.nodes.parents, dtype=np.int64)
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    if nodes is None:
        world = _composed(local_matrices(asset, animation_index, times), parents, asset)
        require_finite_world(asset, world, None if animation_index is None else times)
        return world
    nodes = np.asarray(nodes, dtype=np.int64)
    kept = with_ancestors(parents, nodes)
    row = np.full(len(parents), -1, dtype=np.int64)
    row[kept] = np.arange(len(kept))
    kept_parents = np.where(parents[kept] >= 0, row[np.maximum(parents[kept], 0)], -1)
    world = _composed(local_matrices(asset, animation_index, times, kept), kept_parents, asset)
    require_finite_world(asset, world, None if animation_index is None else times, kept)
    return world[:, row[nodes]]


def _composed(local: np.ndarray, parents: np.ndarray, asset: Asset) -> np.ndarray:
    """``(F, M, 4, 4)`` world transforms from local ones and their parents ``(M,)`` (indices into the same M)."""
    try:
        depth_levels = levels(parents)
    except ValueError:
        raise InputError("the node hierarchy has a cycle", asset.source_path) from None
    world = local  # in place: each level reads its own locals before it overwrites them
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused after, in one line
        for level in depth_levels[1:]:
            world[:, level] = world[:, parents[level]] @ world[:, level]
    return world


def require_finite_world(
    asset: Asset, world: np.ndarray, times: np.ndarray | None, nodes: np.ndarray | None = None
) -> None:
    """Refuse world transforms ``(F, Nn, 4, 4)`` (or ``(F, M, 4, 4)`` of ``nodes (M,)``) that overflow, are NaN or
    are beyond ``MAX_MAGNITUDE`` (nested huge scales, NaN keys).

    Raises:
        InputError: naming the input file, the first such node and the time (None: the rest pose).
    """
    usable = (np.abs(world) <= MAX_MAGNITUDE).all(axis=(2, 3))  # (F, Nn); NaN fails the comparison
    if usable.all():
        return
    frame, row = (int(i[0]) for i in np.nonzero(~usable))
    node = row if nodes is None else int(nodes[row])
    when = "in the rest pose" if times is None else f"at {float(times[frame]):.6g} s"
    what = (
        "not finite (NaN or infinity)"
        if not np.isfinite(world[frame, row]).all()
        else f"beyond the {MAX_MAGNITUDE:g} dqtool computes with"
    )
    raise InputError(
        f"node {node} {asset.nodes.names[node]!r}: its world transform is {what} {when}; nothing written",
        asset.source_path,
    )


def rest_global_matrices(asset: Asset) -> np.ndarray:
    """World transform of every node in the rest pose.

    Returns:
        ``(Nn, 4, 4)`` float64.
    """
    return global_matrices(asset, None, np.zeros(1))[0]


def skin_matrices(
    asset: Asset, skin_index: int, animation_index: int | None, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Skinning matrices (joint world transform times inverse bind matrix) of one skin at a batch of times.

    Args:
        asset: the asset.
        skin_index: index into ``asset.skins``.
        animation_index: animation index, or None for the rest pose.
        times: ``(F,)`` float times in seconds.

    Returns:
        ``(skin_mats (F, J, 4, 4), joint_globals (F, J, 4, 4))`` float64, in the skin's joint order.

    Raises:
        UsageError: no such skin.
    """
    if not 0 <= skin_index < len(asset.skins):
        raise UsageError(f"no skin {skin_index}: the asset has {len(asset.skins)}")
    skin = asset.skins[skin_index]
    joints = np.asarray(skin.joints, dtype=np.int64)
    joint_globals = global_matrices(asset, animation_index, times)[:, joints]
    return joint_globals @ np.asarray(skin.inverse_bind, np.float64), joint_globals


def morph_weights(asset: Asset, node: int, animation_index: int | None, times: np.ndarray) -> np.ndarray:
    """Morph target weights of the mesh a node carries, at a batch of times.

    The animation's ``weights`` channel for that node wins; otherwise the node's own ``weights`` (kept in the node
    extras), then the mesh's default weights, then zeros.

    Args:
        asset: the asset.
        node: index of a node carrying a mesh.
        animation_index: animation index, or None for the rest pose.
        times: ``(F,)`` float times in seconds.

    Returns:
        ``(F, T)`` float64, T the mesh's morph target count (T may be 0).

    Raises:
        InputError: the node carries no mesh, or an animated weight count does not match the target count.
    """
    times = _as_times(times)
    mesh = _mesh_of_node(asset, node)
    count = _target_count(mesh)
    default = _default_weights(asset, node, mesh, count)
    weights = np.broadcast_to(default, (len(times), count)).copy()
    for channel in _channels(asset, animation_index):
        if channel.node == node and channel.path == "weights":
            value = sample_channel(channel, times)
            if value.shape[-1] != count:
                raise InputError(
                    f"animation channel weights of node {node} has {value.shape[-1]} weights per key, "
                    f"the mesh has {count} morph targets",
                    asset.source_path,
                )
            weights = value
    return weights


def _as_times(times: np.ndarray) -> np.ndarray:
    """Times as a ``(F,)`` float64 array (a scalar becomes one time)."""
    return np.atleast_1d(np.asarray(times, dtype=np.float64)).reshape(-1)


def _checked_keys(channel: Channel) -> tuple[np.ndarray, np.ndarray]:
    """The channel's key times ``(T,)`` and values, ``(T, C)`` or ``(T, 3, C)`` for CUBICSPLINE, both float64."""
    where = f"animation channel {channel.path} of node {channel.node}"
    if channel.interpolation not in INTERPOLATIONS:
        raise InputError(f"{where}: unknown interpolation {channel.interpolation!r}")
    keys = np.asarray(channel.times, dtype=np.float64).reshape(-1)
    values = np.asarray(channel.values, dtype=np.float64)
    per_key = 3 if channel.interpolation == "CUBICSPLINE" else 1
    if len(keys) == 0:
        raise InputError(f"{where}: no keys")
    if values.size == 0 or values.size % (len(keys) * per_key):
        raise InputError(f"{where}: {values.size} values do not fit {len(keys)} keys ({channel.interpolation})")
    if np.any(np.diff(keys) < 0) or not np.all(np.isfinite(keys)):
        raise InputError(f"{where}: key times are not increasing")
    shape = (len(keys), 3, -1) if per_key == 3 else (len(keys), -1)
    return keys, values.reshape(shape)


def _step_keys(keys: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``(F,)`` index of the last key at or before each time (the first key before the range)."""
    return np.clip(np.searchsorted(keys, times, side="right") - 1, 0, len(keys) - 1)


def _segments(keys: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Key interval of each time: ``(k (F,) int, u (F,) in [0, 1], interval length (F,))``; needs >= 2 keys."""
    k = np.clip(np.searchsorted(keys, times, side="right") - 1, 0, len(keys) - 2)
    interval = keys[k + 1] - keys[k]
    safe = np.where(interval > 0, interval, 1.0)
    u = np.where(interval > 0, np.clip((times - keys[k]) / safe, 0.0, 1.0), 1.0)
    return k, u, interval


def _linear(keys: np.ndarray, values: np.ndarray, times: np.ndarray, is_rotation: bool) -> np.ndarray:
    """``(F, C)`` linear (or, for rotations, shortest-path spherical) interpolation of ``(T, C)`` values."""
    k, u, _ = _segments(keys, times)
    start, end = values[k], values[k + 1]
    if is_rotation:
        return quat.slerp(quat.normalize(start), quat.normalize(end), u)
    return start + (end - start) * u[:, None]


def _hermite(keys: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``(F, C)`` glTF cubic spline of ``(T, 3, C)`` (in-tangent, value, out-tangent) keys."""
    k, u, interval = _segments(keys, times)
    u2, u3 = u * u, u * u * u
    h00 = 2 * u3 - 3 * u2 + 1
    h10 = u3 - 2 * u2 + u
    h01 = -2 * u3 + 3 * u2
    h11 = u3 - u2
    out_tangent = values[k, 2] * interval[:, None]
    in_tangent = values[k + 1, 0] * interval[:, None]
    return (
        h00[:, None] * values[k, 1]
        + h10[:, None] * out_tangent
        + h01[:, None] * values[k + 1, 1]
        + h11[:, None] * in_tangent
    )


def _channels(asset: Asset, animation_index: int | None) -> list[Channel]:
    """The channels of one animation (none for the rest pose), each checked to target an existing node."""
    if animation_index is None:
        return []
    if not 0 <= animation_index < len(asset.animations):
        raise UsageError(f"no animation {animation_index}: the asset has {len(asset.animations)}")
    channels = asset.animations[animation_index].channels
    for number, channel in enumerate(channels):
        if not 0 <= channel.node < len(asset.nodes):
            raise InputError(
                f"animation {animation_index} channel {number} targets node {channel.node}, "
                f"but there are {len(asset.nodes)} nodes",
                asset.source_path,
            )
    return channels


def _trs_channels(asset: Asset, animation_index: int | None) -> Iterator[Channel]:
    """The translation, rotation and scale channels of one animation, in file order (a later one wins)."""
    return (c for c in _channels(asset, animation_index) if c.path in TRS_PATHS)


def _mesh_of_node(asset: Asset, node: int) -> Mesh:
    for instance in asset.instances:
        if instance.node == node:
            return asset.meshes[instance.mesh]
    raise InputError(f"node {node} carries no mesh", asset.source_path)


def _target_count(mesh: Mesh) -> int:
    targets = max((len(p.targets) for p in mesh.primitives), default=0)
    return max(targets, len(mesh.weights))


def _default_weights(asset: Asset, node: int, mesh: Mesh, count: int) -> np.ndarray:
    """``(T,)`` float64 the node's weights, else the mesh's, else zeros."""
    extras = asset.nodes.extras[node] if node < len(asset.nodes.extras) else {}
    candidates = (("node", extras.get("weights") if isinstance(extras, dict) else None), ("mesh", mesh.weights))
    for owner, candidate in candidates:
        if candidate is None or len(candidate) == 0:
            continue
        if len(candidate) != count:
            raise InputError(
                f"the {owner} weights of node {node} hold {len(candidate)} values, the mesh has {count} morph targets",
                asset.source_path,
            )
        return np.asarray(candidate, dtype=np.float64)
    return np.zeros(count)


def starting_at_zero(asset: Asset, warn: Callable[[str], None] | None = None) -> Asset:
    """``asset`` with each animation whose first key comes before 0 s shifted so that it starts at 0, one warning line
    each given to ``warn``; ``asset`` itself is left as it is.

    glTF key times cannot be negative, USD time codes can: a glTF writer takes the shifted copy.  The clip keeps its
    length and every key its place relative to the others; only where it starts on the timeline changes.
    """
    animations = []
    for a, animation in enumerate(asset.animations):
        start = animation.start
        if not animation.channels or start >= 0:
            animations.append(animation)
            continue
        channels = [dataclasses.replace(c, times=np.asarray(c.times, np.float64) - start) for c in animation.channels]
        animations.append(dataclasses.replace(animation, channels=channels))
        if warn is not None:
            warn(
                f"animation {a} {animation.name!r} starts at {start:g} s (a negative time code) and glTF key times "
                f"cannot be negative: shifted by {-start:g} s so that its first key is at 0 s"
            )
    return dataclasses.replace(asset, animations=animations)


def model_size(asset: Asset) -> float:
    """The diagonal of the bounding box of every skinned bind-space vertex (of the rest joints when there is no
    skinned mesh; 1.0 when there is nothing); the unit of every "to 1e-5 of the model size" tolerance."""
    points = [
        np.asarray(p.positions, np.float64)
        for i in asset.skinned_instances()
        for p in asset.meshes[i.mesh].primitives
        if p.weights is not None
    ]
    if not points and asset.skins:
        points = [rest_global_matrices(asset)[np.concatenate([s.joints for s in asset.skins]), :3, 3]]
    if not points:
        return 1.0
    stacked = np.concatenate(points)
    stacked = stacked[np.all(np.isfinite(stacked), axis=1)]
    size = float(np.linalg.norm(stacked.max(axis=0) - stacked.min(axis=0))) if len(stacked) else 0.0
    return size if size > 0 else 1.0
