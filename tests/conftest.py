"""Shared test fixtures: where the shared assets are, a CLI runner, a scratch folder."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import pytest

# Methods that cache precomputed data on disk (the cor plugin) write into a scratch folder, not the user's cache.
os.environ.setdefault("DQTOOL_CACHE_DIR", tempfile.mkdtemp(prefix="dqtool-test-cache-"))

REPO = Path(__file__).resolve().parents[1]
SHARED_ASSETS = REPO.parent / "shared" / "assets"
GLTF_ASSETS = sorted(p for p in (SHARED_ASSETS / "gltf").glob("*/*") if p.suffix in (".gltf", ".glb"))
USD_ASSETS = sorted((SHARED_ASSETS / "usd").glob("*.usda"))


def asset_id(path: Path) -> str:
    return path.stem


@pytest.fixture
def run_cli():
    """Run ``dqtool ARGS`` in-process; returns (exit code, stdout, stderr)."""
    from click.testing import CliRunner

    from dqtool.cli.main import cli

    def run(*args: str):
        runner = CliRunner()
        result = runner.invoke(cli, [str(a) for a in args], catch_exceptions=False, standalone_mode=True)
        return result.exit_code, result.stdout, result.stderr

    return run


@contextmanager
def registered_plugin(plugin, name: str):
    """Register a test plugin with dqtool's plugin manager for the duration of a ``with`` block."""
    from dqtool import plugins

    plugins.load_plugins()
    plugins.pm.register(plugin, name=name)
    try:
        yield plugin
    finally:
        plugins.pm.unregister(plugin)
