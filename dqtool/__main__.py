"""``python -m dqtool`` runs the command line."""

from dqtool.cli.main import run

run()
