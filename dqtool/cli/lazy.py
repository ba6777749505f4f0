"""Commands imported when they are used, so that ``dqtool --version`` or ``dqtool inspect`` does not import every
command's libraries (numpy's heavier parts, the bake and rig modules, usd-core, the skinning kernels)."""

from __future__ import annotations

import importlib
from typing import Any

import click


class LazyCommand(click.Command):
    """Stands for the click command ``command`` of module ``module`` until something needs it.

    :class:`dqtool.cli.main.DqtoolGroup` swaps it for the real command when it resolves a name; anything else that
    reaches into it (a plain click group, a test) gets the real command's attributes.
    """

    def __init__(self, name: str, module: str):  # no click.Command.__init__: every attribute comes from the real one
        self.__dict__["name"] = name
        self.__dict__["_module"] = module
        self.__dict__["_real"] = None

    def load(self) -> click.Command:
        if self.__dict__["_real"] is None:
            self.__dict__["_real"] = importlib.import_module(self.__dict__["_module"]).command
        return self.__dict__["_real"]

    def __getattr__(self, attribute: str) -> Any:
        return getattr(self.load(), attribute)

    # the methods click calls on a command, handed to the real one
    def make_context(self, *args, **kwargs):
        return self.load().make_context(*args, **kwargs)

    def invoke(self, ctx):
        return self.load().invoke(ctx)

    def main(self, *args, **kwargs):
        return self.load().main(*args, **kwargs)

    def get_short_help_str(self, limit: int = 45) -> str:
        return self.load().get_short_help_str(limit)

    def get_help(self, ctx) -> str:
        return self.load().get_help(ctx)

    def get_usage(self, ctx) -> str:
        return self.load().get_usage(ctx)

    def get_params(self, ctx):
        return self.load().get_params(ctx)

    def to_info_dict(self, ctx):
        return self.load().to_info_dict(ctx)

    def shell_complete(self, ctx, incomplete):
        return self.load().shell_complete(ctx, incomplete)


def resolved(command: click.Command) -> click.Command:
    """The real command behind a :class:`LazyCommand` (any other command as it is)."""
    return command.load() if isinstance(command, LazyCommand) else command
