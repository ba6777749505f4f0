"""What the global options give every command of one ``dqtool`` run: the read options and the collector of the
readers' and writers' warnings (:class:`Session`, the click context object).

``dqtool`` makes one :class:`Session` per run (:class:`dqtool.cli.main.DqtoolGroup`), the group's callback fills in
the read options from ``--allow-external-paths`` and ``--max-memory``, and the commands read and write through
:func:`dqtool.cli.common.load_asset` and ``save_asset``, which take them from here.  A batch hands the read options
to its worker processes as a value (a :class:`~dqtool.io.options.ReadOptions` in each task's arguments).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import click

from ..io.options import STRICT, Diagnostics, ReadOptions


@dataclass
class Session:
    """One run's read options and the reader warnings said when the command has finished well.

    Attributes:
        read_options: from the global flags.
        diagnostics: the readers' warnings, held back until the command ends (a command that then refuses its
            input says so in one line, not after a warning).
    """

    read_options: ReadOptions = STRICT
    diagnostics: Diagnostics = field(default_factory=Diagnostics)


def current() -> Session:
    """The running command's session, or a default one outside a ``dqtool`` run (a function called as a library,
    a batch worker's task, which is given its read options as an argument)."""
    context = click.get_current_context(silent=True)
    found = context.find_object(Session) if context is not None else None
    return found if found is not None else Session()
