"""What every bake shares: its options, the frames it samples, and posing them in bounded batches."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import animation as anim
from ..animation import MAX_FPS, MAX_FRAMES  # the ceilings live with the sampling they bound (readers use them too)
from ..errors import InputError
from ..io import memory
from ..model import Asset
from ..skinning import accel
from ..skinning.base import give_back
from ..skinning.pipeline import PosedPrimitive, pose_asset, skinned_primitives


@dataclass
class BakeOptions:
    """Everything ``bake`` can be asked for.

    Attributes:
        method: skinning method name.
        method_options: the method's options (raw strings or values, as ``pose`` takes them).
        fps: frames per second of the sampling (first and last key always included).
        animations: animation indices to bake (empty: the rest pose as one frame).
        mode: ``full`` or ``corrective`` (morph targets only).
        interpolation: ``step`` (frame k's target at weight 1) or ``linear`` (adjacent frames blend).
        batch_frames: frames skinned per batch (None: about ``BATCH_VERTEX_FRAMES`` vertex-frames per batch);
            peak memory is the output plus one batch's working set.
        memory_ceiling: the bytes a batch must fit in with room to spare (``--max-memory``); None: the default
            ceiling (:func:`dqtool.io.memory.default_ceiling`).
    """

    method: str = "dqs-bc"
    method_options: dict[str, Any] = field(default_factory=dict)
    fps: float = 30.0
    animations: list[int] = field(default_factory=list)
    mode: str = "full"
    interpolation: str = "step"
    batch_frames: int | None = None
    memory_ceiling: int | None = None


BATCH_VERTEX_FRAMES = 1 << 18
"""Vertex-frames skinned at once by default: a batch's float64 working set stays near 100 MB for any mesh."""


COMPILED_BATCH_VERTEX_FRAMES = 1 << 20
"""The same on the compiled kernels, whose working set is little more than the batch's output (positions and
normals, 48 bytes a vertex-frame): fewer, larger batches, each with its fixed costs paid once."""


BATCH_BYTES_PER_VERTEX_FRAME = {False: 400, True: 120}
"""What one vertex-frame of a batch costs in memory on numpy (False) and on the compiled kernels (True): posed
float64 positions and normals, the method's temporaries, the deltas (measured peaks of batches, about)."""
BATCH_SHARE_OF_CEILING = 0.5
"""Share of the memory ceiling (``--max-memory``) one batch may take; the asset and the output's bookkeeping
take the rest."""


def frames_per_batch(asset: Asset, options: BakeOptions, frames: int | None = None) -> int:
    """``options.batch_frames``, or as many frames as make ``BATCH_VERTEX_FRAMES`` for this asset's vertices
    (``COMPILED_BATCH_VERTEX_FRAMES`` when a clip of ``frames`` frames goes to the compiled kernels); never more
    than :data:`BATCH_SHARE_OF_CEILING` of the memory ceiling holds.

    Raises:
        InputError: even one frame's batch would take more than the memory ceiling.
    """
    vertices = max(sum(p.vertex_count for _, _, p in skinned_primitives(asset)), 1)
    compiled = frames is not None and uses_kernels(asset, frames, options.mode)
    if options.batch_frames is not None:
        wanted = options.batch_frames
    else:
        wanted = max(1, (COMPILED_BATCH_VERTEX_FRAMES if compiled else BATCH_VERTEX_FRAMES) // vertices)
    frame_bytes = vertices * BATCH_BYTES_PER_VERTEX_FRAME[compiled]
    ceiling = options.memory_ceiling if options.memory_ceiling is not None else memory.default_ceiling()
    memory.check(frame_bytes, f"baking one frame of {vertices} vertices", asset.source_path, ceiling)
    return max(1, min(wanted, int(ceiling * BATCH_SHARE_OF_CEILING // frame_bytes)))


def uses_kernels(asset: Asset, frames: int, mode: str = "full") -> bool:
    """Whether a bake of ``frames`` frames of ``asset`` runs on the compiled kernels (one decision per clip)."""
    vertices = sum(p.vertex_count for _, _, p in skinned_primitives(asset))
    return accel.use_kernels(vertices * frames, bake_mode=mode)


@contextlib.contextmanager
def no_progress(description: str, total: int):
    yield lambda n=1: None


def check_frame_budget(asset: Asset, options: BakeOptions) -> None:
    """Refuse, before any work, a bake above ``MAX_FPS`` or of more than ``MAX_FRAMES`` frames (about: two more per
    animation than its time range at ``fps``, counted without making them).

    Raises:
        InputError: naming the file, and the animation whose time range is too long (or not finite).
    """
    if not 0 < options.fps <= MAX_FPS:
        raise InputError(
            f"{options.fps:g} frames per second: a bake samples above 0 and at most {MAX_FPS:g}", asset.source_path
        )
    frames = 0.0
    for index in options.animations:
        animation = asset.animations[index]
        frames += (animation.end - animation.start) * options.fps + 2
        if not frames <= MAX_FRAMES:  # NaN too
            raise InputError(
                f"animation {index} {animation.name!r}: {animation.start:g} s to {animation.end:g} s at "
                f"{options.fps:g} fps makes {frames:.0f} frames, above the ceiling of {MAX_FRAMES} a "
                "bake samples",
                asset.source_path,
            )


def clip_times(asset: Asset, options: BakeOptions) -> list[tuple[int | None, np.ndarray]]:
    """``(animation index or None, (F,) float64 frame times)`` per clip to bake; the rest pose when none.

    Raises:
        InputError: the bake is above its ceilings (:func:`check_frame_budget`).
    """
    check_frame_budget(asset, options)
    if not options.animations:
        return [(None, np.zeros(1))]
    return [(a, anim.frame_times(asset.animations[a], options.fps)) for a in options.animations]


def clip_name(asset: Asset, animation_index: int | None) -> str:
    if animation_index is None:
        return "rest"
    return asset.animations[animation_index].name or f"animation {animation_index}"


def posed_batches(
    asset: Asset,
    options: BakeOptions,
    animation_index: int | None,
    times: np.ndarray,
    progress: Callable | None = None,
) -> Iterator[tuple[slice, list[PosedPrimitive]]]:
    """Pose one clip a batch of frames at a time (:func:`frames_per_batch`); yields ``(frames of the clip, posed)``.

    A batch's results are the caller's until it asks for the next batch: then their arrays go back to the output
    pool (:func:`dqtool.skinning.base.give_back`) for the next batch to write into, so keep copies, not views.

    Args:
        progress: optional ``progress(description, total)`` context manager yielding ``advance(n)``
            (``dqtool.cli.common.progress`` draws a rich bar on a terminal).
    """
    caches: dict = {}
    compiled = uses_kernels(asset, len(times), options.mode)
    for instance, p, _ in skinned_primitives(asset):  # the kernels' choice goes by the whole clip, not a batch
        accel.decide(caches.setdefault((instance.node, p), {}), compiled)
    size = frames_per_batch(asset, options, len(times))
    with (progress or no_progress)(f"baking {clip_name(asset, animation_index)}", len(times)) as advance:
        for start in range(0, len(times), size):
            batch = times[start : start + size]
            posed = pose_asset(asset, options.method, animation_index, batch, options.method_options, caches)
            yield slice(start, start + len(batch)), posed
            give_back(*(item.deformed for item in posed))
            del posed
            advance(len(batch))
