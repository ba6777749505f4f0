"""Many files in one command (``validate A B C``, ``bake A B C --out-dir DIR``): a process pool, one result per file.

Each file runs on its own in a worker process (``--jobs N``, default the cores this process may use); a file that
fails gives exit code 2 and its one-line error as its result, and the others go on.  Results are printed in the
order the files were given, each as soon as it and the ones before it are done; the command's exit code is the
worst of them (0 ok, 1 a check found problems, 2 an error).

The global options reach the workers as a value, not as process state: a command puts its
:class:`~dqtool.io.options.ReadOptions` among the task's arguments (``read_options``), which are pickled to the
worker with the path.

A worker's skinning kernels get one thread when several workers share the cores, so the pool does not ask for
more threads than there are cores.
"""

from __future__ import annotations

import json
import os
import sys
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import click

from ..interrupts import idle_worker, interruptible


@dataclass
class FileResult:
    """What one file gave: its exit code, a text line and a JSON object for ``--format json``."""

    path: str
    exit_code: int
    line: str
    data: dict[str, Any] = field(default_factory=dict)


def cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def jobs_option(function):
    return click.option(
        "--jobs",
        "-j",
        type=click.IntRange(min=1),
        default=None,
        help="Files processed at once, each in its own process [default: the number of cores].",
    )(function)


def guarded(task: Callable[..., FileResult], path: str, kwargs: dict[str, Any], debug: bool = False) -> FileResult:
    """``task(path, **kwargs)``, with any failure turned into the file's result (exit code 2, one line)."""
    from ..errors import DqtoolError

    try:
        with interruptible():
            return task(path, **kwargs)
    except DqtoolError as error:
        message = str(error) if error.path else f"{path}: {error}"
        return FileResult(path, 2, message, {"source": path, "exit_code": 2, "error": message})
    except Exception as error:  # one file's unforeseen failure must not stop the others
        message = f"{path}: internal error: {error.__class__.__name__}: {error}"
        if debug:
            message += "\n" + traceback.format_exc()
        return FileResult(path, 2, message, {"source": path, "exit_code": 2, "error": message})


def _worker_init(threads: int) -> None:
    os.environ["DQTOOL_THREADS"] = str(threads)
    idle_worker()


def run(
    task: Callable[..., FileResult], paths: list[str], jobs: int | None, kwargs: dict[str, Any], debug: bool = False
) -> Iterator[FileResult]:
    """Yield each file's result in the order of ``paths``, running up to ``jobs`` files at once."""
    jobs = min(jobs or cores(), len(paths))
    if jobs <= 1:
        for path in paths:
            yield guarded(task, path, kwargs, debug)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    threads = max(1, cores() // jobs)
    # fork where there is one: a worker then starts without importing dqtool and numpy again (0.5 s each).  The
    # kernels make a fresh thread pool in a forked child (dqtool.skinning.kernels.run), so nothing the parent
    # started is waited on there.
    method = "fork" if sys.platform.startswith("linux") else "spawn"
    context = multiprocessing.get_context(method)
    with ProcessPoolExecutor(jobs, mp_context=context, initializer=_worker_init, initargs=(threads,)) as pool:
        futures = [pool.submit(guarded, task, path, kwargs, debug) for path in paths]
        try:
            for path, future in zip(paths, futures):
                try:
                    yield future.result()
                except Exception as error:  # the worker itself died (killed, out of memory)
                    message = f"{path}: internal error: the worker stopped: {error.__class__.__name__}: {error}"
                    yield FileResult(path, 2, message, {"source": path, "exit_code": 2, "error": message})
        except BaseException:  # interrupted: the files not started are not, the workers clean up what they write
            _stop_workers(pool)
            raise


def _stop_workers(pool) -> None:
    """Cancel the files not started and send SIGTERM to every worker (each removes what it was writing)."""
    import multiprocessing

    pool.shutdown(wait=False, cancel_futures=True)
    for child in multiprocessing.active_children():
        child.terminate()


def report(results: Iterator[FileResult], output_format: str) -> int:
    """Print one line per result (text, or one JSON object per line); returns the worst exit code."""
    worst = 0
    for result in results:
        if output_format == "json":
            click.echo(json.dumps(result.data, separators=(",", ":")))
        else:
            click.echo(result.line, err=result.exit_code == 2)  # an error stays one line on stderr
        worst = max(worst, result.exit_code)
    return worst
