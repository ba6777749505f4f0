"""How a file is read, and where what a reader or writer has to say goes: :class:`ReadOptions` and
:class:`Diagnostics`, passed explicitly through :func:`dqtool.io.files.load` and :func:`~dqtool.io.files.save` to
the readers and writers (dqtool keeps no reading policy in module globals, so a library user can read two files
with two policies in one process).

- :class:`ReadOptions` (frozen, picklable: a batch hands it to its worker processes): whether references may
  resolve outside the asset's folder (:mod:`dqtool.io.paths`), the memory ceiling (:mod:`dqtool.io.memory`), and
  ``lenient``: ``dqtool validate``'s mode, where what the input gate would refuse is recorded as a
  :class:`Problem` instead of stopping the read.
- :class:`Diagnostics`: one collector per command (or per read), holding the warning lines (what a reader
  repaired or a writer could not keep) and, in lenient mode, the problems.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import InputError
from .memory import default_ceiling


@dataclass(frozen=True)
class ReadOptions:
    """The policy of a read.

    Attributes:
        allow_external_paths: follow references (buffers, images, layers) out of the asset's folder (the global
            ``--allow-external-paths`` flag).
        max_memory: the memory ceiling in bytes (``--max-memory``); None for :func:`dqtool.io.memory.default_ceiling`.
        lenient: record what the input gate refuses as problems in the :class:`Diagnostics` and read on where the
            reader can (``validate``); other commands read strictly.
    """

    allow_external_paths: bool = False
    max_memory: int | None = None
    lenient: bool = False

    @property
    def memory_ceiling(self) -> int:
        """The ceiling in bytes in force for this read."""
        return default_ceiling() if self.max_memory is None else int(self.max_memory)


STRICT = ReadOptions()
"""The default: the asset's folder only, the default ceiling, every problem refused."""


@dataclass(frozen=True)
class Problem:
    """One thing the input gate refuses, recorded in lenient mode.

    Attributes:
        kind: what part of the file it concerns: ``structure`` (types, required properties, enums, counts),
            ``references`` (indices and files the asset names), ``accessors`` (the binary layout), ``values`` (the
            decoded numbers), ``memory`` (above the ceiling); ``dqtool.rig.rules`` gives each its rule code.
        message: the refusal's line, without the file.
        pointer: a JSON pointer to the object concerned (``/skins/0``), or ``""``.
    """

    kind: str
    message: str
    pointer: str = ""


KINDS = ("structure", "references", "accessors", "values", "memory")


@dataclass
class Diagnostics:
    """What the reads and writes of one command had to say, in the order they said it.

    Attributes:
        warnings: one line each: a repair a reader made, something a writer could not keep.
        problems: in lenient mode, what the gate would have refused (:class:`Problem`).
    """

    warnings: list[str] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)

    def warn(self, line: str) -> None:
        self.warnings.append(line)

    def problem(self, kind: str, error: InputError | str, pointer: str = "") -> None:
        """Record a refusal (an :class:`InputError` or its message) as a problem of ``kind`` (one of ``KINDS``)."""
        if kind not in KINDS:
            raise ValueError(f"unknown problem kind {kind!r} (one of {', '.join(KINDS)})")
        message = error.message if isinstance(error, InputError) else str(error)
        self.problems.append(Problem(kind, message, pointer))
