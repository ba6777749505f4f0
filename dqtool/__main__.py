"""``python -m dqtool`` runs the command line."""

from dqtool.cli.main import cli

cli(prog_name="dqtool")
