"""Big-structure inputs (bounded work): every command on every generator of ``fixtures.big``, each run a
new ``dqtool`` process, with its wall time, peak memory (the child's maximum resident set) and exit code.

Inputs: a 60,000-joint chain skin, a 60,000-joint star skin, 200,000 unused nodes, 2**24 keys on one channel,
1,000 animations of 200 channels.  A run past ``--timeout`` seconds is killed and shown as such.

Run from the repository root::

    python -m benchmarks.big_inputs                          # print the table
    python -m benchmarks.big_inputs --json now.json          # and keep the figures
    python -m benchmarks.big_inputs --write --baseline before.json   # replace the "## Big inputs" section of
                                                             # RESULTS.md, with a column of earlier figures
    python -m benchmarks.big_inputs --write --results now.json --baseline before.json   # the same, from figures
                                                             # already measured
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import machine
from benchmarks.results import write_section

DQTOOL = [sys.executable, "-m", "dqtool"]  # the dqtool on sys.path (PYTHONPATH picks another checkout)
COMMAND = "python -m benchmarks.big_inputs --write --baseline BEFORE.json"
HEADING = "## Big inputs"
COMMANDS = ("inspect", "validate", "pose", "bake", "convert", "reorder", "align", "radii")


def inputs(folder: Path) -> dict[str, Path]:
    from fixtures import big

    return {
        "chain of 60,000 joints": big.chain_skin(folder),
        "star of 60,000 joints": big.star_skin(folder),
        "200,000 unused nodes": big.unused_nodes(folder),
        "2^24 keys on one channel": big.many_keys(folder),
        "1,000 animations x 200 channels": big.many_channels(folder),
    }


def arguments(command: str, path: Path, out: Path) -> list[str]:
    output = {
        "inspect": [],
        "validate": [],
        "convert": [str(out / "out.glb")],
        "pose": ["--time", "0.5", "-o", str(out / "out.npy")],
    }
    return [*DQTOOL, command, str(path), *output.get(command, ["-o", str(out / "out.glb")])]


def run(command: list[str], timeout: float, memory_gib: float) -> dict:
    """Wall seconds, peak resident MiB, exit code (None when killed at ``timeout``) and first stderr line; the
    child's address space is limited to ``memory_gib`` (a run past it fails as out of memory, not the machine)."""
    limit = int(memory_gib * 2**30)

    def limit_memory() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    with tempfile.TemporaryFile() as stderr:
        start = time.perf_counter()
        child = subprocess.Popen(
            command, stdout=subprocess.DEVNULL, stderr=stderr, start_new_session=True, preexec_fn=limit_memory
        )
        code, usage = None, None
        while time.perf_counter() - start < timeout:
            pid, status, usage = os.wait4(child.pid, os.WNOHANG)
            if pid:
                code = os.waitstatus_to_exitcode(status)
                break
            time.sleep(0.05)
        seconds = time.perf_counter() - start
        if code is None:
            os.killpg(child.pid, signal.SIGKILL)
            _, _, usage = os.wait4(child.pid, 0)
        child.returncode = code if code is not None else -9
        stderr.seek(0)
        lines = stderr.read().decode(errors="replace").strip().splitlines()
    return {
        "seconds": round(seconds, 2),
        "peak_mib": round(usage.ru_maxrss / 1024),
        "code": code,
        "stderr": lines[0][:160] if lines else "",
        "stderr_lines": len(lines),
    }


def measure(timeout: float, memory_gib: float, only: list[str] | None) -> dict[str, dict[str, dict]]:
    results: dict[str, dict[str, dict]] = {}
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        for name, path in inputs(scratch / "in").items():
            results[name] = {}
            for command in only or COMMANDS:
                out = scratch / "out"
                out.mkdir(exist_ok=True)
                results[name][command] = run(arguments(command, path, out), timeout, memory_gib)
                print(name, command, results[name][command], file=sys.stderr, flush=True)
                for leftover in out.iterdir():
                    leftover.unlink()
    return results


def cell(result: dict | None) -> str:
    if result is None:
        return ""
    if result["code"] is None:
        return f"killed at {result['seconds']:.0f} s, {result['peak_mib']:,} MiB"
    return f"{result['seconds']:.1f} s, {result['peak_mib']:,} MiB, exit {result['code']}"


def table(results: dict, baseline: dict) -> str:
    before = bool(baseline)
    lines = [
        "| input | command | " + ("before | " if before else "") + "now | what it says (stderr, first line) |",
        "|---|---|" + ("---|" if before else "") + "---|---|",
    ]
    for name, runs in results.items():
        for command, result in runs.items():
            earlier = f"{cell(baseline.get(name, {}).get(command))} | " if before else ""
            said = re.sub(r"\S*/out/", "OUT/", result["stderr"]).replace("|", "\\|")
            lines.append(f"| {name} | `{command}` | {earlier}{cell(result)} | {said} |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds before a run is killed")
    parser.add_argument("--memory-gib", type=float, default=8.0, help="address-space limit of each run")
    parser.add_argument("--only", action="append", choices=COMMANDS, help="commands to run (default: all)")
    parser.add_argument("--json", type=Path, help="write the figures to this JSON file")
    parser.add_argument("--baseline", type=Path, help="figures of an earlier run (--json) to show beside")
    parser.add_argument(
        "--baseline-label",
        default="the code before the bounded-work changes",
        help="what the baseline figures were measured on, for the section's text",
    )
    parser.add_argument("--results", type=Path, help="render these figures (--json of a run) instead of measuring")
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    results = (
        json.loads(args.results.read_text()) if args.results else measure(args.timeout, args.memory_gib, args.only)
    )
    baseline = json.loads(args.baseline.read_text()) if args.baseline else {}
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    text = table(results, baseline)
    print(text)
    if args.write:
        header = (
            f"{HEADING}\n\nCommand: `{COMMAND}` (from the repository root; machine: {machine.describe()}). "
            "Inputs from `fixtures/big.py` (small meshes; the structure alone is big). Each cell one new "
            f"`dqtool` process: wall time, peak resident memory, exit code; killed after {args.timeout:.0f} s, "
            f"address space limited to {args.memory_gib:g} GiB."
            + (f" The before column is the same script run on {args.baseline_label}." if baseline else "")
            + "\n\n"
        )
        write_section(header + text, HEADING)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
