"""This machine's cores as an executor (:class:`LocalPool`): worker processes made once for a whole batch.

Each worker is forked (on Linux) as the batch starts and then serves items one at a time over a pipe, keeping
everything it imported for the items after: usd-core, pygltflib and the skinning modules are imported once per
worker, not once per file.  Forking right away measured faster than warming this process up first (importing
usd-core, doing the smallest file) and forking after: those imports then ran on one core while the others waited.

A free worker takes the next item (they come largest first) of a kind it has already done, else of a kind no
worker has done yet, else any: with ``kind`` telling USD files from glTF ones, one worker takes the USD files
and imports usd-core (0.3 s), the others never do unless the glTF files run out first.

A worker that dies (killed, out of memory) loses only the item it was running: that item is tried again on a new
worker, :data:`RETRIES` times, then reported as :class:`~dqtool.batch.executors.Lost`; the other workers go on.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

RETRIES = 1
"""Further tries an item gets after the process running it died."""


def cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class LocalPool:
    """Up to ``jobs`` items at once on this machine, each in one of ``jobs`` worker processes (one job: here).

    Each process's skinning kernels and numpy's BLAS get ``cores() // jobs`` threads, so the pool does not ask for
    more threads than there are cores (:func:`threads_each`).
    """

    def __init__(self, jobs: int | None = None, kind: Callable[[Any], Hashable] | None = None):
        self.jobs = jobs or cores()
        self.kind = kind

    def map_as_completed(self, function, items):
        jobs = min(self.jobs, len(items))
        if jobs <= 1:
            for index, item in enumerate(items):
                yield index, function(item)
            return
        kinds = [self.kind(item) if self.kind else None for item in items]
        with threads_each(max(1, cores() // jobs)):
            yield from _Batch(function, items, kinds, jobs).run()


@contextlib.contextmanager
def threads_each(threads: int) -> Iterator[None]:
    """Within the block this process and the workers forked from it use ``threads`` threads for the skinning
    kernels (``DQTOOL_THREADS``) and at most that many for numpy's BLAS (OpenBLAS keeps the count across a fork;
    a command starts it on one, :data:`dqtool.cli.main.BLAS_THREADS`, which this does not raise).

    Several processes each running a BLAS thread per core spin against each other: on 2 cores, 20 small bakes on
    2 processes took 40% more CPU time than with one BLAS thread each.
    """
    from threadpoolctl import threadpool_info, threadpool_limits

    blas = min([threads] + [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"])
    saved = os.environ.get("DQTOOL_THREADS")
    os.environ["DQTOOL_THREADS"] = str(threads)
    try:
        with threadpool_limits(limits=blas, user_api="blas"):
            yield
    finally:
        if saved is None:
            os.environ.pop("DQTOOL_THREADS", None)
        else:
            os.environ["DQTOOL_THREADS"] = saved


@dataclass
class _Worker:
    """A worker process, the pipe to it, the item it runs (an index, or None) and the kinds it has done."""

    process: Any
    pipe: Any
    running: int | None = None
    kinds: set = field(default_factory=set)


class _Batch:
    """One batch on ``count`` workers; yields ``(index, outcome)`` as items finish."""

    def __init__(self, function, items: Sequence[Any], kinds: list, count: int):
        self.function, self.items, self.kinds, self.count = function, items, kinds, count
        self.pending = list(range(len(items)))  # indices not started, in the order to start them
        self.tries = [0] * len(items)
        # fork where there is one: a worker starts with what this process has imported (numpy, dqtool); the
        # kernels make a fresh thread pool in a forked child (dqtool.skinning.kernels.run)
        import multiprocessing

        self.context = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        self.workers: list[_Worker] = []

    def run(self) -> Iterator[tuple[int, Any]]:
        from multiprocessing.connection import wait

        try:
            for _ in range(self.count):
                self.workers.append(self._start())  # one at a time: each closes the pipes of those before it
            while True:
                for worker in self.workers:
                    if worker.running is None and self.pending:
                        self._hand(worker)
                busy = [w for w in self.workers if w.running is not None]
                if not busy:
                    return
                ready = set(wait([w.pipe for w in busy] + [w.process.sentinel for w in busy]))
                for worker in busy:
                    if worker.pipe in ready or worker.process.sentinel in ready:
                        yield from self._collect(worker)
        finally:  # done, or interrupted: the workers stop (one running a file removes what it was writing)
            self._stop()

    def _start(self) -> _Worker:
        ours, theirs = self.context.Pipe()
        # a forked worker holds copies of this process's ends of every pipe made so far: it closes them, so that
        # each worker sees its pipe end when this process goes (the copies would keep it open)
        inherited = [ours, *(w.pipe for w in self.workers)] if self.context.get_start_method() == "fork" else []
        process = self.context.Process(target=_serve, args=(self.function, theirs, inherited))
        process.start()
        theirs.close()
        return _Worker(process, ours)

    def _hand(self, worker: _Worker) -> None:
        """Send ``worker`` the next item: of a kind it has done, else of one no worker has done, else the next."""
        done_somewhere = set().union(*(w.kinds for w in self.workers))
        choice = next((i for i in self.pending if self.kinds[i] in worker.kinds), None)
        if choice is None:
            choice = next((i for i in self.pending if self.kinds[i] not in done_somewhere), self.pending[0])
        self.pending.remove(choice)
        worker.running = choice
        worker.kinds.add(self.kinds[choice])
        worker.pipe.send((choice, self.items[choice]))

    def _collect(self, worker: _Worker) -> Iterator[tuple[int, Any]]:
        """The finished item of ``worker``; when it died instead, the item is tried again and the worker replaced."""
        index = worker.running
        try:
            if not worker.pipe.poll():
                raise EOFError
            finished, outcome = worker.pipe.recv()
        except (EOFError, OSError):
            worker.process.join(timeout=5)
            reason = f"the worker running it stopped ({_how(worker.process.exitcode)})"
            self._replace(worker)
            lost = self._lost(index, reason)
            if lost is not None:
                yield index, lost
            return
        worker.running = None
        yield finished, outcome

    def _replace(self, worker: _Worker) -> None:
        worker.pipe.close()
        fresh = self._start()
        worker.process, worker.pipe, worker.running, worker.kinds = fresh.process, fresh.pipe, None, set()

    def _lost(self, index: int, reason: str):
        """Put ``index`` back to be tried again first, or (out of tries) the ``Lost`` to report."""
        from .executors import Lost

        self.tries[index] += 1
        if self.tries[index] > RETRIES:
            return Lost(reason)
        self.pending.insert(0, index)
        return None

    def _stop(self) -> None:
        """End every worker: an idle one by telling it so, one still running an item by SIGTERM."""
        for worker in self.workers:
            if worker.running is not None and worker.process.is_alive():
                worker.process.terminate()
            else:
                with contextlib.suppress(OSError):  # it is gone already
                    worker.pipe.send(None)
            worker.pipe.close()
        for worker in self.workers:
            worker.process.join(timeout=30)


def _how(exit_code: int | None) -> str:
    if exit_code is not None and exit_code < 0:
        import signal

        return f"killed by {signal.Signals(-exit_code).name}"
    return f"exit code {exit_code}"


def _serve(function, pipe, inherited: list) -> None:
    """A worker: ``function(item)`` for every ``(index, item)`` it is sent, until it is sent None or the pipe
    closes (the parent is gone)."""
    from ..interrupts import Interrupted, idle_worker
    from .executors import Lost

    idle_worker()
    for connection in inherited:
        connection.close()
    while True:
        try:
            message = pipe.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        index, item = message
        try:
            outcome = function(item)
        except Interrupted:  # the batch is being stopped; what the item was writing is cleaned up already
            return
        except Exception as error:  # the function raised instead of returning its failure
            outcome = Lost(f"{error.__class__.__name__}: {error}")
        pipe.send((index, outcome))
