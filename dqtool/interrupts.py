"""SIGINT and SIGTERM as one exception, so both leave through the same cleanup as any error.

Python turns SIGINT into ``KeyboardInterrupt`` but lets SIGTERM kill the process on the spot, which left a writer's
temporary folder (hundreds of MB for a point cache) beside the output.  Inside :func:`interruptible` both raise
:class:`Interrupted` instead: every ``finally`` and context manager on the way out runs (``dqtool.io.files``
removes its staging folder), and the CLI prints one line and exits with the shell's code for the signal (130 for
SIGINT, 143 for SIGTERM).  A second signal while that cleanup runs is ignored, so the cleanup finishes.  Inside
:func:`held` a signal waits until the block is done (the renames that put a write's files in place: all or none).
Blocking the signal would not do: a signal sent to the process goes to any thread that does not block it, and
usd-core and the skinning kernels run threads of their own.

usd-core and numpy run C++ and C code between Python bytecodes: a signal that arrives there is acted on when that
call returns (a crate file being written is finished, then removed with its folder).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_state: dict = {"held": 0, "pending": []}


class Interrupted(BaseException):
    """The command was stopped by a signal (a ``BaseException``, so ``except Exception`` does not swallow it).

    Args:
        signum: the signal number.
    """

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    def line(self) -> str:
        return f"interrupted by {signal.Signals(self.signum).name}"


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """Within the block SIGINT and SIGTERM raise :class:`Interrupted` (once); the previous handlers come back after.

    Outside the main thread, where Python cannot set handlers, the block runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    raised = []

    def handler(signum, frame):
        if raised:  # a second signal must not cut the cleanup the first one started short
            return
        raised.append(signum)
        if _state["held"]:
            _state["pending"].append(signum)
            return
        raise Interrupted(signum)

    previous = {signum: signal.signal(signum, handler) for signum in SIGNALS}
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


@contextlib.contextmanager
def held() -> Iterator[None]:
    """Within the block a signal :func:`interruptible` handles waits: :class:`Interrupted` is raised when the block
    ends (at once if it ended with an error of its own)."""
    _state["held"] += 1
    try:
        yield
    finally:
        _state["held"] -= 1
        if not _state["held"] and _state["pending"]:
            signum = _state["pending"].pop()
            _state["pending"].clear()
            raise Interrupted(signum)


def idle_worker() -> None:
    """A pool worker between files: SIGINT (a terminal's Ctrl-C reaches every process) is the parent's to act on,
    SIGTERM (the parent stopping it) ends it; during a file :func:`interruptible` applies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
