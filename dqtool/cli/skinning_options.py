"""Options shared by ``pose`` and ``bake``: the method, its parameters, and which animation."""

from __future__ import annotations


import click

from ..errors import UsageError
from ..model import AXES as SIGNED_AXES
from ..model import Asset

AXES = tuple(SIGNED_AXES)


def method_options(function):
    """``--method`` and the options of the built-in methods, plus ``--option KEY=VALUE`` for any method."""
    decorators = [
        click.option("--method", default="dqs-bc", show_default=True,
                     help="Skinning method (see 'dqtool methods')."),
        click.option("--strength", default=None, help="dqs-bc: compensation strength s [default: 1.0]."),
        click.option("--polynomial", default=None,
                     help="dqs-bc: preset paper|fit|errata or custom 'C1,C2' [default: paper]."),
        click.option("--axis", default=None, type=click.Choice(AXES),
                     help="dqs-bc: the signed local limb axis [default: +y]."),
        click.option("--option", "extra_options", multiple=True, metavar="KEY=VALUE",
                     help="Any method option by name (repeatable), for plugin methods."),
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
    return click.option("--animation", "animation_key", default=None,
                        help="Animation name or index [default: the first].")(function)


def resolve_animation(asset: Asset, key) -> int | None:
    try:
        return asset.find_animation(key)
    except KeyError as error:
        raise UsageError(error.args[0], asset.source_path) from None
