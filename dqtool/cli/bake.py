"""``dqtool bake``: sample animations with a skinning method into glTF morph targets or a USD point cache."""

from __future__ import annotations

import time
from pathlib import Path

import click

from ..bake.morph import MODES, bake
from ..bake.sampling import BakeOptions
from ..errors import UsageError
from ..skinning.pipeline import default_fps
from .common import load_asset, progress, save_asset
from .skinning_options import collect_method_options, method_options, resolve_animation

USD_SUFFIXES = (".usda", ".usdc", ".usd")


@click.command()
@click.argument("asset", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="OUT.glb / OUT.gltf (morph targets) or OUT.usda / .usdc / .usd (point cache).")
@method_options
@click.option("--fps", type=float, default=None, help="Frames per second [default: 30; USD input: its time codes].")
@click.option("--animation", "animation_key", default=None, help="Animation name, index, or 'all' [default: first].")
@click.option("--mode", type=click.Choice(MODES), default="full", show_default=True,
              help="full: static mesh + per-frame targets; corrective: keep the skin, targets correct its LBS.")
@click.option("--interpolation", type=click.Choice(("step", "linear")), default="step", show_default=True,
              help="How the weights animation moves between frames.")
@click.option("--sparse/--no-sparse", default=True, show_default=True,
              help="Store targets and the weights animation as sparse accessors where smaller.")
@click.option("--quantize", is_flag=True, help="Store target deltas with KHR_mesh_quantization (int16).")
@click.option("--batch-frames", type=click.IntRange(min=1), default=None,
              help="Frames skinned at once, which bounds peak memory [default: about 262,000 vertex-frames].")
def command(asset, output, method, strength, polynomial, axis, extra_options, fps, animation_key, mode,
            interpolation, sparse, quantize, batch_frames):
    """Bake ASSET's animation, skinned with --method, so any viewer plays it.

    glTF output: one morph target per frame and a weights animation that selects it.  USD output: each skinned mesh
    as a UsdGeomMesh with time-sampled points, normals and extent.
    """
    started = time.perf_counter()
    source = load_asset(asset)
    options = BakeOptions(
        method=method,
        method_options=collect_method_options(strength, polynomial, axis, extra_options),
        fps=fps if fps is not None else default_fps(source),
        animations=_animations(source, animation_key),
        mode=mode,
        interpolation=interpolation,
        batch_frames=batch_frames,
    )
    output = Path(output)
    if output.suffix.lower() in USD_SUFFIXES:
        refuse_morph_options(click.get_current_context())
        from ..bake.pointcache import bake_point_cache

        written, summary = bake_point_cache(source, options, output, inputs=(asset,), progress=progress)
    else:
        baked, summary = bake(source, options, progress=progress)
        written = save_asset(baked, output, inputs=(asset,), sparse=sparse, quantize_targets=quantize)
    report(written, summary, time.perf_counter() - started)


def refuse_morph_options(context: click.Context) -> None:
    """A point cache has no morph targets: say so rather than ignore options that only shape them."""
    given = [f"--{name.replace('_', '-')}" for name in ("mode", "interpolation", "sparse", "quantize")
             if context.get_parameter_source(name) is click.core.ParameterSource.COMMANDLINE]
    if given:
        raise UsageError(f"{', '.join(given)} shape glTF morph targets; a USD point cache takes none of them")


def _animations(source, key) -> list[int]:
    if key == "all":
        if not source.animations:
            raise UsageError("--animation all: the file has no animation", source.source_path)
        return list(range(len(source.animations)))
    index = resolve_animation(source, key)
    return [] if index is None else [index]


def report(written, summary, seconds: float) -> None:
    from ..bake.sizes import size_breakdown

    frames = ", ".join(f"{name} {count}" for name, count in summary.frames.items())
    total = sum(p.stat().st_size for p in written)
    click.echo(f"{written[0]}: {sum(summary.frames.values())} frames ({frames}), {summary.targets} targets, "
               f"{summary.vertices} vertices, {total} bytes, {seconds:.2f} s", err=True)
    for warning in summary.warnings:
        click.echo(f"  warning: {warning}", err=True)
    if summary.fallback_vertex_frames:
        click.echo(f"  {summary.fallback_vertex_frames} vertex-frames had an ill-conditioned skinning matrix "
                   "(pseudo-inverse fallback)", err=True)
    for part, size in size_breakdown(written[0]).items():
        click.echo(f"  {part}: {size} bytes", err=True)
