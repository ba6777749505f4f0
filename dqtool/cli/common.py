"""Helpers shared by the command modules: output formats, progress bars, option parsing."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import click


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


_reader_warnings: list[str] = []
"""What readers repaired or noticed, said when the command ends well (:func:`flush_reader_warnings`): a command
that then refuses its input says so in one line, not after a warning."""


def load_asset(path) -> Any:
    """``dqtool.io.files.load``; what the reader repaired or noticed on the way in is said on stderr when the
    command has finished (or dropped, when it refuses)."""
    from ..io import files

    asset = files.load(path)
    _reader_warnings.extend(asset.passthrough.get("warnings", []))
    return asset


def flush_reader_warnings(say: bool = True) -> None:
    """Say (or, for a command that failed, drop) the readers' warnings held back by :func:`load_asset`."""
    if say:
        echo_warnings(_reader_warnings)
    _reader_warnings.clear()


def save_asset(asset, output, inputs=(), **options) -> list:
    """``dqtool.io.files.save``, with the writer's own warnings (what it could not keep) said on stderr."""
    from ..io import files

    warnings = asset.passthrough.setdefault("warnings", [])
    already = len(warnings)
    written = files.save(asset, output, inputs=inputs, **options)
    echo_warnings(warnings[already:])
    return written


def echo_warnings(warnings: list[str]) -> None:
    for warning in warnings:
        click.echo(f"dqtool: warning: {warning}", err=True)
