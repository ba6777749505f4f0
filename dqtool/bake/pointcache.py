"""Bake skinned animation into a USD point cache: every skinned mesh as a UsdGeomMesh with time-sampled points.

Time follows USD's own rule both ways: seconds = time code / timeCodesPerSecond.  A USD input keeps its
timeCodesPerSecond and, at the default fps (its own rate), bakes at its integer time codes over the animation's
range; a glTF input gets timeCodesPerSecond = framesPerSecond = fps, so glTF time 0 is time code 0.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import UsageError
from ..io import files
from ..model import Asset
from ..skinning.base import Deformed
from ..skinning.pipeline import PosedPrimitive
from .morph import BakeSummary
from .sampling import BakeOptions, clip_name, clip_times, posed_batches


def bake_point_cache(asset: Asset, options: BakeOptions, output: str | Path, inputs=(), progress: Callable | None = None):
    """Pose one animation of ``asset`` at ``options.fps`` and write the point cache ``output`` atomically.

    Returns:
        ``(files written, BakeSummary)``; the summary's ``warnings`` say what the cache could not keep.

    Raises:
        UsageError: several animations asked for (a cache has one timeline), or no skinned mesh.
    """
    from ..io.usd import StageSettings, cache_meshes, write_point_cache

    if len(options.animations) > 1:
        raise UsageError("a point cache holds one animation: choose it with --animation NAME|INDEX")
    (animation_index, times), = clip_times(asset, options)
    posed = _pose_clip(asset, options, animation_index, times, progress)
    summary = BakeSummary(frames={clip_name(asset, animation_index): len(times)}, targets=0,
                          vertices=sum(p.deformed.positions.shape[1] for p in posed))
    with files.atomic_output(output, inputs) as staged:
        summary.warnings = write_point_cache(staged, StageSettings.for_asset(asset), cache_meshes(asset, posed),
                                             times, options.fps)
    return [Path(output)], summary


def _pose_clip(asset, options, animation_index, times, progress) -> list[PosedPrimitive]:
    """Every skinned primitive posed at all ``times``, batch by batch, into preallocated (F, N, 3) arrays."""
    result: list[PosedPrimitive] = []
    for frames, batch in posed_batches(asset, options, animation_index, times, progress):
        if not result:
            result = [_allocated(item, len(times)) for item in batch]
        for whole, item in zip(result, batch):
            whole.deformed.positions[frames] = item.deformed.positions
            if whole.deformed.normals is not None:
                whole.deformed.normals[frames] = item.deformed.normals
    return result


def _allocated(item: PosedPrimitive, frames: int) -> PosedPrimitive:
    shape = (frames,) + item.deformed.positions.shape[1:]
    normals = None if item.deformed.normals is None else np.empty(shape)
    return PosedPrimitive(item.instance, item.primitive_index, Deformed(np.empty(shape), normals))
