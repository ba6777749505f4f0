"""Many files in one command: ``dqtool validate`` and ``dqtool bake --out-dir`` on 20 files, --jobs 1 against the
default (one process per core), each run a new ``dqtool`` process as a user would type it.

The 20 files are mixed: bent cylinders (``fixtures.rigs.bent_cylinder``, bends from 30 to 120 degrees, 31 frames)
of 40 to 200 rings of 64 segments (2,600 to 12,900 vertices), one in four written as .usdc (baked to a USD point
cache), the others as .glb, each in a folder of its own under the same name (``assetNN/model.glb``), as a studio
keeps them.  Each configuration runs ``--repeat`` times, taking turns, and keeps its shortest time.

Run from the repository root::

    python -m benchmarks.many_files            # print the table
    python -m benchmarks.many_files --write    # and replace the "## Many files" section of RESULTS.md
"""

from __future__ import annotations

import argparse
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks import machine
from benchmarks.results import write_section

DQTOOL = Path(sys.executable).with_name("dqtool")
COMMAND = "python -m benchmarks.many_files"


def mixed(count: int) -> list[tuple[float, int]]:
    """``(bend in degrees, rings)`` of each file: sizes shuffled, so the order given is not the order of size."""
    rings = np.linspace(40, 200, count).round().astype(int)
    order = np.random.default_rng(0).permutation(count)
    return [(float(bend), int(rings[j])) for bend, j in zip(np.linspace(30, 120, count), order)]


def main(argv: list[str]) -> int:
    from dqtool.batch import cores
    from dqtool.io import files
    from fixtures.rigs import bent_cylinder

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        paths = []
        for i, (bend, rings) in enumerate(mixed(args.files)):
            path = scratch / "assets" / f"asset{i:02d}" / ("model.usdc" if i % 4 == 3 else "model.glb")
            path.parent.mkdir(parents=True)
            files.save(bent_cylinder(bend_deg=bend, rings=rings, segments=64, frames=31), path)
            paths.append(str(path))
        runs = {}
        for jobs in (1, cores()):
            runs[("validate", jobs)] = [str(DQTOOL), "validate", *paths, "--jobs", str(jobs)]
            runs[("bake", jobs)] = [
                str(DQTOOL),
                "bake",
                *paths,
                "--out-dir",
                str(scratch / f"out{jobs}"),
                "--jobs",
                str(jobs),
            ]
        best = {key: (float("inf"), 0.0) for key in runs}
        codes = {}
        for _ in range(args.repeat):
            for key, command in runs.items():
                shutil.rmtree(scratch / "out1", ignore_errors=True)
                shutil.rmtree(scratch / f"out{cores()}", ignore_errors=True)
                before = _children_cpu()
                start = time.perf_counter()
                done = subprocess.run(command, capture_output=True, text=True)
                seconds, cpu = time.perf_counter() - start, _children_cpu() - before
                best[key] = min(best[key], (seconds, cpu))
                codes[key] = (done.returncode, len(done.stdout.splitlines()))
    lines = [
        f"{args.files} files, {cores()} cores.",
        "",
        "| command | --jobs | seconds | files per second | speed-up | CPU seconds | exit code, result lines |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for name in ("validate", "bake"):
        serial = best[(name, 1)][0]
        for jobs in (1, cores()):
            seconds, cpu = best[(name, jobs)]
            code, count = codes[(name, jobs)]
            lines.append(
                f"| `dqtool {name}` x{args.files} | {jobs} | {seconds:.2f} | {args.files / seconds:.1f} "
                f"| {serial / seconds:.2f}x | {cpu:.2f} | {code}, {count} |"
            )
    text = "\n".join(lines)
    print(text)
    if args.write:
        header = (
            f"## Many files\n\nCommand: `{' '.join([COMMAND, *argv])}` (from the repository root; machine: "
            f"{machine.describe()}{_priority()})."
            " Each row one `dqtool` process over all the files, given one by one (validate: text lines; bake: "
            "--mode full into --out-dir); best of "
            f"{args.repeat} rounds, the configurations taking turns. CPU seconds: user + system time of that "
            "run's processes, the work done whatever the other jobs on the machine left of the cores.\n\n"
        )
        write_section(header + text, "## Many files")
    return 0


def _priority() -> str:
    """How this run's session was prioritised against the machine's other jobs (Linux autogroups), when not as
    usual."""
    try:
        nice = int(Path("/proc/self/autogroup").read_text().split()[-1])
    except (OSError, ValueError, IndexError):
        return ""
    if nice == 0:
        return ""
    return (
        f"; run in a session of its own at autogroup nice {nice} (`setsid`, then `echo {nice} > /proc/self/autogroup`),"
        " so that the other jobs on the shared machine left it more of the cores: --jobs 1 and --jobs 2 alike"
    )


def _children_cpu() -> float:
    """User + system seconds of the finished child processes (and theirs) so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
