"""Start-up of each command against ``python -c pass``, and what a short command imports.

Every command runs as a new process (the installed ``dqtool`` script next to this Python) on the small shared
glTF ``SimpleSkin``; the commands take turns round by round and each keeps its shortest time (load from other jobs
only slows a run down).  Heavy libraries: whether usd-core (pxr) or the skinning accelerator (numba) was imported.

Run from the repository root::

    python -m benchmarks.startup            # print the table
    python -m benchmarks.startup --write    # and replace the "## Start-up" section of RESULTS.md
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import machine
from benchmarks.results import write_section

REPO = Path(__file__).resolve().parents[1]
SMALL = REPO.parent / "shared" / "assets" / "gltf" / "SimpleSkin" / "SimpleSkin.gltf"
DQTOOL = Path(sys.executable).with_name("dqtool")
COMMAND = "python -m benchmarks.startup --write"
PROBE = """
import json, sys
from dqtool.cli.main import cli
try:
    cli.main(sys.argv[1:], prog_name="dqtool")
except SystemExit:
    pass
print(json.dumps(sorted({m.split(".")[0] for m in sys.modules})), file=sys.stderr)
"""


def commands(scratch: Path) -> dict[str, list[str]]:
    return {
        "python -c pass": [sys.executable, "-c", "pass"],
        "dqtool --version": [str(DQTOOL), "--version"],
        "dqtool --help": [str(DQTOOL), "--help"],
        "dqtool inspect": [str(DQTOOL), "inspect", str(SMALL)],
        "dqtool validate": [str(DQTOOL), "validate", str(SMALL)],
        "dqtool methods": [str(DQTOOL), "methods"],
        "dqtool pose (one frame, .npy)": [
            str(DQTOOL),
            "pose",
            str(SMALL),
            "--frame",
            "3",
            "-o",
            str(scratch / "p.npy"),
        ],
        "dqtool bake (glTF)": [str(DQTOOL), "bake", str(SMALL), "-o", str(scratch / "b.glb")],
        "dqtool convert (to USD)": [str(DQTOOL), "convert", str(SMALL), str(scratch / "c.usda")],
    }


def heavy_imports(argv: list[str]) -> str:
    if argv[0] == sys.executable:
        return ""
    done = subprocess.run([sys.executable, "-c", PROBE, *argv[1:]], capture_output=True, text=True)
    modules = set(json.loads(done.stderr.strip().splitlines()[-1]))
    found = [
        name for name, module in (("usd-core", "pxr"), ("numba", "numba"), ("numpy", "numpy")) if module in modules
    ]
    return ", ".join(found) or "none of them"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        runs = commands(Path(scratch))
        best = {name: float("inf") for name in runs}
        for _ in range(args.repeat):
            for name, argv_ in runs.items():
                start = time.perf_counter()
                subprocess.run(argv_, capture_output=True, check=False)
                best[name] = min(best[name], time.perf_counter() - start)
        imports = {name: heavy_imports(argv_) for name, argv_ in runs.items()}
    base = best["python -c pass"]
    lines = ["| command | seconds | vs python -c pass | imports of numpy / usd-core / numba |", "|---|---:|---:|---|"]
    for name, seconds in best.items():
        lines.append(f"| `{name}` | {seconds:.3f} | {seconds / base:.1f}x | {imports[name]} |")
    version_ratio = best["dqtool --version"] / base
    lines += [
        "",
        f"- {'PASS' if version_ratio <= 4 else 'FAIL'}: `dqtool --version` within 4x of `python -c pass`: "
        f"{version_ratio:.1f}x",
    ]
    for name in ("dqtool inspect", "dqtool validate"):
        clean = "usd-core" not in imports[name] and "numba" not in imports[name]
        lines.append(f"- {'PASS' if clean else 'FAIL'}: `{name}` on a small glTF imports neither usd-core nor numba")
    text = "\n".join(lines)
    print(text)
    if args.write:
        header = (
            f"## Start-up\n\nCommand: `{COMMAND}` (from the repository root, with the virtual environment's "
            f"python; machine: {machine.describe()}). Each command a new process on the small shared glTF "
            f"SimpleSkin (10 vertices); best of {args.repeat} rounds, the commands taking turns.\n\n"
        )
        write_section(header + text, "## Start-up")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
