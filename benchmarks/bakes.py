"""Whole bakes of a 200k-vertex rig: dqtool's bake against UsdSkel.BakeSkinning + export, in one process.

The rig is the dense bent cylinder of method.md section 5 (``fixtures.rigs.bent_cylinder``), written as glTF and
converted to USD by dqtool.  Both sides start from the same USD file on disk and end with a file on disk:

- UsdSkel: open the stage, set its skinned meshes to ``dualQuaternion`` skinning (the method dqs-bc builds on),
  ``UsdSkel.BakeSkinning`` over the stage's time codes (every frame), export the baked stage.
- dqtool, USD point cache: ``bake rig.usdc -o cache.usdc --method dqs-bc`` as the command runs it (read, pose,
  write), in this process.
- dqtool, glTF morph targets: ``bake rig.glb -o out.glb --mode full|corrective --method dqs-bc``.

Each is run ``--repeat`` times and the shortest time kept (other jobs on a shared machine only slow runs down);
ratios are against UsdSkel's time in the same run.  A per-phase profile of each dqtool bake (cProfile, one run)
splits its time into reading, sampling (animation), skinning, compensation, deltas, encoding and writing.
Peak memory (tracemalloc, one run) of the point cache bake is given against the batch and the clip.

Run from the repository root::

    python -m benchmarks.bakes            # print the tables
    python -m benchmarks.bakes --write    # and replace the "## Whole bakes" section of RESULTS.md
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

from benchmarks import machine
from benchmarks.results import write_section
from fixtures.rigs import bent_cylinder

COMMAND = "python -m benchmarks.bakes --write"


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rings", type=int, default=1390)
    parser.add_argument("--segments", type=int, default=144)
    parser.add_argument("--frames", type=int, default=31, help="frames of the clip (bake samples every one)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--write", action="store_true")
    return parser.parse_args(argv)


def usdskel_bake(source: Path, out: Path) -> None:
    """Open, set every skinned mesh to dualQuaternion skinning, BakeSkinning over the time codes, export."""
    from pxr import Gf, Usd, UsdSkel

    stage = Usd.Stage.Open(str(source))
    for prim in stage.Traverse():
        if prim.HasAPI(UsdSkel.BindingAPI):
            UsdSkel.BindingAPI(prim).CreateSkinningMethodAttr().Set(UsdSkel.Tokens.dualQuaternion)
    if not UsdSkel.BakeSkinning(stage.Traverse(), Gf.Interval(stage.GetStartTimeCode(), stage.GetEndTimeCode())):
        raise RuntimeError("UsdSkel.BakeSkinning failed")
    stage.Export(str(out))


def dqtool_bake(source: Path, out: Path, *extra: str) -> None:
    from click.testing import CliRunner

    from dqtool.cli.main import cli

    result = CliRunner().invoke(
        cli, ["bake", str(source), "-o", str(out), "--method", "dqs-bc", *extra], catch_exceptions=False
    )
    if result.exit_code != 0:
        raise RuntimeError(result.output)


def profile(run) -> dict[str, float]:
    """Seconds of one run by phase, from cProfile's cumulative times of the functions that make each phase.

    reading: the file read; sampling: the animation (all nodes' world transforms per batch) and the per-primitive
    jobs; compensation: dqs-bc's set-up (radii, pairs, per-pair offsets; its per-vertex additions happen inside
    the skinning kernel and count as skinning); skinning: the rest of posing; deltas: morph deltas (glTF);
    encoding: building the file's contents (glTF accessors and JSON; USD samples and stage set-up); writing: the
    bytes to disk.
    """
    profiler = cProfile.Profile()
    start = time.perf_counter()
    profiler.runcall(run)
    total = time.perf_counter() - start
    cumulative: dict[tuple[str, str], float] = {}
    for (filename, _, name), (_, _, _, cum, _) in pstats.Stats(profiler).stats.items():
        key = (Path(filename).name, name)
        cumulative[key] = max(cumulative.get(key, 0.0), cum)

    def cum(*keys):
        return sum(cumulative.get(k, 0.0) for k in keys)

    reading = cum(("files.py", "load"))
    sampling = cum(("animation.py", "global_matrices"), ("pipeline.py", "build_job"))
    compensation = cum(("compensation.py", "__init__"))
    posing = cum(("pipeline.py", "pose_asset"))
    deltas = cum(("morph.py", "_store_batch"))
    writing = cum(
        ("gltf.py", "_glb_bytes"),
        ("pathlib.py", "write_bytes"),
        ("gltf_accessors.py", "blob"),
        ("usd_write.py", "export"),
    )
    encoding = cum(
        ("gltf.py", "write_gltf"),
        ("usd_cache.py", "write"),
        ("usd_cache.py", "__init__"),
        ("morph.py", "_build_full"),
        ("morph.py", "_build_corrective"),
    ) - cum(("gltf.py", "_glb_bytes"), ("gltf_accessors.py", "blob"))
    if cum(("gltf.py", "write_gltf")):
        encoding -= cum(("pathlib.py", "write_bytes"))
    return {
        "reading": reading,
        "sampling": sampling,
        "skinning": max(0.0, posing - sampling - compensation),
        "compensation": compensation,
        "deltas": deltas,
        "encoding": max(0.0, encoding),
        "writing": writing,
        "total": total,
    }


def main(args) -> int:
    from dqtool.io import files

    asset = bent_cylinder(rings=args.rings, segments=args.segments, frames=args.frames)
    vertices = sum(p.vertex_count for m in asset.meshes for p in m.primitives)
    lines = []
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        glb, usd = scratch / "rig.glb", scratch / "rig.usdc"
        files.save(asset, glb)
        files.save(files.load(glb), usd)
        cases = {
            "UsdSkel.BakeSkinning + export": lambda: usdskel_bake(usd, scratch / "usdskel.usdc"),
            "dqtool bake, USD point cache": lambda: dqtool_bake(usd, scratch / "cache.usdc"),
            "dqtool bake, glTF full": lambda: dqtool_bake(glb, scratch / "full.glb", "--mode", "full"),
            "dqtool bake, glTF corrective": lambda: dqtool_bake(
                glb, scratch / "corrective.glb", "--mode", "corrective"
            ),
        }
        for run in cases.values():  # warm-up: imports, kernels
            run()
        seconds = {name: float("inf") for name in cases}
        for _ in range(args.repeat):  # the contenders take turns, so load from other jobs falls on all alike
            for name, run in cases.items():
                start = time.perf_counter()
                run()
                seconds[name] = min(seconds[name], time.perf_counter() - start)
        usdskel = seconds["UsdSkel.BakeSkinning + export"]
        floors = {
            "dqtool bake, USD point cache": 1.5,
            "dqtool bake, glTF full": 2.0,
            "dqtool bake, glTF corrective": 3.0,
        }
        lines += [
            f"{vertices:,} vertices x {args.frames} frames, dqs-bc.",
            "",
            "| bake | seconds | vs UsdSkel | floor | |",
            "|---|---:|---:|---:|---|",
        ]
        for name, value in seconds.items():
            ratio = value / usdskel
            floor = floors.get(name)
            verdict = "" if floor is None else ("PASS" if ratio <= floor else "FAIL")
            lines.append(
                f"| {name} | {value:.2f} | {ratio:.2f}x | {'' if floor is None else f'{floor:g}x'} | {verdict} |"
            )
        lines += [
            "",
            "Per-phase profile (cProfile, one run each; seconds):",
            "",
            "| bake | reading | sampling | skinning | compensation | deltas | encoding | writing | total |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for name, run in list(cases.items())[1:]:
            p = profile(run)
            lines.append(
                f"| {name} | "
                + " | ".join(
                    f"{p[k]:.2f}"
                    for k in (
                        "reading",
                        "sampling",
                        "skinning",
                        "compensation",
                        "deltas",
                        "encoding",
                        "writing",
                        "total",
                    )
                )
                + " |"
            )
        tracemalloc.start()
        cases["dqtool bake, USD point cache"]()
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        clip = vertices * args.frames * 3 * 8
        lines += [
            "",
            f"Peak traced memory of the point cache bake: {peak / 1e6:.0f} MB; the clip's float64 "
            f"positions would be {clip / 1e6:.0f} MB, and the cache's own float32 points and normals "
            f"{vertices * args.frames * 24 / 1e6:.0f} MB.",
            "",
        ]
    text = "\n".join(lines)
    print(text)
    if args.write:
        header = (
            f"## Whole bakes\n\nCommand: `{COMMAND}` (from the repository root; machine: {machine.describe()};"
            f" only the ratios of one run count). Best of {args.repeat} rounds after a warm-up, the bakes "
            "taking turns; each bake as the command runs it (read, pose, write a file).\n\n"
        )
        write_section(header + text, "## Whole bakes")
    return 0


if __name__ == "__main__":
    sys.exit(main(parse_args(sys.argv[1:])))
