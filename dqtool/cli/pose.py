"""``dqtool pose``: skin one frame of an asset with any method and write the posed mesh."""

from __future__ import annotations

from pathlib import Path

import click

from .. import posed as posed_outputs
from ..io import files, meshfiles
from ..skinning.pipeline import frame_time, limb_axis_notes, pose_asset
from .common import check_compress, compress_option, echo_warnings, load_asset, save_asset
from .skinning_options import (
    animation_option,
    check_time_options,
    collect_method_options,
    method_options,
    resolve_animation,
    time_options,
)

POINT_SUFFIXES = (".npy", ".obj", ".ply")


@click.command()
@click.argument("asset", type=click.Path(dir_okay=False))
@time_options
@animation_option
@method_options
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output: .npy (float32 (N, 3) world positions), .obj, .ply, or .glb/.gltf (static mesh).",
)
@compress_option
def command(
    asset, seconds, frame, fps, animation_key, method, strength, polynomial, axis, extra_options, output, compress
):
    """Pose ASSET at one time and write the skinned mesh to OUTPUT.

    The .npy output holds the world-space positions of every skinned primitive: node-index order, then primitive
    order, then vertex order.
    """
    check_time_options(seconds, frame, fps)
    check_compress(output, compress)
    source = load_asset(asset)
    animation_index = resolve_animation(source, animation_key)
    when = seconds if seconds is not None else frame_time(source, animation_index, frame, fps)
    options = collect_method_options(strength, polynomial, axis, extra_options)
    result = pose_asset(source, method, animation_index, [when], options)
    posed_outputs.check_posed_finite(source, result, when)
    write_posed(source, result, Path(output), (asset,), animation_index, when, compress)
    vertices = sum(item.deformed.positions.shape[1] for item in result)
    axis_note, axis_warnings = limb_axis_notes(result)
    echo_warnings(axis_warnings)
    click.echo(
        f"{output}: {vertices} vertices posed with {method} at {when:.6g} s" + (f", {axis_note}" if axis_note else ""),
        err=True,
    )


def write_posed(source, result, output: Path, inputs, animation_index, when: float, compress=None) -> None:
    suffix = output.suffix.lower()
    if suffix == ".npy":
        with files.atomic_output(output, inputs) as staged:
            meshfiles.write_npy(staged, posed_outputs.stacked_points(result))
    elif suffix in (".obj", ".ply"):
        positions, triangles, normals = posed_outputs.merged_mesh(source, result)
        writer = meshfiles.write_obj if suffix == ".obj" else meshfiles.write_ply
        with files.atomic_output(output, inputs) as staged:
            writer(staged, positions, triangles, normals)
    else:
        save_asset(posed_outputs.static_asset(source, result, animation_index, when), output, inputs, compress=compress)
