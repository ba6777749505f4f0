"""``--scheduler``: files sent to a real Dask distributed cluster (a scheduler and two workers on 127.0.0.1, started
here and stopped after): outputs byte-identical to a local run, a worker killed mid-run loses no file, a file that
kills every worker it runs on is reported on its own line and the others go on."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

pytest.importorskip("distributed", reason="Dask distributed is not installed (pip install 'dqtool[distributed]')")

HERE = Path(__file__).parent
DASK = Path(sys.executable).with_name("dask")
DQTOOL = Path(sys.executable).with_name("dqtool")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def cluster(workers: int = 2, allowed_failures: int = 3, cwd: Path | None = None, **environment: str):
    """``(scheduler address, worker processes)``: a scheduler and ``workers`` workers (one thread each, under a
    nanny that restarts a worker process that died), each in its own process group, in the folder ``cwd`` with
    ``environment`` besides this process's (and the :mod:`upload_watch` preload); all stopped at the end."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
        DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=str(allowed_failures),
        **environment,
    )
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True, cwd=cwd)
    started = [
        subprocess.Popen(
            [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], **quiet
        )
    ]
    try:
        for _ in range(workers):
            command = [str(DASK), "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-dashboard"]
            command += ["--preload", "upload_watch"]
            started.append(subprocess.Popen(command, **quiet))
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(workers, timeout=120)
        yield address, started[1:]
    finally:
        for process in reversed(started):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGTERM)
        for process in reversed(started):
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()


def twenty_files(folder: Path) -> list[Path]:
    """20 small mixed rigs, ``assetNN/model.glb`` (one in four ``model.usdc``), of different sizes."""
    from dqtool.io import files
    from fixtures.rigs import bent_cylinder

    paths = []
    for i in range(20):
        path = folder / f"asset{i:02d}" / ("model.usdc" if i % 4 == 3 else "model.glb")
        path.parent.mkdir(parents=True)
        files.save(bent_cylinder(bend_deg=30.0 + 4 * i, rings=12 + 2 * i, segments=16, frames=31), path)
        paths.append(path)
    return paths


def bake(paths, out: Path, *flags) -> list[dict]:
    """``dqtool bake PATHS --out-dir OUT FLAGS --format json`` as a user runs it: the JSON results."""
    done = subprocess.run(
        [str(DQTOOL), "bake", *map(str, paths), "--out-dir", str(out), "--format", "json", *flags],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    return [json.loads(line) for line in done.stdout.splitlines()]


def outputs(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_cluster_bakes_byte_identical_to_a_local_run_and_survives_a_killed_worker(tmp_path):
    paths = twenty_files(tmp_path / "assets")
    bake(paths, tmp_path / "local", "--jobs", "1")
    local = outputs(tmp_path / "local")
    assert len(local) == 20
    with cluster() as (address, workers):
        results = bake(paths, tmp_path / "cluster", "--scheduler", address)
        assert sorted(r["source"] for r in results) == sorted(map(str, paths))
        assert outputs(tmp_path / "cluster") == local
        validated = subprocess.run(
            [str(DQTOOL), "validate", str(tmp_path / "assets"), "--scheduler", address], capture_output=True, text=True
        )
        here = subprocess.run([str(DQTOOL), "validate", str(tmp_path / "assets")], capture_output=True, text=True)
        assert validated.returncode == here.returncode
        assert (
            sorted(validated.stdout.splitlines()) == sorted(here.stdout.splitlines())
            and len(here.stdout.splitlines()) == 20
        )

        # the same 20 again, one worker killed (SIGKILL to its whole process group) once the first file is back
        out = tmp_path / "killed"
        command = [str(DQTOOL), "bake", *map(str, paths), "--out-dir", str(out), "--format", "json"]
        run = subprocess.Popen([*command, "--scheduler", address], stdout=subprocess.PIPE, text=True)
        first = run.stdout.readline()
        os.killpg(workers[0].pid, signal.SIGKILL)
        rest = run.stdout.read()
        assert run.wait(timeout=600) == 0
    results = [json.loads(line) for line in [first, *rest.splitlines()]]
    assert sorted(r["source"] for r in results) == sorted(map(str, paths))
    assert all(r["exit_code"] == 0 for r in results)
    assert outputs(out) == local


def test_a_file_that_kills_its_workers_is_reported_and_the_others_go_on(tmp_path):
    from dask_tasks import kill_on_poison

    from dqtool.batch import DaskCluster, FileJob, run_files

    paths = [str(tmp_path / f"file{i}.glb") for i in range(6)] + [str(tmp_path / "poison.glb")]
    with cluster(allowed_failures=1) as (address, _):
        started = time.perf_counter()
        results = list(run_files(FileJob(kill_on_poison, {}), paths, DaskCluster(address)))
    assert time.perf_counter() - started < 300
    by_path = {r.path: r for r in results}
    assert sorted(by_path) == sorted(paths)
    poisoned = by_path.pop(str(tmp_path / "poison.glb"))
    assert poisoned.exit_code == 2 and poisoned.line.startswith(f"{tmp_path / 'poison.glb'}: not done: ")
    assert "died" in poisoned.line and "\n" not in poisoned.line
    assert all(r.exit_code == 0 for r in by_path.values())


PNG = bytes.fromhex(
    "89504e470d0a1a0a0000000d4948445200000001000000010806000000"
    "1f15c4890000000d49444154789c6360000002000154a24f5d0000000049454e44ae426082"
)


def textured_gltf(folder: Path) -> Path:
    """``folder/asset90/rig.gltf``: its buffer in ``data.bin`` and its texture in ``../textures/tex.png``."""
    from dqtool.io.gltf import write_gltf
    from fixtures.rigs import bent_cylinder

    asset = bent_cylinder(rings=10, segments=6, frames=11)
    asset.passthrough["gltf"] = {
        "images": [{"uri": "../textures/tex.png"}],
        "textures": [{"source": 0}],
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
    }
    asset.meshes[0].primitives[0].material = 0
    (folder / "textures").mkdir(parents=True)
    (folder / "textures" / "tex.png").write_bytes(PNG)
    (folder / "asset90").mkdir()
    path = folder / "asset90" / "rig.gltf"
    write_gltf(asset, path)
    document = json.loads(path.read_text())
    (folder / "asset90" / "rig.bin").rename(folder / "asset90" / "data.bin")
    document["buffers"][0]["uri"] = "data.bin"
    path.write_text(json.dumps(document))
    return path


def dqtool_in(folder: Path, *arguments: str) -> subprocess.CompletedProcess:
    """``dqtool --allow-external-paths ARGUMENTS`` run in ``folder``."""
    command = [str(DQTOOL), "--allow-external-paths", *arguments]
    return subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=folder)


def test_uploaded_files_bake_byte_identical_on_workers_that_cannot_see_them(tmp_path):
    client, elsewhere = tmp_path / "client", tmp_path / "workers"
    elsewhere.mkdir()
    from dqtool.io import files
    from fixtures.rigs import bent_cylinder

    for path in twenty_files(client / "assets")[8:]:
        path.unlink()
    textured_gltf(client / "assets")
    (client / "assets" / "asset91").mkdir()
    files.save(bent_cylinder(rings=8, segments=8, frames=11), client / "assets" / "asset91" / "model.usda")
    (client / "assets" / "layered").mkdir()
    (client / "assets" / "layered" / "shot.usda").write_text("#usda 1.0\n(\n    subLayers = [@base.usda@]\n)\n")
    (client / "dqtool.toml").write_text('[validate]\nignore = ["DQ0"]\n', encoding="utf-8")
    good = ["--glob", "asset*/*"]  # every file but the layered shot.usda
    as_json = ["--format", "json"]
    here = dqtool_in(client, "bake", "assets", "--out-dir", "local", "--jobs", "1", *good)
    assert here.returncode == 0, here.stderr
    opens = tmp_path / "opens.txt"
    with cluster(cwd=elsewhere, DQTOOL_WATCHED=str(client), DQTOOL_OPENS=str(opens)) as (address, _):
        baked = dqtool_in(client, "bake", "assets", "--out-dir", "baked", "--scheduler", address, "--upload")
        validated = dqtool_in(client, "validate", "assets", "--scheduler", address, "--upload", *good, *as_json)
        shared = dqtool_in(client, "validate", "assets", "--scheduler", address, *good, *as_json)
        opened = opens.read_text() if opens.exists() else ""
        one = client / "assets" / "asset00" / "model.glb"
        assert dqtool_in(client, "validate", str(one), "--scheduler", address).returncode == 0
    assert opened == "", "a worker opened the client's files"
    assert str(one) in opens.read_text(), "the watch sees a worker open a file it was given by path"
    assert baked.returncode == 2
    refused = [line for line in baked.stderr.splitlines() if "shot.usda" in line]
    assert refused == [refused[0]] and refused[0].startswith("assets/layered/shot.usda: refers to 'base.usda'")
    assert "--upload" in refused[0] and baked.stderr.splitlines() == refused, "nothing else on stderr"
    assert outputs(client / "baked") == outputs(client / "local") and len(outputs(client / "local")) == 11
    lines = sorted(baked.stdout.splitlines())
    assert len(lines) == 10 and all(" -> baked/" in line and "dqtool-upload" not in line for line in lines)
    here = dqtool_in(client, "validate", "assets", *good, *as_json)
    assert validated.returncode == here.returncode
    rules = {len(json.loads(line)["rules"]) for line in validated.stdout.splitlines()}
    isolated = json.loads(dqtool_in(client, "validate", "assets/asset00/model.glb", "--isolated", *as_json).stdout)
    assert len(rules) == 1 and rules.pop() < len(isolated["rules"]), "dqtool.toml (ignore DQ0) went with every file"
    assert (
        sorted(validated.stdout.splitlines()) == sorted(here.stdout.splitlines())
        and len(here.stdout.splitlines()) == 10
    )
    assert shared.stdout != here.stdout, "the workers, in another folder, cannot read the files without --upload"


class Counted(list):
    """Items that record how many of them the executor has taken."""

    taken = 0

    def __getitem__(self, index):
        self.taken = max(self.taken, index + 1)
        return super().__getitem__(index)


def test_uploads_go_out_a_window_at_a_time_and_a_file_that_kills_its_workers_is_reported(tmp_path):
    from dask_tasks import kill_on_poison, kill_on_poison_item

    from dqtool.batch import DaskCluster, FileJob, run_files
    from dqtool.batch.upload import Uploading

    paths = [tmp_path / f"file{i}.glb" for i in range(6)] + [tmp_path / "poison.glb"]
    for path in paths:
        path.write_bytes(b"not read by the task")
    # two failures allowed: Dask counts a worker's death against every file assigned to it, and a file queued
    # behind the poison on both workers it tried would be lost with one
    with cluster(allowed_failures=2) as (address, _):
        items = Counted((str(p), {}) for p in paths)
        first = next(DaskCluster(address, per_worker=2).map_as_completed(kill_on_poison_item, items))
        assert first[1].exit_code == 0 and items.taken <= 2 * 2, "two items per worker at most"
        results = list(run_files(FileJob(kill_on_poison, {}), list(map(str, paths)), Uploading(DaskCluster(address))))
    by_path = {r.path: r for r in results}
    assert sorted(by_path) == sorted(map(str, paths)), "each result names the client's path"
    poisoned = by_path.pop(str(tmp_path / "poison.glb"))
    assert poisoned.exit_code == 2 and "died" in poisoned.line and "\n" not in poisoned.line
    assert all(r.exit_code == 0 and r.line == f"{r.path}: ok" for r in by_path.values())
