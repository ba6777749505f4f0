"""Precompute time of the centres of rotation on real assets (no cache involved).

    python -m dqtool_cor.benchmark [ASSET ...] [--repeat 3]

Default assets: ``../shared/assets/gltf/*/*.glb|gltf`` from the current folder (the dqtool checkout).  Per asset:
its largest skinned primitive (most vertices), its bind positions (what ``cor`` uses), then the best of
``--repeat`` runs of :func:`dqtool_cor.centres.optimized_centres` with the default σ, ε and chunk sizes, one BLAS
thread unless ``--threads`` says otherwise.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dqtool_cor.benchmark", description=__doc__.splitlines()[0])
    parser.add_argument("assets", nargs="*", type=Path)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="BLAS threads (set before numpy is imported)")
    args = parser.parse_args(argv)
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, str(args.threads))

    import time

    import numpy as np

    from dqtool.extension import load, skinned_primitives

    from .centres import canonical_influences, optimized_centres, plan_pairs, subdivision_levels

    assets = args.assets or sorted(
        p for p in Path("../shared/assets/gltf").glob("*/*") if p.suffix in (".glb", ".gltf")
    )
    print("| asset | vertices | triangles | joints | joint pairs | samples | centred | precompute (s) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for path in assets:
        asset = load(path)
        found = list(skinned_primitives(asset))
        if not found:
            print(f"| {path.name} | no skinned mesh | | | | | | |")
            continue
        instance, _, primitive = max(found, key=lambda item: len(item[2].positions))
        bind = np.asarray(primitive.positions, dtype=np.float64)
        triangles = primitive.triangles()
        joints = np.asarray(primitive.joints, dtype=np.int64)
        weights = np.asarray(primitive.weights, dtype=np.float64)
        influences = canonical_influences(joints, weights)
        levels = subdivision_levels(influences, triangles, 0.1)
        pairs = plan_pairs(influences, triangles, levels)
        best = float("inf")
        for _ in range(max(1, args.repeat)):
            started = time.perf_counter()
            centres = optimized_centres(bind, triangles, joints, weights)
            best = min(best, time.perf_counter() - started)
        centred = int(np.isfinite(centres).all(axis=1).sum())
        print(
            f"| {path.parent.name}/{path.name} | {len(bind)} | {len(triangles)} | "
            f"{len(asset.skins[instance.skin].joints)} | {len(pairs)} | {int((levels**2).sum())} | {centred} | "
            f"{best:.3f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
