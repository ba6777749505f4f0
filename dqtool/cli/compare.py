"""``dqtool compare``: every skinning method side by side on one frame, one picture and the figures."""

from __future__ import annotations

import importlib
from pathlib import Path

import click

from ..errors import DqtoolError, UsageError
from ..io import files
from ..skinning.pipeline import frame_time
from .common import echo_json, format_option, load_asset
from .skinning_options import animation_option, check_time_options, resolve_animation, time_options


@click.command()
@click.argument("asset", type=click.Path(dir_okay=False))
@time_options
@animation_option
@click.option(
    "--methods",
    default=None,
    metavar="A,B,...",
    help="Comma-separated skinning methods, default options [default: every registered method].",
)
@click.option("--joint", default=None, metavar="NAME", help="Joint to frame and measure [default: the most bent].")
@click.option(
    "--timing/--no-timing",
    default=True,
    show_default=True,
    help="Time each method and write its ms/frame; with --no-timing the PNG is a pure function of the input.",
)
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="The picture (.png).")
@format_option("text", "json")
def command(asset, seconds, frame, fps, animation_key, methods, joint, timing, output, output_format):
    """Pose ASSET at one time with several methods; draw one panel per method into OUTPUT and print the figures.

    Panels share one camera framed on the joint and one colour bar: radial change d - r in asset units (d: posed
    distance to the nearest posed bone segment, r: rest distance to the nearest rest bone segment).  Figures over
    the vertices within 2 joint radii of the joint, in joint radii: bulge (max, mean), collapse (min, mean); volume
    ratio (closed meshes), seam, time per frame.
    """
    check_time_options(seconds, frame, fps)
    if Path(output).suffix.lower() != ".png":
        raise UsageError("the picture must be a .png", output)
    render = picture_module()
    from ..compare import report, session

    chosen = session.resolve_methods(methods)
    source = load_asset(asset)
    animation_index = resolve_animation(source, animation_key)
    when = seconds if seconds is not None else frame_time(source, animation_index, frame, fps)
    comparison = session.compare(source, when, animation_index, chosen, joint, timing)
    with files.atomic_output(output, (asset,)) as staged:
        layout = render.render(comparison, staged)
    if output_format == "json":
        echo_json(report.as_json(comparison, output, layout))
    else:
        click.echo(report.text_table(comparison))
    click.echo(report.summary(comparison, output), err=True)


def picture_module():
    """:mod:`dqtool.compare.render`, which needs matplotlib (the ``compare`` extra).

    Raises:
        DqtoolError: matplotlib is not installed.
    """
    try:
        return importlib.import_module("dqtool.compare.render")
    except ImportError as error:
        raise DqtoolError(
            f"dqtool compare draws with matplotlib, which is missing ({error}): pip install 'dqtool[compare]'"
        ) from None
