"""Tasks the Dask tests send to the workers (importable there: the tests put this folder on their PYTHONPATH)."""

from __future__ import annotations

import os
import signal

from dqtool.batch import FileResult


def kill_on_poison(path: str) -> FileResult:
    """Kill the worker process running it (SIGKILL, as the kernel's out-of-memory killer does) when ``path`` is
    named ``poison``; any other file is fine."""
    if os.path.basename(path).startswith("poison"):
        os.kill(os.getpid(), signal.SIGKILL)
    return FileResult(path, 0, f"{path}: ok")


def kill_on_poison_item(item: tuple[str, dict]) -> FileResult:
    """:func:`kill_on_poison` of a ``(path, kwargs)`` item."""
    return kill_on_poison(item[0])
