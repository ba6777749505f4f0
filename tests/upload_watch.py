"""A Dask worker preload (``dask worker --preload upload_watch``) for the ``--upload`` test: every file the worker's
Python opens under ``$DQTOOL_WATCHED`` (the client's folder) is appended to ``$DQTOOL_OPENS``, through an audit
hook (``sys.addaudithook``).  Files usd-core opens from C++ are not seen."""

from __future__ import annotations

import os
import sys


def dask_setup(worker) -> None:
    watched, log = os.environ.get("DQTOOL_WATCHED"), os.environ.get("DQTOOL_OPENS")
    if not (watched and log):
        return

    def record(event: str, args: tuple) -> None:
        if event not in ("open", "os.listdir", "os.scandir") or not args:
            return
        if isinstance(args[0], (str, bytes, os.PathLike)):
            opened = os.path.abspath(os.fsdecode(args[0]))
            if opened.startswith(watched):
                with open(log, "a", encoding="utf-8") as out:
                    out.write(opened + "\n")

    sys.addaudithook(record)
