"""Running a native decoder on untrusted bytes in a forked child, so that a crash in it is a refusal, not a crash.

:func:`run_in_child` forks; the child runs the function and sends its result back pickled through a pipe, then
leaves with ``os._exit`` (no ``atexit`` handler, no buffer flushed twice); the parent reads the pipe, waits, and
turns a child killed by a signal (:class:`ChildCrashed`), one that raised (:class:`ChildFailed`), or one still
running after the timeout (it is then killed; :class:`ChildTimedOut`) into an exception.  The parent wakes the
moment the child closes the pipe: a child that takes a millisecond costs a millisecond.  What the child runs must
take no lock another thread of the parent could hold (see :mod:`dqtool.io.usd.probe`, which forks for the same
reason): a decoder working on bytes it was given does not.
Where there is no ``os.fork`` (Windows) the function runs in this process.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import pickle
import select
import signal
import time
import warnings
from collections.abc import Callable
from typing import Any

TIMEOUT = 60.0
"""Seconds a child may take: generous for a loaded machine; decoding a character takes milliseconds."""


class ChildFailed(Exception):
    """The function crashed, raised, or did not finish; ``str()`` says which, for a message."""


class ChildCrashed(ChildFailed):
    """The child was killed by a signal (a crash in native code) or left without sending a result."""


class ChildTimedOut(ChildFailed):
    """The child was still running at the timeout, and was killed."""


def run_in_child(function: Callable[[], Any], what: str, timeout: float = TIMEOUT) -> Any:
    """``function()``'s result, computed in a forked child.

    Args:
        function: takes nothing, returns something picklable.
        what: names the work in a failure's message.
        timeout: seconds before the child is killed.

    Raises:
        ChildCrashed: the child was killed by a signal.
        ChildTimedOut: it ran past ``timeout``.
        ChildFailed: it raised (its message).
    """
    if not hasattr(os, "fork"):
        try:
            return function()
        except Exception as exc:  # the decoder's own refusal of its input, whatever its class
            raise ChildFailed(str(exc) or type(exc).__name__) from None
    read_end, write_end = os.pipe()
    with warnings.catch_warnings():  # Python 3.12+ warns of fork in a process with threads (see the docstring)
        warnings.simplefilter("ignore", DeprecationWarning)
        pid = os.fork()
    if pid == 0:
        os.close(read_end)
        _child(function, write_end)
    os.close(write_end)
    try:
        payload = _read_all(read_end, time.monotonic() + timeout)
    finally:
        os.close(read_end)
    status = _reap(pid, payload is None)
    if payload is None:
        raise ChildTimedOut(f"{what} did not finish in {timeout:.3g} s")
    if os.WIFSIGNALED(status) or not payload:
        raise ChildCrashed("the decoder crashed")
    ok, result = pickle.loads(payload)
    if not ok:
        raise ChildFailed(result)
    return result


def _child(function: Callable[[], Any], write_end: int) -> None:
    """The forked child: compute, send ``(ok, result or message)``, leave (never returns)."""
    try:
        faulthandler.disable()  # a crash here is the parent's to report, in one line
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent acts on a Ctrl-C and kills the child
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        quiet = os.open(os.devnull, os.O_WRONLY)
        os.dup2(quiet, 1)
        os.dup2(quiet, 2)
        try:
            message = pickle.dumps((True, function()), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # the decoder's own refusal, sent to the parent as text
            message = pickle.dumps((False, str(exc) or type(exc).__name__))
        with os.fdopen(write_end, "wb") as pipe:
            pipe.write(message)
    finally:
        os._exit(0)


def _read_all(fd: int, deadline: float) -> bytes | None:
    """Everything written to the pipe until the child closes it, or None at the deadline."""
    chunks = []
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        ready, _, _ = select.select([fd], [], [], min(left, 1.0))
        if not ready:
            continue
        chunk = os.read(fd, 1 << 20)
        if not chunk:
            return b"".join(chunks)
        chunks.append(chunk)


def _reap(pid: int, kill: bool) -> int:
    """The child's exit status, after killing it when ``kill``."""
    if kill:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    return os.waitpid(pid, 0)[1]
