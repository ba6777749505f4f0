"""``dqtool bake``: sample animations with a skinning method into glTF morph targets or a USD point cache."""

from __future__ import annotations

import time
from pathlib import Path

import click

from ..bake.morph import MODES, spooled_bake
from ..bake.sampling import MAX_FPS, BakeOptions
from ..batch import expand_inputs, plan_outputs
from ..batch.files import output_folder
from ..errors import InputError, UsageError
from ..io import files
from ..skinning.pipeline import default_fps
from . import batch, session
from .batch import FileResult, batch_options
from .common import check_compress, compress_option, load_asset, no_progress, progress, save_asset
from .skinning_options import collect_method_options, method_options, resolve_animation

USD_SUFFIXES = (".usda", ".usdc", ".usd", ".usdz")


@click.command()
@click.argument("assets", nargs=-1, required=True, type=click.Path(), metavar="ASSET...")
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    help="OUT.glb / OUT.gltf (morph targets) or OUT.usda / .usdc / .usd / .usdz (point cache); one ASSET.",
)
@click.option(
    "--out-dir",
    type=click.Path(file_okay=False),
    help="Write each ASSET's bake into this folder at its path under the folder the ASSETs share "
    "(several ASSETs, or a folder of them).",
)
@method_options
@click.option(
    "--fps",
    type=click.FloatRange(min=0, max=MAX_FPS, min_open=True),
    default=None,
    help=f"Frames per second, at most {MAX_FPS:g} [default: 30; USD input: its time codes].",
)
@click.option("--animation", "animation_key", default=None, help="Animation name, index, or 'all' [default: first].")
@click.option(
    "--mode",
    type=click.Choice(MODES),
    default="full",
    show_default=True,
    help="full: static mesh + per-frame targets; corrective: keep the skin, targets correct its LBS.",
)
@click.option(
    "--interpolation",
    type=click.Choice(("step", "linear")),
    default="step",
    show_default=True,
    help="How the weights animation moves between frames.",
)
@click.option(
    "--sparse/--no-sparse",
    default=True,
    show_default=True,
    help="Store targets and the weights animation as sparse accessors where smaller.",
)
@click.option("--quantize", is_flag=True, help="Store target deltas with KHR_mesh_quantization (int16).")
@click.option(
    "--unwrap",
    is_flag=True,
    help="First give primitives without texture coordinates an xatlas atlas (as `dqtool uv` does).",
)
@click.option(
    "--batch-frames",
    type=click.IntRange(min=1),
    default=None,
    help="Frames skinned at once, which bounds peak memory [default: about 262,000 vertex-frames].",
)
@click.option(
    "--format",
    "output_format",
    type=click.Choice(("text", "json")),
    default="text",
    show_default=True,
    help="Several ASSETs: one result line per file, as text or JSON lines.",
)
@batch_options
@compress_option
def command(
    assets,
    output,
    out_dir,
    method,
    strength,
    polynomial,
    axis,
    extra_options,
    fps,
    animation_key,
    mode,
    interpolation,
    sparse,
    quantize,
    unwrap,
    batch_frames,
    output_format,
    jobs,
    scheduler,
    upload,
    pattern,
    compress,
):
    """Bake ASSET's animation, skinned with --method, so any viewer plays it.

    glTF output: one morph target per frame and a weights animation that selects it.  USD output: each skinned mesh
    as a UsdGeomMesh with time-sampled points, normals and extent.  Several ASSETs (with --out-dir; a folder
    stands for every glTF/USD file under it) are baked at once in --jobs processes or on the Dask --scheduler's
    workers, one result line each as each finishes; the exit code is the worst of them.
    """
    if (output is None) == (out_dir is None):
        raise UsageError("give -o OUTPUT (one ASSET) or --out-dir DIR")
    batch.check_upload(upload, scheduler)
    if output is not None and len(assets) > 1:
        raise UsageError(f"-o names one output for {len(assets)} ASSETs: use --out-dir DIR")
    context = click.get_current_context()
    settings = dict(
        method=method,
        method_options=collect_method_options(strength, polynomial, axis, extra_options),
        fps=fps,
        animation_key=animation_key,
        mode=mode,
        interpolation=interpolation,
        sparse=sparse,
        quantize=quantize,
        compress=compress,
        batch_frames=batch_frames,
        unwrap=unwrap,
        morph_options=[
            f"--{name.replace('_', '-')}"
            for name in ("mode", "interpolation", "sparse", "quantize")
            if context.get_parameter_source(name) is click.core.ParameterSource.COMMANDLINE
        ],
    )
    if output is not None:
        if Path(assets[0]).is_dir():
            raise UsageError("-o names one output for a folder of ASSETs: use --out-dir DIR", assets[0])
        written, summary, seconds = bake_file(assets[0], output, **settings)
        report(written, summary, seconds)
        return 0
    paths, roots = expand_inputs(assets, pattern, skip=[out_dir])
    outputs = plan_outputs(paths, roots, out_dir)
    settings.update(read_options=session.current().read_options)  # a value the workers get
    results = batch.run(bake_into, paths, settings, jobs, scheduler, [{"output": o} for o in outputs], upload)
    return batch.report(results, output_format, len(paths))


def bake_file(
    asset,
    output,
    method,
    method_options,
    fps,
    animation_key,
    mode,
    interpolation,
    sparse,
    quantize,
    batch_frames,
    morph_options=(),
    compress=None,
    unwrap=False,
    read_options=None,
    progress=progress,
):
    """Bake one file as the command does; returns ``(files written, BakeSummary, seconds)``.

    ``read_options``: a batch worker's (the command's own session's otherwise).  ``progress`` is
    :func:`dqtool.cli.common.progress` or a stand-in with its signature (a batch has its own bar).
    """
    started = time.perf_counter()
    check_compress(output, compress)
    source = load_asset(asset, read_options)
    if unwrap:
        from .uv import echo_report, unwrap_with_progress

        source, unwrapped = unwrap_with_progress(source)
        echo_report(output, unwrapped)
    options = BakeOptions(
        method=method,
        method_options=method_options,
        fps=fps if fps is not None else _source_fps(source),
        animations=_animations(source, animation_key),
        mode=mode,
        interpolation=interpolation,
        batch_frames=batch_frames,
        memory_ceiling=(read_options or session.current().read_options).memory_ceiling,
    )
    output = Path(output)
    if output.suffix.lower() in USD_SUFFIXES:
        if morph_options:
            raise UsageError(
                f"{', '.join(morph_options)} shape glTF morph targets; a USD point cache takes none of them"
            )
        from ..bake.pointcache import bake_point_cache

        written, summary = bake_point_cache(source, options, output, inputs=(asset,), progress=progress)
    else:
        files.check_output(output, (asset,))
        with spooled_bake(source, options, output, quantize=quantize, sparse=sparse, progress=progress) as (
            baked,
            summary,
        ):
            written = save_asset(
                baked, output, inputs=(asset,), sparse=sparse, quantize_targets=quantize, compress=compress
            )
    return written, summary, time.perf_counter() - started


def bake_into(path: str, output: str, **settings) -> FileResult:
    """One file of a many-file ``bake`` into ``output`` (planned by :func:`dqtool.batch.plan_outputs`)."""
    with output_folder(output):
        written, summary, seconds = bake_file(path, output, progress=no_progress, **settings)
    frames = sum(summary.frames.values())
    size = sum(p.stat().st_size for p in written)
    line = (
        f"{path} -> {written[0]}: {frames} frames, {summary.vertices} vertices, {size} bytes, {seconds:.2f} s"
        + (f", {summary.limb_axis}" if summary.limb_axis else "")
        + "".join(f"; warning: {w}" for w in summary.warnings)
    )
    data = {
        "source": path,
        "exit_code": 0,
        "output": [str(p) for p in written],
        "frames": summary.frames,
        "targets": summary.targets,
        "vertices": summary.vertices,
        "bytes": size,
        "seconds": round(seconds, 3),
        "fallback_vertex_frames": summary.fallback_vertex_frames,
        "limb_axis": summary.limb_axis,
        "warnings": summary.warnings,
    }
    return FileResult(path, 0, line, data)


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
    axis = f", {summary.limb_axis}" if summary.limb_axis else ""
    click.echo(
        f"{written[0]}: {sum(summary.frames.values())} frames ({frames}), {summary.targets} targets, "
        f"{summary.vertices} vertices, {total} bytes, {seconds:.2f} s{axis}",
        err=True,
    )
    for warning in summary.warnings:
        click.echo(f"  warning: {warning}", err=True)
    if summary.fallback_vertex_frames:
        click.echo(
            f"  {summary.fallback_vertex_frames} vertex-frames had an ill-conditioned skinning matrix "
            "(pseudo-inverse fallback)",
            err=True,
        )
    for part, size in size_breakdown(written[0]).items():
        click.echo(f"  {part}: {size} bytes", err=True)


def _source_fps(source) -> float:
    """The frame rate a bake samples at when ``--fps`` is not given: the input's own (a USD's timeCodesPerSecond)."""
    fps = default_fps(source)
    if not 0 < fps <= MAX_FPS:
        raise InputError(
            f"timeCodesPerSecond {fps:g} is above the {MAX_FPS:g} frames per second a bake samples at; give --fps",
            source.source_path,
        )
    return fps
