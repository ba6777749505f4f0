"""SIGINT and SIGTERM as one exception, so both leave through the same cleanup as any error.

Python turns SIGINT into ``KeyboardInterrupt`` but lets SIGTERM kill the process on the spot, which left a writer's
temporary folder (hundreds of MB for a point cache) beside the output.  Inside :func:`interruptible` both raise
:class:`Interrupted` instead: every ``finally`` and context manager on the way out runs (``dqtool.io.files``
removes its staging folder), and the CLI prints one line and exits with the shell's code for the signal (130 for
SIGINT, 143 for SIGTERM).  A second signal while that cleanup runs is ignored, so the cleanup finishes.

usd-core and numpy run C++ and C code between Python bytecodes: a signal that arrives there is acted on when that
call returns (a crate file being written is finished, then removed with its folder).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)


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
        if not raised:  # a second signal must not cut the cleanup the first one started short
            raised.append(signum)
            raise Interrupted(signum)

    previous = {signum: signal.signal(signum, handler) for signum in SIGNALS}
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def idle_worker() -> None:
    """A pool worker between files: SIGINT (a terminal's Ctrl-C reaches every process) is the parent's to act on,
    SIGTERM (the parent stopping it) ends it; during a file :func:`interruptible` applies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
