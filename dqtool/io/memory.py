"""The memory ceiling readers check their allocations against (the global ``dqtool --max-memory SIZE`` option).

A reader estimates what a file will cost before allocating it (the bytes of its buffers, the decoded arrays of its
accessors) and refuses with one :class:`~dqtool.errors.InputError` line when the estimate is above the ceiling, so
that a small file cannot make dqtool allocate until the kernel kills it.  The default ceiling is half the machine's
physical memory (:func:`default_ceiling`); ``--max-memory`` sets another, carried to the readers in
:class:`dqtool.io.options.ReadOptions` (``max_memory``).

Sizes are written ``4GiB``, ``500MB``, ``1.5 GB`` or a plain number of bytes (:func:`parse_size`): ``kB``, ``MB``,
``GB``, ``TB`` are powers of 1000, ``KiB``, ``MiB``, ``GiB``, ``TiB`` powers of 1024.
"""

from __future__ import annotations

import functools
import os
import re
from collections.abc import Callable
from types import MappingProxyType

from ..errors import InputError

FALLBACK_PHYSICAL_MEMORY = 8 << 30
"""What the machine is assumed to have when the system does not say (not Linux or macOS)."""
DEFAULT_SHARE = 0.5
"""Share of the physical memory a command may use by default."""
UNITS = MappingProxyType(
    {
        "": 1,
        "b": 1,
        "k": 1000,
        "kb": 1000,
        "mb": 1000**2,
        "gb": 1000**3,
        "tb": 1000**4,
        "kib": 1 << 10,
        "mib": 1 << 20,
        "gib": 1 << 30,
        "tib": 1 << 40,
    }
)
_SIZE = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*([A-Za-z]*)\s*$")


def physical_memory() -> int:
    """Bytes of physical memory, from ``os.sysconf`` (FALLBACK_PHYSICAL_MEMORY where it is not available)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return FALLBACK_PHYSICAL_MEMORY


@functools.cache
def default_ceiling() -> int:
    return int(physical_memory() * DEFAULT_SHARE)


def parse_size(text: str) -> int:
    """``"4GiB"`` -> 4294967296, ``"500MB"`` -> 500000000, ``"123"`` -> 123.

    Raises:
        ValueError: not a size (the message says what is accepted).
    """
    match = _SIZE.match(str(text))
    unit = match.group(2).lower() if match else None
    if unit not in UNITS:
        raise ValueError(
            f"{text!r} is not a size: write a number of bytes, or one with a unit such as 500MB or "
            "4GiB (kB, MB, GB, TB, KiB, MiB, GiB, TiB)"
        )
    size = int(float(match.group(1)) * UNITS[unit])
    if size <= 0:
        raise ValueError(f"{text!r}: the memory ceiling must be above zero")
    return size


def format_size(size: float) -> str:
    """Bytes in the largest binary unit that keeps the number at least 1 (``1.5 GiB``, ``512 B``)."""
    for unit, factor in (("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if size >= factor:
            return f"{size / factor:.3g} {unit}"
    return f"{int(size)} B"


def check(estimate: float, what: str, path: str | None, limit: int | None = None) -> None:
    """Refuse ``what`` when its estimated bytes are above the ceiling.

    Args:
        estimate: bytes the reader is about to need (a float: counts from a file can overflow an int64 product).
        what: the object and what it costs (``accessor 3: decoding 2^28 VEC3``), the start of the message.
        path: the file, for the message.
        limit: the ceiling in bytes (``ReadOptions.memory_ceiling``); None for :func:`default_ceiling`.

    Raises:
        InputError: one line with the estimate, the ceiling and how to raise it.
    """
    limit = default_ceiling() if limit is None else limit
    if not estimate <= limit:
        raise InputError(
            f"{what} needs about {format_size(estimate)} of memory, above the ceiling of "
            f"{format_size(limit)} (raise it with dqtool --max-memory SIZE)",
            path,
            kind="memory",
        )


class Budget:
    """What one read has charged against the ceiling so far: each allocation is checked with all before it.

    Args:
        path: the file being read, for messages.
        limit: the ceiling in bytes (``ReadOptions.memory_ceiling``); None for :func:`default_ceiling`.
    """

    def __init__(self, path: str | None, limit: int | None = None):
        self.path = path
        self.used = 0.0
        self.limit = default_ceiling() if limit is None else int(limit)

    def charge(self, estimate: float, what: str | Callable[[], str]) -> None:
        """Add ``estimate`` bytes for ``what`` (or a function that says it, called only for a refusal), refusing
        when the total goes above the ceiling."""
        if self.used + estimate <= self.limit:
            self.used += estimate
            return
        what = what() if callable(what) else what
        check(
            self.used + estimate,
            f"{what} (with what the file needed before)" if self.used else what,
            self.path,
            self.limit,
        )
