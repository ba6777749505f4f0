"""three.js r187 as a test oracle for skinning, and helpers to compare poses of a compressed file with its source.

``three_pose(path, animation, time)`` runs ``tests/three_pose.mjs`` (GLTFLoader + MeshoptDecoder, three.js's own CPU
skinning) and returns ``(N, 3)`` world positions in dqtool pose's order.  ``dqtool_pose`` poses with dqtool in this
process.  Compressing tools reorder, merge and quantize vertices, so :func:`matched_difference` compares two poses
through a correspondence found on the rest positions (each vertex of one file to the nearest of the other).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np

from dqtool.io import files
from dqtool.skinning.pipeline import pose_asset

REPO_ROOT = Path(__file__).resolve().parents[1]
SCRIPT = REPO_ROOT / "tests" / "three_pose.mjs"
THREE = REPO_ROOT / "node_modules" / "three" / "package.json"
BIN = REPO_ROOT / "node_modules" / ".bin"


def three_available() -> bool:
    return shutil.which("node") is not None and THREE.is_file()


def tool(name: str) -> Path | None:
    """``node_modules/.bin/NAME`` (gltf-transform, gltfpack) when npm installed it."""
    path = BIN / name
    return path if path.exists() and shutil.which("node") else None


def three_pose(path: str | Path, animation: int, time: float, every_mesh: bool = False) -> np.ndarray:
    """``(N, 3)`` float64 world positions three.js gives the skinned meshes (every mesh: ``every_mesh``)."""
    command = ["node", str(SCRIPT), str(path), str(animation), repr(float(time))] + (["all"] if every_mesh else [])
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=REPO_ROOT)
    if done.returncode != 0:
        raise RuntimeError(f"three_pose.mjs failed on {path}: {done.stderr.strip()[-2000:]}")
    return np.asarray(json.loads(done.stdout)["positions"], dtype=np.float64).reshape(-1, 3)


def dqtool_pose(path: str | Path, method: str, time: float, animation: int | None = 0) -> np.ndarray:
    """``(N, 3)`` float64 world positions of dqtool's pose (every skinned primitive, pose's order)."""
    asset = files.load(path)
    animation = animation if asset.animations else None
    posed = pose_asset(asset, method, animation, [time])
    return np.concatenate([p.deformed.positions[0] for p in posed]).astype(np.float64)


def rest_points(path: str | Path) -> np.ndarray:
    """``(N, 3)`` rest-pose positions of the skinned primitives, in pose's order (the time-0 bind pose)."""
    asset = files.load(path)
    posed = pose_asset(asset, "lbs", None, [0.0])
    return np.concatenate([p.deformed.positions[0] for p in posed]).astype(np.float64)


def nearest(points: np.ndarray, reference: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """``(N,)`` index of the nearest ``reference`` point to each of ``points`` (brute force, in chunks)."""
    found = np.empty(len(points), dtype=np.int64)
    squared = (reference**2).sum(axis=1)
    for start in range(0, len(points), chunk):
        block = points[start : start + chunk]
        distances = squared[None, :] - 2.0 * block @ reference.T
        found[start : start + chunk] = np.argmin(distances, axis=1)
    return found


def matched_difference(rest: np.ndarray, posed: np.ndarray, source_rest: np.ndarray, source_posed: np.ndarray) -> float:
    """Largest distance between a posed vertex and the posed source vertex nearest to it at rest."""
    match = nearest(rest, source_rest)
    return float(np.abs(posed - source_posed[match]).max())


def model_size(points: np.ndarray) -> float:
    """The bounding box diagonal of ``(N, 3)`` points."""
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
