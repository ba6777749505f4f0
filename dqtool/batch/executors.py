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

import warnings
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from .local import RETRIES, LocalPool, cores

__all__ = ["DaskCluster", "Executor", "LocalPool", "Lost", "cores", "make_executor"]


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


def make_executor(jobs: int | None = None, scheduler: str | None = None, kind: Callable[[Any], Hashable] | None = None):
    """A :class:`DaskCluster` when ``scheduler`` names one, else a :class:`~dqtool.batch.local.LocalPool` of
    ``jobs`` processes (``kind(item)``: which items share imports, for the pool's choice of worker)."""
    if scheduler:
        return DaskCluster(scheduler)
    return LocalPool(jobs, kind)


class DaskCluster:
    """Every item as a task on a Dask distributed cluster (``pip install 'dqtool[distributed]'``).

    The scheduler reschedules the task of a worker that died on another worker (Dask's
    ``distributed.scheduler.allowed-failures`` times); a task that still fails is reported as :class:`Lost`.
    The workers must be able to import dqtool (and the plugins the items use) and to read and write the paths
    the items name (or the items carry the files' bytes: :mod:`dqtool.batch.upload`): docs/batch.md says how.
    """

    def __init__(self, address: str, per_worker: int = 2):
        self.address = address
        self.per_worker = per_worker

    def map_as_completed(self, function, items):
        """Items are taken from ``items`` (indexed, in order) only as earlier ones finish: at most ``per_worker``
        per worker are on the cluster at once (an item holding a file's bytes is read when it is sent).

        An item travels inside its task rather than scattered to a worker first: the scheduler keeps it, so when
        the worker running it dies the task can run again elsewhere (scattered data would die with its worker).
        """
        client = connect(self.address)
        try:
            from distributed import as_completed

            futures: dict[Any, int] = {}  # on the cluster now -> index
            running, done = as_completed(), 0

            def fill() -> None:  # up to per_worker items for each worker the scheduler has now
                window = max(1, self.per_worker * len(client.scheduler_info(n_workers=-1).get("workers", {})))
                while len(futures) < window and len(futures) + done < len(items):
                    index = len(futures) + done  # the items sent so far
                    with warnings.catch_warnings():  # an uploaded file travels in its task, on purpose (see below)
                        warnings.filterwarnings("ignore", message="Sending large graph")
                        future = client.submit(function, items[index], pure=False, retries=RETRIES)
                    futures[future] = index
                    running.add(future)

            fill()
            try:
                for future in running:
                    index = futures.pop(future)
                    done += 1
                    try:
                        yield index, future.result()
                    except Exception as error:  # KilledWorker, or the function raised on every try
                        yield index, Lost(_dask_failure(error))
                    future.release()
                    fill()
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
