"""Errors the CLI turns into one line on stderr and exit code 2 (see ``dqtool.cli.main``)."""

from __future__ import annotations


class DqtoolError(Exception):
    """A problem with the user's input or request: shown as one line, never as a traceback.

    Args:
        message: what is wrong and, where known, where (joint, accessor, vertex).
        path: the file concerned, or None.
    """

    def __init__(self, message: str, path: str | None = None):
        super().__init__(message)
        self.message = message
        self.path = path

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message

    def lines(self) -> list[str]:
        """The lines the CLI prints, each as ``dqtool: LINE`` on stderr (one, unless a subclass collects several)."""
        return [str(self)]


class InputError(DqtoolError):
    """The input file cannot be read or does not hold what the command needs.

    Args:
        kind: what part of the file the problem concerns, where the code raising it knows (``references`` for a
            file or index an asset names, ``memory`` for the ceiling, ...: ``dqtool.io.options.KINDS``);
            ``validate``'s lenient read records the problem under it.
    """

    def __init__(self, message: str, path: str | None = None, kind: str | None = None):
        super().__init__(message, path)
        self.kind = kind


class UnparseableError(InputError):
    """The file is not of its format at all (not JSON, not a GLB container, not a USD layer): nothing in it can be
    checked, so even ``validate`` refuses it (exit code 2)."""


class UsageError(DqtoolError):
    """The options given do not make sense together or for this input."""


class PluginError(DqtoolError):
    """A plugin registered something the host cannot use (a duplicate name, a wrong ``register`` call)."""


class InputErrors(InputError):
    """Several problems found at once (a measurement file, a profile, a fit's targets), one line each.

    Args:
        problems: every problem, each a full line (naming its file and, where known, its line).
    """

    def __init__(self, problems: list[str], path: str | None = None):
        super().__init__("\n".join(problems), path)
        self.problems = list(problems)

    def __str__(self) -> str:
        return "\n".join(self.problems)

    def lines(self) -> list[str]:
        return list(self.problems)


class ModelSkipped(InputErrors):
    """A lenient read (``ReadOptions(lenient=True)``) found problems that leave no model to build: every problem
    is in the read's :class:`dqtool.io.options.Diagnostics`, one line each here."""
