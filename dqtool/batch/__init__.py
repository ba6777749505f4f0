"""The batch engine: many files (or subjects) in one command, on this machine's cores or a Dask cluster.

- :mod:`dqtool.batch.files`: which files a command's arguments name, where each one's output goes, one
  :class:`FileResult` per file.
- :mod:`dqtool.batch.executors`: :class:`LocalPool` (:mod:`dqtool.batch.local`: worker processes made once for
  a batch) and :class:`DaskCluster` (``--scheduler ADDRESS``) behind one method, ``map_as_completed``.
- :mod:`dqtool.batch.upload`: :class:`~dqtool.batch.upload.Uploading` wraps an executor whose workers do not share
  this machine's storage (``--upload``): each file's bytes go with its task and the outputs come back.

The CLI glue (options, printing) is :mod:`dqtool.cli.batch`.
"""

from __future__ import annotations

from .executors import DaskCluster, LocalPool, Lost, cores, make_executor
from .files import FileJob, FileResult, expand_inputs, guarded, plan_outputs, run_files

__all__ = [
    "DaskCluster",
    "FileJob",
    "FileResult",
    "LocalPool",
    "Lost",
    "cores",
    "expand_inputs",
    "guarded",
    "make_executor",
    "plan_outputs",
    "run_files",
]
