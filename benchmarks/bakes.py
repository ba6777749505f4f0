"""Whole bakes as a user runs them: dqtool's CLI against a script that runs UsdSkel.BakeSkinning and exports.

The rigs are the bent cylinder of method.md section 5 (``fixtures.rigs.bent_cylinder``): 200,306 vertices (1390
rings x 144 segments) and 3,138 (48 x 64, a CesiumMan-sized character), 4 influences, with a clip whose keys fall
on every frame at 30 fps (31, 121 and 484 frames), written as glTF and converted to USD by dqtool.  ``--rigs 146``
(8 x 16) is for a long clip's memory (``--frames 4001``: a baked weights animation is F keys of F weights).  Both sides start
from the same files on disk and end with a file on disk:

- UsdSkel's script (:data:`USDSKEL_SCRIPT`, a new ``python`` process): open the stage, set its skinned meshes to
  ``dualQuaternion`` skinning (the method dqs-bc builds on), ``UsdSkel.BakeSkinning`` over the stage's time codes
  (every frame), export the baked stage.
- dqtool, each as ``python -m dqtool bake ... --method dqs-bc`` in a new process: the USD point cache
  (``rig.usdc -o cache.usdc``) and glTF morph targets (``rig.glb -o out.glb --mode full|corrective``).

Every process is timed whole (start-up, imports, reading and writing included; dqtool and the installed plugins
compiled to bytecode first, as ``pip install`` leaves a package and usd-core is: with ``PYTHONDONTWRITEBYTECODE``
set, an editable checkout would otherwise compile its modules from source in every process) and its peak resident memory taken
from the kernel (``wait4``).  Next to it, the in-process figure: the same dqtool command through click's runner in
this process after a warm-up (no start-up, no imports).  The contenders take turns, best of the rounds; rounds go on
until UsdSkel's two best times are within 10% of each other (at most ``--max-rounds``; a round shorter than
:data:`CHEAP_ROUND` goes on to at least :data:`CHEAP_MIN_ROUNDS`): on a shared machine other jobs only slow runs
down.  Ratios are against UsdSkel's whole process in the same run.

Run from the repository root::

    python -m benchmarks.bakes            # print the tables
    python -m benchmarks.bakes --write    # and replace the "## Whole bakes" section of RESULTS.md
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import machine
from benchmarks.results import write_section
from fixtures.rigs import bent_cylinder

COMMAND = "python -m benchmarks.bakes --write"
RIGS = {"200k": (1390, 144), "3k": (48, 64), "146": (8, 16)}
USDSKEL_SCRIPT = """
import sys
from pxr import Gf, Usd, UsdSkel
stage = Usd.Stage.Open(sys.argv[1])
for prim in stage.Traverse():
    if prim.HasAPI(UsdSkel.BindingAPI):
        UsdSkel.BindingAPI(prim).CreateSkinningMethodAttr().Set(UsdSkel.Tokens.dualQuaternion)
if not UsdSkel.BakeSkinning(stage.Traverse(), Gf.Interval(stage.GetStartTimeCode(), stage.GetEndTimeCode())):
    sys.exit("UsdSkel.BakeSkinning failed")
stage.Export(sys.argv[2])
"""
BAKES = {
    "USD point cache": ("rig.usdc", "cache.usdc", ()),
    "glTF full": ("rig.glb", "full.glb", ("--mode", "full")),
    "glTF corrective": ("rig.glb", "corrective.glb", ("--mode", "corrective")),
}
STABLE = 0.10
CHEAP_ROUND = 3.0
"""Seconds: a round of all the contenders shorter than this is repeated at least :data:`CHEAP_MIN_ROUNDS` times; a
sub-second process's run-to-run noise is a larger share of its time, and more rounds cost little."""
CHEAP_MIN_ROUNDS = 9


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rigs", default="200k,3k", help="comma-separated: 200k, 3k, 146")
    parser.add_argument("--frames", default="31,121,484", help="comma-separated frame counts of the clip")
    parser.add_argument(
        "--usdskel-frames-limit",
        type=int,
        default=121,
        help="the 200k rig at more frames than this runs dqtool's processes only (the memory claim)",
    )
    parser.add_argument("--min-rounds", type=int, default=2)
    parser.add_argument("--max-rounds", type=int, default=5)
    parser.add_argument("--write", action="store_true")
    return parser.parse_args(argv)


def rig_files(folder: Path, rings: int, segments: int, frames: int) -> None:
    """``rig.glb`` and ``rig.usdc`` in ``folder``: the cylinder with a clip of ``frames`` keys, one per 1/30 s."""
    from dqtool.io import files

    asset = bent_cylinder(rings=rings, segments=segments, frames=frames)
    for channel in asset.animations[0].channels:  # keys over one second -> one key per frame at 30 fps
        channel.times = channel.times * ((frames - 1) / 30.0)
    files.save(asset, folder / "rig.glb")
    files.save(files.load(folder / "rig.glb"), folder / "rig.usdc")


MEASURE = """
import os, sys, time
started = time.perf_counter()
quiet = [(os.POSIX_SPAWN_OPEN, 1, os.devnull, os.O_WRONLY, 0)]
child = os.posix_spawn(sys.argv[1], sys.argv[1:], os.environ, file_actions=quiet)
_, status, usage = os.wait4(child, 0)
print(time.perf_counter() - started, usage.ru_maxrss, status)
"""
"""Runs the command and reports its wall time and peak RSS: a process forked from this big one would inherit its
resident size as a starting peak, one spawned by this small one does not."""


def run_process(command: list[str]) -> tuple[float, float]:
    """(wall seconds, peak resident MB) of one process, which must succeed."""
    done = subprocess.run([sys.executable, "-S", "-c", MEASURE, *command], capture_output=True, text=True)
    seconds, peak, status = done.stdout.split()
    if int(status):
        raise RuntimeError(f"{' '.join(command)} failed:\n{done.stderr}")
    return float(seconds), int(peak) / 1024  # Linux reports KiB


def in_process(args: list[str]) -> float:
    from click.testing import CliRunner

    from dqtool.cli.main import cli

    started = time.perf_counter()
    result = CliRunner().invoke(cli, args, catch_exceptions=False)
    if result.exit_code != 0:
        raise RuntimeError(result.output)
    return time.perf_counter() - started


def compile_packages() -> None:
    """Bytecode for dqtool and every installed plugin, written next to their sources (``__pycache__``) where it is
    missing or stale: what an installed package has, whatever ``PYTHONDONTWRITEBYTECODE`` says."""
    import compileall
    import importlib.util

    from dqtool.discovery import entry_points

    names = ["dqtool"] + [ep.value.partition(":")[0].partition(".")[0] for ep in entry_points("dqtool")]
    for name in names:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            for folder in spec.submodule_search_locations:
                compileall.compile_dir(folder, quiet=1)


def measure(folder: Path, with_usdskel: bool, min_rounds: int, max_rounds: int) -> tuple[dict, int]:
    """Per contender: best wall seconds, peak MB, output bytes, in-process seconds; and the rounds run."""
    python = sys.executable
    script = folder / "usdskel_bake.py"
    script.write_text(USDSKEL_SCRIPT)
    commands = {}
    if with_usdskel:
        commands["UsdSkel script"] = [python, str(script), str(folder / "rig.usdc"), str(folder / "usdskel.usdc")]
    for name, (source, output, extra) in BAKES.items():
        commands[name] = [python, "-m", "dqtool", "bake", str(folder / source), "-o", str(folder / output)]
        commands[name] += ["--method", "dqs-bc", *extra]
    results = {name: {"seconds": [], "peak": 0.0} for name in commands}
    rounds, needed = 0, min_rounds
    while rounds < max(max_rounds, needed):
        rounds += 1
        started = time.perf_counter()
        for name, command in commands.items():  # taking turns: load from other jobs falls on all alike
            seconds, peak = run_process(command)
            results[name]["seconds"].append(seconds)
            results[name]["peak"] = max(results[name]["peak"], peak)
        if time.perf_counter() - started < CHEAP_ROUND:
            needed = max(min_rounds, CHEAP_MIN_ROUNDS)
        if rounds >= needed and (not with_usdskel or _stable(results["UsdSkel script"]["seconds"])):
            break
    for name, (_, output, _) in BAKES.items():
        results[name]["bytes"] = (folder / output).stat().st_size
        if with_usdskel:
            args = commands[name][3:]
            in_process(args)  # warm-up: imports, kernels
            results[name]["in_process"] = min(in_process(args) for _ in range(2))
    if with_usdskel:
        results["UsdSkel script"]["bytes"] = (folder / "usdskel.usdc").stat().st_size
    return results, rounds


def _stable(seconds: list[float]) -> bool:
    best = sorted(seconds)[:2]
    return len(best) == 2 and best[1] <= best[0] * (1 + STABLE)


def table(label: str, results: dict, rounds: int) -> list[str]:
    usdskel = min(results["UsdSkel script"]["seconds"]) if "UsdSkel script" in results else None
    lines = [
        f"{label}; best of {rounds} rounds.",
        "",
        "| bake | whole process s | vs UsdSkel | in-process s | peak RSS MB | output MB | peak / output |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in results.items():
        best = min(r["seconds"])
        ratio = f"{best / usdskel:.2f}x" if usdskel else ""
        inner = f"{r['in_process']:.2f}" if "in_process" in r else ""
        lines.append(
            f"| {name} | {best:.2f} | {ratio} | {inner} | {r['peak']:.0f} | {r['bytes'] / 1e6:.0f} "
            f"| {r['peak'] * 2**20 / r['bytes']:.2f}x |"
        )
    return lines + [""]


def main(args) -> int:
    compile_packages()
    load_before = os.getloadavg()
    lines = []
    for rig in args.rigs.split(","):
        rings, segments = RIGS[rig]
        for frames in (int(f) for f in args.frames.split(",")):
            with tempfile.TemporaryDirectory() as scratch:
                folder = Path(scratch)
                rig_files(folder, rings, segments, frames)
                with_usdskel = frames <= args.usdskel_frames_limit or rig != "200k"
                results, rounds = measure(folder, with_usdskel, args.min_rounds, args.max_rounds)
            vertices = (rings + 1) * segments + 2
            label = f"**{rig} rig** ({vertices:,} vertices) x {frames} frames, dqs-bc"
            lines += table(label, results, rounds)
            print("\n".join(lines[-len(results) - 5 :]), flush=True)
    load_after = os.getloadavg()
    load = (
        f"Load average (1, 5, 15 min) {', '.join(f'{x:.1f}' for x in load_before)} before the run and "
        f"{', '.join(f'{x:.1f}' for x in load_after)} after it, on {os.cpu_count()} CPUs."
    )
    print(load)
    if args.write:
        header = (
            f"## Whole bakes\n\nCommand: `{COMMAND}` (from the repository root; machine: {machine.describe()};"
            " only the ratios of one run count). Each bake a whole new process (start-up, imports, reading and "
            "writing included; dqtool and the plugins compiled to bytecode first, as an installed package is) against UsdSkel's script, also a whole process, taking turns; best of the rounds, "
            f"which go on until UsdSkel's two best times are within {STABLE:.0%} (at least {CHEAP_MIN_ROUNDS} when "
            f"a round takes under {CHEAP_ROUND:g} s). In-process: the same command "
            "through click's runner after a warm-up. Peak RSS: the kernel's, of each process. At 484 frames "
            "the 200k rig runs dqtool only (the memory claim: its peak against the 121-frame one).\n\n"
            f"{load}\n\n"
        )
        write_section(header + "\n".join(lines), "## Whole bakes")
    return 0


if __name__ == "__main__":
    sys.exit(main(parse_args(sys.argv[1:])))
