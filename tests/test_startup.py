"""Start-up: what each short command imports (--version needs none of the libraries; inspect and
validate on a small glTF import neither usd-core nor the skinning accelerator; a small glTF bake, with the
repository's plugins installed, imports none of the libraries it does not use, nor importlib.metadata)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from conftest import SHARED_ASSETS

from dqtool import discovery
from dqtool.default_plugins.commands import COMMANDS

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


def imported_modules(*args: str) -> tuple[int, set[str]]:
    """The exit code of ``dqtool ARGS`` run in a new process, and every module it imported (full names)."""
    result = subprocess.run([sys.executable, "-c", PROBE, *map(str, args)], capture_output=True, text=True, timeout=120)
    report = json.loads(result.stderr.strip().splitlines()[-1])
    return report["code"], set(report["modules"])


def imported(*args: str) -> tuple[int, set[str]]:
    """The exit code and the top-level packages imported."""
    code, modules = imported_modules(*args)
    return code, {name.split(".")[0] for name in modules}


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


UNUSED_BY_A_SMALL_GLTF_BAKE = {"rich", "pygltflib", "matplotlib", "xatlas", "scipy", "DracoPy", "email", *HEAVY}


def test_small_gltf_bake_imports_only_what_it_uses(tmp_path):
    code, modules = imported_modules("bake", SMALL, "-o", tmp_path / "out.glb", "--method", "dqs-bc")
    assert code == 0 and (tmp_path / "out.glb").stat().st_size > 0
    top_level = {name.split(".")[0] for name in modules}
    assert not top_level & UNUSED_BY_A_SMALL_GLTF_BAKE
    assert "importlib.metadata" not in modules  # the plugins' entry points are read without it
    assert "dqtool.skinning.kernels" not in modules  # a small bake is cheaper on numpy (accel.cheaper_on_kernels)
    installed = {"dqtool_cor", "dqtool_example", "dqtool_bulgefree"} & {
        ep.value.partition(":")[0] for ep in discovery.entry_points("dqtool")
    }
    assert installed <= top_level  # the installed plugins did load
    assert "dqtool.io.usd" not in modules
    assert "numpy.ma" not in modules  # np.unique imports it: 6 ms, kept off the bake's path
    other_commands = {f"dqtool.cli.{name}" for name in COMMANDS} - {"dqtool.cli.bake"}
    assert not modules & other_commands  # each command's module loads only when it runs


BLAS_THREADS = """
import json, sys
from dqtool.cli.main import cli
try:
    cli.main(sys.argv[1:], prog_name="dqtool")
except SystemExit:
    pass
from threadpoolctl import threadpool_info
print(json.dumps([pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]), file=sys.stderr)
"""


@pytest.mark.parametrize("chosen", [None, "2"])
def test_a_command_runs_numpy_blas_on_one_thread_unless_the_user_chose(tmp_path, chosen):
    env = {key: value for key, value in os.environ.items() if key != "OPENBLAS_NUM_THREADS"}
    if chosen is not None:
        env["OPENBLAS_NUM_THREADS"] = chosen
    args = ["bake", SMALL, "-o", tmp_path / "out.glb", "--method", "dqs"]
    done = subprocess.run(
        [sys.executable, "-c", BLAS_THREADS, *map(str, args)], capture_output=True, text=True, env=env
    )
    threads = json.loads(done.stderr.strip().splitlines()[-1])
    assert threads and set(threads) == {int(chosen or 1)}


FAST_EXIT = """
import sys

class Canary:
    def __del__(self):
        print("torn down", file=sys.stderr)

canary = Canary()
from dqtool.cli.main import run
sys.argv = ["dqtool", *sys.argv[1:]]
run()
"""


@pytest.mark.parametrize(("args", "code"), [(["--version"], 0), (["inspect", "missing.glb"], 2)])
def test_the_program_leaves_without_the_interpreters_teardown_and_keeps_its_exit_code(args, code):
    done = subprocess.run([sys.executable, "-c", FAST_EXIT, *args], capture_output=True, text=True, timeout=120)
    assert done.returncode == code
    assert "torn down" not in done.stderr  # module objects are not finalised: the process left with os._exit
    assert (done.stdout if code == 0 else done.stderr).strip()  # what it printed was flushed first


def test_the_whole_output_of_the_program_reaches_a_pipe():
    asset = SHARED_ASSETS / "gltf" / "CesiumMan" / "CesiumMan.glb"
    done = subprocess.run([sys.executable, "-m", "dqtool", "validate", "--format", "sarif", asset], capture_output=True)
    assert done.returncode == 1  # findings
    assert len(done.stdout) > 32_000  # several of stdout's buffers
    assert json.loads(done.stdout)["runs"][0]["results"]  # complete: flushed before os._exit
