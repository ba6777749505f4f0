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

from types import MappingProxyType

from ..lazy_names import lazy_names

_MODULE_OF = MappingProxyType(
    {
        **dict.fromkeys(("DaskCluster", "LocalPool", "Lost", "cores", "make_executor"), ".executors"),
        **dict.fromkeys(("FileJob", "FileResult", "expand_inputs", "guarded", "plan_outputs", "run_files"), ".files"),
    }
)
"""Where each name lives; imported on first use (PEP 562): a one-file command plans its output without loading
the worker pool."""

__all__ = sorted(_MODULE_OF)


__getattr__, __dir__ = lazy_names(__name__, _MODULE_OF)
