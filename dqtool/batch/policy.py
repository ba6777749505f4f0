"""The read policy a worker applies before its first file: the parent's ``--allow-external-paths`` and
``--max-memory``.

Readers take these from module globals today (:mod:`dqtool.io.paths`, :mod:`dqtool.io.memory`), which a worker
process does not inherit when it is spawned or runs on another machine.  :func:`current_policy` captures them in
the parent as a small picklable value and :func:`apply_policy` sets them in the worker; these two functions are
the only place the batch engine touches that state.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ReadPolicy:
    """What a reader may open and how much memory an input may ask for.

    Attributes:
        allow_external_paths: references out of an asset's folder are followed.
        max_memory: the ``--max-memory`` ceiling in bytes, or None for the default.
    """

    allow_external_paths: bool = False
    max_memory: int | None = None


def current_policy() -> ReadPolicy:
    """The policy this process reads with (the CLI's global flags)."""
    from ..io.memory import explicit_ceiling
    from ..io.paths import external_paths_allowed

    return ReadPolicy(external_paths_allowed(), explicit_ceiling())


def apply_policy(policy: ReadPolicy) -> None:
    """Read with ``policy`` in this process from now on (a worker, before its files)."""
    from ..io import memory, paths

    paths.allow_external_paths(policy.allow_external_paths)
    memory.set_ceiling(policy.max_memory)
