"""The ``dqtool`` command group: global options, plugin commands, and the exit-code contract.

Exit codes: 0 success; 1 a check found problems (``validate``); 2 a usage or input error, reported as one line on
stderr that names the file and what is wrong.  ``--debug`` shows the traceback instead, with the same exit code.
SIGINT and SIGTERM stop the command through the same cleanup (no partial or temporary file is left), print one
line and exit 130 and 143 (:mod:`dqtool.interrupts`).
"""

from __future__ import annotations

import atexit
import os
import re
import sys
import traceback

import click

from .. import __version__, plugins
from ..errors import DqtoolError
from ..interrupts import Interrupted, interruptible

EXIT_OK, EXIT_INPUT = 0, 2  # 1 (a check found problems) is validate's to return
BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1"}
"""Set for a command unless the user set them, before numpy loads: the matrix products on dqtool's numpy path are
small blocks, where OpenBLAS's second thread only spins beside the work (a 3,138-vertex bake: 0.51 CPU seconds
against 0.34 with one thread, and slower on the clock), and the compiled kernels run threads of their own."""


class DqtoolGroup(click.Group):
    """A click group that turns every failure into one stderr line and exit code 2 (unless ``--debug``).

    Plugins (and so every command) are loaded when a command is first looked up, not at import: ``dqtool
    --version`` needs none of them.  Built-in commands are :class:`dqtool.cli.lazy.LazyCommand` stand-ins,
    imported when they run.
    """

    _plugin_commands_added = False

    def _add_plugin_commands(self) -> None:
        if not self._plugin_commands_added:
            add_plugin_commands(self)
            self._plugin_commands_added = True  # only once every plugin's are in: an interrupted run retries

    def list_commands(self, ctx):
        self._add_plugin_commands()
        return super().list_commands(ctx)

    def get_command(self, ctx, cmd_name):
        from .lazy import resolved

        self._add_plugin_commands()
        command = super().get_command(ctx, cmd_name)
        if command is None:
            return None
        real = resolved(command)
        if real is not command:
            self.commands[cmd_name] = real
        return real

    def main(self, args=None, **kwargs):
        from .session import Session

        for name, value in BLAS_THREADS.items():
            os.environ.setdefault(name, value)
        args = list(sys.argv[1:] if args is None else args)
        kwargs["standalone_mode"] = False
        session = kwargs.setdefault("obj", Session())
        debug = "--debug" in args
        try:
            with interruptible():
                result = super().main(args, **kwargs)
        except Interrupted as stopped:  # SIGINT or SIGTERM, after every cleanup on the way out ran
            _say(stopped.line())
            sys.exit(stopped.exit_code)
        except click.exceptions.Exit as done:
            _say_reader_warnings(session, done.exit_code in (EXIT_OK, 1))
            sys.exit(done.exit_code)
        except click.Abort:
            click.echo("dqtool: aborted", err=True)
            sys.exit(EXIT_INPUT)
        except click.UsageError as error:
            hint = f" (see '{error.ctx.command_path} --help')" if error.ctx else ""
            _say(f"{error.format_message()}{hint}")
            sys.exit(EXIT_INPUT)
        except click.ClickException as error:
            _say(error.format_message())
            sys.exit(EXIT_INPUT)
        except DqtoolError as error:
            if debug:
                _traceback_and_exit()
            for line in error.lines():
                _say(line)
            sys.exit(EXIT_INPUT)
        except Exception as error:  # anything unforeseen still gets one line, not a traceback
            if debug:
                _traceback_and_exit()
            _say(f"internal error: {error.__class__.__name__}: {error} (rerun with --debug)")
            sys.exit(EXIT_INPUT)
        _say_reader_warnings(session)
        sys.exit(result if isinstance(result, int) else EXIT_OK)


_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def _say(line: str) -> None:
    """``dqtool: LINE`` on stderr, on one line whatever it holds: a newline or other control character (from a
    file name, say) is shown escaped."""
    click.echo("dqtool: " + _CONTROL.sub(lambda m: repr(m.group())[1:-1], line), err=True)


def _say_reader_warnings(session, say: bool = True) -> None:
    """Say the readers' warnings held back in the session (a command that failed drops them)."""
    if say and getattr(session, "diagnostics", None) is not None:
        for warning in session.diagnostics.warnings:
            _say(f"warning: {warning}")


def _traceback_and_exit() -> None:
    """``--debug``: the traceback of the error being handled on stderr, and still exit code 2."""
    traceback.print_exc()
    sys.exit(EXIT_INPUT)


class MemorySize(click.ParamType):
    """A size in bytes written ``4GiB``, ``500MB`` or a plain number (``dqtool.io.memory.parse_size``)."""

    name = "size"

    def convert(self, value, param, ctx):
        from ..io.memory import parse_size

        if isinstance(value, int):
            return value
        try:
            return parse_size(value)
        except ValueError as error:
            self.fail(str(error), param, ctx)


@click.group(cls=DqtoolGroup)
@click.version_option(__version__, "--version", prog_name="dqtool")
@click.option("--debug", is_flag=True, help="Show tracebacks instead of one-line errors (the exit code stays 2).")
@click.option(
    "--allow-external-paths",
    is_flag=True,
    help="Read buffers and layers an asset names outside its own folder (refused by default).",
)
@click.option(
    "--max-memory",
    "max_memory",
    type=MemorySize(),
    default=None,
    metavar="SIZE",
    help="Refuse an input that would need more memory than this, e.g. 4GiB or 500MB "
    "[default: half the machine's physical memory].",
)
@click.pass_context
def cli(context: click.Context, debug: bool, allow_external_paths: bool, max_memory: int | None) -> None:
    """Dual quaternion skinning with bulge compensation for skinned glTF and USD assets.

    Exit codes: 0 ok, 1 a check found problems, 2 usage or input error.
    """
    from ..io.options import ReadOptions
    from .session import Session

    session = context.ensure_object(Session)
    session.read_options = ReadOptions(allow_external_paths=allow_external_paths, max_memory=max_memory)


def add_plugin_commands(group: click.Group) -> None:
    """Every plugin's commands, built-ins first; a name already taken is reported on stderr and not replaced."""
    owners: dict[str, str] = {}
    for owner, commands in plugins.plugin_commands():
        for name, command in commands.items():
            if name in owners:
                click.echo(
                    f"dqtool: warning: plugin {owner!r}: command {name!r} is already provided by "
                    f"{owners[name]!r}; skipped",
                    err=True,
                )
                continue
            owners[name] = owner
            group.add_command(command, name=name)


def run() -> None:
    """The ``dqtool`` program (the console script and ``python -m dqtool``): the command, then a quick exit.

    When a command has finished, its outputs are written, closed and renamed into place; what is left is the
    interpreter's teardown of every module (numpy's, usd-core's, dqtool's) and usd-core's C++ static state, about
    20 ms of a 0.3 s USD bake.  So the process leaves with ``os._exit`` from an ``atexit`` handler registered
    before any other, which therefore runs after all of them and after Python has waited for non-daemon threads;
    stdout and stderr are flushed first.  An exit with a message, an uncaught exception, or a flush that fails
    (a closed pipe) leaves the normal way.  In-process callers (``cli.main``, click's test runner) are unaffected.
    """
    status: dict[str, int] = {}
    atexit.register(_leave_now, status)
    try:
        cli(prog_name="dqtool")
    except SystemExit as done:
        if done.code is None or isinstance(done.code, int):
            status["code"] = done.code or 0
        raise


def _leave_now(status: dict[str, int]) -> None:
    if "code" not in status:
        return
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        return
    os._exit(status["code"])
