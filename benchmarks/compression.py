"""What compressed glTF costs to read and what ``--compress`` saves on write.

Reading: CesiumMan (the largest shared glTF asset) as shipped, after ``gltfpack -c`` (EXT_meshopt_compression) and
after ``gltf-transform draco``; each read timed in this process (median of several), the decoding pass alone too.
Writing: ``bake`` of CesiumMan and of a 204,802-vertex bent cylinder, plain and ``--compress meshopt`` /
``meshopt-lossless``: file sizes.  Install sizes of the two libraries are read from their installed files.
Run from the repository root (needs ``npm install`` for the tools)::

    python -m benchmarks.compression            # print the tables
    python -m benchmarks.compression --write    # and replace the "## Compressed glTF" section of RESULTS.md
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import tempfile
import time
from importlib import metadata
from pathlib import Path

from benchmarks import machine
from benchmarks.results import write_section
from dqtool.bake.morph import bake
from dqtool.bake.sampling import BakeOptions
from dqtool.io import memory
from dqtool.io.gltf import read_gltf, write_gltf
from dqtool.io.gltf.decompress import decompress
from dqtool.io.gltf.document import load_document
from fixtures.rigs import bent_cylinder

ROOT = Path(__file__).resolve().parents[1]
CESIUM = ROOT.parent / "shared" / "assets" / "gltf" / "CesiumMan" / "CesiumMan.glb"
BIN = ROOT / "node_modules" / ".bin"
COMMAND = "python -m benchmarks.compression --write"
REPEATS = 7


def installed_size(distribution: str) -> int:
    """Bytes of the files a distribution installed."""
    files = metadata.distribution(distribution).files or []
    return sum(f.locate().stat().st_size for f in files if Path(f.locate()).is_file())


def median_seconds(function, repeats: int = REPEATS) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def decoding_only(path: Path) -> float:
    """Seconds of the decompression pass alone (the document and buffers loaded once beforehand)."""
    doc, chunk = load_document(path)
    buffers = [chunk or b""] + [b""] * (len(doc.get("buffers", [])) - 1)
    return median_seconds(lambda: decompress(doc, buffers, memory.Budget(str(path)), path))


def draco_split(path: Path) -> str:
    """What of the Draco decoding pass is Draco itself and what the fork of the guarded child."""
    import DracoPy

    from dqtool.io import forked
    from dqtool.io.gltf.accessors import read_view_bytes

    doc, chunk = load_document(path)
    ext = doc["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]
    data = bytes(read_view_bytes(doc, [chunk], ext["bufferView"], "draco", path))
    decode = median_seconds(lambda: DracoPy.decode(data))
    fork = median_seconds(lambda: forked.run_in_child(lambda: None, "nothing"))
    return f"Of the Draco pass: DracoPy.decode {decode * 1e3:.1f} ms in this process, an empty forked child {fork * 1e3:.1f} ms."


def read_rows(folder: Path) -> list[str]:
    files = {"as shipped": CESIUM}
    tools = {
        "gltfpack -c (meshopt)": [str(BIN / "gltfpack"), "-c", "-i", str(CESIUM), "-o"],
        "gltf-transform draco": [str(BIN / "gltf-transform"), "draco", str(CESIUM)],
    }
    for label, command in tools.items():
        if Path(command[0]).exists():
            out = folder / (label.split()[0] + ".glb")
            subprocess.run([*command, str(out)], check=True, capture_output=True)
            files[label] = out
    measured = {label: median_seconds(lambda path=path: read_gltf(path)) for label, path in files.items()}
    baseline = measured["as shipped"]
    lines = [
        "| CesiumMan | file KB | read_gltf ms | / as shipped | decoding pass ms |",
        "|---|---:|---:|---:|---:|",
    ]
    for label, path in files.items():
        seconds = measured[label]
        decoding = decoding_only(path) if path != CESIUM else 0.0
        lines.append(
            f"| {label} | {path.stat().st_size / 1e3:.0f} | {seconds * 1e3:.1f} | {seconds / baseline:.2f}x "
            f"| {decoding * 1e3:.1f} |"
        )
    if "gltf-transform draco" in files:
        lines += ["", draco_split(files["gltf-transform draco"])]
    return lines


def write_rows(folder: Path) -> list[str]:
    cases = [("bent cylinder 799x256 (204,802 vertices), fps 10", bent_cylinder(rings=799, segments=256), 10.0)]
    if CESIUM.exists():
        cases.insert(0, ("CesiumMan (3,273 vertices), fps 30", read_gltf(CESIUM), 30.0))
    lines = [
        "| bake of | mode | plain KB | meshopt KB | ratio | meshopt-lossless KB | ratio |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for label, asset, fps in cases:
        for mode in ("full", "corrective"):
            baked, _ = bake(asset, BakeOptions(fps=fps, animations=[0], mode=mode))
            sizes = {}
            for compress in (None, "meshopt", "meshopt-lossless"):
                path = folder / f"{mode}-{compress}.glb"
                write_gltf(baked, path, compress=compress)
                sizes[compress] = path.stat().st_size
            plain = sizes[None]
            lines.append(
                f"| {label} | {mode} | {plain / 1e3:.0f} | {sizes['meshopt'] / 1e3:.0f} | "
                f"{sizes['meshopt'] / plain:.2f} | {sizes['meshopt-lossless'] / 1e3:.0f} | "
                f"{sizes['meshopt-lossless'] / plain:.2f} |"
            )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="replace the section in benchmarks/RESULTS.md")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        reading = read_rows(Path(scratch)) if CESIUM.exists() else ["(CesiumMan not present)"]
        writing = write_rows(Path(scratch))
    installs = (
        f"Installed: meshopt {metadata.version('meshopt')} {installed_size('meshopt') / 1e3:.0f} KB (a dependency), "
        f"DracoPy {metadata.version('DracoPy')} {installed_size('DracoPy') / 1e6:.1f} MB (the `compression` extra; "
        "its wheel also installs Draco's command-line tools, headers and static library into the environment: the "
        "module dqtool loads is 8.2 MB)."
    )
    body = [
        f"Command: `{COMMAND}` (from the repository root; machine: {machine.describe()}). Reads: median of "
        f"{REPEATS} in one process; the decoding pass is dqtool.io.gltf.decompress alone (Draco's includes the fork "
        "of its guarded child). Sizes: bake of the first animation with dqs-bc, written plain and with each "
        "--compress.",
        "",
        installs,
        "",
        *reading,
        "",
        *writing,
    ]
    print("\n".join(body))
    if args.write:
        write_section("## Compressed glTF\n\n" + "\n".join(body), "## Compressed glTF")


if __name__ == "__main__":
    main()
