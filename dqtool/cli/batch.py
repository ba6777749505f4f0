"""The options and printing of the commands that take many files (``validate``, ``bake --out-dir``).

The engine is :mod:`dqtool.batch`: this module turns ``--jobs``, ``--scheduler`` and ``--glob`` into its calls and
prints one line per file as each finishes (a progress bar below them on a terminal).  A file that fails gives
exit code 2 and its one-line error as its result, and the others go on; the command's exit code is the worst of
them (0 ok, 1 a check found problems, 2 an error).

The global options reach the workers as a value, not as process state: a command puts its
:class:`~dqtool.io.options.ReadOptions` among the task's arguments (``read_options``), which are pickled to the
worker with the path.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import click

from ..batch import FileJob, FileResult, cores, make_executor, run_files
from ..batch.files import reader_of
from ..errors import UsageError

__all__ = ["FileResult", "batch_options", "cores", "report", "run"]


def batch_options(function):
    """``--jobs``, ``--scheduler``, ``--upload`` and ``--glob``."""
    function = click.option(
        "--upload",
        is_flag=True,
        help="With --scheduler, for workers that do not share this machine's storage: send each file's bytes "
        "(and the files it refers to) and write the outputs here.",
    )(function)
    function = click.option(
        "--glob",
        "pattern",
        metavar="PATTERN",
        default=None,
        help="With a folder as ASSET: only the files whose path under it matches (e.g. '*.glb', '*/model.usd').",
    )(function)
    return parallel_options(function)


def parallel_options(function):
    """``--jobs`` and ``--scheduler``: where a command's many items (files, a cohort's subjects) run."""
    function = click.option(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="Send each item to the workers of this Dask scheduler (tcp://HOST:PORT; needs dqtool[distributed]).",
    )(function)
    return click.option(
        "--jobs",
        "-j",
        type=click.IntRange(min=1),
        default=None,
        help="Items (files, subjects) processed at once on this machine [default: the number of cores].",
    )(function)


def run(
    task: Callable[..., FileResult],
    paths: Sequence[str],
    kwargs: dict[str, Any],
    jobs: int | None = None,
    scheduler: str | None = None,
    per_file: Sequence[dict[str, Any]] | None = None,
    upload: bool = False,
    companions: Callable[[str], list[str]] | None = None,
) -> Iterator[FileResult]:
    """Each file's ``task(path, **kwargs, **per_file[i])`` result as it finishes, on ``jobs`` local processes or
    the Dask ``scheduler`` (``upload``: the files travel as bytes, with ``companions(path)`` besides each
    file's own references, :mod:`dqtool.batch.upload`)."""
    if jobs is not None and scheduler:
        raise UsageError(
            "--jobs counts processes on this machine; with --scheduler the cluster's workers run the files"
        )
    check_upload(upload, scheduler)
    debug = bool(click.get_current_context().find_root().params.get("debug"))
    job = FileJob(task, kwargs, debug=debug)
    if not scheduler:  # loaded once here, the local workers fork with them (0.05 s each otherwise)
        from .. import plugins

        for registry in (plugins.readers, plugins.writers, plugins.skinning_methods):
            registry()
    executor = make_executor(jobs, scheduler, kind=reader_of)
    if upload:
        from ..batch.upload import Uploading
        from . import session

        allow_external = session.current().read_options.allow_external_paths
        executor = Uploading(executor, allow_external, companions)
    return run_files(job, list(paths), executor, per_file)


def check_upload(upload: bool, scheduler: str | None) -> None:
    """Refuse ``--upload`` without ``--scheduler`` (one line)."""
    if upload and not scheduler:
        raise UsageError("--upload sends the files to the workers of a Dask cluster: give --scheduler ADDRESS too")


def report(results: Iterator[FileResult], output_format: str, total: int) -> int:
    """Print one line per result (text, or one JSON object per line); returns the worst exit code."""
    from .common import progress

    worst = 0
    with progress("files", total) as advance:
        for result in results:
            if output_format == "json":
                click.echo(json.dumps(result.data, separators=(",", ":")))
            else:
                click.echo(result.line, err=result.exit_code == 2)  # an error stays one line on stderr
            worst = max(worst, result.exit_code)
            advance()
    return worst
