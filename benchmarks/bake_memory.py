"""Peak memory and time of a glTF bake and its write against the size of what it produces, for several batch sizes.

The claim to check: frames are skinned in batches and each batch's targets go to disk as they are computed
(``dqtool.bake.morph.spooled_bake``, as the command runs it), so peak memory is one batch, not the output.
Run from the repository root::

    python -m benchmarks.bake_memory            # print the table
    python -m benchmarks.bake_memory --write    # and replace the "## Bake memory" section of RESULTS.md
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
from pathlib import Path

from benchmarks import machine
from benchmarks.results import write_section
from dqtool.bake.morph import spooled_bake
from dqtool.bake.sampling import BakeOptions, clip_times
from dqtool.io import files
from dqtool.io.gltf import read_gltf
from dqtool.skinning.pipeline import skinned_primitives
from fixtures.rigs import bent_cylinder

ROOT = Path(__file__).resolve().parents[1]
CESIUM = ROOT.parent / "shared" / "assets" / "gltf" / "CesiumMan" / "CesiumMan.glb"
COMMAND = "python -m benchmarks.bake_memory --write"


def output_bytes(asset, options: BakeOptions) -> int:
    """Bytes of the float32 per-frame deltas bake must hold: positions, and normals where the mesh has them."""
    frames = sum(len(t) for _, t in clip_times(asset, options))
    per_frame = sum(
        p.vertex_count * 3 * 4 * (2 if p.normals is not None else 1) for _, _, p in skinned_primitives(asset)
    )
    return frames * per_frame


def measure(asset, options: BakeOptions) -> tuple[int, float]:
    """(peak traced bytes, seconds) of one bake and its write, as the command does them."""
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch) / "baked.glb"
        tracemalloc.start()
        started = time.perf_counter()
        with spooled_bake(asset, options, out) as (baked, _):
            files.save(baked, out)
        seconds = time.perf_counter() - started
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak, seconds


def rows() -> list[str]:
    cases = [("bent cylinder 160x64 (10,306 vertices)", bent_cylinder(rings=160, segments=64, frames=61))]
    if CESIUM.exists():
        cases.append(("CesiumMan (3,273 vertices)", read_gltf(CESIUM)))
    lines = [
        "| asset | mode | frames | batch | output MB | peak MB | peak / output | seconds |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for label, asset in cases:
        for mode in ("full", "corrective"):
            for batch in (4, None, 10_000):
                options = BakeOptions(fps=60.0, animations=[0], mode=mode, batch_frames=batch)
                peak, seconds = measure(asset, options)
                frames = sum(len(t) for _, t in clip_times(asset, options))
                shown = "auto" if batch is None else "all" if batch >= frames else str(batch)
                output = output_bytes(asset, options)
                lines.append(
                    f"| {label} | {mode} | {frames} | {shown} | {output / 1e6:.1f} | {peak / 1e6:.0f} "
                    f"| {peak / output:.2f}x | {seconds:.2f} |"
                )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="replace the section in benchmarks/RESULTS.md")
    args = parser.parse_args()
    table = rows()
    body = [
        f"Command: `{COMMAND}` (from the repository root; machine: {machine.describe()}). dqs-bc at 60 fps over "
        "the first animation (numpy or the compiled kernels, whichever costs less for the bake); peak is",
        "tracemalloc's peak during the whole bake and its write (posing, deltas, encoding, the file) over the float32",
        "per-frame deltas the output holds (positions and normals). The targets go to disk batch by batch, so the peak",
        "is one batch's, below the output; skinning every frame at once ('all') shows what batching saves. 'auto' is the default",
        "(about 262,000 vertex-frames a batch: 25 frames of the cylinder, 80 of CesiumMan).",
        "",
        *table,
    ]
    print("\n".join(table))
    if args.write:
        write_section("## Bake memory\n\n" + "\n".join(body), "## Bake memory")


if __name__ == "__main__":
    main()
