"""Start-up: what each short command imports (--version needs none of the libraries; inspect and
validate on a small glTF import neither usd-core nor the skinning accelerator)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import SHARED_ASSETS

SMALL = SHARED_ASSETS / "gltf" / "SimpleSkin" / "SimpleSkin.gltf"
HEAVY = ("pxr", "numba", "llvmlite")

PROBE = """
import json, sys
from dqtool.cli.main import cli
try:
    cli.main(sys.argv[1:], prog_name="dqtool")
except SystemExit as done:
    code = done.code
print(json.dumps({"code": code, "modules": sorted(sys.modules)}), file=sys.stderr)
"""


def imported(*args: str) -> tuple[int, set[str]]:
    result = subprocess.run([sys.executable, "-c", PROBE, *map(str, args)], capture_output=True, text=True, timeout=120)
    report = json.loads(result.stderr.strip().splitlines()[-1])
    return report["code"], {name.split(".")[0] for name in report["modules"]}


def test_version_imports_no_library():
    code, modules = imported("--version")
    assert code == 0
    assert not modules & {"numpy", "rich", "pygltflib", *HEAVY}


@pytest.mark.parametrize("command", ["inspect", "validate"])
def test_small_gltf_commands_import_neither_usd_nor_the_accelerator(command):
    code, modules = imported(command, SMALL)
    assert code in (0, 1)
    assert "numpy" in modules  # the command did run
    assert not modules & set(HEAVY)
