"""Where the work of a batch runs: this machine's cores (:class:`LocalPool`) or a Dask cluster (:class:`DaskCluster`).

Both offer one method, ``map_as_completed(function, items)``: ``function(item)`` for every item, yielding
``(index, outcome)`` as each one finishes, where the outcome is what the function returned or a :class:`Lost`
when the process running it died and a second try died too.  ``function`` must be picklable (a module-level
function, or an instance of a module-level class such as :class:`dqtool.batch.files.FileJob`) and should turn its
own failures into its result: an exception it raises is reported as :class:`Lost` with its message.

Anything with a per-item plain function can use them (a cohort of subjects as well as a list of files)::

    for index, outcome in make_executor(jobs=4).map_as_completed(fit_subject, rows):
        ...
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

RETRIES = 1
"""Further tries an item gets after the process running it died (a killed worker, or out of memory)."""


@dataclass(frozen=True)
class Lost:
    """An item whose worker died (or whose function raised) on every try.

    Attributes:
        reason: one line saying what happened.
    """

    reason: str


class Executor(Protocol):
    def map_as_completed(self, function: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """``(index into items, function(item) or Lost)`` for every item, in the order they finish."""


def cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def make_executor(jobs: int | None = None, scheduler: str | None = None):
    """A :class:`DaskCluster` when ``scheduler`` names one, else a :class:`LocalPool` of ``jobs`` processes."""
    if scheduler:
        return DaskCluster(scheduler)
    return LocalPool(jobs)


class LocalPool:
    """Up to ``jobs`` items at once on this machine, each in one of ``jobs`` worker processes.

    The workers are made once for the whole batch, forked (on Linux) as soon as it starts: each one imports what
    its items need (usd-core for a USD file, ...) once, side by side with the others, and keeps it for every item
    after.  Forking right away measured faster than warming this process up first (importing usd-core, doing the
    smallest file) and forking after: the imports then ran on one core while the others waited.  Each worker holds
    at most two items (one running, one waiting), so none idles between items and none is handed a long queue the
    others could have shared.  Each process's skinning kernels and numpy's BLAS get ``cores() // jobs`` threads,
    so the pool does not ask for more threads than there are cores (:func:`threads_each`).  One job runs the
    items in this process, one after the other.
    """

    def __init__(self, jobs: int | None = None):
        self.jobs = jobs or cores()

    def map_as_completed(self, function, items):
        jobs = min(self.jobs, len(items))
        if jobs <= 1:
            for index, item in enumerate(items):
                yield index, function(item)
            return
        with threads_each(max(1, cores() // jobs)):
            yield from _Pool(function, items, jobs).run()


@contextlib.contextmanager
def threads_each(threads: int) -> Iterator[None]:
    """Within the block this process and the workers forked from it use ``threads`` threads for the skinning
    kernels (``DQTOOL_THREADS``) and for numpy's BLAS (OpenBLAS keeps the count across a fork).

    Several processes each running a BLAS thread per core spin against each other: on 2 cores, 20 small bakes on
    2 processes took 40% more CPU time than with one BLAS thread each.
    """
    from threadpoolctl import threadpool_limits

    saved = os.environ.get("DQTOOL_THREADS")
    os.environ["DQTOOL_THREADS"] = str(threads)
    try:
        with threadpool_limits(limits=threads, user_api="blas"):
            yield
    finally:
        if saved is None:
            os.environ.pop("DQTOOL_THREADS", None)
        else:
            os.environ["DQTOOL_THREADS"] = saved


class _Pool:
    """One batch on a pool of worker processes.  When a worker dies, the pool is broken for every item it held:
    those are tried again on a new pool, :data:`RETRIES` times."""

    def __init__(self, function, items, workers: int):
        self.function, self.items, self.workers = function, items, workers
        self.pending = list(range(len(items)))  # indices not started, in the order to start them
        self.tries = [0] * len(items)

    def run(self) -> Iterator[tuple[int, Any]]:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # fork where there is one: a worker starts with what this process has imported (numpy, dqtool); the
        # kernels make a fresh thread pool in a forked child (dqtool.skinning.kernels.run)
        method = "fork" if sys.platform.startswith("linux") else "spawn"
        context = multiprocessing.get_context(method)
        while self.pending:
            pool = ProcessPoolExecutor(self.workers, mp_context=context, initializer=_worker_init)
            try:
                yield from self._until_broken(pool)
            except BaseException:  # interrupted: the items not started are not, the workers clean up what they write
                _stop_workers(pool)
                raise
            pool.shutdown(wait=True, cancel_futures=True)

    def _until_broken(self, pool) -> Iterator[tuple[int, Any]]:
        """Run items until none is left or the pool broke (the items it held are put back in ``pending``)."""
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        running: dict = {}
        broken = False
        while self.pending or running:
            while not broken and self.pending and len(running) < 2 * self.workers:
                index = self.pending.pop(0)
                running[pool.submit(self.function, self.items[index])] = index
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                index = running.pop(future)
                try:
                    yield index, future.result()
                except BrokenProcessPool as error:
                    broken = True
                    outcome = self._lost(index, f"the worker stopped ({error})")
                    if outcome is not None:
                        yield index, outcome
                except Exception as error:  # the function raised instead of returning its failure
                    yield index, Lost(f"{error.__class__.__name__}: {error}")
            if broken and not running:
                return

    def _lost(self, index: int, reason: str) -> Lost | None:
        """Put ``index`` back to be tried again, or (out of tries) the :class:`Lost` to report."""
        self.tries[index] += 1
        if self.tries[index] > RETRIES:
            return Lost(reason)
        self.pending.insert(0, index)
        return None


def _worker_init() -> None:
    from ..interrupts import idle_worker

    idle_worker()  # DQTOOL_THREADS came with the environment


def _stop_workers(pool) -> None:
    """Cancel the items not started and send SIGTERM to every worker (each removes what it was writing)."""
    import multiprocessing

    pool.shutdown(wait=False, cancel_futures=True)
    for child in multiprocessing.active_children():
        child.terminate()


class DaskCluster:
    """Every item as a task on a Dask distributed cluster (``pip install 'dqtool[distributed]'``).

    The scheduler reschedules the task of a worker that died on another worker (Dask's
    ``distributed.scheduler.allowed-failures`` times); a task that still fails is reported as :class:`Lost`.
    The workers must be able to import dqtool (and the plugins the items use) and to read and write the paths
    the items name: docs/batch.md says how.
    """

    def __init__(self, address: str):
        self.address = address

    def map_as_completed(self, function, items):
        client = connect(self.address)
        try:
            from distributed import as_completed

            futures = {
                client.submit(function, item, pure=False, retries=RETRIES): index for index, item in enumerate(items)
            }
            try:
                for future in as_completed(futures):
                    index = futures[future]
                    try:
                        yield index, future.result()
                    except Exception as error:  # KilledWorker, or the function raised on every try
                        yield index, Lost(_dask_failure(error))
            except BaseException:
                client.cancel(list(futures))
                raise
        finally:
            client.close()


def connect(address: str):
    """A ``distributed.Client`` for the scheduler at ``address``.

    Raises:
        UsageError: distributed is not installed, or no scheduler answers at ``address`` (one line each).
    """
    from ..errors import UsageError

    try:
        from distributed import Client
    except ImportError:
        raise UsageError("--scheduler needs Dask: pip install 'dqtool[distributed]'") from None
    try:
        return Client(address, timeout=10)
    except (OSError, TimeoutError, ValueError) as error:
        raise UsageError(f"no Dask scheduler at {address}: {error}") from None


def _dask_failure(error: Exception) -> str:
    if error.__class__.__name__ == "KilledWorker":
        return "the workers running it died on every try"
    return f"{error.__class__.__name__}: {error}"
