"""SIGTERM and SIGINT at any moment leave no partial or temporary file.

Each test starts a bake in a subprocess, waits until the writer's temporary file exists beside the output (the
issue saw SIGTERM leave a 245-376 MB one while a USD file was written), sends the signal, and checks the exit code
(130 for SIGINT, 143 for SIGTERM), the one stderr line and that the output folder is left empty.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
WAIT = 240.0  # seconds for the temporary file to appear on a loaded machine


@pytest.fixture(scope="module")
def big_rig(tmp_path_factory) -> Path:
    """A folder with ``rig.gltf`` (+ ``rig.bin``) and ``rig.usda``: a 10,000-vertex bent cylinder, so that writing
    its point cache takes long enough to be interrupted."""
    from dqtool.io import files
    from fixtures.rigs import bent_cylinder

    folder = tmp_path_factory.mktemp("big")
    asset = bent_cylinder(rings=100, segments=100, frames=3)
    files.save(asset, folder / "rig.gltf")
    files.save(asset, folder / "rig.usda")
    return folder


def interrupted(args: list, out: Path, signum: int) -> tuple[int, str]:
    """Run ``python -m dqtool ARGS``; send ``signum`` once a temporary file exists in ``out``; (exit code, stderr)."""
    process = subprocess.Popen(
        [sys.executable, "-m", "dqtool", *map(str, args)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + WAIT
        while not any(out.glob("**/.*/*")):  # a staging folder, in out or (many files) in a folder of it
            assert process.poll() is None, f"finished before a temporary file was seen: {process.communicate()}"
            assert time.monotonic() < deadline, "no temporary file appeared"
            time.sleep(0.005)
        process.send_signal(signum)
        _, stderr = process.communicate(timeout=WAIT)
    finally:
        if process.poll() is None:
            process.kill()
    return process.returncode, stderr


BAKES = {
    "USD point cache from USD, SIGTERM": ("rig.usda", "cache.usdc", signal.SIGTERM),
    "USD point cache from USD, SIGINT": ("rig.usda", "cache.usdc", signal.SIGINT),
    "glTF morph targets, SIGTERM": ("rig.gltf", "baked.glb", signal.SIGTERM),
}


@pytest.mark.parametrize("case", sorted(BAKES))
def test_a_signal_mid_write_leaves_nothing(big_rig, tmp_path, case):
    source, output, signum = BAKES[case]
    out = tmp_path / "out"
    out.mkdir()
    code, stderr = interrupted(
        ["bake", big_rig / source, "-o", out / output, "--fps", "100", "--method", "lbs"], out, signum
    )
    assert code == 128 + signum, stderr
    assert stderr.strip().splitlines() == [f"dqtool: interrupted by {signal.Signals(signum).name}"]
    assert list(out.iterdir()) == [], "no partial output, no temporary file"


def test_sigterm_stops_a_many_file_bake_and_its_workers(big_rig, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    second = tmp_path / "second.usda"
    second.write_bytes((big_rig / "rig.usda").read_bytes())
    code, stderr = interrupted(
        ["bake", big_rig / "rig.usda", second, "--out-dir", out, "--jobs", "2", "--fps", "100", "--method", "lbs"],
        out,
        signal.SIGTERM,
    )
    assert code == 143, stderr
    assert stderr.strip().splitlines() == ["dqtool: interrupted by SIGTERM"]
    time.sleep(0.5)  # the workers' own cleanup, after the parent has gone
    assert list(out.iterdir()) == []


def write_gltf_and_bin(staging) -> None:
    (staging.path.parent / "a.bin").write_bytes(b"bin")
    staging.path.write_text("{}")


def test_a_signal_in_the_writer_removes_the_staging_folder(tmp_path):
    from dqtool.interrupts import Interrupted, interruptible
    from dqtool.io.files import atomic_folder

    with pytest.raises(Interrupted), interruptible(), atomic_folder(tmp_path / "a.gltf") as staging:
        write_gltf_and_bin(staging)
        os.kill(os.getpid(), signal.SIGTERM)
    assert list(tmp_path.iterdir()) == []


def test_the_commit_is_not_cut_in_two(tmp_path, monkeypatch):
    """A signal during the renames is held until every file is in place (a .gltf never lands without its .bin)."""
    from dqtool.interrupts import Interrupted, interruptible
    from dqtool.io.files import atomic_folder

    rename = os.replace

    def signalled_rename(source, target):
        os.kill(os.getpid(), signal.SIGTERM)
        rename(source, target)

    monkeypatch.setattr(os, "replace", signalled_rename)
    with pytest.raises(Interrupted), interruptible(), atomic_folder(tmp_path / "a.gltf") as staging:
        write_gltf_and_bin(staging)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bin", "a.gltf"]


def test_an_interrupted_cor_cache_write_leaves_no_temporary_file(tmp_path, monkeypatch):
    import numpy as np

    from dqtool.interrupts import Interrupted

    cache = pytest.importorskip("dqtool_cor.cache")
    monkeypatch.setenv("DQTOOL_CACHE_DIR", str(tmp_path))

    def interrupted_save(*args, **kwargs):
        raise Interrupted(signal.SIGTERM)

    monkeypatch.setattr(cache.np, "save", interrupted_save)
    with pytest.raises(Interrupted):
        cache.save("0123456789abcdef0123", np.zeros((4, 3)))
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []
