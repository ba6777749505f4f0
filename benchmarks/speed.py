"""Speed of dqtool's lbs, dqs and dqs-bc against UsdSkel.SkinPoints on the same data, in one process.

Throughput is vertex-frames per second: one frame batch (F frames, one ``deform`` call for dqtool; F
``SkinPoints`` calls for UsdSkel, each on a fresh points array) divided into N·F, best of several batches.  Peak memory is tracemalloc's
peak during one ``deform`` call, as a multiple of that call's output (F·N·3 float64).

Rigs (J joints on a random tree, K influences per vertex, random poses with rotations past 180 degrees):
- ``random``: every vertex picks K distinct joints uniformly at random (no spatial coherence: the worst case).
- ``coherent``: vertices are generated bone by bone around the bones, influenced by their K nearest joints
  (vertex order and weights like an exported character).
- ``gltf``: the largest skinned primitive of the shared glTF assets, its first animation (when dqtool's glTF
  reader is available).

Run from the repository root::

    python -m benchmarks.speed --write       # also replace the "## Speed" section of benchmarks/RESULTS.md

dqtool's rows run as ``dqtool pose``/``bake`` would at this size: on the compiled kernels (numba) with a thread per
core; the rows marked "numpy" force the pure-numpy path (``DQTOOL_ACCELERATOR=numpy``, numpy's BLAS on
``--threads`` threads).  Ratios are against UsdSkel's parallel figure (all cores) measured in the same run, and
against its serial figure for reference.
"""

from __future__ import annotations

import argparse
import os
import sys


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vertices", type=int, default=200_000)
    parser.add_argument("--influences", type=int, default=4)
    parser.add_argument("--joints", type=int, default=60)
    parser.add_argument("--frames", type=int, default=30, help="frames per batch (one deform call)")
    parser.add_argument("--repeat", type=int, default=5, help="timed batches per measurement (best of)")
    parser.add_argument("--rigs", default="random,coherent,gltf", help="comma-separated: random, coherent, gltf")
    parser.add_argument("--threads", type=int, default=1, help="BLAS threads for numpy (set before import)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write", action="store_true", help="write the '## Speed' section of RESULTS.md")
    return parser.parse_args(argv)


ARGS = parse_args(sys.argv[1:]) if __name__ == "__main__" else None
if ARGS is not None:
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = str(ARGS.threads)

import dataclasses  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.results import RESULTS, write_section  # noqa: E402
from dqtool.mathx import quat  # noqa: E402
from dqtool.skinning.base import SkinningJob, release_buffers  # noqa: E402
from dqtool.skinning.compensation import BulgeCompensatedDqs  # noqa: E402
from dqtool.skinning.dqs import DualQuaternionSkinning  # noqa: E402
from dqtool.skinning.lbs import LinearBlendSkinning  # noqa: E402
from dqtool.skinning.radii import joint_radii  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED_GLTF = REPO.parent / "shared" / "assets" / "gltf"
STORED_RADII = "dqs-bc, stored radii"
METHODS = {  # row -> (method, accelerator, UsdSkel method it is compared with)
    "lbs": (LinearBlendSkinning(), "auto", "lbs"),
    "dqs": (DualQuaternionSkinning(), "auto", "dqs"),
    "dqs-bc": (BulgeCompensatedDqs(), "auto", "dqs"),
    STORED_RADII: (BulgeCompensatedDqs(), "auto", "dqs"),
    "lbs, numpy": (LinearBlendSkinning(), "numpy", "lbs"),
    "dqs, numpy": (DualQuaternionSkinning(), "numpy", "dqs"),
    "dqs-bc, numpy": (BulgeCompensatedDqs(), "numpy", "dqs"),
}
USD_METHODS = {"lbs": "classicLinear", "dqs": "dualQuaternion"}
TARGETS = {"lbs": ("lbs", 1.0), "dqs": ("dqs", 2.0), "dqs-bc": ("dqs", 1.5)}
"""The floors the kernels are held to: row -> (UsdSkel method, least ratio to its parallel figure)."""


# ------------------------------------------------------------------------------------------------------ rigs
def random_tree(rng: np.random.Generator, joints: int) -> tuple[np.ndarray, np.ndarray]:
    """Parents ``(J,)`` (parents first) and bind globals ``(J, 4, 4)``: bones of length ~1 along each joint's +y."""
    parents = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, joints)])
    bind = np.zeros((joints, 4, 4))
    rotations = quat.normalize(rng.normal(size=(joints, 4)))
    for j in range(joints):
        parent_head = bind[parents[j], :3, 3] if parents[j] >= 0 else np.zeros(3)
        parent_axis = bind[parents[j], :3, 1] if parents[j] >= 0 else np.zeros(3)
        bind[j] = quat.compose(parent_head + parent_axis * rng.uniform(0.5, 1.5), rotations[j], np.ones(3))
    return parents, bind


def random_poses(rng: np.random.Generator, bind: np.ndarray, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Skin matrices and joint globals ``(F, J, 4, 4)``: random rotations (any angle), small translations."""
    rotations = quat.normalize(rng.normal(size=(frames, len(bind), 4)))
    skin = quat.compose(rng.normal(scale=0.1, size=(frames, len(bind), 3)), rotations, np.ones(3))
    return skin, skin @ bind


def random_rig(rng, vertices, influences, joints, frames) -> SkinningJob:
    """Vertices anywhere, each with K distinct random joints: no block of vertices shares its joints."""
    parents, bind = random_tree(rng, joints)
    positions = rng.normal(scale=3.0, size=(vertices, 3))
    joint_ids = np.ascontiguousarray(np.argsort(rng.random((vertices, joints)), axis=1)[:, :influences])
    weights = rng.random((vertices, influences)) ** 2
    weights /= weights.sum(axis=1, keepdims=True)
    skin, globals_ = random_poses(rng, bind, frames)
    return SkinningJob(positions, None, None, joint_ids, weights, skin, globals_, parents, bind)


def coherent_rig(rng, vertices, influences, joints, frames) -> SkinningJob:
    """Vertices generated bone by bone around each bone, weighted to their K nearest joints by 1/d²."""
    parents, bind = random_tree(rng, joints)
    heads = bind[:, :3, 3]
    owner = np.sort(rng.integers(0, joints, vertices))  # bone by bone, like an exported mesh
    along = rng.random(vertices)[:, None]
    positions = heads[owner] + bind[owner, :3, 1] * along + rng.normal(scale=0.25, size=(vertices, 3))
    distance = np.linalg.norm(positions[:, None, :] - heads[None, :, :], axis=-1)
    joint_ids = np.ascontiguousarray(np.argsort(distance, axis=1)[:, :influences])
    near = np.take_along_axis(distance, joint_ids, axis=1)
    weights = 1.0 / np.maximum(near, 1e-3) ** 2
    weights /= weights.sum(axis=1, keepdims=True)
    skin, globals_ = random_poses(rng, bind, frames)
    return SkinningJob(positions, None, None, joint_ids, weights, skin, globals_, parents, bind)


def gltf_rig(frames: int) -> tuple[SkinningJob, str] | None:
    """The largest skinned primitive of the shared glTF assets over ``frames`` frames of its first animation."""
    try:
        from dqtool.io.gltf import read_gltf
        from dqtool.skinning import pipeline
    except ImportError:
        return None
    best = None
    for path in sorted(SHARED_GLTF.glob("*/*.gl*")):
        try:
            asset = read_gltf(path)
        except Exception:  # a reader still in progress must not stop the benchmark
            continue
        for instance, _, primitive in pipeline.skinned_primitives(asset):
            if best is None or primitive.vertex_count > best[2].vertex_count:
                best = (asset, instance, primitive, path)
    if best is None:
        return None
    asset, instance, primitive, path = best
    animation = 0 if asset.animations else None
    end = asset.animations[0].end if asset.animations else 0.0
    times = np.linspace(asset.animations[0].start if asset.animations else 0.0, end, frames)
    job = dataclasses.replace(
        pipeline.build_job(asset, instance, primitive, animation, times), normals=None, tangents=None
    )  # positions only, like UsdSkel.SkinPoints
    return job, f"{path.name} ({primitive.vertex_count} vertices, {len(job.rest_globals)} joints)"


# ------------------------------------------------------------------------------------------------ measuring
def peak_memory_ratio(method, job: SkinningJob) -> float:
    """Traced peak of one call over its output, the output's own allocation included (no pooled buffer)."""
    output = job.frame_count * len(job.joints) * 3 * 8
    release_buffers()
    tracemalloc.start()
    method.deform(job)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / output


def usd_runner(job: SkinningJob, token: str, serial: bool):
    """A function that skins every frame of the job with UsdSkel.SkinPoints (fresh float32 points each frame)."""
    from pxr import Gf, UsdSkel, Vt

    points = np.asarray(job.positions, dtype=np.float32)
    points = points if points.ndim == 3 else np.broadcast_to(points, (job.frame_count,) + points.shape)
    indices = Vt.IntArray.FromNumpy(np.ascontiguousarray(job.joints, dtype=np.int32).ravel())
    weights = Vt.FloatArray.FromNumpy(np.ascontiguousarray(job.weights, dtype=np.float32).ravel())
    xforms = [Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(m.transpose(0, 2, 1))) for m in job.skin_matrices]
    identity = Gf.Matrix4d(1)
    influences = job.joints.shape[1]
    method = getattr(UsdSkel.Tokens, token)

    def run():
        for frame in range(job.frame_count):
            out = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(points[frame]))
            if not UsdSkel.SkinPoints(method, identity, xforms[frame], indices, weights, influences, out, serial):
                raise RuntimeError("UsdSkel.SkinPoints failed")

    return run


def measure(job: SkinningJob, repeat: int) -> dict[str, dict[str, float]]:
    """Vertex-frames/s of each method and of UsdSkel (serial and parallel), and dqtool's peak memory ratios.

    The contenders take turns: each round times every one of them once, and each keeps its best round, so a
    stretch of load from other jobs on the machine hits all of them alike rather than one.  After a parallel
    UsdSkel run its worker threads keep spinning for a while and would slow whatever runs next on a small
    machine, so a short pause follows it.
    """
    from pxr import Work

    vertex_frames = job.frame_count * len(job.joints)
    stored = dataclasses.replace(
        job,
        radii=joint_radii(
            np.asarray(job.positions)[0] if np.ndim(job.positions) == 3 else job.positions,
            job.joints,
            job.weights,
            job.rest_globals,
            job.joint_parents,
        ),
    )

    def dqtool_runner(method, job_used, accelerator):
        def run():
            os.environ["DQTOOL_ACCELERATOR"] = accelerator
            try:  # a fresh cache each call: dqs-bc without stored radii computes them, as one `pose` call does
                with method.deform(dataclasses.replace(job_used, cache={})):
                    pass  # the output goes back to the pool for the next call, as a bake's batches do
            finally:
                os.environ.pop("DQTOOL_ACCELERATOR", None)

        return run

    def usd_turn(token, serial):
        skin = usd_runner(job, token, serial)

        def run():
            if serial:
                Work.SetConcurrencyLimit(1)
            else:
                Work.SetMaximumConcurrencyLimit()
            try:
                skin()
            finally:
                Work.SetConcurrencyLimit(1)

        return run

    runners = {}
    for name, token in USD_METHODS.items():
        runners[f"usd-{name} serial"] = usd_turn(token, True)
        runners[f"usd-{name} parallel"] = usd_turn(token, False)
    for name, (method, accelerator, _) in METHODS.items():
        runners[name] = dqtool_runner(method, stored if name == STORED_RADII else job, accelerator)
    best = {name: float("inf") for name in runners}
    once = 0.0
    for name, run in runners.items():  # warm-up: first touch of output pages, imports, compiled kernels
        start = time.perf_counter()
        run()
        once = max(once, time.perf_counter() - start)
        if name.endswith("parallel"):
            time.sleep(0.2)
    for _ in range(max(repeat, min(50, int(1.0 / max(once, 1e-9))))):
        for name, run in runners.items():
            start = time.perf_counter()
            run()
            best[name] = min(best[name], time.perf_counter() - start)
            if name.endswith("parallel"):
                time.sleep(0.2)
    rows: dict[str, dict[str, float]] = {}
    for name in USD_METHODS:
        rows[f"usd-{name}"] = {
            "serial": vertex_frames / best[f"usd-{name} serial"],
            "parallel": vertex_frames / best[f"usd-{name} parallel"],
        }
    for name, (method, accelerator, usd_name) in METHODS.items():
        speed = vertex_frames / best[name]
        os.environ["DQTOOL_ACCELERATOR"] = accelerator
        memory = peak_memory_ratio(method, stored if name == STORED_RADII else job)
        os.environ.pop("DQTOOL_ACCELERATOR", None)
        rows[name] = {
            "speed": speed,
            "memory": memory,
            "vs_parallel": speed / rows[f"usd-{usd_name}"]["parallel"],
            "vs_serial": speed / rows[f"usd-{usd_name}"]["serial"],
        }
    return rows


# -------------------------------------------------------------------------------------------------- report
def table(title: str, rows: dict[str, dict[str, float]], floors: bool = True) -> list[str]:
    lines = [
        f"### {title}",
        "",
        "| method | vertex-frames/s | vs UsdSkel parallel | vs UsdSkel serial | peak memory / output |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, (_, _, usd_name) in METHODS.items():
        r = rows[name]
        lines.append(
            f"| dqtool {name} (vs {usd_name}) | {r['speed'] / 1e6:.2f} M | {r['vs_parallel']:.2f}x "
            f"| {r['vs_serial']:.2f}x | {r['memory']:.2f}x |"
        )
    for name in USD_METHODS:
        r = rows[f"usd-{name}"]
        speeds = f"{r['serial'] / 1e6:.2f} M / {r['parallel'] / 1e6:.2f} M"
        lines.append(f"| UsdSkel {name} serial / parallel | {speeds} | | | |")
    lines.append("")
    if not floors:
        return lines + [
            "The floors are set for the 200k x 4 x 60 rigs; at this size the commands skin on "
            "numpy (below the kernels' 4M vertex-frame threshold), so the first rows equal the numpy "
            "ones.",
            "",
        ]
    for name, (usd_name, floor) in TARGETS.items():
        ratio = rows[name]["vs_parallel"]
        verdict = "PASS" if ratio >= floor else "FAIL"
        lines.append(f"- {verdict}: {name} >= {floor:g}x UsdSkel {usd_name} parallel: {ratio:.2f}x")
    return lines + [""]


def section(args: argparse.Namespace, tables: list[str]) -> str:
    defaults = vars(parse_args([]))
    options = "".join(
        f" --{key} {value}" for key, value in vars(args).items() if key != "write" and value != defaults[key]
    )

    from benchmarks import machine

    header = [
        "## Speed",
        "",
        f"Command: `python -m benchmarks.speed --write{options}` (from the repository root; machine: "
        f"{machine.describe()}; {args.threads} BLAS thread(s) for the numpy rows; the machine was shared with "
        "other jobs: UsdSkel's own figures move by up to 50% between runs, so only the ratios of one run count; "
        "when the other jobs keep both cores busy, UsdSkel's parallel figure gains little over its serial one).",
        "",
        f"{args.frames} frames per batch; best of {args.repeat} rounds (more for small rigs) after a warm-up; in "
        "each round every contender runs once, so load from other jobs falls on all of them alike. "
        "dqtool computes in float64 and returns (F, N, 3) float64 on a thread per core (the compiled kernels; "
        "rows marked numpy: the pure-numpy path); UsdSkel skins float32 points in place, one call per frame, "
        "serially and in parallel. Positions only. Ratios: against UsdSkel's figure for the method in brackets, "
        "same run. An output of 8 MB or more reuses the memory of an earlier output given back to the pool "
        "(dqtool.skinning.base.OutputPool), as a bake's batches do. Peak memory: tracemalloc peak of one deform "
        "call over its output size, the output's allocation included. The floors: "
        "dqs-bc >= 1.5x and dqs >= 2x UsdSkel dqs parallel, lbs >= 1x UsdSkel lbs parallel.",
        "",
    ]
    return "\n".join(header + tables)


def main(args: argparse.Namespace) -> int:
    rng = np.random.default_rng(args.seed)
    tables = []
    shape = (args.vertices, args.influences, args.joints, args.frames)
    for rig in args.rigs.split(","):
        rig = rig.strip()
        if rig == "random":
            job, title = random_rig(rng, *shape), "random rig"
        elif rig == "coherent":
            job, title = coherent_rig(rng, *shape), "coherent rig"
        elif rig == "gltf":
            found = gltf_rig(args.frames)
            if found is None:
                print("gltf: no reader or no skinned asset, skipped", file=sys.stderr)
                continue
            job, title = found
        else:
            raise SystemExit(f"unknown rig {rig!r}")
        if rig != "gltf":
            title += f": {args.vertices} vertices, {args.influences} influences, {args.joints} joints"
        rows = measure(job, args.repeat)
        lines = table(title, rows, floors=rig != "gltf")
        print("\n".join(lines))
        tables.extend(lines)
    if args.write:
        write_section(section(args, tables), "## Speed")
        print(f"wrote {RESULTS}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(ARGS))
