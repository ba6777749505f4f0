"""``--scheduler`` with and without ``--upload``: the 20 mixed files of tests/test_dask.py baked on a Dask cluster of
two workers on this machine (a scheduler and two one-thread workers, started here), shared paths against uploaded
bytes, taking turns, each configuration's shortest of ``--repeat`` runs.  On one machine the "network" is the
loopback: what is measured is what uploading adds besides moving bytes (reading here, writing the worker's
temporary folder, the window of two files per worker, writing the outputs here).

Run from the repository root::

    python -m benchmarks.upload [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[1] / "tests"))

from test_dask import DQTOOL, cluster, outputs, twenty_files  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    repeat = parser.parse_args().repeat
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        twenty_files(root / "assets")
        load = os.getloadavg()[0]
        times: dict[str, list[float]] = {"shared paths": [], "--upload": []}
        with cluster(cwd=root) as (address, _):
            for run in range(repeat):
                for name, flags in (("shared paths", []), ("--upload", ["--upload"])):
                    out = root / f"{name.strip('-').split()[0]}{run}"
                    command = [str(DQTOOL), "bake", str(root / "assets"), "--out-dir", str(out), "--scheduler", address]
                    started = time.perf_counter()
                    subprocess.run([*command, *flags], check=True, capture_output=True)
                    times[name].append(time.perf_counter() - started)
        assert outputs(root / "shared0") == outputs(root / "upload0"), "the outputs differ"
    shared = min(times["shared paths"])
    print(f"20 files, 2 workers, load average {load:.1f} at the start, shortest of {repeat}")
    for name, taken in times.items():
        print(f"{name:14s} {min(taken):6.2f} s  {min(taken) / shared:5.2f}x")


if __name__ == "__main__":
    main()
