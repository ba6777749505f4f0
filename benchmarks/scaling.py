"""Time and peak memory against vertex count and frame count, for posing and both bake modes (dqs-bc).

Rigs: bent cylinders (``fixtures.rigs.bent_cylinder``) of about 1k, 10k, 100k and 1M vertices over 31 frames, and
the 10k one over 10, 100 and 1,000 frames (the one-second clip sampled at frames - 1 fps).  Operations, in this
process: ``pose`` skins every frame in the bake's batches and keeps nothing (what every bake pays first); ``bake
full`` / ``bake corrective`` are :func:`dqtool.bake.morph.bake` (posing, deltas, the baked Asset; not the file
writing).  Imports and the kernels' loading are paid in a warm-up first.  Time is one untraced run; peak memory is tracemalloc's peak in a second run, also shown over the
float32 deltas a bake must hold (positions and normals, 24 bytes a vertex-frame).  A flat cost per vertex-frame
and a peak that follows the output (not a multiple of it growing with the clip) is what the table should show.

Run from the repository root::

    python -m benchmarks.scaling            # print the table
    python -m benchmarks.scaling --write    # and replace the "## Scaling" section of RESULTS.md
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc

from benchmarks import machine
from benchmarks.results import write_section

COMMAND = "python -m benchmarks.scaling --write"
VERTEX_SWEEP = ((32, 32), (160, 64), (500, 200), (2000, 500))
FRAME_SWEEP = (10, 100, 1000)


def pose_only(asset, options, times):
    from dqtool.bake.sampling import posed_batches

    for _ in posed_batches(asset, options, 0, times):
        pass


def run(label, asset, frames, lines):
    from dqtool.animation import frame_times
    from dqtool.bake.morph import bake
    from dqtool.bake.sampling import BakeOptions
    from dqtool.skinning.pipeline import skinned_primitives

    vertices = sum(p.vertex_count for _, _, p in skinned_primitives(asset))
    fps = float(frames - 1)
    times = frame_times(asset.animations[0], fps)
    operations = {
        "pose": lambda: pose_only(asset, BakeOptions(fps=fps, animations=[0]), times),
        "bake full": lambda: bake(asset, BakeOptions(fps=fps, animations=[0], mode="full")),
        "bake corrective": lambda: bake(asset, BakeOptions(fps=fps, animations=[0], mode="corrective")),
    }
    output = len(times) * vertices * 24
    for name, operation in operations.items():
        start = time.perf_counter()
        operation()
        seconds = time.perf_counter() - start
        tracemalloc.start()
        operation()
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        per = seconds / (len(times) * vertices) * 1e9
        line = (
            f"| {label} | {vertices:,} | {len(times)} | {name} | {seconds:.2f} | {per:.0f} "
            f"| {peak / 1e6:.0f} | {peak / output:.2f}x |"
        )
        if label != "warm-up":
            lines.append(line)
            print(line, flush=True)


def warm_up() -> None:
    """Every operation once on a small rig, on both paths: imports, plugins and the kernels' loading are paid
    before the first measured row."""
    import os

    from fixtures.rigs import bent_cylinder

    for accelerator in ("numba", "numpy"):
        os.environ["DQTOOL_ACCELERATOR"] = accelerator
        run("warm-up", bent_cylinder(rings=16, segments=16, frames=11), 11, [])
    os.environ.pop("DQTOOL_ACCELERATOR", None)


def main(argv: list[str]) -> int:
    from fixtures.rigs import bent_cylinder

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--largest", type=int, default=len(VERTEX_SWEEP), help="how many vertex sizes to run")
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    warm_up()
    lines = [
        "| sweep | vertices | frames | operation | seconds | ns per vertex-frame | peak MB | peak / deltas |",
        "|---|---:|---:|---|---:|---:|---:|---:|",
    ]
    for rings, segments in VERTEX_SWEEP[: args.largest]:
        run("vertices", bent_cylinder(rings=rings, segments=segments, frames=31), 31, lines)
    for frames in FRAME_SWEEP:
        run("frames", bent_cylinder(rings=160, segments=64, frames=31), frames, lines)
    text = "\n".join(lines)
    if args.write:
        header = (
            f"## Scaling\n\nCommand: `{COMMAND}` (from the repository root; machine: {machine.describe()}). "
            "dqs-bc, default batches (about 262k vertex-frames on numpy, 1M on the kernels, which bakes take "
            "from 1M vertex-frames, corrective bakes from 250k); one run each.\n\n"
        )
        write_section(header + text, "## Scaling")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
