"""Bake skinned animation into a USD point cache: every skinned mesh as a UsdGeomMesh with time-sampled points.

Time follows USD's own rule both ways: seconds = time code / timeCodesPerSecond.  A USD input keeps its
timeCodesPerSecond and, at the default fps (its own rate), bakes at its integer time codes over the animation's
range; a glTF input gets timeCodesPerSecond = framesPerSecond = fps, so glTF time 0 is time code 0.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

from ..errors import DqtoolError, UsageError
from ..io import files
from ..model import Asset
from .morph import BakeSummary
from .sampling import BakeOptions, clip_name, clip_times, posed_batches


def bake_point_cache(
    asset: Asset, options: BakeOptions, output: str | Path, inputs=(), progress: Callable | None = None
):
    """Pose one animation of ``asset`` at ``options.fps`` and write the point cache ``output`` atomically.

    Frames are posed a batch at a time (:func:`dqtool.bake.sampling.posed_batches`) and each batch goes straight
    into the stage as float32 samples, so the posed float64 frames of the whole clip are never held at once; a
    crate output (``.usdc``, ``.usd``) is saved batch by batch, so neither are its samples (a ``.usda`` is text,
    written whole at the end).

    Returns:
        ``(files written, BakeSummary)``; the summary's ``warnings`` say what the cache could not keep.

    Raises:
        UsageError: several animations asked for (a cache has one timeline), or no skinned mesh.
    """
    from ..io.usd import PointCacheWriter, StageSettings, cache_meshes

    if len(options.animations) > 1:
        raise UsageError("a point cache holds one animation: choose it with --animation NAME|INDEX")
    ((animation_index, times),) = clip_times(asset, options)
    summary = BakeSummary(frames={clip_name(asset, animation_index): len(times)}, targets=0)
    with files.atomic_output(output, inputs) as staged:
        writer = None
        for frames, batch in posed_batches(asset, options, animation_index, times, progress):
            summary.note_limb_axis(batch)
            meshes = cache_meshes(asset, batch)
            try:  # usd-core's errors while authoring are OSErrors of one line
                if writer is None:
                    summary.vertices = sum(p.deformed.positions.shape[1] for p in batch)
                    shells = [dataclasses.replace(m, positions=None, normals=None) for m in meshes]
                    writer = PointCacheWriter(
                        StageSettings.for_asset(asset),
                        shells,
                        times,
                        options.fps,
                        normals=[m.normals is not None for m in meshes],
                        stream_to=staged,
                    )
                writer.write(frames, [m.positions for m in meshes], [m.normals for m in meshes])
            except OSError as error:
                raise DqtoolError(f"cannot write: {error}", str(output)) from error
        summary.warnings += writer.finish(staged)
    return [Path(output)], summary
