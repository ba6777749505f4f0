"""Plain posed-mesh outputs of ``dqtool pose``: ``.npy`` points, Wavefront ``.obj`` and binary ``.ply``."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_npy(path: str | Path, positions: np.ndarray) -> None:
    """``positions`` (N, 3) -> float32 ``.npy``."""
    with open(path, "wb") as handle:
        np.save(handle, np.asarray(positions, dtype=np.float32))


def write_obj(path: str | Path, positions: np.ndarray, triangles: np.ndarray, normals: np.ndarray | None) -> None:
    """A triangle mesh as OBJ.

    Args:
        positions: ``(N, 3)`` float; triangles: ``(T, 3)`` int 0-based; normals: ``(N, 3)`` or None.
    """
    faces = np.asarray(triangles, dtype=np.int64) + 1
    with open(path, "w", encoding="ascii") as handle:
        handle.write("# written by dqtool pose\n")
        handle.write(_lines("v %.9g %.9g %.9g\n", positions))
        if normals is not None:
            handle.write(_lines("vn %.6g %.6g %.6g\n", normals))
            handle.write(_lines("f %d//%d %d//%d %d//%d\n", np.repeat(faces, 2, axis=1)))
        else:
            handle.write(_lines("f %d %d %d\n", faces))


def _lines(line_format: str, rows: np.ndarray) -> str:
    """All rows through one %-format at once (``np.savetxt`` formats row by row in Python)."""
    rows = np.asarray(rows)
    return (line_format * len(rows)) % tuple(rows.ravel().tolist())


def write_ply(path: str | Path, positions: np.ndarray, triangles: np.ndarray, normals: np.ndarray | None) -> None:
    """A triangle mesh as binary little-endian PLY (float32 vertices, optional normals, uint32 triangle faces)."""
    positions = np.asarray(positions, dtype="<f4")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    vertices = np.empty(len(positions), dtype=fields)
    vertices["x"], vertices["y"], vertices["z"] = positions.T
    if normals is not None:
        vertices["nx"], vertices["ny"], vertices["nz"] = np.asarray(normals, dtype="<f4").T
    faces = np.empty(len(triangles), dtype=[("n", "u1"), ("v", "<u4", 3)])
    faces["n"] = 3
    faces["v"] = triangles
    header = [
        "ply",
        "format binary_little_endian 1.0",
        "comment written by dqtool pose",
        f"element vertex {len(vertices)}",
    ]
    header += [f"property float {name}" for name, _ in fields]
    header += [f"element face {len(faces)}", "property list uchar uint vertex_indices", "end_header"]
    with open(path, "wb") as handle:
        handle.write(("\n".join(header) + "\n").encode("ascii"))
        handle.write(vertices.tobytes())
        handle.write(faces.tobytes())
