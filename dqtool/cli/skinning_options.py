"""Options shared by ``pose`` and ``bake``: the method, its parameters, and which animation."""

from __future__ import annotations

import click
import numpy as np

from ..errors import UsageError
from ..model import AXES as SIGNED_AXES
from ..model import Asset

AXES = tuple(SIGNED_AXES)


def method_options(function):
    """``--method`` and the options of the built-in methods, plus ``--option KEY=VALUE`` for any method."""
    decorators = [
        click.option("--method", default="dqs-bc", show_default=True, help="Skinning method (see 'dqtool methods')."),
        click.option(
            "--strength", default=None, help="dqs-bc, dqs-bcx, bulgefree: compensation strength s [default: 1.0]."
        ),
        click.option(
            "--polynomial",
            default=None,
            help="dqs-bc, dqs-bcx: preset paper|fit|errata or custom 'C1,C2' [default: paper].",
        ),
        click.option(
            "--axis",
            default=None,
            type=click.Choice(AXES + ("auto",)),
            help="dqs-bc, dqs-bcx, bulgefree: the signed local limb axis, or auto: detected per skin "
            "as 'validate --axis auto' does [default: auto].",
        ),
        click.option(
            "--option",
            "extra_options",
            multiple=True,
            metavar="KEY=VALUE",
            help="Any method option by name (repeatable), for plugin methods.",
        ),
    ]
    for decorator in reversed(decorators):
        function = decorator(function)
    return function


def collect_method_options(strength, polynomial, axis, extra_options) -> dict:
    """The raw option strings given on the command line, by parameter name (None: not given)."""
    options = {"strength": strength, "polynomial": polynomial, "axis": axis}
    for item in extra_options:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--option wants KEY=VALUE, got {item!r}")
        options[key.strip().replace("-", "_")] = value
    return options


def animation_option(function):
    return click.option(
        "--animation", "animation_key", default=None, help="Animation name or index [default: the first]."
    )(function)


def resolve_animation(asset: Asset, key) -> int | None:
    try:
        return asset.find_animation(key)
    except KeyError as error:
        raise UsageError(error.args[0], asset.source_path) from None


def time_options(function):
    """``--time``, ``--frame`` and ``--fps``: when to pose (see :func:`check_time_options`)."""
    decorators = [
        click.option("--time", "seconds", type=float, default=None, help="Time in seconds."),
        click.option("--frame", type=click.IntRange(min=0), default=None, help="Frame number (see --fps)."),
        click.option(
            "--fps",
            type=float,
            default=None,
            help="Frames per second for --frame [default: 30; USD input: its time codes].",
        ),
    ]
    for decorator in reversed(decorators):
        function = decorator(function)
    return function


def check_time_options(seconds: float | None, frame: int | None, fps: float | None) -> None:
    """Exactly one of ``--time`` and ``--frame``; ``--fps`` only with ``--frame``; a finite time.

    Raises:
        UsageError: otherwise.
    """
    if (seconds is None) == (frame is None):
        raise UsageError("give exactly one of --time or --frame")
    if fps is not None and frame is None:
        raise UsageError("--fps goes with --frame")
    if seconds is not None and not np.isfinite(seconds):
        raise UsageError(f"--time must be a finite number of seconds, got {seconds}")
