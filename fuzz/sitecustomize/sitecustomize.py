"""Loaded by a dqtool subprocess the fuzzer or the corpus tests start (``PYTHONPATH`` names this folder): records
every file Python opens outside ``DQTOOL_FUZZ_ROOT`` (and the Python installation) into ``DQTOOL_FUZZ_OUTSIDE_LOG``,
one path a line. Silent otherwise: it must not change what dqtool prints."""

import os
import sys

_root = os.environ.get("DQTOOL_FUZZ_ROOT")
_log = os.environ.get("DQTOOL_FUZZ_OUTSIDE_LOG")
if _root and _log:
    sys.path.insert(0, os.environ.get("DQTOOL_FUZZ_REPO", ""))
    from fuzz import guard as _guard

    sys.path.pop(0)
    _guard.RECORDER.case_root = os.path.realpath(_root).rstrip("/") + "/"
    _guard.RECORDER.extra = tuple(
        os.path.realpath(p).rstrip("/") + "/" for p in os.environ.get("DQTOOL_FUZZ_ALLOW", "").split(os.pathsep) if p
    )
    _log_file = open(_log, "a", encoding="utf-8")  # opened before the hook, so it is not recorded

    def _record(event, args):
        if event == "open" and args:
            before = len(_guard.RECORDER.seen)
            _guard.RECORDER.check(args[0])
            for path in _guard.RECORDER.seen[before:]:
                _log_file.write(path + "\n")
                _log_file.flush()

    sys.addaudithook(_record)
