"""Helpers shared by the command modules: output formats, progress bars, option parsing."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import click

from ..errors import UsageError


def __getattr__(name: str) -> Any:
    """``stdout_console`` and ``stderr_console``, rich consoles made when first used: importing rich costs a command
    that prints no table or bar (a bake to a file) a tenth of a second."""
    if name not in ("stdout_console", "stderr_console"):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return _console(name)


def _console(name: str) -> Any:
    if name not in globals():
        from rich.console import Console

        globals()[name] = Console(soft_wrap=True) if name == "stdout_console" else Console(stderr=True)
    return globals()[name]


def format_option(*choices: str, default: str = "text"):
    """A ``--format`` option with the given choices."""
    return click.option(
        "--format",
        "output_format",
        type=click.Choice(choices),
        default=default,
        show_default=True,
        help="Output format.",
    )


def echo_json(data: Any) -> None:
    click.echo(json.dumps(data, indent=2, sort_keys=False))


@contextmanager
def progress(description: str, total: int) -> Iterator[Any]:
    """A rich progress bar on stderr, only when stderr is a terminal; yields ``advance(n)``."""
    if not sys.stderr.isatty():
        yield lambda n=1: None
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeRemainingColumn(),
        console=_console("stderr_console"),
        transient=True,
    ) as bar:
        task = bar.add_task(description, total=total)
        yield lambda n=1: bar.advance(task, n)


@contextmanager
def no_progress(description: str, total: int) -> Iterator[Any]:
    """:func:`progress`'s signature, showing nothing (a file of a batch, which has one bar for all its files)."""
    yield lambda n=1: None


def load_asset(path, read_options=None) -> Any:
    """``dqtool.io.files.load`` with the run's read options (or ``read_options``, a batch worker's); what the
    reader repaired or noticed on the way in is said on stderr when the command has finished (or dropped, when
    it refuses: :class:`dqtool.cli.session.Session`)."""
    from ..io import files
    from . import session

    current = session.current()
    return files.load(path, read_options or current.read_options, current.diagnostics)


COMPRESSIONS = ("meshopt", "meshopt-lossless")
GLTF_SUFFIXES = (".glb", ".gltf")


def compress_option(function):
    """A ``--compress`` option (passed as ``compress``) for a command that writes glTF."""
    return click.option(
        "--compress",
        type=click.Choice(COMPRESSIONS),
        default=None,
        help="glTF output: EXT_meshopt_compression; meshopt rounds vertex, morph and animation floats to 16 bits "
        "(error <= 3.1e-5 of each vector), meshopt-lossless keeps every byte (docs/bake.md).",
    )(function)


def check_compress(output, compress: str | None) -> None:
    """Refuse ``--compress`` for an output that is not glTF.

    Raises:
        UsageError: naming the output.
    """
    from pathlib import Path

    if compress is not None and Path(output).suffix.lower() not in GLTF_SUFFIXES:
        raise UsageError(f"--compress {compress} applies to .glb and .gltf output", str(output))


def save_asset(asset, output, inputs=(), **options) -> list:
    """``dqtool.io.files.save``, with the writer's own warnings (what it could not keep) said on stderr; a
    ``compress`` option is refused for an output that is not glTF and dropped when it is None."""
    from ..io import files
    from ..io.options import Diagnostics

    check_compress(output, options.get("compress"))
    if options.get("compress", 0) is None:
        del options["compress"]
    diagnostics = Diagnostics()
    written = files.save(asset, output, inputs=inputs, diagnostics=diagnostics, **options)
    echo_warnings(diagnostics.warnings)
    return written


def echo_warnings(warnings: list[str]) -> None:
    for warning in warnings:
        click.echo(f"dqtool: warning: {warning}", err=True)
