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
- :class:`Gate`: where a reader's checks report.  One definition of each check serves both modes: the check raises
  its :class:`~dqtool.errors.InputError`; a reader runs it inside ``gate.checking(kind, pointer)``, which lets the
  error through in strict mode and, in lenient mode, records it and goes on (the reader then skips the object, or
  builds no model when the object is one the model cannot do without).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import InputError, ModelSkipped, UnparseableError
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
MAX_PROBLEMS = 1000
"""Problems a collector keeps; past them it only counts (a file of a million broken nodes gives a report of a
thousand findings and a count, not a million)."""


@dataclass
class Diagnostics:
    """What the reads and writes of one command had to say, in the order they said it.

    Attributes:
        warnings: one line each: a repair a reader made, something a writer could not keep.
        problems: in lenient mode, what the gate would have refused (:class:`Problem`), at most MAX_PROBLEMS.
        omitted: problems found past MAX_PROBLEMS, counted only.
    """

    warnings: list[str] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    omitted: int = 0

    def warn(self, line: str) -> None:
        self.warnings.append(line)

    def problem(self, kind: str, error: InputError | str, pointer: str = "") -> None:
        """Record a refusal (an :class:`InputError` or its message) as a problem of ``kind`` (one of ``KINDS``)."""
        if kind not in KINDS:
            raise ValueError(f"unknown problem kind {kind!r} (one of {', '.join(KINDS)})")
        if len(self.problems) >= MAX_PROBLEMS:
            self.omitted += 1
            return
        message = error.message if isinstance(error, InputError) else str(error)
        self.problems.append(Problem(kind, message, pointer))


class Gate:
    """The sink of one read's checks (see the module docstring).

    Args:
        options: ``options.lenient`` picks the mode.
        diagnostics: where a lenient read records its problems (a fresh collector when None).
        path: the file, for :meth:`stop_if_unbuildable`'s error.
    """

    def __init__(self, options: ReadOptions, diagnostics: Diagnostics | None, path: str):
        self.lenient = options.lenient
        self.diagnostics = diagnostics if diagnostics is not None else Diagnostics()
        self.path = path
        self.blocking = 0

    @property
    def leaves_to_rules(self) -> bool:
        """Whether a problem that one of ``validate``'s rules reports on the model (a negative or missing weight, a
        singular or non-finite inverse bind matrix, a duplicate joint, a joint index out of range) is let through
        into the model instead of being refused: so in lenient mode."""
        return self.lenient

    def checking(self, kind: str, pointer: str = "", *, blocks_model: bool = True) -> Checking:
        """A context in which an :class:`InputError` is refused (strict) or recorded as a problem of ``kind`` (the
        error's own ``kind`` when it has one) about the object at ``pointer`` (lenient).  ``blocks_model``: a
        recorded problem leaves no model to build (:meth:`stop_if_unbuildable`); False for an object the model
        does not hold (an image) or one the reader leaves out when it is broken."""
        return Checking(self, kind, pointer, blocks_model)

    def stop_if_unbuildable(self) -> None:
        """Raise :class:`~dqtool.errors.ModelSkipped` when a problem recorded so far leaves no model to build."""
        if self.blocking:
            lines = [f"{self.path}: {problem.message}" for problem in self.diagnostics.problems]
            raise ModelSkipped(lines, self.path)


class Checking:
    """The context :meth:`Gate.checking` returns; true from ``__exit__`` means the error was recorded."""

    def __init__(self, gate: Gate, kind: str, pointer: str, blocks_model: bool):
        self.gate, self.kind, self.pointer, self.blocks_model = gate, kind, pointer, blocks_model
        self.failed = False

    def __enter__(self) -> Checking:
        return self

    def __exit__(self, kind, error, traceback) -> bool:
        if not self.gate.lenient or not isinstance(error, InputError) or isinstance(error, UnparseableError):
            return False
        if isinstance(error, ModelSkipped):
            return False
        self.gate.diagnostics.problem(error.kind or self.kind, error, self.pointer)
        self.gate.blocking += self.blocks_model
        self.failed = True
        return True
