"""Many files in one command: which files (folders expanded), where each one's output goes, and one result each.

- :func:`expand_inputs`: a folder stands for every glTF/USD asset under it (``--glob`` narrows), in name order.
- :func:`plan_outputs`: the output of each input in ``--out-dir``, at its path relative to the folder the inputs
  have in common, so ``fox/model.glb`` and ``robot/model.glb`` give ``out/fox/model.glb`` and
  ``out/robot/model.glb``; two inputs mapping to one output, or an output that is an input, are refused before
  any work.
- :func:`output_folder`: the folders an output needs, made when its file starts, gone again if it fails.
- :func:`run_files`: ``task(path, **kwargs)`` for every file on an executor (:mod:`dqtool.batch.executors`),
  the largest files first, yielding each file's :class:`FileResult` as it finishes.
"""

from __future__ import annotations

import contextlib
import os
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import Any

from ..errors import DqtoolError, UsageError


@dataclass
class FileResult:
    """What one file gave: its exit code, a text line and a JSON object for ``--format json``."""

    path: str
    exit_code: int
    line: str
    data: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def failed(cls, path: str, message: str) -> FileResult:
        """Exit code 2 and the one-line ``message`` (which names the file)."""
        return cls(path, 2, message, {"source": path, "exit_code": 2, "error": message})


def readable_suffixes() -> tuple[str, ...]:
    from .. import plugins

    return tuple(sorted(plugins.readers()))


def expand_inputs(
    given: Sequence[str], pattern: str | None = None, skip: Sequence[str] = ()
) -> tuple[list[str], list[str]]:
    """The files ``given`` names, and the folder each one counts from (for :func:`plan_outputs`).

    A file stays as given (its folder counts); a folder becomes every file under it with a readable suffix whose
    path relative to it matches ``pattern`` (``PurePath.match``: ``*.glb`` at any depth, ``*/model.glb``), sorted,
    spelled as the folder was plus the relative path, counting from the folder.  Hidden files and folders (a
    write's staging folder) and anything under a folder of ``skip`` (the output folder) are left out.

    Raises:
        UsageError: a folder holds no such file.
    """
    suffixes = readable_suffixes()
    skipped = [Path(s).absolute() for s in skip]
    files, roots = [], []
    for spelled in given:
        folder = Path(spelled)
        if not folder.is_dir():
            files.append(spelled)
            roots.append(os.path.dirname(os.path.abspath(spelled)))
            continue
        found = [
            str(folder / relative)
            for relative in _assets_under(folder, suffixes, skipped)
            if pattern is None or PurePath(relative).match(pattern)
        ]
        if not found:
            narrowed = f" matching --glob {pattern!r}" if pattern else ""
            raise UsageError(f"no glTF or USD file{narrowed} in the folder", spelled)
        files += found
        roots += [os.path.abspath(spelled)] * len(found)
    return files, roots


def _assets_under(folder: Path, suffixes: tuple[str, ...], skipped: list[Path]) -> list[str]:
    """Paths relative to ``folder`` of the readable files under it, sorted."""
    found = []
    for top, folders, names in os.walk(folder):
        here = Path(top)
        folders[:] = [f for f in folders if not f.startswith(".") and (here / f).absolute() not in skipped]
        found += [
            os.path.relpath(here / name, folder)
            for name in names
            if not name.startswith(".") and Path(name).suffix.lower() in suffixes
        ]
    return sorted(found)


def plan_outputs(files: Sequence[str], roots: Sequence[str], out_dir: str, suffix: str | None = None) -> list[str]:
    """The output path of each of ``files`` in ``out_dir``: its path relative to the folder ``roots`` share.

    ``suffix`` replaces each file's own (``.usdz``), when given.

    Raises:
        UsageError: two files would write one output (naming both), or an output would be one of the inputs.
    """
    common = os.path.commonpath(roots)
    outputs = []
    for spelled in files:
        relative = Path(os.path.relpath(os.path.abspath(spelled), common))
        outputs.append(str(Path(out_dir) / (relative.with_suffix(suffix) if suffix else relative)))
    taken: dict[str, str] = {}
    inputs = {os.path.normcase(os.path.abspath(f)): f for f in files}
    for spelled, output in zip(files, outputs):
        key = os.path.normcase(os.path.abspath(output))
        if key in taken:
            raise UsageError(f"{taken[key]} and {spelled} would both be written to {output}; nothing written")
        if key in inputs:
            raise UsageError(f"--out-dir {out_dir} holds the input itself: it would be overwritten", inputs[key])
        taken[key] = spelled
    return outputs


@contextlib.contextmanager
def output_folder(output: str) -> Iterator[None]:
    """Make the folders ``output`` needs; those made are removed again when the block fails (or is interrupted)
    and left them empty, so a file that gives no output leaves no trace in ``--out-dir``."""
    made = []
    folder = Path(output).parent
    while not folder.exists():
        made.append(folder)
        folder = folder.parent
    for folder in reversed(made):
        folder.mkdir(exist_ok=True)
    try:
        yield
    except BaseException:
        for folder in made:
            with contextlib.suppress(OSError):  # not empty: another file's output is in it
                folder.rmdir()
        raise


@dataclass(frozen=True)
class FileJob:
    """One file's work as a picklable callable: ``task(path, **kwargs)``, any failure turned into the file's
    result.  What the file is read with (the command's :class:`~dqtool.io.options.ReadOptions`) travels in
    ``kwargs`` like every other setting."""

    task: Callable[..., FileResult]
    kwargs: dict[str, Any]
    debug: bool = False

    def __call__(self, item: tuple[str, dict[str, Any]]) -> FileResult:
        path, own = item
        return guarded(self.task, path, {**self.kwargs, **own}, self.debug)


def guarded(task: Callable[..., FileResult], path: str, kwargs: dict[str, Any], debug: bool = False) -> FileResult:
    """``task(path, **kwargs)``, with any failure turned into the file's result (exit code 2, one line)."""
    from ..interrupts import interruptible

    try:
        with interruptible():
            return task(path, **kwargs)
    except DqtoolError as error:
        return FileResult.failed(path, str(error) if error.path else f"{path}: {error}")
    except Exception as error:  # one file's unforeseen failure must not stop the others
        message = f"{path}: internal error: {error.__class__.__name__}: {error}"
        if debug:
            message += "\n" + traceback.format_exc()
        return FileResult.failed(path, message)


def run_files(
    job: FileJob, paths: Sequence[str], executor, per_file: Sequence[dict[str, Any]] | None = None
) -> Iterator[FileResult]:
    """Each file's result as it finishes; the largest files are handed out first, so no core is left with a
    big one at the end.

    Args:
        job: the work for one file.
        paths: the files.
        executor: a :class:`dqtool.batch.executors.LocalPool` or ``DaskCluster``.
        per_file: keyword arguments for each file's task besides ``job.kwargs`` (its output, say).
    """
    from .executors import Lost  # here: a one-file command plans its output without loading the pool

    per_file = per_file or [{}] * len(paths)
    order = sorted(range(len(paths)), key=lambda i: -_size(paths[i]))
    items = [(paths[i], per_file[i]) for i in order]
    for index, outcome in executor.map_as_completed(job, items):
        path = paths[order[index]]
        if isinstance(outcome, Lost):
            yield FileResult.failed(path, f"{path}: not done: {outcome.reason}")
        else:
            yield outcome


def reader_of(item: tuple[str, dict[str, Any]]) -> str:
    """The name of the reader a ``(path, kwargs)`` item's file goes through (``usd`` for ``.usda`` and ``.usdz``
    alike): the kind a local pool keeps on the same worker, so that fewer workers import usd-core."""
    from .. import plugins

    suffix = os.path.splitext(item[0])[1].lower()
    handler = plugins.readers().get(suffix)
    return handler.name if handler else suffix


def _size(path: str) -> int:
    try:
        return os.stat(path).st_size
    except OSError:
        return 0
